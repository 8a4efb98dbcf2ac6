/*
 * startup_cortex_m.c - reset and fault handlers of the bare-metal replay program on a
 * Cortex-M with FPU (the M4F of the MPS2 AN386 board, the M7 of the AN500, as QEMU emulates
 * them). The reset handler grants the FPU (CPACR) before any floating-point instruction
 * can run, copies .data from its load address, clears .bss, opens the semihosting handles
 * of newlib's librdimon and exits with main's status, which ends QEMU. A fault exits with
 * status 3 instead of hanging the emulator.
 */
#include <stdint.h>
#include <stdlib.h>

#define SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)
#define CPACR_CP10_CP11_FULL (0xFu << 20)

extern uint32_t __data_load[], __data_start[], __data_end[], __bss_start[], __bss_end[], __stack_top[];
extern void initialise_monitor_handles(void);
extern int main(void);

void Reset_Handler(void);
void Fault_Handler(void);

typedef void (*handler)(void);

/* Initial stack pointer, then reset, NMI, HardFault, MemManage, BusFault, UsageFault. */
__attribute__((section(".vectors"), used)) static const struct {
    uint32_t *stack_top;
    handler handlers[6];
} vectors = {__stack_top, {Reset_Handler, Fault_Handler, Fault_Handler, Fault_Handler, Fault_Handler, Fault_Handler}};

void Reset_Handler(void) {
    uint32_t *src = __data_load, *dst = __data_start;
    SCB_CPACR |= CPACR_CP10_CP11_FULL;
    __asm volatile("dsb\n\tisb" ::: "memory");
    while (dst < __data_end) *dst++ = *src++;
    for (dst = __bss_start; dst < __bss_end;) *dst++ = 0;
    initialise_monitor_handles();
    exit(main());
}

void Fault_Handler(void) {
    _Exit(3);
}
