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
from testbed.core import jit
from testbed.harness import runner
from testbed.harness.scenarios import get_scenario
from testbed.harness.scenarios.overrides import apply_overrides

pytest.importorskip("numba")
# the segment exists compiled only (under NUMBA_DISABLE_JIT or in a mutation run the loop is Python's)
pytestmark = pytest.mark.skipif(not jit.compiled(), reason="numba does not compile here")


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
    flown = make_controller(controller, scenario) if isinstance(controller, str) else controller
    result = runner.run_scenario(scenario, flown, plant="mujoco", seed=3)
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


@pytest.mark.parametrize("window", [0.03, 0.1], ids=["in the tick", "in Python"])
def test_the_residues_window_in_the_tick_or_in_python_keeps_the_bits(window, monkeypatch):
    """The tightly coupled cascade's residue window lives in the fused tick's workspace, where the
    compiled samples (in the segment, and after an NMPC solve) push into it, when it holds every
    sample it can span (0.03 s: 9 at 250 Hz); a longer one (0.1 s: 27) stays the Python object's
    own, fed after each segment. Both fly the Python loop's bits."""
    from controllers.cascade_config import CascadeConfig
    from controllers.quadrotor_cascade import TightlyCoupledController
    from controllers.tightening import TighteningConfig

    scenario = get_scenario("race1")
    config = CascadeConfig(tightening=TighteningConfig(window=window))
    flown = [TightlyCoupledController(scenario.controller_params, config) for _ in range(2)]
    in_tick = window == 0.03
    assert flown[0]._residues_in_tick is in_tick
    window_state = flown[0].tightener._windows._state
    assert np.shares_memory(window_state, flown[0].native.workspace) is in_tick
    python, _ = _fly(scenario, flown[0], monkeypatch, compiled=False, duration=3.0)
    compiled, steps = _fly(scenario, flown[1], monkeypatch, compiled=True, duration=3.0)
    assert steps > 0 and _same_series(python, compiled) == []
    assert flown[1].tightener._windows.maxima == flown[0].tightener._windows.maxima != [0.0, 0.0]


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


class _ScriptedController:
    """A controller with its own compiled tick (the contract of testbed/core/compiled_steps.py, not
    the cascade's): hover speeds, then at call ``bad_at`` the command ``bad``, held after; its
    Python ``compute`` runs the same tick function, so either loop flies the same commands."""

    name = "scripted"
    period = 0.002

    def __init__(self, hover: float, bad_at: int, bad: float) -> None:
        import numba

        def tick_fn(tick, t, measurement, command, row, workspace, parameters):
            if tick % 5 == 0:  # a "Python call" every fifth: the segment hands it back
                return 2 if workspace[3] > 0.0 else 1
            value = workspace[2] if tick >= workspace[1] else workspace[0]
            for i in range(4):
                command[i] = value
            row[0] = float(tick)
            row[1] = measurement[0]
            return 1

        self._fn = numba.njit(tick_fn)
        self._workspace = np.array([hover, float(bad_at), bad, 1.0])
        self._tick = 0
        self._command = None

    def reset(self, *, t0, measurement, reference) -> None:
        self._tick, self._command = 0, None

    def compute(self, t, measurement, reference):
        from testbed.core import Command

        stacked = np.concatenate(list(measurement.filtered.values()))
        command, row = np.zeros(4), np.zeros(2)
        self._workspace[3] = 0.0  # the Python call: no hand-back
        self._fn(self._tick, t, stacked, command, row, self._workspace, np.zeros(1, np.uint8))
        self._workspace[3] = 1.0
        self._tick += 1
        self._command = Command(command, {"tick": row[0], "ax": row[1]})
        return self._command

    def compiled_tick(self, channels):
        from testbed.core.compiled_steps import CompiledTick

        if next(iter(channels.values())).start != 0:
            return None
        return CompiledTick(self._fn, self._workspace, np.zeros(1, np.uint8), 2, self._prepare, self._finish)

    def _prepare(self) -> int:
        return self._tick

    def _finish(self, calls, times, rows):
        from testbed.core import Command

        self._tick += calls
        infos = [{"tick": float(row[0]), "ax": float(row[1])} for row in rows]
        for row, info in zip(rows, infos):
            self._command = Command(np.full(4, self._workspace[0 if row[0] < self._workspace[1] else 2]), info)
        return self._command, infos


@pytest.mark.parametrize(
    "bad, status",
    [
        (float("nan"), "CONTROLLER_ERROR"),  # refused by the plant's command check (inside a segment)
        (0.0, "CRASHED"),  # accepted (the lowest speed), and the vehicle falls to the floor
    ],
)
def test_a_controller_of_its_own_ends_the_run_where_the_python_loop_does(bad, status, monkeypatch):
    """The contract flown by a controller that is not the cascade: a command the plant refuses at
    call 37 (an odd call, so inside a segment) and a fall to the floor end both loops at the same
    step with the same status, reason and series."""
    scenario = dataclasses.replace(get_scenario("race1"), duration=2.0)
    p = scenario.plant_params
    bad = bad if bad != bad else max(bad, p.rotor_speed_min)  # NaN as it is; else the lowest speed
    python, _ = _fly(scenario, _ScriptedController(p.hover_rotor_speed, 37, bad), monkeypatch, compiled=False)
    compiled, steps = _fly(scenario, _ScriptedController(p.hover_rotor_speed, 37, bad), monkeypatch, compiled=True)
    assert python.status.name == status and steps > 30
    assert (compiled.status, compiled.reason) == (python.status, python.reason)
    assert _same_series(python, compiled) == []


@pytest.mark.parametrize(
    "plan",
    [
        [("d", 0), ("r", [2, 2]), ("d", 1), ("r", [5, 0]), ("d", 2)],  # rows 2 and 2: a held call
        [("r", [1]), ("d", 0), ("r", [3, 4, 4]), ("d", 1)],  # the rows first
    ],
)
def test_info_rows_give_the_columns_their_dicts_would(plan):
    """The info log with some updates as rows of a source (the segment's) against the same updates
    as dicts: every column to the bit, the keys in the same order, NaN and "" where an update lacks
    a key, booleans as floats, a key only the rows have placed after the dict keys of that update."""
    from testbed.harness.loop import _InfoLog

    rng = np.random.default_rng(0)
    table = rng.normal(size=(6, 5))

    def source(rows):
        return {"a": table[rows, 0], "v": table[rows, 1:4], "only_rows": table[rows, 4]}

    def as_dict(row):
        return {"a": float(table[row, 0]), "v": table[row, 1:4].copy(), "only_rows": float(table[row, 4])}

    dict_updates = [
        {"status": "ok", "a": 1.0, "v": np.ones(3), "flag": True},
        {"status": "fallback", "flag": False},
        {"a": 2.0},
    ]
    merged, reference = _InfoLog(), _InfoLog()
    t = 0.0
    for kind, what in plan:
        if kind == "d":
            merged.add(t, dict_updates[what])
            reference.add(t, dict_updates[what])
            t += 0.002
            continue
        times = [t + 0.002 * i for i in range(len(what))]
        merged.add_rows(times, np.array(what), source)
        for time, row in zip(times, what):
            reference.add(time, as_dict(row))
        t = times[-1] + 0.002
    got, want = merged.arrays(), reference.arrays()
    assert list(got) == list(want)
    for key in want:
        assert got[key].dtype == want[key].dtype, key
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    with pytest.raises(Exception, match="one source"):
        merged.add_rows([1.0], np.array([0]), lambda rows: source(rows))
