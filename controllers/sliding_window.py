"""The sliding windows' suprema of the robust NMPC's residues, thesis §4.4.1: their suprema over
the last ``window`` seconds (0.03 s, just under one 30 Hz filter period) stand in for the thesis'
``sup_s`` of (45)-(46) (:mod:`controllers.tightening`).

One law, :func:`window_push` (a monotonic deque in a ring buffer, each sample in and out once: O(1)
amortised, for C channels on one time axis), and its Python object :class:`SlidingWindowMax`. The
module imports no numba: the wing's controllers run the law interpreted; the quadrotor's
tightener and the cascade's compiled sample (``controllers.indi.laws.cascade_sample``) run it
compiled (:func:`testbed.core.jit.compiled_function`)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from testbed.core import TestbedError

_TIME_TOL = 1e-9  # s, per second of window: far below any sample period, far above float rounding

# why window_push() refused a sample (state[1])
NOT_FINITE, TIME_BACK, FULL = 1, 2, 3


def window_push(ring, ends, state, times, values, window) -> int:
    """The samples at ``times`` (k,) [s], each of ``values`` (k, C) one per channel, in turn into
    the monotonic deques of C sliding windows on one time axis: channel c's deque in the ring
    buffer ``ring[c]`` (2, capacity) (row 0 the times, row 1 the values, decreasing from the
    front) between ``ends[c]`` = [front, size] (whole numbers, int or float), ``state`` = [the
    latest time, why, ...]. Samples
    with time in ``(t - window, t]`` are kept, t the latest: each front is its channel's maximum,
    kept in ``state[2 + c]`` too (0: an empty window).
    -> the number pushed: k, or the index of the first refused, why in ``state[1]``: NOT_FINITE
    or TIME_BACK (t before the latest time; nothing changed by it), FULL (a ring had no room for
    it: push it again into larger rings; pushing a sample again changes nothing)."""
    channels, capacity = ring.shape[0], ring.shape[2]
    for i in range(times.shape[0]):
        t = times[i]
        finite = math.isfinite(t)
        for c in range(channels):
            finite = finite and math.isfinite(values[i, c])
        if not finite:
            state[1] = NOT_FINITE
            return i
        if t < state[0]:
            state[1] = TIME_BACK
            return i
        state[0] = t
        # the open end t - window, with room for the rounding of sample times on a grid: at 100 Hz
        # a 0.03 s window holds 3 samples, not 3 or 4 depending on how t - 0.03 rounds
        edge = t - window + _TIME_TOL * max(1.0, window)
        for c in range(channels):
            value, front, size = values[i, c], int(ends[c, 0]), int(ends[c, 1])
            while size > 0 and ring[c, 1, (front + size - 1) % capacity] <= value:
                size -= 1
            if size == capacity:
                ends[c, 1] = size
                state[1] = FULL
                return i
            back = (front + size) % capacity
            ring[c, 0, back], ring[c, 1, back] = t, value
            size += 1
            while size > 0 and ring[c, 0, front] <= edge:
                front = (front + 1) % capacity
                size -= 1
            ends[c, 0], ends[c, 1] = front, size
            state[2 + c] = ring[c, 1, front] if size > 0 else 0.0
    return times.shape[0]


class WindowStorage(NamedTuple):
    """Where a :class:`SlidingWindowMax` of C channels keeps its deques: ``ring`` (C, 2, capacity),
    ``ends`` (C, 2) and ``state`` (2 + C,), as :func:`window_push` takes them. ``fixed``: arrays
    given from outside (views of a compiled tick's workspace, which its compiled code pushes into
    too), whose capacity cannot grow."""

    ring: np.ndarray
    ends: np.ndarray
    state: np.ndarray
    fixed: bool = False


class SlidingWindowMax:
    """Supremum of the samples with time in ``(t - window, t]``, t the latest sample time, of each
    of ``channels`` signals sampled together.

    Monotonic deques (each sample enters and leaves once: O(1) amortised) in ring buffers, by
    :func:`window_push`: ``compiled`` runs it compiled (numba: the quadrotor's tightener), else
    interpreted (the wing's controllers, which never import numba). Empty window -> 0.
    """

    def __init__(
        self, *, window: float, channels: int = 1, compiled: bool = False, storage: WindowStorage | None = None
    ) -> None:
        if not window > 0:
            raise TestbedError(f"SlidingWindowMax needs window > 0 s, got {window!r}")
        self.window = float(window)
        if compiled:
            from testbed.core.jit import compiled_function

            self._push = compiled_function(window_push)
        else:
            self._push = window_push
        if storage is None:  # its own arrays, which grow as the deques need
            storage = WindowStorage(np.zeros((channels, 2, 8)), np.zeros((channels, 2), dtype=np.int64),
                                    np.zeros(2 + channels))  # fmt: skip
        elif storage.ring.shape[0] != channels:
            raise TestbedError(f"SlidingWindowMax of {channels} channels given storage of {storage.ring.shape[0]}")
        self._ring, self._ends, self._state, self._fixed = storage
        self.reset()
        self._one = (np.zeros(1), np.zeros((1, channels)))  # the time and values of a single push
        if compiled:  # compiled, or loaded from numba's cache, now rather than at the first sample
            self.push_many(*self._one)
            self.reset()

    def reset(self) -> None:
        self._ends[:] = 0
        self._state[:] = 0.0
        self._state[0] = -np.inf

    def push(self, t: float, *values: float) -> float:
        """Add the sample of each channel, ``values``, at time ``t`` [s] (non-decreasing) and return
        the first channel's max."""
        times, row = self._one
        times[0] = t
        row[0] = values
        if not self._push(self._ring, self._ends, self._state, times, row, self.window):
            self.push_many(times, row)  # refused: raises, or grows the rings and pushes it
        return self._state[2].item()

    def push_many(self, times: np.ndarray, values: np.ndarray) -> None:
        """:meth:`push` of each sample in turn: times (k,) [s], values (k, channels) (or (k,) for
        one channel), float64 arrays (made contiguous: the law is compiled for one layout)."""
        times = np.ascontiguousarray(times)
        values = np.ascontiguousarray(values.reshape(-1, 1) if values.ndim == 1 else values)
        done, n = 0, times.shape[0]
        while True:
            done += self._push(self._ring, self._ends, self._state, times[done:], values[done:], self.window)
            if done == n:
                return
            why = self._state[1]
            if why == NOT_FINITE:
                raise TestbedError(
                    f"SlidingWindowMax got a non-finite sample (t={times[done]}, value={values[done].tolist()})"
                )
            if why == TIME_BACK:
                raise TestbedError(f"SlidingWindowMax: time went back from {self._state[0]} to {times[done]} s")
            if self._fixed:
                raise TestbedError(
                    f"SlidingWindowMax: its storage holds {self._ring.shape[2]} samples a channel, and the "
                    f"{self.window} s window needs more at t = {times[done]} s; push samples further apart"
                )
            self._grow()  # FULL: that sample again, into the larger rings

    def _grow(self) -> None:
        """The rings twice as large, each deque laid out from its start."""
        channels, _, capacity = self._ring.shape
        ring = np.zeros((channels, 2, 2 * capacity))
        for c, (front, size) in enumerate(self._ends.astype(np.int64).tolist()):
            ring[c, :, :size] = self._ring[c][:, (front + np.arange(size)) % capacity]
        self._ring = ring
        self._ends[:, 0] = 0

    @property
    def value(self) -> float:
        """The first channel's supremum."""
        return self._state[2].item()

    @property
    def maxima(self) -> list[float]:
        """Each channel's supremum."""
        return self._state[2:].tolist()
