"""Attitude INDI pieces by hand where the mutation run found them untested: the shortest
rotation (non-unit inputs, the 90-180 degree range, the antiparallel case), the 180-degree tilt
of the error decomposition, the quaternion checks, the exact tilt law (55) with its rate
term, and what the inner loops hand on (rate error sign, the thrust they choose, their outputs).

The antiparallel axis is a choice (any perpendicular axis is a shortest rotation): the law
(controllers/indi/laws.py, what the flights' compiled tick runs) crosses with x, then y, and the
choice is pinned here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.indi import (
    AttitudeINDI,
    FilteredSignals,
    FiniteDifference,
    NmpcSetpoint,
    RotorWrenchEstimator,
    TiltPrioritizedGains,
    TiltPrioritizedINDI,
    attitude_error,
    decompose_attitude_error,
    thrust_vector_command,
    tilt_prioritized_acceleration,
)
from controllers.indi.attitude import shortest_rotation
from testbed.core import TestbedError
from testbed.core.quadrotor_params import QuadrotorParams
from testbed.core.rotations import quat_from_axis_angle, quat_multiply, quat_to_matrix

PARAMS = QuadrotorParams()
INERTIA = PARAMS.inertia_matrix
S2 = math.sqrt(0.5)


# --------------------------------------------------------------------------- shortest rotation
def test_shortest_rotation_of_non_unit_vectors_by_hand():
    # z to -y: 90 degrees about +x (R_x(90°) z = -y); the lengths 2 and 3 do not matter
    np.testing.assert_allclose(shortest_rotation(np.array([0.0, 0.0, 2.0]), np.array([0.0, -3.0, 0.0])), [S2, S2, 0, 0])
    np.testing.assert_allclose(shortest_rotation(np.array([5.0, 0.0, 0.0]), np.array([0.0, 0.5, 0.0])), [S2, 0, 0, S2])


def test_shortest_rotation_past_90_degrees():
    a = np.array([1.0, 0.0, 0.0])
    b = np.array([math.cos(2 * math.pi / 3), math.sin(2 * math.pi / 3), 0.0])  # 120 degrees about z
    np.testing.assert_allclose(shortest_rotation(a, b), [0.5, 0.0, 0.0, math.sqrt(3) / 2], atol=1e-15)
    c = np.array([-1.0, 1e-3, 0.0]) / math.hypot(1.0, 1e-3)  # 179.94 degrees: not yet antiparallel
    q = shortest_rotation(a, c)
    np.testing.assert_allclose(quat_to_matrix(q) @ a, c, atol=1e-12)
    assert q[3] > 0.999999 and q[0] == pytest.approx(math.sin(0.5e-3), rel=1e-6)


@pytest.mark.parametrize(
    ("a", "expected"),
    [
        ([0.0, 0.0, 1.0], [0.0, 0.0, 1.0, 0.0]),  # z -> -z: 180 degrees about z × x = y
        ([0.0, 0.0, -4.0], [0.0, 0.0, -1.0, 0.0]),
        ([1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]),  # x × x = 0: then x × y = z
        ([0.0, 3.0, 0.0], [0.0, 0.0, 0.0, -1.0]),  # y × x = -z
        ([1.0, 1.0, 0.0], [0.0, 0.0, 0.0, -1.0]),  # (x + y)/√2 × x = -z/√2, normalised
    ],
)
def test_antiparallel_vectors_turn_half_way_about_the_pinned_axis(a, expected):
    a = np.asarray(a)
    q = shortest_rotation(a, -a)
    np.testing.assert_allclose(q, expected, atol=1e-15)
    np.testing.assert_allclose(quat_to_matrix(q) @ (a / np.linalg.norm(a)), -a / np.linalg.norm(a), atol=1e-15)


# --------------------------------------------------------------------------- error decomposition
@pytest.mark.parametrize("scale", [1.0, 2.0, 0.1])
def test_a_180_degree_tilt_error_is_all_tilt(scale):
    """q0 = q3 = 0: a half turn about an axis in the body x-y plane; the reduced error is that
    rotation and the yaw is zero (the scale is removed first)."""
    parts = decompose_attitude_error(scale * np.array([0.0, 0.6, 0.8, 0.0]))
    np.testing.assert_allclose(parts.reduced, [0.0, 0.6, 0.8, 0.0], atol=1e-15)
    np.testing.assert_array_equal(parts.yaw, [1.0, 0.0, 0.0, 0.0])
    assert parts.tilt_angle == pytest.approx(math.pi) and parts.yaw_angle == 0.0


def test_decomposition_of_a_non_unit_and_a_shaped_quaternion():
    q = quat_from_axis_angle(np.array([1.0, -2.0, 0.5]), 0.9)
    ref = decompose_attitude_error(q)
    for other in (3.0 * q, q.reshape(1, 4), q.reshape(4, 1)):
        parts = decompose_attitude_error(other)
        np.testing.assert_allclose(parts.reduced, ref.reduced, atol=1e-15)
        np.testing.assert_allclose(parts.yaw, ref.yaw, atol=1e-15)
    # the error of non-unit attitudes is that of the unit ones
    q_f = quat_from_axis_angle(np.array([0.2, 1.0, 0.0]), 0.4)
    np.testing.assert_allclose(attitude_error(q_cmd=2.5 * q, q_meas=0.5 * q_f), attitude_error(q_cmd=q, q_meas=q_f))


@pytest.mark.parametrize("bad", [[np.nan, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0], [1e-13, 0.0, 0.0, 0.0]])
def test_an_invalid_quaternion_is_rejected(bad):
    with pytest.raises(TestbedError, match="invalid quaternion"):
        decompose_attitude_error(np.array(bad))
    assert decompose_attitude_error(np.array([1e-11, 0.0, 0.0, 0.0])).tilt_angle == 0.0  # small but valid


# --------------------------------------------------------------------------- the tilt law (55)
def test_tilt_law_by_hand():
    """A 0.6 rad tilt about body x and a 0.4 rad yaw, rate error [0.1, -0.2, 0.3] rad/s, no
    normalisation: Ω̇_c - Ω̇_d = 2 k_r q̂_red + 2 k_y sin(ρ α_y / 2) n_y + K_Ω Ω_e."""
    gains = TiltPrioritizedGains(k_r=3.0, k_y=2.2, rho=0.5, k_omega=(0.3, 0.4, 0.5), normalise_to_disturbance=False)
    q_e_tilt = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.6)
    q_e_yaw = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.4)
    q_meas = quat_from_axis_angle(np.array([0.3, 0.2, 1.0]), 0.7)
    q_cmd = quat_multiply(q_meas, quat_multiply(q_e_tilt, q_e_yaw))  # q_e = q_red ⊗ q_yaw
    rate_error = np.array([0.1, -0.2, 0.3])
    ff = np.array([1.0, 2.0, 3.0])
    out = tilt_prioritized_acceleration(
        gains=gains,
        inertia=INERTIA,
        q_cmd=q_cmd,
        q_meas=q_meas,
        rate_error=rate_error,
        rate_dot_ff=ff,
        torque_ext=np.zeros(3),
    )
    expected = np.array(
        [2 * 3.0 * math.sin(0.3) + 0.3 * 0.1, 0.4 * -0.2, 2 * 2.2 * math.sin(0.5 * 0.4 / 2) + 0.5 * 0.3]
    )
    np.testing.assert_allclose(out.tilt_accel, expected, atol=1e-12)
    np.testing.assert_allclose(out.rate_dot_cmd, expected + ff, atol=1e-12)
    np.testing.assert_allclose(out.tilt_torque, INERTIA @ expected, atol=1e-12)
    assert out.gain_scale == 1.0 and not out.triggered


# --------------------------------------------------------------------------- inner loops
def _signals(**kw):
    base = dict(
        specific_force=np.array([0.2, -0.1, 9.9]),
        rate=np.array([0.3, -0.2, 0.1]),
        rate_dot=np.array([0.5, -1.0, 0.25]),
        rotor_speed=np.array([1100.0, 1120.0, 1090.0, 1105.0]),
        quat=quat_from_axis_angle(np.array([1.0, 0.5, 0.0]), 0.1),
    )
    base.update(kw)
    return FilteredSignals(**base)


SETPOINT = NmpcSetpoint(
    thrusts=np.array([1.9, 1.8, 1.85, 1.9]), rate=np.array([0.1, 0.2, -0.3]), quat=np.array([1.0, 0, 0, 0])
)


def test_tilt_prioritized_inner_loop_hands_on_what_it_computed():
    gains = TiltPrioritizedGains(k_r=0.0, k_y=0.0, k_omega=(1.0, 1.0, 1.0), normalise_to_disturbance=False)
    indi = TiltPrioritizedINDI(PARAMS, dt=0.004, gains=gains)
    indi.reset(rotor_speed=np.array([1100.0, 1120.0, 1090.0, 1105.0]), rate=np.zeros(3))
    s = _signals()
    out = indi.step(signals=s, setpoint=SETPOINT)
    # k_r = k_y = 0, K_Ω = 1: the tilt term is the rate error Ω_ref - Ω_f alone
    np.testing.assert_allclose(out.tilt.tilt_accel, SETPOINT.rate - s.rate, atol=1e-15)
    np.testing.assert_allclose(out.rate_dot_cmd, out.tilt.rate_dot_cmd)
    np.testing.assert_array_equal(out.rate_dot, s.rate_dot)  # the given Ω̇_f, not the difference
    thrust_nmpc = float(np.sum(SETPOINT.thrusts))
    assert out.thrust_nmpc == pytest.approx(thrust_nmpc)
    assert not out.tilt.triggered
    assert out.thrust == out.thrust_vector.magnitude and out.thrust != pytest.approx(thrust_nmpc, abs=1e-6)


def test_tilt_law_is_normalised_by_the_estimated_disturbance_in_the_loop():
    """With normalisation on, τ_ext = (48) of the sample caps |τ_tilt|; zero rotor-speed change
    and Ω̇_f = I⁻¹(τ_f - Ω × I Ω) give τ_ext = 0, so the tilt torque is capped at the 1e-4 N m
    floor (it is 5.7e-4 N m uncapped)."""
    gains = TiltPrioritizedGains(tilt_torque_floor=1e-4)
    indi = TiltPrioritizedINDI(PARAMS, dt=0.004, gains=gains)
    omega = np.array([1100.0, 1120.0, 1090.0, 1105.0])
    indi.reset(rotor_speed=omega, rate=np.zeros(3))
    rate = np.array([0.3, -0.2, 0.1])
    tau_f = (PARAMS.G1 @ (PARAMS.thrust_coeff * omega**2))[1:4]
    rate_dot = np.linalg.solve(INERTIA, tau_f - np.cross(rate, INERTIA @ rate))
    out = indi.step(signals=_signals(rate=rate, rate_dot=rate_dot, rotor_speed=omega), setpoint=SETPOINT)
    np.testing.assert_allclose(out.disturbance.torque, 0.0, atol=1e-12)
    assert np.linalg.norm(out.tilt.tilt_torque) == pytest.approx(1e-4, rel=1e-9)


def test_attitude_indi_hands_on_the_nmpc_wrench_and_rates():
    indi = AttitudeINDI(PARAMS, dt=0.004)
    indi.reset(rotor_speed=np.array([1100.0, 1120.0, 1090.0, 1105.0]), rate=np.zeros(3))
    s = _signals()
    out = indi.step(signals=s, setpoint=SETPOINT)
    w = PARAMS.G1 @ SETPOINT.thrusts
    assert out.thrust == out.thrust_nmpc == pytest.approx(w[0])
    np.testing.assert_allclose(out.torque_nmpc, w[1:4])
    ff = np.linalg.solve(INERTIA, w[1:4] - np.cross(s.rate, INERTIA @ s.rate))  # (51)
    np.testing.assert_allclose(out.rate_dot_cmd, ff, rtol=1e-12)
    np.testing.assert_array_equal(out.rate_dot, s.rate_dot)
    # (53): τ_c = τ_f + I (Ω̇_c - Ω̇_f)
    np.testing.assert_allclose(out.torque, out.disturbance.rotor.torque + INERTIA @ (ff - s.rate_dot), rtol=1e-12)


def test_reset_seeds_both_finite_differences():
    """Seeded with ω_f and Ω_f one sample back, the first step differentiates against them:
    Ω̇_f = (Ω - Ω_seed)/Δt and the G2 term of (49) is G2 (ω - ω_seed)/Δt."""
    dt = 0.004
    indi = AttitudeINDI(PARAMS, dt=dt)
    omega = np.array([1100.0, 1120.0, 1090.0, 1105.0])
    seed = omega - np.array([4.0, -2.0, 1.0, 3.0])
    indi.reset(rotor_speed=seed, rate=np.array([0.2, -0.1, 0.05]))
    s = _signals(rate_dot=None, rotor_speed=omega)
    out = indi.step(signals=s, setpoint=SETPOINT)
    np.testing.assert_allclose(out.rate_dot, (s.rate - np.array([0.2, -0.1, 0.05])) / dt, rtol=1e-12)
    expected = PARAMS.G1 @ (PARAMS.thrust_coeff * omega**2) + PARAMS.G2 @ (omega - seed) / dt
    assert out.disturbance.rotor.thrust == pytest.approx(expected[0], rel=1e-14)
    np.testing.assert_allclose(out.disturbance.rotor.torque, expected[1:4], rtol=1e-12)
    assert out.disturbance.rotor.torque.shape == (3,)
    # without the seed the first derivatives are zero
    indi.reset()
    out = indi.step(signals=s, setpoint=SETPOINT)
    np.testing.assert_array_equal(out.rate_dot, np.zeros(3))
    np.testing.assert_allclose(out.disturbance.rotor.torque, (PARAMS.G1 @ (PARAMS.thrust_coeff * omega**2))[1:4])


def test_the_tightly_coupled_loop_uses_the_rotor_acceleration_term_by_default():
    omega = np.array([1100.0, 1120.0, 1090.0, 1105.0])
    seed = omega - np.array([4.0, -2.0, 1.0, 3.0])
    torques = []
    for indi in (
        TiltPrioritizedINDI(PARAMS, dt=0.004),
        TiltPrioritizedINDI(PARAMS, dt=0.004, rotor_acceleration_term=False),
    ):
        indi.reset(rotor_speed=seed, rate=np.zeros(3))
        torques.append(indi.step(signals=_signals(rotor_speed=omega), setpoint=SETPOINT).disturbance.rotor.torque)
    g2 = (PARAMS.G2 @ (omega - seed) / 0.004)[1:4]
    np.testing.assert_allclose(torques[0] - torques[1], g2, rtol=1e-9)
    assert np.abs(g2[2]) > 1e-3


def test_nmpc_wrench_rejects_non_finite_thrusts_and_returns_three_torques():
    thrust, torque = NmpcSetpoint(thrusts=np.array([[1.0, 2.0, 3.0, 4.0]]), rate=np.zeros(3), quat=np.zeros(4)).wrench(
        PARAMS
    )
    w = PARAMS.G1 @ np.array([1.0, 2.0, 3.0, 4.0])
    assert thrust == pytest.approx(w[0]) and torque.shape == (3,)
    np.testing.assert_allclose(torque, w[1:4])
    with pytest.raises(TestbedError, match="non-finite NMPC thrusts"):
        NmpcSetpoint(thrusts=np.array([1.0, np.nan, 1.0, 1.0]), rate=np.zeros(3), quat=np.zeros(4)).wrench(PARAMS)


# --------------------------------------------------------------------------- position INDI, (49)
@pytest.mark.parametrize("angle", [0.0, 0.3, 1.1])
def test_a_vanishing_thrust_vector_points_along_the_current_body_z(angle):
    """T_NMPC = m f_z - T_f on a specific force along body z: T_c z_B(q_c) = 0 up to rounding
    (exactly 0 when level); the direction is then the current body z, not 0/0 or a rounding
    residue's direction."""
    q = quat_from_axis_angle(np.array([1.0, 2.0, 0.0]), angle) if angle else np.array([1.0, 0.0, 0.0, 0.0])
    cmd = thrust_vector_command(
        params=PARAMS,
        thrust_nmpc=PARAMS.mass * 10.0 - 2.0,
        quat=q,
        specific_force=np.array([0.0, 0.0, 10.0]),
        rotor_thrust=2.0,
    )
    assert cmd.magnitude < 1e-12
    np.testing.assert_array_equal(cmd.direction, quat_to_matrix(q)[:, 2])


def test_rotor_wrench_estimator_includes_g2_by_default():
    est = RotorWrenchEstimator(PARAMS, dt=0.004)
    assert est.rotor_acceleration_term is True
    omega = np.array([1100.0, 1120.0, 1090.0, 1105.0])
    est.reset(omega - 4.0)
    wrench = est.update(omega)
    expected = PARAMS.G1 @ (PARAMS.thrust_coeff * omega**2) + PARAMS.G2 @ np.full(4, 4.0 / 0.004)
    np.testing.assert_allclose(wrench.torque, expected[1:4], rtol=1e-12)


def test_finite_differences_take_any_shape_of_their_size():
    diff = FiniteDifference(dt=0.5, size=3)
    diff.reset(np.zeros((3, 1)))
    np.testing.assert_array_equal(diff.update(np.ones((1, 3))), [2.0, 2.0, 2.0])
    est = RotorWrenchEstimator(PARAMS, dt=0.004)
    omega = np.array([1100.0, 1120.0, 1090.0, 1105.0])
    flat = est.update(omega)
    est.reset()
    shaped = est.update(omega.reshape(1, 4))
    assert shaped.thrust == flat.thrust and shaped.torque.shape == (3,)
