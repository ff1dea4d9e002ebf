/* plan_monitor.c: a controller-side monitor in C. Subscribes to the plans of a pipeline (any
 * feed; before or after it starts) and prints each one: frame, status, reasons, the first
 * point, and whether it came after its deadline.
 *
 *   plan_monitor [CONFIG [PREFIX [N]]]     (defaults: config/planner.toml, its prefix, 100)
 */
#define _POSIX_C_SOURCE 200809L /* clock_gettime under -std=c11 */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "emoe_client.h"

static uint64_t monotonic_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (uint64_t)t.tv_sec * 1000000000u + (uint64_t)t.tv_nsec;
}

static const char *status_name(uint8_t s) {
    switch (s) {
    case EMOE_PLAN_STATUS_CANDIDATE: return "candidate";
    case EMOE_PLAN_STATUS_LAST_VALID: return "last_valid";
    case EMOE_PLAN_STATUS_STOP: return "stop";
    case EMOE_PLAN_STATUS_EMERGENCY_STOP: return "emergency_stop";
    default: return "?";
    }
}

int main(int argc, char **argv) {
    const char *config = argc > 1 ? argv[1] : NULL;
    const char *prefix = argc > 2 ? argv[2] : NULL;
    long n = argc > 3 ? strtol(argv[3], NULL, 10) : 100;
    char err[512];
    EmoePlans *plans = emoe_plans_open(config, prefix, err, sizeof err);
    if (!plans) {
        fprintf(stderr, "open: %s\n", err);
        return 1;
    }
    EmoeSafeTrajectory *plan = malloc(sizeof *plan);
    for (long k = 0; plan && k < n;) {
        int rc = emoe_plans_next(plans, 1000, plan, err, sizeof err);
        if (rc == EMOE_TIMEOUT) {
            continue;
        }
        if (rc != EMOE_OK) {
            if (rc == EMOE_ERROR) {
                fprintf(stderr, "next: %s\n", err);
            }
            break;
        }
        int late = plan->header.deadline_ns != 0 && monotonic_ns() > plan->header.deadline_ns;
        printf("frame %" PRIu64 " %s reasons 0x%x%s first point (%.2f, %.2f)%s\n",
               plan->header.frame_id, status_name(plan->status), plan->reasons,
               (plan->header.flags & EMOE_FLAG_FALLBACK) ? " [fallback]" : "",
               plan->points[0][0], plan->points[0][1], late ? " STALE" : "");
        k++;
    }
    free(plan);
    emoe_plans_close(plans);
    return 0;
}
