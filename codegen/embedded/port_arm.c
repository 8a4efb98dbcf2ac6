/*
 * port_arm.c - the replay program's counter on Cortex-M: SysTick clocked by the processor
 * clock, a 24-bit down counter (read here as counting up). Under QEMU's -icount shift=0 one
 * instruction takes one virtual ns, so at the MPS2 boards' 25 MHz a tick is 40 instructions.
 */
#include "port.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_ENABLE_CPU_CLOCK 5u /* ENABLE | CLKSOURCE = processor clock */
#define SYST_MASK 0x00FFFFFFu

const uint32_t port_counter_mask = SYST_MASK;

void port_counter_start(void) {
    SYST_RVR = SYST_MASK;
    SYST_CVR = 0;
    SYST_CSR = SYST_ENABLE_CPU_CLOCK;
}

uint32_t port_counter(void) {
    return SYST_MASK - SYST_CVR;
}

void port_spin(uint32_t loops) {
    __asm volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(loops) : : "cc");
}

uintptr_t port_stack_pointer(void) {
    uintptr_t sp;
    __asm volatile("mov %0, sp" : "=r"(sp));
    return sp;
}
