"""The quadrotor's drag on the airspeed v - w (docs/MODEL.md#wind): MuJoCo plant (compiled and
Python force model), analytic twin and the exact (DOP853) solution under the same wind field."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from testbed.core import Command
from testbed.core.quadrotor_model import QuadFeatures
from testbed.core.quadrotor_params import QuadrotorParams
from testbed.core.rotations import quat_from_axis_angle, quat_to_matrix
from testbed.core.wind import OneMinusCosGust, Sinusoid, WindField, WindSettings, wind_field
from testbed.harness.plants import quadrotor_native
from testbed.harness.plants.quadrotor_analytic import AnalyticQuadrotor, integrate_high_accuracy
from testbed.harness.plants.quadrotor_mjcf import QuadrotorModelConfig
from testbed.harness.plants.quadrotor_mujoco import MujocoQuadrotor
from testbed.harness.scenarios import get_scenario
from testbed.harness.scenarios.overrides import apply_overrides

P = QuadrotorParams()
DETERMINISTIC = WindSettings(
    mean=(3.0, -1.5, 0.4),
    sine=Sinusoid((1.0, 0.5, 0.0), frequency=1.3),
    gust=OneMinusCosGust((0.0, 2.5, -1.0), start=0.3, duration=0.8),
)


def _drag_law(v_air_inertial, R):
    vb = R.T @ v_air_inertial
    kdx, kdy, kdz = P.drag_coeffs
    f = np.array([-kdx * vb[0], -kdy * vb[1], -kdz * vb[2] + P.drag_quadratic * (vb[0] ** 2 + vb[1] ** 2)])
    return f  # body frame [N]


@pytest.mark.parametrize("native", [True, False])
def test_still_vehicle_in_constant_wind_feels_the_drag_of_airspeed_minus_w(native, plants, monkeypatch):
    """Held still (v = 0, rotors off) in a constant wind W the only non-gravity force is the drag law at
    airspeed -W; the accelerometer reads it (MuJoCo, compiled and Python handlers, and the twin)."""
    if not native:
        monkeypatch.setenv("TESTBED_NATIVE_PLANT", "0")
    elif quadrotor_native.library() is None:
        pytest.skip("no C compiler")
    W = np.array([4.0, -2.0, 1.0])
    field = WindField(np.tile(W, (4, 1)), 1.0)
    plant = MujocoQuadrotor(P, QuadrotorModelConfig(), wind=field)
    plants.append(plant)
    assert (plant._native is not None) is native
    x = plant.hover_state()
    q = quat_from_axis_angle([0.3, -0.5, 0.8], 0.7)
    x[3:6], x[6:10], x[13:17] = 0.0, q, 0.0
    plant.reset(x)
    R = quat_to_matrix(q)
    expected = _drag_law(-W, R)
    assert np.linalg.norm(expected) > 0.5  # a force worth measuring
    np.testing.assert_allclose(plant.read_sensors()["accelerometer"] * P.mass, expected, rtol=1e-10, atol=1e-12)
    twin = AnalyticQuadrotor(P, QuadFeatures(rotor_gyro=False), wind=field)
    twin.reset(x)
    np.testing.assert_allclose(twin.read_sensors()["accelerometer"] * P.mass, expected, rtol=1e-10, atol=1e-12)
    # moving with the wind: no drag at all
    x[3:6] = W
    plant.reset(x)
    np.testing.assert_allclose(plant.read_sensors()["accelerometer"], 0.0, atol=1e-12)


def _chirp(n, dt, hover):
    t = np.arange(n) * dt
    wobble = 0.06 * np.sin(2 * np.pi * (0.5 + 2.0 * t)[:, None] * t[:, None] * np.array([1.0, 1.3, 0.7, 1.1]))
    return hover * (1.0 + wobble)


def _fly(plant, x0, commands):
    plant.reset(x0)
    states = [plant.state]
    for w in commands:
        plant.step(Command(w))
        states.append(plant.state)
    return np.array(states)


def test_mujoco_and_twin_agree_under_a_deterministic_wind_to_integrator_accuracy(plants):
    """As tests/test_quadrotor_plant.py's still-air check: both integrate the same ODE with RK4 at the same
    stage times, so they agree to round-off (1e-9); each is within RK4's error (1e-6) of DOP853."""
    dt, duration = 0.002, 2.0
    field = wind_field(DETERMINISTIC, duration)
    features = QuadFeatures(rotor_gyro=False, drag=True)
    mj = MujocoQuadrotor(P, QuadrotorModelConfig(rotor_bodies=False, timestep=dt), wind=field)
    plants.append(mj)
    x0 = mj.hover_state()
    commands = _chirp(int(duration / dt), dt, x0[13:17])
    xs_mj = _fly(mj, x0, commands)
    xs_twin = _fly(AnalyticQuadrotor(P, features, dt=dt, wind=field), x0, commands)
    np.testing.assert_allclose(xs_mj[:, :13], xs_twin[:, :13], rtol=0, atol=1e-9)
    exact = integrate_high_accuracy(P, features, x0, commands, dt=dt, wind=field, rtol=1e-11, atol=1e-11)
    assert np.abs(xs_mj[:, :13] - exact[:, :13]).max() < 1e-6
    still = _fly(AnalyticQuadrotor(P, features, dt=dt), x0, commands)
    assert np.abs(still[-1, 0:3] - xs_twin[-1, 0:3]).max() > 0.05  # the wind really moves it


@pytest.mark.skipif(quadrotor_native.library() is None, reason="no C compiler: the Python path runs")
def test_compiled_force_model_and_the_casadi_laws_agree_in_turbulence(plants, monkeypatch):
    """The C reads the wind's samples with its own interpolation, the casadi laws the WindField: the
    flights agree to rounding (a drag on the ground speed in either would move them by ~1e-3 m)."""
    field = wind_field(WindSettings(turbulence="severe", seed=5, mean=(2.0, 0.0, 0.0)), 1.0)
    config = QuadrotorModelConfig()
    native = MujocoQuadrotor(P, config, wind=field)
    monkeypatch.setenv("TESTBED_NATIVE_PLANT", "0")
    python = MujocoQuadrotor(P, config, wind=field)
    plants += [native, python]
    assert native._native is not None and python._compiled is None
    x0 = native.hover_state()
    commands = _chirp(400, native.dt, x0[13:17])
    np.testing.assert_allclose(_fly(native, x0, commands), _fly(python, x0, commands), rtol=1e-12, atol=1e-10)


def test_wind_is_a_scenario_setting_logged_and_reproducible():
    """``--set wind.turbulence=moderate --set wind.seed=3``: the plant gets the field, the config records
    it, a pickled scenario (what pool and Ray workers receive) builds the same field, the log has it."""
    from testbed.app.controller_registry import make_controller
    from testbed.harness.runner import run_scenario

    base = get_scenario("hover_offset").with_(duration=0.4)
    scenario = apply_overrides(base, [("wind.turbulence", "moderate"), ("wind.seed", 3), ("wind.mean", (1, 0, 0))])
    assert scenario.wind == WindSettings(turbulence="moderate", seed=3, mean=(1.0, 0.0, 0.0))
    assert "moderate" in scenario.config()["wind"] and "wind" not in base.config()
    plant = scenario.build("mujoco")[0]
    again = pickle.loads(pickle.dumps(scenario)).build("analytic")[0]
    np.testing.assert_array_equal(plant.wind.samples, again.wind.samples)
    plant.close()
    result = run_scenario(scenario, make_controller("pd", scenario))
    t = np.asarray(result.series["time"])
    logged = np.column_stack([result.series[f"wind_{a}"] for a in "xyz"])
    np.testing.assert_allclose(logged, plant.wind.at(t), rtol=0, atol=1e-12)
    assert np.std(logged[:, 0]) > 0.01


def test_wind_settings_are_checked_with_a_one_line_error():
    from testbed.core import TestbedError
    from testbed.harness.scenarios.overrides import valid_override_names

    base = get_scenario("hover_offset")
    assert {"wind.turbulence", "wind.seed", "wind.gust.amplitude"} <= set(valid_override_names(base))
    with pytest.raises(TestbedError, match="unknown parameter 'wind.speed': WindSettings has mean"):
        apply_overrides(base, [("wind.speed", 3.0)])
    with pytest.raises(TestbedError, match="wind.turbulence must be one of"):
        apply_overrides(base, [("wind.turbulence", "gale")])
    both = apply_overrides(base, [("wind.mean", (1, 0, 0)), ("faults", "rotor_thrust:rotor=1,fraction=0.7,onset=2")])
    with pytest.raises(TestbedError, match="wind and faults in one run are not wired yet"):
        both.build("mujoco")


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["process", "ray"])
def test_turbulent_runs_are_the_same_in_a_worker(backend, tmp_path):
    """The field is drawn from (settings, seed) where the plant is built: a process-pool or Ray worker
    flies the same wind, and the same flight, bit for bit, as this process."""
    if backend == "ray":
        pytest.importorskip("ray", reason="Ray is an optional extra: pip install '.[ray]'")
    from testbed.app.runs.sweep import item, run_item, run_sweep

    items = [
        item("hover_offset", "pd", duration=0.5, wind__turbulence="severe", wind__seed=s, wind__mean=(2.0, 0.0, 0.0))
        for s in (3, 4)
    ]
    store = run_sweep(items, tmp_path / backend, backend=backend, workers=2, progress=False)
    for it in items:
        here, there = run_item(it).series, store.load(it).series
        for key in ("wind_x", "wind_y", "wind_z", "state"):
            np.testing.assert_array_equal(here[key], there[key])
    assert not np.array_equal(store.load(items[0]).series["wind_x"], store.load(items[1]).series["wind_x"])
