"""Fast NMPC solver: real-time iteration (Gauss-Newton SQP) with HPIPM on the sparse OCP QP.

Per control step: shift the previous solution by one stage (warm start), linearise the RK4
dynamics and the soft rate rows at it, build the Gauss-Newton QP in the OCP's stage-wise
structure, solve it with HPIPM's Riccati interior-point method, take the full step. One
iteration is RTI; ``NMPCConfig.sqp_iterations > 1`` iterates (stopping when max|Δw| < 1e-9),
which converges to the same KKT point as Ipopt on the same NLP.

Why this route (measured on the 2-core CPU of this project, N = 20, see bench/bench_nmpc.py):

* QP solver: HPIPM on the uncondensed QP (~0.4-0.6 ms, 3-6 IPM iterations, no failures on the
  closed-loop sequences) beat condensing in numpy + a dense solver (daqp 0.6 ms, qpOASES
  0.3-0.4 ms, but condensing alone 0.2-0.4 ms and numpy<->casadi copies ~1 ms), qrqp and
  proxqp (10-20 ms) and osqp (hundreds of ms to 1e-9). HPIPM's box bounds replace infinite
  bounds by ``inf``: 1e8 (casadi's default) made early QPs hit the iteration cap, 1e4
  (a Δw of 10 km or 10^4 rad/s) never did.
* Linearisation: one SX stage function (RK4 Jacobians, Gauss-Newton cost blocks) mapped over
  the horizon and assembled into the QP's sparse nonzeros by fixed permutations. casadi's
  VM runs it in ~0.4-0.6 ms; compiled with gcc (0.5-1 s once, cached on disk by
  :mod:`controllers.nmpc.codegen`) in ~0.05 ms. A full-horizon SX function compiles in ~10 s.
* Python overhead: casadi's ordinary call converts every numpy argument (~0.1 µs per
  element, ~0.5 ms a step here); ``Function.buffer()`` on preallocated arrays costs ~1 µs.
"""
from __future__ import annotations

import logging

import casadi as ca
import numpy as np

from controllers.nmpc.base import NMPCSolverBase
from controllers.nmpc.codegen import compiled
from controllers.nmpc.problem import NG, NU, NX, RATE, NMPCConfig, rk4_step, state_error
from testbed.plants.quadrotor_params import QuadrotorParams

logger = logging.getLogger(__name__)

NZ = NX + NU + 1  # stage block [x_k, u_k, s_{k+1}]
QP_OPTIONS = {
    "hpipm": {"hpipm": {"mode": "speed", "iter_max": 50}, "inf": 1e4},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 20000}},
    "proxqp": {},
}
SQP_TOL = 1e-9  # max |Δw| that ends an SQP loop with several iterations


def _perm(nrow: int, ncol: int, rows: np.ndarray, cols: np.ndarray) -> tuple[ca.Sparsity, np.ndarray]:
    """Sparsity of the triplets and, per global nonzero, the index of its triplet."""
    m = ca.DM.triplet(rows.tolist(), cols.tolist(), ca.DM(np.arange(1.0, rows.size + 1)), nrow, ncol)
    return m.sparsity(), np.asarray(m.nonzeros(), dtype=int) - 1


def build_qp_function(params: QuadrotorParams, config: NMPCConfig) -> tuple[ca.Function, ca.Sparsity, ca.Sparsity]:
    """qp_data(w, x0, p, u_lo, u_hi, rate) -> (H, g, A, lba, uba, lbx, ubx) of the QP in Δw.

    H and A are returned as nonzero vectors of the two returned sparsities; ``p`` as in
    :func:`controllers.nmpc.problem.pack_parameters`; u_lo/u_hi (N*4) row-major; rate (N).
    """
    n = config.steps
    F = rk4_step(params, config.dt)
    sq = np.sqrt(np.asarray(config.state_weights, float))
    sq_n = np.sqrt(np.asarray(config.terminal_weights, float))
    sq_u = np.sqrt(np.asarray(config.input_weights, float))

    # ---- one stage, symbolic -----------------------------------------------------------
    z, xn = ca.SX.sym("z", NZ), ca.SX.sym("xn", NX)
    xr, ur = ca.SX.sym("xr", NX), ca.SX.sym("ur", NU)
    ulo, uhi, rb = ca.SX.sym("ulo", NU), ca.SX.sym("uhi", NU), ca.SX.sym("rb")
    x, u, s = z[:NX], z[NX:NX + NU], z[NX + NU]
    r = ca.vertcat(sq * state_error(x, xr), sq_u * (u - ur), np.sqrt(config.slack_l2) * s)
    jr = ca.jacobian(r, z)
    hess = 2 * ca.mtimes(jr.T, jr)
    grad = 2 * ca.mtimes(jr.T, r) + ca.vertcat(ca.DM.zeros(NX + NU), config.slack_l1)
    x_next = F(x, u)
    con = ca.vertcat(x_next - xn, x_next[RATE] - s, x_next[RATE] + s)
    jac = ca.jacobian(con, ca.vertcat(z, xn))
    inf = ca.inf * ca.DM.ones(3)
    lba = ca.vertcat(-con[:NX], -inf, -rb - con[NX + 3:])
    uba = ca.vertcat(-con[:NX], rb - con[NX:NX + 3], inf)
    lbz = ca.vertcat(-ca.inf * ca.DM.ones(NX), ulo - u, -s)
    ubz = ca.vertcat(ca.inf * ca.DM.ones(NX), uhi - u, ca.inf)
    stage = ca.Function("nmpc_stage", [z, xn, xr, ur, ulo, uhi, rb],
                        [ca.vertcat(*hess.nonzeros()), grad, ca.vertcat(*jac.nonzeros()),
                         lba, uba, lbz, ubz])
    xt, xrt = ca.SX.sym("xN", NX), ca.SX.sym("xrN", NX)
    rt = sq_n * state_error(xt, xrt)
    jt = ca.jacobian(rt, xt)
    hess_t = 2 * ca.mtimes(jt.T, jt)
    terminal = ca.Function("nmpc_terminal", [xt, xrt],
                           [ca.vertcat(*hess_t.nonzeros()), 2 * ca.mtimes(jt.T, rt)])

    # ---- global sparsity and the permutations from stage nonzeros ----------------------
    nw, ng = n * NZ + NX, n * (NX + NG)
    hr, hc = hess.sparsity().get_triplet()
    tr, tc = hess_t.sparsity().get_triplet()
    rows = np.concatenate([np.add(hr, k * NZ) for k in range(n)] + [np.add(tr, n * NZ)])
    cols = np.concatenate([np.add(hc, k * NZ) for k in range(n)] + [np.add(tc, n * NZ)])
    h_sp, h_perm = _perm(nw, nw, rows, cols)
    ar, ac = map(np.asarray, jac.sparsity().get_triplet())
    rows = np.concatenate([ar + k * (NX + NG) for k in range(n)])
    cols = np.concatenate([np.where(ac < NZ, ac + k * NZ, ac - NZ + (k + 1) * NZ) for k in range(n)])
    a_sp, a_perm = _perm(ng, nw, rows, cols)

    # ---- horizon, MX ---------------------------------------------------------------------
    w, x0 = ca.MX.sym("w", nw), ca.MX.sym("x0", NX)
    p = ca.MX.sym("p", NX * (n + 1) + NU * n)
    u_lo, u_hi, rate = ca.MX.sym("u_lo", NU * n), ca.MX.sym("u_hi", NU * n), ca.MX.sym("rate", n)
    z_all = ca.reshape(w[: n * NZ], NZ, n)
    next_idx = (np.arange(1, n + 1)[:, None] * NZ + np.arange(NX)).ravel()
    x_next_all = ca.reshape(w[next_idx.tolist()], NX, n)
    x_ref = ca.reshape(p[: NX * (n + 1)], NX, n + 1)
    u_ref = ca.reshape(p[NX * (n + 1):], NU, n)
    hs, gs, as_, lbas, ubas, lbzs, ubzs = stage.map(n)(
        z_all, x_next_all, x_ref[:, :n], u_ref, ca.reshape(u_lo, NU, n), ca.reshape(u_hi, NU, n),
        ca.reshape(rate, 1, n))
    h_t, g_t = terminal(w[n * NZ:], x_ref[:, n])
    h_nz = ca.vertcat(ca.vec(hs), h_t)[h_perm.tolist()]
    a_nz = ca.vec(as_)[a_perm.tolist()]
    free = ca.inf * ca.DM.ones(NX)
    lbx = ca.vertcat(x0 - w[:NX], ca.vec(lbzs)[NX:], -free)
    ubx = ca.vertcat(x0 - w[:NX], ca.vec(ubzs)[NX:], free)
    qp_data = ca.Function("nmpc_qp_data", [w, x0, p, u_lo, u_hi, rate],
                          [h_nz, ca.vertcat(ca.vec(gs), g_t), a_nz, ca.vec(lbas), ca.vec(ubas), lbx, ubx],
                          ["w", "x0", "p", "u_lo", "u_hi", "rate"],
                          ["h", "g", "a", "lba", "uba", "lbx", "ubx"])
    return qp_data, h_sp, a_sp


class QuadrotorNMPC(NMPCSolverBase):
    """The fast NMPC (RTI + HPIPM). See :class:`controllers.nmpc.base.NMPCSolverBase` for the API."""

    def __init__(self, params: QuadrotorParams, config: NMPCConfig = NMPCConfig()) -> None:
        super().__init__(params, config)
        qp_data, h_sp, a_sp = build_qp_function(params, config)
        self._qp_data = compiled(qp_data, enabled=config.compile)
        opts = dict(QP_OPTIONS.get(config.qp_solver, {}), error_on_fail=False)
        self._qp = ca.conic("nmpc_qp", config.qp_solver, {"h": h_sp, "a": a_sp}, opts)
        n, nw, ng = config.steps, self.layout.nw, self.layout.ng
        # Preallocated argument/result arrays, bound to casadi buffers (no per-call copies).
        self._w_in, self._x0_in = np.zeros(nw), np.zeros(NX)
        self._p_in = np.zeros(NX * (n + 1) + NU * n)
        self._ulo_in, self._uhi_in, self._rate_in = np.zeros(NU * n), np.zeros(NU * n), np.zeros(n)
        self._h, self._g, self._a = np.zeros(h_sp.nnz()), np.zeros(nw), np.zeros(a_sp.nnz())
        self._lba, self._uba, self._lbx, self._ubx = np.zeros(ng), np.zeros(ng), np.zeros(nw), np.zeros(nw)
        self._dw = np.zeros(nw)
        self._data_buf, self._data_eval = self._qp_data.buffer()
        for i, arr in enumerate((self._w_in, self._x0_in, self._p_in, self._ulo_in, self._uhi_in,
                                 self._rate_in)):
            self._data_buf.set_arg(i, memoryview(arr))
        qp_io = (self._h, self._g, self._a, self._lba, self._uba, self._lbx, self._ubx)
        for i, arr in enumerate(qp_io):
            self._data_buf.set_res(i, memoryview(arr))
        self._qp_buf, self._qp_eval = self._qp.buffer()
        for name, arr in zip(("h", "g", "a", "lba", "uba", "lbx", "ubx"), qp_io):
            self._qp_buf.set_arg(self._qp.index_in(name), memoryview(arr))
        # x0 = 0 is the natural guess for Δw; multiplier guesses stay unset (null): HPIPM
        # warm-starts from them when given, and zeros make its IPM crawl. Every output gets
        # an array: HPIPM's interface writes its multipliers unconditionally.
        self._qp_x0 = np.zeros(nw)
        self._qp_buf.set_arg(self._qp.index_in("x0"), memoryview(self._qp_x0))
        self._qp_out = {name: np.zeros(self._qp.nnz_out(name)) for name in self._qp.name_out()}
        self._qp_out["x"] = self._dw
        for name, arr in self._qp_out.items():
            self._qp_buf.set_res(self._qp.index_out(name), memoryview(arr))

    def _solve(self, guess, x0, x_ref, u_ref, u_lo, u_hi, rate):
        n_iter = self.config.sqp_iterations
        w = guess.copy()
        self._x0_in[:] = x0
        self._p_in[: x_ref.size] = x_ref.ravel()
        self._p_in[x_ref.size:] = u_ref.ravel()
        self._ulo_in[:], self._uhi_in[:], self._rate_in[:] = u_lo.ravel(), u_hi.ravel(), rate
        for it in range(1, n_iter + 1):
            self._w_in[:] = w
            self._data_eval()
            for arr in self._qp_out.values():
                arr.fill(0.0)  # HPIPM's interface adds into its outputs
            self._qp_eval()
            stats = self._qp_buf.stats()
            if not stats.get("success", False) or not np.all(np.isfinite(self._dw)):
                detail = {k: stats[k] for k in ("return_status", "iter_count") if k in stats}
                return w, it, False, f"{self.config.qp_solver} QP failed at SQP iteration {it}: {detail}"
            w += self._dw
            if n_iter > 1 and np.max(np.abs(self._dw)) < SQP_TOL:
                break
        return w, it, True, ""
