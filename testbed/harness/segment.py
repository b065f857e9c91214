"""The loop's compiled segment (docs/ARCHITECTURE.md#compiled-segment): the physics steps between
a controller's Python calls in one compiled call.

:func:`testbed.harness.loop.simulate` runs every step in Python unless the plant, the sensor suite
and the controller all offer their parts (testbed/core/compiled_steps.py). Then, from each step
after a Python one, :meth:`Segment.run` does what the loop body does, step after step, in
:func:`testbed.harness.segment_steps.run_steps` (compiled by numba for one signature and cached):
the measurement where one is due (MuJoCo's ``mj_forward``, the readings gathered in the suite's
channel order, its bias, the Butterworth step of ``testbed/core/sos_filter.c``), the controller's
compiled tick where a call is due, the log, the divergence check and the plant's step (its
command check, ``mj_step``, its state check: :mod:`testbed.harness.plants.quadrotor_checks`). It
stops at the first step where something must be done in Python (the tick asks for the
controller's Python call, a check fails or may fail, the run's last step) and says at which stage
of that step; the loop body goes on from there. The two follow one schedule and give the same bits
(tests/test_segment.py flies both).

Not offered, so the Python loop runs: a suite with noise (its generator draws channel by channel),
a delayed or slower channel, the scipy filter; a plant whose force model needs Python, with a wind
or a cable to log; a controller without a compiled tick; a live viewer (``on_step``); numba off
(``NUMBA_DISABLE_JIT=1``, a mutation run) or ``TESTBED_COMPILED_SEGMENT=0``.
"""

from __future__ import annotations

import ctypes
import os
import warnings
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from testbed.core import Command, Measurement, StackedChannels
from testbed.core.compiled_steps import (
    STAGE_LOG,
    STAGE_SENSE,
    STAGE_STEP,
    CompiledPlantSteps,
    CompiledTick,
)
from testbed.harness.segment_steps import run_steps


def enabled() -> bool:
    """False where ``TESTBED_COMPILED_SEGMENT=0`` asks for the Python loop at every step."""
    return os.environ.get("TESTBED_COMPILED_SEGMENT", "1") != "0"


@cache
def _libmujoco() -> ctypes.CDLL | None:
    """MuJoCo's library, its ``mj_step`` / ``mj_forward`` typed for addresses; None: not found or
    not loadable (one warning: the Python loop runs)."""
    import mujoco

    from testbed.core.cbuild import load_library

    found = sorted(Path(mujoco.__file__).parent.glob("libmujoco.so*"))
    lib = load_library(found[0], "mj_step", "mj_forward", instead="the Python loop") if found else None
    if lib is not None:
        for fn in (lib.mj_step, lib.mj_forward):
            fn.argtypes, fn.restype = [ctypes.c_uint64, ctypes.c_uint64], None
    return lib


@cache
def _compiled() -> tuple[Any, Any] | None:
    """(run_steps compiled for its signature, the addresses of a function for it), or None where
    numba does not compile (the Python loop runs)."""
    from testbed.core import jit

    numba = jit._numba()
    if numba is None or not jit.compiled():
        return None
    from testbed.harness import segment_steps

    try:  # numba's own helpers for first-class functions (private names: a later numba may move them)
        from numba.experimental.function_type import _get_jit_address, _get_wrapper_address

        segment_steps._bind()
        compiled = numba.njit(segment_steps.signature(), cache=True)(run_steps)
    except (ImportError, AttributeError, numba.core.errors.NumbaError) as exc:
        warnings.warn(
            f"the loop's compiled segment is not available on numba {numba.__version__} ({type(exc).__name__}: "
            f"{exc}): every step runs in Python (the same results, about half the speed)",
            RuntimeWarning,
            stacklevel=2,
        )
        return None

    def addresses(fn, kind: str) -> tuple[int, int]:
        """(C address, numba address) of a C function (ctypes) or of the compiled tick."""
        if kind == "tick":
            sig = segment_steps.TICK.signature
            return _get_wrapper_address(fn, sig), _get_jit_address(fn, sig)
        return ctypes.cast(fn, ctypes.c_void_p).value, 0

    return compiled, addresses


class MeasurementBlock:
    """Consecutive measurements a segment took: ``raw`` and ``filtered`` (M, n), the channels
    stacked at ``slices`` (name -> slice)."""

    __slots__ = ("raw", "filtered", "slices")

    def __init__(self, raw: np.ndarray, filtered: np.ndarray, slices: dict[str, slice]) -> None:
        self.raw, self.filtered, self.slices = raw, filtered, slices


class Segment:
    """One run's compiled segment: made by :meth:`build` where every part is offered, run by the
    loop from each step after a Python one (module docstring)."""

    def __init__(
        self, plant: CompiledPlantSteps, suite, tick: CompiledTick, channels: dict[str, slice], n_steps: int, *,
        ctrl_steps: int, check_steps: int, limit: float | None, checked: np.ndarray | None,
    ) -> None:  # fmt: skip
        """``channels``: the stacked measurement's layout the tick was given (name -> slice)."""
        self._run, addresses = _compiled()
        lib = _libmujoco()
        self._functions = np.array(
            [*addresses(tick.fn, "tick"), addresses(lib.mj_step, "c")[0], addresses(lib.mj_forward, "c")[0], 0],
            dtype=np.uint64,
        )  # [the tick's C and numba addresses, mj_step, mj_forward, the filter's step (0: none)]
        self._plant, self._tick = plant, tick
        self._slices = channels
        self._suite = suite
        reads = [plant.reading_gather[name] for name in self._slices]
        self._read = (np.concatenate([s for s, _ in reads]), np.concatenate([i for _, i in reads]))
        self._bias = np.ascontiguousarray(suite._bias, dtype=float)
        self._dt = suite.physics_dt
        dim = self._bias.shape[0]
        self._x, self._y = np.zeros(dim), np.zeros(dim)
        self._filter = suite._filter
        self._filter_ptrs = np.zeros(4, dtype=np.uint64)
        self._filter_state: np.ndarray | None = None  # the filter state array the addresses are of
        if self._filter is not None:
            sections = self._filter._compiled
            self._functions[4] = sections.address
            self._coef, n_sections = sections._coef, sections._n
        else:
            self._coef, n_sections = np.zeros((1, 6)), 0
        self._ints = np.array(
            [suite.period, ctrl_steps, check_steps, limit is not None, n_sections, plant.warnings_seen], dtype=np.int64
        )
        self._reals = np.concatenate([[self._dt, np.nan if limit is None else limit], plant.limits])
        self._checked = np.zeros((1, 3)) if checked is None else np.ascontiguousarray(checked, dtype=float)
        # the whole run's buffers, written at the run's counters (the blocks handed out are views)
        n_meas = n_steps // suite.period + 2
        self._raw, self._filtered = np.zeros((n_meas, dim)), np.zeros((n_meas, dim))
        self._measured_at = np.zeros(n_meas)  # [s]
        self._called_at = np.zeros(n_steps + 1)  # [s]
        self._held = np.zeros(n_steps + 1, dtype=np.int64)  # the row of the command each call holds
        self._new_at = np.zeros(n_steps + 2)  # [s], each new command's time
        self._rows = np.zeros((n_steps + 2, tick.row_size))
        self._out = np.zeros(6, dtype=np.int64)
        self._command = np.zeros(4)
        self._counts = (0, 0, 0)  # measurements, calls and new commands the segments have logged
        self._block: MeasurementBlock | None = None  # the last block handed out, and where it starts
        self._block_start = 0
        self._measurement: Measurement | None = None  # the last one a segment made
        self._info_source = self._info_columns  # (one bound method: the log checks it is one source)
        self._arrays: tuple | None = None  # run_steps' arguments after the first four, set by the first run

    @classmethod
    def build(
        cls, plant, suite, controller, n_steps: int, *,
        ctrl_steps: int, check_steps: int, limit: float | None, checked: np.ndarray | None,
    ) -> Segment | None:  # fmt: skip
        """The run's segment, or None where a part is not offered (module docstring)."""
        from testbed.harness.sensors import SensorSuite

        offer, ask = getattr(plant, "compiled_steps", None), getattr(controller, "compiled_tick", None)
        if offer is None or ask is None or not enabled() or type(suite) is not SensorSuite:
            return None
        if not suite._direct or suite._noisy or suite.physics_dt != plant.dt:
            return None
        if suite._filter is not None and suite._filter._compiled is None:
            return None
        if (limit is not None and checked is None) or _libmujoco() is None or _compiled() is None:
            return None
        steps = offer()
        if steps is None or any(name not in steps.reading_gather for name in suite.channel_names):
            return None
        channels = dict(suite._slices)  # one layout: the tick's, and its measurements' (StackedChannels)
        tick = ask(channels)
        if tick is None:
            return None
        from testbed.core import cbuild, jit

        cbuild.record("loop_segment", jit.path())
        return cls(steps, suite, tick, channels, n_steps, ctrl_steps=ctrl_steps, check_steps=check_steps, limit=limit,
                   checked=checked)  # fmt: skip

    def run(
        self, k: int, n_end: int, measurement: Measurement | None, command: Command, logs: tuple, *, resume: bool
    ) -> tuple:
        """The steps from ``k`` until one needs Python, at most to ``n_end``: ``k`` a step after a
        Python one, or (``resume``) the step whose controller call Python has just made. ``logs``:
        the loop's (times, states, commands, measurement times, measurement rows, info log),
        appended to. -> (that step, the stage the loop body goes on at, the latest measurement,
        the command held)."""
        times, states, commands, meas_time, meas_rows, info_log = logs
        y = self._y
        if measurement is not None and measurement is not self._measurement:
            filtered = measurement.filtered  # a measurement the Python body took: the tick reads it stacked
            for name, sl in self._slices.items():
                y[sl] = filtered[name]
        self._command[:] = command.values
        if self._filter is not None and self._filter._state is not self._filter_state:  # new after each reset
            self._filter_state = self._filter._state
            self._filter_ptrs[:] = (self._coef.ctypes.data, self._filter_state.ctypes.data, self._x.ctypes.data,
                                    y.ctypes.data)  # fmt: skip
        out, p, tick = self._out, self._plant, self._tick
        m0, c0, n0 = self._counts
        arrays = self._arrays
        if arrays is None:  # the same for every segment of the run: its buffers and the loop's logs
            arrays = self._arrays = (
                self._functions, p.model_address, p.data_address, p.qpos, p.qvel, p.act, p.sensordata, p.ctrl,
                p.warnings, p.state_gather[0], p.state_gather[1], self._read[0], self._read[1], self._bias,
                self._ints, self._reals, self._filter_ptrs, self._x, y, self._command, times, states, commands,
                self._checked, self._raw, self._filtered, self._measured_at, self._called_at, self._held,
                self._new_at, self._rows, tick.workspace, tick.parameters, out,
            )  # fmt: skip
        self._run(k, STAGE_LOG if resume else STAGE_SENSE, n_end, tick.prepare(), *arrays)
        k_end, stage, m1, c1, n1, leading = out.tolist()
        self._counts = (m1, c1, n1)
        if m1 > m0:
            meas_time.extend(self._measured_at[m0:m1].tolist())
            if meas_rows and meas_rows[-1] is self._block:  # no Python measurement since: one block goes on
                m0 = self._block_start
                meas_rows.pop()
            raw, filtered = self._raw[m0:m1], self._filtered[m0:m1]
            self._block, self._block_start = MeasurementBlock(raw, filtered, self._slices), m0
            meas_rows.append(self._block)
            measurement = self._last_measurement(meas_time[-1], raw[-1], filtered[-1])
        if c1 > c0:
            held_info = command.info  # what the calls before the segment's first new command report
            command, infos = tick.finish(c1 - c0, self._new_at[n0:n1], self._rows[n0:n1])
            call_times = self._called_at[c0:c1].tolist()
            for t in call_times[:leading]:
                info_log.add(t, held_info)
            held = self._held[c0 + leading : c1]  # the rows of the commands the other calls hold
            if infos is None and n1 > n0:
                info_log.add_rows(call_times[leading:], held, self._info_source)
            elif n1 > n0:
                for t, row in zip(call_times[leading:], held.tolist()):
                    info_log.add(t, infos[row - n0])
        # a command the segment's check refused: the plant's own step checks it again and says why
        p.adopt(None if stage == STAGE_STEP else command)
        return k_end, stage, measurement, command

    def _info_columns(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """The info columns of the controller's rows ``rows`` (indices into the run's buffer)."""
        return self._tick.info_columns(self._rows[rows])

    def _last_measurement(self, t: float, raw: np.ndarray, filtered: np.ndarray) -> Measurement:
        """The Measurement the controller's Python call gets: its channels views of the rows, made when
        read (:class:`testbed.core.StackedChannels`, on the channel layout the tick was given)."""
        raw_channels = StackedChannels(raw, self._slices)
        filtered_channels = raw_channels if self._filter is None else StackedChannels(filtered, self._slices)
        self._measurement = Measurement(t, raw_channels, filtered_channels)
        return self._measurement

    def check_plant(self) -> None:
        """The plant's state check after the step a segment stopped at (raises what it finds)."""
        self._plant.check()
