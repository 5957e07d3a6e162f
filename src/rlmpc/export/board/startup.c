/* Start-up code of the rlmpc board harness (Cortex-M4F on QEMU's mps2-an386).
 *
 * The vector table gives the initial stack pointer and the reset handler. The reset
 * handler copies .data from flash to RAM, clears .bss, calls SystemInit (which enables
 * the FPU, so it runs before any floating-point instruction), runs the C/C++ init
 * arrays, calls main and exits through semihosting with main's return value.
 * A fault or an unexpected interrupt prints its name and exits with a failure code, so
 * a crashing program ends at once instead of spinning until the harness's timeout.
 *
 * This file is compiled without floating point use before SystemInit: nothing here
 * touches a float, and GCC does not spill FP registers in these functions.
 */
#include <stdint.h>

#include "board_io.h"

extern uint32_t __etext, __data_start__, __data_end__, __bss_start__, __bss_end__;
extern uint32_t __StackTop;
extern void (*__preinit_array_start[])(void) __attribute__((weak));
extern void (*__preinit_array_end[])(void) __attribute__((weak));
extern void (*__init_array_start[])(void) __attribute__((weak));
extern void (*__init_array_end[])(void) __attribute__((weak));

int main(void);
void SystemInit(void);
void Reset_Handler(void);
void SysTick_Handler(void); /* board_io.c: counts the wraps of the cycle counter */

#define CPACR (*(volatile uint32_t *)0xE000ED88u)

/* Enable full access to the coprocessors CP10 and CP11 (the FPU). */
void SystemInit(void)
{
    CPACR |= 0xFu << 20;
    __asm volatile("dsb\n\tisb" ::: "memory");
}

static void fault_exit(const char *what)
{
    board_write("board: ");
    board_write(what);
    board_write("\n");
    board_exit(BOARD_EXIT_FAULT);
}

static void NMI_Handler(void) { fault_exit("NMI"); }
static void HardFault_Handler(void) { fault_exit("HardFault"); }
static void MemManage_Handler(void) { fault_exit("MemManage fault"); }
static void BusFault_Handler(void) { fault_exit("BusFault"); }
static void UsageFault_Handler(void) { fault_exit("UsageFault"); }
static void Default_Handler(void) { fault_exit("unexpected interrupt"); }

/* 16 system exceptions plus 32 external interrupts, all of them fatal here. */
__attribute__((section(".isr_vector"), used))
static void (*const vector_table[16 + 32])(void) = {
    (void (*)(void))&__StackTop,
    Reset_Handler,
    NMI_Handler,
    HardFault_Handler,
    MemManage_Handler,
    BusFault_Handler,
    UsageFault_Handler,
    0, 0, 0, 0,
    Default_Handler, /* SVCall */
    Default_Handler, /* DebugMonitor */
    0,
    Default_Handler, /* PendSV */
    SysTick_Handler,
    [16 ... 47] = Default_Handler,
};

void Reset_Handler(void)
{
    uint32_t *src = &__etext;
    uint32_t *dst = &__data_start__;
    while (dst < &__data_end__) {
        *dst++ = *src++;
    }
    for (dst = &__bss_start__; dst < &__bss_end__;) {
        *dst++ = 0;
    }
    SystemInit();
    for (void (**f)(void) = __preinit_array_start; f < __preinit_array_end; ++f) {
        (*f)();
    }
    for (void (**f)(void) = __init_array_start; f < __init_array_end; ++f) {
        (*f)();
    }
    board_exit(main());
}
