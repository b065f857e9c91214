"""Wing NMPC (26): a fast solver (RTI + HPIPM) and a reference solver (casadi + Ipopt).

Both take ``solve(x0, *, U, input_bound=None) -> NMPCSolution`` (the quadrotor NMPC's result
type, :class:`controllers.nmpc.base.NMPCSolution`, with ``u0`` of shape (1,), plans (N+1, 5)
and (N, 1), ``max_rate_slack`` = 0: the wing has no state bounds). ``input_bound`` is ū in
``|u_k| <= ū`` [rad], a scalar or one per stage (N,): the robust controller's tightened set.

Shared with :mod:`controllers.nmpc`: the result type and the warm-start shift of the
multipliers (:mod:`controllers.nmpc.base`), the disk-cached compiled linearisation
(:mod:`controllers.nmpc.codegen`) and the whole SQP iteration with its solver-independent KKT
check (:func:`controllers.nmpc.rti.build_step_function`, which is generic over the QP data
function). The fallbacks follow the quadrotor NMPC's and never raise: a non-finite ``x0``
gives ``status="invalid_state"``; a failed solve gives ``"fallback_shifted"`` (previous plan
shifted, clipped to the current bound) or ``"fallback_neutral"`` (β_c = 0) with
``success=False`` and the reason in ``detail``.
"""
from __future__ import annotations

import logging
import time
from abc import ABC, abstractmethod

import casadi as ca
import numpy as np

from controllers.nmpc.base import NMPCSolution, shift_stages
from controllers.nmpc.codegen import compiled
from controllers.nmpc.rti import KKT_TOL, QP_OPTIONS, SQP_TOL, _perm, build_step_function
from controllers.wing.problem import (NU, NX, NZ, Layout, WingNMPCConfig, bounds, build_ocp, check_speed,
                                     rk4_step, rollout_function)
from testbed.core import TestbedError
from testbed.plants.wing_params import WingParams

logger = logging.getLogger(__name__)


class WingNMPCSolverBase(ABC):
    """Input checks, warm start, fallbacks; subclasses implement :meth:`_solve`."""

    def __init__(self, params: WingParams, config: WingNMPCConfig = WingNMPCConfig()) -> None:
        self.params = params
        self.config = config
        self.layout = Layout.build(config.steps)
        self._w: np.ndarray | None = None
        self._failures = 0
        self._rollout = compiled(rollout_function(params, config), enabled=config.compile)

    @property
    def steps(self) -> int:
        return self.config.steps

    def reset(self) -> None:
        """Forget the warm start: the next solve starts cold."""
        self._w = None
        self._reset_solver()

    def solve(self, x0: np.ndarray, *, U: float, input_bound: float | np.ndarray | None = None
              ) -> NMPCSolution:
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
        u_guess = np.zeros(self.steps) if shifted is None else \
            np.clip(self.layout.unpack(shifted)[1][:, 0], -bound, bound)
        x_guess = np.asarray(self._rollout(x0, u_guess, U)).T
        if not np.all(np.isfinite(x_guess)):
            x_guess = np.tile(x0, (self.steps + 1, 1))
        guess = self.layout.pack(x_guess, u_guess[:, None])
        try:
            w, iterations, ok, detail = self._solve(guess, x0, U, bound)
        except Exception as err:  # noqa: BLE001 -- a solver failure must never raise
            w, iterations, ok, detail = guess, 0, False, f"solver raised {err!r}"
        if not ok or not np.all(np.isfinite(w)):
            return self._fallback("solver_failure", shifted, bound, x0, start, detail or "non-finite solution")
        self._w = w
        if self._failures:
            logger.info("wing NMPC solved again after %d unsuccessful solves", self._failures)
            self._failures = 0
        x_plan, u_plan = self.layout.unpack(w)
        u0 = np.clip(u_plan[0], -bound[0], bound[0])  # solver tolerance only
        return NMPCSolution(u0, x_plan, u_plan, "ok", iterations, time.perf_counter() - start,
                            True, 0.0, detail)

    @abstractmethod
    def _solve(self, guess: np.ndarray, x0: np.ndarray, U: float, bound: np.ndarray
               ) -> tuple[np.ndarray, int, bool, str]:
        """From the initial guess w -> (w, iterations, converged, detail). May raise."""

    def _reset_solver(self) -> None:
        """Drop solver-specific warm-start data."""

    def _input_bound(self, input_bound) -> np.ndarray:
        if input_bound is None:
            return np.full(self.steps, self.config.input_bound)
        b = np.asarray(input_bound, dtype=float)
        b = np.full(self.steps, float(b)) if b.ndim == 0 else b.reshape(-1)
        if b.shape != (self.steps,) or not np.all(np.isfinite(b)) or np.any(b < 0):
            raise TestbedError(f"input_bound must be a finite bound >= 0 [rad], a scalar or one per "
                               f"stage ({self.steps},), got {input_bound!r}")
        return b

    def _fallback(self, reason: str, guess: np.ndarray | None, bound: np.ndarray, x0: np.ndarray,
                  start: float, detail: str) -> NMPCSolution:
        if guess is not None:
            self._w = guess
            x_plan, u_plan = self.layout.unpack(guess)
            u_plan = np.clip(u_plan, -bound[:, None], bound[:, None])
            status, taken = "fallback_shifted", "shifted previous plan"
        else:
            x_plan, u_plan = np.tile(x0, (self.steps + 1, 1)), np.zeros((self.steps, NU))
            status, taken = "fallback_neutral", "neutral flap (β_c = 0)"
        if reason == "invalid_state":
            status = "invalid_state"
        self._failures += 1
        if self._failures == 1 or self._failures % 33 == 0:  # at 33 Hz: about once a second
            logger.warning("wing NMPC %s (%d in a row): %s; using the %s", status, self._failures,
                           detail, taken)
        return NMPCSolution(u_plan[0].copy(), x_plan, u_plan, status, 0, time.perf_counter() - start,
                            False, 0.0, f"{detail}; {taken}")


# --------------------------------------------------------------------------- fast solver
def build_qp_function(params: WingParams, config: WingNMPCConfig
                      ) -> tuple[ca.Function, ca.Sparsity, ca.Sparsity]:
    """qp_data(w, x0, U, bound) -> (H, g, A, lba, uba, lbx, ubx) of the QP in Δw.

    H and A as nonzero vectors of the returned sparsities; ``bound`` (N) the input bounds [rad].
    """
    n = config.steps
    F = rk4_step(params, config.dt, config.substeps)
    q = np.asarray(config.state_weights, float)
    q_n = np.asarray(config.terminal_weights, float)
    z, xn, U, ub = ca.SX.sym("z", NZ), ca.SX.sym("xn", NX), ca.SX.sym("U"), ca.SX.sym("ub")
    x, u = z[:NX], z[NX:]
    grad = 2 * ca.vertcat(ca.DM(q) * x, config.input_weight * u)
    con = F(x, u, U) - xn
    jac = ca.jacobian(con, ca.vertcat(z, xn))
    stage = ca.Function("wing_nmpc_stage", [z, xn, U, ub],
                        [grad, ca.vertcat(*jac.nonzeros()), -con, -ub - u, ub - u])
    nw, ng = n * NZ + NX, n * NX
    # constant diagonal Hessian (explicit zeros kept, so the sparsity never depends on values)
    h_diag = np.concatenate([np.tile(2 * np.r_[q, config.input_weight], n), 2 * q_n])
    h_sp, h_perm = _perm(nw, nw, np.arange(nw), np.arange(nw))
    ar, ac = map(np.asarray, jac.sparsity().get_triplet())
    rows = np.concatenate([ar + k * NX for k in range(n)])
    cols = np.concatenate([np.where(ac < NZ, ac + k * NZ, ac - NZ + (k + 1) * NZ) for k in range(n)])
    a_sp, a_perm = _perm(ng, nw, rows, cols)

    w, x0, Um, bound = ca.MX.sym("w", nw), ca.MX.sym("x0", NX), ca.MX.sym("U"), ca.MX.sym("bound", n)
    z_all = ca.reshape(w[: n * NZ], NZ, n)
    next_idx = (np.arange(1, n + 1)[:, None] * NZ + np.arange(NX)).ravel()
    x_next_all = ca.reshape(w[next_idx.tolist()], NX, n)
    gs, as_, cons, lbus, ubus = stage.map(n)(z_all, x_next_all, ca.repmat(Um, 1, n), ca.reshape(bound, 1, n))
    g_t = 2 * ca.DM(q_n) * w[n * NZ:]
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
        "wing_nmpc_qp_data", [w, x0, Um, bound],
        [ca.DM(h_diag[h_perm]), ca.vertcat(ca.vec(gs), g_t), ca.vec(as_)[a_perm.tolist()],
         ca.vec(cons), ca.vec(cons), ca.vertcat(*lbx_parts), ca.vertcat(*ubx_parts)],
        ["w", "x0", "U", "bound"], ["h", "g", "a", "lba", "uba", "lbx", "ubx"])
    return qp_data, h_sp, a_sp


class WingNMPC(WingNMPCSolverBase):
    """The fast wing NMPC: RTI (Gauss-Newton SQP, ``sqp_iterations`` per solve) with HPIPM."""

    def __init__(self, params: WingParams, config: WingNMPCConfig = WingNMPCConfig()) -> None:
        super().__init__(params, config)
        if not ca.has_conic(config.qp_solver):
            raise TestbedError(f"WingNMPCConfig.qp_solver {config.qp_solver!r} is not a casadi conic "
                               "plugin of this install; use 'hpipm' (or osqp, qrqp)")
        qp_data, h_sp, a_sp = build_qp_function(params, config)
        opts = dict(QP_OPTIONS.get(config.qp_solver, {}), error_on_fail=False)
        qp = ca.conic("wing_nmpc_qp", config.qp_solver, {"h": h_sp, "a": a_sp}, opts)
        step = build_step_function(compiled(qp_data, enabled=config.compile), qp, h_sp, a_sp)
        self._step = step
        # preallocated arrays bound to a FunctionBuffer: no per-call conversions (see rti.py)
        self._args = [np.zeros(step.nnz_in(i)) for i in range(step.n_in())]
        self._w_in, self._x0_in, self._U_in, self._bound_in = self._args
        self._w_next, self._kkt, self._qp_cost = (np.zeros(step.nnz_out(i)) for i in range(3))
        self._buf, self._eval = step.buffer()
        for i, arr in enumerate(self._args):
            self._buf.set_arg(i, memoryview(arr))
        for i, arr in enumerate((self._w_next, self._kkt, self._qp_cost)):
            self._buf.set_res(i, memoryview(arr))

    def _solve(self, guess: np.ndarray, x0: np.ndarray, U: float, bound: np.ndarray
               ) -> tuple[np.ndarray, int, bool, str]:
        self._w_in[:], self._x0_in[:], self._U_in[:], self._bound_in[:] = guess, x0, U, bound
        it = 0
        for it in range(1, self.config.sqp_iterations + 1):
            self._eval()
            stat, prim, comp = self._kkt
            if not (np.all(np.isfinite(self._w_next)) and stat < KKT_TOL and prim < KKT_TOL
                    and comp < KKT_TOL):
                return self._w_in.copy(), it, False, (
                    f"{self.config.qp_solver} QP not solved at SQP iteration {it}: KKT residuals "
                    f"stationarity {stat:.2e}, infeasibility {prim:.2e}, complementarity {comp:.2e}")
            step = np.max(np.abs(self._w_next - self._w_in))
            self._w_in[:] = self._w_next
            if step < SQP_TOL:
                break
        return self._w_in.copy(), it, True, ""


# --------------------------------------------------------------------------- reference solver
class WingIpoptNMPC(WingNMPCSolverBase):
    """casadi + Ipopt on the same NLP (exact Hessian, MUMPS), warm-started by shifting."""

    def __init__(self, params: WingParams, config: WingNMPCConfig = WingNMPCConfig()) -> None:
        super().__init__(params, config)
        ocp = build_ocp(params, config)
        nlp = {"x": ocp.w, "p": ocp.p, "f": ocp.cost, "g": ocp.constraints}
        opts = {"expand": True, "print_time": False, "error_on_fail": False,
                "ipopt": {"print_level": 0, "sb": "yes", "tol": config.ipopt_tol,
                          "max_iter": config.ipopt_max_iter, "warm_start_init_point": "yes",
                          "warm_start_bound_push": 1e-6, "warm_start_mult_bound_push": 1e-6}}
        self._solver = ca.nlpsol("wing_nmpc_ipopt", "ipopt", nlp, opts)
        self._lam_x: np.ndarray | None = None
        self._lam_g: np.ndarray | None = None

    def _reset_solver(self) -> None:
        self._lam_x = self._lam_g = None

    def _solve(self, guess: np.ndarray, x0: np.ndarray, U: float, bound: np.ndarray
               ) -> tuple[np.ndarray, int, bool, str]:
        lbw, ubw, lbg, ubg = bounds(self.layout, x0, bound)
        args = dict(x0=guess, p=[U], lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
        if self._lam_x is not None and self._w is not None:
            args["lam_x0"] = self.layout.shift(self._lam_x)
            args["lam_g0"] = shift_stages(self._lam_g, self.steps, NX)
        sol = self._solver(**args)
        stats = self._solver.stats()
        ok = bool(stats.get("success", False))
        if ok:
            self._lam_x = np.asarray(sol["lam_x"]).ravel()
            self._lam_g = np.asarray(sol["lam_g"]).ravel()
        else:
            self._lam_x = self._lam_g = None
        detail = "" if ok else f"Ipopt: {stats.get('return_status', 'unknown status')}"
        return np.asarray(sol["x"]).ravel(), int(stats.get("iter_count", 0)), ok, detail
