"""Rotor-speed control allocation, thesis (56) / (4.23).

Problem (the thesis writes ``G1 ω`` but means the thrusts ``u = c_t ω∘²`` of (39)):

    ω_c = argmin_ω  Σ_j w_j r_j(ω)²,
    r(ω) = [T_c; τ_c] - G1 c_t ω∘² - G2 Δt⁻¹ (ω - ω_prev),     ω_min ≤ ω ≤ ω_max,

with ``w = (5, 5, 5, 1)`` on ``(T [N], τ_x, τ_y, τ_z [N m])`` (Table IV), so that under
saturation the yaw torque is given up before thrust and tilt. ``ω_prev`` is the previous
command and ``Δt`` the INDI period: ``G2 Δt⁻¹ (ω - ω_prev)`` is the rotor-acceleration
(yaw) torque.

Solver: the problem is posed in thrust space, where the G1 part is linear and the rotor
bounds are the box ``[u_min, u_max]`` of SPEC §2, and only the G2 term (yaw row) is
nonlinear through ``ω = sqrt(u / c_t)``.

1. *Feasible wrench* (the usual case): Newton on ``r(u) = 0`` with 4x4 solves; if the root
   lies inside the box it is the exact answer (zero residual). Without G2 this is one solve.
2. *Saturation*: Gauss-Newton, each step a bounded linear least-squares problem solved by
   ``scipy.optimize.lsq_linear(method="bvls")`` on the G2 term linearised at the current
   iterate, with a backtracking line search on the true cost (convex combinations of
   box points stay in the box).

The returned speeds are clipped to ``[ω_min, ω_max]`` as a last guard against rounding, so
they never leave the bounds. Non-finite inputs raise :class:`NonFiniteAllocationInput` by
default; with ``nonfinite_policy="hold"`` the previous command (clipped; hover speed if
that is unusable) is returned instead, flagged ``info["status"] == "nonfinite_input"``.

Measured cost on this project's 2-core box (bench in tests/test_allocation.py docstring):
about 25-40 µs per call on the exact path and 0.3-1.2 ms per call under saturation.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy.optimize import lsq_linear

from testbed.core import TestbedError
from testbed.plants.quadrotor_params import QuadrotorParams

logger = logging.getLogger(__name__)


class NonFiniteAllocationInput(TestbedError):
    """The wrench command or the previous rotor speed contains NaN or inf."""


@dataclass(frozen=True)
class AllocationConfig:
    """Weights and numerics of (56)."""

    weights: tuple[float, float, float, float] = (5.0, 5.0, 5.0, 1.0)  # on squared residuals of
    #   (T [N], τ_x, τ_y, τ_z [N m]); W of (56), Table IV
    dt: float = 0.004                   # s, INDI period Δt of the G2 finite difference (250 Hz)
    rotor_acceleration_term: bool = True  # include G2 Δt⁻¹ (ω - ω_prev)
    max_iterations: int = 20            # Newton / Gauss-Newton iterations (each)
    speed_tolerance: float = 1e-3       # rad/s, stop when the step in ω is below this
    linearisation_floor: float = 0.05   # fraction of ω_max: ω below it is linearised at it
    nonfinite_policy: Literal["raise", "hold"] = "raise"

    def __post_init__(self) -> None:
        if len(self.weights) != 4 or not all(w > 0 for w in self.weights):
            raise TestbedError("AllocationConfig.weights must be four positive numbers "
                               "(T, τ_x, τ_y, τ_z)")
        if not self.dt > 0:
            raise TestbedError(f"AllocationConfig.dt must be > 0 s, got {self.dt!r}")
        if self.max_iterations < 1:
            raise TestbedError("AllocationConfig.max_iterations must be >= 1")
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
        self._u_lo = np.full(4, params.thrust_min)
        self._u_hi = np.full(4, params.thrust_max)
        self._w_lo = params.rotor_speed_min
        self._w_hi = params.rotor_speed_max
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
    def _omega_of(self, u: np.ndarray) -> np.ndarray:
        return np.sqrt(np.maximum(u, 0.0) / self.params.thrust_coeff)

    def predicted_wrench(self, *, omega: np.ndarray, omega_prev: np.ndarray) -> np.ndarray:
        """``G1 c_t ω∘² + G2 Δt⁻¹ (ω - ω_prev)``, shape (4,) [N, N m]."""
        omega = np.asarray(omega, dtype=float)
        return self._G1 @ (self.params.thrust_coeff * omega ** 2) + self._K @ (omega - omega_prev)

    def _jacobian(self, u: np.ndarray) -> np.ndarray:
        """d(wrench)/du at u, (4, 4); dω/du is evaluated no lower than the floor speed."""
        w_floor = self.config.linearisation_floor * self._w_hi
        omega = np.maximum(self._omega_of(u), w_floor)
        return self._G1 + self._K / (2.0 * self.params.thrust_coeff * omega)

    def _cost(self, r: np.ndarray) -> float:
        return float(np.sum((self._sqrt_w * r) ** 2))

    # ---------------------------------------------------------------- solve
    def allocate(self, *, thrust: float, torque: np.ndarray,
                 omega_prev: np.ndarray | None = None) -> AllocationResult:
        """Rotor speeds for the collective thrust ``thrust`` [N] and body torque ``torque`` (3,)
        [N m]. ``omega_prev`` (4,) [rad/s] overrides the remembered previous command."""
        t0 = time.perf_counter()
        target = np.concatenate([[thrust], np.asarray(torque, dtype=float).reshape(3)]).astype(float)
        w_prev = self._omega_prev if omega_prev is None else np.asarray(omega_prev, dtype=float)
        if not (np.all(np.isfinite(target)) and np.all(np.isfinite(w_prev))):
            return self._nonfinite(target, w_prev, t0)
        w_prev = w_prev.reshape(4)

        u, path, iterations = self._solve_exact(target, w_prev)
        if u is None:
            u, iterations_b = self._solve_bounded(target, w_prev)
            path, iterations = "bounded", iterations + iterations_b

        omega = np.clip(self._omega_of(np.clip(u, self._u_lo, self._u_hi)), self._w_lo, self._w_hi)
        self._omega_prev = omega
        return self._result(omega, target, w_prev, status="ok", path=path,
                            iterations=iterations, t0=t0)

    def _residual(self, u: np.ndarray, target: np.ndarray, w_prev: np.ndarray) -> np.ndarray:
        return target - self._G1 @ u - self._K @ (self._omega_of(u) - w_prev)

    def _solve_exact(self, target: np.ndarray, w_prev: np.ndarray):
        """Newton on r(u) = 0 from the G2-free solution; returns (u, "exact", iterations) if
        it converges to a root inside the box, else (None, "", iterations)."""
        u = np.linalg.solve(self._G1, target)
        if not np.any(self._K):
            return (u, "exact", 1) if self._inside(u) else (None, "", 1)
        margin = 0.1 * (self.params.thrust_max - self.params.thrust_min)
        for it in range(1, self.config.max_iterations + 1):
            if it > 2 and not self._inside(u, margin=margin):
                return None, "", it  # Newton converges fast from inside: the root is outside
            u_pos = np.maximum(u, 0.0)
            step = np.linalg.solve(self._jacobian(u_pos), self._residual(u_pos, target, w_prev))
            u = u_pos + step
            if np.max(np.abs(step)) < 1e-10 * self.params.thrust_max:
                return (u, "exact", it) if self._inside(u) else (None, "", it)
        return None, "", self.config.max_iterations

    def _inside(self, u: np.ndarray, *, margin: float = 0.0) -> bool:
        return bool(np.all(u >= self._u_lo - margin) and np.all(u <= self._u_hi + margin))

    def _solve_bounded(self, target: np.ndarray, w_prev: np.ndarray) -> tuple[np.ndarray, int]:
        """Gauss-Newton with bounded linear least-squares sub-problems and a backtracking
        line search on the true cost."""
        S = self._sqrt_w
        u = self.params.thrust_coeff * np.clip(w_prev, self._w_lo, self._w_hi) ** 2
        r = self._residual(u, target, w_prev)
        cost = self._cost(r)
        active = None
        it = 0
        for it in range(1, self.config.max_iterations + 1):
            J = self._jacobian(u)
            u_lin, active = self._box_lsq(S[:, None] * J, S * (r + J @ u), active)
            alpha, cost_new = 1.0, np.inf
            while alpha >= 1e-3:
                u_new = u + alpha * (u_lin - u)
                r_new = self._residual(u_new, target, w_prev)
                cost_new = self._cost(r_new)
                if cost_new <= cost:
                    break
                alpha *= 0.5
            if cost_new > cost:  # no descent along the GN direction: u is stationary
                break
            d_omega = np.max(np.abs(self._omega_of(u_new) - self._omega_of(u)))
            decrease = cost - cost_new
            u, r, cost = u_new, r_new, cost_new
            if (d_omega < self.config.speed_tolerance or decrease <= 1e-12 * (1.0 + cost)
                    or not np.any(self._K)):
                break
        return u, it

    def _box_lsq(self, A: np.ndarray, y: np.ndarray, active: np.ndarray | None):
        """min ||A x - y|| on the thrust box. ``active`` (4,) in {-1, 0, +1} (at lower bound,
        free, at upper bound) is a guess: if the reduced solution with that active set meets
        the KKT conditions it is the (convex) optimum; otherwise BVLS solves it."""
        lo, hi = self._u_lo, self._u_hi
        if active is None:
            x0 = np.linalg.lstsq(A, y, rcond=None)[0]
            active = np.where(x0 < lo, -1, np.where(x0 > hi, 1, 0))
        x = np.where(active < 0, lo, np.where(active > 0, hi, 0.0))
        free = active == 0
        if np.any(free):
            x[free] = np.linalg.lstsq(A[:, free], y - A[:, ~free] @ x[~free], rcond=None)[0]
        grad = A.T @ (A @ x - y)
        scale = 1e-9 * (1.0 + np.max(np.abs(A.T @ y)))
        kkt = (np.all(x[free] >= lo[free]) and np.all(x[free] <= hi[free])
               and np.all(grad[active < 0] >= -scale) and np.all(grad[active > 0] <= scale))
        if kkt:
            return x, active
        sol = lsq_linear(A, y, bounds=(lo, hi), method="bvls")
        x = np.clip(sol.x, lo, hi)
        tol = 1e-9 * (hi - lo)
        active = np.where(x <= lo + tol, -1, np.where(x >= hi - tol, 1, 0))
        return x, active

    # ---------------------------------------------------------------- outputs
    def _result(self, omega, target, w_prev, *, status, path, iterations, t0) -> AllocationResult:
        wrench = self.predicted_wrench(omega=omega, omega_prev=w_prev)
        residual = target - wrench
        tol = 1e-9 * self._w_hi
        info = {
            "status": status,
            "path": path,
            "iterations": iterations,
            "cost": self._cost(residual),
            "residual_norm": float(np.linalg.norm(residual)),
            "saturated_low": omega <= self._w_lo + tol,
            "saturated_high": omega >= self._w_hi - tol,
            "solve_time_s": time.perf_counter() - t0,
        }
        info["n_saturated"] = int(np.sum(info["saturated_low"]) + np.sum(info["saturated_high"]))
        return AllocationResult(omega=omega, thrusts=self.params.thrust_coeff * omega ** 2,
                                wrench=wrench, residual=residual, info=info)

    def _nonfinite(self, target: np.ndarray, w_prev: np.ndarray, t0: float) -> AllocationResult:
        msg = (f"rotor allocation got a non-finite input: wrench [T, τ] = {target}, "
               f"previous rotor speed = {w_prev}; check the INDI inputs (filtered sensors, "
               "NMPC output) upstream")
        if self.config.nonfinite_policy == "raise":
            raise NonFiniteAllocationInput(msg)
        logger.warning("%s; holding the previous command", msg)
        hold = self._omega_prev if np.all(np.isfinite(self._omega_prev)) else \
            np.full(4, self.params.hover_rotor_speed)
        omega = np.clip(hold, self._w_lo, self._w_hi)
        self._omega_prev = omega
        safe_target = np.where(np.isfinite(target), target, 0.0)
        return self._result(omega, safe_target, omega, status="nonfinite_input", path="hold",
                            iterations=0, t0=t0)
