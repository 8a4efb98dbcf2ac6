/*
 * fmu_bench.c - time an FMI 3.0 co-simulation FMU's set + doStep + get from C, through dlopen.
 *
 * Usage: fmu_bench BINARY INSTANTIATION_TOKEN RESOURCES INPUT REPEATS
 * INPUT (text, written by cosim/bench/plant.py):
 *   line 1: Ts n_params n_in n_real_out n_steps
 *   n_params lines "kind vr value" (kind r = Float64, i = Int32, b = Boolean),
 *   one line of n_in input value references, one of n_real_out output value references,
 *   then n_steps lines of n_in input values (the torques of a recorded run, replayed).
 * Each repeat resets the instance, sets the parameters, initialises and replays all steps;
 * per step: fmi3SetFloat64 (inputs), fmi3DoStep (Ts), fmi3GetFloat64 (outputs). Prints one
 * JSON line with ns per step for the whole step and for doStep alone, per repeat.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

typedef void *inst_t;
typedef void (*log_fn)(void *, int, const char *, const char *);
typedef inst_t (*instantiate_fn)(const char *, const char *, const char *, bool, bool, bool, bool, const uint32_t *,
                                 size_t, void *, log_fn, void *);
typedef int (*enter_init_fn)(inst_t, bool, double, double, bool, double);
typedef int (*inst_fn)(inst_t);
typedef void (*free_fn)(inst_t);
typedef int (*set_f64_fn)(inst_t, const uint32_t *, size_t, const double *, size_t);
typedef int (*get_f64_fn)(inst_t, const uint32_t *, size_t, double *, size_t);
typedef int (*set_i32_fn)(inst_t, const uint32_t *, size_t, const int32_t *, size_t);
typedef int (*set_bool_fn)(inst_t, const uint32_t *, size_t, const bool *, size_t);
typedef int (*do_step_fn)(inst_t, double, double, bool, bool *, bool *, bool *, double *);

static void logger(void *env, int status, const char *category, const char *message) {
    (void)env;
    if (status > 1) fprintf(stderr, "fmu [%s] %s\n", category, message);
}

static double now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

#define SYM(var, type, name)                                              \
    type var;                                                             \
    *(void **)(&var) = dlsym(lib, name);                                  \
    if (!var) {                                                           \
        fprintf(stderr, "fmu_bench: %s missing\n", name);                 \
        return 1;                                                         \
    }

int main(int argc, char **argv) {
    FILE *f;
    double Ts, *in, *out, *pval;
    int np, nin, nout, r, repeats;
    long n, k;
    uint32_t *pvr, vin[16], vout[64];
    char *pkind;
    void *lib;
    inst_t inst;
    if (argc != 6) {
        fprintf(stderr, "usage: %s BINARY TOKEN RESOURCES INPUT REPEATS\n", argv[0]);
        return 2;
    }
    repeats = atoi(argv[5]);
    f = fopen(argv[4], "r");
    if (!f || fscanf(f, "%lf %d %d %d %ld", &Ts, &np, &nin, &nout, &n) != 5 || nin > 16 || nout > 64) return 1;
    pvr = malloc(sizeof *pvr * (size_t)np);
    pval = malloc(sizeof *pval * (size_t)np);
    pkind = malloc((size_t)np);
    in = malloc(sizeof *in * (size_t)nin * (size_t)n);
    out = malloc(sizeof *out * (size_t)nout);
    for (k = 0; k < np; k++)
        if (fscanf(f, " %c %u %lf", &pkind[k], &pvr[k], &pval[k]) != 3) return 1;
    for (k = 0; k < nin; k++)
        if (fscanf(f, "%u", &vin[k]) != 1) return 1;
    for (k = 0; k < nout; k++)
        if (fscanf(f, "%u", &vout[k]) != 1) return 1;
    for (k = 0; k < n * nin; k++)
        if (fscanf(f, "%lf", &in[k]) != 1) return 1;
    fclose(f);
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "fmu_bench: %s\n", dlerror());
        return 1;
    }
    {
        SYM(instantiate, instantiate_fn, "fmi3InstantiateCoSimulation")
        SYM(enter_init, enter_init_fn, "fmi3EnterInitializationMode")
        SYM(exit_init, inst_fn, "fmi3ExitInitializationMode")
        SYM(reset, inst_fn, "fmi3Reset")
        SYM(terminate, inst_fn, "fmi3Terminate")
        SYM(free_instance, free_fn, "fmi3FreeInstance")
        SYM(set_f64, set_f64_fn, "fmi3SetFloat64")
        SYM(get_f64, get_f64_fn, "fmi3GetFloat64")
        SYM(set_i32, set_i32_fn, "fmi3SetInt32")
        SYM(set_bool, set_bool_fn, "fmi3SetBoolean")
        SYM(do_step, do_step_fn, "fmi3DoStep")
        inst = instantiate("bench", argv[2], argv[3], false, false, false, false, NULL, 0, NULL, logger, NULL);
        if (!inst) return 1;
        printf("{\"ns_per_step\": [");
        for (r = 0; r < repeats; r++) {
            double start, stop, in_step = 0, t0;
            bool ev, term, early;
            double last;
            int fail = 0;
            if (r) fail |= reset(inst) > 1;
            for (k = 0; k < np; k++) {
                if (pkind[k] == 'r') fail |= set_f64(inst, &pvr[k], 1, &pval[k], 1) > 1;
                else if (pkind[k] == 'i') {
                    int32_t v = (int32_t)pval[k];
                    fail |= set_i32(inst, &pvr[k], 1, &v, 1) > 1;
                } else {
                    bool v = pval[k] != 0;
                    fail |= set_bool(inst, &pvr[k], 1, &v, 1) > 1;
                }
            }
            fail |= enter_init(inst, false, 0, 0, false, 0) > 1;
            fail |= exit_init(inst) > 1;
            if (fail) return 1;
            start = now_ns();
            for (k = 0; k < n; k++) {
                fail |= get_f64(inst, vout, (size_t)nout, out, (size_t)nout) > 1;
                fail |= set_f64(inst, vin, (size_t)nin, &in[k * nin], (size_t)nin) > 1;
                t0 = now_ns();
                fail |= do_step(inst, (double)k * Ts, Ts, true, &ev, &term, &early, &last) > 1;
                in_step += now_ns() - t0;
            }
            stop = now_ns();
            if (fail) {
                fprintf(stderr, "fmu_bench: an FMI call failed\n");
                return 1;
            }
            printf("%s[%.3f, %.3f]", r ? ", " : "", (stop - start) / (double)n, in_step / (double)n);
        }
        printf("], \"final_outputs\": [");
        for (k = 0; k < nout; k++) printf("%s%.17g", k ? ", " : "", out[k]);
        printf("]}\n");
        terminate(inst);
        free_instance(inst);
    }
    return 0;
}
