"""The thesis' Euler-angle reference construction (4.40)-(4.46), carried from the horizontal
ellipse (for which the thesis writes it out) to any flat outputs, the vertical ellipse included
(docs/MODEL.md#ellipses, "the top of the vertical ellipses").

As printed, with the one-argument arctangent the text writes (``atan2(x / y)``, read as
``atan(x / y)``), heading ψ given:

* ``θ = atan(p_θ / q)``, ``p_θ = a_x cos ψ + a_y sin ψ``, ``q = a_z + g``  (4.40)
* ``φ = atan(p_φ / q)``, ``p_φ = cos θ (a_x sin ψ - a_y cos ψ)``  (4.41)
* ``θ̇ = (q ṗ_θ - p_θ q̇) / (p_θ² + q²)``, ``φ̇`` likewise  ((4.43)-(4.44); the thesis' horizontal
  ellipse has ``q̇ = ȧ_z = 0``, so the printed forms lack the ``q̇`` term, which is kept here)
* ``Ω_B`` from (4.45); ``Ω̇_B`` by finite differences of ``Ω_B`` on the time grid (the text:
  "the finite difference method is employed to approximate the angular accelerations");
* the rotor thrusts (4.46), the first row read as ``m |a + g e3|`` (docs/MODEL.md#departures).

Where ``q = a_z + g > 0`` (every horizontal ellipse; a vertical ellipse with ``a/n < g``) this is
the flatness attitude of :mod:`testbed.harness.references.flatness` (the same ZYX heading
convention) with the same body rates. Where ``q < 0`` (the top of a vertical ellipse with
``a/n > g``, where the thrust must point down) the one-argument arctangent keeps |θ|, |φ| < 90°:
the reference attitude stays upright with its z axis along ``-(a + g e3)``, while the rates are
those of the inverted flatness reference; the attitude jumps by 180° in pitch where ``q``
changes sign with ``p_θ ≠ 0``.
"""

from __future__ import annotations

import numpy as np

from testbed.core import TestbedError
from testbed.core.quadrotor_params import GRAVITY, QuadrotorParams
from testbed.harness.references.flatness import FlatState, make_sign_continuous, rotation_to_quaternion

_MIN_Q = 1e-9  # m/s²: |a_z + g| below this leaves (4.40) undefined


def _atan_ratio(p: np.ndarray, q: np.ndarray, p_dot: np.ndarray, q_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """atan(p / q) and its time derivative (q ṗ - p q̇) / (p² + q²)."""
    return np.arctan(p / q), (q * p_dot - p * q_dot) / (p * p + q * q)


def _zyx_rotation(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """R = R_z(ψ) R_y(θ) R_x(φ), (N, 3, 3) body -> inertial."""
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=1),
            np.stack([-sp, cp * sr, cp * cr], axis=1),
        ],
        axis=1,
    )


def euler_to_state(
    *,
    t: np.ndarray,
    acceleration: np.ndarray,
    jerk: np.ndarray,
    yaw: np.ndarray,
    yaw_rate: np.ndarray,
    params: QuadrotorParams,
) -> FlatState:
    """The reference attitude, rates, angular acceleration and thrusts of (4.40)-(4.46).

    t: (N,) [s], uniform or not (N >= 3, for the finite differences); acceleration, jerk: (N, 3)
    inertial [m/s², m/s³]; yaw ψ, yaw_rate ψ̇: (N,) [rad, rad/s]. Raises :class:`TestbedError`
    where ``a_z + g`` vanishes (the ratio in (4.40) is undefined there).
    """
    t = np.asarray(t, dtype=float)
    a, j = np.asarray(acceleration, dtype=float), np.asarray(jerk, dtype=float)
    psi, dpsi = np.asarray(yaw, dtype=float), np.asarray(yaw_rate, dtype=float)
    n = t.size
    if n < 3 or a.shape != (n, 3) or j.shape != (n, 3) or psi.shape != (n,) or dpsi.shape != (n,):
        raise TestbedError(
            f"euler_to_state: need t (N,) with N >= 3, acceleration and jerk (N, 3), yaw and yaw_rate (N,); "
            f"got t {t.shape}, acceleration {a.shape}, jerk {j.shape}, yaw {psi.shape}, yaw_rate {dpsi.shape}"
        )
    q, q_dot = a[:, 2] + GRAVITY, j[:, 2]
    if np.any(np.abs(q) < _MIN_Q):
        i = int(np.flatnonzero(np.abs(q) < _MIN_Q)[0])
        raise TestbedError(f"euler_to_state: a_z + g = 0 at t = {t[i]:.3f} s, where (4.40) is undefined")
    cpsi, spsi = np.cos(psi), np.sin(psi)
    p_theta = a[:, 0] * cpsi + a[:, 1] * spsi
    p_theta_dot = j[:, 0] * cpsi - a[:, 0] * spsi * dpsi + a[:, 1] * cpsi * dpsi + j[:, 1] * spsi
    theta, theta_dot = _atan_ratio(p_theta, q, p_theta_dot, q_dot)
    lateral = a[:, 0] * spsi - a[:, 1] * cpsi
    lateral_dot = j[:, 0] * spsi + a[:, 0] * cpsi * dpsi - j[:, 1] * cpsi + a[:, 1] * spsi * dpsi
    p_phi = np.cos(theta) * lateral
    p_phi_dot = -np.sin(theta) * theta_dot * lateral + np.cos(theta) * lateral_dot
    phi, phi_dot = _atan_ratio(p_phi, q, p_phi_dot, q_dot)
    # (4.45)
    omega = np.stack(
        [
            phi_dot - np.sin(theta) * dpsi,
            np.cos(phi) * theta_dot + np.sin(phi) * np.cos(theta) * dpsi,
            -np.sin(phi) * theta_dot + np.cos(phi) * np.cos(theta) * dpsi,
        ],
        axis=1,
    )
    alpha = np.gradient(omega, t, axis=0, edge_order=2)
    inertia = np.asarray(params.inertia, dtype=float)
    torque = alpha * inertia + np.cross(omega, omega * inertia)
    collective = np.linalg.norm(a + GRAVITY * np.array([0.0, 0.0, 1.0]), axis=1)
    wrench = np.concatenate([(params.mass * collective)[:, None], torque], axis=1)
    thrust = np.linalg.solve(params.G1, wrench.T).T  # (4.46)
    rot = _zyx_rotation(psi, theta, phi)
    return FlatState(
        quaternion=make_sign_continuous(rotation_to_quaternion(rot)),
        rotation=rot,
        body_rate=omega,
        body_acc=alpha,
        collective_acc=collective,
        thrust=thrust,
        torque=torque,
    )
