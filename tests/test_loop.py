"""The multi-rate loop, exit statuses and reproducibility, on both quadrotor plants."""

import numpy as np
import pytest
from scipy import signal

from controllers.base import HoverReference
from controllers.pd_position import PDPositionController
from testbed.core import Command, ExitStatus, TestbedError
from testbed.harness.disturbances import Constant, Wrench
from testbed.harness.loop import RunSpec, simulate
from testbed.harness.plants.quadrotor_analytic import AnalyticQuadrotor
from testbed.harness.plants.quadrotor_mjcf import QuadrotorModelConfig
from testbed.harness.plants.quadrotor_mujoco import MujocoQuadrotor
from testbed.harness.plants.quadrotor_sensors import quadrotor_sensors
from testbed.harness.results import RunResult
from testbed.harness.sensors import SensorSuite


def _run(plant, *, seed=0, duration=1.0, noise=False, controller=None, x0=None):
    suite = SensorSuite(quadrotor_sensors(noise=noise), physics_dt=plant.dt, rng=np.random.default_rng(seed))
    controller = controller or PDPositionController()
    if x0 is None:
        x0 = plant.hover_state()
        x0[0] += 0.5
    return simulate(plant, suite, controller, HoverReference(), RunSpec(duration=duration, seed=seed), initial_state=x0)


@pytest.mark.parametrize("make", [lambda: MujocoQuadrotor(), lambda: AnalyticQuadrotor()])
def test_pd_controller_brings_the_vehicle_to_hover(make):
    result = _run(make(), duration=4.0)
    assert result.status is ExitStatus.FINISHED
    final = result.series["state"][-1]
    assert np.linalg.norm(final[0:3] - [0, 0, 2.0]) < 0.01
    assert len(result.series["time"]) == 2001


def test_same_seed_is_bit_identical_and_another_seed_is_not():
    a, b, c = (_run(MujocoQuadrotor(), seed=s, noise=True) for s in (7, 7, 8))
    for key in ("state", "command", "filt_gyro"):
        np.testing.assert_array_equal(a.series[key], b.series[key])
    assert not np.array_equal(a.series["state"], c.series["state"])


def test_noise_free_filtered_measurements_are_the_true_signals_through_the_filter():
    result = _run(MujocoQuadrotor(), duration=1.0)
    s = result.series
    step_of_sample = np.rint(s["meas_time"] / 0.002).astype(int)
    true_position = s["state"][step_of_sample, 0:3]
    np.testing.assert_allclose(s["meas_position"], true_position, atol=1e-12)
    sos = signal.butter(2, 30.0, fs=250.0, output="sos")
    for channel in ("position", "gyro", "accelerometer", "rotor_speed"):
        raw = s[f"meas_{channel}"]
        zi = signal.sosfilt_zi(sos)[:, :, None] * raw[0][None, None, :]
        expected, _ = signal.sosfilt(sos, raw, axis=0, zi=zi)
        np.testing.assert_allclose(s[f"filt_{channel}"], expected, atol=1e-9)


def test_controller_period_that_does_not_fit_is_refused_before_simulating():
    with pytest.raises(TestbedError, match="not the physics rate"):
        _run(MujocoQuadrotor(), controller=PDPositionController(period=0.003))


class _NaNAfter:
    name = "nan-after"
    period = 0.004

    def __init__(self, t_bad, values=None):
        self.t_bad, self.values = t_bad, values
        self.inner = PDPositionController()

    def reset(self, **kw):
        pass

    def compute(self, t, m, ref):
        if t >= self.t_bad:
            if self.values is None:
                raise RuntimeError("boom")
            return Command(np.asarray(self.values, float))
        return self.inner.compute(t, m, ref)


@pytest.mark.parametrize(
    "values, match",
    [([np.nan, 1000, 1000, 1000], "not finite"), ([1000, 1000, 9999, 1000], "outside"), (None, "RuntimeError: boom")],
)
def test_bad_commands_and_controller_errors_end_the_run_keeping_the_data(values, match):
    result = _run(MujocoQuadrotor(), controller=_NaNAfter(0.5, values))
    assert result.status is ExitStatus.CONTROLLER_ERROR
    assert match in result.reason
    assert result.series["time"][-1] == pytest.approx(0.5 - (0.002 if values is None else 0.0))
    assert np.isfinite(result.series["state"]).all()


def test_diverging_simulation_ends_with_a_typed_status():
    plant = MujocoQuadrotor(disturbance=Wrench(torque=Constant((5.0, 0.0, 0.0))))  # spins up, falls
    result = _run(plant, duration=5.0)
    assert result.status in (ExitStatus.CRASHED, ExitStatus.DIVERGED)
    assert result.series["time"][-1] < 5.0


def test_result_round_trips_with_metadata(tmp_path):
    result = _run(MujocoQuadrotor(config=QuadrotorModelConfig(slung_load=True)), duration=0.2)
    path = result.save(tmp_path / "run")
    loaded = RunResult.load(path)
    assert loaded.status is result.status and loaded.seed == result.seed
    for key, value in result.series.items():
        np.testing.assert_array_equal(loaded.series[key], value)
    assert set(loaded.metadata["versions"]) >= {"mujoco", "casadi", "numpy"}
    assert loaded.metadata["git_commit"]
    assert "cable_tension" in loaded.series
    with pytest.raises(TestbedError, match="does not exist"):
        result.save(tmp_path / "missing" / "run")


def test_a_controller_that_fails_on_its_first_call_ends_the_run_with_a_typed_status():
    """Nothing logged yet: still a RunResult with CONTROLLER_ERROR, not an exception."""
    from testbed.core import ExitStatus
    from testbed.harness.runner import run_scenario
    from testbed.harness.scenarios import get_scenario

    class Broken:
        name, period = "broken", 0.004

        def reset(self, **_):
            pass

        def compute(self, t, measurement, reference):
            raise RuntimeError("broken on purpose")

    result = run_scenario(get_scenario("hover_offset").with_(duration=0.2), Broken())
    assert result.status is ExitStatus.CONTROLLER_ERROR and "broken on purpose" in result.reason
    assert result.metrics["simulated_time"] == 0.0 and len(result.series["time"]) == 0


class _FreezeProbe:
    """PD control that records how many objects the cyclic collector had frozen at each call."""

    def __init__(self, fail_at: float | None = None):
        self.inner, self.fail_at, self.frozen = PDPositionController(), fail_at, []
        self.name, self.period = self.inner.name, self.inner.period

    def reset(self, **kwargs):
        self.inner.reset(**kwargs)

    def compute(self, t, m, ref):
        import gc

        self.frozen.append(gc.get_freeze_count())
        if self.fail_at is not None and t >= self.fail_at:
            raise RuntimeError("boom")
        return self.inner.compute(t, m, ref)


@pytest.mark.parametrize("fail_at", [None, 0.1])
def test_the_loop_freezes_the_set_up_for_the_collector_and_lets_go_after(fail_at):
    """The set-up's objects are frozen while the loop runs (its collections skip them) and
    unfrozen when it ends, finished or not, so a sweep's worker keeps nothing of earlier runs."""
    import gc

    gc.unfreeze()
    probe = _FreezeProbe(fail_at)
    result = _run(MujocoQuadrotor(), controller=probe, duration=0.2)
    assert result.status is (ExitStatus.FINISHED if fail_at is None else ExitStatus.CONTROLLER_ERROR)
    assert min(probe.frozen) > 1000  # the imported packages at least
    assert gc.get_freeze_count() == 0
