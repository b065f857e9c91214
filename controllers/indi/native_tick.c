/* One INDI tick of the quadrotor cascade in C: the compiled twin of the Python reference in
 * controllers/indi (estimation.py, position.py, attitude.py, inner_loop.py), the exact path of
 * controllers/allocation.py and the residues (41)-(42) of controllers/tightening.py.
 *
 * The Python code is the readable reference; this file follows it line by line, in the same
 * order of floating-point operations where numpy's order is known (element-wise arithmetic,
 * the Hamilton product, the rotation matrix). Small dot products (numpy's BLAS kernels) and
 * the root finder may round differently: tests/test_native_tick.py checks this file against
 * the Python path on recorded closed-loop inputs (tolerance stated there).
 *
 * Build: cc -O2 -fPIC -shared -ffp-contract=off (controllers/nmpc/codegen.py, cached on disk).
 * Interface: flat double arrays, their layouts generated from controllers/indi/native.py.
 */
#include <math.h>

/* The layouts of the flat arrays P (parameters), S (state), X (inputs) and Y (outputs) are not
 * written here: controllers/indi/native.py (P_LAYOUT, S_LAYOUT, X_LAYOUT, Y_LAYOUT) is their one
 * source and prepends them to this file as enums (P_MASS, ..., P_SIZE) when it builds it. */
/* return codes */
#define TICK_OK 0
#define TICK_SATURATED 1 /* INDI done and committed, the allocation's exact path has no solution */
#define TICK_INVALID -1  /* a non-finite or invalid input: nothing committed, run the Python path */

static double norm3(const double *v) { return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }
static double norm4(const double *v) { return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3]); }
static int finite_n(const double *v, int n) {
    for (int i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}
static void cross(const double *a, const double *b, double *out) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}
static void quat_multiply(const double *p, const double *q, double *out) {
    out[0] = p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3];
    out[1] = p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2];
    out[2] = p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1];
    out[3] = p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0];
}
static void quat_to_matrix(const double *q, double *R) { /* row-major 3 x 3 */
    double w = q[0], x = q[1], y = q[2], z = q[3];
    R[0] = 1 - 2 * (y * y + z * z); R[1] = 2 * (x * y - w * z); R[2] = 2 * (x * z + w * y);
    R[3] = 2 * (x * y + w * z); R[4] = 1 - 2 * (x * x + z * z); R[5] = 2 * (y * z - w * x);
    R[6] = 2 * (x * z - w * y); R[7] = 2 * (y * z + w * x); R[8] = 1 - 2 * (x * x + y * y);
}
static void matvec3(const double *R, const double *v, double *out) {
    for (int i = 0; i < 3; i++) out[i] = R[3 * i] * v[0] + R[3 * i + 1] * v[1] + R[3 * i + 2] * v[2];
}
static double dot4(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]; }
/* attitude.py _unit: 0 if invalid */
static int unit4(const double *q, double *out) {
    double n = norm4(q);
    if (!isfinite(n) || n < 1e-12) return 0;
    for (int i = 0; i < 4; i++) out[i] = q[i] / n;
    return 1;
}
/* numpy's float remainder (sign of the divisor), for wrap_angle */
static double py_mod(double a, double b) {
    double m = fmod(a, b);
    if (m != 0.0) {
        if ((b < 0) != (m < 0)) m += b;
    } else {
        m = copysign(0.0, b);
    }
    return m;
}
static double wrap_angle(double a) { return py_mod(a + M_PI, 2 * M_PI) - M_PI; }

/* attitude.py shortest_rotation; 0 if invalid */
static int shortest_rotation(const double *a_in, const double *b_in, double *q) {
    double na = norm3(a_in), nb = norm3(b_in), a[3], b[3], c[3];
    for (int i = 0; i < 3; i++) { a[i] = a_in[i] / na; b[i] = b_in[i] / nb; }
    double cosv = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    if (cosv < -1.0 + 1e-12) {
        const double ex[3] = {1.0, 0.0, 0.0}, ey[3] = {0.0, 1.0, 0.0};
        cross(a, ex, c);
        if (norm3(c) < 1e-6) cross(a, ey, c);
        double n = norm3(c);
        q[0] = 0.0; q[1] = c[0] / n; q[2] = c[1] / n; q[3] = c[2] / n;
        return 1;
    }
    cross(a, b, c);
    double v[4] = {1.0 + cosv, c[0], c[1], c[2]};
    double n = norm4(v);
    for (int i = 0; i < 4; i++) q[i] = v[i] / n;
    return finite_n(q, 4);
}

/* ---- allocation: the yaw-row mismatch along u = u_a + lam s, and its root ---------------- */
typedef struct { const double *P; const double *u_a; double yaw; const double *w_prev; } yaw_args;

static double yaw_mismatch(double lam, const yaw_args *a) {
    const double *P = a->P;
    double u[4], om[4];
    for (int i = 0; i < 4; i++) {
        u[i] = fmax(a->u_a[i] + lam * P[P_SPIN + i], 0.0);
        om[i] = sqrt(u[i] / P[P_CT]);
    }
    double d[4];
    for (int i = 0; i < 4; i++) d[i] = om[i] - a->w_prev[i];
    return dot4(P + P_G1 + 12, u) + dot4(P + P_KZ, d) - a->yaw;
}

/* Brent's method (inverse quadratic interpolation, secant, bisection) on a bracket [lo, hi]
 * with f(lo) < 0 < f(hi); stops when the bracket is below xtol + rtol |x|. */
static double brent_root(const yaw_args *a, double lo, double hi, double flo, double fhi, int *iters) {
    const double xtol = 1e-14, rtol = 4 * 2.220446049250313e-16;
    double xa = lo, xb = hi, fa = flo, fb = fhi, xc = 0.0, fc = 0.0, d = 0.0, e = 0.0;
    int it;
    for (it = 1; it <= 100; it++) {
        if (fa != 0 && fb != 0 && (signbit(fa) != signbit(fb))) { /* the bracket is [xa, xb] */
            xc = xa; fc = fa;
            d = e = xb - xa;
        }
        if (fabs(fc) < fabs(fb)) { /* keep the best estimate in xb */
            xa = xb; xb = xc; xc = xa;
            fa = fb; fb = fc; fc = fa;
        }
        double tol = (xtol + rtol * fabs(xb)) / 2, half = (xc - xb) / 2;
        if (fb == 0 || fabs(half) < tol) break;
        if (fabs(e) > tol && fabs(fb) < fabs(fa)) {
            double step;
            if (xa == xc) { /* secant */
                step = -fb * (xb - xa) / (fb - fa);
            } else { /* inverse quadratic interpolation through the three points */
                double da = (fa - fb) / (xa - xb), dc = (fc - fb) / (xc - xb);
                step = -fb * (fc * dc - fa * da) / (dc * da * (fc - fa));
            }
            double limit = fmin(fabs(e), 3 * fabs(half) - tol);
            if (2 * fabs(step) < limit) { e = d; d = step; } else { e = half; d = half; }
        } else {
            e = half; d = half;
        }
        xa = xb; fa = fb;
        xb += fabs(d) > tol ? d : (half > 0 ? tol : -tol);
        fb = yaw_mismatch(xb, a);
    }
    *iters = it;
    return xb;
}

/* allocation.py _solve_exact + allocate + _result; 1 if solved, 0 if the exact path has none */
static int allocate_exact(const double *P, const double *target, const double *w_prev, double *omega, int *iters) {
    double u_a[4];
    for (int i = 0; i < 4; i++) {
        const double *g = P + P_G1INV + 3 * i;
        u_a[i] = g[0] * target[0] + g[1] * target[1] + g[2] * target[2];
    }
    double lam_lo = -INFINITY, lam_hi = INFINITY;
    for (int i = 0; i < 4; i++) {
        double ea = P[P_SPIN + i] * (P[P_UMIN] - u_a[i]), eb = P[P_SPIN + i] * (P[P_UMAX] - u_a[i]);
        lam_lo = fmax(lam_lo, fmin(ea, eb));
        lam_hi = fmin(lam_hi, fmax(ea, eb));
    }
    if (lam_lo > lam_hi) return 0;
    yaw_args a = {P, u_a, target[3], w_prev};
    double f_lo = yaw_mismatch(lam_lo, &a), f_hi = yaw_mismatch(lam_hi, &a), lam;
    if (f_lo > 0.0 || f_hi < 0.0) return 0;
    *iters = 0;
    if (f_lo == 0.0 || f_hi == 0.0)
        lam = f_lo == 0.0 ? lam_lo : lam_hi;
    else
        lam = brent_root(&a, lam_lo, lam_hi, f_lo, f_hi, iters);
    for (int i = 0; i < 4; i++) {
        double u = fmin(fmax(u_a[i] + lam * P[P_SPIN + i], P[P_UMIN]), P[P_UMAX]);
        omega[i] = fmin(fmax(sqrt(u / P[P_CT]), P[P_WLO]), P[P_WHI]);
    }
    return 1;
}

/* One INDI step and its allocation. P (P_SIZE), S (S_SIZE, updated), X (X_SIZE), Y (Y_SIZE). */
int indi_tick(const double *P, double *S, const double *X, double *Y) {
    const double dt = P[P_DT], I[3] = {P[P_I0], P[P_I1], P[P_I2]};
    const double *sf = X + X_SF, *rate = X + X_RATE, *w = X + X_ROTOR;
    double q[4], R[9];
    /* _signals_from: q_f normalised; FilteredSignals.check_finite */
    double qn = norm4(X + X_QUAT);
    for (int i = 0; i < 4; i++) q[i] = X[X_QUAT + i] / qn;
    if (!(finite_n(sf, 3) && finite_n(rate, 3) && finite_n(w, 4) && finite_n(q, 4))) return TICK_INVALID;
    if (!finite_n(X + X_U0, 4)) return TICK_INVALID; /* NmpcSetpoint.wrench refuses it */
    /* (49) finite differences (FiniteDifference: zero after a reset without a seed) */
    double rate_dot[3], omega_dot[4], wrench_f[4], u_f[4];
    for (int i = 0; i < 3; i++) rate_dot[i] = S[S_HAVE_G] != 0.0 ? (rate[i] - S[S_G + i]) / dt : 0.0;
    for (int i = 0; i < 4; i++) omega_dot[i] = S[S_HAVE_W] != 0.0 ? (w[i] - S[S_W + i]) / dt : 0.0;
    for (int i = 0; i < 4; i++) u_f[i] = P[P_CT] * (w[i] * w[i]);
    for (int r = 0; r < 4; r++) wrench_f[r] = dot4(P + P_G1 + 4 * r, u_f);
    if (P[P_ROTOR_ACC] != 0.0) wrench_f[3] = wrench_f[3] + dot4(P + P_G2Z, omega_dot);
    const double thrust_f = wrench_f[0], *torque_f = wrench_f + 1;
    /* (47) T_ext = m R f_B - T_f z_B; (48) τ_ext = I Ω̇_f - τ_f + Ω_f × I Ω_f */
    quat_to_matrix(q, R);
    double Rf[3], zb[3] = {R[2], R[5], R[8]}, force_ext[3], torque_ext[3], Iw[3], wxIw[3];
    matvec3(R, sf, Rf);
    for (int i = 0; i < 3; i++) force_ext[i] = P[P_MASS] * Rf[i] - thrust_f * zb[i];
    for (int i = 0; i < 3; i++) Iw[i] = I[i] * rate[i];
    cross(rate, Iw, wxIw);
    for (int i = 0; i < 3; i++) torque_ext[i] = I[i] * rate_dot[i] - torque_f[i] + wxIw[i];
    /* NmpcSetpoint.wrench: G1 u_0 */
    double w_nmpc[4];
    for (int r = 0; r < 4; r++) w_nmpc[r] = dot4(P + P_G1 + 4 * r, X + X_U0);
    const double thrust_nmpc = w_nmpc[0], *torque_nmpc = w_nmpc + 1;
    /* (51) Ω̇_d = I⁻¹ (τ_NMPC - Ω_f × I Ω_f) */
    double ff[3], rate_dot_cmd[3], thrust, triggered = 0.0;
    for (int i = 0; i < 3; i++) ff[i] = (torque_nmpc[i] - wxIw[i]) / I[i];
    if (P[P_TILT_LAW] != 0.0) {
        /* (50), (52), (54): T_c z_B(q_c) = m (v̇_d - v̇_f) + T_f z_B(q_f) */
        double vec[3], dir[3];
        for (int i = 0; i < 3; i++) {
            double v_dot_d = thrust_nmpc * zb[i] / P[P_MASS] + (i == 2 ? -9.81 : 0.0);
            double v_dot_f = Rf[i] + (i == 2 ? -9.81 : 0.0);
            vec[i] = P[P_MASS] * (v_dot_d - v_dot_f) + thrust_f * zb[i];
        }
        double magnitude = norm3(vec);
        for (int i = 0; i < 3; i++) dir[i] = magnitude > 1e-9 ? vec[i] / magnitude : zb[i];
        /* commanded_attitude: q_c = shortest_rotation(z(q_h), dir) ⊗ q_h */
        double qh[4], Rh[9], zh[3], qrot[4], qc[4], qf_unit[4], qc_unit[4], qconj[4], qe[4], qeu[4];
        if (!unit4(X + X_SPQUAT, qh)) return TICK_INVALID;
        quat_to_matrix(qh, Rh);
        zh[0] = Rh[2]; zh[1] = Rh[5]; zh[2] = Rh[8];
        if (!shortest_rotation(zh, dir, qrot)) return TICK_INVALID;
        quat_multiply(qrot, qh, qc);
        /* attitude_error q_e = q_f⁻¹ ⊗ q_c, decompose_attitude_error (4.19)-(4.21) */
        if (!unit4(q, qf_unit) || !unit4(qc, qc_unit)) return TICK_INVALID;
        qconj[0] = qf_unit[0]; qconj[1] = -qf_unit[1]; qconj[2] = -qf_unit[2]; qconj[3] = -qf_unit[3];
        quat_multiply(qconj, qc_unit, qe);
        if (!unit4(qe, qeu)) return TICK_INVALID;
        double q0 = qeu[0], q1 = qeu[1], q2 = qeu[2], q3 = qeu[3], red[4], yq[4];
        double n = hypot(q0, q3);
        if (n < 1e-9) {
            double h = hypot(q1, q2);
            red[0] = 0.0; red[1] = q1 / h; red[2] = q2 / h; red[3] = 0.0;
            yq[0] = 1.0; yq[1] = yq[2] = yq[3] = 0.0;
        } else {
            red[0] = (n * n) / n; red[1] = (q0 * q1 - q2 * q3) / n; red[2] = (q0 * q2 + q1 * q3) / n; red[3] = 0.0 / n;
            yq[0] = q0 / n; yq[1] = 0.0 / n; yq[2] = 0.0 / n; yq[3] = q3 / n;
        }
        double tilt_angle = 2.0 * atan2(hypot(red[1], red[2]), red[0]);
        double yaw_angle = wrap_angle(2.0 * atan2(yq[3], yq[0]));
        /* (55) with the §4.4.1 normalisation and the 90-degree trigger */
        double acc[3] = {0.0, 0.0, 0.0};
        int trig = tilt_angle > P[P_FLIP];
        if (!trig) {
            double yaw_term = 2.0 * P[P_KY] * sin(P[P_RHO] * yaw_angle / 2.0);
            double kw[3] = {P[P_KW], P[P_KW + 1], P[P_KW + 2]}, extra[3] = {0.0, 0.0, yaw_term};
            for (int i = 0; i < 3; i++) {
                double rate_error = X[X_SPRATE + i] - rate[i];
                acc[i] = 2.0 * P[P_KR] * red[1 + i] + extra[i] + kw[i] * rate_error;
            }
        }
        double tt[3] = {I[0] * acc[0], I[1] * acc[1], I[2] * acc[2]}, scale = 1.0;
        double tilt_norm = norm3(tt);
        if (P[P_NORMALISE] != 0.0 && tilt_norm > 0.0) {
            double cap = fmax(norm3(torque_ext), P[P_TFLOOR]);
            if (tilt_norm >= cap) scale = cap / tilt_norm;
        }
        for (int i = 0; i < 3; i++) rate_dot_cmd[i] = scale * acc[i] + ff[i];
        thrust = trig ? thrust_nmpc : magnitude;
        triggered = trig ? 1.0 : 0.0;
    } else {
        for (int i = 0; i < 3; i++) rate_dot_cmd[i] = ff[i];
        thrust = thrust_nmpc;
    }
    /* (53) τ_c = τ_f + I (Ω̇_c - Ω̇_f) */
    double torque[3];
    for (int i = 0; i < 3; i++) torque[i] = torque_f[i] + I[i] * (rate_dot_cmd[i] - rate_dot[i]);
    double target[4] = {thrust, torque[0], torque[1], torque[2]};
    if (!finite_n(target, 4) || !finite_n(S + S_CMD, 4)) return TICK_INVALID;
    /* commit the INDI state, write the INDI outputs */
    S[S_HAVE_G] = 1.0;
    S[S_HAVE_W] = 1.0;
    for (int i = 0; i < 3; i++) S[S_G + i] = rate[i];
    for (int i = 0; i < 4; i++) S[S_W + i] = w[i];
    Y[Y_THRUST] = thrust;
    Y[Y_THRUST_NMPC] = thrust_nmpc;
    Y[Y_TRIGGERED] = triggered;
    for (int i = 0; i < 3; i++) {
        Y[Y_TORQUE + i] = torque[i];
        Y[Y_TORQUE_NMPC + i] = torque_nmpc[i];
        Y[Y_FORCE_EXT + i] = force_ext[i];
        Y[Y_TORQUE_EXT + i] = torque_ext[i];
    }
    /* (56): the exact path; the saturated one stays in Python */
    double omega[4], w_prev[4];
    int iters = 0;
    for (int i = 0; i < 4; i++) w_prev[i] = S[S_CMD + i];
    if (!allocate_exact(P, target, w_prev, omega, &iters)) return TICK_SATURATED;
    double thrusts[4], u_model[4], d[4], alloc_wrench[4];
    for (int i = 0; i < 4; i++) {
        thrusts[i] = P[P_CT] * (omega[i] * omega[i]); /* c_t ω∘² */
        u_model[i] = P[P_CT] * omega[i] * omega[i];   /* predicted_wrench's (c_t ω) ω */
        d[i] = omega[i] - w_prev[i];
    }
    for (int r = 0; r < 4; r++) alloc_wrench[r] = dot4(P + P_G1 + 4 * r, u_model);
    alloc_wrench[3] = alloc_wrench[3] + dot4(P + P_KZ, d);
    /* (41) ||I⁻¹ (τ_ext + τ(ω_c) - τ_NMPC)||, (42) ||u_c - u_0|| */
    double r41[3], r42[4];
    for (int i = 0; i < 3; i++) r41[i] = (torque_ext[i] + alloc_wrench[1 + i] - torque_nmpc[i]) / I[i];
    for (int i = 0; i < 4; i++) r42[i] = thrusts[i] - X[X_U0 + i];
    for (int i = 0; i < 4; i++) {
        S[S_CMD + i] = omega[i];
        Y[Y_OMEGA + i] = omega[i];
        Y[Y_THRUSTS + i] = thrusts[i];
        Y[Y_WRENCH + i] = alloc_wrench[i];
    }
    Y[Y_TAU_RES] = norm3(r41);
    Y[Y_U_RES] = norm4(r42);
    Y[Y_ITER] = iters;
    return TICK_OK;
}

int indi_tick_sizes(int *sizes) {
    sizes[0] = P_SIZE; sizes[1] = S_SIZE; sizes[2] = X_SIZE; sizes[3] = Y_SIZE;
    return 4;
}
