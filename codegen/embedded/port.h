/*
 * port.h - what the replay program needs from the processor, one implementation per
 * architecture (port_<arch>.c): a free-running counter to time sensorless_step, a loop of
 * known instruction count to calibrate it, and the stack pointer to measure stack depth.
 */
#ifndef PORT_H
#define PORT_H

#include <stdint.h>

/* Start the counter; after this port_counter() counts up, modulo PORT_COUNTER_MASK + 1. */
void port_counter_start(void);
uint32_t port_counter(void);
extern const uint32_t port_counter_mask;

/* Execute exactly 2 * loops instructions (loops > 0). */
void port_spin(uint32_t loops);

/* The caller's stack pointer (a leaf without a frame of its own). */
uintptr_t port_stack_pointer(void);

#endif
