/* The MuJoCo quadrotor's force model in C, its one hand-written source (testbed/harness/plants/
 * quadrotor_native.py): thrust and the G1 torques, Sun et al.'s drag on the airspeed of a sampled
 * wind field (testbed/core/wind.py's WindField, linearly interpolated with the same arithmetic),
 * the slung load's cable, and a wrench made of the zero, Constant and OneMinusCosPulse components
 * of disturbances.py. Plants that extend the forces call it from Python and add their own. Where it
 * cannot be built, the plant runs the analytic twin's casadi laws (MujocoQuadrotor._law_forces);
 * tests/test_native_plant.py holds the two together. Built with -ffp-contract=off (no fused
 * multiply-adds), so its bits do not depend on the compiler's contraction choices.
 *
 * MuJoCo calls one process-wide passive callback; qp_dispatch finds the plant by its mjData and
 * hands any other mjData to the fallback (the Python dispatcher), so several plants of any kind
 * can share a process. Built against the installed MuJoCo's headers (the struct layout).
 */
#include <math.h>
#include <mujoco/mujoco.h>

#define QP_MAX 256

typedef struct {
    const mjData *data;
    int rotor_bodies, vehicle, drag, load, load_dof, hook_site, payload_site, hook_offset;
    double ct, cq, ax[4], ay[4], kd[3], kh, rest, k, c, r[3];
    double *tension; /* where the cable tension of the last evaluation goes (the plant's array) */
    int wrench;      /* an external wrench (not NO_WRENCH): force (inertial) and torque (body) */
    int kind[2];     /* per component: 0 zero, 1 constant, 2 1 - cos pulse (disturbances.py) */
    double w[2][6];  /* constant: value[3]; pulse: amplitude, direction[3], start, duration */
    const double *wind; /* wind samples (n, 3) [m/s] every wind_dt s from t = 0, or 0: still air */
    int wind_n;
    double wind_dt;
} qp_plant;

static qp_plant plants[QP_MAX];
static int n_plants = 0;
static mjfGeneric fallback = 0;

void qp_set_fallback(mjfGeneric f) { fallback = f; }

/* P: ct, cq, ax[4], ay[4], kd[3], kh, rest, k, c, r[3] (20); I: rotor_bodies, vehicle, drag,
 * load, load_dof, hook_site, payload_site (7). -> slot, or -1 if the table is full. */
int qp_add(const mjData *d, const double *P, const int *I, double *tension, const double *W) {
    int slot = -1;
    for (int i = 0; i < n_plants; i++)
        if (plants[i].data == d || plants[i].data == 0) { slot = i; break; }
    if (slot < 0) {
        if (n_plants == QP_MAX) return -1;
        slot = n_plants++;
    }
    qp_plant *q = &plants[slot];
    q->data = d;
    q->ct = P[0]; q->cq = P[1];
    for (int i = 0; i < 4; i++) { q->ax[i] = P[2 + i]; q->ay[i] = P[6 + i]; }
    for (int i = 0; i < 3; i++) q->kd[i] = P[10 + i];
    q->kh = P[13]; q->rest = P[14]; q->k = P[15]; q->c = P[16];
    for (int i = 0; i < 3; i++) q->r[i] = P[17 + i];
    q->hook_offset = q->r[0] != 0.0 || q->r[1] != 0.0 || q->r[2] != 0.0;
    q->rotor_bodies = I[0]; q->vehicle = I[1]; q->drag = I[2]; q->load = I[3];
    q->load_dof = I[4]; q->hook_site = I[5]; q->payload_site = I[6];
    q->tension = tension;
    q->wind = 0; q->wind_n = 0; q->wind_dt = 0.0;
    /* W: wrench flag, then per component (force, torque): kind, 6 numbers (15 in all) */
    q->wrench = W[0] != 0.0;
    for (int j = 0; j < 2; j++) {
        q->kind[j] = (int)W[1 + 7 * j];
        for (int i = 0; i < 6; i++) q->w[j][i] = W[2 + 7 * j + i];
    }
    return slot;
}

/* The wind field of the plant on d (samples stay owned by the caller). -> 1, or 0 if d is unknown. */
int qp_set_wind(const mjData *d, const double *samples, int n, double dt) {
    for (int i = 0; i < n_plants; i++)
        if (plants[i].data == d) {
            plants[i].wind = samples; plants[i].wind_n = n; plants[i].wind_dt = dt;
            return 1;
        }
    return 0;
}

/* WindField.__call__: linear between samples, the first before t = 0, the last after the end */
static void wind_at(const qp_plant *q, double t, double *out) {
    double x = t / q->wind_dt;
    int last = q->wind_n - 1;
    const double *a;
    if (!(x > 0.0)) {
        a = q->wind;
    } else {
        double i = floor(x);
        if (i >= last) {
            a = q->wind + 3 * last;
        } else {
            double r = x - i;
            a = q->wind + 3 * (long)i;
            const double *b = a + 3;
            out[0] = a[0] + r * (b[0] - a[0]); out[1] = a[1] + r * (b[1] - a[1]); out[2] = a[2] + r * (b[2] - a[2]);
            return;
        }
    }
    out[0] = a[0]; out[1] = a[1]; out[2] = a[2];
}

void qp_remove(const mjData *d) {
    for (int i = 0; i < n_plants; i++)
        if (plants[i].data == d) plants[i].data = 0;
}

/* disturbances.py: Constant, OneMinusCosPulse ((0.5 A)(1 - cos(2π s / T)) direction), zero */
static void component(const qp_plant *q, int j, double t, double *out) {
    const double *w = q->w[j];
    out[0] = out[1] = out[2] = 0.0;
    if (q->kind[j] == 1) {
        out[0] = w[0]; out[1] = w[1]; out[2] = w[2];
    } else if (q->kind[j] == 2) {
        double s = t - w[4];
        if (s < 0.0 || s > w[5]) return;
        double shape = 0.5 * w[0] * (1.0 - cos(2.0 * M_PI * s / w[5]));
        out[0] = shape * w[1]; out[1] = shape * w[2]; out[2] = shape * w[3];
    }
}

static void qp_forces(const qp_plant *q, mjData *d) {
    const double *w = q->rotor_bodies ? d->qvel + 6 : d->act;
    double w1 = w[0], w2 = w[1], w3 = w[2], w4 = w[3];
    double s1 = w1 * w1, s2 = w2 * w2, s3 = w3 * w3, s4 = w4 * w4;
    double ct = q->ct;
    double thrust = ct * (s1 + s2 + s3 + s4);
    double tx = ct * (q->ax[0] * s1 + q->ax[1] * s2 + q->ax[2] * s3 + q->ax[3] * s4);
    double ty = ct * (q->ay[0] * s1 + q->ay[1] * s2 + q->ay[2] * s3 + q->ay[3] * s4);
    double tz = q->cq * (s1 - s2 + s3 - s4);
    const double *R = d->xmat + 9 * q->vehicle;
    double r00 = R[0], r01 = R[1], r02 = R[2], r10 = R[3], r11 = R[4], r12 = R[5], r20 = R[6], r21 = R[7], r22 = R[8];
    double fx = r02 * thrust, fy = r12 * thrust, fz = r22 * thrust;
    if (q->drag) {
        double vx = d->qvel[0], vy = d->qvel[1], vz = d->qvel[2];
        if (q->wind) { /* the airspeed v - w */
            double air[3];
            wind_at(q, d->time, air);
            vx = vx - air[0]; vy = vy - air[1]; vz = vz - air[2];
        }
        double bx = r00 * vx + r10 * vy + r20 * vz;
        double by = r01 * vx + r11 * vy + r21 * vz;
        double bz = r02 * vx + r12 * vy + r22 * vz;
        double gx = -q->kd[0] * bx, gy = -q->kd[1] * by, gz = -q->kd[2] * bz + q->kh * (bx * bx + by * by);
        fx += r00 * gx + r01 * gy + r02 * gz;
        fy += r10 * gx + r11 * gy + r12 * gz;
        fz += r20 * gx + r21 * gy + r22 * gz;
    }
    if (q->wrench) {
        double f[3], tau[3];
        component(q, 0, d->time, f);
        component(q, 1, d->time, tau);
        fx = fx + f[0]; fy = fy + f[1]; fz = fz + f[2];
        tx = tx + tau[0]; ty = ty + tau[1]; tz = tz + tau[2];
    }
    mjtNum *frc = d->qfrc_passive;
    if (q->load) {
        double length = d->ten_length[0];
        double stretch = length - q->rest;
        double tension = 0.0;
        if (stretch > 0.0) {
            double pull = q->k * stretch + q->c * d->ten_velocity[0];
            tension = pull > 0.0 ? pull : 0.0; /* Python's max(0.0, pull), NaN -> 0.0 */
        }
        *q->tension = tension;
        if (tension > 0.0) {
            const double *h = d->site_xpos + 3 * q->hook_site, *p = d->site_xpos + 3 * q->payload_site;
            double s_ = tension / length;
            double cx = s_ * (p[0] - h[0]), cy = s_ * (p[1] - h[1]), cz = s_ * (p[2] - h[2]);
            fx = fx + cx; fy = fy + cy; fz = fz + cz;
            if (q->hook_offset) {
                double rx = q->r[0], ry = q->r[1], rz = q->r[2];
                double bx = r00 * cx + r10 * cy + r20 * cz;
                double by = r01 * cx + r11 * cy + r21 * cz;
                double bz = r02 * cx + r12 * cy + r22 * cz;
                double ntx = tx + ry * bz - rz * by, nty = ty + rz * bx - rx * bz, ntz = tz + rx * by - ry * bx;
                tx = ntx; ty = nty; tz = ntz;
            }
            int lo = q->load_dof;
            frc[lo] = frc[lo] - cx;
            frc[lo + 1] = frc[lo + 1] - cy;
            frc[lo + 2] = frc[lo + 2] - cz;
        }
    }
    frc[0] = frc[0] + fx; frc[1] = frc[1] + fy; frc[2] = frc[2] + fz;
    frc[3] = frc[3] + tx; frc[4] = frc[4] + ty; frc[5] = frc[5] + tz;
}

/* The process-wide passive callback. */
void qp_dispatch(const mjModel *m, mjData *d) {
    for (int i = 0; i < n_plants; i++)
        if (plants[i].data == d) { qp_forces(&plants[i], d); return; }
    if (fallback) fallback(m, d);
}

/* One evaluation for one plant (called from the Python dispatcher when other plants need it). */
int qp_evaluate(const mjModel *m, mjData *d) {
    (void)m;
    for (int i = 0; i < n_plants; i++)
        if (plants[i].data == d) { qp_forces(&plants[i], d); return 1; }
    return 0;
}
