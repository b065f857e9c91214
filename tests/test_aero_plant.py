"""The rotor aerodynamics in the plants (docs/MODEL.md#rotor-aerodynamics): MuJoCo against the analytic twin
with each term on, the default plant's forces unchanged, the take-off scenario and the ``aero.*`` settings."""

from __future__ import annotations

import numpy as np
import pytest

from testbed.app.fidelity.quadrotor import SEQUENCES, roll_out
from testbed.core import TestbedError
from testbed.core.quadrotor_model import QuadFeatures
from testbed.core.quadrotor_params import GRAVITY, QuadrotorParams
from testbed.core.rotations import quat_from_axis_angle
from testbed.core.rotor_aero import RotorAeroConfig, ground_effect_ratio
from testbed.core.wind import OneMinusCosGust, Sinusoid, WindSettings, wind_field
from testbed.harness.plants import quadrotor_native
from testbed.harness.plants.quadrotor_analytic import AnalyticQuadrotor, integrate_high_accuracy
from testbed.harness.plants.quadrotor_mjcf import QuadrotorModelConfig
from testbed.harness.plants.quadrotor_mujoco import MujocoQuadrotor
from testbed.harness.scenarios import get_scenario
from testbed.harness.scenarios.overrides import apply_overrides, valid_override_names

P = QuadrotorParams()
DT = 0.002
WIND = WindSettings(
    mean=(3.0, -1.5, 0.4),
    sine=Sinusoid((1.0, 0.5, 0.0), frequency=1.3),
    gust=OneMinusCosGust((0.0, 2.5, -1.0), start=0.1, duration=0.3),
)
TERMS = ("h_force", "flapping", "translational_lift", "parasitic_drag", "ground_effect")


def _start(plant):
    """Low (z = 0.1 m: ground effect 1.04), moving, rotating, so that every term acts."""
    x0 = plant.hover_state(position=(0.0, 0.0, 0.1))
    x0[3:6], x0[10:13] = (2.0, -1.0, 0.3), (0.5, -0.3, 0.2)
    return x0


def _chirp(n, hover):
    """The fidelity report's chirp: roll and pitch from 0.5 to 8.5 Hz about the hover speed [rad/s]."""
    return np.array([SEQUENCES["chirp"](k * DT, hover[0]) for k in range(n)])


@pytest.mark.parametrize("term", [*TERMS, "all"])
def test_mujoco_and_twin_agree_with_each_term_on_in_wind(term, plants):
    """Both integrate the same law with RK4 at the same stage times (the wind at those times): they agree to
    round-off, 1e-9, as tests/test_quadrotor_plant.py's still-air check; and the term really moves the vehicle."""
    aero = RotorAeroConfig.all_on() if term == "all" else RotorAeroConfig(**{term: True})
    field = wind_field(WIND, 0.5)
    config = QuadrotorModelConfig(rotor_bodies=False, timestep=DT, crash_height=None, rotor_aero=aero)
    mj = MujocoQuadrotor(P, config, wind=field)
    plants.append(mj)
    assert mj._native is None  # the compiled force model has no aerodynamics: the Python handler runs
    x0 = _start(mj)
    commands = _chirp(200, x0[13:17])
    xs_mj = roll_out(mj, x0, commands)
    twin = AnalyticQuadrotor(P, config.features(), dt=DT, wind=field, crash_height=None)
    xs_twin = roll_out(twin, x0, commands)
    np.testing.assert_allclose(xs_mj[:, :13], xs_twin[:, :13], rtol=0, atol=1e-9)
    without = roll_out(
        AnalyticQuadrotor(P, QuadFeatures(rotor_gyro=False), dt=DT, wind=field, crash_height=None), x0, commands
    )
    assert np.abs(without[:, :13] - xs_twin[:, :13]).max() > 1e-5


def test_high_fidelity_plant_runs_the_law_with_its_spinning_rotors(plants):
    """The rotor-body model: the same law, the G2/G3 torques from MuJoCo's rotor bodies; against the twin
    with the rotor terms it stays as close as the still-air model does (tests/test_quadrotor_plant.py)."""
    field = wind_field(WIND, 0.5)
    config = QuadrotorModelConfig(timestep=DT, crash_height=None, rotor_aero=RotorAeroConfig.all_on())
    mj = MujocoQuadrotor(P, config, wind=field)
    plants.append(mj)
    x0 = _start(mj)
    commands = _chirp(200, x0[13:17])
    xs_mj = roll_out(mj, x0, commands)
    assert mj.data.warning.number.sum() == 0
    err = {}
    for aero in (RotorAeroConfig(), RotorAeroConfig.all_on()):
        twin = AnalyticQuadrotor(P, QuadFeatures(rotor_aero=aero), dt=DT, wind=field, crash_height=None)
        err[aero.any] = np.abs(roll_out(twin, x0, commands)[:, :13] - xs_mj[:, :13]).max()
    assert err[True] < 1e-3 < err[False]


def test_default_plant_forces_agree_on_both_sources(plants, monkeypatch, rng):
    """Aero off (the default, or a config with every term off) the plant runs the compiled force model where
    a C compiler is found, and the casadi law with every term off gives the same generalised forces to
    rounding (the law's "all off equals G1 c_t ω² plus Sun et al.'s drag" claim, in a wind)."""
    if quadrotor_native.library() is None:
        pytest.skip("no C compiler: nothing compiled to compare the Python handler with")
    field = wind_field(WindSettings(turbulence="moderate", seed=2, mean=(2.0, 1.0, 0.0)), 1.0)
    for config in (QuadrotorModelConfig(), QuadrotorModelConfig(rotor_bodies=False, rotor_aero=RotorAeroConfig())):
        native = MujocoQuadrotor(P, config, wind=field)
        monkeypatch.setenv("TESTBED_NATIVE_PLANT", "0")
        python = MujocoQuadrotor(P, config, wind=field)
        monkeypatch.delenv("TESTBED_NATIVE_PLANT")
        plants += [native, python]
        assert not native._aero_on and native._native is not None and python._compiled is None
        for _ in range(4):
            x = native.hover_state()
            x[3:6], x[6:10] = rng.normal(0, 5, 3), quat_from_axis_angle(rng.standard_normal(3), rng.uniform(0, 2))
            x[10:13], x[13:17] = rng.normal(0, 2, 3), rng.uniform(600, 2000, 4)
            time = float(rng.uniform(0, 1))
            for plant in (native, python):
                plant.set_state(x, time=time)
            np.testing.assert_allclose(native.data.qfrc_passive, python.data.qfrc_passive, rtol=1e-12, atol=1e-10)


def test_takeoff_scenario_lifts_off_in_ground_effect():
    """The take-off reference starts 5 cm over the floor and ends hovering at 15 cm; its plant starts there
    with the hover rotor speeds, so the accelerometer reads g times the Cheeseman-Bennett ratio at 5 cm."""
    scenario = get_scenario("takeoff")
    assert scenario.model.rotor_aero == RotorAeroConfig(ground_effect=True)
    plant, _suite, reference, x0 = scenario.build("mujoco")
    try:
        assert reference.sample(0.0).position[2] == pytest.approx(0.05)
        assert reference.sample(scenario.duration).position[2] == pytest.approx(0.15)
        assert max(reference.sample(t).position[2] for t in np.arange(0, scenario.duration, 0.5)) == pytest.approx(1.0)
        plant.reset(x0)
        eta = ground_effect_ratio(0.05, P.rotor_aero.rotor_radius)
        assert eta > 1.1
        np.testing.assert_allclose(plant.read_sensors()["accelerometer"], [0, 0, GRAVITY * eta], rtol=1e-12, atol=1e-12)
    finally:
        plant.close()
    off = apply_overrides(scenario, [("aero.ground_effect", "false")])
    assert not off.model.rotor_aero.any and "rotor_aero" not in off.config()["model"]
    assert scenario.config()["model"]["rotor_aero"]["ground_effect"] is True


def test_aero_settings_reach_the_plant_and_bad_keys_are_named():
    scenario = apply_overrides(get_scenario("race1"), [("aero.h_force", "true"), ("aero.flapping", True)])
    assert scenario.model.rotor_aero == RotorAeroConfig(h_force=True, flapping=True)
    assert scenario.model.features().rotor_aero == scenario.model.rotor_aero
    assert "aero.ground_effect" in valid_override_names(scenario)
    assert get_scenario("race1").config() == apply_overrides(get_scenario("race1"), [("aero.all", False)]).config()
    coeff = apply_overrides(get_scenario("race1"), [("plant.rotor_aero.k_flap", 1e-6)])
    assert coeff.plant_params.rotor_aero.k_flap == 1e-6 and coeff.controller_params.rotor_aero.k_flap != 1e-6
    with pytest.raises(TestbedError, match=r"unknown setting 'aero.drag'; valid: aero.h_force"):
        apply_overrides(get_scenario("race1"), [("aero.drag", True)])


@pytest.mark.slow
def test_rk4_error_against_dop853_shrinks_16x_per_halved_step_with_every_term(plants):
    """Integrator accuracy with the law: both plants' RK4 against the exact (DOP853) solution, every term on,
    in the wind, from 10 cm: the error falls by at least ~2⁴ when the step is halved (8 s). More than 2⁴ here
    (measured 217x): the wind is linear between 1 ms samples, so a 2 ms step's midpoint stage sits on a kink
    that a 1 ms step never straddles."""
    aero = RotorAeroConfig.all_on()
    field = wind_field(WIND, 0.3)
    errors = {}
    for dt in (0.002, 0.001):
        config = QuadrotorModelConfig(rotor_bodies=False, timestep=dt, crash_height=None, rotor_aero=aero)
        mj = MujocoQuadrotor(P, config, wind=field)
        plants.append(mj)
        x0 = _start(mj)
        n = int(round(0.3 / dt))
        commands = np.array([SEQUENCES["chirp"](k * dt, x0[13]) for k in range(n)])
        xs = roll_out(mj, x0, commands)
        exact = integrate_high_accuracy(P, config.features(), x0, commands, dt=dt, wind=field, rtol=1e-12, atol=1e-12)
        errors[dt] = np.abs(xs[:, :13] - exact[:, :13]).max()
    assert errors[0.002] < 5e-6  # measured 1.5e-6
    assert errors[0.002] / errors[0.001] > 10.0
