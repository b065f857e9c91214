"""Sensor sampling, delay, noise and the streaming Butterworth filter."""

import numpy as np
import pytest
from scipy import signal

from testbed.core import TestbedError
from testbed.harness.sensors import ButterworthFilter, ChannelSpec, SensorSuite, SensorSuiteConfig, steps_per_period


def _ideal(k):
    return {"a": np.array([np.sin(0.05 * k), k * 1.0]), "b": np.array([2.0 * k])}


def _run(suite, n):
    out = []
    for k in range(n):
        if suite.needs_reading(k):
            suite.capture(k, _ideal(k))
        if suite.measurement_due(k):
            out.append((k, suite.measure(k)))
    return out


def test_streaming_filter_equals_scipy_sosfilt(rng):
    x = rng.standard_normal((400, 3)) + 5.0
    f = ButterworthFilter(cutoff_hz=30.0, sample_rate_hz=250.0, order=2, dim=3)
    ours = np.array([f(xi) for xi in x])
    zi = signal.sosfilt_zi(f.sos)[:, :, None] * x[0][None, None, :]
    ref, _ = signal.sosfilt(f.sos, x, axis=0, zi=zi)
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12)
    # and it is a low-pass with unit DC gain: a constant passes unchanged
    g = ButterworthFilter(cutoff_hz=30.0, sample_rate_hz=250.0, dim=1)
    assert all(g(np.array([3.0]))[0] == pytest.approx(3.0, abs=1e-12) for _ in range(50))


@pytest.mark.parametrize("order", [2, 4])
def test_compiled_filter_step_equals_scipy_sosfilt_fallback(rng, monkeypatch, order):
    """The C step (the flights' path) against its fallback, scipy's own sosfilt carried sample by
    sample: two implementations of one recursion. A wrong coefficient slot, a lost state update,
    a state not followed across a reset or an output aliased to the filter's buffer fails here."""
    x = rng.standard_normal((300, 20)) + np.r_[np.zeros(19), 9.81]  # one channel far from zero
    compiled = ButterworthFilter(cutoff_hz=30.0, sample_rate_hz=250.0, order=order, dim=20)
    assert compiled._compiled is not None  # a C compiler is part of the set-up (make setup)
    monkeypatch.setenv("TESTBED_NATIVE_SENSORS", "0")
    fallback = ButterworthFilter(cutoff_hz=30.0, sample_rate_hz=250.0, order=order, dim=20)
    assert fallback._compiled is None
    for k, xi in enumerate(x):
        if k == 150:  # a reset starts a new state array: the compiled step must follow it
            compiled.reset(), fallback.reset()
        np.testing.assert_allclose(compiled(xi), fallback(xi), rtol=1e-14, atol=1e-14)
    assert not np.shares_memory(compiled(x[0]), compiled(x[1]))  # each output its own array
    with pytest.raises(ValueError, match=r"shape \(3,\); this filter takes \(20,\)"):
        compiled(np.zeros(3))


def test_filter_attenuates_above_cutoff():
    fs = 250.0
    f = ButterworthFilter(cutoff_hz=30.0, sample_rate_hz=fs, dim=1)
    t = np.arange(2000) / fs
    y = np.array([f(np.array([np.sin(2 * np.pi * 100.0 * ti)]))[0] for ti in t])
    # second-order Butterworth at 100 Hz (bilinear, fs = 250 Hz): |H| well below 0.1
    assert np.abs(y[500:]).max() < 0.1


def test_delay_is_exactly_the_requested_physics_steps():
    cfg = SensorSuiteConfig(
        (ChannelSpec("a", 2, delay_s=0.004), ChannelSpec("b", 1)), rate_hz=250.0, filter_cutoff_hz=None
    )
    out = _run(SensorSuite(cfg, physics_dt=0.002, rng=np.random.default_rng(0)), 40)
    for k, m in out[2:]:
        assert m.raw["a"][1] == k - 2  # 4 ms = 2 physics steps late
        assert m.raw["b"][0] == 2.0 * k  # undelayed channel


def test_slow_channel_is_sampled_and_held():
    cfg = SensorSuiteConfig(
        (ChannelSpec("a", 2, rate_hz=50.0), ChannelSpec("b", 1)), rate_hz=250.0, filter_cutoff_hz=None
    )
    out = _run(SensorSuite(cfg, physics_dt=0.002, rng=np.random.default_rng(0)), 60)
    for k, m in out:
        assert m.raw["a"][1] == (k // 10) * 10  # 50 Hz = every 10 physics steps, held between


def test_noise_is_seeded_and_has_the_requested_std():
    cfg = SensorSuiteConfig(
        (ChannelSpec("a", 2, noise_std=(0.1, 0.0)), ChannelSpec("b", 1)), rate_hz=250.0, filter_cutoff_hz=None
    )
    runs = [
        [
            m.raw["a"] - _ideal(k)["a"]
            for k, m in _run(SensorSuite(cfg, physics_dt=0.002, rng=np.random.default_rng(s)), 8000)
        ]
        for s in (1, 1, 2)
    ]
    a, b, c = (np.array(r) for r in runs)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a[:, 0].std() == pytest.approx(0.1, rel=0.05)
    assert np.all(a[:, 1] == 0.0)


def test_rates_that_do_not_fit_the_physics_step_are_refused():
    with pytest.raises(TestbedError, match="not the physics rate"):
        steps_per_period(300.0, 0.002, what="sensor rate")
    with pytest.raises(TestbedError, match="whole number of physics steps"):
        SensorSuite(
            SensorSuiteConfig((ChannelSpec("a", 1, delay_s=0.003),), rate_hz=250.0),
            physics_dt=0.002,
            rng=np.random.default_rng(0),
        )


def test_unknown_channel_names_are_refused():
    cfg = SensorSuiteConfig((ChannelSpec("nope", 1),), rate_hz=250.0)
    suite = SensorSuite(cfg, physics_dt=0.002, rng=np.random.default_rng(0))
    with pytest.raises(TestbedError, match="no sensor channel 'nope'"):
        suite.capture(0, _ideal(0))
    with pytest.raises(TestbedError, match="unknown sensor channel"):
        cfg.with_noise(gyro=0.1)


def test_the_default_filter_is_second_order():
    """§VII-A: "a second-order Butterworth low-pass filter with a 30 Hz cut-off": one section."""
    f = ButterworthFilter(cutoff_hz=30.0, sample_rate_hz=250.0, dim=1)
    b, a = signal.butter(2, 30.0, fs=250.0)
    assert f.sos.shape == (1, 6)
    np.testing.assert_allclose(f.sos[0], np.r_[b, a], rtol=1e-12)


def test_readings_of_any_shape_with_the_channel_size_are_taken_flat():
    """A plant may hand a channel as (3, 1) or (1, 3) (a column from a Jacobian, a row of a
    matrix): the measurement is the flat (3,) reading, the same as from a (3,) array."""
    cfg = SensorSuiteConfig(channels=(ChannelSpec("v", 3),), rate_hz=500.0, filter_cutoff_hz=None)
    flat, shaped = (SensorSuite(cfg, physics_dt=0.002, rng=np.random.default_rng(0)) for _ in range(2))
    for suite, value in ((flat, np.array([1.0, 2.0, 3.0])), (shaped, np.array([[1.0], [2.0], [3.0]]))):
        suite.capture(0, {"v": value})
    a, b = flat.measure(0)["v"], shaped.measure(0)["v"]
    assert b.shape == (3,)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("cutoff", [30.0, None])
def test_tick_of_an_undelayed_suite_equals_capture_then_measure(cutoff):
    """A suite whose channels are all read at the measurement rate without delay builds each
    measurement in one pass (``tick``); it must be the measurement that ``capture`` then
    ``measure`` give, to the bit: the same noise draws in the same channel order, noise before
    bias, the same filter input. A swapped channel order, a draw skipped for a noise-free
    channel, a bias added before the noise or a missed filter step would all show."""
    cfg = SensorSuiteConfig(
        (
            ChannelSpec("a", 2, noise_std=(0.1, 0.3), bias=(0.5, -0.25)),
            ChannelSpec("b", 1, bias=1e-3),
            ChannelSpec("c", 3, noise_std=0.02),
        ),
        rate_hz=250.0,
        filter_cutoff_hz=cutoff,
    )

    def ideal(k):
        return {**_ideal(k), "c": np.array([1.0, -2.0, 0.1 * k]), "unused": np.zeros(2)}

    fast, slow = (SensorSuite(cfg, physics_dt=0.002, rng=np.random.default_rng(7)) for _ in range(2))
    assert fast._direct
    ticked = [(k, m) for k in range(60) if (m := fast.tick(k, lambda k=k: ideal(k))) is not None]
    two_calls = []
    for k in range(60):
        if slow.needs_reading(k):
            slow.capture(k, ideal(k))
        if slow.measurement_due(k):
            two_calls.append((k, slow.measure(k)))
    assert [k for k, _ in ticked] == [k for k, _ in two_calls] == list(range(0, 60, 2))
    for (_, m), (_, n) in zip(ticked, two_calls):
        assert m.time == n.time and list(m.raw) == list(n.raw) == ["a", "b", "c"]
        for name in ("a", "b", "c"):
            np.testing.assert_array_equal(m.raw[name], n.raw[name])
            np.testing.assert_array_equal(m.filtered[name], n.filtered[name])


def test_tick_of_an_undelayed_suite_takes_odd_readings_and_names_a_missing_channel():
    """The one-pass measurement falls back to ``capture`` for what it does not handle: a (3, 1)
    reading is taken flat, and a missing channel gets capture's error."""
    cfg = SensorSuiteConfig((ChannelSpec("v", 3), ChannelSpec("w", 1)), rate_hz=500.0, filter_cutoff_hz=None)
    suite = SensorSuite(cfg, physics_dt=0.002, rng=np.random.default_rng(0))
    m = suite.tick(0, lambda: {"v": np.array([[1.0], [2.0], [3.0]]), "w": np.array([4.0])})
    np.testing.assert_array_equal(m.raw["v"], [1.0, 2.0, 3.0])
    with pytest.raises(TestbedError, match="no sensor channel 'w'"):
        suite.tick(1, lambda: {"v": np.zeros(3)})
    # every reading 2-D, a (1, 3) row, a scalar: each taken as capture takes it
    single = SensorSuite(
        SensorSuiteConfig((ChannelSpec("v", 3),), rate_hz=500.0, filter_cutoff_hz=None),
        physics_dt=0.002,
        rng=np.random.default_rng(0),
    )
    for k, value in enumerate((np.array([[1.0], [2.0], [3.0]]), np.array([[1.0, 2.0, 3.0]]), [1.0, 2.0, 3.0])):
        np.testing.assert_array_equal(single.tick(k, lambda value=value: {"v": value}).raw["v"], [1.0, 2.0, 3.0])
    scalar = SensorSuite(
        SensorSuiteConfig((ChannelSpec("s", 1),), rate_hz=500.0, filter_cutoff_hz=None),
        physics_dt=0.002,
        rng=np.random.default_rng(0),
    )
    np.testing.assert_array_equal(scalar.tick(0, lambda: {"s": 2.5}).raw["s"], [2.5])


def test_stacked_channels_read_as_the_eager_measurements_dicts():
    """The compiled segment's lazy Measurement (StackedChannels) against the one the suite builds
    for the Python loop: the same keys in order, the same values, and views of the stacked reading."""
    from testbed.core import StackedChannels

    slices = {"gyro": slice(0, 3), "attitude": slice(3, 7), "rotor_speed": slice(7, 11)}
    stacked = np.arange(11.0)
    lazy = StackedChannels(stacked, slices)
    eager = {name: stacked[sl] for name, sl in slices.items()}
    assert list(lazy) == list(eager) and len(lazy) == 3 and "gyro" in lazy and "position" not in lazy
    for name in eager:
        np.testing.assert_array_equal(lazy[name], eager[name])
        assert np.shares_memory(lazy[name], stacked)
    assert {k: v.tolist() for k, v in dict(lazy).items()} == {k: v.tolist() for k, v in eager.items()}
    with pytest.raises(KeyError):
        lazy["position"]
