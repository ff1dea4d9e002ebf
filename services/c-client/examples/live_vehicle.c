/* live_vehicle.c: a vehicle in C. Plays recorded perception inputs into the live feed of a
 * running pipeline (`launcher run --live --map MAP --live-trigger ego_status`), one step at a
 * time, and writes every plan it gets back.
 *
 *   live_vehicle CONFIG PREFIX WARMUP INPUTS PLANS
 *
 * INPUTS: the raw structs of each step back to back, an EmoeObjectList then an EmoeEgoStatus
 * (tests/tests/c_client.rs writes them from a scenario). The first WARMUP steps only fill the
 * adapter's histories ([adapter].start_step) and get no plan. PLANS: the EmoeSafeTrajectory of
 * each later step, back to back. Exit status 0 when every step was answered. */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>

#include "emoe_client.h"

int main(int argc, char **argv) {
    if (argc != 6) {
        fprintf(stderr, "usage: %s CONFIG PREFIX WARMUP INPUTS PLANS\n", argv[0]);
        return 2;
    }
    const unsigned long warmup = strtoul(argv[3], NULL, 10);
    if (emoe_client_contract_hash() != EMOE_CONTRACT_HASH) {
        fprintf(stderr, "libemoe_client was built for another contract\n");
        return 1;
    }
    FILE *in = fopen(argv[4], "rb");
    FILE *out = fopen(argv[5], "wb");
    if (!in || !out) {
        perror("opening the files");
        return 1;
    }
    /* 60 KB of objects: on the heap */
    EmoeObjectList *objects = malloc(sizeof *objects);
    EmoeSafeTrajectory *plan = malloc(sizeof *plan);
    EmoeEgoStatus ego;
    char err[512];
    if (!objects || !plan) {
        return 1;
    }
    EmoeLive *live = emoe_live_connect(argv[1], argv[2], err, sizeof err);
    if (!live) {
        fprintf(stderr, "connect: %s\n", err);
        return 1;
    }
    uint64_t steps = 0, answered = 0, fallbacks = 0;
    int rc = 0;
    while (fread(objects, sizeof *objects, 1, in) == 1) {
        if (fread(&ego, sizeof ego, 1, in) != 1) {
            fprintf(stderr, "INPUTS ends inside step %" PRIu64 "\n", steps);
            rc = 1;
            break;
        }
        if (ego.contract_hash != EMOE_CONTRACT_HASH) {
            fprintf(stderr, "step %" PRIu64 ": inputs of another contract\n", steps);
            rc = 1;
            break;
        }
        if (emoe_live_send(live, &ego, objects, err, sizeof err) != EMOE_OK) {
            fprintf(stderr, "step %" PRIu64 ": %s\n", steps, err);
            rc = 1;
            break;
        }
        if (steps++ < warmup) {
            continue;
        }
        if (emoe_live_next_plan(live, plan, err, sizeof err) != EMOE_OK) {
            fprintf(stderr, "step %" PRIu64 ": %s\n", steps, err);
            rc = 1;
            break;
        }
        if (plan->status != EMOE_PLAN_STATUS_CANDIDATE) {
            fallbacks++;
        }
        if (plan->reasons & EMOE_REASON_COLLISION_RISK) {
            printf("frame %" PRIu64 ": a candidate refused for collision risk\n",
                   plan->header.frame_id);
        }
        fwrite(plan, sizeof *plan, 1, out);
        answered++;
    }
    printf("%" PRIu64 " steps sent, %" PRIu64 " answered, %" PRIu64 " fallbacks\n", steps,
           answered, fallbacks);
    emoe_live_close(live);
    fclose(in);
    fclose(out);
    free(objects);
    free(plan);
    return rc;
}
