/*
 * cosim_kernel.c - the co-simulation master's inner loop in C, over the standard FMI calls.
 *
 * The Python master (cosim/master.py) sets everything up through fmpy and the controller
 * binding, then hands this loop the FMU's own FMI function pointers (FMI 2.0 or 3.0), the
 * controller's sensorless_step and the buffers of the run; one call runs a block of control
 * steps. Per step k, exactly what the Python loop does: get the selected outputs (one get
 * call per variable type), check they are finite, call the controller with t = k Ts and
 * q_meas, record its output, set tau (+ noise) and doStep by Ts. So any co-simulation FMU
 * works as before; only the Python per-step overhead goes away. It stops at the first
 * failure and says where, and the Python side raises the same errors as its own loop.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "fmi2FunctionTypes.h" /* the standard's headers, shipped with fmpy (fmpy/c-code) */
#include "fmi3FunctionTypes.h"
#include "sensorless_controller.h"

#define KERNEL_API __attribute__((visibility("default")))

typedef int (*ctl_step_fn)(sensorless_state *, double, const double *, sensorless_output *);

/* Function pointers travel as one generic type; each is cast back to its FMI signature. */
typedef void (*any_fn)(void);

#define MAX_VARS 64
/* FMI status above fmiWarning is a failure, as fmpy treats it. */
#define FMI_FAILED(st) ((st) > 1)

/* Everything the loop needs; filled once by cosim/kernel.py (layout mirrored there). */
typedef struct {
    int fmi3;
    int n_in, n_real, n_int, n_bool, n_out;
    void *instance;
    any_fn set_real, do_step, get_real, get_int, get_bool;
    uint32_t vr_in[MAX_VARS], vr_real[MAX_VARS], vr_int[MAX_VARS], vr_bool[MAX_VARS];
    int pos_real[MAX_VARS], pos_int[MAX_VARS], pos_bool[MAX_VARS]; /* column of each output in a row */
    any_fn ctl_step;
    sensorless_state *ctl_state;
    double Ts;         /* s */
    const double *noise; /* n_in values per step added to tau, or NULL */
} cosim_plan;

enum { K_OK = 0, K_NONFINITE = 1, K_CONTROLLER = 2, K_GET = 3, K_SET = 4, K_DOSTEP = 5, K_BAD_PLAN = 6 };

typedef struct {
    long k;          /* first step not completed (== k1 when the block ran through) */
    int code;        /* K_* */
    int status;      /* controller status of step k (K_CONTROLLER) */
    int failed_call; /* which get call failed: 0 real, 1 int, 2 bool (K_GET) */
    long degenerate; /* steps with SENSORLESS_ERR_DEGENERATE in this block */
} cosim_report;

static int get_outputs(const cosim_plan *p, double *row, int *failed) {
    double real[MAX_VARS];
    int i, st;
    if (p->n_real) {
        st = p->fmi3 ? ((fmi3GetFloat64TYPE *)p->get_real)(p->instance, p->vr_real, (size_t)p->n_real, real, (size_t)p->n_real)
                     : ((fmi2GetRealTYPE *)p->get_real)(p->instance, p->vr_real, (size_t)p->n_real, real);
        if (FMI_FAILED(st)) { *failed = 0; return 1; }
        for (i = 0; i < p->n_real; i++) row[p->pos_real[i]] = real[i];
    }
    if (p->n_int) {
        fmi3Int32 i3[MAX_VARS];
        fmi2Integer i2[MAX_VARS];
        st = p->fmi3 ? ((fmi3GetInt32TYPE *)p->get_int)(p->instance, p->vr_int, (size_t)p->n_int, i3, (size_t)p->n_int)
                     : ((fmi2GetIntegerTYPE *)p->get_int)(p->instance, p->vr_int, (size_t)p->n_int, i2);
        if (FMI_FAILED(st)) { *failed = 1; return 1; }
        for (i = 0; i < p->n_int; i++) row[p->pos_int[i]] = p->fmi3 ? (double)i3[i] : (double)i2[i];
    }
    if (p->n_bool) {
        fmi3Boolean b3[MAX_VARS];
        fmi2Boolean b2[MAX_VARS];
        st = p->fmi3 ? ((fmi3GetBooleanTYPE *)p->get_bool)(p->instance, p->vr_bool, (size_t)p->n_bool, b3, (size_t)p->n_bool)
                     : ((fmi2GetBooleanTYPE *)p->get_bool)(p->instance, p->vr_bool, (size_t)p->n_bool, b2);
        if (FMI_FAILED(st)) { *failed = 2; return 1; }
        for (i = 0; i < p->n_bool; i++) row[p->pos_bool[i]] = p->fmi3 ? (double)b3[i] : (double)b2[i];
    }
    return 0;
}

static int set_and_step(const cosim_plan *p, double t, const double *tau, int *which) {
    int st;
    if (p->fmi3) {
        fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
        fmi3Float64 last = t;
        st = ((fmi3SetFloat64TYPE *)p->set_real)(p->instance, p->vr_in, (size_t)p->n_in, tau, (size_t)p->n_in);
        if (FMI_FAILED(st)) { *which = K_SET; return 1; }
        st = ((fmi3DoStepTYPE *)p->do_step)(p->instance, t, p->Ts, fmi3True, &event, &terminate, &early, &last);
    } else {
        st = ((fmi2SetRealTYPE *)p->set_real)(p->instance, p->vr_in, (size_t)p->n_in, tau);
        if (FMI_FAILED(st)) { *which = K_SET; return 1; }
        st = ((fmi2DoStepTYPE *)p->do_step)(p->instance, t, p->Ts, fmi2True);
    }
    if (FMI_FAILED(st)) { *which = K_DOSTEP; return 1; }
    return 0;
}

/* Run steps k0 <= k < k1 of a run whose final step (no doStep after it) is `last`.
 * raw_plant holds n_out doubles per step, raw_ctl one sensorless_output per step. */
KERNEL_API int cosim_run_block(const cosim_plan *p, long k0, long k1, long last, double *raw_plant,
                               sensorless_output *raw_ctl, cosim_report *rep) {
    long k;
    int i;
    ctl_step_fn step = (ctl_step_fn)p->ctl_step;
    memset(rep, 0, sizeof *rep);
    if (p->n_in > SENSORLESS_N || p->n_out > MAX_VARS || p->n_out < SENSORLESS_N) {
        rep->code = K_BAD_PLAN;
        return rep->code;
    }
    for (k = k0; k < k1; k++) {
        double t = (double)k * p->Ts;
        double *row = raw_plant + (size_t)k * (size_t)p->n_out;
        double tau[SENSORLESS_N];
        int st;
        rep->k = k;
        if (get_outputs(p, row, &rep->failed_call)) { rep->code = K_GET; return rep->code; }
        for (i = 0; i < p->n_out; i++)
            if (!isfinite(row[i])) { rep->code = K_NONFINITE; return rep->code; }
        st = step(p->ctl_state, t, row, &raw_ctl[k]);
        if (st != SENSORLESS_OK && st != SENSORLESS_ERR_DEGENERATE) {
            rep->code = K_CONTROLLER;
            rep->status = st;
            return rep->code;
        }
        rep->degenerate += st == SENSORLESS_ERR_DEGENERATE;
        if (k == last) continue;
        for (i = 0; i < p->n_in; i++)
            tau[i] = p->noise ? raw_ctl[k].tau[i] + p->noise[(size_t)k * (size_t)p->n_in + (size_t)i] : raw_ctl[k].tau[i];
        if (set_and_step(p, t, tau, &rep->code)) return rep->code;
    }
    rep->k = k1;
    return K_OK;
}

/* sizeof the plan and the report, so the binding can check its mirror of them. */
KERNEL_API int cosim_kernel_sizes(int sizes[3]) {
    sizes[0] = (int)sizeof(cosim_plan);
    sizes[1] = (int)sizeof(cosim_report);
    sizes[2] = (int)sizeof(sensorless_output);
    return 0;
}
