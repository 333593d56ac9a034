/* Minimal Cortex-M4F start-up for the emulated mps2-an386 board (tests only, not the core):
 * a 16-entry vector table; the reset handler enables the FPU and enters newlib's _start
 * (rdimon.specs: semihosting for output and the exit code). */
#include <stdint.h>

extern uint32_t __stack_top;
extern void _start(void);

void Reset_Handler(void);
void Default_Handler(void);

void Default_Handler(void)
{
    for (;;) {
    }
}

void Reset_Handler(void)
{
    volatile uint32_t *const cpacr = (volatile uint32_t *)0xE000ED88u;
    *cpacr |= (0xFu << 20); /* CP10 and CP11: full access to the FPU */
    __asm volatile("dsb\n\tisb" ::: "memory");
    _start();
    for (;;) {
    }
}

#define VEC(f) ((uint32_t)(uintptr_t)(f))
__attribute__((section(".vectors"), used)) static const uint32_t vectors[16] = {
    (uint32_t)(uintptr_t)&__stack_top,
    VEC(Reset_Handler),   VEC(Default_Handler), VEC(Default_Handler), VEC(Default_Handler),
    VEC(Default_Handler), VEC(Default_Handler), 0u, 0u, 0u, 0u,
    VEC(Default_Handler), VEC(Default_Handler), 0u, VEC(Default_Handler), VEC(Default_Handler),
};
