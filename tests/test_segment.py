"""The loop's compiled segment (testbed/harness/segment.py) against the Python loop it stands in for:
the same flights, series by series, to the bit, and the runs it must leave to Python.

Which wrong segment each test catches: a step of the schedule out of order or missed (a sensor
sample, a held call, a log row, the plant's command check), a state of a Python object not
brought up to date after a segment (the cascade's call count, the residues' windows, the filter's
state, the plant's command), an exit at the wrong stage (the divergence check, the saturated
allocation the Python call must do), and a run flown compiled that must not be."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from testbed.app.controller_registry import make_controller
from testbed.harness import runner
from testbed.harness.scenarios import get_scenario
from testbed.harness.scenarios.overrides import apply_overrides

pytest.importorskip("numba")


def _fly(scenario, controller: str, monkeypatch, *, compiled: bool, duration: float | None = None):
    """(the result, the physics steps the segment ran) of ``scenario`` flown by ``controller``."""
    from testbed.harness import segment

    monkeypatch.setenv("TESTBED_COMPILED_SEGMENT", "1" if compiled else "0")
    if duration is not None:
        scenario = dataclasses.replace(scenario, duration=duration)
    steps = []
    run = segment.Segment.run

    def counted(self, k, *args, **kwargs):
        out = run(self, k, *args, **kwargs)
        steps.append(out[0] - k)
        return out

    monkeypatch.setattr(segment.Segment, "run", counted)
    result = runner.run_scenario(scenario, make_controller(controller, scenario), plant="mujoco", seed=3)
    return result, sum(steps)


def _same_series(a, b) -> list[str]:
    """The names of the series that differ (timings aside)."""
    timing = ("solve_time", "qp_retry_time")
    differ = sorted(set(a.series) ^ set(b.series))
    for key in set(a.series) & set(b.series):
        if any(t in key for t in timing):
            continue
        x, y = np.asarray(a.series[key]), np.asarray(b.series[key])
        same = x.shape == y.shape and (
            np.array_equal(x, y, equal_nan=True) if x.dtype.kind == "f" else np.array_equal(x, y)
        )
        if not same:
            differ.append(key)
    return differ


@pytest.mark.parametrize(
    "name, controller, overrides, duration",
    [
        ("race1", "tightly-coupled", {}, 3.0),
        ("race1", "loosely-coupled", {}, 3.0),
        # a large force: the allocation's saturated path, the Python call, between compiled steps
        ("ellipse_h_n1_v10_a20", "tightly-coupled", {"disturbance.force": 15.0}, 8.0),
        ("ellipse_h_n1_v10_a20", "loosely-coupled", {"disturbance.torque": 0.3}, 6.0),
    ],
)
def test_the_segment_flies_the_python_loops_bits(name, controller, overrides, duration, monkeypatch):
    scenario = apply_overrides(get_scenario(name), overrides.items())
    python, none = _fly(scenario, controller, monkeypatch, compiled=False, duration=duration)
    compiled, steps = _fly(scenario, controller, monkeypatch, compiled=True, duration=duration)
    assert none == 0 and steps > 0.7 * duration / 0.002  # four steps in five between NMPC solves
    assert (compiled.status, compiled.reason) == (python.status, python.reason)
    assert _same_series(python, compiled) == []
    assert compiled.metrics["avg_position_error"] == python.metrics["avg_position_error"]


def test_saturated_samples_are_the_python_calls_and_keep_the_bits(monkeypatch):
    """The force of the third case above drives the allocation onto its bounds: those samples leave
    the segment (its tick hands them back with the state as it was) and the flight keeps the bits."""
    scenario = apply_overrides(get_scenario("ellipse_h_n1_v10_a20"), [("disturbance.force", 15.0)])
    result, _ = _fly(scenario, "tightly-coupled", monkeypatch, compiled=True, duration=8.0)
    assert np.nansum(result.series["ctrl_alloc_saturated"]) > 0


def test_a_divergence_inside_a_segment_ends_the_run_as_the_python_loop_does(monkeypatch):
    """A divergence distance the flight crosses: the segment hands the check to Python near it,
    so the run ends at the same step with the same reason."""
    scenario = dataclasses.replace(get_scenario("race1"), divergence_distance=0.05)
    python, _ = _fly(scenario, "tightly-coupled", monkeypatch, compiled=False, duration=6.0)
    compiled, steps = _fly(scenario, "tightly-coupled", monkeypatch, compiled=True, duration=6.0)
    assert python.status.name == "OFF_REFERENCE" and steps > 0
    assert (compiled.status, compiled.reason) == (python.status, python.reason)
    assert _same_series(python, compiled) == []


def test_runs_the_segment_cannot_fly_stay_on_the_python_loop(monkeypatch):
    """Noise (drawn by the suite's generator, channel by channel), the slung load's cable log and
    the NMPC alone (no compiled tick) keep every step in Python."""
    from testbed.harness.plants.quadrotor_sensors import quadrotor_sensors

    noisy = dataclasses.replace(get_scenario("race1"), sensors=quadrotor_sensors(noise=True))
    for scenario, controller in ((noisy, "tightly-coupled"), (get_scenario("race3_slung_load"), "tightly-coupled"),
                                 (get_scenario("race1"), "nmpc")):  # fmt: skip
        _, steps = _fly(scenario, controller, monkeypatch, compiled=True, duration=0.5)
        assert steps == 0, (scenario.name, controller)
