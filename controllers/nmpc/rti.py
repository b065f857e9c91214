"""Fast NMPC solver: real-time iteration (Gauss-Newton SQP) with HPIPM on the sparse OCP QP.

Per control step: shift the previous solution by one stage (warm start), linearise the RK4
dynamics and the soft rate rows at it, build the Gauss-Newton QP in the OCP's stage-wise
structure, solve it with HPIPM's Riccati interior-point method, take the full step. One
iteration is RTI; ``NMPCConfig.sqp_iterations > 1`` iterates (stopping when max|Δw| < 5e-8),
which converges (linearly: Gauss-Newton) to the same KKT point as Ipopt on the same NLP.

Two ways to hand the QP to HPIPM, from the one symbolic stage (:func:`stage_functions`):
HPIPM's own OCP-QP interface with partial condensing, the linearisation and the hand-off in one
compiled library (:mod:`controllers.nmpc.hpipm_ocp`; ``NMPCConfig.qp_interface="ocp"``, the
default: acados' QP path, 1.6-2x faster per solve than the conic layer, docs/FINDINGS.md F17),
and casadi's conic layer on the stacked QP (``"conic"``, the fallback where that library cannot
be built, and the path of the other QP solvers). The notes below are the conic layer's.

Why this route (measured on this project's shared 2-core CPU, N = 20, bench/bench_nmpc.py;
numbers move by ~1.5x with the machine's load):

* QP solver, same class, hover scenario: HPIPM on the uncondensed QP 0.6-1.0 ms per RTI step
  (3-6 IPM iterations), osqp 3.3 ms, proxqp 20 ms, qrqp 32 ms. Condensing in numpy plus a
  dense solver was no better: daqp 0.6 ms and qpOASES 0.3-0.4 ms for the solve alone, plus the
  condensing (a 260x80 Gram product, 0.08 ms single-threaded BLAS, 0.4 ms with OpenBLAS
  threads fighting over 2 cores) and ~1 ms to hand a dense 100x100 H to casadi.
* HPIPM options: mode "speed" is fastest; "speed_abs" returned wrong QP solutions (the KKT
  check below caught all of them), "balance"/"robust" cost 1.3-1.6 ms. casadi passes infinite
  bounds to HPIPM as ``inf`` = 1e8 by default, and 7 % of the closed-loop QPs then hit the
  iteration cap; with 1e4 (a Δw of 10 km or 10^4 rad/s, never reached) none did.
* Linearisation: one SX stage function (RK4 Jacobians, Gauss-Newton cost blocks) mapped over
  the horizon and scattered into the QP's sparse nonzeros by fixed permutations. casadi's VM
  runs it in ~0.6 ms, compiled (~1 s with gcc, once; cached on disk by
  :mod:`controllers.nmpc.codegen`) in ~0.02 ms. The same as one flat SX function compiles in ~10 s.
* Calling overhead: an ordinary casadi call converts every numpy argument (~0.1 µs per element,
  ~0.5 ms per step here, more than the linearisation); ``Function.buffer()`` on preallocated
  arrays costs ~1 µs. With casadi 3.8.2 the buffer of the bare HPIPM conic returns zeros after
  its first call, and HPIPM inside an MX Function segfaults unless all its outputs are used, so
  the whole SQP iteration is one MX Function that uses them all (they feed the KKT check).

The OCP-independent pieces -- :func:`triplet_permutation`, :func:`build_step_function`,
:func:`bind_buffer` and :func:`run_sqp` -- also make the wing NMPC's fast solver
(:class:`controllers.wing.nmpc.WingNMPC`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import casadi as ca
import numpy as np

from controllers.nmpc import blasfeo, hpipm_ocp
from controllers.nmpc.base import NMPCSolution, NMPCSolverBase, RetryStats, finite
from controllers.nmpc.codegen import compiled
from controllers.nmpc.hpipm_ocp import OcpQpUser
from controllers.nmpc.problem import NG, NU, NX, RATE, NMPCConfig, rk4_step, state_error
from testbed.core import TestbedError
from testbed.core.quadrotor_params import QuadrotorParams

logger = logging.getLogger(__name__)
blasfeo.activate()  # before the hpipm plugin first loads: HPIPM on the AVX2 BLASFEO where installed

NZ = NX + NU + 1  # stage block [x_k, u_k, s_{k+1}]
QP_OPTIONS = {
    "hpipm": {"hpipm": {"mode": "speed", "iter_max": 50}, "inf": 1e4},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 20000}},
    "proxqp": {},
}
SQP_TOL = 5e-8  # max |Δw| that ends an SQP loop (HPIPM solves the QP to ~1e-8)
KKT_TOL = 1e-5  # scaled QP KKT residuals above this count as a failed QP
RETRY_BELOW = 1e-2  # a failed QP is solved again (where a retry is set up) only if its residuals are below this:
#   a near miss; an infeasible QP (residuals ~1e2 and more) fails again anyway, at twice the cost
ROBUST_ITER_MAX = 100  # HPIPM iterations of the robust-mode retry (a failed QP's last try before a fallback)


def triplet_permutation(nrow: int, ncol: int, rows: np.ndarray, cols: np.ndarray) -> tuple[ca.Sparsity, np.ndarray]:
    """Sparsity of the (row, col) triplets of an ``nrow`` x ``ncol`` matrix and, per nonzero of
    that sparsity (casadi's column-major order), the index of its triplet.

    The QP data functions compute a matrix's nonzeros stage by stage (stage-major triplets);
    indexing that vector with the permutation gives the nonzeros in the sparsity's order.
    """
    rows, cols = np.asarray(rows, dtype=int), np.asarray(cols, dtype=int)  # an all-zero block concatenates as float
    m = ca.DM.triplet(rows.tolist(), cols.tolist(), ca.DM(np.arange(1.0, rows.size + 1)), nrow, ncol)
    return m.sparsity(), np.asarray(m.nonzeros(), dtype=int) - 1


def stage_functions(params: QuadrotorParams, config: NMPCConfig, *, dense: bool = False) -> tuple[ca.Function, ...]:
    """The Gauss-Newton QP of one stage and of the terminal cost, symbolic, the one source of both
    QP interfaces -> (stage, terminal, H sparsity, Jacobian sparsity, terminal H sparsity).

    stage(z, xn, xr, ur, ulo, uhi, rb) -> (H, g, J, lba, uba, lbz, ubz) for the stage block
    z = [x_k, u_k, s_{k+1}] (18) and xn = x_{k+1}: H (18 x 18) and g of the stage cost in Δz, J
    (19 x 31) the rows [dynamics defect (13), rate rows (6)] in [Δz, Δxn], their bounds, the
    boxes of Δz; terminal(xN, xrN) -> (H_N, g_N). ``dense``: H, J and H_N as dense column-major
    matrices and the stage's parameters as one vector [xr (13), ur, ulo, uhi (4 each), rb] (HPIPM's
    OCP interface, :mod:`controllers.nmpc.hpipm_ocp`), else their nonzeros and separate inputs.
    """
    F = rk4_step(params, config.dt)
    sq = np.sqrt(config.stage_cost_scale * np.asarray(config.state_weights, float))
    sq_n = np.sqrt(np.asarray(config.terminal_weights, float))
    sq_u = np.sqrt(config.stage_cost_scale * np.asarray(config.input_weights, float))
    out = (lambda m: ca.densify(m)) if dense else (lambda m: ca.vertcat(*m.nonzeros()))  # noqa: E731

    z, xn = ca.SX.sym("z", NZ), ca.SX.sym("xn", NX)
    xr, ur = ca.SX.sym("xr", NX), ca.SX.sym("ur", NU)
    ulo, uhi, rb = ca.SX.sym("ulo", NU), ca.SX.sym("uhi", NU), ca.SX.sym("rb")
    x, u, s = z[:NX], z[NX : NX + NU], z[NX + NU]
    r = ca.vertcat(sq * state_error(x, xr), sq_u * (u - ur), np.sqrt(config.slack_l2) * s)
    jr = ca.jacobian(r, z)
    hess = 2 * ca.mtimes(jr.T, jr)
    grad = 2 * ca.mtimes(jr.T, r) + ca.vertcat(ca.DM.zeros(NX + NU), config.slack_l1)
    x_next = F(x, u)
    con = ca.vertcat(x_next - xn, x_next[RATE] - s, x_next[RATE] + s)
    jac = ca.jacobian(con, ca.vertcat(z, xn))
    inf = ca.inf * ca.DM.ones(3)
    lba = ca.vertcat(-con[:NX], -inf, -rb - con[NX + 3 :])
    uba = ca.vertcat(-con[:NX], rb - con[NX : NX + 3], inf)
    lbz = ca.vertcat(-ca.inf * ca.DM.ones(NX), ulo - u, -s)
    ubz = ca.vertcat(ca.inf * ca.DM.ones(NX), uhi - u, ca.inf)
    outputs = [out(hess), grad, out(jac), lba, uba, lbz, ubz]
    if dense:  # HPIPM's OCP interface: one parameter vector per stage
        stage = ca.Function("ocp_stage", [z, xn, ca.vertcat(xr, ur, ulo, uhi, rb)], outputs)
    else:
        stage = ca.Function("nmpc_stage", [z, xn, xr, ur, ulo, uhi, rb], outputs)
    xt, xrt = ca.SX.sym("xN", NX), ca.SX.sym("xrN", NX)
    rt = sq_n * state_error(xt, xrt)
    jt = ca.jacobian(rt, xt)
    hess_t = 2 * ca.mtimes(jt.T, jt)
    terminal = ca.Function(
        "ocp_terminal" if dense else "nmpc_terminal", [xt, xrt], [out(hess_t), 2 * ca.mtimes(jt.T, rt)]
    )
    return stage, terminal, hess.sparsity(), jac.sparsity(), hess_t.sparsity()


def build_qp_function(params: QuadrotorParams, config: NMPCConfig) -> tuple[ca.Function, ca.Sparsity, ca.Sparsity]:
    """qp_data(w, x0, p, u_lo, u_hi, rate) -> (H, g, A, lba, uba, lbx, ubx) of the QP in Δw, in
    casadi's stacked conic form (the stages of :func:`stage_functions` scattered into it).

    H and A are returned as nonzero vectors of the two returned sparsities; ``p`` as in
    :func:`controllers.nmpc.problem.pack_parameters`; u_lo/u_hi (N*4) row-major; rate (N).
    """
    n = config.steps
    stage, terminal, hess_sp, jac_sp, hess_t_sp = stage_functions(params, config)

    # ---- global sparsity and the permutations from stage nonzeros ----------------------
    nw, ng = n * NZ + NX, n * (NX + NG)
    hr, hc = hess_sp.get_triplet()
    tr, tc = hess_t_sp.get_triplet()
    rows = np.concatenate([np.add(hr, k * NZ) for k in range(n)] + [np.add(tr, n * NZ)])
    cols = np.concatenate([np.add(hc, k * NZ) for k in range(n)] + [np.add(tc, n * NZ)])
    h_sp, h_perm = triplet_permutation(nw, nw, rows, cols)
    ar, ac = map(np.asarray, jac_sp.get_triplet())
    rows = np.concatenate([ar + k * (NX + NG) for k in range(n)])
    cols = np.concatenate([np.where(ac < NZ, ac + k * NZ, ac - NZ + (k + 1) * NZ) for k in range(n)])
    a_sp, a_perm = triplet_permutation(ng, nw, rows, cols)

    # ---- horizon, MX ---------------------------------------------------------------------
    w, x0 = ca.MX.sym("w", nw), ca.MX.sym("x0", NX)
    p = ca.MX.sym("p", NX * (n + 1) + NU * n)
    u_lo, u_hi, rate = ca.MX.sym("u_lo", NU * n), ca.MX.sym("u_hi", NU * n), ca.MX.sym("rate", n)
    z_all = ca.reshape(w[: n * NZ], NZ, n)
    next_idx = (np.arange(1, n + 1)[:, None] * NZ + np.arange(NX)).ravel()
    x_next_all = ca.reshape(w[next_idx.tolist()], NX, n)
    x_ref = ca.reshape(p[: NX * (n + 1)], NX, n + 1)
    u_ref = ca.reshape(p[NX * (n + 1) :], NU, n)
    hs, gs, as_, lbas, ubas, lbzs, ubzs = stage.map(n)(
        z_all, x_next_all, x_ref[:, :n], u_ref, ca.reshape(u_lo, NU, n), ca.reshape(u_hi, NU, n), ca.reshape(rate, 1, n)
    )
    h_t, g_t = terminal(w[n * NZ :], x_ref[:, n])
    h_nz = ca.vertcat(ca.vec(hs), h_t)[h_perm.tolist()]
    a_nz = ca.vec(as_)[a_perm.tolist()]
    free = ca.inf * ca.DM.ones(NX)
    lbx = ca.vertcat(x0 - w[:NX], ca.vec(lbzs)[NX:], -free)
    ubx = ca.vertcat(x0 - w[:NX], ca.vec(ubzs)[NX:], free)
    qp_data = ca.Function(
        "nmpc_qp_data",
        [w, x0, p, u_lo, u_hi, rate],
        [h_nz, ca.vertcat(ca.vec(gs), g_t), a_nz, ca.vec(lbas), ca.vec(ubas), lbx, ubx],
        ["w", "x0", "p", "u_lo", "u_hi", "rate"],
        ["h", "g", "a", "lba", "uba", "lbx", "ubx"],
    )
    return qp_data, h_sp, a_sp


def build_step_function(qp_data: ca.Function, qp: ca.Function, h_sp: ca.Sparsity, a_sp: ca.Sparsity) -> ca.Function:
    """step(w, x0, p, u_lo, u_hi, rate) -> (w + Δw, kkt): one SQP iteration in one call.

    ``kkt`` = [stationarity, primal infeasibility, complementarity] of the QP solution,
    infinity norms; stationarity and complementarity divided by max(1, |g|∞), infeasibility
    absolute (infinite bounds clipped to ``inf``). casadi cannot report the QP solver's status
    from inside a Function, so these residuals are the solver-independent success test.
    """
    args = [ca.MX.sym(qp_data.name_in(i), qp_data.sparsity_in(i)) for i in range(qp_data.n_in())]
    h_nz, g, a_nz, lba, uba, lbx, ubx = qp_data(*args)
    h, a = ca.MX(h_sp, h_nz), ca.MX(a_sp, a_nz)
    sol = qp(h=h, g=g, a=a, lba=lba, uba=uba, lbx=lbx, ubx=ubx, x0=ca.DM.zeros(h_sp.size1()))
    dw, lam_a, lam_x = sol["x"], sol["lam_a"], sol["lam_x"]
    ad = ca.mtimes(a, dw)
    big = QP_OPTIONS["hpipm"]["inf"]  # finite stand-in for infinite bounds (as HPIPM uses)
    clip = lambda v: ca.fmin(ca.fmax(v, -big), big)  # noqa: E731
    stat = ca.norm_inf(ca.mtimes(h, dw) + g + ca.mtimes(a.T, lam_a) + lam_x) / ca.fmax(1, ca.norm_inf(g))
    prim = ca.mmax(ca.vertcat(clip(lba) - ad, ad - clip(uba), clip(lbx) - dw, dw - clip(ubx), 0))
    comp = ca.mmax(
        ca.vertcat(
            ca.fabs(ca.fmax(lam_a, 0) * (clip(uba) - ad)),
            ca.fabs(ca.fmin(lam_a, 0) * (ad - clip(lba))),
            ca.fabs(ca.fmax(lam_x, 0) * (clip(ubx) - dw)),
            ca.fabs(ca.fmin(lam_x, 0) * (dw - clip(lbx))),
            0,
        )
    ) / ca.fmax(1, ca.norm_inf(g))
    return ca.Function(
        "nmpc_sqp_step",
        args,
        [args[0] + dw, ca.vertcat(stat, prim, comp), sol["cost"]],
        qp_data.name_in(),
        ["w_next", "kkt", "qp_cost"],
    )


def bind_buffer(step: ca.Function) -> tuple[list[np.ndarray], list[np.ndarray], object, Callable[[], None]]:
    """Preallocated arrays bound to a casadi ``FunctionBuffer`` of ``step``: no per-call
    conversions of numpy arguments. -> (args, results, buffer, evaluate): write the inputs into
    ``args`` in place, call ``evaluate()``, read ``results``; keep ``buffer`` alive with them.
    (The buffer of the bare conic misbehaves with HPIPM; inside an MX Function it is exact.)
    """
    args = [np.zeros(step.nnz_in(i)) for i in range(step.n_in())]
    results = [np.zeros(step.nnz_out(i)) for i in range(step.n_out())]
    buf, evaluate = step.buffer()
    for i, arr in enumerate(args):
        buf.set_arg(i, memoryview(arr))
    for i, arr in enumerate(results):
        buf.set_res(i, memoryview(arr))
    return args, results, buf, evaluate


def _qp_solved(kkt: np.ndarray, w_next: np.ndarray) -> tuple[bool, list[float]]:
    """(all three KKT residuals below :data:`KKT_TOL` and the step finite, the residuals)."""
    residuals = stat, prim, comp = kkt.tolist()
    return stat < KKT_TOL and prim < KKT_TOL and comp < KKT_TOL and finite(w_next), residuals  # NaN fails


def run_sqp(
    evaluate: Callable[[], None],
    w_in: np.ndarray,
    w_next: np.ndarray,
    kkt: np.ndarray,
    iterations: int,
    qp_solver: str,
    retry: Callable[[], None] | None = None,
    robust: Callable[[], None] | None = None,
) -> tuple[np.ndarray, int, bool, str]:
    """Up to ``iterations`` SQP steps of a :func:`build_step_function` bound by
    :func:`bind_buffer`: ``w_in`` (its first input, holding the initial guess), ``w_next`` and
    ``kkt`` (its first two results). Stops early when max|Δw| < :data:`SQP_TOL`; a QP whose KKT
    residuals exceed :data:`KKT_TOL` (or a non-finite step) ends it as a failure.
    ``retry``: called when an iteration's QP fails that test by a near miss (residuals below
    :data:`RETRY_BELOW`), to solve the same iteration again into the same results before it counts
    as a failure (None: no second try).
    ``robust``: called when an iteration's QP still fails (after ``retry``, whatever its residuals),
    to solve it again into the same results by the most careful solver; at most once per call, so
    a solve whose every QP fails costs one extra QP, not one per iteration (None: no such try).
    -> (w, iterations done, converged, detail), w a copy (the last accepted iterate on failure).
    """

    it = 0
    for it in range(1, iterations + 1):
        evaluate()
        solved, (stat, prim, comp) = _qp_solved(kkt, w_next)
        if not solved and retry is not None and max(stat, prim, comp) < RETRY_BELOW:  # a near miss
            retry()  # the same iteration again, by the more careful solver (same inputs, same outputs)
            solved, (stat, prim, comp) = _qp_solved(kkt, w_next)
        if not solved and robust is not None:
            robust()  # the last try before a fallback (same inputs, same outputs)
            robust = None  # one per call
            solved, (stat, prim, comp) = _qp_solved(kkt, w_next)
        if not solved:
            return (
                w_in.copy(),
                it,
                False,
                (
                    f"{qp_solver} QP not solved at SQP iteration {it}: KKT residuals "
                    f"stationarity {stat:.2e}, infeasibility {prim:.2e}, complementarity {comp:.2e}"
                ),
            )
        if it == iterations:  # the last one (RTI: the only one): no convergence test needed
            return w_next.copy(), it, True, ""
        step = np.abs(w_next - w_in).max()
        w_in[:] = w_next
        if step < SQP_TOL:
            break
    return w_in.copy(), it, True, ""


class QuadrotorNMPC(OcpQpUser, NMPCSolverBase):
    """The fast NMPC (RTI + HPIPM). See :class:`controllers.nmpc.base.NMPCSolverBase` for the API."""

    def __init__(self, params: QuadrotorParams, config: NMPCConfig = NMPCConfig()) -> None:
        super().__init__(params, config)
        if not ca.has_conic(config.qp_solver):
            raise TestbedError(
                f"NMPCConfig.qp_solver {config.qp_solver!r} is not a casadi conic "
                f"plugin of this install; use 'hpipm' (or osqp, qrqp, proxqp)"
            )
        hpipm = config.qp_solver == "hpipm"
        self._ocp = _ocp_qp(params, config) if hpipm and config.qp_interface == "ocp" else None
        if self._ocp is not None:  # HPIPM's OCP interface: the QP built and solved in C
            self._use_ocp(self._ocp)
            self._retry_parts = None
            self._balance = True  # a near miss re-solved in balance mode (the same QP: no linearisation)
            h_nnz = a_nnz = "-"
        else:
            qp_data, h_sp, a_sp = build_qp_function(params, config)
            opts = dict(QP_OPTIONS.get(config.qp_solver, {}), error_on_fail=False)
            qp = ca.conic("nmpc_qp", config.qp_solver, {"h": h_sp, "a": a_sp}, opts)
            self._step_data = compiled(qp_data, enabled=config.compile)
            self._step = build_step_function(self._step_data, qp, h_sp, a_sp)
            self._args, results, self._buf, self._eval = bind_buffer(self._step)
            self._w_in, self._x0_in, self._p_in, self._ulo_in, self._uhi_in, self._rate_in = self._args
            self._w_next, self._kkt, self._qp_cost = results
            # HPIPM's "speed" mode on the AVX2 BLASFEO leaves a few hard QPs above the KKT tolerance that
            # it meets on casadi's generic BLASFEO (tests/test_nmpc.py, rate bound active from a spin):
            # there, such an iteration is solved again in "balance" mode (which meets it on both). On
            # the generic BLASFEO there is no balance-mode re-solve. On both, a QP that is still not
            # solved gets one "robust"-mode retry per solve before the solve falls back: in closed-loop
            # Table VIII runs speed mode misses a few QPs (stationarity 1e-2 to 3, infeasibility 1e-15)
            # that robust mode solves to residuals below 1e-5 (tests/test_speed22_retry.py: its answer
            # against OSQP's and Ipopt's).
            self._retry_parts = (self._step_data, h_sp, a_sp) if hpipm else None
            self._balance = hpipm and blasfeo.activate()
            h_nnz, a_nnz = h_sp.nnz(), a_sp.nnz()
        self._robust_available = hpipm
        self._resolvers: dict[str, tuple] = {}  # HPIPM mode -> bound step function, built on first use
        if self._ocp is None:  # casadi's conic layer: every solve takes the general path
            self._warm_general_path()
        else:  # the solves' problem in one compiled pass (rti_problem)
            from controllers.nmpc import rti_problem  # here: the wing's solvers import this module, not numba

            self._prepared = rti_problem.prepared
            self._guess_modes = (rti_problem.GUESS_GIVEN, rti_problem.GUESS_GATHER, rti_problem.GUESS_SHIFT)
            self._problem_prepared = rti_problem.PREPARED
            self._guess = np.zeros(self.layout.nw)  # the warm start of the solve in progress
            # compiled, or loaded from numba's cache, now rather than in the loop's first warm solve: on
            # a reference that is not finite, so that it writes nothing
            n, ocp = config.steps, self._ocp
            self._prepared(
                ocp.x0, np.full((n + 1, NX), np.nan), self._u_lo, self._u_lo, self._u_hi, self._rate,
                rti_problem.GUESS_GATHER, self._guess, *self._shift.weights(1.0), self._shift.quaternions,
                self._guess, ocp.w, ocp.x0, ocp.p, ocp.p_terminal,
            )  # fmt: skip
        logger.debug(
            "RTI NMPC: %d variables, %d constraints, QP %s (%s), H %s nnz, A %s nnz",
            self.layout.nw,
            self.layout.ng,
            config.qp_solver,
            "OCP interface" if self._ocp is not None else "conic",
            h_nnz,
            a_nnz,
        )

    def solve(
        self,
        x0: np.ndarray,
        x_ref: np.ndarray,
        u_ref: np.ndarray,
        *,
        rate_bound: np.ndarray | float | None = None,
        u_bounds: tuple[np.ndarray, np.ndarray] | None = None,
        elapsed: float | None = None,
    ) -> NMPCSolution:
        """:meth:`controllers.nmpc.base.NMPCSolverBase.solve`. On HPIPM's OCP interface, a solve of
        float64 inputs of the usual shapes writes its problem in one compiled pass
        (:func:`controllers.nmpc.rti_problem.prepared`: the same checks, guess and stage
        parameters, so the same bits); anything else (other inputs, a bad value, a state that is
        not finite) takes the general path, which names the fault or falls back."""
        start = time.perf_counter()
        ocp = self._ocp
        arrays = None if ocp is None else self._usual_arrays(x0, x_ref, u_ref, rate_bound, u_bounds)
        if arrays is not None:
            x0, x_ref, u_ref, rate, u_lo, u_hi = arrays
            cold = self._w is None
            stages = 1.0 if elapsed is None or cold else float(elapsed) / self.config.dt
            plan = self._cold_guess(x0, u_ref, u_lo, u_hi) if cold else self._w
            code = self._prepared(
                x0, x_ref, u_ref, u_lo.reshape(-1, NU), u_hi.reshape(-1, NU), rate,
                self._guess_modes[0 if cold else 1 + (stages != 1.0)], plan, *self._shift.weights(stages),
                self._shift.quaternions, self._guess, ocp.w, ocp.x0, ocp.p, ocp.p_terminal,
            )  # fmt: skip
            if code == self._problem_prepared:
                self._retries = RetryStats()
                w, iterations, ok, detail = self._attempt(self._guess, solve=self._iterate)
                if not ok:  # (a cold start has no plan to fall back on: hover, as the general path)
                    shifted = None if cold else self._guess.copy()
                    return self._fallback("solver_failure", shifted, x0, u_lo, u_hi, start, detail)
                return self._solution(w, iterations, detail, start)
        return super().solve(x0, x_ref, u_ref, rate_bound=rate_bound, u_bounds=u_bounds, elapsed=elapsed)

    def _solve(
        self,
        guess: np.ndarray,
        x0: np.ndarray,
        x_ref: np.ndarray,
        u_ref: np.ndarray,
        u_lo: np.ndarray,
        u_hi: np.ndarray,
        rate: np.ndarray,
    ) -> tuple[np.ndarray, int, bool, str]:
        self._w_in[:] = guess
        self._x0_in[:] = x0
        if self._ocp is not None:  # one row of parameters per stage, as stage_functions(dense=True) takes them
            p = self._ocp.p
            p[:, :NX] = x_ref[:-1]
            p[:, NX : NX + NU] = u_ref
            p[:, NX + NU : NX + 2 * NU] = u_lo  # (N, 4) or (4,) broadcast over the stages
            p[:, NX + 2 * NU : NX + 3 * NU] = u_hi
            p[:, -1] = rate
            self._ocp.p_terminal[:] = x_ref[-1]
        else:
            self._fill_conic(x_ref, u_ref, u_lo, u_hi, rate)
        return self._iterate()

    def _iterate(self) -> tuple[np.ndarray, int, bool, str]:
        """The SQP iterations (:func:`run_sqp`) on the problem written into the QP's arrays."""
        return run_sqp(
            self._eval,
            self._w_in,
            self._w_next,
            self._kkt,
            self.config.sqp_iterations,
            self.config.qp_solver,
            retry=self._retry if self._balance else None,
            robust=self._robust if self._robust_available else None,
        )

    def _fill_conic(self, x_ref, u_ref, u_lo, u_hi, rate) -> None:
        self._p_in[: x_ref.size] = x_ref.ravel()
        self._p_in[x_ref.size :] = u_ref.ravel()
        self._ulo_in.reshape(-1, NU)[:] = u_lo  # (N, 4) or (4,) broadcast over the stages
        self._uhi_in.reshape(-1, NU)[:] = u_hi
        self._rate_in[:] = rate

    def _retry(self) -> None:
        """The current SQP iteration again with HPIPM in "balance" mode, into the same results."""
        self._resolve("balance", QP_OPTIONS["hpipm"]["hpipm"].get("iter_max", 50))

    def _robust(self) -> None:
        """The current SQP iteration again with HPIPM in "robust" mode, into the same results."""
        self._resolve("robust", ROBUST_ITER_MAX)
        self._retries.robust += 1

    def _resolve(self, mode: str, iter_max: int) -> None:
        """The current SQP iteration again with HPIPM in ``mode``; its step function is built on
        first use (once per solver: not counted in the retry time, which is the QP's own)."""
        if self._ocp is None and mode not in self._resolvers:
            qp_data, h_sp, a_sp = self._retry_parts
            opts = dict(QP_OPTIONS["hpipm"], error_on_fail=False)
            opts["hpipm"] = dict(opts["hpipm"], mode=mode, iter_max=iter_max)
            qp = ca.conic(f"nmpc_qp_{mode}", "hpipm", {"h": h_sp, "a": a_sp}, opts)
            self._resolvers[mode] = bind_buffer(build_step_function(qp_data, qp, h_sp, a_sp))
        start = time.perf_counter()
        if self._ocp is not None:  # the same QP again, in another mode (no relinearisation)
            self._ocp.solve(mode)
        else:
            args, results, _buf, evaluate = self._resolvers[mode]
            for mine, theirs in zip(self._args, args):
                theirs[:] = mine
            evaluate()
            self._w_next[:], self._kkt[:], self._qp_cost[:] = results
        self._retries.count += 1
        self._retries.time += time.perf_counter() - start


def _ocp_qp(params: QuadrotorParams, config: NMPCConfig):
    """The :class:`controllers.nmpc.hpipm_ocp.OcpQp` of this problem, or None where it cannot be
    built (``TESTBED_NATIVE_QP=0``, ``compile=False``, no compiler or headers: the conic path runs)."""
    if not config.compile:
        return None
    stage, terminal, *_ = stage_functions(params, config, dense=True)
    return hpipm_ocp.OcpQp.build(
        "nmpc_ocp", stage, terminal, config.steps, config.qp_condensing, iter_max=ocp_iteration_caps()
    )


def ocp_iteration_caps() -> tuple[int, int, int]:
    """HPIPM's iteration caps on the OCP interface, as on the conic layer: speed and balance mode
    :data:`QP_OPTIONS`' ``iter_max``, the robust retry :data:`ROBUST_ITER_MAX` (read when a
    solver is built)."""
    return (QP_OPTIONS["hpipm"]["hpipm"]["iter_max"],) * 2 + (ROBUST_ITER_MAX,)
