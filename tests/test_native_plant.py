"""The compiled force model of the MuJoCo quadrotor (quadrotor_passive.c) against the analytic twin's
casadi laws, the plant's other source where the C is not built (``MujocoQuadrotor._law_forces``).

Two independent sources of one model (hand-written C; casadi's rotor_aero_wrench and cable law, the
cable applied by ``mj_applyFT``), so the tolerance is rounding: 1e-12 relative on the generalised
forces. A wrong coefficient slot, a drag on the ground speed instead of the airspeed, a lost cable
torque or a mis-signed disturbance in either fails here; flights agree to the growth of that rounding.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from testbed.core import Command
from testbed.core.quadrotor_params import QuadrotorParams, SlungLoadParams
from testbed.harness.disturbances import Constant, OneMinusCosPulse, Wrench
from testbed.harness.plants import mujoco_callbacks, quadrotor_native
from testbed.harness.plants.quadrotor_mjcf import QuadrotorModelConfig
from testbed.harness.plants.quadrotor_mujoco import MujocoQuadrotor

pytestmark = pytest.mark.skipif(quadrotor_native.library() is None, reason="no C compiler: the Python path runs")

LOAD = QuadrotorParams(slung_load=SlungLoadParams(hook_offset=(0.01, -0.02, -0.05)))


def _random_state(plant: MujocoQuadrotor, rng) -> np.ndarray:
    x = plant.hover_state()
    x[0:3] += rng.normal(0, 0.5, 3)
    x[3:6] = rng.normal(0, 3, 3)
    q = rng.normal(0, 1, 4)
    x[6:10] = q / np.linalg.norm(q)
    x[10:13] = rng.normal(0, 4, 3)
    x[13:17] = rng.uniform(0, 2300, 4)
    if x.size == 23:  # payload around the hook, sometimes slack, sometimes taut
        x[17:20] = x[0:3] + rng.normal(0, 1, 3) * np.array([0.4, 0.4, 1.1]) - np.array([0, 0, 0.3])
        x[20:23] = rng.normal(0, 2, 3)
    return x


PULSES = Wrench(force=OneMinusCosPulse(2.0, (1.0, 0.0, -1.0), 0.5, 3.0), torque=OneMinusCosPulse(0.1, (1, 1, 0)))


@pytest.mark.parametrize(
    "params, config, wrench",
    [
        (LOAD, QuadrotorModelConfig(slung_load=True), None),
        (QuadrotorParams(), QuadrotorModelConfig(), None),
        (QuadrotorParams(), QuadrotorModelConfig(drag=False), None),
        (QuadrotorParams(), QuadrotorModelConfig(rotor_bodies=False), None),
        (QuadrotorParams(), QuadrotorModelConfig(), PULSES),
        (LOAD, QuadrotorModelConfig(slung_load=True), Wrench(torque=Constant((0.01, -0.02, 0.03)))),
    ],
)
def test_compiled_forces_equal_the_casadi_laws(params, config, wrench):
    plant = MujocoQuadrotor(params, config) if wrench is None else MujocoQuadrotor(params, config, disturbance=wrench)
    try:
        assert plant._native is not None
        rng = np.random.default_rng(7)
        m, d = plant.model, plant.data
        taut = 0
        for _ in range(200):
            plant.set_state(_random_state(plant, rng), time=rng.uniform(-1.0, 6.0))
            mujoco.mj_fwdPosition(m, d)
            mujoco.mj_fwdVelocity(m, d)  # the native handler runs here (the callback)
            native = d.qfrc_passive.copy()
            tension = plant._native.tension
            mujoco.set_mjcb_passive(None)
            mujoco.mj_fwdVelocity(m, d)  # MuJoCo's own passive forces only
            own = d.qfrc_passive.copy()
            plant._law_forces(m, d)  # the casadi laws on top
            if wrench is not None:
                f, tau = wrench(d.time)
                d.qfrc_passive[0:6] += np.r_[f, tau]
            mujoco_callbacks._install()
            np.testing.assert_allclose(d.qfrc_passive - own, native - own, rtol=1e-12, atol=1e-10)
            if config.slung_load:
                assert plant.cable_tension == pytest.approx(tension, rel=1e-12, abs=1e-12)
                taut += tension > 0
        assert not config.slung_load or 20 < taut < 180
    finally:
        plant.close()


def _flight(plant, steps=600):
    plant.reset()
    p = plant.params
    hover = p.hover_rotor_speed * np.sqrt(1.0 + p.slung_load.mass / p.mass)  # with the payload
    up, down = Command(np.full(4, 1.06 * hover)), Command(np.full(4, 0.95 * hover))
    states, logs = [], []
    for k in range(steps):
        plant.step(up if k % 100 < 50 else down)
        states.append(plant.state)
        logs.append(tuple(plant.log_extras().values()))
    return np.array(states), np.array(logs)


def test_flights_agree_with_both_plants_in_one_process(monkeypatch):
    """A native plant and one on the casadi laws side by side: the Python dispatcher runs, and hands
    the native plant to the C force model; the flights agree to the growth of rounding."""
    config, params = QuadrotorModelConfig(slung_load=True), QuadrotorParams()
    native = MujocoQuadrotor(params, config)
    monkeypatch.setenv("TESTBED_NATIVE_PLANT", "0")
    law = MujocoQuadrotor(params, config)
    try:
        assert native._native is not None and law._compiled is None
        assert mujoco.get_mjcb_passive() is mujoco_callbacks._dispatch
        a, b = _flight(native), _flight(law)
        assert (a[1][:, 1] > 0).all()  # taut throughout (slack states: the forces test above)
        np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(a[1], b[1], rtol=1e-9, atol=1e-9)
    finally:
        law.close()
    # only native plants left: MuJoCo calls the C dispatcher itself
    assert mujoco.get_mjcb_passive() is quadrotor_native.dispatch_callback()
    c = _flight(native)
    np.testing.assert_array_equal(c[0], a[0])
    native.close()
    assert mujoco.get_mjcb_passive() is None


def test_extended_or_disturbed_plants_keep_the_python_handler_over_the_c():
    """A subclass or a disturbance the C does not know keeps the Python handler, which still runs
    the C for the rest: the same forces as the plain plant plus the extra."""

    class Extended(MujocoQuadrotor):
        def _passive(self, m, d):
            super()._passive(m, d)

    push = Wrench(force=lambda t: np.array([np.sin(t), 0.0, 0.0]))
    plain, extended, pushed = MujocoQuadrotor(), Extended(), MujocoQuadrotor(disturbance=push)
    try:
        rng = np.random.default_rng(3)
        for plant in (extended, pushed):
            assert plant._native is None and plant._compiled is not None
        for _ in range(20):
            x, t = _random_state(plain, rng), rng.uniform(0.0, 5.0)
            frc = []
            for plant in (plain, extended, pushed):
                plant.set_state(x, time=t)
                mujoco.mj_forward(plant.model, plant.data)
                frc.append(plant.data.qfrc_passive.copy())
            np.testing.assert_array_equal(frc[1], frc[0])
            np.testing.assert_allclose(frc[2] - frc[0], np.r_[np.sin(t), np.zeros(plain.model.nv - 1)], atol=1e-12)
    finally:
        for plant in (plain, extended, pushed):
            plant.close()
    plant = MujocoQuadrotor()
    try:
        assert plant._native is not None
        plant.disturbance = Wrench(force=lambda t: np.array([1.0, 0.0, 0.0]))  # set later: Python
        assert plant._native is None and mujoco.get_mjcb_passive() is mujoco_callbacks._dispatch
        plant.disturbance = Wrench(force=Constant((1.0, 0.0, 0.0)))  # a known one: compiled again
        assert plant._native is not None and mujoco.get_mjcb_passive() is quadrotor_native.dispatch_callback()
    finally:
        plant.close()


def test_table8_item_agrees(monkeypatch):
    """A Table VIII item (1 - cos force and torque pulses), 2 s of it, on the compiled force model and
    on the casadi laws: the closed loop keeps their rounding-level difference small."""
    from testbed.app.controller_registry import make_controller
    from testbed.app.thesis.reproduce import table_items
    from testbed.harness.runner import run_scenario
    from testbed.harness.scenarios import get_scenario
    from testbed.harness.scenarios.overrides import apply_overrides

    it = next(i for i in table_items("table8") if i.params and i.params[0][0] == "disturbance.force")
    sc = dataclasses.replace(apply_overrides(get_scenario(it.scenario), it.params), duration=2.0)
    plant, *_ = sc.build("mujoco", seed=0)
    assert plant._native is not None
    plant.close()
    a = run_scenario(sc, make_controller(it.controller, sc), plant="mujoco", seed=0)
    monkeypatch.setenv("TESTBED_NATIVE_PLANT", "0")
    b = run_scenario(sc, make_controller(it.controller, sc), plant="mujoco", seed=0)
    np.testing.assert_allclose(a.series["state"], b.series["state"], rtol=0, atol=1e-6)
    assert a.metrics["avg_position_error"] == pytest.approx(b.metrics["avg_position_error"], rel=1e-6)


def test_run_results_agree_on_race1_slung_load(monkeypatch):
    from testbed.app.controller_registry import make_controller
    from testbed.harness.runner import run_scenario
    from testbed.harness.scenarios import get_scenario

    sc = dataclasses.replace(get_scenario("race1_slung_load"), duration=2.0)
    a = run_scenario(sc, make_controller("loosely-coupled", sc), plant="mujoco", seed=0)
    monkeypatch.setenv("TESTBED_NATIVE_PLANT", "0")
    b = run_scenario(sc, make_controller("loosely-coupled", sc), plant="mujoco", seed=0)
    np.testing.assert_allclose(a.series["state"], b.series["state"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(a.series["cable_tension"], b.series["cable_tension"], rtol=0, atol=1e-4)
