/*
 * scene_rows.c - the 3D topics of the run log (cosim/foxglove_scene.py) for a block of rows: the arm's
 * link frames from the generated kinematics, the contact arrows, written as protobuf messages filled
 * into templates, as MCAP Message records with a hole for the header (cdr_records or the Python writer
 * fills it).
 *
 * Per row r of the block on the topics' grid (r % stride == 0), in this order, all at log time
 * log_times[r - start] and with the same sequence number (first_sequence, then +1 per such row):
 * /tf/true and /tf/measured (the poses of SENSORLESS_LAW(link_poses) at the true and at the measured
 * joint angles), /scene/bodies when r % bodies_stride == 0 (no numbers: timestamps only), and
 * /scene/contact, whose template is the one of the arrows present (index CONTACT + true + 2 estimate).
 *
 * A template is the message serialized once (cosim/proto_template.py) with each double at a known
 * offset and each timestamp as two 5-byte varints at known offsets; a message is the template with
 * its doubles replaced by values[picks[i]] of the message's value vector and its timestamps by the
 * row's. A transforms message's values are the 7 x n poses (position, quaternion x y z w per link);
 * a contact message's are the true arrow then the estimated arrow, 9 each: position, quaternion
 * (x y z w) taking the x axis to the force, shaft length, head length (m).
 *
 * The true arrow is the plant's contact force along the outward normal of the obstacle whose centre
 * is nearest the contact point (the first of equal ones), present while the plant reports a contact
 * with a positive force away from a centre; the estimated arrow is SENSORLESS_LAW(estimate_arrow) at
 * the measured angles, present while the estimate is identifiable on a link 1..n. An arrow's length
 * is arrow_m_per_n x |F|, its head min(head_fraction x length, head_max).
 *
 * No heap; returns the bytes written, -1 when cap or max_messages is too small (retry larger), -2 for
 * a plan it refuses (a pick or an offset outside the template, a negative stride), -3 when a generated
 * function fails.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include SENSORLESS_ROBOT_HEADER
#include SENSORLESS_SCENE_HEADER

#define SCENE_API __attribute__((visibility("default")))

enum { HEADER_BYTES = 31, VARINT_BYTES = 5, POSE = 7, ARROW = 9 };
enum { TF_TRUE, TF_MEASURED, BODIES, CONTACT, N_TEMPLATES = CONTACT + 4 };
enum { VALUES = POSE * SENSORLESS_N > 2 * ARROW ? POSE * SENSORLESS_N : 2 * ARROW };

typedef struct {
    const char *bytes;        /* the serialized template */
    int32_t size;
    int32_t n_doubles;
    const int32_t *double_at; /* byte offset of each double */
    const int32_t *picks;     /* index of each double in the message's values */
    int32_t n_stamps;
    int32_t channel;
    const int32_t *stamp_at;  /* per timestamp: offset of its seconds' varint, of its nanos' */
} scene_template;

typedef struct {
    const double *q, *q_meas;         /* row 0 of each, n per row */
    const double *contact[3];         /* world x, y, z of the plant's contact point; NULL: 0 */
    const double *contact_force;
    const char *contact_active;       /* bool bytes */
    const int32_t *estimate_link;
    const char *estimate_known;       /* bool bytes */
    const double *estimate[3];        /* the estimate's numbers of estimate_arrow */
    const double *theta;
    const double *contact_point;      /* 3 x n, column-major */
    const double *centers;            /* world, 3 per obstacle */
    int32_t n_obstacles;
    int32_t pad;
    int64_t stride, bodies_stride;
    double arrow_m_per_n, head_fraction, head_max;
    scene_template templates[N_TEMPLATES];
} scene_plan;

static int link_poses(const scene_plan *p, const double *q, double *poses) {
    const double *arg[SENSORLESS_SCENE_SZ_ARG] = {q, p->theta};
    double *res[SENSORLESS_SCENE_SZ_RES] = {poses};
    int iw[SENSORLESS_SCENE_SZ_IW + 1];
    double w[SENSORLESS_SCENE_SZ_W + 1];
    return SENSORLESS_LAW(link_poses)(arg, res, iw, w, 0);
}

/* The arrow from `point` along `force` (N) into out[0..8]. */
static void arrow(const scene_plan *p, const double *point, const double *force, double *out) {
    double norm = sqrt(force[0] * force[0] + force[1] * force[1] + force[2] * force[2]);
    double length = p->arrow_m_per_n * norm, head = fmin(p->head_fraction * length, p->head_max);
    double unit = norm > 1e-300 ? norm : 1e-300;
    double h[3] = {force[0] / unit + 1.0, force[1] / unit, force[2] / unit}; /* half-way from x to the force */
    double hn = sqrt(h[0] * h[0] + h[1] * h[1] + h[2] * h[2]);
    if (hn > 1e-12) {
        for (int i = 0; i < 3; i++) h[i] /= hn;
    } else { /* along -x: half a turn about z */
        h[0] = 0.0, h[1] = 0.0, h[2] = 1.0;
    }
    double v[ARROW] = {point[0], point[1], point[2], 0.0, -h[2], h[1], h[0], length - head, head};
    memcpy(out, v, sizeof v);
}

static int true_arrow(const scene_plan *p, long r, double *out) {
    double force = p->contact_force[r], point[3];
    for (int i = 0; i < 3; i++) point[i] = p->contact[i] ? p->contact[i][r] : 0.0;
    if (p->n_obstacles <= 0 || !p->contact_active[r] || !(force > 0)) return 0;
    double best = INFINITY, gap[3] = {0.0, 0.0, 0.0};
    for (int k = 0; k < p->n_obstacles; k++) {
        double g[3], d = 0.0;
        for (int i = 0; i < 3; i++) g[i] = point[i] - p->centers[3 * k + i], d += g[i] * g[i];
        if (sqrt(d) < best) best = sqrt(d), memcpy(gap, g, sizeof g);
    }
    if (!(best > 0)) return 0;
    double f[3] = {force * (gap[0] / best), force * (gap[1] / best), force * (gap[2] / best)};
    arrow(p, point, f, out);
    return 1;
}

static int estimated_arrow(const scene_plan *p, long r, double *out, int *failed) {
    int32_t k = p->estimate_link[r];
    if (!p->estimate_known[r] || k < 1 || k > SENSORLESS_N) return 0;
    double link = k, e[3] = {p->estimate[0][r], p->estimate[1][r], p->estimate[2][r]}, point[3], force[3];
    const double *arg[SENSORLESS_SCENE_SZ_ARG] = {p->q_meas + r * SENSORLESS_N, p->theta, &link, e, p->contact_point};
    double *res[SENSORLESS_SCENE_SZ_RES] = {point, force};
    int iw[SENSORLESS_SCENE_SZ_IW + 1];
    double w[SENSORLESS_SCENE_SZ_W + 1];
    if (SENSORLESS_LAW(estimate_arrow)(arg, res, iw, w, 0)) {
        *failed = 1;
        return 0;
    }
    arrow(p, point, force, out);
    return 1;
}

static void put_varint(char *at, uint64_t v) {
    for (int i = 0; i < VARINT_BYTES; i++, v >>= 7) at[i] = (char)((v & 0x7F) | (i < VARINT_BYTES - 1 ? 0x80 : 0));
}

static int check_template(const scene_template *t, int n_values) {
    if (t->bytes == NULL || t->size < 0 || t->n_doubles < 0 || t->n_stamps < 0) return 0;
    for (int i = 0; i < t->n_doubles; i++)
        if (t->double_at[i] < 0 || t->double_at[i] + 8 > t->size || t->picks[i] < 0 || t->picks[i] >= n_values)
            return 0;
    for (int i = 0; i < 2 * t->n_stamps; i++)
        if (t->stamp_at[i] < 0 || t->stamp_at[i] + VARINT_BYTES > t->size) return 0;
    return 1;
}

typedef struct {
    char *out;
    long pos, cap, m, max_messages;
    uint16_t *channels;
    int64_t *times;
    uint32_t *sequences;
    int64_t *ends;
} sink;

/* The message of template t with these values at time ns: -1 when the sink is full. */
static int put(sink *s, const scene_template *t, const double *values, int64_t ns, uint32_t sequence) {
    if (s->cap - s->pos < HEADER_BYTES + t->size || s->m >= s->max_messages) return -1;
    char *rec = s->out + s->pos, *msg = rec + HEADER_BYTES;
    memset(rec, 0, HEADER_BYTES);
    memcpy(msg, t->bytes, (size_t)t->size);
    for (int i = 0; i < t->n_doubles; i++) memcpy(msg + t->double_at[i], &values[t->picks[i]], 8);
    uint64_t sec = (uint64_t)(ns / 1000000000), nanos = (uint64_t)(ns % 1000000000);
    for (int i = 0; i < t->n_stamps; i++) put_varint(msg + t->stamp_at[2 * i], sec), put_varint(msg + t->stamp_at[2 * i + 1], nanos);
    s->pos += HEADER_BYTES + t->size;
    s->channels[s->m] = (uint16_t)t->channel;
    s->times[s->m] = ns;
    s->sequences[s->m] = sequence;
    s->ends[s->m++] = s->pos;
    return 0;
}

SCENE_API long scene_records(const scene_plan *p, long start, long stop, const int64_t *log_times,
                             uint32_t first_sequence, char *out, long cap, uint16_t *channels, int64_t *times,
                             uint32_t *sequences, int64_t *ends, long max_messages, long *messages) {
    if (p->stride <= 0 || p->bodies_stride <= 0 || start < 0 || stop < start) return -2;
    for (int i = 0; i < N_TEMPLATES; i++)
        if (!check_template(&p->templates[i], i < BODIES ? POSE * SENSORLESS_N : 2 * ARROW)) return -2;
    sink s = {out, 0, cap, 0, max_messages, channels, times, sequences, ends};
    uint32_t sequence = first_sequence;
    double values[VALUES];
    for (long r = (start + p->stride - 1) / p->stride * p->stride; r < stop; r += p->stride, sequence++) {
        int64_t ns = log_times[r - start];
        int failed = 0;
        for (int arm = 0; arm < 2; arm++) {
            if (link_poses(p, (arm ? p->q_meas : p->q) + r * SENSORLESS_N, values)) return -3;
            if (put(&s, &p->templates[TF_TRUE + arm], values, ns, sequence)) return -1;
        }
        if (r % p->bodies_stride == 0 && put(&s, &p->templates[BODIES], values, ns, sequence)) return -1;
        memset(values, 0, sizeof values);
        int has_true = true_arrow(p, r, values);
        int has_estimate = estimated_arrow(p, r, values + ARROW, &failed);
        if (failed) return -3;
        if (put(&s, &p->templates[CONTACT + has_true + 2 * has_estimate], values, ns, sequence)) return -1;
    }
    *messages = s.m;
    return s.pos;
}
