"""The :class:`Reference` type (a trajectory sampled on a uniform grid) and its feasibility check.

A reference is built once from flat outputs (:mod:`testbed.harness.references.flatness`) and then only
read: :meth:`Reference.sample` gives one interpolated point, :meth:`Reference.horizon` the
NMPC's stacked reference states and inputs. Times before the start are clamped to the first
sample and times after the end hold the last one.

State layout for the NMPC (thesis §VI-B, (40)): ``x = [ζ (3), v (3), q (4, [w, x, y, z]), Ω_B (3)]``,
13 entries; input ``u`` = the four rotor thrusts [N].

:class:`Reference` satisfies :class:`testbed.core.protocols.HorizonReference`; its points are the
one :class:`testbed.core.ReferencePoint` (re-exported here, where it used to be defined).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from testbed.core import ReferencePoint, TestbedError
from testbed.core.lazy import LazyModule
from testbed.core.quadrotor_params import QuadrotorParams
from testbed.harness.references.flatness import FlatState, flat_to_state

log = logging.getLogger(__name__)

__all__ = [
    "FeasibilityReport",
    "InfeasibleReferenceError",
    "Reference",
    "ReferencePoint",
    "check_feasible",
    "feasibility_report",
]

STATE_SIZE = 13
INPUT_SIZE = 4
_VECTOR_FIELDS = {
    "position": 3,
    "velocity": 3,
    "acceleration": 3,
    "jerk": 3,
    "snap": 3,
    "quaternion": 4,
    "body_rate": 3,
    "body_acc": 3,
    "thrust": 4,
}
_SCALAR_FIELDS = ("yaw", "yaw_rate", "yaw_acc")


# imported at the first interpolation: its compilation imports numba, which a process that only
# names scenarios (the wing's) never needs
_interpolation = LazyModule("testbed.harness.references.interpolation")


class InfeasibleReferenceError(TestbedError):
    """A reference asks for rotor thrusts or body rates outside the vehicle's limits."""


@dataclass(frozen=True, eq=False)
class Reference:
    """A full quadrotor reference on a uniform time grid; N samples, read-only arrays.

    t: (N,) [s], uniform spacing ``dt``. position, velocity, acceleration, jerk, snap: (N, 3)
    inertial. yaw, yaw_rate, yaw_acc: (N,) (yaw continuous, not wrapped). quaternion: (N, 4)
    [w, x, y, z], sign-continuous. body_rate, body_acc: (N, 3) body frame. thrust: (N, 4)
    rotor thrusts [N]. ``metadata``: free-form description (source, gates, parameters).
    """

    name: str
    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    snap: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray
    yaw_acc: np.ndarray
    quaternion: np.ndarray
    body_rate: np.ndarray
    body_acc: np.ndarray
    thrust: np.ndarray
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = np.array(self.t, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise TestbedError(f"Reference {self.name!r}: t must be 1-D with >= 2 samples, got shape {t.shape}")
        steps = np.diff(t)
        dt = (t[-1] - t[0]) / (t.size - 1)
        if not dt > 0 or np.max(np.abs(steps - dt)) > 1e-6 * max(dt, 1e-12) + 1e-9:
            raise TestbedError(
                f"Reference {self.name!r}: t must be increasing on a uniform grid "
                f"(steps between {steps.min():.6g} and {steps.max():.6g} s)"
            )
        t.setflags(write=False)
        object.__setattr__(self, "t", t)
        n = t.size
        shapes = {
            **{name: (n, width) for name, width in _VECTOR_FIELDS.items()},
            **{name: (n,) for name in _SCALAR_FIELDS},
        }
        for name, shape in shapes.items():
            arr = np.array(getattr(self, name), dtype=float)
            if arr.shape != shape:
                raise TestbedError(f"Reference {self.name!r}: {name} has shape {arr.shape}, expected {shape}")
            if not np.all(np.isfinite(arr)):
                raise TestbedError(f"Reference {self.name!r}: {name} has non-finite values")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "metadata", dict(self.metadata))
        # what horizon() interpolates, side by side: [ζ, v, q, Ω, u] (N, 17), one gather per call
        block = np.hstack([self.position, self.velocity, self.quaternion, self.body_rate, self.thrust])
        block.setflags(write=False)
        object.__setattr__(self, "_horizon_block", block)
        object.__setattr__(self, "_t_first", float(t[0]))
        object.__setattr__(self, "_spacing", self.dt)
        # numba compiles the interpolation law, or loads it from its cache (~0.05 s a process), here
        # rather than in the loop's first NMPC solve
        self.horizon(self._t_first, self._spacing, 1)

    # --- construction -----------------------------------------------------------------------
    @classmethod
    def from_flat_outputs(
        cls,
        *,
        name: str,
        t: np.ndarray,
        position: np.ndarray,
        velocity: np.ndarray,
        acceleration: np.ndarray,
        jerk: np.ndarray,
        snap: np.ndarray,
        yaw: np.ndarray,
        yaw_rate: np.ndarray,
        yaw_acc: np.ndarray,
        params: QuadrotorParams,
        metadata: Mapping[str, Any] | None = None,
        attitude: FlatState | None = None,
    ) -> Reference:
        """Build the reference from flat outputs on the grid ``t`` (N,) via flatness.

        position..snap: (N, 3); yaw, yaw_rate, yaw_acc: (N,). See :func:`flat_to_state`.
        ``attitude``: the attitude, rates and thrusts from another construction of the same
        outputs (e.g. :func:`~testbed.harness.references.euler_attitude.euler_to_state`) instead.
        """
        t = np.asarray(t, dtype=float)
        fs = attitude or flat_to_state(
            acceleration=acceleration,
            jerk=jerk,
            snap=snap,
            yaw=yaw,
            yaw_rate=yaw_rate,
            yaw_acc=yaw_acc,
            params=params,
            times=t,
        )
        return cls(
            name=name,
            t=t,
            position=position,
            velocity=velocity,
            acceleration=acceleration,
            jerk=jerk,
            snap=snap,
            yaw=yaw,
            yaw_rate=yaw_rate,
            yaw_acc=yaw_acc,
            quaternion=fs.quaternion,
            body_rate=fs.body_rate,
            body_acc=fs.body_acc,
            thrust=fs.thrust,
            metadata=dict(metadata or {}),
        )

    # --- grid -----------------------------------------------------------------------------
    @property
    def dt(self) -> float:
        """Grid spacing [s]."""
        return float((self.t[-1] - self.t[0]) / (self.t.size - 1))

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` [s]."""
        return float(self.t[-1] - self.t[0])

    @property
    def t_start(self) -> float:
        return float(self.t[0])

    @property
    def t_end(self) -> float:
        return float(self.t[-1])

    def __len__(self) -> int:
        return int(self.t.size)

    def _weights(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lower indices (M,) and interpolation fractions (M,) for ``times`` (clamped)."""
        times = np.ascontiguousarray(times, dtype=float)
        if times.ndim != 1:
            raise TestbedError(f"Reference {self.name!r}: times must be 1-D (M,), got shape {times.shape}")
        if not np.isfinite(times).all():
            raise TestbedError(f"Reference {self.name!r}: times must be finite, got {times[~np.isfinite(times)][:3]}")
        return _interpolation.grid_weights(times, self._t_first, self._spacing, self.t.size)

    def _interp(self, arr: np.ndarray, i0: np.ndarray, f: np.ndarray) -> np.ndarray:
        if arr.ndim == 1:
            return _interpolation.interpolate_rows(arr.reshape(-1, 1), i0, f)[:, 0]
        return _interpolation.interpolate_rows(arr, i0, f)

    def _quat(self, i0: np.ndarray, f: np.ndarray) -> np.ndarray:
        q = self._interp(self.quaternion, i0, f)
        _interpolation.normalise_rows(q, 0, 4)
        return q

    # --- queries ----------------------------------------------------------------------------
    def sample(self, t: float) -> ReferencePoint:
        """The reference at time ``t`` [s], linearly interpolated (quaternion: normalised).

        Before the first sample the first is returned, after the last the last is held.
        """
        i0, f = self._weights(np.array([t], dtype=float))
        vec = {name: self._interp(getattr(self, name), i0, f)[0] for name in _VECTOR_FIELDS if name != "quaternion"}
        sca = {name: float(self._interp(getattr(self, name), i0, f)[0]) for name in _SCALAR_FIELDS}
        return ReferencePoint(t=float(t), quaternion=self._quat(i0, f)[0], **vec, **sca)

    def positions_and_quaternions(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`sample`'s position (M, 3) and quaternion (M, 4) at ``times`` (M,) [s] in one
        vectorised pass: the same arithmetic element by element, so the same numbers."""
        i0, f = self._weights(np.atleast_1d(times))
        return self._interp(self.position, i0, f), self._quat(i0, f)

    def states(self, times: np.ndarray) -> np.ndarray:
        """Reference states ``[ζ, v, q, Ω]`` at ``times`` (M,) [s]: shape (M, 13)."""
        i0, f = self._weights(np.atleast_1d(times))
        return np.concatenate(
            [
                self._interp(self.position, i0, f),
                self._interp(self.velocity, i0, f),
                self._quat(i0, f),
                self._interp(self.body_rate, i0, f),
            ],
            axis=1,
        )

    def inputs(self, times: np.ndarray) -> np.ndarray:
        """Reference rotor thrusts at ``times`` (M,) [s]: shape (M, 4) [N]."""
        i0, f = self._weights(np.atleast_1d(times))
        return self._interp(self.thrust, i0, f)

    def horizon(self, t0: float, dt: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """NMPC reference over ``n`` stages of ``dt`` [s] from ``t0`` [s].

        Returns ``(x_ref, u_ref)``: x_ref (n + 1, 13) at ``t0 + i dt``, i = 0..n, and
        u_ref (n, 4) at ``t0 + i dt``, i = 0..n-1. Clamped/held outside the grid.
        """
        if n < 1 or not 0 < dt < math.inf:
            raise TestbedError(f"Reference.horizon needs n >= 1 and a finite dt > 0, got n={n}, dt={dt}")
        if not math.isfinite(t0):
            raise TestbedError(f"Reference.horizon needs a finite start time t0 [s], got {t0}")
        return _interpolation.horizon(self._horizon_block, self._t_first, self._spacing, float(t0), float(dt), int(n))


# --- feasibility ------------------------------------------------------------------------------
@dataclass(frozen=True)
class FeasibilityReport:
    """Peak demands of a reference against the vehicle's limits.

    ok: no violation. first_violation: message of the earliest violation ('' if ok).
    n_violating_samples: number of grid samples with any violation. max_thrust / min_thrust
    [N] with their times [s]; max_body_rate: max |Ω_i| over all axes [rad/s] with its time;
    max_collective_acc: max |a + g e3| [m/s²].
    """

    name: str
    ok: bool
    first_violation: str
    n_violating_samples: int
    max_thrust: float
    t_max_thrust: float
    min_thrust: float
    t_min_thrust: float
    max_body_rate: float
    t_max_body_rate: float
    max_speed: float

    def summary(self) -> str:
        return (
            f"{self.name}: {'feasible' if self.ok else 'INFEASIBLE'}; thrust "
            f"{self.min_thrust:.2f}..{self.max_thrust:.2f} N, max |Ω_i| "
            f"{self.max_body_rate:.2f} rad/s, max speed {self.max_speed:.2f} m/s"
            + ("" if self.ok else f"; first violation: {self.first_violation}")
        )


_AXES = "xyz"


def feasibility_report(reference: Reference, params: QuadrotorParams) -> FeasibilityReport:
    """Check every sample against thrust_min <= u_i <= thrust_max and |Ω_i| <= body_rate_max."""
    u, w, t = reference.thrust, reference.body_rate, reference.t
    over = u > params.thrust_max
    under = u < params.thrust_min
    fast = np.abs(w) > params.body_rate_max
    bad_rows = over.any(axis=1) | under.any(axis=1) | fast.any(axis=1)
    message = ""
    if bad_rows.any():
        i = int(np.flatnonzero(bad_rows)[0])
        at = f"at t = {t[i]:.3f} s"
        if over[i].any():
            r = int(np.argmax(u[i] - params.thrust_max))
            message = f"rotor {r + 1} thrust {u[i, r]:.2f} N > {params.thrust_max:g} N {at}"
        elif under[i].any():
            r = int(np.argmin(u[i] - params.thrust_min))
            message = f"rotor {r + 1} thrust {u[i, r]:.2f} N < {params.thrust_min:g} N {at}"
        else:
            k = int(np.argmax(np.abs(w[i])))
            message = f"body rate |Ω_{_AXES[k]}| {abs(w[i, k]):.2f} rad/s > {params.body_rate_max:g} rad/s {at}"
    aw = np.abs(w).max(axis=1)
    imax, imin = int(np.argmax(u.max(axis=1))), int(np.argmin(u.min(axis=1)))
    iw = int(np.argmax(aw))
    return FeasibilityReport(
        name=reference.name,
        ok=not bad_rows.any(),
        first_violation=message,
        n_violating_samples=int(bad_rows.sum()),
        max_thrust=float(u[imax].max()),
        t_max_thrust=float(t[imax]),
        min_thrust=float(u[imin].min()),
        t_min_thrust=float(t[imin]),
        max_body_rate=float(aw[iw]),
        t_max_body_rate=float(t[iw]),
        max_speed=float(np.linalg.norm(reference.velocity, axis=1).max()),
    )


def check_feasible(reference: Reference, params: QuadrotorParams) -> FeasibilityReport:
    """Refuse a reference that the vehicle cannot fly; run before every flight.

    Raises :class:`InfeasibleReferenceError` naming the first violating time, the limit and
    the value (e.g. "rotor 3 thrust 9.12 N > 8.5 N at t = 3.214 s"); otherwise returns the
    :class:`FeasibilityReport` with the peak demands.
    """
    report = feasibility_report(reference, params)
    if not report.ok:
        raise InfeasibleReferenceError(
            f"reference {reference.name!r} is infeasible: {report.first_violation} "
            f"({report.n_violating_samples} violating samples of {len(reference)}; max thrust "
            f"{report.max_thrust:.2f} N, min thrust {report.min_thrust:.2f} N, max |Ω_i| "
            f"{report.max_body_rate:.2f} rad/s). Fly a slower reference or change the limits."
        )
    log.debug("%s", report.summary())
    return report
