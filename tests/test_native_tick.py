"""The fused INDI tick (controllers.indi.laws.indi_tick) against the API path (the same laws one
by one, through controllers.indi's classes, the allocator and the residues).

Recorded inputs: a closed-loop RACE1 flight (MuJoCo plant, drag, sensors) runs on the API path;
at every INDI sample the fused tick is seeded with the API objects' state and given the same
filtered signals and NMPC setpoint, and its outputs are compared with the API path's.

Tolerance: none. Both compose the same law functions (controllers/indi/laws.py, their one
source) in the same order, so every output is equal to the bit; a composition that drifts (a law
skipped, reordered, fed the wrong state) fails here. (Until issue 22 the tick was a C twin of
Python laws and agreed to 1e-12.)"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from controllers.indi import NmpcSetpoint, native
from controllers.quadrotor_cascade import LooselyCoupledController, TightlyCoupledController, _IndiCascade
from testbed.core import Measurement, TestbedError
from testbed.harness.runner import run_scenario
from testbed.harness.scenarios import get_scenario


def _snapshot(c: _IndiCascade):
    """The Python objects' state an INDI sample starts from."""
    return (*c.inner.difference_state, c.allocator.omega_prev, copy.deepcopy(getattr(c, "tightener", None)))


def _restore(c: _IndiCascade, snap) -> None:
    rotor_speed, rate, omega_prev, tightener = (copy.deepcopy(v) for v in snap)
    c.inner.reset(rotor_speed=rotor_speed, rate=rate)
    c.allocator.reset(omega_prev=omega_prev)
    if tightener is not None:
        c.tightener = tightener


def _both(c: _IndiCascade, tick, t, measurement, setpoint, python_path):
    """The compiled and the Python sample from the same state; the Python one's effects are kept."""
    snap = _snapshot(c)
    c.native = tick
    c._python_to_native()
    compiled = c._indi_native(t, measurement, setpoint)
    code = tick.outputs.copy()
    c.native = None
    _restore(c, snap)
    reference = python_path(t, measurement, setpoint)
    return compiled, reference, code


def _compare(compared: set, compiled, reference) -> None:
    """Every output of the sample equal to the bit (a NaN on one side fails it too); the names
    compared go into ``compared``."""
    (omega, info), (omega_ref, info_ref) = compiled, reference
    assert list(info) == list(info_ref)
    np.testing.assert_array_equal(omega, omega_ref)
    for key in info_ref:
        np.testing.assert_array_equal(np.asarray(info[key]), np.asarray(info_ref[key]), err_msg=key)
    compared.update(["omega", *info_ref])


@pytest.mark.parametrize("cls", [TightlyCoupledController, LooselyCoupledController])
def test_compiled_tick_matches_the_python_reference_on_a_recorded_flight(cls):
    sc = dataclasses.replace(get_scenario("race1"), duration=3.0)
    ctrl = cls(sc.controller_params)
    tick = ctrl.native
    assert tick is not None
    ctrl.native = None  # the flight runs the Python reference; each sample is also run compiled
    python_path = ctrl._indi_python
    compared: set[str] = set()
    samples = []

    def checked(t, measurement, setpoint):
        compiled, reference, _ = _both(ctrl, tick, t, measurement, setpoint, python_path)
        samples.append(compiled is not None)
        if compiled is not None:
            _compare(compared, compiled, reference)
        return reference

    ctrl._indi_python = checked
    result = run_scenario(sc, ctrl, plant="mujoco", seed=0)
    assert result.status.name == "FINISHED"
    assert len(samples) == 751 and all(samples)
    assert compared >= {"omega", "thrust_cmd", "force_ext", "torque_ext"}
    if cls is TightlyCoupledController:  # the residues (41)-(42) feed its tightened sets
        assert {"tau_res", "u_res"} <= compared


def _random_sample(rng):
    s = dict(
        specific_force=np.array([0.3, -0.2, 9.7]) + rng.normal(0, 3, 3),
        rate=rng.normal(0, 3, 3),
        rotor_speed=np.full(4, 1100.0) + rng.normal(0, 300, 4),
        quat=rng.normal(0, 1, 4),
    )
    q = rng.normal(0, 1, 4)
    setpoint = NmpcSetpoint(
        thrusts=np.clip(np.full(4, 1.84) + rng.normal(0, 2.5, 4), 0, 8.5),
        rate=rng.normal(0, 3, 3),
        quat=q / np.linalg.norm(q),
    )
    measurement = Measurement(
        time=0.0,
        raw={},
        filtered={
            "accelerometer": s["specific_force"],
            "gyro": s["rate"],
            "rotor_speed": s["rotor_speed"],
            "attitude": s["quat"],
        },
    )
    return measurement, setpoint


@pytest.mark.parametrize("cls", [TightlyCoupledController, LooselyCoupledController])
def test_compiled_tick_matches_on_random_states_with_saturation_and_flips(cls):
    """Far from any flight: random attitudes (tilt errors beyond the 90-degree trigger), large
    demands (the allocation's saturated path, which the compiled tick hands to Python)."""
    rng = np.random.default_rng(3)
    ctrl = cls()
    tick = ctrl.native
    ctrl.native = None
    compared: set[str] = set()
    codes, triggered = [], 0
    for _ in range(300):
        measurement, setpoint = _random_sample(rng)
        f = measurement.filtered
        ctrl.inner.reset(rotor_speed=f["rotor_speed"] + rng.normal(0, 50, 4), rate=f["gyro"] + rng.normal(0, 0.5, 3))
        ctrl.allocator.reset(omega_prev=f["rotor_speed"] + rng.normal(0, 100, 4))
        compiled, reference, _ = _both(ctrl, tick, 0.0, measurement, setpoint, ctrl._indi_python)
        assert compiled is not None
        codes.append(tick.step_code)
        _compare(compared, compiled, reference)
        triggered += reference[1].get("tilt_triggered", 0.0) > 0
    assert {native.OK, native.SATURATED} <= set(codes)
    if cls is TightlyCoupledController:
        assert triggered >= 5


def test_invalid_inputs_fall_back_to_the_python_path_and_raise_as_before():
    ctrl = TightlyCoupledController()
    tick = ctrl.native
    measurement, setpoint = _random_sample(np.random.default_rng(0))
    measurement.filtered["gyro"] = np.array([np.nan, 0.0, 0.0])
    ctrl.inner.reset(rotor_speed=measurement.filtered["rotor_speed"], rate=np.zeros(3))
    ctrl._python_to_native()
    before = tick.state.copy()
    assert ctrl._indi_native(0.0, measurement, setpoint) is None
    assert tick.step_code == native.INVALID
    np.testing.assert_array_equal(tick.state, before)  # nothing committed
    ctrl._tick, ctrl._command = 1, None  # an INDI sample, no NMPC solve
    ctrl.nmpc.solution = type(
        "S", (), {"x_plan": np.tile(np.r_[np.zeros(6), 1, 0, 0, 0, 0, 0, 0], (2, 1)), "u_plan": np.full((1, 4), 1.84)}
    )()
    ctrl._indi_every, ctrl._nmpc_every = 1, 10**9
    with pytest.raises(TestbedError, match="non-finite filtered signal"):
        ctrl.compute(0.002, measurement, None)


def test_disabled_by_environment(monkeypatch):
    monkeypatch.setenv("TESTBED_NATIVE_TICK", "0")
    assert TightlyCoupledController().native is None


def _fused_and_separate(ctrl, t, measurement, setpoint_of_plan, fused_sample=None):
    """The flights' sample (:meth:`_indi_sample`, the setpoint taken from the plan inside the
    compiled call) and :meth:`_indi_native` on ``setpoint_of_plan()`` from the same state."""
    snap = (ctrl.native.state.copy(), ctrl.allocator.omega_prev, copy.deepcopy(getattr(ctrl, "tightener", None)))
    separate = ctrl._indi_native(t, measurement, setpoint_of_plan())
    ctrl.native.state[:] = snap[0]
    ctrl.allocator.reset(omega_prev=snap[1])
    if snap[2] is not None:
        ctrl.tightener = snap[2]
    ctrl.native.outputs[:] = np.nan  # nothing the separate call wrote may stand in for the fused call's outputs
    return (fused_sample or ctrl._indi_sample)(t, measurement), separate


@pytest.mark.parametrize("cls", [TightlyCoupledController, LooselyCoupledController])
def test_the_fused_sample_equals_the_tick_on_the_plans_setpoint(cls):
    """``_indi_sample`` (the setpoint of the plan and the tick in one compiled call, with the
    saturation flag) against ``_indi_native`` given ``NmpcStage.setpoint``: equal to the bit on
    random plans, fractions of the stage and states that reach the saturated path and the flips.
    A fused setpoint that took the wrong plan row, fraction or quaternion, or a saturation flag
    read off the wrong slot, would differ."""
    rng = np.random.default_rng(5)
    ctrl = cls()
    compared: set[str] = set()
    codes = []
    for _ in range(300):
        measurement, setpoint = _random_sample(rng)
        plan = np.zeros((2, 13))
        plan[:, 6:10] = rng.normal(0, 1, (2, 4))
        plan[:, 10:13] = rng.normal(0, 3, (2, 3))
        s = float(rng.choice([0.0, 1.0, rng.uniform()]))
        ctrl.nmpc.solution = type("Plan", (), {"x_plan": plan, "u_plan": setpoint.thrusts[None, :]})()
        ctrl.nmpc.t_solved = 0.0
        t = s * ctrl.nmpc._dt
        if hasattr(ctrl, "tightener"):
            ctrl.tightener.reset()  # each case starts at t in [0, one stage]
            ctrl._nmpc_bounds()  # the sets the samples report, as a flight's first solve leaves them
        f = measurement.filtered
        ctrl.native.seed(
            rotor_speed=f["rotor_speed"] + rng.normal(0, 50, 4),
            rate=f["gyro"] + rng.normal(0, 0.5, 3),
            omega_prev=np.clip(f["rotor_speed"] + rng.normal(0, 100, 4), 0, ctrl.params.rotor_speed_max),
        )
        fused, separate = _fused_and_separate(ctrl, t, measurement, lambda t=t: ctrl.nmpc.setpoint(t))
        codes.append(ctrl.native.step_code)
        assert (fused is None) == (separate is None)
        if fused is not None:
            _compare(compared, fused, separate)
    assert {native.OK, native.SATURATED} <= set(codes)
    assert "alloc_saturated" in compared


def test_the_flight_runs_the_fused_sample(monkeypatch):
    """A tightly coupled RACE1 flight on the Python loop takes every INDI sample through
    ``_indi_sample`` (no API-path sample, no separate setpoint), and each equals ``_indi_native``
    on ``NmpcStage.setpoint``. (The compiled segment takes the samples between NMPC solves through
    ``laws.cascade_tick`` instead, the same law: tests/test_segment.py flies both loops to the bit.)"""
    monkeypatch.setenv("TESTBED_COMPILED_SEGMENT", "0")
    sc = dataclasses.replace(get_scenario("race1"), duration=1.0)
    ctrl = TightlyCoupledController(sc.controller_params)
    fused_sample = ctrl._indi_sample
    compared: set[str] = set()
    calls = []

    def checked(t, measurement):
        fused, separate = _fused_and_separate(ctrl, t, measurement, lambda: ctrl.nmpc.setpoint(t), fused_sample)
        calls.append(t)
        _compare(compared, fused, separate)
        return fused

    ctrl._indi_sample = checked
    ctrl._indi_python = lambda *a: pytest.fail("an INDI sample took the API path")
    result = run_scenario(sc, ctrl, plant="mujoco", seed=0)
    assert result.status.name == "FINISHED" and len(calls) == 251
    assert {"omega", "tau_res", "u_res", "alloc_saturated"} <= compared
