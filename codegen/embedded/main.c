/*
 * main.c - replays the recorded encoder counts through the controller on the target and
 * prints, per sample, what the host comparison needs (semihosting stdout):
 *
 *   calib <instructions> <ticks>       counter ticks of a loop of known instruction count
 *   sizes <params> <state> <output>    sizeof the three structs, bytes
 *   stack <bytes>                      high-water mark of sensorless_step (painted stack)
 *   row <k> <status> <mode> <link> <tau[0..n-1]> <r[0..n-1]> <f> <ticks>
 *   done <steps>
 *
 * Reals are the hex bit patterns of casadi_real (exact, no printf float support needed);
 * <ticks> are counter ticks spent inside sensorless_step (the counter is the target's, see
 * port.h). Pass 1 runs the whole sequence quietly on a painted stack to measure its depth,
 * pass 2 reruns it from a fresh state and prints, so stdio never pollutes either measurement.
 * Nothing here is specific to an architecture or a robot.
 */
#include <inttypes.h>
#include <stdio.h>
#include <string.h>

#include "port.h"
#include "recording.h"
#include "sensorless_controller.h"

#define CALIB_LOOPS UINT32_C(1000000) /* two instructions each (port_spin) */
#define PAINT 0xC5C5C5C5u
#define PAINT_MARGIN 64u         /* bytes left unpainted under the caller's sp */

extern uint32_t __stack_limit[];

static sensorless_state state;
static sensorless_output out;
static uintptr_t step_sp;

static uint32_t elapsed(uint32_t start) {
    return (port_counter() - start) & port_counter_mask;
}

static void calibrate(void) {
    uint32_t start = port_counter();
    port_spin(CALIB_LOOPS);
    printf("calib %" PRIu32 " %" PRIu32 "\n", UINT32_C(2) * CALIB_LOOPS, elapsed(start));
}

/* Only sensorless_step between the two counter reads: its arguments are computed by the
 * caller (noinline), so the compiler cannot move the time's arithmetic (soft-float on some
 * targets) into the timed window. step_sp is the stack pointer sensorless_step starts from. */
static __attribute__((noinline)) sensorless_status timed_step(double t, const casadi_real *q, uint32_t *ticks) {
    uint32_t start;
    step_sp = port_stack_pointer();
    start = port_counter();
    sensorless_status st = sensorless_step(&state, t, q, &out);
    *ticks = elapsed(start);
    return st;
}

static sensorless_status step(int k, uint32_t *ticks) {
    casadi_real q[SENSORLESS_N];
    int i;
    for (i = 0; i < SENSORLESS_N; i++) q[i] = (casadi_real)rec_counts[k][i] * rec_quantum[i];
    return timed_step((double)k * (double)rec_Ts, q, ticks);
}

/* Deepest stack use of sensorless_step (libm and soft-float included) over the whole
 * sequence, bytes: from the stack pointer it is called with down to the lowest word written. */
static __attribute__((noinline)) uint32_t measure_stack(void) {
    uint32_t *sp = (uint32_t *)port_stack_pointer(), *w, ticks;
    int k;
    for (w = __stack_limit; w < sp - PAINT_MARGIN / 4; w++) *(volatile uint32_t *)w = PAINT;
    for (k = 0; k < rec_steps; k++) step(k, &ticks);
    for (w = __stack_limit; *(volatile uint32_t *)w == PAINT; w++) continue;
    return (uint32_t)(step_sp - (uintptr_t)w);
}

static void put_real(casadi_real x) {
    uint32_t words[sizeof(casadi_real) / 4];
    int i;
    memcpy(words, &x, sizeof x);
    putchar(' ');
    for (i = (int)(sizeof words / 4) - 1; i >= 0; i--) printf("%08" PRIx32, words[i]);
}

static int init(void) {
    char msg[96];
    sensorless_status st = sensorless_init(&state, &rec_params, msg, (int)sizeof msg);
    if (st != SENSORLESS_OK) printf("error init: %s: %s\n", sensorless_status_text(st), msg);
    return st != SENSORLESS_OK;
}

int main(void) {
    uint32_t stack, ticks;
    int k, i, sizes[3];
    port_counter_start();
    calibrate();
    sensorless_struct_sizes(sizes);
    printf("sizes %d %d %d\n", sizes[0], sizes[1], sizes[2]);
    if (init()) return 1;
    stack = measure_stack();
    printf("stack %" PRIu32 "\n", stack);
    if (init()) return 1;
    for (k = 0; k < rec_steps; k++) {
        sensorless_status st = step(k, &ticks);
        printf("row %d %d %d %d", k, (int)st, out.mode, out.detected_link);
        for (i = 0; i < SENSORLESS_N; i++) put_real(out.tau[i]);
        for (i = 0; i < SENSORLESS_N; i++) put_real(out.r[i]);
        put_real(out.f);
        printf(" %" PRIu32 "\n", ticks);
    }
    printf("done %d\n", rec_steps);
    return 0;
}
