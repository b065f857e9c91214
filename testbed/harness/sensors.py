"""Sampled, delayed, noisy and filtered measurements.

A :class:`SensorSuite` turns a plant's ideal readings (``Plant.read_sensors()``: channel name
-> array, noise-free, current) into what a controller sees:

* each channel is sampled at its own rate and held between samples,
* it is delayed by a whole number of physics steps,
* optional seeded white noise and a constant bias are added,
* every channel then passes through the same streaming low-pass filter (second-order
  Butterworth, 30 Hz by default) running at the suite's measurement rate, so INDI's
  increments are synchronised across channels.

Timing is in integer physics steps so rates and delays are exact; a rate or delay that is not
a whole multiple of the physics step is refused with the numbers that would fit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from operator import itemgetter

import numpy as np

from testbed.core import Measurement, TestbedError
from testbed.core.sos_filter import ButterworthFilter
from testbed.core.timing import steps_of_duration, steps_per_period


@dataclass(frozen=True)
class ChannelSpec:
    """One sensor channel. Units are the channel's own (SI)."""

    name: str
    dim: int
    rate_hz: float | None = None  # None: the suite's measurement rate
    delay_s: float = 0.0  # transport delay [s], whole physics steps
    noise_std: float | tuple[float, ...] = 0.0  # white-noise std per component
    bias: float | tuple[float, ...] = 0.0  # constant bias per component


@dataclass(frozen=True)
class SensorSuiteConfig:
    """Channels plus the shared measurement rate and low-pass filter."""

    channels: tuple[ChannelSpec, ...]
    rate_hz: float  # rate at which measurements reach the controller
    filter_cutoff_hz: float | None = 30.0  # None: no filtering (filtered == raw)
    filter_order: int = 2

    def with_noise(self, **noise_std: float | tuple[float, ...]) -> SensorSuiteConfig:
        """A copy with the noise std of the named channels changed."""
        unknown = set(noise_std) - {c.name for c in self.channels}
        if unknown:
            raise TestbedError(f"unknown sensor channel(s) {sorted(unknown)}; known: {[c.name for c in self.channels]}")
        chans = tuple(
            ChannelSpec(c.name, c.dim, c.rate_hz, c.delay_s, noise_std.get(c.name, c.noise_std), c.bias)
            for c in self.channels
        )
        return SensorSuiteConfig(chans, self.rate_hz, self.filter_cutoff_hz, self.filter_order)


@dataclass
class _Channel:
    spec: ChannelSpec
    period: int  # physics steps between samples
    delay: int  # physics steps
    noise_std: np.ndarray
    bias: np.ndarray
    pending: dict[int, np.ndarray] = field(default_factory=dict)  # sample step -> reading
    held: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.shape = (self.spec.dim,)
        self.noisy = bool(self.noise_std.any())


class SensorSuite:
    """Turns ideal plant readings into delayed, noisy, filtered :class:`Measurement`s.

    The loop asks :meth:`needs_reading` each physics step; when true it passes the plant's
    ideal readings to :meth:`capture`. When :meth:`measurement_due` it calls :meth:`measure`.
    """

    def __init__(self, config: SensorSuiteConfig, *, physics_dt: float, rng: np.random.Generator) -> None:
        self.config = config
        self.physics_dt = physics_dt
        self.period = steps_per_period(config.rate_hz, physics_dt, what="sensor measurement rate")
        self._rng = rng
        self._channels: dict[str, _Channel] = {}
        for spec in config.channels:
            period = (
                self.period
                if spec.rate_hz is None
                else steps_per_period(spec.rate_hz, physics_dt, what=f"sensor '{spec.name}' rate")
            )
            delay = steps_of_duration(spec.delay_s, physics_dt, what=f"sensor '{spec.name}' delay")
            self._channels[spec.name] = _Channel(
                spec,
                period,
                delay,
                np.broadcast_to(np.asarray(spec.noise_std, float), (spec.dim,)).copy(),
                np.broadcast_to(np.asarray(spec.bias, float), (spec.dim,)).copy(),
            )
        # One filter over all channels stacked: the same filter on every channel, one call.
        self._slices: dict[str, slice] = {}
        start = 0
        for name, ch in self._channels.items():
            self._slices[name] = slice(start, start + ch.spec.dim)
            start += ch.spec.dim
        self._filter = (
            None
            if config.filter_cutoff_hz is None
            else ButterworthFilter(
                cutoff_hz=config.filter_cutoff_hz, sample_rate_hz=config.rate_hz, order=config.filter_order, dim=start
            )
        )
        # Which channels sample at each phase of the common cycle: O(1) per physics step.
        cycle = self.period
        for ch in self._channels.values():
            cycle = math.lcm(cycle, ch.period)
        self._cycle = cycle
        self._sampling_at = [
            tuple((name, ch) for name, ch in self._channels.items() if (phase + ch.delay) % ch.period == 0)
            for phase in range(cycle)
        ]
        # Every channel sampled at the measurement rate without delay (the usual suite): each
        # measurement is the reading just taken, so :meth:`tick` builds it in one pass
        # (:meth:`_measure_now`) instead of storing and fetching each channel's sample.
        self._direct = (
            bool(self._channels)
            and all(ch.delay == 0 and ch.period == self.period for ch in self._channels.values())
            and type(self).capture is SensorSuite.capture
            and type(self).measure is SensorSuite.measure
        )
        self._names = tuple(self._channels)
        # ideal readings -> the channels' readings, a tuple in channel order
        self._readings = itemgetter(*self._names) if len(self._names) > 1 else lambda ideal: (ideal[self._names[0]],)
        self._dims = [ch.spec.dim for ch in self._channels.values()]
        self._slice_list = list(self._slices.values())
        self._noisy = tuple((self._slices[name], ch) for name, ch in self._channels.items() if ch.noisy)
        self._bias = np.concatenate([ch.bias for ch in self._channels.values()]) if self._channels else np.zeros(0)

    @property
    def channel_names(self) -> tuple[str, ...]:
        return tuple(self._channels)

    def reset(self, rng: np.random.Generator | None = None) -> None:
        if rng is not None:
            self._rng = rng
        for ch in self._channels.values():
            ch.pending.clear()
            ch.held = None
        if self._filter is not None:
            self._filter.reset()

    def needs_reading(self, step: int) -> bool:
        """True if some channel samples the plant at physics step ``step`` (every channel
        samples at step 0: the first sample a delayed channel reads until its delay has passed)."""
        return step == 0 or bool(self._sampling_at[step % self._cycle])

    def capture(self, step: int, ideal: Mapping[str, np.ndarray]) -> None:
        """Store the ideal readings taken at ``step`` for the channels that sample now."""
        for name, ch in self._channels.items() if step == 0 else self._sampling_at[step % self._cycle]:
            try:
                value = np.asarray(ideal[name], dtype=float)  # not kept: the sum below is a new array
            except KeyError:
                raise TestbedError(
                    f"the plant provides no sensor channel '{name}'; it provides "
                    f"{sorted(ideal)}: fix the sensor suite configuration"
                ) from None
            if value.shape != ch.shape:
                value = value.reshape(ch.shape)
            if ch.noisy:
                value = value + self._rng.normal(0.0, 1.0, ch.spec.dim) * ch.noise_std
            ch.pending[step + ch.delay] = value + ch.bias

    def measurement_due(self, step: int) -> bool:
        return step % self.period == 0

    def tick(self, step: int, read: Callable[[], Mapping[str, np.ndarray]]) -> Measurement | None:
        """The sensor schedule of one physics step, as the loop and the environments run it:
        sample the plant (``read()``, its ideal readings) if a channel samples now, and return
        the measurement if one is due now (else None). (:meth:`needs_reading` and
        :meth:`measurement_due`, inlined: this runs at every physics step.)"""
        if self._direct:
            return None if step % self.period else self._measure_now(step, read())
        if step == 0 or self._sampling_at[step % self._cycle]:
            self.capture(step, read())
        return self.measure(step) if step % self.period == 0 else None

    def _measure_now(self, step: int, ideal: Mapping[str, np.ndarray]) -> Measurement:
        """:meth:`capture` then :meth:`measure` at ``step``, for a suite whose every channel is read
        now (``_direct``): the same arithmetic per element (reading + noise, then + bias) and the
        same noise draws, channel by channel, on the stacked channels; the raw readings are views
        of the stacked ones. Anything unusual (a missing channel, a shape to fix) takes the two
        calls, which say what is wrong."""
        try:
            parts = self._readings(ideal)
            # 1-D readings of the channels' sizes (len() of a 0-d reading raises TypeError; a (3, 1)
            # among 1-D ones fails the concatenation, all of them 2-D the ndim test)
            stacked = np.concatenate(parts, dtype=float) if list(map(len, parts)) == self._dims else None
        except (KeyError, TypeError, ValueError):
            stacked = None
        if stacked is None or stacked.ndim != 1:
            self.capture(step, ideal)
            return self.measure(step)
        for sl, ch in self._noisy:
            stacked[sl] += self._rng.normal(0.0, 1.0, ch.spec.dim) * ch.noise_std
        stacked += self._bias
        filtered = None if self._filter is None else self._filter(stacked)
        return self._stacked_measurement(step * self.physics_dt, stacked, filtered)

    def _stacked_measurement(self, time: float, raw: np.ndarray, filtered: np.ndarray | None) -> Measurement:
        """The Measurement at ``time`` [s] of the stacked raw and filtered readings (n,) (filtered
        None: no filter, the raw ones): each channel a view of them."""
        names, slices = self._names, self._slice_list
        raw_channels = dict(zip(names, map(raw.__getitem__, slices)))
        if filtered is None:
            return Measurement(time=time, raw=raw_channels, filtered=raw_channels)
        return Measurement(time=time, raw=raw_channels, filtered=dict(zip(names, map(filtered.__getitem__, slices))))

    def measure(self, step: int) -> Measurement:
        """The measurement at physics step ``step`` (raw: sample-and-hold; filtered)."""
        raw: dict[str, np.ndarray] = {}
        for name, ch in self._channels.items():
            fresh = ch.pending.pop(step, None) if len(ch.pending) == 1 else None  # the common case
            if fresh is not None:
                ch.held = fresh
                raw[name] = fresh
                continue
            ready = [k for k in ch.pending if k <= step]
            if ready:
                ch.held = ch.pending[max(ready)]
                for k in ready:
                    del ch.pending[k]
            elif ch.held is None:
                # Before the first delayed sample arrives the sensor reads its first sample.
                ch.held = ch.pending.pop(min(ch.pending), None) if ch.pending else None
                if ch.held is None:
                    raise TestbedError(
                        f"sensor '{name}' has no sample at step {step}: call capture() "
                        "for every step where needs_reading() is true"
                    )
            raw[name] = ch.held
        if self._filter is None:
            filtered = raw
        else:
            stacked = self._filter(np.concatenate(list(raw.values())))
            filtered = {name: stacked[sl] for name, sl in self._slices.items()}
        return Measurement(time=step * self.physics_dt, raw=raw, filtered=filtered)


def channel_by_name(channels: Sequence[ChannelSpec], name: str) -> ChannelSpec:
    for c in channels:
        if c.name == name:
            return c
    raise TestbedError(f"unknown sensor channel '{name}'; known: {[c.name for c in channels]}")
