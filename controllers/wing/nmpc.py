"""Wing NMPC (26): a fast solver (RTI + HPIPM) and a reference solver (casadi + Ipopt).

Both take ``solve(x0, *, U, input_bound=None) -> NMPCSolution`` (the quadrotor NMPC's result
type, :class:`controllers.nmpc.base.NMPCSolution`, with ``u0`` of shape (1,), plans (N+1, 5)
and (N, 1), ``max_rate_slack`` = 0: the wing has no state bounds). ``input_bound`` is ū in
``|u_k| <= ū`` [rad], a scalar or one per stage (N,): the robust controller's tightened set.

Shared with :mod:`controllers.nmpc`:

* the result type, the warm-start plan, ``reset``, the guarded solver call and the rate-limited
  failure logging (:class:`controllers.nmpc.base.WarmStartSolver`);
* the disk-cached compiled linearisation (:mod:`controllers.nmpc.codegen`);
* the QP sparsity permutations and the whole SQP iteration with its solver-independent KKT
  check, its buffers and its loop (:func:`controllers.nmpc.rti.triplet_permutation`,
  :func:`~controllers.nmpc.rti.build_step_function`, :func:`~controllers.nmpc.rti.bind_buffer`,
  :func:`~controllers.nmpc.rti.run_sqp`; generic over the QP data function);
* the Ipopt solver with its multiplier warm start (:class:`controllers.nmpc.ipopt.WarmStartedIpopt`).

The fallbacks follow the quadrotor NMPC's and never raise: a non-finite ``x0``
gives ``status="invalid_state"``; a failed solve gives ``"fallback_shifted"`` (previous plan
shifted, clipped to the current bound) or ``"fallback_neutral"`` (β_c = 0) with
``success=False`` and the reason in ``detail``.
"""

from __future__ import annotations

import logging
import time
from abc import abstractmethod

import casadi as ca
import numpy as np

from controllers.nmpc import hpipm_ocp
from controllers.nmpc.base import NMPCSolution, WarmStartSolver
from controllers.nmpc.codegen import compiled
from controllers.nmpc.ipopt import WarmStartedIpopt
from controllers.nmpc.rti import (
    QP_OPTIONS,
    bind_buffer,
    build_step_function,
    ocp_iteration_caps,
    run_sqp,
    triplet_permutation,
)
from controllers.wing.problem import (
    NU,
    NX,
    NZ,
    Layout,
    WingNMPCConfig,
    bounds,
    build_ocp,
    check_speed,
    rk4_step,
    rollout_function,
)
from testbed.core import TestbedError
from testbed.core.wing_params import WingParams

logger = logging.getLogger(__name__)


class WingNMPCSolverBase(WarmStartSolver):
    """Input checks, warm start, fallbacks; subclasses implement :meth:`_solve`."""

    log_name, log_every, log = "wing NMPC", 33, logger  # at 33 Hz: about once a second

    def __init__(self, params: WingParams, config: WingNMPCConfig = WingNMPCConfig()) -> None:
        super().__init__(params, config, Layout.build(config.steps))
        # bound to preallocated arrays: a plain casadi call converts its numpy arguments (~90 us a solve)
        rollout = compiled(rollout_function(params, config), enabled=config.compile)
        (self._x0_roll, self._u_roll, self._U_roll), (x_roll,), self._roll_buf, self._roll = bind_buffer(rollout)
        self._x_roll = x_roll.reshape(config.steps + 1, NX)  # casadi's 5 x (N+1), column-major

    def solve(self, x0: np.ndarray, *, U: float, input_bound: float | np.ndarray | None = None) -> NMPCSolution:
        """x0 (5) [h, α, ḣ, α̇, β]; U [m/s] the model's freestream; input_bound ū [rad]."""
        start = time.perf_counter()
        U = check_speed(U)
        bound = self._input_bound(input_bound)
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.shape != (NX,):
            raise TestbedError(f"wing NMPC x0 must be [h, α, ḣ, α̇, β] (5,), got shape {x0.shape}")
        shifted = None if self._w is None else self.layout.shift(self._w)
        if not np.all(np.isfinite(x0)):
            return self._fallback("invalid_state", shifted, bound, x0, start, "x0 is not finite")
        # Initial guess: the (shifted) input plan, the states simulated from x0 with it, so
        # every linearisation is taken on a trajectory of the model (the pitch spring's
        # quartic makes linearisations on inconsistent states, far off in α, explode).
        u_guess = (
            np.zeros(self.steps) if shifted is None else np.clip(self.layout.unpack(shifted)[1][:, 0], -bound, bound)
        )
        self._x0_roll[:], self._u_roll[:], self._U_roll[:] = x0, u_guess, U
        self._roll()
        x_guess = self._x_roll.copy()
        if not np.all(np.isfinite(x_guess)):
            x_guess = np.tile(x0, (self.steps + 1, 1))
        guess = self.layout.pack(x_guess, u_guess[:, None])
        w, iterations, ok, detail = self._attempt(guess, x0, U, bound)
        if not ok or not np.all(np.isfinite(w)):
            return self._fallback("solver_failure", shifted, bound, x0, start, detail or "non-finite solution")
        self._w = w
        self._count_success()
        x_plan, u_plan = self.layout.unpack(w)
        u0 = np.clip(u_plan[0], -bound[0], bound[0])  # solver tolerance only
        return NMPCSolution(u0, x_plan, u_plan, "ok", iterations, time.perf_counter() - start, True, 0.0, detail)

    @abstractmethod
    def _solve(
        self, guess: np.ndarray, x0: np.ndarray, U: float, bound: np.ndarray
    ) -> tuple[np.ndarray, int, bool, str]:
        """From the initial guess w -> (w, iterations, converged, detail). May raise."""

    def _input_bound(self, input_bound) -> np.ndarray:
        if input_bound is None:
            return np.full(self.steps, self.config.input_bound)
        b = np.asarray(input_bound, dtype=float)
        b = np.full(self.steps, float(b)) if b.ndim == 0 else b.reshape(-1)
        if b.shape != (self.steps,) or not np.all(np.isfinite(b)) or np.any(b < 0):
            raise TestbedError(
                f"input_bound must be a finite bound >= 0 [rad], a scalar or one per "
                f"stage ({self.steps},), got {input_bound!r}"
            )
        return b

    def _fallback(
        self, reason: str, guess: np.ndarray | None, bound: np.ndarray, x0: np.ndarray, start: float, detail: str
    ) -> NMPCSolution:
        if guess is not None:
            self._w = guess
            x_plan, u_plan = self.layout.unpack(guess)
            u_plan = np.clip(u_plan, -bound[:, None], bound[:, None])
            status, taken = "fallback_shifted", "shifted previous plan"
        else:
            x_plan, u_plan = np.tile(x0, (self.steps + 1, 1)), np.zeros((self.steps, NU))
            status, taken = "fallback_neutral", "neutral flap (β_c = 0)"
        status = self._count_failure(reason, status, detail, taken)
        return NMPCSolution(
            u_plan[0].copy(), x_plan, u_plan, status, 0, time.perf_counter() - start, False, 0.0, f"{detail}; {taken}"
        )


# --------------------------------------------------------------------------- fast solver
def _stage_expressions(params: WingParams, config: WingNMPCConfig):
    """One stage of the Gauss-Newton QP, symbolic, the one source of both QP interfaces ->
    (z, xn, U, ub, g, J, con): the gradient of the quadratic stage cost in z = [x_k, u_k], the
    Jacobian of the defect con = F(x_k, u_k, U) - x_{k+1} in [z, x_{k+1}]."""
    F = rk4_step(params, config.dt, config.substeps)
    q = np.asarray(config.state_weights, float)
    z, xn, U, ub = ca.SX.sym("z", NZ), ca.SX.sym("xn", NX), ca.SX.sym("U"), ca.SX.sym("ub")
    x, u = z[:NX], z[NX:]
    grad = 2 * ca.vertcat(ca.DM(q) * x, config.input_weight * u)
    con = F(x, u, U) - xn
    return z, xn, U, ub, grad, ca.jacobian(con, ca.vertcat(z, xn)), con


def ocp_stage_functions(params: WingParams, config: WingNMPCConfig) -> tuple[ca.Function, ca.Function]:
    """The stage and terminal functions of HPIPM's OCP interface (:mod:`controllers.nmpc.hpipm_ocp`):
    ``ocp_stage(z, xn, [U, ū]) -> (H, g, J, lba, uba, lbz, ubz)`` dense, the box |u_k| <= ū,
    and ``ocp_terminal(x_N, [U]) -> (H_N, g_N)``."""
    z, xn, U, ub, grad, jac, con = _stage_expressions(params, config)
    u = z[NX:]
    q = np.asarray(config.state_weights, float)
    q_n = np.asarray(config.terminal_weights, float)
    hess = ca.DM(np.diag(2 * np.r_[q, config.input_weight]))
    free = ca.inf * ca.DM.ones(NX)
    stage = ca.Function(
        "ocp_stage",
        [z, xn, ca.vertcat(U, ub)],
        [hess, grad, ca.densify(jac), -con, -con, ca.vertcat(-free, -ub - u), ca.vertcat(free, ub - u)],
    )
    xt, pt = ca.SX.sym("xN", NX), ca.SX.sym("pN")
    terminal = ca.Function("ocp_terminal", [xt, pt], [ca.DM(np.diag(2 * q_n)), 2 * ca.DM(q_n) * xt])  # pt unused
    return stage, terminal


def build_qp_function(params: WingParams, config: WingNMPCConfig) -> tuple[ca.Function, ca.Sparsity, ca.Sparsity]:
    """qp_data(w, x0, U, bound) -> (H, g, A, lba, uba, lbx, ubx) of the QP in Δw.

    H and A as nonzero vectors of the returned sparsities; ``bound`` (N) the input bounds [rad].
    """
    n = config.steps
    q = np.asarray(config.state_weights, float)
    q_n = np.asarray(config.terminal_weights, float)
    z, xn, U, ub, grad, jac, con = _stage_expressions(params, config)
    u = z[NX:]
    stage = ca.Function("wing_nmpc_stage", [z, xn, U, ub], [grad, ca.vertcat(*jac.nonzeros()), -con, -ub - u, ub - u])
    nw, ng = n * NZ + NX, n * NX
    # constant diagonal Hessian (explicit zeros kept, so the sparsity never depends on values)
    h_diag = np.concatenate([np.tile(2 * np.r_[q, config.input_weight], n), 2 * q_n])
    h_sp, h_perm = triplet_permutation(nw, nw, np.arange(nw), np.arange(nw))
    ar, ac = map(np.asarray, jac.sparsity().get_triplet())
    rows = np.concatenate([ar + k * NX for k in range(n)])
    cols = np.concatenate([np.where(ac < NZ, ac + k * NZ, ac - NZ + (k + 1) * NZ) for k in range(n)])
    a_sp, a_perm = triplet_permutation(ng, nw, rows, cols)

    w, x0, Um, bound = ca.MX.sym("w", nw), ca.MX.sym("x0", NX), ca.MX.sym("U"), ca.MX.sym("bound", n)
    z_all = ca.reshape(w[: n * NZ], NZ, n)
    next_idx = (np.arange(1, n + 1)[:, None] * NZ + np.arange(NX)).ravel()
    x_next_all = ca.reshape(w[next_idx.tolist()], NX, n)
    gs, as_, cons, lbus, ubus = stage.map(n)(z_all, x_next_all, ca.repmat(Um, 1, n), ca.reshape(bound, 1, n))
    g_t = 2 * ca.DM(q_n) * w[n * NZ :]
    free = ca.inf * ca.DM.ones(NX)
    lbx_parts, ubx_parts = [x0 - w[:NX]], [x0 - w[:NX]]
    for k in range(n):
        if k:
            lbx_parts.append(-free)
            ubx_parts.append(free)
        lbx_parts.append(lbus[:, k])
        ubx_parts.append(ubus[:, k])
    lbx_parts.append(-free)
    ubx_parts.append(free)
    qp_data = ca.Function(
        "wing_nmpc_qp_data",
        [w, x0, Um, bound],
        [
            ca.DM(h_diag[h_perm]),
            ca.vertcat(ca.vec(gs), g_t),
            ca.vec(as_)[a_perm.tolist()],
            ca.vec(cons),
            ca.vec(cons),
            ca.vertcat(*lbx_parts),
            ca.vertcat(*ubx_parts),
        ],
        ["w", "x0", "U", "bound"],
        ["h", "g", "a", "lba", "uba", "lbx", "ubx"],
    )
    return qp_data, h_sp, a_sp


class WingNMPC(hpipm_ocp.OcpQpUser, WingNMPCSolverBase):
    """The fast wing NMPC: RTI (Gauss-Newton SQP, ``sqp_iterations`` per solve) with HPIPM."""

    def __init__(self, params: WingParams, config: WingNMPCConfig = WingNMPCConfig()) -> None:
        super().__init__(params, config)
        if not ca.has_conic(config.qp_solver):
            raise TestbedError(
                f"WingNMPCConfig.qp_solver {config.qp_solver!r} is not a casadi conic "
                "plugin of this install; use 'hpipm' (or osqp, qrqp)"
            )
        if config.qp_solver == "hpipm" and config.qp_interface == "ocp" and config.compile:
            stage, terminal = ocp_stage_functions(params, config)
            qp = hpipm_ocp.OcpQp.build(
                "wing_nmpc_ocp", stage, terminal, config.steps, config.qp_condensing, iter_max=ocp_iteration_caps()
            )
            if qp is not None:  # HPIPM's OCP interface: the QP built and solved in C
                self._use_ocp(qp)
                return
        qp_data, h_sp, a_sp = build_qp_function(params, config)
        opts = dict(QP_OPTIONS.get(config.qp_solver, {}), error_on_fail=False)
        qp = ca.conic("wing_nmpc_qp", config.qp_solver, {"h": h_sp, "a": a_sp}, opts)
        self._step = build_step_function(compiled(qp_data, enabled=config.compile), qp, h_sp, a_sp)
        self._args, results, self._buf, self._eval = bind_buffer(self._step)
        self._w_in, self._x0_in, self._U_in, self._bound_in = self._args
        self._w_next, self._kkt, self._qp_cost = results

    def _solve(
        self, guess: np.ndarray, x0: np.ndarray, U: float, bound: np.ndarray
    ) -> tuple[np.ndarray, int, bool, str]:
        self._w_in[:], self._x0_in[:] = guess, x0
        if self._ocp is not None:
            self._ocp.p[:, 0], self._ocp.p[:, 1], self._ocp.p_terminal[:] = U, bound, U
        else:
            self._U_in[:], self._bound_in[:] = U, bound
        return run_sqp(
            self._eval, self._w_in, self._w_next, self._kkt, self.config.sqp_iterations, self.config.qp_solver
        )


# --------------------------------------------------------------------------- reference solver
class WingIpoptNMPC(WingNMPCSolverBase):
    """casadi + Ipopt on the same NLP (exact Hessian, MUMPS), warm-started by shifting."""

    def __init__(self, params: WingParams, config: WingNMPCConfig = WingNMPCConfig()) -> None:
        super().__init__(params, config)
        self._ipopt = WarmStartedIpopt(
            "wing_nmpc_ipopt",
            build_ocp(params, config),
            tol=config.ipopt_tol,
            max_iter=config.ipopt_max_iter,
            shift_lam_x=self.layout.shift,
            steps=self.steps,
            g_block=NX,
        )

    def _reset_solver(self) -> None:
        self._ipopt.reset()

    def _solve(
        self, guess: np.ndarray, x0: np.ndarray, U: float, bound: np.ndarray
    ) -> tuple[np.ndarray, int, bool, str]:
        lbw, ubw, lbg, ubg = bounds(self.layout, x0, bound)
        return self._ipopt.solve(guess, [U], lbw, ubw, lbg, ubg, warm=self._w is not None)
