/*
 * sensorless_eval.h - evaluate one generated CasADi function with stack work arrays sized by
 * the robot's sizes header. Internal to the controller layer (sensorless_controller.c and
 * sensorless_reaction.c); include after sensorless_controller.h.
 */
#ifndef SENSORLESS_EVAL_H
#define SENSORLESS_EVAL_H

typedef int (*casadi_fn)(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem);

/* Not inlined: the work arrays then live once in eval's own frame instead of once per call site
 * in its caller's (a function that calls several laws would otherwise hold them all at once). */
#if defined(__GNUC__)
__attribute__((noinline))
#endif
static int eval(casadi_fn fn, const casadi_real **arg, casadi_real **res) {
    casadi_int iw[SENSORLESS_SZ_IW > 0 ? SENSORLESS_SZ_IW : 1];
    casadi_real w[SENSORLESS_SZ_W > 0 ? SENSORLESS_SZ_W : 1];
    return fn(arg, res, iw, w, 0);
}

#endif
