"""Tilt-prioritised INDI attitude control, thesis (53), (55) / (4.16), (4.18)-(4.22), §4.4.1.

Attitude error frame. The thesis writes ``q_e = q_c ⊗ q_f⁻¹`` and uses its vector part as a
body-frame angular acceleration, as in Brescianini & D'Andrea (thesis ref. [14]), whose
quaternions map inertial to body coordinates. With this project's body -> inertial
quaternions ([w, x, y, z], MuJoCo) the same body-frame error is ``q_e = q_f⁻¹ ⊗ q_c``, and
``R(q_c) = R(q_f) R(q_e)``. It splits as ``q_e = q_red ⊗ q_yaw`` (4.19)-(4.20): first the
shortest tilt that aligns the current thrust axis with the commanded one (axis in the body
x-y plane), then a yaw about the new body z.

Law (55)/(4.22), with ``α_y`` the shortest yaw angle (this folds ``sign(q_e0)`` in) and
``n_y = [0, 0, 1]``:

    Ω̇_c = 2 k_r q̂_red + 2 k_y sin(ρ α_y / 2) n_y + K_Ω Ω_e + Ω̇_d,     Ω_e = Ω_ref - Ω_f.

§4.4.1 additions: the three tilt terms ``a_tilt`` (``τ_tilt = I_v a_tilt``, (58)) are
scaled by ``|τ_ext| / |τ_tilt|`` whenever ``|τ_tilt| ≥ |τ_ext|`` (optionally never below a
torque floor), and they are switched off when the reduced error exceeds 90 deg (the caller
then takes the thrust from T_NMPC).

The laws are :mod:`controllers.indi.laws` (their one source, what the flights' compiled tick
runs); these functions check their inputs and wrap the results.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.indi import laws
from controllers.indi.estimation import _vector
from testbed.core import TestbedError


@dataclass(frozen=True)
class TiltPrioritizedGains:
    """Gains of (55) (Table IV / 4.2) and the §4.4.1 safeguards."""

    k_r: float = 3.0  # 1/s², reduced (tilt) attitude gain
    k_y: float = 2.2  # 1/s², yaw gain
    rho: float = 1.0  # -, yaw relaxation ρ ∈ (0, 1]
    k_omega: tuple[float, float, float] = (0.3, 0.3, 0.3)  # 1/s, diag K_Ω on Ω_e
    normalise_to_disturbance: bool = True  # §4.4.1: cap |τ_tilt| at |τ_ext|
    tilt_torque_floor: float = 0.0  # N m, the cap is max(|τ_ext|, floor); 0 = thesis
    flip_trigger_angle: float = np.pi / 2  # rad, tilt law off above this reduced error

    def __post_init__(self) -> None:
        if not (self.k_r >= 0 and self.k_y >= 0 and all(k >= 0 for k in self.k_omega)):
            raise TestbedError("TiltPrioritizedGains: k_r, k_y and K_Ω must be >= 0")
        if not 0 < self.rho <= 1:
            raise TestbedError(f"TiltPrioritizedGains.rho must be in (0, 1], got {self.rho!r}")
        if self.tilt_torque_floor < 0 or not 0 < self.flip_trigger_angle <= np.pi:
            raise TestbedError("TiltPrioritizedGains: tilt_torque_floor >= 0 N m and flip_trigger_angle in (0, π] rad")


@dataclass(frozen=True)
class AttitudeErrorParts:
    """(4.19)-(4.21): ``reduced`` q_red and ``yaw`` q_yaw (4,) [w, x, y, z] with
    ``q_e = q_red ⊗ q_yaw``; ``tilt_angle`` ∈ [0, π] and ``yaw_angle`` ∈ [-π, π] [rad]."""

    reduced: np.ndarray
    yaw: np.ndarray
    tilt_angle: float
    yaw_angle: float


@dataclass(frozen=True)
class TiltPrioritizedResult:
    """Output of :func:`tilt_prioritized_acceleration`.

    ``rate_dot_cmd`` Ω̇_c (3,) [rad/s²]; ``tilt_accel`` the (scaled) tilt terms (3,)
    [rad/s²]; ``tilt_torque`` ``I_v tilt_accel`` (3,) [N m]; ``gain_scale`` ∈ [0, 1];
    ``triggered``: the 90-degree trigger switched the tilt law off; ``errors``: the parts."""

    rate_dot_cmd: np.ndarray
    tilt_accel: np.ndarray
    tilt_torque: np.ndarray
    gain_scale: float
    triggered: bool
    errors: AttitudeErrorParts


def _checked(q: np.ndarray) -> np.ndarray:
    """``q`` (4,) as float64, refused where it has no direction (the laws normalise it)."""
    q = _vector(q, 4)
    if not np.isfinite(laws.unit_quaternion(q)[0]):
        raise TestbedError(f"attitude control got an invalid quaternion {q}")
    return q


def _diagonal(inertia: np.ndarray) -> np.ndarray:
    """The principal moments (3,) [kg m²] of a diagonal inertia (3, 3): what the laws take."""
    inertia = np.asarray(inertia, dtype=float)
    diagonal = np.ascontiguousarray(np.diag(inertia))
    if np.any(inertia != np.diag(diagonal)):
        raise TestbedError(f"the INDI laws take the inertia in principal axes (diagonal), got {inertia.tolist()}")
    return diagonal


def attitude_error(*, q_cmd: np.ndarray, q_meas: np.ndarray) -> np.ndarray:
    """Body-frame error ``q_e = q_f⁻¹ ⊗ q_c`` (4,), so that ``R(q_c) = R(q_f) R(q_e)``."""
    return laws.attitude_error(_checked(q_cmd), _checked(q_meas))


def decompose_attitude_error(q_e: np.ndarray) -> AttitudeErrorParts:
    """(4.19)-(4.21) of a unit error quaternion (either sign). At a 180-degree tilt
    (``q0 = q3 = 0``) the tilt axis is the error's own (x, y) axis and the yaw is zero."""
    reduced, yaw, tilt_angle, yaw_angle = laws.decompose_attitude_error(_checked(q_e))
    return AttitudeErrorParts(reduced=reduced, yaw=yaw, tilt_angle=float(tilt_angle), yaw_angle=float(yaw_angle))


def shortest_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Unit quaternion of the smallest rotation taking unit vector ``a`` to ``b`` (both (3,))."""
    return laws.shortest_rotation(_vector(a, 3), _vector(b, 3))


def commanded_attitude(*, thrust_direction: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """q_c of (52): body z along ``thrust_direction`` (3,) inertial, reached from the
    attitude ``heading`` (4,) (e.g. the NMPC's) by the smallest tilt, so q_c keeps its yaw."""
    return laws.commanded_attitude(_vector(thrust_direction, 3), _checked(heading))


def desired_rate_acceleration(*, inertia: np.ndarray, torque_nmpc: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """(51) ``Ω̇_d = I_v⁻¹ (τ_NMPC - Ω_f × I_v Ω_f)``, (3,) [rad/s²]."""
    return laws.desired_rate_acceleration(_diagonal(inertia), _vector(torque_nmpc, 3), _vector(rate, 3))


def tilt_prioritized_acceleration(
    *,
    gains: TiltPrioritizedGains,
    inertia: np.ndarray,
    q_cmd: np.ndarray,
    q_meas: np.ndarray,
    rate_error: np.ndarray,
    rate_dot_ff: np.ndarray,
    torque_ext: np.ndarray,
) -> TiltPrioritizedResult:
    """(55) with the §4.4.1 gain normalisation and 90-degree trigger.

    ``q_cmd`` q_c, ``q_meas`` q_f (4,); ``rate_error`` Ω_e = Ω_ref - Ω_f (3,) [rad/s];
    ``rate_dot_ff`` Ω̇_d (3,) [rad/s²] from (51); ``torque_ext`` τ_ext (3,) [N m] from (48)."""
    errors = decompose_attitude_error(attitude_error(q_cmd=q_cmd, q_meas=q_meas))
    rate_dot_cmd, tilt_accel, tilt_torque, scale, triggered = laws.tilt_prioritized_acceleration(
        gains.k_r, gains.k_y, gains.rho, np.asarray(gains.k_omega, dtype=float), gains.normalise_to_disturbance,
        gains.tilt_torque_floor, gains.flip_trigger_angle, _diagonal(inertia), errors.reduced, errors.tilt_angle,
        errors.yaw_angle, _vector(rate_error, 3), _vector(rate_dot_ff, 3), _vector(torque_ext, 3),
    )  # fmt: skip
    return TiltPrioritizedResult(
        rate_dot_cmd=rate_dot_cmd,
        tilt_accel=tilt_accel,
        tilt_torque=tilt_torque,
        gain_scale=float(scale),
        triggered=bool(triggered),
        errors=errors,
    )


def torque_command(
    *, inertia: np.ndarray, rate_dot_cmd: np.ndarray, rate_dot: np.ndarray, rotor_torque: np.ndarray
) -> np.ndarray:
    """(53) ``τ_c = τ_f + I_v (Ω̇_c - Ω̇_f)``, (3,) [N m]; ``rotor_torque`` τ_f from (49)."""
    return laws.torque_command(
        _diagonal(inertia), _vector(rate_dot_cmd, 3), _vector(rate_dot, 3), _vector(rotor_torque, 3)
    )
