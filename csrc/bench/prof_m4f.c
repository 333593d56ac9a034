/* The whole controller's step on the emulated Cortex-M4F for a function-level profile
 * (bench/m4f_profile.py): ctl_step's scenario (bench/scenario_ctl.h) at M cables, set up and warmed
 * up as bench_m4f.c's count does, then STEPS steps between two markers the profiler finds by name:
 * prof_begin and prof_end. Run under qemu-system-arm -singlestep -d exec,nochain, one logged
 * translation block per guest instruction. */
#include <stdio.h>

#include "scenario_ctl.h"

#ifndef PROF_M
#define PROF_M 30
#endif
#ifndef PROF_SETUP
#define PROF_SETUP ctl_setup   /* or ctl_setup_full, ctl_setup_shipped, ctl_setup_shipped_ff */
#endif
#define STEPS 4L

__attribute__((noinline)) void prof_begin(void);
__attribute__((noinline)) void prof_end(void);
__attribute__((noinline)) void prof_begin(void) { __asm volatile("" ::: "memory"); }
__attribute__((noinline)) void prof_end(void) { __asm volatile("" ::: "memory"); }

int main(void)
{
    int rc;
    if (PROF_SETUP(PROF_M) != 0 || ctl_run(8) != 0) {
        printf("prof: setup failed\n");
        return 1;
    }
    prof_begin();
    rc = ctl_run(STEPS);
    prof_end();
    printf("prof m=%d steps=%ld rc=%d\n", PROF_M, STEPS, rc);
    return rc;
}
