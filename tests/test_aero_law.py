"""The rotor-aerodynamics law (testbed/core/rotor_aero.py, docs/MODEL.md#rotor-aerodynamics) against hand
computations, the lumped Sun et al. drag it replaces, MuJoCo's own rotor geometry and Hayden's (1976)
empirical ground-effect fit."""

from __future__ import annotations

import numpy as np
import pytest

from testbed.core import TestbedError
from testbed.core.quadrotor_params import ROTOR_SPIN_SIGNS, QuadrotorParams
from testbed.core.rotations import quat_from_axis_angle, quat_to_matrix
from testbed.core.rotor_aero import (
    AERO_KEYS,
    RotorAeroConfig,
    RotorAeroParams,
    ground_effect_ratio,
    rotor_aero_wrench,
    set_aero,
)

P = QuadrotorParams()
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
HIGH = np.array([0.0, 0.0, 50.0])  # m: far from the floor
STILL = np.zeros(3)


def _wrench(params, config, q, v, wind, rate, rotor, position=HIGH, drag=True):
    force, torque = rotor_aero_wrench(params, config, drag=drag)(q, v, wind, rate, rotor, position)
    return np.asarray(force).ravel(), np.asarray(torque).ravel()


def _sun_drag(params, vb):
    kdx, kdy, kdz = params.drag_coeffs
    return np.array([-kdx * vb[0], -kdy * vb[1], -kdz * vb[2] + params.drag_quadratic * (vb[0] ** 2 + vb[1] ** 2)])


def test_all_terms_off_is_g1_thrust_plus_sun_drag(rng):
    """With every term off the law is the model it extends: G1 c_t ω² (4.7) and Sun et al.'s drag on Rᵀ(v - w)."""
    for _ in range(5):
        q = quat_from_axis_angle(rng.standard_normal(3), rng.uniform(0, np.pi))
        v, wind, rate = rng.normal(0, 5, 3), rng.normal(0, 3, 3), rng.normal(0, 2, 3)
        rotor = rng.uniform(500, 2000, 4)
        force, torque = _wrench(P, RotorAeroConfig(), q, v, wind, rate, rotor)
        g1 = P.G1 @ (P.thrust_coeff * rotor**2)
        np.testing.assert_allclose(force, [0, 0, g1[0]] + _sun_drag(P, quat_to_matrix(q).T @ (v - wind)), atol=1e-12)
        np.testing.assert_allclose(torque, g1[1:], atol=1e-13)


def test_coefficients_are_matched_to_the_lumped_drag_at_hover():
    k_d, k_z, k_h = P.rotor_aero.resolve(P)
    w_h = np.sqrt(P.mass * 9.81 / 4 / P.thrust_coeff)  # 1103.7 rad/s
    assert k_d == pytest.approx((0.26 + 0.28) / 2 / (4 * w_h), rel=1e-12)
    assert k_z == pytest.approx(0.42 / (4 * w_h), rel=1e-12)
    assert k_h == pytest.approx(0.01 / 4, rel=1e-12)
    assert RotorAeroParams(k_d=1e-4).resolve(P)[0] == 1e-4  # an explicit coefficient is kept


@pytest.mark.parametrize("drag_coeffs", [(0.27, 0.27, 0.42), (0.26, 0.28, 0.42)])
def test_h_force_at_hover_equals_the_lumped_linear_term_it_replaces(drag_coeffs, rng):
    """At hover speed, Ω = 0, the four H-forces are -4 ω_h diag(k_d, k_d, k_z) v_B: Sun et al.'s linear term
    where k_dx = k_dy; otherwise off by exactly ±(k_dx - k_dy)/2 in x, y (k_d is their mean); no moment."""
    params = P.with_(drag_coeffs=drag_coeffs)
    rotor = np.full(4, params.hover_rotor_speed)
    kdx, kdy, _ = drag_coeffs
    for _ in range(5):
        q = quat_from_axis_angle(rng.standard_normal(3), rng.uniform(0, 1.0))
        v, wind = rng.normal(0, 6, 3), rng.normal(0, 2, 3)
        vb = quat_to_matrix(q).T @ (v - wind)
        lumped_f, lumped_t = _wrench(params, RotorAeroConfig(), q, v, wind, STILL, rotor)
        per_rotor_f, per_rotor_t = _wrench(params, RotorAeroConfig(h_force=True), q, v, wind, STILL, rotor)
        mismatch = 0.5 * (kdx - kdy) * np.array([vb[0], -vb[1], 0.0])  # (mean - k_dx) (-v_x), (mean - k_dy) (-v_y)
        np.testing.assert_allclose(per_rotor_f - lumped_f, mismatch, atol=1e-12)
        np.testing.assert_allclose(per_rotor_t, lumped_t, atol=1e-13)


def test_one_rotor_h_force_and_flapping_moments_by_hand():
    """Rotor 1 alone (r_1 = l (cos β, sin β, 0)), level, body airspeed along +x, then +y:
    H_1 = -ω k_d v_1 at the hub, M_flap = k_flap ω (v_1 × e_z); the torque is r_1 × (T e_z + H_1) + c_q ω² e_z + M."""
    w = 1500.0
    rotor = np.array([w, 0.0, 0.0, 0.0])
    l, beta = P.arm_length, P.arm_angle
    rx, ry = l * np.cos(beta), l * np.sin(beta)
    k_d, k_z, _ = P.rotor_aero.resolve(P)
    k_flap = P.rotor_aero.k_flap
    thrust = P.thrust_coeff * w**2
    yaw_reaction = P.torque_coeff * w**2  # s_1 = +1
    config = RotorAeroConfig(h_force=True, flapping=True)
    u = 4.0  # m/s
    # airspeed +x: H = (-ω k_d u, 0, 0); r × H = (0, 0, -r_y H_x); v × e_z = (0, -u, 0) so M_flap = (0, -k_flap ω u, 0)
    force, torque = _wrench(P, config, LEVEL, np.array([u, 0, 0]), STILL, STILL, rotor, drag=False)
    np.testing.assert_allclose(force, [-w * k_d * u, 0.0, thrust], rtol=1e-12)
    hand = [ry * thrust, -rx * thrust - k_flap * w * u, yaw_reaction + ry * w * k_d * u]
    np.testing.assert_allclose(torque, hand, rtol=1e-12)
    assert torque[2] > yaw_reaction and torque[1] < -rx * thrust  # flap-back: nose up, negative about y_B
    # airspeed +y: H = (0, -ω k_d u, 0); r × H = (0, 0, r_x H_y); v × e_z = (u, 0, 0) so M_flap = (+k_flap ω u, 0, 0)
    force, torque = _wrench(P, config, LEVEL, np.array([0, u, 0]), STILL, STILL, rotor, drag=False)
    np.testing.assert_allclose(force, [0.0, -w * k_d * u, thrust], rtol=1e-12)
    hand = [ry * thrust + k_flap * w * u, -rx * thrust, yaw_reaction - rx * w * k_d * u]
    np.testing.assert_allclose(torque, hand, rtol=1e-12)
    # a body rate alone gives each hub its own airspeed Ω × r: axial (k_z) for a roll rate at rotor 1
    p_rate = 2.0
    force, _ = _wrench(
        P, RotorAeroConfig(h_force=True), LEVEL, STILL, STILL, np.array([p_rate, 0, 0]), rotor, drag=False
    )
    np.testing.assert_allclose(force, [0.0, 0.0, thrust - w * k_z * (p_rate * ry)], rtol=1e-12)


def test_translational_lift_by_hand_and_equal_to_the_lumped_k_h_term_without_rotation():
    rotor = np.array([1000.0, 1100.0, 1200.0, 1050.0])
    vb = np.array([3.0, -4.0, 0.5])
    rate = np.array([0.4, -0.3, 1.5])
    _, _, k_h = P.rotor_aero.resolve(P)
    thrusts = []
    for i, r in enumerate(P.rotor_positions):
        vi = vb + np.array([rate[1] * r[2] - rate[2] * r[1], rate[2] * r[0] - rate[0] * r[2], 0.0])  # (Ω × r)_x,y
        thrusts.append(P.thrust_coeff * rotor[i] ** 2 + k_h * (vi[0] ** 2 + vi[1] ** 2))
    force, torque = _wrench(P, RotorAeroConfig(translational_lift=True), LEVEL, vb, STILL, rate, rotor, drag=False)
    np.testing.assert_allclose(force, [0.0, 0.0, sum(thrusts)], rtol=1e-13)
    pos = P.rotor_positions
    np.testing.assert_allclose(torque[:2], [pos[:, 1] @ thrusts, -pos[:, 0] @ thrusts], rtol=1e-12)
    # Ω = 0: four k_h/4 terms are Sun et al.'s k_h (v_x² + v_y²), which the law then leaves out
    lumped, _ = _wrench(P, RotorAeroConfig(), LEVEL, vb, STILL, STILL, rotor)
    per_rotor, _ = _wrench(P, RotorAeroConfig(translational_lift=True), LEVEL, vb, STILL, STILL, rotor)
    np.testing.assert_allclose(per_rotor, lumped, atol=1e-13)
    assert 4 * k_h * 25.0 == pytest.approx(0.25)  # N: the lift at 5 m/s in-plane is worth a test


def test_parasitic_drag_is_quadratic_in_the_body_airspeed():
    rotor = np.zeros(4)
    c_dx, c_dy, c_dz = P.rotor_aero.parasitic
    q = quat_from_axis_angle([0.0, 0.0, 1.0], np.pi / 2)  # yawed 90 deg: inertial +x is body -y
    force, _ = _wrench(
        P, RotorAeroConfig(parasitic_drag=True), q, np.array([6.0, 0, 0]), STILL, STILL, rotor, drag=False
    )
    np.testing.assert_allclose(force, [0.0, c_dy * 36.0, 0.0], atol=1e-15)  # -|v| c_Dy v_y with v_y = -6
    wind = np.array([2.0, 0.0, -3.0])  # held still, level: airspeed v - w = (-2, 0, 3), |v_B| = √13
    force, _ = _wrench(P, RotorAeroConfig(parasitic_drag=True), LEVEL, STILL, wind, STILL, rotor, drag=False)
    np.testing.assert_allclose(force, -np.sqrt(13.0) * np.array([c_dx * -2.0, 0.0, c_dz * 3.0]), rtol=1e-12)


# Hayden (1976), "The effect of the ground on helicopter hovering power required", AHS 32nd Forum, the
# empirical fit to flight-test data P_IGE/P_OGE (same thrust) = 1 / (0.9926 + 0.03794 (2R/z)²), as quoted in
# Leishman, Principles of Helicopter Aerodynamics (2nd ed., 2006), ground-effect section. At the same power
# momentum theory (P ∝ T^(3/2)) turns it into T_IGE/T_OGE = (0.9926 + 0.03794 (2R/z)²)^(2/3).
def _hayden_thrust_ratio(z_over_r):
    return (0.9926 + 0.03794 * (2.0 / z_over_r) ** 2) ** (2.0 / 3.0)


def test_ground_effect_ratio_agrees_with_haydens_flight_test_fit_and_fades_with_height():
    R = P.rotor_aero.rotor_radius
    z_over_r = np.array([0.75, 1.0, 1.5, 2.0, 3.0])
    ours = np.array([ground_effect_ratio(zr * R, R) for zr in z_over_r])
    hayden = _hayden_thrust_ratio(z_over_r)
    assert np.all(np.abs(ours / hayden - 1.0) < 0.04)  # measured: 3.3 % at 0.75 R, 2.5 % at R, 0.4 % at 2 R
    assert np.all(np.diff(ours) < 0) and ours[0] > 1.1  # stronger nearer the floor
    assert ground_effect_ratio(40 * R, R) - 1.0 < 1e-4
    # held below z = 0.5 R at its value there, 1 / (1 - 1/4) = 4/3, never the pole at R/4
    for z in (0.5 * R, 0.3 * R, 0.25 * R, 0.0, -0.1):
        assert ground_effect_ratio(z, R) == pytest.approx(4.0 / 3.0, rel=1e-14)


def test_ground_effect_acts_at_each_hub_height_read_from_mujoco():
    """Rolled 20 deg at z = 0.1 m the rotors on one side sit lower (stronger ground effect): each rotor's
    thrust is c_t ω² η(h_i), h_i the height of MuJoCo's rotor body (an independent geometry)."""
    import mujoco

    from testbed.harness.plants.quadrotor_mjcf import QuadrotorModelConfig, build_model

    model = build_model(P, QuadrotorModelConfig())
    data = mujoco.MjData(model)
    q = quat_from_axis_angle([1.0, 0.0, 0.0], np.deg2rad(20))
    data.qpos[0:3], data.qpos[3:7] = (0.0, 0.0, 0.1), q
    mujoco.mj_kinematics(model, data)
    heights = np.array([data.xpos[model.body(f"rotor{i + 1}").id][2] for i in range(4)])
    assert heights.max() - heights.min() > 0.05
    rotor = np.array([1100.0, 1150.0, 1200.0, 1250.0])
    R = P.rotor_aero.rotor_radius
    thrusts = P.thrust_coeff * rotor**2 * [ground_effect_ratio(h, R) for h in heights]
    config = RotorAeroConfig(ground_effect=True)
    force, torque = _wrench(P, config, q, STILL, STILL, STILL, rotor, position=np.array([0, 0, 0.1]), drag=False)
    np.testing.assert_allclose(force, [0.0, 0.0, thrusts.sum()], rtol=1e-12)
    pos = P.rotor_positions
    np.testing.assert_allclose(torque[0], pos[:, 1] @ thrusts, rtol=1e-12)  # the low side lifts more: it rights
    np.testing.assert_allclose(torque[2], P.torque_coeff * ROTOR_SPIN_SIGNS @ rotor**2, rtol=1e-12)


def test_aero_settings_are_checked_with_a_one_line_error():
    assert set_aero(RotorAeroConfig(), "h_force", "true") == RotorAeroConfig(h_force=True)
    assert set_aero(RotorAeroConfig(h_force=True), "h_force", False) == RotorAeroConfig()
    assert set_aero(RotorAeroConfig(), "all", "True") == RotorAeroConfig.all_on()
    with pytest.raises(TestbedError, match="valid: aero.h_force, aero.flapping") as err:
        set_aero(RotorAeroConfig(), "hforce", True)
    assert "\n" not in str(err.value)
    with pytest.raises(TestbedError, match="not true or false; write e.g. aero.flapping=true"):
        set_aero(RotorAeroConfig(), "flapping", "yes please")
    with pytest.raises(TestbedError, match="RotorAeroConfig.h_force must be True or False"):
        RotorAeroConfig(h_force=1)
    with pytest.raises(ValueError, match="rotor_radius must be > 0"):
        RotorAeroParams(rotor_radius=0.0)
    with pytest.raises(ValueError, match="singular at R/4"):
        RotorAeroParams(ground_effect_min_height=0.2)
    assert set(AERO_KEYS) == {"h_force", "flapping", "translational_lift", "parasitic_drag", "ground_effect", "all"}
