"""The quadrotor NMPC optimal-control problem (thesis §VI-B, (40)), shared by both solvers.

Decision vector ``w`` (interleaved stage-wise, the order HPIPM's OCP interface expects)::

    w = [x_0, u_0, s_1,  x_1, u_1, s_2,  ...,  x_{N-1}, u_{N-1}, s_N,  x_N]

with ``x_k`` the 13 states ``[ζ, v, q (wxyz), Ω]``, ``u_k`` the four rotor thrusts [N] and
``s_{k+1} >= 0`` [rad/s] the slack of the body-rate bound on ``Ω_{k+1}``.

Cost (Table IV; no ``dt`` factor, so stage and terminal weights are directly comparable)::

    Σ_{k<N} |e(x_k, x_r,k)|²_Q + |u_k - u_r,k|²_R  +  |e(x_N, x_r,N)|²_{Q_N}
      + Σ_{k=1..N} (ρ1 s_k + ρ2 s_k²)

where ``e = [ζ - ζ_r, v - v_r, q ⊗ q_r^{-1} - [1,0,0,0], Ω - Ω_r]``. With the default zero
weight on the error's w component this is exactly (40); the ``- 1`` only makes a non-zero
w weight mean something sensible (zero at the reference).

Constraints, per stage ``k = 0..N-1`` (the rows of ``g``, also in HPIPM's order)::

    F(x_k, u_k) - x_{k+1} = 0                              (RK4, one step of length T/N)
    F_Ω(x_k, u_k) - s_{k+1} <= rate_bound[k]               (3 rows)
    F_Ω(x_k, u_k) + s_{k+1} >= -rate_bound[k]              (3 rows)

and box bounds ``x_0 = x0``, ``u_lo[k] <= u_k <= u_hi[k]``, ``s >= 0``. The rate rows use
``F_Ω(x_k, u_k)`` (equal to ``Ω_{k+1}`` on the dynamics) so that every row involves one stage
only. The bounds enter through ``lbx/ubx/lbg/ubg``, so tightened bounds change nothing but
numbers between solves.

Soft rate bound: an L1 exact penalty ``ρ1 s`` (plus a small ``ρ2 s²`` to keep the QP strictly
convex). For any ρ1 above the bound's Lagrange multiplier the optimum is the hard-constrained
one whenever that is feasible; when a tightened set is empty the solver still returns the
least-violating plan instead of failing (the max slack is reported).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from testbed.core import TestbedError, integrators
from testbed.core.quadrotor_model import NOMINAL_DIM, QUAT, RATE, nominal_dynamics
from testbed.core.quadrotor_params import QuadrotorParams
from testbed.core.rotations import ca_quat_multiply

NX = NOMINAL_DIM  # 13 states
NU = 4  # rotor thrusts
NRATE = 3  # body-rate components
NG = 2 * NRATE  # soft rate rows per stage
STATE_WEIGHTS = (200.0, 200.0, 500.0, 1.0, 1.0, 1.0, 0.0, 5.0, 5.0, 200.0, 1.0, 1.0, 1.0)
INPUT_WEIGHTS = (6.0, 6.0, 6.0, 6.0)
NO_TERMINAL_COST = (0.0,) * 13  # (40) / (5.1): the stage sum only


@dataclass(frozen=True)
class NMPCConfig:
    """Problem and solver settings. ``None`` bounds are taken from :class:`QuadrotorParams`."""

    horizon: float = 1.0  # s, T
    steps: int = 20  # N (dt = T/N)
    state_weights: tuple[float, ...] = STATE_WEIGHTS  # Q_x diag on e (13), [m, m/s, -, rad/s]^-2
    # Q_N diag on e(x_N) (13). Default zeros: (40) = (5.1), the article's NMPC has no terminal cost (Part III
    # §5, first paragraphs: the terminal cost is *the* modification; Table 5.1 "No Terminal Cost" is Table VI).
    # STATE_WEIGHTS: (5.2), the Part III variant (controller `tightly-coupled-terminal-cost`).
    terminal_weights: tuple[float, ...] = NO_TERMINAL_COST
    input_weights: tuple[float, ...] = INPUT_WEIGHTS  # Q_u diag on u - u_r, N^-2
    thrust_min: float | None = None  # N per rotor, default bound
    thrust_max: float | None = None  # N per rotor, default bound
    rate_max: float | None = None  # rad/s, default |Ω| bound
    # "summed": Σ_k l(x_k, u_k) as (40) prints it; "integrated": each stage term times the shooting
    # interval T/N (the integral ∫ l dt as acados' cost_scaling does by default), terminal term unscaled.
    cost_scaling: str = "summed"
    slack_l1: float = 1.0e4  # ρ1, per (rad/s) of rate violation
    slack_l2: float = 1.0e2  # ρ2, per (rad/s)^2
    sqp_iterations: int = 1  # fast solver: 1 = real-time iteration
    qp_solver: str = "hpipm"  # casadi conic plugin (hpipm: fastest)
    # hpipm only: "ocp" = HPIPM's own OCP-QP interface (controllers/nmpc/hpipm_ocp.py, compiled; falls
    # back to "conic" where it cannot be built), "conic" = casadi's conic layer over HPIPM
    qp_interface: str = "ocp"
    qp_condensing: int = 5  # "ocp": stages of the QP after HPIPM's partial condensing (>= steps: none)
    compile: bool = True  # fast solver: compile linearisation (cached)
    ipopt_tol: float = 1e-8  # reference solver's tolerance (Ipopt's tol)
    ipopt_max_iter: int = 200  # reference solver's iteration cap

    def __post_init__(self) -> None:
        if not self.horizon > 0 or self.steps < 1:
            raise TestbedError(f"NMPCConfig: need horizon > 0 [s] and steps >= 1, got {self.horizon!r}, {self.steps!r}")
        for name, n in (("state_weights", NX), ("terminal_weights", NX), ("input_weights", NU)):
            w = np.asarray(getattr(self, name), dtype=float)
            if w.shape != (n,) or np.any(w < 0) or not np.all(np.isfinite(w)):
                raise TestbedError(f"NMPCConfig.{name}: need {n} finite weights >= 0, got {w!r}")
        if self.cost_scaling not in ("summed", "integrated"):
            raise TestbedError(f"NMPCConfig.cost_scaling must be 'summed' or 'integrated', got {self.cost_scaling!r}")
        if not (self.slack_l1 > 0 and self.slack_l2 > 0):
            raise TestbedError("NMPCConfig: slack_l1 and slack_l2 must be > 0 (soft rate bound)")
        if self.qp_interface not in ("ocp", "conic"):
            raise TestbedError(f"NMPCConfig.qp_interface must be 'ocp' or 'conic', got {self.qp_interface!r}")
        if self.qp_condensing < 1:
            raise TestbedError(
                f"NMPCConfig.qp_condensing must be >= 1 (stages after condensing), got {self.qp_condensing!r}"
            )
        if self.sqp_iterations < 1:
            raise TestbedError("NMPCConfig.sqp_iterations must be >= 1 (1 = RTI)")

    @property
    def dt(self) -> float:
        """Shooting interval T/N [s]."""
        return self.horizon / self.steps

    @property
    def stage_cost_scale(self) -> float:
        """Factor on the stage weights Q_x, Q_u: 1 (summed) or T/N (integrated) [-]."""
        return 1.0 if self.cost_scaling == "summed" else self.dt

    def thrust_bounds(self, params: QuadrotorParams) -> tuple[float, float]:
        lo = params.thrust_min if self.thrust_min is None else self.thrust_min
        hi = params.thrust_max if self.thrust_max is None else self.thrust_max
        if not lo < hi:
            raise TestbedError(f"NMPCConfig: thrust_min {lo} must be < thrust_max {hi} [N]")
        return float(lo), float(hi)

    def default_rate_bound(self, params: QuadrotorParams) -> float:
        return float(params.body_rate_max if self.rate_max is None else self.rate_max)


@dataclass(frozen=True)
class Layout:
    """Index arrays of the stage blocks inside ``w`` and ``g`` (shapes in the field comments)."""

    steps: int
    x: np.ndarray  # (N+1, 13) indices of x_k in w
    u: np.ndarray  # (N, 4) indices of u_k in w
    s: np.ndarray  # (N,) indices of s_{k+1} in w
    dyn: np.ndarray  # (N, 13) rows of the dynamics defects in g
    rate: np.ndarray  # (N, 6) rows of the soft rate bounds in g

    @classmethod
    def build(cls, steps: int) -> Layout:
        stage = NX + NU + 1
        base = np.arange(steps) * stage
        x = np.vstack([base[:, None] + np.arange(NX), [steps * stage + np.arange(NX)]])
        rows = np.arange(steps) * (NX + NG)
        return cls(
            steps,
            x,
            base[:, None] + NX + np.arange(NU),
            base + NX + NU,
            rows[:, None] + np.arange(NX),
            rows[:, None] + NX + np.arange(NG),
        )

    @property
    def nw(self) -> int:
        return self.steps * (NX + NU + 1) + NX

    @property
    def ng(self) -> int:
        return self.steps * (NX + NG)

    def pack(self, x_plan: np.ndarray, u_plan: np.ndarray, slack: np.ndarray) -> np.ndarray:
        w = np.empty(self.nw)
        w[self.x] = x_plan
        w[self.u] = u_plan
        w[self.s] = slack
        return w

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """-> x_plan (N+1, 13), u_plan (N, 4), slack (N,)."""
        return w[self.x], w[self.u], w[self.s]


def rk4_step(params: QuadrotorParams, dt: float) -> ca.Function:
    """F(x[13], u[4]) -> x_next[13]: one RK4 step of ``nominal_dynamics`` over ``dt`` [s]."""
    f = nominal_dynamics(params)
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    return ca.Function("rk4", [x, u], [integrators.rk4_step(lambda xs, _stage: f(xs, u), x, dt)], ["x", "u"], ["xn"])


def state_error(x, x_ref):
    """e(x, x_r) (13): [ζ-ζ_r, v-v_r, q ⊗ q_r^{-1} - [1,0,0,0], Ω-Ω_r] (casadi expressions)."""
    q, qr = x[QUAT], x_ref[QUAT]
    qr_inv = ca.vertcat(qr[0], -qr[1], -qr[2], -qr[3])
    qe = ca_quat_multiply(q, qr_inv)  # qr is unit norm: its conjugate is its inverse
    return ca.vertcat(x[0:6] - x_ref[0:6], qe - ca.DM([1, 0, 0, 0]), x[RATE] - x_ref[RATE])


@dataclass(frozen=True)
class OCP:
    """The symbolic problem: ``w`` (nw), parameter ``p = [vec(x_ref), vec(u_ref)]``.

    ``residual`` r(w, p) is such that the cost is ``|r|² + ρ1 Σ s`` (Gauss-Newton form);
    ``constraints`` g(w) has the rows of the module docstring.
    """

    layout: Layout
    w: ca.SX
    p: ca.SX
    residual: ca.SX
    cost: ca.SX
    constraints: ca.SX

    @property
    def n_params(self) -> int:
        return self.p.numel()


def build_ocp(params: QuadrotorParams, config: NMPCConfig) -> OCP:
    """Symbolic cost and constraints of (40) on the :class:`Layout` ordering."""
    n = config.steps
    layout = Layout.build(n)
    F = rk4_step(params, config.dt)
    w = ca.SX.sym("w", layout.nw)
    x_ref = ca.SX.sym("x_ref", NX, n + 1)  # column k = x_r,k
    u_ref = ca.SX.sym("u_ref", NU, n)
    sq = np.sqrt(config.stage_cost_scale * np.asarray(config.state_weights, float))
    sq_n = np.sqrt(np.asarray(config.terminal_weights, float))
    sq_u = np.sqrt(config.stage_cost_scale * np.asarray(config.input_weights, float))
    res, g = [], []
    for k in range(n):
        xk, uk, sk = w[layout.x[k]], w[layout.u[k]], w[layout.s[k]]
        res += [sq * state_error(xk, x_ref[:, k]), sq_u * (uk - u_ref[:, k]), np.sqrt(config.slack_l2) * sk]
        xn = F(xk, uk)
        g += [xn - w[layout.x[k + 1]], xn[RATE] - sk, xn[RATE] + sk]
    res.append(sq_n * state_error(w[layout.x[n]], x_ref[:, n]))
    residual = ca.vertcat(*res)
    cost = ca.sumsqr(residual) + config.slack_l1 * ca.sum1(w[layout.s])
    p = ca.vertcat(ca.vec(x_ref), ca.vec(u_ref))
    return OCP(layout, w, p, residual, cost, ca.vertcat(*g))


def pack_parameters(x_ref: np.ndarray, u_ref: np.ndarray) -> np.ndarray:
    """p from x_ref (N+1, 13) and u_ref (N, 4), matching :func:`build_ocp`'s ``p``."""
    return np.concatenate([x_ref.ravel(), u_ref.ravel()])  # row-major (k, i) = casadi vec(NX x N)


def bounds(
    layout: Layout, x0: np.ndarray, u_lo: np.ndarray, u_hi: np.ndarray, rate_bound: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """lbw, ubw (nw) and lbg, ubg (ng) for x0 (13), u_lo/u_hi (N, 4) [N], rate_bound (N,) [rad/s]."""
    lbw = np.full(layout.nw, -np.inf)
    ubw = np.full(layout.nw, np.inf)
    lbw[layout.x[0]] = ubw[layout.x[0]] = x0
    lbw[layout.u], ubw[layout.u] = u_lo, u_hi
    lbw[layout.s] = 0.0
    lbg = np.zeros(layout.ng)
    ubg = np.zeros(layout.ng)
    rb = np.asarray(rate_bound, float)[:, None]
    lbg[layout.rate[:, :NRATE]], ubg[layout.rate[:, :NRATE]] = -np.inf, rb
    lbg[layout.rate[:, NRATE:]], ubg[layout.rate[:, NRATE:]] = -rb, np.inf
    return lbw, ubw, lbg, ubg
