"""The optional contracts of the loop's compiled segment (docs/ARCHITECTURE.md#compiled-segment).

Between a controller's Python calls (the NMPC solves of a cascade), the loop
(:func:`testbed.harness.loop.simulate`) can run whole physics steps in one compiled call
(:mod:`testbed.harness.segment`): the sensor suite's measurement, the controller's tick, the log
and the plant's step. A plant offers its part by a ``compiled_steps()`` method returning
:class:`CompiledPlantSteps`, a controller by ``compiled_tick(channels)`` returning
:class:`CompiledTick`; either returning None (or not having the method) keeps the run on the
Python loop, which is always correct. Nothing here is required by the protocols of
:mod:`testbed.core.protocols`.

A compiled tick is a numba-compiled function (``numba.njit``: the segment takes its address and
compiles it for this signature; where numba does not compile, no segment is built)::

    fn(tick: int, t: float, measurement: float64 (n,), command: float64 (4,), row: float64 (row_size,),
       workspace: float64 (w,), parameters: uint8 (p,)) -> TICK_HELD | TICK_NEW | TICK_EXIT

``tick`` is the controller call's index since reset, ``measurement`` the latest filtered
measurement with the channels stacked in the suite's order, ``workspace`` and ``parameters`` the
controller's own arrays; ``compiled_tick(channels)`` is given where each channel lies in that
vector (name -> slice). TICK_NEW writes a new command and its row (what ``finish`` turns into the
call's ``Command.info``); TICK_HELD keeps the command; TICK_EXIT hands this call to the
controller's Python ``compute`` and must leave the controller's state as it found it. Either loop
may run any call, so the tick and ``compute`` must give the same commands (tests/test_segment.py
flies a controller of its own both ways).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from testbed.core.types import Command

TICK_HELD, TICK_NEW, TICK_EXIT = 0, 1, 2

# where the loop body goes on at the step a segment stopped at (testbed/harness/loop.py)
STAGE_SENSE = 0  # the whole step (nothing of it done)
STAGE_CONTROL = 1  # its measurement taken (where one was due); the controller's call next
STAGE_LOG = 2  # the controller called; the log next (where a segment takes over after a Python call)
STAGE_CHECK = 3  # logged; the divergence check next
STAGE_STEP = 4  # checked; the plant's step (its command check) next
STAGE_STEPPED = 5  # stepped (mj_step); the plant's state check next

# where a plant's gathered values come from (CompiledPlantSteps.state_gather, .reading_gather)
FROM_QPOS, FROM_QVEL, FROM_ACT, FROM_SENSORDATA = 0, 1, 2, 3


@dataclass(frozen=True, eq=False)
class CompiledTick:
    """A controller's calls between its Python ones, as one compiled function (module docstring).

    ``prepare()`` runs before each segment (it writes into ``workspace`` what its Python calls
    changed) and returns the next call's ``tick`` index; ``finish(calls, times, rows)`` runs after
    it with the number of calls the segment made and its m new commands (their times (m,) [s] and
    their rows (m, row_size), float64 arrays), brings the controller's Python objects up to date and returns
    the command now held and each new command's ``Command.info`` (m dicts; a held call reports the
    info of the command it holds), or None where ``info_columns`` is given: ``info_columns(rows)``
    (k, row_size) -> the info of those rows' commands as columns (name -> (k,) or (k, d) float64,
    in the info's key order), the values each ``Command.info`` would have had; the log then takes
    them as they are."""

    fn: Callable[..., int]
    workspace: np.ndarray  # float64 (w,)
    parameters: np.ndarray  # uint8 (p,)
    row_size: int
    prepare: Callable[[], int]
    finish: Callable[[int, np.ndarray, np.ndarray], tuple[Command, list[dict] | None]]
    info_columns: Callable[[np.ndarray], dict[str, np.ndarray]] | None = None


@dataclass(frozen=True, eq=False)
class CompiledPlantSteps:
    """What a MuJoCo plant hands the compiled segment: its model and data (addresses for
    ``mj_step`` / ``mj_forward``), views of the data's arrays, where its state (analytic layout)
    and its sensor channels are read from ((source FROM_*, index) pairs), and its step's checks.

    ``limits``: [max speed [m/s], max body rate [rad/s], floor height [m] (NaN: none), rotor
    speed bounds lo, hi [rad/s]]; ``warnings_seen``: MuJoCo's warning count after reset.
    ``check()`` raises what the plant's own step check raises (the segment hands a step whose
    check may fail to it); ``adopt(command)`` tells the plant the command its data now holds
    (None: the next ``step`` must check its command again)."""

    model_address: int
    data_address: int
    qpos: np.ndarray
    qvel: np.ndarray
    act: np.ndarray
    sensordata: np.ndarray
    ctrl: np.ndarray
    warnings: np.ndarray  # int32, MuJoCo's warning counters
    state_gather: tuple[np.ndarray, np.ndarray]  # (source, index), int64 (n_state,) each
    reading_gather: dict[str, tuple[np.ndarray, np.ndarray]]  # channel -> (source, index)
    limits: np.ndarray  # float64 (5,)
    warnings_seen: int
    check: Callable[[], None]
    adopt: Callable[[Command | None], None]
