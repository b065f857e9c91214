"""The multi-rate simulation loop (docs/ARCHITECTURE.md#loop): physics every step, sensors at their rates,
the controller at its period, commands held between updates.

Per physics step k (time k dt): capture the plant's ideal readings where a sensor samples,
form the measurement where one is due, call the controller where it is due, log, then step the
plant. Whatever ends the run (the plant's SimulationEnded, a refused command, a controller
exception, Ctrl-C, a vehicle farther from its reference than ``RunSpec.divergence_distance``)
becomes the RunResult's exit status; everything logged before it is kept.

The arguments are the contracts of :mod:`testbed.core.protocols`: a ``Plant``, a ``Controller``
and a ``Reference`` (the wing section's reference is its rest state, an array).
"""

from __future__ import annotations

import contextlib
import gc
import logging
import math
import time as _time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from itertools import chain
from operator import itemgetter
from typing import Any

import numpy as np

from testbed.core import Command, Controller, ExitStatus, Measurement, Plant, Reference, SimulationEnded, TestbedError
from testbed.core.compiled_steps import STAGE_CHECK, STAGE_CONTROL, STAGE_LOG, STAGE_SENSE, STAGE_STEP
from testbed.core.progress import progress_bar
from testbed.core.timing import steps_of_duration, steps_per_period
from testbed.harness.provenance import provenance
from testbed.harness.results import RunResult
from testbed.harness.sensors import SensorSuite

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunSpec:
    """What to run and how it is labelled in the result."""

    duration: float  # s, a whole number of physics steps
    seed: int = 0
    scenario: str = "custom"
    config: dict | None = None  # JSON-able description of everything that defines the run
    # [m] the run ends (ExitStatus.OFF_REFERENCE) when the position (the state's first three entries)
    # is farther than this from reference.sample(t).position, checked every DIVERGENCE_CHECK_PERIOD;
    # None: never (docs/MODEL.md#scenarios)
    divergence_distance: float | None = None


DIVERGENCE_CHECK_PERIOD = 0.01  # s, how often the distance to the reference is checked


class _InfoLog:
    """Controller ``Command.info`` values per update, numeric or string, as arrays.

    :meth:`add` only keeps the update's time and dict (it runs every controller update, so it
    does no per-key work); :meth:`arrays` builds the columns once at the end: booleans as
    floats, values of other types than numbers, strings, arrays, lists and tuples dropped, and
    an update without a key NaN (numbers, arrays) or "" (strings) in that key's column."""

    _KEPT = (int, float, np.floating, np.integer, str, np.ndarray, list, tuple)

    def __init__(self) -> None:
        self.time: list[float] = []
        self._rows: list[dict[str, Any]] = []  # the dicts of the updates logged by add()
        # updates logged by add_rows(): (index of the first, rows (k,)) each, and their columns' source
        self._blocks: list[tuple[int, np.ndarray]] = []
        self._source: Callable[[np.ndarray], dict[str, np.ndarray]] | None = None

    def add(self, t: float, info: dict[str, Any]) -> None:
        self.time.append(t)
        self._rows.append(info)

    def add_rows(self, times: list[float], rows: np.ndarray, source: Callable[[np.ndarray], dict[str, np.ndarray]]):
        """Updates whose info are rows of ``source`` (the compiled segment's: ``source(rows)`` ->
        name -> (k,) or (k, d) float64 columns, the values their dicts would have had): their
        times [s] and the row of each (k,)."""
        if self._source is not None and source is not self._source:
            raise TestbedError("one run's info rows come from one source (its compiled segment)")
        self._blocks.append((len(self.time), rows))
        self._source = source
        self.time.extend(times)

    @classmethod
    def _value(cls, value: Any) -> Any:
        if isinstance(value, (bool, np.bool_)):
            return float(value)
        return value if isinstance(value, cls._KEPT) else None

    _PLAIN = frozenset((float, int, str, np.float64, np.ndarray, type(None)))  # kept as they are

    _NUMBERS = frozenset((bool, float, int, np.float64, type(None)))  # booleans among plain numbers
    _AS_FLOAT = {True: 1.0, False: 0.0}  # (1 and 0, equal keys, become 1.0 and 0.0: a float column anyway)

    def _kept(self, values: tuple) -> tuple[tuple | list, bool]:
        """(``values`` of one key as the log keeps them: booleans as floats, other types than numbers,
        strings, arrays, lists and tuples None; whether one is None)."""
        types = set(map(type, values))
        if types <= self._PLAIN:  # the usual case: nothing to convert or drop
            return values, type(None) in types
        if types <= self._NUMBERS:  # booleans as floats, in C
            return list(map(self._AS_FLOAT.get, values, values)), type(None) in types
        kept = [self._value(v) for v in values]
        return kept, any(v is None for v in kept)

    def _parts(self) -> dict[str, list[tuple[list[int], Any, bool]]]:
        """Key -> its values in the dict updates, as (the updates' indices, their kept values, whether
        one is None) per set of keys the updates have (in C: the updates of one key set share an
        itemgetter)."""
        rows = self._rows
        groups: dict[tuple, list[int]] = {}
        for i, shape in enumerate(map(tuple, rows)):
            group = groups.get(shape)
            if group is None:
                groups[shape] = [i]
            else:
                group.append(i)
        parts: dict[str, list[tuple[list[int], Any, bool]]] = {}
        for shape, updates in groups.items():
            if not shape:
                continue
            values = map(itemgetter(*shape), map(rows.__getitem__, updates))
            columns = zip(*values) if len(shape) > 1 else (tuple(values),)
            for key, column in zip(shape, columns):
                parts.setdefault(key, []).append((updates, *self._kept(column)))
        return parts

    def _dict_columns(self) -> dict[str, tuple[np.ndarray, int]]:
        """Key -> (its column over the dict updates (:meth:`_as_array`), the first update with a kept
        value), in the order each first had a kept value; within one update, in that update's order
        (keys never kept left out)."""
        parts = self._parts()
        first: dict[str, tuple[int, Any]] = {}  # key -> (first update with a kept value, that value)
        for key, key_parts in parts.items():
            for updates, values, _ in key_parts:
                j = next((j for j, v in enumerate(values) if v is not None), None)
                if j is not None and (key not in first or updates[j] < first[key][0]):
                    first[key] = (updates[j], values[j])
        rows = self._rows
        order = sorted(first, key=lambda key: (first[key][0], list(rows[first[key][0]]).index(key)))
        return {key: (self._column_array(parts[key], first[key][1]), first[key][0]) for key in order}

    def _column_array(self, key_parts: list[tuple[list[int], Any, bool]], sample: Any) -> np.ndarray:
        """One key's column over the dict updates from its parts (:meth:`_parts`) and its first kept
        value: numbers (booleans made floats) as floats, arrays (lists, tuples) of one shape as float
        rows, NaN where an update lacks the key; strings with "" there."""
        n = len(self._rows)
        if not isinstance(sample, str):
            shape = np.shape(sample)
            column = np.full((n, *shape), np.nan)
            try:
                for updates, values, dropped in key_parts:
                    if dropped:  # an update whose value the log does not keep
                        raise ValueError
                    block = np.array(values, dtype=float)
                    if block.shape != (len(updates), *shape):
                        raise ValueError
                    column[updates] = block
                return column
            except (ValueError, TypeError):  # a column of mixed kinds: element by element, as below
                pass
        column_list: list[Any] = [None] * n
        for updates, values, _ in key_parts:
            for i, v in zip(updates, values):
                column_list[i] = v
        return self._as_array(column_list)

    def arrays(self) -> dict[str, np.ndarray]:
        if self._blocks:
            return self._merged_arrays()
        out = {"ctrl_time": np.asarray(self.time)}
        for key, (column, _) in self._dict_columns().items():
            out[f"ctrl_{key}"] = column
        return out

    @staticmethod
    def _as_array(column: list[Any]) -> np.ndarray:
        sample = next((v for v in column if v is not None), None)
        if isinstance(sample, str):
            return np.array(["" if v is None else v for v in column])
        if np.ndim(sample) == 0:  # numbers (booleans made floats): float(v) each, in one conversion
            return np.array([np.nan if v is None else v for v in column], dtype=float)
        # arrays (lists, tuples) of one shape: float rows, a NaN row where an update lacks the key
        missing = np.full(np.shape(sample), np.nan)
        return np.array([missing if v is None else v for v in column], dtype=float)

    def _merged_arrays(self) -> dict[str, np.ndarray]:
        """:meth:`arrays` where rows were logged too: the dicts' columns (as :meth:`arrays` makes
        them) and the rows' columns, each at its updates; a key one kind lacks NaN ("" for strings)
        there. Keys in the order they first had a value (a block's in its source's order, after a
        dict update's of the same update)."""
        n = len(self.time)
        starts, blocks = zip(*self._blocks)
        edges = np.zeros(n + 1, dtype=np.int64)  # +1 where a block starts, -1 after it ends: blocks do not overlap
        edges[list(starts)] = 1
        edges[np.add(starts, list(map(len, blocks)))] -= 1
        at_rows = np.cumsum(edges[:n]) > 0
        row_updates, dict_updates = np.flatnonzero(at_rows), np.flatnonzero(~at_rows)
        from_rows = self._source(np.concatenate(blocks))
        from_dicts = self._dict_columns()
        first: dict[str, tuple[int, int]] = {key: (int(dict_updates[i]), 0) for key, (_, i) in from_dicts.items()}
        for position, key in enumerate(from_rows):  # every row has every key of its source
            first[key] = min(first.get(key, (n, 0)), (int(row_updates[0]), 1 + position))
        out = {"ctrl_time": np.asarray(self.time)}
        for key in sorted(first, key=first.__getitem__):  # stable: a dict update's keys in its own order
            part = from_dicts[key][0] if key in from_dicts else None
            rows = from_rows.get(key)
            sample = part if part is not None else rows
            if sample.dtype.kind == "U":
                column = np.full(n, "", dtype=sample.dtype)
            else:
                column = np.full((n, *sample.shape[1:]), np.nan)
            if part is not None:
                column[dict_updates] = part
            if rows is not None:
                column[row_updates] = rows
            out[f"ctrl_{key}"] = column
        return out


def simulate(
    plant: Plant,
    sensors: SensorSuite,
    controller: Controller,
    reference: Reference | np.ndarray,
    spec: RunSpec,
    *,
    initial_state: np.ndarray | None = None,
    metrics: Callable[[dict[str, np.ndarray], object], dict[str, float]] | None = None,
    progress: bool = False,
    on_step: Callable[[float], None] | None = None,
) -> RunResult:
    """Run ``controller`` on ``plant`` for ``spec.duration`` and return the RunResult.

    The plant is reset to ``initial_state`` (None: its hover/rest state). Bad configuration (a
    controller period or duration that is not a whole number of physics steps) raises
    TestbedError before any simulation time is spent. ``on_step(t)``, if given, is called once per
    physics step after the step at time ``t`` [s] is logged (the live viewer, testbed/app/viewer.py,
    draws and paces there; a KeyboardInterrupt it raises ends the run as INTERRUPTED).
    """
    dt = plant.dt
    n_steps = steps_of_duration(spec.duration, dt, what="run duration")
    ctrl_steps = steps_per_period(1.0 / controller.period, dt, what=f"controller '{controller.name}' rate")
    limit = spec.divergence_distance
    if limit is not None and not (isinstance(reference, Reference) and limit > 0):
        raise TestbedError(
            f"divergence_distance {limit!r} needs a position Reference (sample(t).position) and a distance > 0 [m]; "
            "set it to None for this scenario"
        )
    check_steps = max(1, round(DIVERGENCE_CHECK_PERIOD / dt))
    checked = None if limit is None else _check_positions(reference, dt * np.arange(0, n_steps + 1, check_steps))

    plant.reset(initial_state, seed=spec.seed)
    rng = np.random.default_rng(spec.seed)
    sensors.reset(rng)
    n_state = plant.state.shape[0]
    times = np.zeros(n_steps + 1)
    states = np.zeros((n_steps + 1, n_state))
    commands: np.ndarray | None = None  # sized by the first command (4 rotor speeds, 1 flap angle, ...)
    extras: dict[str, np.ndarray] = {}
    meas_rows: list[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]] = []  # (raw, filtered) per measurement
    meas_time: list[float] = []
    info_log = _InfoLog()
    status, reason = ExitStatus.FINISHED, ""
    command: Command | None = None
    measurement: Measurement | None = None
    segment = _segment(plant, sensors, controller, n_steps, ctrl_steps, check_steps, limit, checked, on_step)
    with _collector_frozen():
        wall_start = _time.perf_counter()
        controller_wall = 0.0
        bar = _progress_bar(n_steps, spec, controller) if progress else None
        k = 0
        last = 0  # number of logged samples
        # bound once: the loop body runs at every physics step
        tick, read, compute, step = sensors.tick, plant.read_sensors, controller.compute, plant.step
        log_extras, clock = plant.log_extras, _time.perf_counter
        logs = None
        stage = STAGE_SENSE  # where the body starts at step k (the compiled segment may have done the rest)
        try:
            while True:
                if segment is not None and stage == STAGE_SENSE and k > 0:  # steps after a Python one
                    logs = logs or (times, states, commands, meas_time, meas_rows, info_log)
                    k, stage, measurement, command, last = _run_segment(segment, k, n_steps, measurement, command,
                                                                        logs, bar, resume=False)  # fmt: skip
                if stage == STAGE_SENSE:
                    fresh = tick(k, read)
                    if fresh is not None:
                        measurement = fresh
                        meas_time.append(measurement.time)
                        meas_rows.append((measurement.raw, measurement.filtered))  # columns built at the end
                t = k * dt
                if stage <= STAGE_CONTROL and k % ctrl_steps == 0:
                    c0 = clock()
                    try:
                        if command is None:
                            controller.reset(t0=t, measurement=measurement, reference=reference)
                        command = compute(t, measurement, reference)
                    except (SimulationEnded, KeyboardInterrupt):
                        raise
                    except Exception as exc:  # a controller bug must not kill a sweep
                        status = ExitStatus.CONTROLLER_ERROR
                        reason = f"controller raised {type(exc).__name__}: {exc}\n{traceback.format_exc()}"
                        break
                    if not isinstance(command, Command):
                        status = ExitStatus.CONTROLLER_ERROR
                        reason = f"controller returned {type(command).__name__}, expected a testbed.core.Command"
                        break
                    controller_wall += clock() - c0
                    info_log.add(t, dict(command.info))
                    if stage == STAGE_CONTROL and k < n_steps:  # a segment stopped for this call: it goes on
                        k, stage, measurement, command, last = _run_segment(segment, k, n_steps, measurement, command,
                                                                            logs, bar, resume=True)  # fmt: skip
                        continue
                if stage <= STAGE_LOG:
                    times[k] = t
                    states[k] = plant.state
                    if commands is None:
                        commands = np.full((n_steps + 1, np.size(command.values)), np.nan)
                    commands[k] = command.values
                    for key, value in log_extras().items():
                        column = extras.get(key)
                        if column is None:  # not setdefault: that would allocate a whole column every step
                            column = extras[key] = np.full(n_steps + 1, np.nan)
                        column[k] = value
                    last = k + 1
                if stage <= STAGE_CHECK and limit is not None and k % check_steps == 0:
                    target = reference.sample(t).position if checked is None else checked[k // check_steps]
                    gap = states[k, :3] - target
                    off = math.sqrt(gap.dot(gap))  # = np.linalg.norm(gap), without its dispatch
                    if off > limit:
                        status = ExitStatus.OFF_REFERENCE
                        reason = f"{off:.2f} m from the reference at t = {t:.3f} s (divergence_distance {limit:g} m)"
                        break
                if on_step is not None:
                    on_step(t)
                if k == n_steps:
                    _advance(bar, k)
                    break
                if stage <= STAGE_STEP:
                    try:
                        step(command)
                    except TestbedError as exc:  # a command the plant refuses (NaN, out of range)
                        status, reason = ExitStatus.CONTROLLER_ERROR, str(exc)
                        break
                else:  # the segment stepped: the plant's own check of the state it reached
                    segment.check_plant()
                _advance(bar, k)
                k += 1
                stage = STAGE_SENSE
        except SimulationEnded as end:  # keep the offending state: it shows what went wrong
            status, reason = end.status, str(end)
            if k + 1 <= n_steps:
                times[k + 1], states[k + 1], commands[k + 1] = plant.time, plant.state, commands[k]
                last = k + 2
        except KeyboardInterrupt:
            status, reason = ExitStatus.INTERRUPTED, "interrupted by the user (Ctrl-C)"
        finally:
            if bar is not None:
                bar.close()
        if commands is None:
            commands = np.full((n_steps + 1, 0), np.nan)
        series = {"time": times[:last], "state": states[:last], "command": commands[:last]}
        series.update({key: values[:last] for key, values in extras.items()})
        series["meas_time"] = np.asarray(meas_time)
        series.update(_measurement_columns(meas_rows))
        series.update(info_log.arrays())
        wall = _time.perf_counter() - wall_start
    result = RunResult(
        scenario=spec.scenario,
        controller=controller.name,
        plant=plant.name,
        status=status,
        reason=reason,
        seed=spec.seed,
        config=spec.config or {},
        series=series,
        metadata=provenance(),
    )
    simulated = float(series["time"][-1]) if last else 0.0  # 0: the controller failed on its first call
    result.metrics = {
        "wall_time": wall,
        "controller_wall_time": controller_wall,
        "real_time_factor": simulated / wall if wall > 0 else float("nan"),
        "simulated_time": simulated,
    }
    if metrics is not None and last >= 2:  # no metric is defined on fewer than two samples
        result.metrics.update(metrics(series, reference))
    if status is not ExitStatus.FINISHED:
        log.warning("run %s/%s ended: %s", spec.scenario, controller.name, reason.splitlines()[0])
    return result


@contextlib.contextmanager
def _collector_frozen():
    """The set-up's objects (the imported packages among them: numba alone brings ~90k) are not the
    loop's garbage: frozen (``gc.freeze``), the cyclic collector's passes skip them while the loop
    runs and while its logs become arrays (one full pass over them cost 0.06 s of a 1.6 s RACE1
    loop; building the info columns of a 20 s flight triggered two or three). Unfrozen after, however
    the block ends, so nothing is kept."""
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def _run_segment(segment, k, n_steps, measurement, command, logs, bar, *, resume):
    """:meth:`Segment.run` from step ``k`` -> (the step it stopped at, the stage there, the latest
    measurement, the command held, the number of logged samples); the progress bar moved on."""
    k_end, stage, measurement, command = segment.run(k, n_steps, measurement, command, logs, resume=resume)
    _advance(bar, k_end)
    return k_end, stage, measurement, command, k_end + 1 if stage >= STAGE_CHECK else k_end


def _advance(bar, k: int) -> None:
    """The progress bar at step ``k``, moved in strides of 500 steps and to its end (None: no bar)."""
    if bar is not None and (k - bar.n >= 500 or k >= bar.total):
        bar.update(k - bar.n)


def _segment(plant, sensors, controller, n_steps, ctrl_steps, check_steps, limit, checked, on_step):
    """The run's compiled segment (testbed/harness/segment.py), or None: the Python loop at every
    step (a part not offered, or a live viewer that draws at every step)."""
    if on_step is not None or getattr(plant, "compiled_steps", None) is None:
        return None  # (before the import: a plant without the offer, the wing's, never loads numba)
    from testbed.harness.segment import Segment

    return Segment.build(
        plant, sensors, controller, n_steps, ctrl_steps=ctrl_steps, check_steps=check_steps, limit=limit,
        checked=checked,
    )  # fmt: skip


def _measurement_columns(rows: list) -> dict[str, np.ndarray]:
    """``meas_<channel>`` (raw) and ``filt_<channel>`` (filtered), (M, dim) each, channel by channel in
    the order they first appear, from the M measurements: (raw, filtered) readings per measurement
    taken by the loop body, blocks of them taken by the compiled segment (``MeasurementBlock``:
    stacked rows), in the order they were taken."""
    if all(type(row) is tuple for row in rows):
        return _reading_columns(rows)
    pieces: list[dict[str, np.ndarray]] = []
    run: list = []
    for row in rows:
        if type(row) is tuple:
            run.append(row)
            continue
        if run:
            pieces.append(_reading_columns(run))
            run = []
        block = {}  # a block: its channels, columns of its rows
        for name, sl in row.slices.items():
            block[f"meas_{name}"], block[f"filt_{name}"] = row.raw[:, sl], row.filtered[:, sl]
        pieces.append(block)
    if run:
        pieces.append(_reading_columns(run))
    keys = dict.fromkeys(key for piece in pieces for key in piece)
    return {key: np.concatenate([piece[key] for piece in pieces if key in piece]) for key in keys}


def _reading_columns(rows: list[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]]) -> dict[str, np.ndarray]:
    """``meas_<channel>`` (raw) and ``filt_<channel>`` (filtered), (M, dim) each, channel by channel in
    the order they first appear, from the (raw, filtered) readings of the M measurements (those
    without a channel left out of its columns)."""
    raws = [raw for raw, _ in rows]
    columns: dict[str, np.ndarray] = {}
    for name in dict.fromkeys(chain.from_iterable(raws)):
        reading = itemgetter(name)
        try:  # the usual case: every measurement has every channel
            raw, filtered = list(map(reading, raws)), [f[name] for _, f in rows]
        except KeyError:
            raw = [r[name] for r, _ in rows if name in r]
            filtered = [f[name] for r, f in rows if name in r]
        columns[f"meas_{name}"], columns[f"filt_{name}"] = np.asarray(raw), np.asarray(filtered)
    return columns


def _check_positions(reference: Reference, times: np.ndarray) -> np.ndarray | None:
    """``reference.sample(t).position`` at every divergence check time ``times`` (M,) [s] -> (M, 3)
    [m], in one vectorised query where the reference is the harness' own
    (``Reference.positions_and_quaternions``: the same arithmetic element by element, so the same
    numbers; one ``sample`` costs ~0.1 ms, 6 % of a RACE1 loop); None: the loop calls ``sample``."""
    from testbed.harness.references.reference import Reference as GridReference

    if type(reference).sample is not GridReference.sample:  # another class, or a subclass's own sample
        return None
    return reference.positions_and_quaternions(times)[0]


def _progress_bar(n_steps: int, spec: RunSpec, controller):
    return progress_bar(n_steps, f"{spec.scenario} / {controller.name}", unit="step")
