/* emoe_client.h: the C ABI of the EMoE pipeline's outside clients (libemoe_client.so, built by
 * `cargo build --release -p emoe-client`; services/c-client). The messages are the structs of
 * emoe_contract.h (generated from ipc-types). Every port is opened with the pipeline's own
 * settings from config/planner.toml, so a client may start before or after the planner.
 * A handle is single-threaded: use it from the thread that opened it. Opening one installs
 * iceoryx2's SIGINT/SIGTERM handling in the process. On EMOE_ERROR, `err` (if not NULL) holds
 * one NUL-terminated line of at most err_len - 1 bytes saying what went wrong. */
#ifndef EMOE_CLIENT_H
#define EMOE_CLIENT_H

#include <stddef.h>
#include <stdint.h>

#include "emoe_contract.h"

#ifdef __cplusplus
extern "C" {
#endif

#define EMOE_OK 0
#define EMOE_TIMEOUT 1
#define EMOE_ERROR (-1)
#define EMOE_SIGNAL (-2)

/* The contract hash the library was built for: compare with EMOE_CONTRACT_HASH first. */
uint64_t emoe_client_contract_hash(void);

/* A vehicle feeding the live feed in lock-step (`launcher run --live --map FILE
 * --live-trigger ego_status`): one EmoeObjectList and one EmoeEgoStatus per step, then the
 * EmoeSafeTrajectory of the frame they make. */
typedef struct EmoeLive EmoeLive;

/* Connects to the pipeline of config_path (NULL: "config/planner.toml") on prefix (NULL: the
 * config's [ipc].prefix) and waits until it is up ([adapter].startup_timeout_ms). NULL on
 * failure. */
EmoeLive *emoe_live_connect(const char *config_path, const char *prefix, char *err,
                            size_t err_len);
/* Publishes one step, the objects first. EMOE_OK or EMOE_ERROR. Set contract_hash to
 * EMOE_CONTRACT_HASH, sequence +1 per message and strictly increasing timestamps. */
int emoe_live_send(EmoeLive *live, const EmoeEgoStatus *ego, const EmoeObjectList *objects,
                   char *err, size_t err_len);
/* Waits for the plan of the next frame ([adapter].answer_timeout_ms) and copies it into out.
 * EMOE_OK or EMOE_ERROR (timeout, a plan for another frame, a termination signal). */
int emoe_live_next_plan(EmoeLive *live, EmoeSafeTrajectory *out, char *err, size_t err_len);
void emoe_live_close(EmoeLive *live);

/* A controller or monitor taking the plans (any feed). */
typedef struct EmoePlans EmoePlans;

EmoePlans *emoe_plans_open(const char *config_path, const char *prefix, char *err,
                           size_t err_len);
/* Waits up to timeout_ms for the next plan: EMOE_OK (copied into out), EMOE_TIMEOUT,
 * EMOE_SIGNAL or EMOE_ERROR. A plan is stale once the monotonic clock passes
 * out->header.deadline_ns (docs/controller.md). */
int emoe_plans_next(EmoePlans *plans, uint32_t timeout_ms, EmoeSafeTrajectory *out, char *err,
                    size_t err_len);
void emoe_plans_close(EmoePlans *plans);

#ifdef __cplusplus
} /* extern "C" */
#endif

#endif /* EMOE_CLIENT_H */
