/*
 * port_riscv.c - the replay program's counter on RISC-V: the minstret CSR (instructions
 * retired, read in machine mode). QEMU derives it from its instruction count when run with
 * -icount, so one tick is one instruction.
 */
#include "port.h"

const uint32_t port_counter_mask = UINT32_MAX;

void port_counter_start(void) {
}

uint32_t port_counter(void) {
    uint32_t n;
    __asm volatile("csrr %0, minstret" : "=r"(n));
    return n;
}

void port_spin(uint32_t loops) {
    __asm volatile("1: addi %0, %0, -1\n\tbnez %0, 1b" : "+r"(loops));
}

uintptr_t port_stack_pointer(void) {
    uintptr_t sp;
    __asm volatile("mv %0, sp" : "=r"(sp));
    return sp;
}
