"""The streaming Butterworth low-pass every measurement passes through (docs/MODEL.md, the
measurement chain), with one source for its per-sample arithmetic: ``sos_filter.c``.

The step is one cascade of second-order sections in direct form II transposed, compiled once per
machine (one ctypes call per measurement: ~2.5 us against ~9 us for numpy operations on the
stacked channels, bench/bench_speed.py section 3). There is no hand-kept Python twin: where the C
cannot run (``TESTBED_NATIVE_SENSORS=0``, no C compiler, a library that does not load) the same
filter runs as ``scipy.signal.sosfilt`` with the state carried between samples, an independent
implementation of the same recursion (the tests hold the two together, ``tests/test_sensors.py``).
The sensor suite and the wing's flap-reaction correction both use :class:`ButterworthFilter`.
"""

from __future__ import annotations

import ctypes
import os
import warnings
from functools import cache
from pathlib import Path

import numpy as np

from testbed.core.butterworth import lowpass_sos
from testbed.core.cbuild import build_library, load_library
from testbed.core.types import TestbedError

SOURCE = Path(__file__).with_name("sos_filter.c")


def enabled() -> bool:
    """False where ``TESTBED_NATIVE_SENSORS=0`` asks for scipy's ``sosfilt`` instead of the C step."""
    return os.environ.get("TESTBED_NATIVE_SENSORS", "1") != "0"


_WARNED_SCIPY = False  # the scipy fallback was announced (once per process)


@cache
def _library() -> ctypes.CDLL | None:
    global _WARNED_SCIPY
    path = build_library("sensor_filter", SOURCE.read_text(), extra_flags=("-ffp-contract=off",))
    lib = load_library(path, "sos_step", instead="scipy.signal.sosfilt (the same filter, ~10x slower per sample)")
    if lib is None:
        _WARNED_SCIPY = _WARNED_SCIPY or path is not None  # the loader's warning named the fallback
        return None
    lib.sos_step.restype = None
    lib.sos_step.argtypes = [ctypes.c_int, ctypes.c_int] + [ctypes.c_void_p] * 4
    return lib


class CompiledSections:
    """``step(state, x) -> y``: one sample through the sections ``coef`` (n, 6) on a signal of
    ``dim`` components; ``state`` (n, 2, dim), C-contiguous float64, is updated in place."""

    def __init__(self, lib: ctypes.CDLL, coef: np.ndarray, dim: int) -> None:
        self._fn = lib.sos_step
        self.address = ctypes.cast(lib.sos_step, ctypes.c_void_p).value  # the C step's, for compiled callers
        self._coef = np.ascontiguousarray(coef, dtype=float)
        self._n, self._dim = int(self._coef.shape[0]), int(dim)
        self._x = np.zeros(dim)
        self._y = np.zeros(dim)
        self._ptrs = (self._coef.ctypes.data, self._x.ctypes.data, self._y.ctypes.data)
        self._state: np.ndarray | None = None
        self._state_ptr = 0

    @classmethod
    def build(cls, coef: np.ndarray, dim: int) -> CompiledSections | None:
        """The compiled step, or None (scipy's ``sosfilt`` runs) where disabled or not buildable."""
        if not enabled():
            return None
        lib = _library()
        return None if lib is None else cls(lib, coef, dim)

    def step(self, state: np.ndarray, x: np.ndarray) -> np.ndarray:
        if state is not self._state:  # a new state array (after a reset): take its address once
            if state.dtype != np.float64 or not state.flags.c_contiguous or state.shape != (self._n, 2, self._dim):
                raise ValueError(f"filter state must be C-contiguous float64 {(self._n, 2, self._dim)}")
            self._state, self._state_ptr = state, state.ctypes.data
        self._x[:] = x
        coef, xp, yp = self._ptrs
        self._fn(self._n, self._dim, coef, self._state_ptr, xp, yp)
        return self._y.copy()


def _scipy_step(sos: np.ndarray, state: np.ndarray, x: np.ndarray) -> np.ndarray:
    """One sample through ``scipy.signal.sosfilt``; ``state`` (n, 2, dim) is updated in place."""
    global _WARNED_SCIPY
    from scipy import signal  # only on this path: scipy.signal costs ~1 s to import

    if not _WARNED_SCIPY and enabled():
        _WARNED_SCIPY = True
        warnings.warn(
            "the sensor filter runs on scipy.signal.sosfilt (the compiled step is not available: "
            "install a C compiler, `make setup`); same filter, ~10x slower per sample",
            RuntimeWarning,
            stacklevel=3,
        )
    y, state[...] = signal.sosfilt(sos, x[None, :], axis=0, zi=state)
    return y[0]


class ButterworthFilter:
    """Streaming Butterworth low-pass on a vector signal (second-order sections, DF-II T).

    Designed as ``scipy.signal.butter(order, cutoff_hz, fs=sample_rate_hz, output="sos")``; the
    state starts at the steady state of the first sample, so a constant input passes without a
    start-up transient. ``what`` names the filter in the error a bad cut-off gets.
    """

    def __init__(
        self, *, cutoff_hz: float, sample_rate_hz: float, order: int = 2, dim: int, what: str = "filter"
    ) -> None:
        if not 0 < cutoff_hz < sample_rate_hz / 2:
            raise TestbedError(
                f"{what} cut-off {cutoff_hz:g} Hz must lie in (0, {sample_rate_hz / 2:g}) Hz "
                f"(below Nyquist of the {sample_rate_hz:g} Hz measurement rate)"
            )
        # scipy.signal.butter / sosfilt_zi, memoised: a flight does not import scipy.signal (~0.5-1.5 s)
        self.sos, self._zi_unit = lowpass_sos(order, cutoff_hz, sample_rate_hz)  # zi: (n_sections, 2), unit step
        self._state: np.ndarray | None = None
        self.dim = dim
        self._compiled = CompiledSections.build(self.sos, dim)  # None: scipy's sosfilt

    def reset(self) -> None:
        self._state = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Filter one sample x of shape (dim,), return the filtered sample (a new array)."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.dim,):
            raise ValueError(f"filter sample has shape {x.shape}; this filter takes ({self.dim},)")
        if self._state is None:
            self._state = np.ascontiguousarray(self._zi_unit[:, :, None] * x[None, None, :])
        if self._compiled is not None:
            return self._compiled.step(self._state, x)
        return _scipy_step(self.sos, self._state, x)
