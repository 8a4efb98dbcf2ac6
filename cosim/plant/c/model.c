/* The plant model of one planar robot: switch-based get/set over the generated variable
 * lists, parameter checks, the right-hand side of eq. (1) with the contact torque of eq. (2),
 * fixed-step RK4, the encoder model and the contact outputs.
 *
 * All dynamics come from the robot's generated/<robot>_model.c (CasADi, parametric in theta),
 * bound by the build's plant_variables.h (PLANT_FN(f) -> <robot>_f, PLANT_N joints):
 * plant_ddq solves M ddq = tau + tau_c - c - g - tau_f (joint friction tau_f, a payload at
 * the tip), contact gives tau_c = J_c^T n F per obstacle, energy the total energy, and rk4
 * is one whole RK4 substep of both with one obstacle (the substep taken whenever at most one
 * obstacle is present; with more, every stage calls plant_ddq and contact). Nothing
 * of the model is retyped here. The engine-neutral part (modes, parameter rules, get/set, FMU
 * state) is plant_core.c; this file implements its engine hooks (model.h). */
#include "model.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#define N PLANT_N
#define NX (2 * PLANT_N) /* state x = [q, dq] */
/* At most this many RK4 substeps per doStep (~0.5 s of CPU): a huge step size, or a tiny
 * integration_step, is refused instead of hanging the master. */
#define MAX_SUBSTEPS 1e6

/* The generated functions need no integer work and at most these real work arrays; +1 keeps
 * the arrays non-empty when CasADi needs none (zero-length arrays are not C99). */
#define WORK(f) (PLANT_FN(f##_SZ_W) + 1)

/* ---- physics ------------------------------------------------------------------------- */

/* Present when it has a radius and, with t_end > 0, before t_end (judged at the start of each step
 * and at each communication point: a scenario's short-lived contact). */
static int obstacle_present(const PlantValues *v, int k) {
    return v->obstacle[k].radius > 0 && !(v->obstacle[k].t_end > 0 && v->time >= v->obstacle[k].t_end);
}

/* Contact of every link with obstacle k at (q, dq): tau_c (N m) and per link force (N), point (m). */
static void contact(const PlantValues *v, int k, const double theta[], const double q[], const double dq[],
                    double tau_c[], double force[], double x[], double y[]) {
    const double obstacle[] = PLANT_OBSTACLE(&v->obstacle[k]);
    const casadi_real *arg[PLANT_FN(contact_SZ_ARG)] = {q, dq, theta, obstacle};
    casadi_real *res[PLANT_FN(contact_SZ_RES)] = {tau_c, force, x, y, NULL};
    casadi_real w[WORK(contact)];
    /* CasADi SX functions cannot fail once their work arrays are given; the status is always 0. */
    (void)PLANT_FN(contact)(arg, res, NULL, w, 0);
}

/* dx/dt of x = [q, dq]: eq. (1) with the commanded torque plus the contact torques of eq. (2). */
static void derivatives(const PlantValues *v, const double theta[], const double x[], double dx[]) {
    double tau[N], tau_c[N];
    const double friction[] = PLANT_FRICTION(v);
    const casadi_real *arg[PLANT_FN(plant_ddq_SZ_ARG)] = {x, x + N, tau, theta, friction, &v->payload};
    casadi_real *res[PLANT_FN(plant_ddq_SZ_RES)] = {dx + N};
    casadi_real w[WORK(plant_ddq)];
    int i, k;
    memcpy(tau, v->tau, sizeof tau);
    for (k = 0; k < PLANT_N_OBSTACLES; k++) {
        if (!obstacle_present(v, k)) continue;
        contact(v, k, theta, x, x + N, tau_c, NULL, NULL, NULL);
        for (i = 0; i < N; i++) tau[i] += tau_c[i];
    }
    (void)PLANT_FN(plant_ddq)(arg, res, NULL, w, 0);
    memcpy(dx, x + N, N * sizeof(double));
}

static void rk4(const PlantValues *v, const double theta[], double x[], double dt) {
    double k1[NX], k2[NX], k3[NX], k4[NX], xt[NX];
    int i;
    derivatives(v, theta, x, k1);
    for (i = 0; i < NX; i++) xt[i] = x[i] + 0.5 * dt * k1[i];
    derivatives(v, theta, xt, k2);
    for (i = 0; i < NX; i++) xt[i] = x[i] + 0.5 * dt * k2[i];
    derivatives(v, theta, xt, k3);
    for (i = 0; i < NX; i++) xt[i] = x[i] + dt * k3[i];
    derivatives(v, theta, xt, k4);
    for (i = 0; i < NX; i++) x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

/* Built with -DPLANT_PER_STAGE every substep is rk4() (the former substep, each stage its own calls of
 * the generated dynamics and contact: the benchmark's comparison). */
#ifdef PLANT_PER_STAGE
#define FUSED_SUBSTEP 0
#else
#define FUSED_SUBSTEP 1
#endif

/* The one obstacle present at this step (its index), -1 when none is, -2 when several are. */
static int single_obstacle(const PlantValues *v) {
    int k, found = -1;
    for (k = 0; k < PLANT_N_OBSTACLES; k++) {
        if (!obstacle_present(v, k)) continue;
        if (found >= 0) return -2;
        found = k;
    }
    return found;
}

/* No obstacle: a circle of radius 0 at the origin without stiffness, whose contact torque is 0 exactly. */
static const double no_obstacle[PLANT_OBSTACLE_SIZE];

/* One RK4 substep of dt with at most one obstacle present (index k, -1: none, no_obstacle): the
 * generated <robot>_rk4, the substep as one function; the same operations in the same order as rk4(). */
static void rk4_fused(const PlantValues *v, const double theta[], int k, double x[], double dt) {
    const double friction[] = PLANT_FRICTION(v);
    const double obstacle[] = PLANT_OBSTACLE(&v->obstacle[k < 0 ? 0 : k]);
    double next[NX];
    const casadi_real *arg[PLANT_FN(rk4_SZ_ARG)] = {x, v->tau, theta, friction, &v->payload,
                                                    k < 0 ? no_obstacle : obstacle, &dt};
    casadi_real *res[PLANT_FN(rk4_SZ_RES)] = {next};
    casadi_real w[WORK(rk4)];
    (void)PLANT_FN(rk4)(arg, res, NULL, w, 0); /* cannot fail, as contact() */
    memcpy(x, next, sizeof next);
}

static int finite_state(const double x[]) {
    int i;
    for (i = 0; i < NX; i++)
        if (!isfinite(x[i])) return 0;
    return 1;
}

/* Outputs from the state: encoder readings, the contact with the largest force, the energy. */
static void update_outputs(PlantValues *v) {
    const double theta[] = PLANT_THETA(v);
    const casadi_real *arg[PLANT_FN(energy_SZ_ARG)] = {v->q, v->dq, theta, &v->payload};
    casadi_real *res[PLANT_FN(energy_SZ_RES)] = {&v->energy};
    casadi_real w[WORK(energy)];
    double tau_c[N], force[N], x[N], y[N];
    int i, k;
    for (i = 0; i < N; i++) {
        v->q_meas[i] = plant_quantise(v->q[i], v->encoder_resolution[i]);
        v->tau_contact[i] = 0;
    }
    v->contact.active = false;
    v->contact.link = 0;
    v->contact.force = v->contact.x = v->contact.y = v->contact.angle = 0;
    for (k = 0; k < PLANT_N_OBSTACLES; k++) {
        if (!obstacle_present(v, k)) continue;
        contact(v, k, theta, v->q, v->dq, tau_c, force, x, y);
        for (i = 0; i < N; i++) {
            v->tau_contact[i] += tau_c[i];
            if (force[i] > v->contact.force) {
                v->contact.active = true;
                v->contact.link = i + 1;
                v->contact.force = force[i];
                v->contact.x = x[i];
                v->contact.y = y[i];
                v->contact.angle = atan2(y[i] - v->obstacle[k].center_y, x[i] - v->obstacle[k].center_x);
            }
        }
    }
    (void)PLANT_FN(energy)(arg, res, NULL, w, 0);
}

/* In Initialization Mode the state follows the start parameters, so outputs can be read early. */
static void follow_start(PlantValues *v) {
    memcpy(v->q, v->q_start, sizeof v->q);
    memcpy(v->dq, v->dq_start, sizeof v->dq);
    update_outputs(v);
}

/* ---- engine hooks (model.h) ----------------------------------------------------------- */

PlantStatus engine_init(Plant *p, const char *resources) {
    (void)p, (void)resources; /* the model is compiled in: no resources, no data of its own */
    return PLANT_OK;
}

void engine_free(Plant *p) { (void)p; }

PlantStatus engine_start(Plant *p) {
    follow_start(&p->v);
    return PLANT_OK;
}

void engine_follow_start(Plant *p) { follow_start(&p->v); }

/* The state is all in the values (q, dq, time): nothing more to save. */
PlantStatus engine_save(Plant *p, double state[]) {
    (void)p, (void)state;
    return PLANT_OK;
}

PlantStatus engine_restore(Plant *p, const double state[]) {
    (void)p, (void)state;
    return PLANT_OK;
}

PlantStatus engine_step(Plant *p, double t, double h) {
    PlantValues *v = &p->v;
    double theta[] = PLANT_THETA(v);
    double x[NX], dt = v->integration_step;
    size_t k, n;
    int single = FUSED_SUBSTEP ? single_obstacle(v) : -2; /* presence is judged at the start of the step */
    if (!(dt > 0) || !isfinite(dt)) /* only a restored or deserialized state can bring this */
        return plant_error(p, "doStep: Variable integration_step must be > 0, got %g", dt);
    if (!(h / dt <= MAX_SUBSTEPS))
        return plant_error(p, "doStep: the communication step size %g s needs more than %.0f substeps of "
                           "integration_step %g s; take smaller steps", h, MAX_SUBSTEPS, dt);
    memcpy(x, v->q, sizeof v->q);
    memcpy(x + N, v->dq, sizeof v->dq);
    /* Whole substeps of dt and a shorter last one; the tolerance stops rounding of h / dt
     * from adding a needless tiny substep. */
    n = (size_t)ceil(h / dt * (1 - 1e-12));
    if (n < 1) n = 1;
    for (k = 0; k < n; k++) {
        double sub = k + 1 < n ? dt : h - (double)(n - 1) * dt;
        if (single >= -1)
            rk4_fused(v, theta, single, x, sub);
        else
            rk4(v, theta, x, sub);
        if (!finite_state(x)) {
            p->mode = PLANT_FAILED;
            return plant_error(p, "doStep: the state is not finite at t = %.9g s (substep %u of %u from t = %.9g s)",
                               t + (double)(k + 1) * dt, (unsigned)(k + 1), (unsigned)n, t);
        }
    }
    memcpy(v->q, x, sizeof v->q);
    memcpy(v->dq, x + N, sizeof v->dq);
    v->time = t + h;
    update_outputs(v);
    return PLANT_OK;
}

