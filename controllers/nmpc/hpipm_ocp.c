/* One Gauss-Newton SQP iteration of an NMPC on HPIPM's own OCP-QP interface (the quadrotor's
 * (40) and the wing's (26): controllers/nmpc/hpipm_ocp.py).
 *
 * Compiled after casadi's generated code of the stage linearisation ``ocp_stage(z_k, x_{k+1},
 * p_k) -> (H, g, J, lba, uba, lbz, ubz)`` (dense, column-major: the stage cost's Gauss-Newton
 * Hessian and gradient in z_k = [x_k, u_k], the Jacobian of the rows [dynamics defect (nx),
 * general rows (ng)] in [z_k, x_{k+1}], their bounds and the boxes of z_k) and of the terminal
 * cost ``ocp_terminal(x_N, p_N) -> (H_N, g_N)``. This file only moves their numbers into HPIPM's
 * stage-wise QP (x_0 fixed by an equality box, boxes on u_k, no bounds on x_1..x_N), solves it
 * (Riccati interior point; partially condensed to ``n2`` stages when n2 < n) and reads the step
 * back. Infinite bounds are replaced by +-``inf`` (as casadi's conic layer does).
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

enum { OCP_MODES = 3 /* speed, balance, robust */ };

typedef struct {
    struct d_ocp_qp_ipm_arg arg;
    struct d_ocp_qp_ipm_ws ws;
} OcpMode;

typedef struct {
    int n, n2, nx, nu, ng, np, nz, nc, nj;
    double inf, gnorm;
    struct d_ocp_qp_dim dim, dim2;
    struct d_ocp_qp qp, qp2;
    struct d_ocp_qp_sol sol, sol2;
    struct d_part_cond_qp_arg cond_arg;
    struct d_part_cond_qp_ws cond_ws;
    struct d_ocp_qp_res res;
    struct d_ocp_qp_res_ws res_ws;
    OcpMode modes[OCP_MODES];
    int *block_size; /* n2 + 1 stages per condensed block */
    void *mem[24];
    int n_mem;
    /* casadi work vectors */
    const casadi_real *cs_arg[16];
    casadi_real *cs_res[16];
    casadi_int cs_iw[256];
    casadi_real *cs_w;
    /* one stage's outputs (dense, column-major) and HPIPM's blocks, in one allocation */
    double *H, *g, *J, *lba, *uba, *lbz, *ubz, *HN, *gN;
    double *A, *B, *b, *Q, *S, *R, *q, *r, *C, *D, *lg, *ug, *lbu, *ubu, *d0, *step;
    int *idx;
} Ocp;

static void *ocp_alloc(Ocp *s, size_t size) {
    void *p = NULL;
    if (s->n_mem >= 24 || posix_memalign(&p, 64, size + 64) != 0) return NULL;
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

/* The solver for horizon n with nx states, nu inputs (the stage block after x_k in the casadi
 * stage: z_k = [x_k, u_k], nz = nx + nu), ng general rows per stage, np parameters per stage;
 * condensed to n2 stages (n2 >= n: not condensed); infinite bounds replaced by
 * +-inf; iteration caps per mode (speed, balance, robust). NULL on failure. */
void *ocp_new(int n, int n2, int nx, int nu, int ng, int np, double inf, const int *iter_max) {
    casadi_int sz_arg, sz_res, sz_iw, sz_w, t_arg, t_res, t_iw, t_w;
    if (n < 1 || nx < 1 || nu < 1 || ng < 0) return NULL;
    ocp_stage_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    ocp_terminal_work(&t_arg, &t_res, &t_iw, &t_w);
    if (sz_arg > 16 || sz_res > 16 || t_arg > 16 || t_res > 16 || sz_iw > 256 || t_iw > 256) return NULL;
    Ocp *s = (Ocp *)calloc(1, sizeof(Ocp));
    if (s == NULL) return NULL;
    s->cs_w = (casadi_real *)calloc((size_t)(sz_w > t_w ? sz_w : t_w) + 1, sizeof(casadi_real));
    s->n = n;
    s->n2 = n2 < n ? n2 : n;
    s->nx = nx, s->nu = nu, s->ng = ng, s->np = np;
    s->nz = nx + nu, s->nc = nx + ng, s->nj = s->nz + nx;
    s->inf = inf;
    const int nz = s->nz, nc = s->nc;
    size_t doubles = (size_t)nz * nz + nz + (size_t)nc * s->nj + 2 * nc + 2 * nz + (size_t)nx * nx + nx /* stage */
                     + (size_t)nx * nx + (size_t)nx * nu + nx + (size_t)nx * nx + (size_t)nu * nx + (size_t)nu * nu
                     + nx + nu + (size_t)ng * nx + (size_t)ng * nu + 2 * ng + 2 * nu + 2 * nx + nu /* blocks, d0, step */;
    double *buf = (double *)ocp_alloc(s, doubles * sizeof(double));
    int *ibuf = (int *)ocp_alloc(s, (size_t)(nx > nu ? nx : nu) * sizeof(int));
    if (s->cs_w == NULL || buf == NULL || ibuf == NULL) goto fail;
    s->H = buf, buf += nz * nz;
    s->g = buf, buf += nz;
    s->J = buf, buf += nc * s->nj;
    s->lba = buf, buf += nc;
    s->uba = buf, buf += nc;
    s->lbz = buf, buf += nz;
    s->ubz = buf, buf += nz;
    s->HN = buf, buf += nx * nx;
    s->gN = buf, buf += nx;
    s->A = buf, buf += nx * nx;
    s->B = buf, buf += nx * nu;
    s->b = buf, buf += nx;
    s->Q = buf, buf += nx * nx;
    s->S = buf, buf += nu * nx;
    s->R = buf, buf += nu * nu;
    s->q = buf, buf += nx;
    s->r = buf, buf += nu;
    s->C = buf, buf += ng * nx;
    s->D = buf, buf += ng * nu;
    s->lg = buf, buf += ng;
    s->ug = buf, buf += ng;
    s->lbu = buf, buf += nu;
    s->ubu = buf, buf += nu;
    s->d0 = buf, buf += nx;
    s->step = buf;
    s->idx = ibuf;

    void *mem = ocp_alloc(s, d_ocp_qp_dim_memsize(n));
    if (mem == NULL) goto fail;
    d_ocp_qp_dim_create(n, &s->dim, mem);
    for (int k = 0; k <= n; k++) {
        d_ocp_qp_dim_set_nx(k, nx, &s->dim);
        d_ocp_qp_dim_set_nu(k, k < n ? nu : 0, &s->dim);
        d_ocp_qp_dim_set_nbu(k, k < n ? nu : 0, &s->dim);
        d_ocp_qp_dim_set_nbx(k, k == 0 ? nx : 0, &s->dim);
        d_ocp_qp_dim_set_ng(k, k < n ? ng : 0, &s->dim);
        d_ocp_qp_dim_set_ns(k, 0, &s->dim);
    }
    d_ocp_qp_dim_set_nbxe(0, nx, &s->dim);

    if ((mem = ocp_alloc(s, d_ocp_qp_memsize(&s->dim))) == NULL) goto fail;
    d_ocp_qp_create(&s->dim, &s->qp, mem);
    if ((mem = ocp_alloc(s, d_ocp_qp_sol_memsize(&s->dim))) == NULL) goto fail;
    d_ocp_qp_sol_create(&s->dim, &s->sol, mem);
    if ((mem = ocp_alloc(s, d_ocp_qp_res_memsize(&s->dim))) == NULL) goto fail;
    d_ocp_qp_res_create(&s->dim, &s->res, mem);
    if ((mem = ocp_alloc(s, d_ocp_qp_res_ws_memsize(&s->dim))) == NULL) goto fail;
    d_ocp_qp_res_ws_create(&s->dim, &s->res_ws, mem);

    for (int i = 0; i < (nx > nu ? nx : nu); i++) s->idx[i] = i;
    d_ocp_qp_set_idxbx(0, s->idx, &s->qp);
    d_ocp_qp_set_idxbxe(0, s->idx, &s->qp);
    for (int k = 0; k < n; k++) d_ocp_qp_set_idxbu(k, s->idx, &s->qp);

    struct d_ocp_qp_dim *solved = &s->dim;
    if (s->n2 < n) {
        if ((mem = ocp_alloc(s, d_ocp_qp_dim_memsize(s->n2))) == NULL) goto fail;
        d_ocp_qp_dim_create(s->n2, &s->dim2, mem);
        if ((s->block_size = (int *)ocp_alloc(s, (size_t)(s->n2 + 1) * sizeof(int))) == NULL) goto fail;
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

/* The QP of the SQP iterate w (nw = n nz + nx) for x0 (nx), the stage parameters p (n x np,
 * row-major) and the terminal ones pt (npt): linearised stage by stage, condensed where set. */
static void ocp_linearise(void *handle, const double *w, const double *x0, const double *p, const double *pt) {
    Ocp *s = (Ocp *)handle;
    const int n = s->n, nx = s->nx, nu = s->nu, ng = s->ng, nz = s->nz, nc = s->nc;
    const double inf = s->inf;
    double gnorm = 0.0;
    for (int k = 0; k < n; k++) {
        const double *z = w + k * nz;
        s->cs_arg[0] = z;
        s->cs_arg[1] = z + nz; /* x_{k+1} */
        s->cs_arg[2] = p + k * s->np;
        s->cs_res[0] = s->H;
        s->cs_res[1] = s->g;
        s->cs_res[2] = s->J;
        s->cs_res[3] = s->lba;
        s->cs_res[4] = s->uba;
        s->cs_res[5] = s->lbz;
        s->cs_res[6] = s->ubz;
        ocp_stage(s->cs_arg, s->cs_res, s->cs_iw, s->cs_w, 0);
        for (int j = 0; j < nx; j++) {
            for (int i = 0; i < nx; i++) {
                s->A[i + nx * j] = s->J[i + nc * j];
                s->Q[i + nx * j] = s->H[i + nz * j];
            }
            for (int a = 0; a < nu; a++) s->S[a + nu * j] = s->H[(nx + a) + nz * j];
            for (int i = 0; i < ng; i++) s->C[i + ng * j] = s->J[(nx + i) + nc * j];
            s->q[j] = s->g[j];
            s->b[j] = -s->lba[j]; /* lba = uba = -(F(x_k, u_k) - x_{k+1}) on the dynamics rows */
        }
        for (int a = 0; a < nu; a++) {
            for (int i = 0; i < nx; i++) s->B[i + nx * a] = s->J[i + nc * (nx + a)];
            for (int c = 0; c < nu; c++) s->R[c + nu * a] = s->H[(nx + c) + nz * (nx + a)];
            for (int i = 0; i < ng; i++) s->D[i + ng * a] = s->J[(nx + i) + nc * (nx + a)];
            s->r[a] = s->g[nx + a];
            s->lbu[a] = clip(s->lbz[nx + a], inf);
            s->ubu[a] = clip(s->ubz[nx + a], inf);
        }
        for (int i = 0; i < ng; i++) {
            s->lg[i] = clip(s->lba[nx + i], inf);
            s->ug[i] = clip(s->uba[nx + i], inf);
        }
        gnorm = absmax(s->g, nz, gnorm);
        d_ocp_qp_set_A(k, s->A, &s->qp);
        d_ocp_qp_set_B(k, s->B, &s->qp);
        d_ocp_qp_set_b(k, s->b, &s->qp);
        d_ocp_qp_set_Q(k, s->Q, &s->qp);
        d_ocp_qp_set_S(k, s->S, &s->qp);
        d_ocp_qp_set_R(k, s->R, &s->qp);
        d_ocp_qp_set_q(k, s->q, &s->qp);
        d_ocp_qp_set_r(k, s->r, &s->qp);
        if (ng > 0) {
            d_ocp_qp_set_C(k, s->C, &s->qp);
            d_ocp_qp_set_D(k, s->D, &s->qp);
            d_ocp_qp_set_lg(k, s->lg, &s->qp);
            d_ocp_qp_set_ug(k, s->ug, &s->qp);
        }
        d_ocp_qp_set_lbu(k, s->lbu, &s->qp);
        d_ocp_qp_set_ubu(k, s->ubu, &s->qp);
    }
    for (int i = 0; i < nx; i++) s->d0[i] = x0[i] - w[i];
    d_ocp_qp_set_lbx(0, s->d0, &s->qp);
    d_ocp_qp_set_ubx(0, s->d0, &s->qp);
    s->cs_arg[0] = w + n * nz;
    s->cs_arg[1] = pt;
    s->cs_res[0] = s->HN;
    s->cs_res[1] = s->gN;
    ocp_terminal(s->cs_arg, s->cs_res, s->cs_iw, s->cs_w, 0);
    d_ocp_qp_set_Q(n, s->HN, &s->qp);
    d_ocp_qp_set_q(n, s->gN, &s->qp);
    s->gnorm = absmax(s->gN, nx, gnorm);
    if (s->n2 < n) d_part_cond_qp_cond(&s->qp, &s->qp2, &s->cond_arg, &s->cond_ws);
}

/* Solve the QP of the last ocp_linearise (ocp_step) in mode 0 (speed), 1 (balance) or 2 (robust); writes
 * w_next = w + step (nw), kkt = [stationarity, infeasibility, complementarity] (see the file's
 * comment) and stats = [IPM iterations, HPIPM status]; -> HPIPM's status (0: solved). */
int ocp_solve(void *handle, int mode, const double *w, double *w_next, double *kkt, double *stats) {
    Ocp *s = (Ocp *)handle;
    const int n = s->n, nx = s->nx, nu = s->nu, nz = s->nz;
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
    double *step = s->step; /* nx + nu doubles */
    for (int k = 0; k <= n; k++) {
        d_ocp_qp_sol_get_x(k, &s->sol, step);
        for (int i = 0; i < nx; i++) w_next[k * nz + i] = w[k * nz + i] + step[i];
        if (k == n) break;
        d_ocp_qp_sol_get_u(k, &s->sol, step);
        for (int a = 0; a < nu; a++) w_next[k * nz + nx + a] = w[k * nz + nx + a] + step[a];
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

/* One SQP iteration in one call: ocp_linearise, then ocp_solve in speed mode. */
int ocp_step(void *handle, const double *w, const double *x0, const double *p, const double *pt, double *w_next,
             double *kkt, double *stats) {
    ocp_linearise(handle, w, x0, p, pt);
    return ocp_solve(handle, 0, w, w_next, kkt, stats);
}
