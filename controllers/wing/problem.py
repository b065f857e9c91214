"""The wing NMPC's optimal-control problem (26), shared by the fast and the reference solver.

Decision vector ``w`` (stage-wise, the order HPIPM's OCP interface expects)::

    w = [x_0, u_0,  x_1, u_1,  ...,  x_{N-1}, u_{N-1},  x_N]

with ``x_k = [h, α, ḣ, α̇, β]`` (m, rad, m/s, rad/s, rad) and ``u_k = β_c`` [rad]. Cost (26)::

    Σ_{k<N} x_kᵀ Q_x x_k + Q_u u_k²   (+ x_Nᵀ Q_N x_N, Q_N = 0 by default: (26) has none)

subject to ``x_{k+1} = F(x_k, u_k)`` (RK4 of the nominal model (22)-(25), ``substeps`` steps
per shooting interval T/N), ``x_0 = x0`` and ``|u_k| <= ū_k`` (ū_k = u_b = 10 deg, or the
tightened bound of the robust controller). The freestream U is a run-time parameter ``p``.
The cost is quadratic, so the Gauss-Newton Hessian is exact.

Why two RK4 steps per 50 ms interval: the servo pole (τ_β = 30 ms, λ dt = -1.67 at one
step) is damped by 0.272 per interval by one RK4 step instead of the exact e^{-1.67} = 0.189;
with two steps 0.1915.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from testbed.core import TestbedError, integrators, wing_model
from testbed.core.timing import steps_of_duration
from testbed.core.wing_params import WingParams

NX = wing_model.STATE_DIM  # 5 states
NU = 1  # flap command β_c
NZ = NX + NU  # stage block [x_k, u_k]


@dataclass(frozen=True)
class WingNMPCConfig:
    """Problem, rate and solver settings of the wing NMPC (defaults: thesis Table I, §V-A)."""

    horizon: float = 1.0  # s, T
    steps: int = 20  # N (shooting interval T/N = 50 ms)
    period: float = 0.03  # s, one solve per period (33.33 Hz)
    state_weights: tuple[float, ...] = (1.0,) * NX  # Q_x diag [m⁻², rad⁻², (m/s)⁻², (rad/s)⁻², rad⁻²]
    input_weight: float = 1.0  # Q_u [rad⁻²]
    terminal_weights: tuple[float, ...] = (0.0,) * NX  # Q_N diag (none in (26))
    input_bound: float = math.radians(10.0)  # rad, u_b
    substeps: int = 2  # RK4 steps per shooting interval
    sqp_iterations: int = 1  # fast solver: 1 = real-time iteration
    qp_solver: str = "hpipm"  # casadi conic plugin of the fast solver
    # hpipm only: "ocp" = HPIPM's own OCP-QP interface (controllers/nmpc/hpipm_ocp.py; "conic" where it
    # cannot be built), "conic" = casadi's conic layer over HPIPM
    qp_interface: str = "ocp"
    qp_condensing: int = 5  # "ocp": stages of the QP after HPIPM's partial condensing (>= steps: none)
    compile: bool = True  # compile the linearisation (cached)
    ipopt_tol: float = 1e-8  # reference solver's tolerance
    ipopt_max_iter: int = 200  # reference solver's iteration cap

    def __post_init__(self) -> None:
        if not (self.horizon > 0 and math.isfinite(self.horizon)) or self.steps < 1:
            raise TestbedError(
                f"WingNMPCConfig: need horizon > 0 s and steps >= 1, got {self.horizon!r} s, {self.steps!r}"
            )
        if not self.period > 0:
            raise TestbedError(f"WingNMPCConfig.period must be > 0 s, got {self.period!r}")
        for name in ("state_weights", "terminal_weights"):
            w = np.asarray(getattr(self, name), dtype=float)
            if w.shape != (NX,) or np.any(w < 0) or not np.all(np.isfinite(w)):
                raise TestbedError(f"WingNMPCConfig.{name}: need {NX} finite weights >= 0, got {w!r}")
        if not self.input_weight > 0:
            raise TestbedError("WingNMPCConfig.input_weight must be > 0 (it keeps the QP strictly convex)")
        if not 0 < self.input_bound < math.pi / 2:
            raise TestbedError(f"WingNMPCConfig.input_bound must be in (0, π/2) rad, got {self.input_bound!r}")
        if self.substeps < 1 or self.sqp_iterations < 1:
            raise TestbedError("WingNMPCConfig: substeps and sqp_iterations must be >= 1")
        if self.qp_interface not in ("ocp", "conic") or self.qp_condensing < 1:
            raise TestbedError(
                f"WingNMPCConfig: qp_interface must be 'ocp' or 'conic' and qp_condensing >= 1, "
                f"got {self.qp_interface!r}, {self.qp_condensing!r}"
            )

    @property
    def dt(self) -> float:
        """Shooting interval T/N [s]."""
        return self.horizon / self.steps

    def check_timing(self, physics_dt: float) -> None:
        """Refuse a solve period or shooting interval that is not a whole number of physics steps."""
        if not physics_dt > 0:
            raise TestbedError(f"physics step must be > 0 s, got {physics_dt!r}")
        steps_of_duration(self.period, physics_dt, what=f"wing NMPC period ({1 / self.period:g} Hz)")
        steps_of_duration(
            self.dt, physics_dt, what=f"wing NMPC shooting interval T/N = {self.horizon:g} s / {self.steps}"
        )


def check_speed(U: float) -> float:
    """U [m/s] as a float; refuses U <= 0 or non-finite (the aerodynamics divide by U)."""
    try:
        U = float(U)
    except (TypeError, ValueError):
        raise TestbedError(f"freestream U must be a number [m/s], got {U!r}") from None
    if not (math.isfinite(U) and U > 0):
        raise TestbedError(f"freestream U = {U!r} m/s must be > 0: the quasi-steady aerodynamics (23)-(24) divide by U")
    return U


@dataclass(frozen=True)
class Layout:
    """Index arrays into ``w``: ``x`` (N+1, 5), ``u`` (N, 1); ``dyn`` (N, 5) rows of ``g``."""

    steps: int
    x: np.ndarray
    u: np.ndarray
    dyn: np.ndarray

    @classmethod
    def build(cls, steps: int) -> Layout:
        base = np.arange(steps) * NZ
        x = np.vstack([base[:, None] + np.arange(NX), [steps * NZ + np.arange(NX)]])
        return cls(steps, x, base[:, None] + NX + np.arange(NU), np.arange(steps)[:, None] * NX + np.arange(NX))

    @property
    def nw(self) -> int:
        return self.steps * NZ + NX

    @property
    def ng(self) -> int:
        return self.steps * NX

    def pack(self, x_plan: np.ndarray, u_plan: np.ndarray) -> np.ndarray:
        w = np.empty(self.nw)
        w[self.x], w[self.u] = x_plan, u_plan
        return w

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """-> x_plan (N+1, 5), u_plan (N, 1)."""
        return w[self.x], w[self.u]

    def shift(self, w: np.ndarray) -> np.ndarray:
        """w one stage later (x_N and u_{N-1} repeated): the warm start."""
        x, u = self.unpack(w)
        return self.pack(np.vstack([x[1:], x[-1:]]), np.vstack([u[1:], u[-1:]]))


def rk4_step(params: WingParams, dt: float, substeps: int) -> ca.Function:
    """F(x[5], u, U) -> x_next[5]: ``substeps`` RK4 steps of the nominal model over ``dt`` [s]."""
    f = wing_model.nominal_dynamics(params)
    x, u, U = ca.SX.sym("x", NX), ca.SX.sym("u"), ca.SX.sym("U")
    h = dt / substeps
    xk = x
    for _ in range(substeps):
        xk = integrators.rk4_step(lambda xs, _stage: f(xs, u, U), xk, h)
    return ca.Function("wing_rk4", [x, u, U], [xk], ["x", "u", "U"], ["xn"])


def rollout_function(params: WingParams, config: WingNMPCConfig) -> ca.Function:
    """rollout(x0[5], u[N], U) -> x[5, N+1]: the nominal model driven by the plan's inputs."""
    F = rk4_step(params, config.dt, config.substeps)
    x0, u, U = ca.SX.sym("x0", NX), ca.SX.sym("u", config.steps), ca.SX.sym("U")
    xs = [x0]
    for k in range(config.steps):
        xs.append(F(xs[-1], u[k], U))
    return ca.Function("wing_rollout", [x0, u, U], [ca.horzcat(*xs)], ["x0", "u", "U"], ["x"])


def stage_cost(config: WingNMPCConfig, x_plan: np.ndarray, u_plan: np.ndarray) -> float:
    """(26) evaluated on a plan: x_plan (N+1, 5), u_plan (N, 1) -> cost [-]."""
    q = np.asarray(config.state_weights, float)
    q_n = np.asarray(config.terminal_weights, float)
    x = np.asarray(x_plan, float)
    u = np.asarray(u_plan, float).reshape(-1)
    return float(np.sum(x[:-1] ** 2 @ q) + config.input_weight * np.sum(u**2) + x[-1] ** 2 @ q_n)


@dataclass(frozen=True)
class OCP:
    """Symbolic (26): ``w`` (nw), ``p = [U]``, ``cost``, dynamics defects ``constraints`` (ng)."""

    layout: Layout
    w: ca.SX
    p: ca.SX
    cost: ca.SX
    constraints: ca.SX


def build_ocp(params: WingParams, config: WingNMPCConfig) -> OCP:
    n = config.steps
    layout = Layout.build(n)
    F = rk4_step(params, config.dt, config.substeps)
    w, U = ca.SX.sym("w", layout.nw), ca.SX.sym("U")
    q = ca.DM(np.asarray(config.state_weights, float))
    q_n = ca.DM(np.asarray(config.terminal_weights, float))
    cost, g = 0, []
    for k in range(n):
        xk, uk = w[layout.x[k].tolist()], w[layout.u[k].tolist()]
        cost += ca.dot(q, xk * xk) + config.input_weight * ca.sumsqr(uk)
        g.append(F(xk, uk, U) - w[layout.x[k + 1].tolist()])
    xn = w[layout.x[n].tolist()]
    cost += ca.dot(q_n, xn * xn)
    return OCP(layout, w, ca.vertcat(U), cost, ca.vertcat(*g))


def bounds(
    layout: Layout, x0: np.ndarray, u_bound: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """lbw, ubw (nw), lbg, ubg (ng) for x0 (5) and per-stage |u_k| <= u_bound (N,) [rad]."""
    lbw, ubw = np.full(layout.nw, -np.inf), np.full(layout.nw, np.inf)
    lbw[layout.x[0]] = ubw[layout.x[0]] = x0
    lbw[layout.u[:, 0]], ubw[layout.u[:, 0]] = -u_bound, u_bound
    return lbw, ubw, np.zeros(layout.ng), np.zeros(layout.ng)
