/* Instructions per cycle on the emulated Cortex-M4F (float build, -O2), the scenarios of
 * bench/scenario.h. Run under qemu-system-arm -icount shift=0, where the virtual clock advances
 * one nanosecond per guest instruction executed: the SysTick timer, clocked from the core clock,
 * then counts instructions in fixed units. That unit is measured first on a loop of known length
 * (2 instructions per turn), so the figures do not depend on the board's clock rate. Prints one
 * line per scenario and m: "m4f <what> m=<m> instructions_per_cycle=<n>".
 * The stack of the whole controller's step is measured too, by painting: PAINT bytes below the
 * stack pointer are filled with a pattern, STEPS steps run, and the words the step's call tree
 * wrote are those no longer holding it (the bound from the call graph is bench/stack_tree.py's,
 * make m4f-stack; the painted figure is what this run reached, not a bound). Prints
 * "m4f <ctl_step|ctl_step_full> m=<m> stack_bytes=<n>". */
#include <stdint.h>
#include <stdio.h>

#include "scenario.h"
#include "scenario_ctl.h"

#include "../arm/systick.h"
#define STEPS 200L
#define SPIN 200000u

#define PAINT 16384u
#define PATTERN 0xC5A1C5A1u

/* Bytes of stack below this function's frame that STEPS calls of caic_ctl_step (the inputs moved
 * as ctl_run moves them) wrote, after the setup of the scenario; -1 where a step fails or the
 * painted region is used up. No interrupt is enabled, so nothing else writes below the stack
 * pointer. noinline: the stack pointer read is the one caic_ctl_step is called with. */
static __attribute__((noinline)) long step_stack(void)
{
    uint32_t sp;
    volatile uint32_t *lo, *w;
    long k;
    __asm volatile("mov %0, sp" : "=r"(sp));
    lo = (volatile uint32_t *)(uintptr_t)((sp & ~3u) - PAINT);
    for (w = lo; (uintptr_t)w < (uintptr_t)(sp & ~3u); ++w) *w = PATTERN;
    for (k = 0; k < STEPS; ++k) {
        sk_counts[0] += (int32_t)(k % 3 - 1);
        sk_T[0] = CAIC_R(100.0) + (caic_real)(k % 7);
        if (caic_ctl_step(&sk_ctl, &sk_in, &sk_out) != CAIC_OK || sk_out.phase != CAIC_CTL_TRACK) return -1;
    }
    for (w = lo; (uintptr_t)w < (uintptr_t)(sp & ~3u) && *w == PATTERN; ++w) {
    }
    if (w == lo) return -1;   /* the whole region written: the step may have used more */
    return (long)((sp & ~3u) - (uint32_t)(uintptr_t)w);
}

static long stack_of(int (*setup)(size_t), size_t m)
{
    if (setup(m) != 0 || ctl_run(8) != 0) return -1;
    return step_stack();
}

static double per_tick;   /* instructions per SysTick tick, measured */

/* instructions per step of run(STEPS) after setup(m) and a warm-up, the fixed overhead removed */
static double count(int (*setup)(size_t), int (*run)(long), size_t m)
{
    uint32_t t0, t1;
    if (setup(m) != 0 || run(8) != 0) return -1.0;
    timer_start();
    if (run(1) != 0) return -1.0;
    t0 = timer_ticks();
    timer_start();
    if (run(STEPS + 1) != 0) return -1.0;
    t1 = timer_ticks();
    return (double)(t1 - t0) * per_tick / (double)STEPS;
}

int main(void)
{
    static const size_t ms[] = {3, 9, 30};
    uint32_t t;
    size_t i;
    timer_start();
    spin(SPIN);
    t = timer_ticks();
    if (t == 0u) {
        printf("m4f: SysTick does not advance (run under qemu -icount shift=0)\n");
        return 1;
    }
    per_tick = 2.0 * (double)SPIN / (double)t;
    printf("m4f calibration: %u ticks for %u instructions, %.2f instructions per tick\n", (unsigned)t,
           2u * SPIN, per_tick);
    for (i = 0; i < sizeof ms / sizeof ms[0]; ++i) {
        printf("m4f supervisor m=%u instructions_per_cycle=%.0f\n", (unsigned)ms[i],
               count(sup_setup, sup_run, ms[i]));
        printf("m4f coordinator m=%u instructions_per_cycle=%.0f\n", (unsigned)ms[i],
               count(coord_setup, coord_run, ms[i]));
        printf("m4f pose_fit m=%u instructions_per_cycle=%.0f\n", (unsigned)ms[i],
               count(fit_setup, fit_run, ms[i]));
        printf("m4f jacobian m=%u instructions_per_cycle=%.0f\n", (unsigned)ms[i],
               count(kin_setup, jacobian_run, ms[i]));
        printf("m4f pose_fit_seg m=%u instructions_per_cycle=%.0f\n", (unsigned)ms[i],
               count(kin_setup, fit_seg_run, ms[i]));
        printf("m4f ctl_step m=%u instructions_per_cycle=%.0f\n", (unsigned)ms[i],
               count(ctl_setup, ctl_run, ms[i]));
        printf("m4f ctl_step_full m=%u instructions_per_cycle=%.0f\n", (unsigned)ms[i],
               count(ctl_setup_full, ctl_run, ms[i]));
        printf("m4f ctl_step_shipped m=%u instructions_per_cycle=%.0f\n", (unsigned)ms[i],
               count(ctl_setup_shipped, ctl_run, ms[i]));
        printf("m4f ctl_step_shipped_ff m=%u instructions_per_cycle=%.0f\n", (unsigned)ms[i],
               count(ctl_setup_shipped_ff, ctl_run, ms[i]));
        printf("m4f ctl_step m=%u stack_bytes=%ld\n", (unsigned)ms[i], stack_of(ctl_setup, ms[i]));
        printf("m4f ctl_step_full m=%u stack_bytes=%ld\n", (unsigned)ms[i], stack_of(ctl_setup_full, ms[i]));
        printf("m4f ctl_step_shipped m=%u stack_bytes=%ld\n", (unsigned)ms[i], stack_of(ctl_setup_shipped, ms[i]));
        printf("m4f ctl_step_shipped_ff m=%u stack_bytes=%ld\n", (unsigned)ms[i],
               stack_of(ctl_setup_shipped_ff, ms[i]));
    }
    return 0;
}
