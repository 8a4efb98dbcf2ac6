/*
 * controller_bench.c - time sensorless_step, the controller's whole per-sample work, in C.
 *
 * Usage: controller_bench INPUT STEPS REPEATS
 * INPUT (binary, written by cosim/bench/controller.py): int32 window, double t0, the
 * sensorless_state snapshot at t0, then window pairs of encoder readings q_meas (rad).
 * Each repeat runs STEPS calls, replaying the window from the snapshot over and over (the
 * state is restored at every wrap; a memcpy per window). Prints one JSON line: ns per step
 * of every repeat, and tau after the first window (the caller checks it against ctypes).
 */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "sensorless_controller.h"

/* The thread's CPU time: a shared machine's other processes preempting this one do not count (two
 * readings per repeat, so the clock's own cost, a system call, is spread over STEPS steps). */
static double now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

int main(int argc, char **argv) {
    FILE *f;
    int window, r, repeats;
    long steps, k;
    double t0, *q, first_tau[SENSORLESS_N] = {0};
    sensorless_state snap, s;
    sensorless_output out;
    unsigned bad = 0;
    volatile double sink = 0;
    if (argc != 4) {
        fprintf(stderr, "usage: %s INPUT STEPS REPEATS\n", argv[0]);
        return 2;
    }
    steps = atol(argv[2]);
    repeats = atoi(argv[3]);
    f = fopen(argv[1], "rb");
    if (!f || fread(&window, sizeof window, 1, f) != 1 || fread(&t0, sizeof t0, 1, f) != 1 ||
        fread(&snap, sizeof snap, 1, f) != 1 || window <= 0) {
        fprintf(stderr, "%s: cannot read %s\n", argv[0], argv[1]);
        return 1;
    }
    q = malloc(sizeof(double) * SENSORLESS_N * (size_t)window);
    if (!q || fread(q, sizeof(double) * SENSORLESS_N, (size_t)window, f) != (size_t)window) {
        fprintf(stderr, "%s: short input\n", argv[0]);
        return 1;
    }
    fclose(f);
    printf("{\"ns_per_step\": [");
    for (r = 0; r < repeats; r++) {
        double start, stop;
        int j = 0;
        s = snap;
        start = now_ns();
        for (k = 0; k < steps; k++) {
            int st = sensorless_step(&s, t0 + (double)j * snap.p.Ts, &q[SENSORLESS_N * j], &out);
            bad += st != SENSORLESS_OK;
            sink += out.tau[0];
            if (r == 0 && k == window - 1) memcpy(first_tau, out.tau, sizeof first_tau);
            if (++j == window) {
                j = 0;
                s = snap;
            }
        }
        stop = now_ns();
        printf("%s%.3f", r ? ", " : "", (stop - start) / (double)steps);
    }
    printf("], \"bad_status\": %u, \"tau_after_window\": [", bad);
    for (k = 0; k < SENSORLESS_N; k++) printf("%s%.17g", k ? ", " : "", first_tau[k]);
    printf("], \"mode\": %d}\n", s.mode);
    free(q);
    return sink == 12345.678 ? 3 : 0; /* keeps the loop's result alive */
}
