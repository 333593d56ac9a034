/* The scenarios of bench/scenario_ctl.h on the host, the cycles bench_m4f.c counts on the
 * Cortex-M4F: the whole controller's cycle (caic_ctl_step: ctl_step, ctl_step_full, and what the
 * shipped rig files run: ctl_step_shipped, ctl_step_shipped_ff) and the pose
 * fit's parts (jacobian, pose_fit_seg), ns per cycle for m = 3, 9, 30 cables (the double build at
 * BENCH_OPT, -O3, as bench_core). Blocks of STEPS cycles are timed with CLOCK_MONOTONIC, each after
 * a fresh setup and a warm-up; the median and the fastest block are reported, one line per
 * scenario and m: "host <what> m=<m> ns_per_cycle=<median> min=<min>".
 * "--count M STEPS [WHAT]": STEPS cycles of the whole step (ctl_step, or WHAT: ctl_step_full,
 * ctl_step_shipped, ctl_step_shipped_ff) after the setup and nothing else, for callgrind (a 0-step
 * run is subtracted by bench/bench_cycle.py). */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "caic/caic.h"
#include "scenario_ctl.h"

#define STEPS 200L
#define BLOCKS 51

static double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* median and fastest ns per cycle of run, BLOCKS blocks of STEPS; -1 where a cycle fails */
static int time_it(int (*setup)(size_t), int (*run)(long), size_t m, double *med, double *min)
{
    double t[BLOCKS];
    int b;
    for (b = 0; b < BLOCKS; ++b) {
        double t0;
        if (setup(m) != 0 || run(8) != 0) return 1;
        t0 = now_ns();
        if (run(STEPS) != 0) return 1;
        t[b] = (now_ns() - t0) / (double)STEPS;
    }
    qsort(t, BLOCKS, sizeof t[0], cmp);
    *med = t[BLOCKS / 2];
    *min = t[0];
    return 0;
}

int main(int argc, char **argv)
{
    static const size_t ms[] = {3, 9, 30};
    static const struct {
        const char *what;
        int (*setup)(size_t);
        int (*run)(long);
    } sc[] = {{"ctl_step", ctl_setup, ctl_run}, {"ctl_step_full", ctl_setup_full, ctl_run},
              {"ctl_step_shipped", ctl_setup_shipped, ctl_run}, {"ctl_step_shipped_ff", ctl_setup_shipped_ff, ctl_run},
              {"jacobian", kin_setup, jacobian_run}, {"pose_fit_seg", kin_setup, fit_seg_run}};
    size_t i, j;
    if ((argc == 4 || argc == 5) && strcmp(argv[1], "--count") == 0) {
        int (*setup)(size_t) = ctl_setup;
        int st;
        for (j = 0; argc == 5 && j < sizeof sc / sizeof sc[0]; ++j) {
            if (strcmp(argv[4], sc[j].what) == 0 && sc[j].run == ctl_run) setup = sc[j].setup;
        }
        st = setup((size_t)strtoul(argv[2], NULL, 10));
        return st != 0 ? st : ctl_run(strtol(argv[3], NULL, 10));
    }
    for (j = 0; j < sizeof sc / sizeof sc[0]; ++j) {
        for (i = 0; i < sizeof ms / sizeof ms[0]; ++i) {
            double med, min;
            if (time_it(sc[j].setup, sc[j].run, ms[i], &med, &min) != 0) {
                printf("host %s m=%u failed\n", sc[j].what, (unsigned)ms[i]);
                return 1;
            }
            printf("host %s m=%u ns_per_cycle=%.1f min=%.1f\n", sc[j].what, (unsigned)ms[i], med, min);
        }
    }
    return 0;
}
