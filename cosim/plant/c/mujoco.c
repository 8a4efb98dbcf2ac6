/* The MuJoCo engine of the plant FMU: the engine hooks of model.h over MuJoCo's C API.
 *
 * The robot's MJCF (cosim/plant/mjcf.py, in the FMU's resources/) is parsed into an mjSpec
 * when initialization ends; the parameters are written into it (a planar arm's links, the
 * obstacles' shape and pose, the links' capsule radius, the payload, the joints' friction
 * (friction_viscous as MuJoCo's damping, friction_coulomb as its frictionloss), gravity, timestep, integrator) and it is compiled, so every quantity MuJoCo
 * derives (subtree masses, bounding volumes, invweight0) follows the parameters. Absent
 * obstacle slots and their contact pairs are deleted before compiling. Each contact pair then
 * gets solref = (-k, -b), solimp = (d, d, ...) (d = contact_impedance) with k and b such that
 * MuJoCo's contact force is K_c * depth + D_c * depth rate (contact_solref).
 *
 * A doStep runs mj_step as often as the communication step needs (the last one shorter) and
 * one mj_forward at the end, so the outputs (contacts, J^T F) belong to the state at t + h.
 * MuJoCo's warning counters are read after every mj_step: a bad qpos/qvel/qacc (MuJoCo's
 * automatic reset is disabled) or a non-finite state is an error, others are logged as FMI
 * warnings. MuJoCo's global error and warning handlers are not touched (they belong to the
 * process, which may hold other MuJoCo users; bad parameters are refused here before MuJoCo
 * sees them, and its own printing is kept quiet by the counters: quiet). The chain is found
 * by name (PLANT_BODIES, PLANT_JOINTS, PLANT_GEOMS of plant_variables.h), so nothing of the
 * robot is typed here. */
#include "model.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mujoco.h>

#define N PLANT_N
#define MAX_SUBSTEPS 1e6 /* per doStep, as model.c */
#define CONTACT_WIDTH 1e-3 /* m: solimp width (unused while dmin = dmax) */

static const char *const BODIES[N] = PLANT_BODIES;
static const char *const JOINTS[N] = PLANT_JOINTS;
static const char *const GEOMS[N] = PLANT_GEOMS;

typedef struct {
    char *mjcf;                   /* path of the MJCF in the resources folder */
    mjModel *m;
    mjData *d;
    PlantValues compiled_for;     /* the parameters m was compiled from */
    int body[N], qpos[N], dof[N]; /* chain index -> body id, qpos and dof address */
    int obstacle[PLANT_N_OBSTACLES]; /* geom id of each obstacle, -1 when absent */
    int warnings[mjNWARNING];     /* warning counts already logged */
} Engine;

#define ENGINE(p) ((Engine *)(p)->engine)

static const char *warning_name(int w) {
    switch (w) {
    case mjWARN_INERTIA: return "singular inertia matrix (mjWARN_INERTIA)";
    case mjWARN_CONTACTFULL: return "contact buffer full, contacts dropped (mjWARN_CONTACTFULL)";
    case mjWARN_CNSTRFULL: return "constraint buffer full (mjWARN_CNSTRFULL)";
    case mjWARN_BADQPOS: return "bad number in qpos (mjWARN_BADQPOS)";
    case mjWARN_BADQVEL: return "bad number in qvel (mjWARN_BADQVEL)";
    case mjWARN_BADQACC: return "bad number in qacc (mjWARN_BADQACC)";
    default: return "MuJoCo warning";
    }
}

/* ---- the obstacles ----------------------------------------------------------------------- */

static int present(const PlantValues *v, int k) {
    return v->obstacle[k].shape == 2 ? v->obstacle[k].half_size_x > 0 : v->obstacle[k].radius > 0;
}

/* Quaternion (w, x, y, z) of a rotation vector (rad). */
static void rotation_quat(const double r[3], double quat[4]) {
    double angle = sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]), s;
    int i;
    quat[0] = cos(angle / 2);
    s = angle > 0 ? sin(angle / 2) / angle : 0.5;
    for (i = 0; i < 3; i++) quat[i + 1] = s * r[i];
}

/* Signed distance (m) of the world origin, the robot's base, from obstacle k (< 0: inside). */
static double base_distance(const PlantValues *v, int k) {
    const double r[3] = {v->obstacle[k].rotation_x, v->obstacle[k].rotation_y, v->obstacle[k].rotation_z};
    double quat[4], local[3], mat[9], c[3] = {-v->obstacle[k].center_x, -v->obstacle[k].center_y,
                                               -v->obstacle[k].center_z};
    double half[3] = {v->obstacle[k].half_size_x, v->obstacle[k].half_size_y, v->obstacle[k].half_size_z};
    double out = 0, in = -INFINITY;
    int i;
    rotation_quat(r, quat);
    mju_quat2Mat(mat, quat);
    mju_mulMatTVec3(local, mat, c); /* the base in the obstacle's frame */
    switch (v->obstacle[k].shape) {
    case 1: /* capsule: distance to the axis segment */
        local[2] -= fmax(-half[2], fmin(half[2], local[2]));
        return mju_norm3(local) - v->obstacle[k].radius;
    case 2:
        for (i = 0; i < 3; i++) {
            double e = fabs(local[i]) - half[i];
            out += e > 0 ? e * e : 0;
            in = fmax(in, e);
        }
        return out > 0 ? sqrt(out) : in;
    default: return mju_norm3(local) - v->obstacle[k].radius;
    }
}

/* The rules a value table cannot state: shapes, integrator, sizes of present obstacles. */
static int check_engine_parameters(Plant *p) {
    const PlantValues *v = &p->v;
    int k, ok = 1;
    if (!(v->contact_impedance < 1))
        ok = !plant_error(p, "Variable contact_impedance must be < 1 (MuJoCo's solimp d), got %g",
                          v->contact_impedance);
    if (v->integrator < 0 || v->integrator > 3)
        ok = !plant_error(p, "Variable integrator must be 0 (Euler), 1 (RK4), 2 (implicit) or 3 (implicitfast), got %d",
                          (int)v->integrator);
    for (k = 0; k < PLANT_N_OBSTACLES; k++) {
        const int shape = v->obstacle[k].shape;
        if (shape < 0 || shape > 2) {
            ok = !plant_error(p, "Variable obstacle[%d].shape must be 0 (sphere), 1 (capsule) or 2 (box), got %d",
                              k + 1, shape);
            continue;
        }
        if (!present(v, k)) continue;
        if (!(v->obstacle[k].stiffness > 0))
            ok = !plant_error(p, "Variable obstacle[%d].stiffness must be > 0 for a present obstacle, got %g", k + 1,
                              v->obstacle[k].stiffness);
        if (shape == 1 && !(v->obstacle[k].half_size_z > 0))
            ok = !plant_error(p, "Variable obstacle[%d].half_size_z must be > 0 for a capsule, got %g", k + 1,
                              v->obstacle[k].half_size_z);
        if (shape == 2 && !(v->obstacle[k].half_size_y > 0 && v->obstacle[k].half_size_z > 0))
            ok = !plant_error(p, "Variables obstacle[%d].half_size_y and half_size_z must be > 0 for a box, got %g, %g",
                              k + 1, v->obstacle[k].half_size_y, v->obstacle[k].half_size_z);
        else if (base_distance(v, k) < 0)
            ok = !plant_error(p, "Variable obstacle[%d].center_x/y/z: obstacle %d contains the robot's base (the "
                              "origin); move it or make it smaller", k + 1, k + 1);
    }
    return ok;
}

/* ---- the model: spec from the MJCF, parameters, compile ------------------------------------- */

static mjsElement *find(Plant *p, mjSpec *spec, mjtObj type, const char *name) {
    mjsElement *e = mjs_findElement(spec, type, name);
    if (!e) plant_error(p, "The MJCF %s has no element named %s (rebuild the FMU)", ENGINE(p)->mjcf, name);
    return e;
}

#if PLANT_PLANAR
/* A planar arm's link k: its body at joint k, CoM (0, -h, 0), inertia I, its capsule from
 * joint k to joint k+1 (the MJCF gives the capsule as fromto), the next body at joint k+1. */
static int set_planar_link(Plant *p, mjSpec *spec, int k, mjsGeom *geom) {
    const PlantValues *v = &p->v;
    mjsElement *e = find(p, spec, mjOBJ_BODY, BODIES[k]);
    mjsElement *next = find(p, spec, mjOBJ_BODY, k + 1 < N ? BODIES[k + 1] : PLANT_TIP);
    mjsBody *b;
    if (!e || !next) return 0;
    b = mjs_asBody(e);
    b->mass = v->m[k];
    b->ipos[0] = b->ipos[2] = 0;
    b->ipos[1] = -v->h[k];
    b->inertia[0] = b->inertia[1] = b->inertia[2] = v->I[k];
    mjs_asBody(next)->pos[1] = -v->l[k];
    geom->fromto[4] = -v->l[k];
    return 1;
}
#endif

/* The links' capsule radius, and a planar arm's link parameters. */
static int set_links(Plant *p, mjSpec *spec) {
    int k;
    for (k = 0; k < N; k++) {
        mjsElement *g = find(p, spec, mjOBJ_GEOM, GEOMS[k]);
        if (!g) return 0;
        mjs_asGeom(g)->size[0] = p->v.link_radius;
#if PLANT_PLANAR
        if (!set_planar_link(p, spec, k, mjs_asGeom(g))) return 0;
#endif
    }
    return 1;
}

static int set_joints(Plant *p, mjSpec *spec) {
    int i;
    for (i = 0; i < N; i++) {
        mjsElement *e = find(p, spec, mjOBJ_JOINT, JOINTS[i]);
        mjsJoint *j;
        if (!e) return 0;
        j = mjs_asJoint(e);
        j->damping[0] = p->v.friction_viscous[i];
        j->frictionloss = p->v.friction_coulomb[i];
    }
    return 1;
}

static int set_obstacles(Plant *p, mjSpec *spec) {
    static const mjtGeom TYPE[] = {mjGEOM_SPHERE, mjGEOM_CAPSULE, mjGEOM_BOX};
    const PlantValues *v = &p->v;
    char name[64];
    int k, j;
    for (k = 0; k < PLANT_N_OBSTACLES; k++) {
        mjsElement *e;
        mjsGeom *g;
        snprintf(name, sizeof name, "obstacle%d", k + 1);
        if (!(e = find(p, spec, mjOBJ_GEOM, name))) return 0;
        if (!present(v, k)) {
            for (j = 0; j < N; j++) {
                mjsElement *pair;
                snprintf(name, sizeof name, "pair%d_%d", k + 1, j + 1);
                if (!(pair = find(p, spec, mjOBJ_PAIR, name))) return 0;
                mjs_delete(spec, pair);
            }
            mjs_delete(spec, e);
            continue;
        }
        g = mjs_asGeom(e);
        g->type = TYPE[v->obstacle[k].shape];
        g->pos[0] = v->obstacle[k].center_x;
        g->pos[1] = v->obstacle[k].center_y;
        g->pos[2] = v->obstacle[k].center_z;
        {
            const double r[3] = {v->obstacle[k].rotation_x, v->obstacle[k].rotation_y, v->obstacle[k].rotation_z};
            rotation_quat(r, g->quat);
        }
        if (g->type == mjGEOM_BOX) {
            g->size[0] = v->obstacle[k].half_size_x;
            g->size[1] = v->obstacle[k].half_size_y;
            g->size[2] = v->obstacle[k].half_size_z;
        } else {
            g->size[0] = v->obstacle[k].radius;
            g->size[1] = v->obstacle[k].half_size_z;
        }
    }
    return 1;
}

/* solref of one pair from K (N/m), D (N s/m), the contact's approximate inverse mass w (1/kg:
 * MuJoCo's invweight0 of the link body, the obstacle is fixed) and the impedance d. MuJoCo
 * reads a negative solref as k = -solref[0] / d^2, b = -solref[1] / d; its normal force is
 * f = (aref - a0) / (A + R) with aref = b rate + k d depth, the regulariser R = w (1 - d) / d,
 * A the true inverse mass at the contact and a0 the contact's acceleration without it. So
 * f = (K depth + D rate) R / (A + R) - a0 / (A + R) with solref = (-K (1 - d) w, -D (1 - d) w):
 * the spring-damper as d / (1 - d) -> 0, off by the share A / (A + R) = O(d A / w) of it and
 * by the load term a0 / (A + R) (README, contact laws). */
static void contact_solref(double K, double D, double w, double d, double solref[2]) {
    solref[0] = -K * (1 - d) * w;
    solref[1] = -D * (1 - d) * w;
}

static void set_pairs(Plant *p) {
    const PlantValues *v = &p->v;
    mjModel *m = ENGINE(p)->m;
    const double d = v->contact_impedance;
    char name[64];
    int k, j, id, i;
    for (k = 0; k < PLANT_N_OBSTACLES; k++) {
        if (!present(v, k)) continue;
        for (j = 0; j < N; j++) {
            double w;
            snprintf(name, sizeof name, "pair%d_%d", k + 1, j + 1);
            if ((id = mj_name2id(m, mjOBJ_PAIR, name)) < 0) continue;
            w = m->body_invweight0[2 * ENGINE(p)->body[j]];
            contact_solref(v->obstacle[k].stiffness, v->obstacle[k].damping, w, d, &m->pair_solref[mjNREF * id]);
            m->pair_solimp[mjNIMP * id + 0] = m->pair_solimp[mjNIMP * id + 1] = d;
            m->pair_solimp[mjNIMP * id + 2] = CONTACT_WIDTH;
            m->pair_solimp[mjNIMP * id + 3] = 0.5;
            m->pair_solimp[mjNIMP * id + 4] = 2;
            m->pair_dim[id] = v->obstacle[k].friction > 0 ? 3 : 1;
            for (i = 0; i < 5; i++) m->pair_friction[5 * id + i] = i < 2 ? v->obstacle[k].friction : 0;
            m->pair_margin[id] = m->pair_gap[id] = 0;
        }
    }
}

static int find_chain(Plant *p) {
    Engine *e = ENGINE(p);
    char name[64];
    int i, k;
    for (i = 0; i < N; i++) {
        int joint = mj_name2id(e->m, mjOBJ_JOINT, JOINTS[i]);
        e->body[i] = mj_name2id(e->m, mjOBJ_BODY, BODIES[i]);
        if (joint < 0 || e->body[i] < 0)
            return !plant_error(p, "The compiled model has no joint %s or body %s", JOINTS[i], BODIES[i]);
        e->qpos[i] = e->m->jnt_qposadr[joint];
        e->dof[i] = e->m->jnt_dofadr[joint];
    }
    for (k = 0; k < PLANT_N_OBSTACLES; k++) {
        snprintf(name, sizeof name, "obstacle%d", k + 1);
        e->obstacle[k] = mj_name2id(e->m, mjOBJ_GEOM, name);
    }
    return 1;
}

static void free_model(Engine *e) {
    mj_deleteData(e->d);
    mj_deleteModel(e->m);
    e->d = NULL;
    e->m = NULL;
}

/* frictionloss is MuJoCo's dry-friction constraint; its default impedance (0.9) lets a joint
 * held below breakaway creep at R f / b (~0.1 rad/s on the paper's light arm): near-rigid
 * instead (d = 0.9999, MuJoCo's largest), so a held joint creeps ~1000 times slower. */
static void stiff_friction(Engine *e) {
    int i;
    for (i = 0; i < e->m->nv; i++) e->m->dof_solimp[mjNIMP * i] = e->m->dof_solimp[mjNIMP * i + 1] = 0.9999;
}

/* MuJoCo prints a warning (to stdout and MUJOCO_LOG.TXT in the working folder) the first time
 * its counter leaves 0, through a handler global to the process: the counters start at 1, and
 * the FMU logs every increment instead (healthy). */
static void quiet(Engine *e) {
    int w;
    for (w = 0; w < mjNWARNING; w++) e->d->warning[w].number = e->warnings[w] = 1;
}

/* Compile the MJCF with the parameters of p->v into a fresh mjModel and mjData. */
static PlantStatus compile(Plant *p) {
    Engine *e = ENGINE(p);
    char error[1024] = "";
    mjSpec *spec = mj_parseXML(e->mjcf, NULL, error, sizeof error);
    mjModel *m;
    int ok;
    if (!spec) return plant_error(p, "MuJoCo cannot read %s: %s", e->mjcf, error);
    spec->option.timestep = p->v.integration_step;
    spec->option.integrator = (int)p->v.integrator;
    spec->option.enableflags |= mjENBL_ENERGY;
    spec->option.disableflags |= mjDSBL_AUTORESET; /* a bad state stays, to be reported, not reset to qpos0 */
    spec->option.gravity[0] = spec->option.gravity[1] = spec->option.gravity[2] = 0;
    spec->option.gravity[PLANT_PLANAR ? 1 : 2] = -p->v.g0;
    ok = set_links(p, spec) && set_joints(p, spec) && set_obstacles(p, spec);
    if (ok) {
        mjsElement *payload = find(p, spec, mjOBJ_BODY, "payload");
        if ((ok = payload != NULL)) mjs_asBody(payload)->mass = p->v.payload;
    }
    m = ok ? mj_compile(spec, NULL) : NULL;
    if (ok && !m) plant_error(p, "MuJoCo cannot compile the model with these parameters: %s", mjs_getError(spec));
    mj_deleteSpec(spec);
    if (!m) return PLANT_ERROR;
    free_model(e);
    e->m = m;
    if (!(e->d = mj_makeData(m))) {
        free_model(e);
        return plant_error(p, "Out of memory for MuJoCo's mjData");
    }
    if (m->nv != N) {
        free_model(e);
        return plant_error(p, "The compiled model has %d degrees of freedom, the robot %d joints", (int)m->nv, N);
    }
    if (mj_stateSize(m, mjSTATE_INTEGRATION) != PLANT_ENGINE_STATE_SIZE) {
        free_model(e);
        return plant_error(p, "The compiled model's state has %d numbers, the FMU was built for %d (rebuild it)",
                           mj_stateSize(m, mjSTATE_INTEGRATION), PLANT_ENGINE_STATE_SIZE);
    }
    if (!find_chain(p)) {
        free_model(e);
        return PLANT_ERROR;
    }
    set_pairs(p);
    stiff_friction(e);
    quiet(e);
    e->compiled_for = p->v;
    return PLANT_OK;
}

/* Whether the model compiled for `a` serves `b` (every parameter equal). */
static int same_parameters(const PlantValues *a, const PlantValues *b) {
#define SAME(vr, name, member, causality, rule, start) \
    if ((causality) == PLANT_PARAMETER && a->member != b->member) return 0;
    PLANT_FLOAT64(SAME)
    PLANT_INT32(SAME)
#undef SAME
    return 1;
}

/* ---- outputs ---------------------------------------------------------------------------- */

/* Chain index (0-based) of a body: the chain link it is, or is welded to; -1 for none. */
static int link_of(const Engine *e, int body) {
    int i;
    for (; body > 0; body = e->m->body_parentid[body])
        for (i = 0; i < N; i++)
            if (e->body[i] == body) return i;
    return -1;
}

/* Contact i: the chain index of the link it touches (-1: none), the force on that link (world,
 * N), the normal force (N), the link's deepest point in the obstacle (m) and the obstacle's
 * index. mj_contactForce gives the force in the contact frame (rows of frame: the normal from
 * geom[0] to geom[1], the tangents) on geom[1]; pos is midway between the two surfaces, each
 * |dist| / 2 from it along the normal. */
static int contact_on_link(const Engine *e, int i, double force[3], double *normal, double point[3],
                           int *obstacle) {
    const mjContact *c = &e->d->contact[i];
    double local[6];
    int side, k;
    mj_contactForce(e->m, e->d, i, local);
    mju_mulMatTVec3(force, c->frame, local);
    *normal = local[0];
    for (side = 0; side < 2; side++)
        for (k = 0; k < PLANT_N_OBSTACLES; k++) {
            if (c->geom[side] != e->obstacle[k]) continue;
            *obstacle = k;
            if (side == 1) mju_scl3(force, force, -1); /* the link is geom[0]: it feels the reaction */
            mju_addScl3(point, c->pos, c->frame, (side == 1 ? -0.5 : 0.5) * c->dist);
            return link_of(e, e->m->geom_bodyid[c->geom[1 - side]]);
        }
    return -1;
}

/* Outputs from the state: encoders, tau_contact = sum over contacts of J_c^T F (J_c: the
 * translational Jacobian, on the link's body, of the point MuJoCo applies the force at), the
 * contact with the largest normal force (its point on the link, as the native plant's), the
 * energy. */
static void update_outputs(Plant *p) {
    Engine *e = ENGINE(p);
    PlantValues *v = &p->v;
    mjData *d = e->d;
    double jacp[3 * N], force[3], normal, point[3];
    int i, c, k = 0, link;
    for (i = 0; i < N; i++) {
        v->q[i] = d->qpos[e->qpos[i]];
        v->dq[i] = d->qvel[e->dof[i]];
        v->q_meas[i] = plant_quantise(v->q[i], v->encoder_resolution[i]);
        v->tau_contact[i] = 0;
    }
    v->contact.active = false;
    v->contact.link = 0;
    v->contact.force = v->contact.x = v->contact.y = v->contact.z = v->contact.angle = 0;
    for (c = 0; c < d->ncon; c++) {
        const mjContact *con = &d->contact[c];
        if (con->efc_address < 0 || (link = contact_on_link(e, c, force, &normal, point, &k)) < 0) continue;
        mj_jac(e->m, d, jacp, NULL, con->pos, e->body[link]); /* 3 x nv, nv = N (checked at compile) */
        for (i = 0; i < N; i++)
            v->tau_contact[i] += jacp[e->dof[i]] * force[0] + jacp[N + e->dof[i]] * force[1] +
                                 jacp[2 * N + e->dof[i]] * force[2];
        if (normal > v->contact.force) {
            v->contact.active = true;
            v->contact.link = link + 1;
            v->contact.force = normal;
            v->contact.x = point[0];
            v->contact.y = point[1];
            v->contact.z = point[2];
            v->contact.angle = atan2(point[1] - v->obstacle[k].center_y, point[0] - v->obstacle[k].center_x);
        }
    }
    v->energy = d->energy[0] + d->energy[1];
}

/* ---- engine hooks (model.h) ----------------------------------------------------------------- */

PlantStatus engine_init(Plant *p, const char *resources) {
    static const char name[] = PLANT_MJCF;
    Engine *e;
    FILE *f;
    size_t len;
    if (!resources || !*resources)
        return plant_error(p, "No resource location was given: the MuJoCo plant reads its model %s from the FMU's "
                           "resources folder", name);
    if (!(e = calloc(1, sizeof *e))) return plant_error(p, "Out of memory");
    p->engine = e;
    len = strlen(resources);
    if (!(e->mjcf = malloc(len + sizeof name + 1))) return plant_error(p, "Out of memory");
    sprintf(e->mjcf, "%s%s%s", resources, resources[len - 1] == '/' ? "" : "/", name);
    if (!(f = fopen(e->mjcf, "r"))) return plant_error(p, "The model %s cannot be read (resources folder %s)",
                                                       e->mjcf, resources);
    fclose(f);
    return PLANT_OK;
}

void engine_free(Plant *p) {
    Engine *e = ENGINE(p);
    if (!e) return;
    free_model(e);
    free(e->mjcf);
    free(e);
    p->engine = NULL;
}

PlantStatus engine_start(Plant *p) {
    Engine *e = ENGINE(p);
    int i;
    if (!check_engine_parameters(p) || compile(p) != PLANT_OK) return PLANT_ERROR;
    mj_resetData(e->m, e->d);
    quiet(e);
    for (i = 0; i < N; i++) {
        e->d->qpos[e->qpos[i]] = p->v.q_start[i];
        e->d->qvel[e->dof[i]] = p->v.dq_start[i];
        e->d->qfrc_applied[e->dof[i]] = p->v.tau[i]; /* the contact solution depends on the load */
    }
    e->d->time = p->v.time;
    mj_forward(e->m, e->d);
    update_outputs(p);
    return PLANT_OK;
}

/* Before initialization ends there is no compiled model: the states follow the start values. */
void engine_follow_start(Plant *p) {
    int i;
    for (i = 0; i < N; i++) {
        p->v.q[i] = p->v.q_start[i];
        p->v.dq[i] = p->v.dq_start[i];
        p->v.q_meas[i] = plant_quantise(p->v.q[i], p->v.encoder_resolution[i]);
    }
}

/* Log new warnings; 0 if the state is lost (MuJoCo reset it, or it is not finite). */
static int healthy(Plant *p, double t) {
    Engine *e = ENGINE(p);
    int w, i, ok = 1;
    for (w = 0; w < mjNWARNING; w++) {
        if (e->d->warning[w].number <= e->warnings[w]) continue;
        e->warnings[w] = e->d->warning[w].number;
        if (w == mjWARN_BADQPOS || w == mjWARN_BADQVEL || w == mjWARN_BADQACC) {
            ok = 0;
            plant_error(p, "doStep: MuJoCo: %s at t = %.9g s (info %d): the state is lost", warning_name(w), t,
                        e->d->warning[w].lastinfo);
        } else {
            plant_warning(p, "doStep: MuJoCo: %s at t = %.9g s (info %d)", warning_name(w), t,
                          e->d->warning[w].lastinfo);
        }
    }
    for (i = 0; ok && i < N; i++)
        if (!isfinite(e->d->qpos[e->qpos[i]]) || !isfinite(e->d->qvel[e->dof[i]])) {
            ok = 0;
            plant_error(p, "doStep: the state is not finite at t = %.9g s", t);
        }
    return ok;
}

PlantStatus engine_step(Plant *p, double t, double h) {
    Engine *e = ENGINE(p);
    double dt = p->v.integration_step;
    size_t k, n;
    int i;
    if (!(dt > 0) || !isfinite(dt)) /* only a restored or deserialized state can bring this */
        return plant_error(p, "doStep: Variable integration_step must be > 0, got %g", dt);
    if (!(h / dt <= MAX_SUBSTEPS))
        return plant_error(p, "doStep: the communication step size %g s needs more than %.0f steps of "
                           "integration_step %g s; take smaller steps", h, MAX_SUBSTEPS, dt);
    if (!e->m) return plant_error(p, "doStep: the MuJoCo model is not compiled (initialize first)");
    for (i = 0; i < N; i++) e->d->qfrc_applied[e->dof[i]] = p->v.tau[i];
    /* whole steps of dt and a shorter last one, as model.c */
    n = (size_t)ceil(h / dt * (1 - 1e-12));
    if (n < 1) n = 1;
    for (k = 0; k < n; k++) {
        e->m->opt.timestep = k + 1 < n ? dt : h - (double)(n - 1) * dt;
        mj_step(e->m, e->d);
        if (!healthy(p, t + (double)(k + 1) * dt)) {
            e->m->opt.timestep = dt;
            p->mode = PLANT_FAILED;
            return PLANT_ERROR;
        }
    }
    e->m->opt.timestep = dt;
    mj_forward(e->m, e->d);
    p->v.time = t + h;
    e->d->time = p->v.time;
    update_outputs(p);
    return PLANT_OK;
}

PlantStatus engine_save(Plant *p, double state[]) {
    Engine *e = ENGINE(p);
    if (e->m && p->mode != PLANT_INSTANTIATED && p->mode != PLANT_INITIALIZATION)
        mj_getState(e->m, e->d, state, mjSTATE_INTEGRATION);
    else
        memset(state, 0, sizeof(double) * PLANT_ENGINE_STATE_SIZE);
    return PLANT_OK;
}

/* p->v and p->mode are the state's already: recompile if its parameters differ, then load MuJoCo's state. */
PlantStatus engine_restore(Plant *p, const double state[]) {
    Engine *e = ENGINE(p);
    if (p->mode == PLANT_INSTANTIATED || p->mode == PLANT_INITIALIZATION) return PLANT_OK;
    if ((!e->m || !same_parameters(&e->compiled_for, &p->v)) &&
        (!check_engine_parameters(p) || compile(p) != PLANT_OK))
        return PLANT_ERROR;
    mj_setState(e->m, e->d, state, mjSTATE_INTEGRATION);
    mj_forward(e->m, e->d);
    return PLANT_OK;
}
