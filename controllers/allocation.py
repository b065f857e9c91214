"""Rotor-speed control allocation, thesis (56) / (4.23).

Problem (the thesis writes ``G1 ω`` but means the thrusts ``u = c_t ω∘²`` of (39)):

    ω_c = argmin_ω  Σ_j w_j r_j(ω)²,
    r(ω) = [T_c; τ_c] - G1 c_t ω∘² - G2 Δt⁻¹ (ω - ω_prev),     ω_min ≤ ω ≤ ω_max,

with ``w = (5, 5, 5, 1)`` on ``(T [N], τ_x, τ_y, τ_z [N m])`` (Table IV), so that under
saturation the yaw torque is given up before thrust and tilt. ``ω_prev`` is the previous
command and ``Δt`` the INDI period: ``G2 Δt⁻¹ (ω - ω_prev)`` is the rotor-acceleration
(yaw) torque.

Solver (pure numpy/scipy):

1. *Exact path* (wrench attainable inside the box, the usual case). The T, τ_x, τ_y rows of
   G1 have the yaw pattern ``s`` as null vector, so the thrusts meeting them are
   ``u = u_a + λ s``, ``u_a = G1⁻¹ [T, τ_x, τ_y, 0]``; along that line the yaw row (G1 and
   G2 terms) is strictly increasing in λ and the box is an interval of λ. (56) then reduces
   to one monotone scalar root, found by Brent's method: zero residual. This path is
   :func:`controllers.indi.laws.allocate_exact`, the law the flights' compiled tick runs.
2. *Saturated path*. First a convex surrogate in thrust space, the G2 term linearised at
   the previous command, solved as one bounded linear least-squares problem (this is the
   global optimum of (56) when G2 is off). With G2 on, Gauss-Newton in ω then refines it on
   the true cost (G2 is linear in ω, G1 quadratic): each step a bounded linear
   least-squares problem, solved by ``scipy.optimize.lsq_linear(method="bvls")`` unless the
   previous step's active set passes the KKT test, and a backtracking line search that keeps
   every iterate in the box and the cost decreasing. With G2, (56) is not convex, so this is
   a local solution, as with the thesis' MATLAB SQP; on stress tests it is within about 3 %
   of the best of several ``scipy.optimize.least_squares`` runs.

The returned speeds are clipped to ``[ω_min, ω_max]`` as a last guard against rounding, so
they never leave the bounds. Non-finite inputs raise :class:`NonFiniteAllocationInput` by
default; with ``nonfinite_policy="hold"`` the previous command (clipped; hover speed if
that is unusable) is returned instead, flagged ``info["status"] == "nonfinite_input"``.

Cost per call (Python 3.11, numpy 2.4, scipy 1.17, on a shared 2-core box): see
``tests/test_allocation.py::test_timing_report``; roughly 0.1 ms exact, 0.5-2 ms saturated.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from controllers.indi import laws
from testbed.core import TestbedError
from testbed.core.quadrotor_params import ROTOR_SPIN_SIGNS, QuadrotorParams

logger = logging.getLogger(__name__)


class NonFiniteAllocationInput(TestbedError):
    """The wrench command or the previous rotor speed contains NaN or inf."""


@dataclass(frozen=True)
class AllocationConfig:
    """Weights and numerics of (56)."""

    weights: tuple[float, float, float, float] = (5.0, 5.0, 5.0, 1.0)  # on squared residuals of
    #   (T [N], τ_x, τ_y, τ_z [N m]); W of (56), Table IV
    dt: float = 0.004  # s, INDI period Δt of the G2 finite difference (250 Hz)
    rotor_acceleration_term: bool = True  # include G2 Δt⁻¹ (ω - ω_prev)
    max_gauss_newton_iterations: int = 10  # saturated path
    speed_tolerance: float = 0.05  # rad/s, stop when the Gauss-Newton step is below this
    linearisation_floor: float = 0.05  # fraction of ω_max: d(c_t ω²)/dω is taken at ω >= this,
    #   so a rotor at ω = 0 still sees its thrust authority (0 would be a spurious stationary point)
    nonfinite_policy: Literal["raise", "hold"] = "raise"

    def __post_init__(self) -> None:
        if len(self.weights) != 4 or not all(w > 0 for w in self.weights):
            raise TestbedError("AllocationConfig.weights must be four positive numbers (T, τ_x, τ_y, τ_z)")
        if not self.dt > 0:
            raise TestbedError(f"AllocationConfig.dt must be > 0 s, got {self.dt!r}")
        if self.max_gauss_newton_iterations < 1:
            raise TestbedError("AllocationConfig iteration limits must be >= 1")
        if not 0 < self.linearisation_floor < 1:
            raise TestbedError("AllocationConfig.linearisation_floor must be in (0, 1)")
        if self.nonfinite_policy not in ("raise", "hold"):
            raise TestbedError("AllocationConfig.nonfinite_policy must be 'raise' or 'hold'")


@dataclass(frozen=True)
class AllocationResult:
    """Output of :meth:`RotorAllocator.allocate`.

    ``omega``: commanded rotor speeds ω_c, shape (4,) [rad/s], always within the bounds.
    ``thrusts``: ``c_t ω_c∘²``, shape (4,) [N]. ``wrench``: the wrench the model predicts for
    ω_c, ``G1 u + G2 Δt⁻¹ (ω_c - ω_prev)``, shape (4,) [N, N m]. ``residual``: demanded minus
    predicted wrench, shape (4,). ``info``: status, path, iterations, cost, saturation, time.
    """

    omega: np.ndarray
    thrusts: np.ndarray
    wrench: np.ndarray
    residual: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)


class RotorAllocator:
    """Solves (56) each INDI step; remembers the previous command ω_prev for the G2 term."""

    def __init__(self, params: QuadrotorParams, config: AllocationConfig = AllocationConfig()) -> None:
        self.params = params
        self.config = config
        self._G1 = params.G1
        self._K = params.G2 / config.dt if config.rotor_acceleration_term else np.zeros((4, 4))
        self._sqrt_w = np.sqrt(np.asarray(config.weights, dtype=float))
        self._ct = params.thrust_coeff
        self._w_lo = params.rotor_speed_min
        self._w_hi = params.rotor_speed_max
        self._w_lo_v = np.full(4, self._w_lo)
        self._w_hi_v = np.full(4, self._w_hi)
        self._u_lo_v = np.full(4, params.thrust_min)
        self._u_hi_v = np.full(4, params.thrust_max)
        self._w_floor = config.linearisation_floor * self._w_hi
        self._G1_inv = np.linalg.inv(self._G1)
        self._G1_inv3 = np.ascontiguousarray(self._G1_inv[:, :3])
        if np.any(self._K[:3]):
            raise TestbedError("RotorAllocator: G2 must act on the yaw row only (rows 0-2 zero), as (39) has it")
        self._K_yaw = np.ascontiguousarray(self._K[3])
        self._spin = ROTOR_SPIN_SIGNS.astype(float)
        self._omega_prev = np.full(4, params.hover_rotor_speed)

    # ---------------------------------------------------------------- state
    def reset(self, *, omega_prev: np.ndarray | None = None) -> None:
        """Forget the previous command; ``omega_prev`` (4,) [rad/s] defaults to hover speed."""
        if omega_prev is None:
            self._omega_prev = np.full(4, self.params.hover_rotor_speed)
        else:
            self._omega_prev = np.clip(np.asarray(omega_prev, dtype=float), self._w_lo, self._w_hi)

    @property
    def omega_prev(self) -> np.ndarray:
        """The previous command ω_{c,k-1}, shape (4,) [rad/s]."""
        return self._omega_prev.copy()

    # ---------------------------------------------------------------- model
    def predicted_wrench(self, *, omega: np.ndarray, omega_prev: np.ndarray) -> np.ndarray:
        """``G1 c_t ω∘² + G2 Δt⁻¹ (ω - ω_prev)``, shape (4,) [N, N m]."""
        return laws.predicted_wrench(
            np.ascontiguousarray(omega, dtype=float), np.ascontiguousarray(omega_prev, dtype=float),
            self._G1, self._K_yaw, self._ct,
        )  # fmt: skip

    def _residual(self, omega: np.ndarray, target: np.ndarray, w_prev: np.ndarray) -> np.ndarray:
        """The wrench demand ``target`` (4,) less the model's wrench for ω (4,): the law of
        :func:`controllers.indi.laws.predicted_wrench`, the one the exact path and the tick use."""
        return target - self.predicted_wrench(omega=omega, omega_prev=w_prev)

    def _jacobian(self, omega: np.ndarray) -> np.ndarray:
        """d(wrench)/dω, (4, 4): ``G1 diag(2 c_t ω) + G2/Δt``, with ω floored (see config)."""
        return self._G1 * (2.0 * self._ct * np.maximum(omega, self._w_floor)) + self._K

    def _cost(self, r: np.ndarray) -> float:
        sr = self._sqrt_w * r
        return float(sr @ sr)

    # ---------------------------------------------------------------- solve
    def allocate(self, *, thrust: float, torque: np.ndarray, omega_prev: np.ndarray | None = None) -> AllocationResult:
        """Rotor speeds for the collective thrust ``thrust`` [N] and body torque ``torque`` (3,)
        [N m]. ``omega_prev`` (4,) [rad/s] overrides the remembered previous command."""
        t0 = time.perf_counter()
        target = np.array([thrust, *np.asarray(torque, dtype=float).reshape(3)], dtype=float)
        w_prev = self._omega_prev if omega_prev is None else np.asarray(omega_prev, dtype=float)
        if not (np.all(np.isfinite(target)) and np.all(np.isfinite(w_prev))):
            return self._nonfinite(target, w_prev, t0)
        w_prev = w_prev.reshape(4)

        omega, iterations = self._solve_exact(target, w_prev)
        path = "exact"
        if omega is None:
            start = self._start(target, w_prev)
            omega, iterations = (start, 0) if not np.any(self._K) else self._gauss_newton(start, target, w_prev)
            path = "bounded"

        omega = np.clip(omega, self._w_lo, self._w_hi)
        self._omega_prev = omega
        return self._result(omega, target, w_prev, status="ok", path=path, iterations=iterations, t0=t0)

    def _solve_exact(self, target: np.ndarray, w_prev: np.ndarray):
        """Exact solution when one exists in the box, else (None, 0): the one monotone scalar
        root of :func:`controllers.indi.laws.allocate_exact` (Brent's method), the law the
        flights' compiled tick runs."""
        solved, omega, iterations = laws.allocate_exact(
            target, np.ascontiguousarray(w_prev, dtype=float), self._G1_inv3, self._G1[3], self._K_yaw,
            self._spin, self._ct, self.params.thrust_min, self.params.thrust_max, self._w_lo, self._w_hi,
        )  # fmt: skip
        return (omega, int(iterations)) if solved else (None, 0)

    def _surrogate(self, target: np.ndarray, w_prev: np.ndarray) -> np.ndarray:
        """Convex surrogate in thrust space: G2 term linearised at the previous command,
        ``ω ≈ ω_p + (u - u_p) / (2 c_t ω_p)``; one bounded linear least-squares problem on the
        thrust box. Exact (global) when G2 is off. Returns rotor speeds (4,)."""
        w_p = np.clip(w_prev, self._w_lo, self._w_hi)
        u_p = self._ct * w_p * w_p
        K_lin = self._K / (2.0 * self._ct * np.maximum(w_p, self._w_floor))
        A = self._G1 + K_lin
        y = target - self._K @ (w_p - w_prev) + K_lin @ u_p
        S = self._sqrt_w
        u, _ = self._box_lsq(S[:, None] * A, S * y, None, self._u_lo_v, self._u_hi_v)
        return np.sqrt(u / self._ct)

    def _start(self, target: np.ndarray, w_prev: np.ndarray) -> np.ndarray:
        """Gauss-Newton start: the cheapest of the surrogate solution and the previous command."""
        candidates = (self._surrogate(target, w_prev), np.clip(w_prev, self._w_lo, self._w_hi))
        costs = [self._cost(self._residual(c, target, w_prev)) for c in candidates]
        return candidates[int(np.argmin(costs))]

    def _gauss_newton(self, omega: np.ndarray, target: np.ndarray, w_prev: np.ndarray) -> tuple[np.ndarray, int]:
        """Gauss-Newton in ω: each step a bounded linear least-squares problem (BVLS, or the
        previous active set when it passes the KKT test), then a backtracking line search on
        the true cost. Convex combinations of box points stay in the box, and every accepted
        step lowers the cost."""
        S = self._sqrt_w
        r = self._residual(omega, target, w_prev)
        cost = self._cost(r)
        active = None
        it = 0
        for it in range(1, self.config.max_gauss_newton_iterations + 1):  # noqa: B007 (returned)
            J = self._jacobian(omega)
            w_gn, active = self._box_lsq(S[:, None] * J, S * (r + J @ omega), active, self._w_lo_v, self._w_hi_v)
            alpha, cost_new = 1.0, np.inf
            while alpha >= 1e-2:
                w_new = omega + alpha * (w_gn - omega)
                r_new = self._residual(w_new, target, w_prev)
                cost_new = self._cost(r_new)
                if cost_new <= cost:
                    break
                alpha *= 0.5
            if cost_new > cost:  # no descent along the GN direction: stationary
                break
            d_omega = np.max(np.abs(w_new - omega))
            omega, r, cost = w_new, r_new, cost_new
            if d_omega < self.config.speed_tolerance:
                break
        return omega, it

    def _box_lsq(self, A: np.ndarray, y: np.ndarray, active: np.ndarray | None, lo: np.ndarray, hi: np.ndarray):
        """min ||A x - y|| on the box [lo, hi]. ``active`` (4,) in {-1, 0, +1} (at lower bound,
        free, at upper bound) is a guess: if the reduced solution with that active set meets
        the KKT conditions it is the (convex) optimum; otherwise BVLS solves it."""
        if active is None:
            x0 = np.linalg.lstsq(A, y, rcond=None)[0]
            active = np.where(x0 < lo, -1, np.where(x0 > hi, 1, 0))
        x = np.where(active < 0, lo, np.where(active > 0, hi, 0.0))
        free = active == 0
        if np.any(free):
            x[free] = np.linalg.lstsq(A[:, free], y - A[:, ~free] @ x[~free], rcond=None)[0]
        grad = A.T @ (A @ x - y)
        scale = 1e-9 * (1.0 + np.max(np.abs(A.T @ y)))
        kkt = (
            np.all(x[free] >= lo[free])
            and np.all(x[free] <= hi[free])
            and np.all(grad[active < 0] >= -scale)
            and np.all(grad[active > 0] <= scale)
        )
        if kkt:
            return x, active
        from scipy.optimize import lsq_linear  # here, not at import (~0.5 s); the KKT check above usually suffices

        sol = lsq_linear(A, y, bounds=(lo, hi), method="bvls")
        x = np.clip(sol.x, lo, hi)
        tol = 1e-9 * (hi - lo)
        active = np.where(x <= lo + tol, -1, np.where(x >= hi - tol, 1, 0))
        return x, active

    # ---------------------------------------------------------------- outputs
    def saturation(self, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Which rotor commands ω (4,) [rad/s] sit on the speed bounds (within 1e-9 of the upper
        one): (at the lower bound, at the upper bound), each (4,) bool."""
        return laws.rotor_on_bounds(np.ascontiguousarray(omega, dtype=float), self._w_lo, self._w_hi)

    def saturated(self, omega: np.ndarray) -> float:
        """1.0 where some rotor command ω (4,) [rad/s] sits on a speed bound (:meth:`saturation`)."""
        return laws.rotor_saturated(np.ascontiguousarray(omega, dtype=float), self._w_lo, self._w_hi)

    def _result(self, omega, target, w_prev, *, status, path, iterations, t0) -> AllocationResult:
        wrench = self.predicted_wrench(omega=omega, omega_prev=w_prev)
        residual = target - wrench
        low, high = self.saturation(omega)
        info = {
            "status": status,
            "path": path,
            "iterations": iterations,
            "cost": self._cost(residual),
            "residual_norm": float(np.linalg.norm(residual)),
            "saturated_low": low,
            "saturated_high": high,
            "solve_time_s": time.perf_counter() - t0,
        }
        info["n_saturated"] = int(np.sum(info["saturated_low"]) + np.sum(info["saturated_high"]))
        return AllocationResult(omega=omega, thrusts=self._ct * omega**2, wrench=wrench, residual=residual, info=info)

    def _nonfinite(self, target: np.ndarray, w_prev: np.ndarray, t0: float) -> AllocationResult:
        msg = (
            f"rotor allocation got a non-finite input: wrench [T, τ] = {target}, "
            f"previous rotor speed = {w_prev}; check the INDI inputs (filtered sensors, "
            "NMPC output) upstream"
        )
        if self.config.nonfinite_policy == "raise":
            raise NonFiniteAllocationInput(msg)
        logger.warning("%s; holding the previous command", msg)
        hold = self._omega_prev if np.all(np.isfinite(self._omega_prev)) else np.full(4, self.params.hover_rotor_speed)
        omega = np.clip(hold, self._w_lo, self._w_hi)
        self._omega_prev = omega
        safe_target = np.where(np.isfinite(target), target, 0.0)
        return self._result(omega, safe_target, omega, status="nonfinite_input", path="hold", iterations=0, t0=t0)
