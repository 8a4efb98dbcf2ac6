/*
 * main.c - replays the recorded encoder counts through the controller on the target and
 * prints, per sample, what the host comparison needs (semihosting stdout):
 *
 *   calib <instructions> <ticks>       SysTick ticks of a loop of known instruction count
 *   sizes <params> <state> <output>    sizeof the three structs, bytes
 *   stack <bytes>                      high-water mark of sensorless_step (painted stack)
 *   row <k> <status> <mode> <link> <tau0> <tau1> <r0> <r1> <f> <ticks>
 *   done <steps>
 *
 * Reals are the hex bit patterns of casadi_real (exact, no printf float support needed);
 * <ticks> are SysTick ticks spent inside sensorless_step. Pass 1 runs the whole sequence
 * quietly on a painted stack to measure its depth, pass 2 reruns it from a fresh state and
 * prints, so stdio never pollutes either measurement.
 */
#include <inttypes.h>
#include <stdio.h>
#include <string.h>

#include "recording.h"
#include "sensorless_controller.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_ENABLE_CPU_CLOCK 5u /* ENABLE | CLKSOURCE = processor clock */
#define SYST_MASK 0x00FFFFFFu    /* 24-bit down counter */
#define CALIB_LOOPS UINT32_C(1000000) /* two instructions each (subs, bne) */
#define PAINT 0xC5C5C5C5u
#define PAINT_MARGIN 64u         /* bytes left unpainted under the caller's sp */

extern uint32_t __stack_limit[];

static sensorless_state state;
static sensorless_output out;

static uint32_t elapsed(uint32_t start, uint32_t stop) {
    return (start - stop) & SYST_MASK;
}

static void calibrate(void) {
    uint32_t n = CALIB_LOOPS, start = SYST_CVR, stop;
    __asm volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
    stop = SYST_CVR;
    printf("calib %" PRIu32 " %" PRIu32 "\n", UINT32_C(2) * CALIB_LOOPS, elapsed(start, stop));
}

static sensorless_status step(int k, uint32_t *ticks) {
    casadi_real q[SENSORLESS_N];
    uint32_t start;
    sensorless_status st;
    int i;
    for (i = 0; i < SENSORLESS_N; i++) q[i] = (casadi_real)rec_counts[k][i] * rec_quantum[i];
    start = SYST_CVR;
    st = sensorless_step(&state, (double)k * (double)rec_Ts, q, &out);
    *ticks = elapsed(start, SYST_CVR);
    return st;
}

/* Deepest stack use below this function's frame over the whole sequence, bytes. */
static __attribute__((noinline)) uint32_t measure_stack(void) {
    uint32_t *sp, *w, ticks;
    int k;
    __asm volatile("mov %0, sp" : "=r"(sp));
    for (w = __stack_limit; w < sp - PAINT_MARGIN / 4; w++) *(volatile uint32_t *)w = PAINT;
    for (k = 0; k < rec_steps; k++) step(k, &ticks);
    for (w = __stack_limit; *(volatile uint32_t *)w == PAINT; w++) continue;
    return (uint32_t)((char *)sp - (char *)w);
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
    int k, sizes[3];
    SYST_RVR = SYST_MASK;
    SYST_CVR = 0;
    SYST_CSR = SYST_ENABLE_CPU_CLOCK;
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
        put_real(out.tau[0]);
        put_real(out.tau[1]);
        put_real(out.r[0]);
        put_real(out.r[1]);
        put_real(out.f);
        printf(" %" PRIu32 "\n", ticks);
    }
    printf("done %d\n", rec_steps);
    return 0;
}
