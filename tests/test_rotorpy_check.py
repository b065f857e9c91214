"""Our rotor aerodynamics against RotorPy's (docs/DEPENDENCIES.md#rotorpy): the state, parameter and
wind mappings, the body wrench at random states per term, and open-loop trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from testbed.app.fidelity import rotorpy_check as rc
from testbed.core import TestbedError
from testbed.core.quadrotor_params import QuadrotorParams
from testbed.core.rotations import quat_to_matrix

pytest.importorskip("rotorpy.vehicles.multirotor", reason=rc.INSTALL_HINT)

PARAMS = QuadrotorParams()
ALL = tuple(rc.TERMS)


def test_state_mapping_matches_scipy_rotation_and_round_trips():
    from scipy.spatial.transform import Rotation

    states = rc.random_states(20, seed=1)
    for q, v, rate, rotor, pos in zip(*(states[k] for k in ("q", "v", "rate", "rotor", "position"))):
        x = np.concatenate([pos, v, q, rate, rotor])
        mapped = rc.to_rotorpy_state(x)
        # RotorPy reads its quaternion with scipy (scalar last): the same body -> inertial rotation as ours.
        np.testing.assert_allclose(Rotation.from_quat(mapped["q"]).as_matrix(), quat_to_matrix(q), atol=1e-14)
        np.testing.assert_array_equal(rc.from_rotorpy_state(mapped), x)


def test_rotorpy_wind_profiles_equal_our_wind_field():
    """RotorPy's ConstantWind + SinusoidWind (phase in seconds) and the 1 - cos profile against
    testbed.core.wind's field at the step ends: two codings of the same deterministic wind."""
    times, _, _, ours = rc.check_inputs(PARAMS, 2.0, 0.01)
    theirs = rc.rotorpy_winds(rc.CHECK_WIND, times)
    assert np.abs(ours - rc.CHECK_WIND.mean).max() > 2.0  # the sinusoid and the gust are in it
    np.testing.assert_allclose(theirs, ours, atol=1e-12)


@pytest.mark.parametrize("terms", [(), *((t,) for t in ALL), ALL], ids=lambda t: "+".join(t) or "none")
def test_body_wrench_equals_rotorpys_per_term(terms):
    """At 200 random states (airspeed to ~15 m/s, body rates to 5 rad/s) our one casadi law and
    RotorPy's compute_body_wrench give the same force and torque to round-off, and the term changes
    them by far more than that."""
    states = rc.random_states(200, seed=2)
    (f, m), (f_rp, m_rp) = rc.wrenches(PARAMS, terms, states)
    np.testing.assert_allclose(f_rp, f, rtol=0, atol=1e-12)
    np.testing.assert_allclose(m_rp, m, rtol=0, atol=1e-13)
    if terms:
        (f0, m0), _ = rc.wrenches(PARAMS, (), states)
        assert np.abs(f - f0).max() > 0.1 or np.abs(m - m0).max() > 0.01


def _mis_mapped(**changes) -> dict:
    quad = rc.rotorpy_params(PARAMS, rc.aero_coefficients(PARAMS, ALL))
    return {**quad, **changes}


@pytest.mark.parametrize(
    "wrong",
    [
        {"rotor_directions": -np.array([1.0, -1.0, 1.0, -1.0])},  # spin directions flipped
        {"k_m": 2 * PARAMS.torque_coeff},  # c_q -> k_m scaled
        {"k_flap": PARAMS.rotor_aero.k_flap},  # RotorPy's printed sign taken for ours (flap-back is the opposite)
        {"k_z": PARAMS.rotor_aero.resolve(PARAMS)[0]},  # the in-plane k_d for the axial k_z
        {"c_Dx": PARAMS.rotor_aero.parasitic[1] * 2},  # one parasitic coefficient
        {"rotor_pos": {f"r{i + 1}": r * [1, -1, 1] for i, r in enumerate(PARAMS.rotor_positions)}},  # mirrored
    ],
    ids=["rotor_dir", "k_m", "k_flap_sign", "k_z", "c_Dx", "rotor_pos"],
)
def test_a_wrong_mapping_is_caught(wrong):
    states = rc.random_states(50, seed=3)
    (f, m), (f_rp, m_rp) = rc.wrenches(PARAMS, ALL, states, quad_params=_mis_mapped(**wrong))
    assert max(np.abs(f_rp - f).max(), np.abs(m_rp - m).max()) > 1e-4


def test_trajectory_agrees_with_all_terms_to_integrator_accuracy():
    """1 s open loop in the deterministic wind: RotorPy's own integrator vs the twin's ODE, each
    state group within rc.BOUNDS, while the aero terms move the vehicle by metres."""
    result = rc.run_case(rc.CASES[-1], PARAMS, duration=1.0)
    assert result.case.terms == ALL
    for group, bound in rc.BOUNDS.items():
        assert result.worst()[group] <= bound, (group, result.worst())
    assert result.effect["position"].max() > 0.5
    assert result.airspeed.min() > 1.0 and result.airspeed.max() > 5.0  # the terms see the air throughout


def test_trajectory_detects_a_wrong_coefficient():
    """The same flight with RotorPy's k_d off by 10 %: far outside the bound."""
    times, x0, commands, winds = rc.check_inputs(PARAMS, 0.5, 0.01)
    coeffs = rc.aero_coefficients(PARAMS, ALL)
    quad = rc.rotorpy_params(PARAMS, {**coeffs, "k_d": 1.1 * coeffs["k_d"]})
    rp_winds = rc.rotorpy_winds(rc.CHECK_WIND, times)
    xs_rp = rc.fly_rotorpy(PARAMS, None, x0, commands, rp_winds, dt=0.01, quad_params=quad)
    xs_tw = rc.fly_twin(PARAMS, rc.twin_features(ALL), x0, commands, winds, dt=0.01)
    assert np.abs(xs_rp[:, :3] - xs_tw[:, :3]).max() > 1e3 * rc.BOUNDS["position"]


def test_mujoco_and_twin_plants_agree_with_rotorpy_to_rk4_accuracy():
    """1 s, all shared terms, constant wind: each plant (RK4, 2 ms) within twice the twin plant's own
    RK4 error (against the exact twin) of RotorPy."""
    result = rc.run_plants(PARAMS, duration=1.0)
    assert set(result.errors) == {"MuJoCo", "twin plant"}
    for plant in result.errors:
        assert result.passes(plant), (plant, result.worst(plant))
    assert 0 < result.rk4["position"].max() < 1e-6  # RK4's error is real and small


@pytest.mark.slow
@pytest.mark.parametrize("case", rc.CASES, ids=lambda c: c.name)
def test_trajectory_agrees_per_term_over_two_seconds(case):
    result = rc.run_case(case, PARAMS, duration=2.0)
    assert result.passes(), result.worst()
    if case.terms:
        assert result.effect["position"].max() > 0.1


@pytest.mark.slow
def test_report_lists_every_case_and_passes(tmp_path):
    text = rc.run_rotorpy_check(tmp_path, duration=1.0).read_text()
    for case in rc.CASES:
        assert f"| {case.name} |" in text
    assert "**no**" not in text


def test_bad_inputs_name_the_problem():
    with pytest.raises(TestbedError, match="unknown RotorPy aero coefficients"):
        rc.rotorpy_params(PARAMS, {"k_flop": 1.0})
    with pytest.raises(TestbedError, match="unknown rotor-aero terms"):
        rc.aero_coefficients(PARAMS, ("ground_effect",))
    with pytest.raises(TestbedError, match="17-state"):
        rc.to_rotorpy_state(np.zeros(23))
    with pytest.raises(TestbedError, match="duration >= dt"):
        rc.check_inputs(PARAMS, 0.0, 0.01)
