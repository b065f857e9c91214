/* One Gauss-Newton SQP iteration of the quadrotor NMPC (40) on HPIPM's own OCP-QP interface.
 *
 * Compiled after casadi's generated code of the stage linearisation (``nmpc_ocp_stage``, the
 * symbolic stage of controllers/nmpc/rti.py, dense outputs) and of the terminal cost
 * (``nmpc_ocp_terminal``): this file only moves their numbers into HPIPM's stage-wise QP, solves
 * it (Riccati interior point; partially condensed to ``n2`` stages when n2 < n) and reads the
 * step back. Stage k of HPIPM: x_k (13), u_k = [thrusts (4), rate slack s_{k+1}] (5), the 6 soft
 * rate rows as general constraints, boxes on u_k, x_0 fixed by an equality box; the terminal
 * stage has x_N only. Infinite bounds are replaced by +-``inf`` (as casadi's conic layer does).
 *
 * The QP's KKT residuals are computed on the full (uncondensed) QP from its solution by HPIPM's
 * residual routine: stationarity and complementarity divided by max(1, |gradient|inf), the
 * equality and inequality residuals absolute (controllers/nmpc/rti.py, KKT_TOL).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "hpipm_d_ocp_qp.h"
#include "hpipm_d_ocp_qp_dim.h"
#include "hpipm_d_ocp_qp_ipm.h"
#include "hpipm_d_ocp_qp_res.h"
#include "hpipm_d_ocp_qp_sol.h"
#include "hpipm_d_part_cond.h"

enum {
    OCP_NX = 13,              /* states */
    OCP_NU = 5,               /* thrusts and the stage's rate slack */
    OCP_NZ = 18,              /* casadi stage block [x_k, u_k, s_{k+1}] */
    OCP_NC = 19,              /* stage rows: 13 dynamics defects, 6 rate rows */
    OCP_NG = 6,               /* rate rows */
    OCP_NJ = OCP_NZ + OCP_NX, /* columns of the stage Jacobian: [z_k, x_{k+1}] */
    OCP_NP = 4,               /* thrusts in casadi's stage block */
    OCP_MODES = 3             /* speed, balance, robust */
};

typedef struct {
    struct d_ocp_qp_ipm_arg arg;
    struct d_ocp_qp_ipm_ws ws;
} OcpMode;

typedef struct {
    int n, n2;
    double inf, gnorm;
    struct d_ocp_qp_dim dim, dim2;
    struct d_ocp_qp qp, qp2;
    struct d_ocp_qp_sol sol, sol2;
    struct d_part_cond_qp_arg cond_arg;
    struct d_part_cond_qp_ws cond_ws;
    struct d_ocp_qp_res res;
    struct d_ocp_qp_res_ws res_ws;
    OcpMode modes[OCP_MODES];
    int block_size[64];
    void *mem[16];
    int n_mem;
    /* casadi work vectors */
    const casadi_real *cs_arg[16];
    casadi_real *cs_res[16];
    casadi_int cs_iw[256];
    casadi_real *cs_w;
    /* one stage's dense outputs */
    double H[OCP_NZ * OCP_NZ], g[OCP_NZ], J[OCP_NC * OCP_NJ];
    double lba[OCP_NC], uba[OCP_NC], lbz[OCP_NZ], ubz[OCP_NZ];
    double HN[OCP_NX * OCP_NX], gN[OCP_NX];
} Ocp;

static void *ocp_alloc(Ocp *s, size_t size) {
    void *p = NULL;
    if (s->n_mem >= 16 || posix_memalign(&p, 64, size + 64) != 0) return NULL;
    memset(p, 0, size + 64);
    s->mem[s->n_mem++] = p;
    return p;
}

void ocp_free(void *handle) {
    Ocp *s = (Ocp *)handle;
    if (s == NULL) return;
    for (int i = 0; i < s->n_mem; i++) free(s->mem[i]);
    free(s->cs_w);
    free(s);
}

static int ocp_make_modes(Ocp *s, struct d_ocp_qp_dim *dim, const int *iter_max) {
    static const enum hpipm_mode mode_of[OCP_MODES] = {SPEED, BALANCE, ROBUST};
    for (int m = 0; m < OCP_MODES; m++) {
        OcpMode *mode = &s->modes[m];
        void *mem = ocp_alloc(s, d_ocp_qp_ipm_arg_memsize(dim));
        if (mem == NULL) return -1;
        d_ocp_qp_ipm_arg_create(dim, &mode->arg, mem);
        d_ocp_qp_ipm_arg_set_default(mode_of[m], &mode->arg);
        int it = iter_max[m];
        d_ocp_qp_ipm_arg_set_iter_max(&it, &mode->arg);
        mem = ocp_alloc(s, d_ocp_qp_ipm_ws_memsize(dim, &mode->arg));
        if (mem == NULL) return -1;
        d_ocp_qp_ipm_ws_create(dim, &mode->arg, &mode->ws, mem);
    }
    return 0;
}

/* The solver for horizon n, condensed to n2 stages (n2 >= n: not condensed), infinite bounds
 * replaced by +-inf, iteration caps per mode (speed, balance, robust); NULL on failure. */
void *ocp_new(int n, int n2, double inf, const int *iter_max) {
    casadi_int sz_arg, sz_res, sz_iw, sz_w, t_arg, t_res, t_iw, t_w;
    if (n < 1 || n > 62) return NULL;
    nmpc_ocp_stage_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    nmpc_ocp_terminal_work(&t_arg, &t_res, &t_iw, &t_w);
    if (sz_arg > 16 || sz_res > 16 || t_arg > 16 || t_res > 16 || sz_iw > 256 || t_iw > 256) return NULL;
    Ocp *s = (Ocp *)calloc(1, sizeof(Ocp));
    if (s == NULL) return NULL;
    s->cs_w = (casadi_real *)calloc((size_t)(sz_w > t_w ? sz_w : t_w) + 1, sizeof(casadi_real));
    s->n = n;
    s->n2 = n2 < n ? n2 : n;
    s->inf = inf;

    void *mem = ocp_alloc(s, d_ocp_qp_dim_memsize(n));
    if (s->cs_w == NULL || mem == NULL) goto fail;
    d_ocp_qp_dim_create(n, &s->dim, mem);
    for (int k = 0; k <= n; k++) {
        d_ocp_qp_dim_set_nx(k, OCP_NX, &s->dim);
        d_ocp_qp_dim_set_nu(k, k < n ? OCP_NU : 0, &s->dim);
        d_ocp_qp_dim_set_nbu(k, k < n ? OCP_NU : 0, &s->dim);
        d_ocp_qp_dim_set_nbx(k, k == 0 ? OCP_NX : 0, &s->dim);
        d_ocp_qp_dim_set_ng(k, k < n ? OCP_NG : 0, &s->dim);
        d_ocp_qp_dim_set_ns(k, 0, &s->dim);
    }
    d_ocp_qp_dim_set_nbxe(0, OCP_NX, &s->dim);

    if ((mem = ocp_alloc(s, d_ocp_qp_memsize(&s->dim))) == NULL) goto fail;
    d_ocp_qp_create(&s->dim, &s->qp, mem);
    if ((mem = ocp_alloc(s, d_ocp_qp_sol_memsize(&s->dim))) == NULL) goto fail;
    d_ocp_qp_sol_create(&s->dim, &s->sol, mem);
    if ((mem = ocp_alloc(s, d_ocp_qp_res_memsize(&s->dim))) == NULL) goto fail;
    d_ocp_qp_res_create(&s->dim, &s->res, mem);
    if ((mem = ocp_alloc(s, d_ocp_qp_res_ws_memsize(&s->dim))) == NULL) goto fail;
    d_ocp_qp_res_ws_create(&s->dim, &s->res_ws, mem);

    int idx[OCP_NX];
    for (int i = 0; i < OCP_NX; i++) idx[i] = i;
    d_ocp_qp_set_idxbx(0, idx, &s->qp);
    d_ocp_qp_set_idxbxe(0, idx, &s->qp);
    for (int k = 0; k < n; k++) d_ocp_qp_set_idxbu(k, idx, &s->qp);

    struct d_ocp_qp_dim *solved = &s->dim;
    if (s->n2 < n) {
        if ((mem = ocp_alloc(s, d_ocp_qp_dim_memsize(s->n2))) == NULL) goto fail;
        d_ocp_qp_dim_create(s->n2, &s->dim2, mem);
        d_part_cond_qp_compute_block_size(n, s->n2, s->block_size);
        d_part_cond_qp_compute_dim(&s->dim, s->block_size, &s->dim2);
        if ((mem = ocp_alloc(s, d_part_cond_qp_arg_memsize(s->n2))) == NULL) goto fail;
        d_part_cond_qp_arg_create(s->n2, &s->cond_arg, mem);
        d_part_cond_qp_arg_set_default(&s->cond_arg);
        mem = ocp_alloc(s, d_part_cond_qp_ws_memsize(&s->dim, s->block_size, &s->dim2, &s->cond_arg));
        if (mem == NULL) goto fail;
        d_part_cond_qp_ws_create(&s->dim, s->block_size, &s->dim2, &s->cond_arg, &s->cond_ws, mem);
        if ((mem = ocp_alloc(s, d_ocp_qp_memsize(&s->dim2))) == NULL) goto fail;
        d_ocp_qp_create(&s->dim2, &s->qp2, mem);
        if ((mem = ocp_alloc(s, d_ocp_qp_sol_memsize(&s->dim2))) == NULL) goto fail;
        d_ocp_qp_sol_create(&s->dim2, &s->sol2, mem);
        solved = &s->dim2;
    }
    if (ocp_make_modes(s, solved, iter_max) != 0) goto fail;
    return s;
fail:
    ocp_free(s);
    return NULL;
}

static double clip(double v, double inf) { return v > inf ? inf : (v < -inf ? -inf : v); }

static double absmax(const double *v, int n, double m) {
    for (int i = 0; i < n; i++) m = fabs(v[i]) > m ? fabs(v[i]) : m;
    return m;
}

/* The QP of the SQP iterate w (nw) for x0 (13), p = [x_ref (N+1, 13), u_ref (N, 4)] row-major,
 * u_lo, u_hi (N, 4) and the rate bound (N): linearised stage by stage, condensed where set. */
void ocp_linearise(void *handle, const double *w, const double *x0, const double *p, const double *u_lo,
                   const double *u_hi, const double *rate) {
    Ocp *s = (Ocp *)handle;
    const int n = s->n;
    const double inf = s->inf;
    double A[OCP_NX * OCP_NX], B[OCP_NX * OCP_NU], b[OCP_NX], Q[OCP_NX * OCP_NX], S[OCP_NU * OCP_NX];
    double R[OCP_NU * OCP_NU], q[OCP_NX], r[OCP_NU], C[OCP_NG * OCP_NX], D[OCP_NG * OCP_NU];
    double lg[OCP_NG], ug[OCP_NG], lbu[OCP_NU], ubu[OCP_NU], d0[OCP_NX];
    double gnorm = 0.0;
    for (int k = 0; k < n; k++) {
        const double *z = w + k * OCP_NZ;
        s->cs_arg[0] = z;
        s->cs_arg[1] = z + OCP_NZ;  /* x_{k+1} */
        s->cs_arg[2] = p + k * OCP_NX;
        s->cs_arg[3] = p + (n + 1) * OCP_NX + k * OCP_NP;
        s->cs_arg[4] = u_lo + k * OCP_NP;
        s->cs_arg[5] = u_hi + k * OCP_NP;
        s->cs_arg[6] = rate + k;
        s->cs_res[0] = s->H;
        s->cs_res[1] = s->g;
        s->cs_res[2] = s->J;
        s->cs_res[3] = s->lba;
        s->cs_res[4] = s->uba;
        s->cs_res[5] = s->lbz;
        s->cs_res[6] = s->ubz;
        nmpc_ocp_stage(s->cs_arg, s->cs_res, s->cs_iw, s->cs_w, 0);
        for (int j = 0; j < OCP_NX; j++) {
            for (int i = 0; i < OCP_NX; i++) {
                A[i + OCP_NX * j] = s->J[i + OCP_NC * j];
                Q[i + OCP_NX * j] = s->H[i + OCP_NZ * j];
            }
            for (int a = 0; a < OCP_NU; a++) S[a + OCP_NU * j] = s->H[(OCP_NX + a) + OCP_NZ * j];
            for (int i = 0; i < OCP_NG; i++) C[i + OCP_NG * j] = s->J[(OCP_NX + i) + OCP_NC * j];
            q[j] = s->g[j];
            b[j] = -s->lba[j];  /* lba = uba = -(F(x_k, u_k) - x_{k+1}) on the dynamics rows */
        }
        for (int a = 0; a < OCP_NU; a++) {
            for (int i = 0; i < OCP_NX; i++) B[i + OCP_NX * a] = s->J[i + OCP_NC * (OCP_NX + a)];
            for (int c = 0; c < OCP_NU; c++) R[c + OCP_NU * a] = s->H[(OCP_NX + c) + OCP_NZ * (OCP_NX + a)];
            for (int i = 0; i < OCP_NG; i++) D[i + OCP_NG * a] = s->J[(OCP_NX + i) + OCP_NC * (OCP_NX + a)];
            r[a] = s->g[OCP_NX + a];
            lbu[a] = clip(s->lbz[OCP_NX + a], inf);
            ubu[a] = clip(s->ubz[OCP_NX + a], inf);
        }
        for (int i = 0; i < OCP_NG; i++) {
            lg[i] = clip(s->lba[OCP_NX + i], inf);
            ug[i] = clip(s->uba[OCP_NX + i], inf);
        }
        gnorm = absmax(s->g, OCP_NZ, gnorm);
        d_ocp_qp_set_A(k, A, &s->qp);
        d_ocp_qp_set_B(k, B, &s->qp);
        d_ocp_qp_set_b(k, b, &s->qp);
        d_ocp_qp_set_Q(k, Q, &s->qp);
        d_ocp_qp_set_S(k, S, &s->qp);
        d_ocp_qp_set_R(k, R, &s->qp);
        d_ocp_qp_set_q(k, q, &s->qp);
        d_ocp_qp_set_r(k, r, &s->qp);
        d_ocp_qp_set_C(k, C, &s->qp);
        d_ocp_qp_set_D(k, D, &s->qp);
        d_ocp_qp_set_lg(k, lg, &s->qp);
        d_ocp_qp_set_ug(k, ug, &s->qp);
        d_ocp_qp_set_lbu(k, lbu, &s->qp);
        d_ocp_qp_set_ubu(k, ubu, &s->qp);
    }
    for (int i = 0; i < OCP_NX; i++) d0[i] = x0[i] - w[i];
    d_ocp_qp_set_lbx(0, d0, &s->qp);
    d_ocp_qp_set_ubx(0, d0, &s->qp);
    s->cs_arg[0] = w + n * OCP_NZ;
    s->cs_arg[1] = p + n * OCP_NX;
    s->cs_res[0] = s->HN;
    s->cs_res[1] = s->gN;
    nmpc_ocp_terminal(s->cs_arg, s->cs_res, s->cs_iw, s->cs_w, 0);
    d_ocp_qp_set_Q(n, s->HN, &s->qp);
    d_ocp_qp_set_q(n, s->gN, &s->qp);
    s->gnorm = absmax(s->gN, OCP_NX, gnorm);
    if (s->n2 < n) d_part_cond_qp_cond(&s->qp, &s->qp2, &s->cond_arg, &s->cond_ws);
}

/* Solve the QP of the last ocp_linearise in mode 0 (speed), 1 (balance) or 2 (robust); writes
 * w_next = w + step (nw), kkt = [stationarity, infeasibility, complementarity] (see the file's
 * comment) and stats = [IPM iterations, HPIPM status]; -> HPIPM's status (0: solved). */
int ocp_solve(void *handle, int mode, const double *w, double *w_next, double *kkt, double *stats) {
    Ocp *s = (Ocp *)handle;
    const int n = s->n;
    OcpMode *m = &s->modes[mode < 0 ? 0 : (mode >= OCP_MODES ? OCP_MODES - 1 : mode)];
    int status = 0, iter = 0;
    if (s->n2 < n) {
        d_ocp_qp_ipm_solve(&s->qp2, &s->sol2, &m->arg, &m->ws);
        d_part_cond_qp_expand_sol(&s->qp, &s->sol2, &s->sol, &s->cond_arg, &s->cond_ws);
    } else {
        d_ocp_qp_ipm_solve(&s->qp, &s->sol, &m->arg, &m->ws);
    }
    d_ocp_qp_ipm_get_status(&m->ws, &status);
    d_ocp_qp_ipm_get_iter(&m->ws, &iter);
    double du[OCP_NU], dx[OCP_NX];
    for (int k = 0; k <= n; k++) {
        d_ocp_qp_sol_get_x(k, &s->sol, dx);
        for (int i = 0; i < OCP_NX; i++) w_next[k * OCP_NZ + i] = w[k * OCP_NZ + i] + dx[i];
        if (k == n) break;
        d_ocp_qp_sol_get_u(k, &s->sol, du);
        for (int a = 0; a < OCP_NU; a++) w_next[k * OCP_NZ + OCP_NX + a] = w[k * OCP_NZ + OCP_NX + a] + du[a];
    }
    double stat, eq, ineq, comp;
    d_ocp_qp_res_compute(&s->qp, &s->sol, &s->res, &s->res_ws);
    d_ocp_qp_res_compute_inf_norm(&s->res);
    d_ocp_qp_res_get_max_res_stat(&s->res, &stat);
    d_ocp_qp_res_get_max_res_eq(&s->res, &eq);
    d_ocp_qp_res_get_max_res_ineq(&s->res, &ineq);
    d_ocp_qp_res_get_max_res_comp(&s->res, &comp);
    double scale = s->gnorm > 1.0 ? s->gnorm : 1.0;
    kkt[0] = stat / scale;
    kkt[1] = eq > ineq ? eq : ineq;
    kkt[2] = comp / scale;
    stats[0] = iter;
    stats[1] = status;
    return status;
}
