"""INDI disturbance estimation from filtered measurements, thesis (47)-(49) / (4.10)-(4.12).

Conventions (docs/MODEL.md): inertial z up, gravity ``g = [0, 0, -9.81]`` m/s², quaternions
``[w, x, y, z]`` body -> inertial, body rates and torques in the body frame. The specific
force is what an accelerometer at the centre of mass reads, ``f_B = R^T (v̇ - g)`` [m/s²]
(``+9.81 z`` at hover).

The finite differences of (49) (rotor speed) and of the gyro keep their previous sample in
small :class:`FiniteDifference` objects with ``reset()``. The laws themselves are
:mod:`controllers.indi.laws` (their one source, what the flights' compiled tick runs); this
module gives them the project's parameter objects and dataclasses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.indi import laws
from testbed.core import TestbedError
from testbed.core.quadrotor_params import GRAVITY, QuadrotorParams

GRAVITY_VECTOR = np.array([0.0, 0.0, -GRAVITY])  # m/s^2, inertial


def _vector(value, size: int) -> np.ndarray:
    """``value`` as a contiguous float64 array (size,), what the laws take."""
    return np.ascontiguousarray(value, dtype=float).reshape(size)


def _rotation(quat) -> np.ndarray:
    """R(q) (3, 3) of a quaternion (4,) as given (the callers pass unit ones)."""
    return laws.rotation_matrix(_vector(quat, 4))


@dataclass(frozen=True)
class FilteredSignals:
    """Low-pass filtered measurements at one INDI sample (all through the same filter).

    ``specific_force``: accelerometer, body frame, (3,) [m/s²]. ``rate``: gyro Ω_f, (3,)
    [rad/s]. ``rate_dot``: Ω̇_f (3,) [rad/s²], or None to let the INDI stage differentiate
    ``rate``. ``rotor_speed``: ω_f, (4,) [rad/s]. ``quat``: q_f, (4,) [w, x, y, z].
    """

    specific_force: np.ndarray
    rate: np.ndarray
    rotor_speed: np.ndarray
    quat: np.ndarray
    rate_dot: np.ndarray | None = None

    def check_finite(self) -> None:
        """Raise :class:`TestbedError` naming every non-finite channel."""
        bad = [
            name
            for name in ("specific_force", "rate", "rotor_speed", "quat", "rate_dot")
            if getattr(self, name) is not None and not np.all(np.isfinite(getattr(self, name)))
        ]
        if bad:
            raise TestbedError(
                f"INDI got non-finite filtered signal(s) {bad}; check the sensor suite and its filter upstream"
            )


class FiniteDifference:
    """Backward difference ``(x_k - x_{k-1}) / Δt`` of a vector signal; zero on the first
    sample after :meth:`reset`."""

    def __init__(self, *, dt: float, size: int) -> None:
        if not dt > 0:
            raise TestbedError(f"FiniteDifference needs dt > 0 s, got {dt!r}")
        self.dt = float(dt)
        self.size = int(size)
        self._previous: np.ndarray | None = None

    def reset(self, value: np.ndarray | None = None) -> None:
        """Forget the history, or seed it with ``value`` (size,) so the next derivative is
        taken against it."""
        self._previous = None if value is None else np.array(value, dtype=float).reshape(self.size)

    @property
    def previous(self) -> np.ndarray | None:
        """The stored sample (size,) the next derivative is taken against (a copy), or None."""
        return None if self._previous is None else self._previous.copy()

    def update(self, value: np.ndarray) -> np.ndarray:
        """Store ``value`` (size,) and return its derivative estimate (size,) [unit/s]."""
        value = np.array(value, dtype=float).reshape(self.size)
        derivative = (
            np.zeros(self.size) if self._previous is None else laws.backward_difference(value, self._previous, self.dt)
        )
        self._previous = value
        return derivative


@dataclass(frozen=True)
class RotorWrench:
    """(49): collective thrust ``thrust`` [N] and body torque ``torque`` (3,) [N m] of the
    filtered rotor speeds, including the G2 rotor-acceleration term."""

    thrust: float
    torque: np.ndarray


class RotorWrenchEstimator:
    """(49) ``[T_f; τ_f] = G1 c_t ω_f∘² + G2 Δt⁻¹ (ω_{f,k} - ω_{f,k-1})``."""

    def __init__(self, params: QuadrotorParams, *, dt: float, rotor_acceleration_term: bool = True) -> None:
        if np.any(params.G2[:3]):
            raise TestbedError("RotorWrenchEstimator: G2 must act on the yaw row only (rows 0-2 zero), as (39) has it")
        self.params = params
        self.rotor_acceleration_term = rotor_acceleration_term
        self._diff = FiniteDifference(dt=dt, size=4)

    def reset(self, rotor_speed: np.ndarray | None = None) -> None:
        self._diff.reset(rotor_speed)

    @property
    def previous_speed(self) -> np.ndarray | None:
        """The previous filtered rotor speed ω_{f,k-1} (4,) [rad/s] (a copy), or None."""
        return self._diff.previous

    def update(self, rotor_speed: np.ndarray) -> RotorWrench:
        """``rotor_speed``: filtered ω_f (4,) [rad/s]."""
        omega = np.asarray(rotor_speed, dtype=float).reshape(4)
        omega_dot = self._diff.update(omega)
        p = self.params
        wrench = laws.rotor_wrench(p.G1, p.G2[3], p.thrust_coeff, omega, omega_dot, self.rotor_acceleration_term)
        return RotorWrench(thrust=float(wrench[0]), torque=wrench[1:4].copy())


@dataclass(frozen=True)
class DisturbanceEstimate:
    """INDI estimates: ``force`` T_ext (47), (3,) [N], inertial; ``torque`` τ_ext (48), (3,)
    [N m], body frame; and the rotor wrench (49) they were computed with."""

    force: np.ndarray
    torque: np.ndarray
    rotor: RotorWrench


def specific_force_to_acceleration(*, specific_force: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """``v̇ = R f_B + g``, (3,) [m/s²] inertial."""
    return laws.specific_force_to_acceleration(_rotation(quat), _vector(specific_force, 3))


def force_disturbance(
    *, params: QuadrotorParams, specific_force: np.ndarray, quat: np.ndarray, rotor_thrust: float
) -> np.ndarray:
    """(47) ``T_ext = m (v̇_f - g) - T_f z_B(q_f)``, (3,) [N] inertial.

    ``m (v̇_f - g) = m R(q_f) f_B``, so the specific force enters directly."""
    return laws.force_disturbance(params.mass, _rotation(quat), _vector(specific_force, 3), float(rotor_thrust))


def torque_disturbance(
    *, params: QuadrotorParams, rate: np.ndarray, rate_dot: np.ndarray, rotor_torque: np.ndarray
) -> np.ndarray:
    """(48) ``τ_ext = I_v Ω̇_f - τ_f + Ω_f × I_v Ω_f``, (3,) [N m] body frame."""
    return laws.torque_disturbance(
        _vector(params.inertia, 3), _vector(rate, 3), _vector(rate_dot, 3), _vector(rotor_torque, 3)
    )


def estimate_disturbance(
    *, params: QuadrotorParams, signals: FilteredSignals, rate_dot: np.ndarray, rotor: RotorWrench
) -> DisturbanceEstimate:
    """(47) and (48) at one sample; ``rate_dot`` (3,) [rad/s²] is Ω̇_f."""
    force = force_disturbance(
        params=params, specific_force=signals.specific_force, quat=signals.quat, rotor_thrust=rotor.thrust
    )
    torque = torque_disturbance(params=params, rate=signals.rate, rate_dot=rate_dot, rotor_torque=rotor.torque)
    return DisturbanceEstimate(force=force, torque=torque, rotor=rotor)
