"""Residues (41)-(42), sliding-window suprema, tightened sets (45)-(46), Lipschitz constant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.tightening import (
    ConstraintTightener,
    SlidingWindowMax,
    TighteningConfig,
    estimate_lipschitz,
    input_bounds,
    input_residue,
    lipschitz_upper_bound,
    rate_bounds,
    rate_jacobian,
    rotational_dynamics,
    torque_residue,
)
from testbed.core import TestbedError
from testbed.core.quadrotor_params import QuadrotorParams

PARAMS = QuadrotorParams()
CONFIG = TighteningConfig()  # L = 17 1/s, T = 1 s, N = 20, Ω_max = 15 rad/s, floor 7.5 rad/s


# --------------------------------------------------------------------------- residues
def test_residues_match_hand_computation():
    inertia = np.diag([2.0, 4.0, 5.0])
    value = torque_residue(
        inertia=inertia,
        torque_ext=np.array([1.0, 0.0, 0.0]),
        torque_alloc=np.array([1.0, 4.0, 2.0]),
        torque_nmpc=np.array([0.0, 0.0, 2.0]),
    )
    assert value == pytest.approx(math.hypot(1.0, 1.0))  # I⁻¹ [2, 4, 0] = [1, 1, 0]
    assert input_residue(
        thrusts_cmd=np.array([1.0, 2.0, 3.0, 4.0]), thrusts_nmpc=np.array([1.0, 2.0, 0.0, 0.0])
    ) == pytest.approx(5.0)


# --------------------------------------------------------------------------- sliding window
@pytest.mark.parametrize("compiled", [False, True], ids=["interpreted", "compiled"])
def test_sliding_window_supremum_matches_brute_force(compiled):
    """Against the maximum over the window's samples, on repeated times and gaps: the deque outgrows
    its first ring of 8 (up to 16 samples in 0.03 s here), compiled (numba) or not."""
    rng = np.random.default_rng(0)
    window = 0.03
    swm = SlidingWindowMax(window=window, compiled=compiled)
    times = np.cumsum(rng.choice([0.0, 0.002, 0.004, 0.011], size=400))  # repeats, gaps
    values = rng.exponential(1.0, size=400)
    for i, (t, v) in enumerate(zip(times, values)):
        got = swm.push(t, v)
        in_window = t - times[: i + 1] < window - 1e-9  # (t - W, t], a sample on the open end out
        assert got == values[: i + 1][in_window].max()
        assert swm.value == got


@pytest.mark.parametrize("compiled", [False, True], ids=["interpreted", "compiled"])
def test_a_batch_of_samples_is_the_same_as_pushing_them_in_turn(compiled):
    """push_many against push one by one: the same supremum after every batch, batches of 0 to 9
    samples across ring growth; a refused sample in a batch raises what push raises and keeps the
    samples before it (as pushing them in turn would have)."""
    rng = np.random.default_rng(1)
    times = np.cumsum(rng.choice([0.0, 0.001, 0.004, 0.02], size=300))
    values = rng.exponential(1.0, size=300)
    one, many = SlidingWindowMax(window=0.03), SlidingWindowMax(window=0.03, compiled=compiled)
    start = 0
    while start < times.size:
        stop = min(times.size, start + int(rng.integers(0, 10)))
        for t, v in zip(times[start:stop].tolist(), values[start:stop].tolist()):
            one.push(t, v)
        many.push_many(times[start:stop], values[start:stop])
        assert many.value == one.value
        start = stop
    for bad, match in ((np.nan, "non-finite"), (-1.0, "back")):
        window = SlidingWindowMax(window=0.03, compiled=compiled)
        t_bad = times[-1] + 0.001 if np.isnan(bad) else bad
        with pytest.raises(TestbedError, match=match):
            window.push_many(np.array([times[-1], t_bad, times[-1] + 0.002]), np.array([5.0, bad, 9.0]))
        assert window.value == 5.0  # the sample before the refused one is in, the one after it not


@pytest.mark.parametrize("compiled", [False, True], ids=["interpreted", "compiled"])
def test_channels_on_one_time_axis_are_windows_of_their_own(compiled):
    """Two channels sampled together (the tightener's τ_res and u_res) against one window each, in
    batches across ring growth; a sample with one non-finite channel is refused for both."""
    rng = np.random.default_rng(2)
    times = np.cumsum(rng.choice([0.0, 0.002, 0.004, 0.03], size=200))
    values = np.column_stack([rng.exponential(1.0, 200), np.sort(rng.exponential(1.0, 200))[::-1]])
    pair = SlidingWindowMax(window=0.03, channels=2, compiled=compiled)
    alone = [SlidingWindowMax(window=0.03), SlidingWindowMax(window=0.03)]
    for start in range(0, 200, 7):
        rows = np.zeros((7, 5))[: times[start : start + 7].size]
        rows[:, 2:4] = values[start : start + 7]
        pair.push_many(times[start : start + 7], rows[:, 2:4])  # columns of a table, as the segment's
        for c, window in enumerate(alone):
            window.push_many(times[start : start + 7], values[start : start + 7, c])
        assert pair.maxima == [window.value for window in alone]
    with pytest.raises(TestbedError, match="non-finite"):
        pair.push(times[-1] + 0.001, 1e3, np.nan)
    assert pair.maxima == [window.value for window in alone]
    assert pair.push(times[-1] + 0.001, 1e3, 1e3) == 1e3 and pair.maxima == [1e3, 1e3]


def test_a_window_in_given_storage_says_when_it_is_full():
    """Storage from outside (a compiled tick's workspace) cannot grow: a deque that needs more
    samples than it holds is an error that says so, after the samples that fit."""
    from controllers.sliding_window import WindowStorage

    storage = WindowStorage(np.zeros((1, 2, 3)), np.zeros((1, 2)), np.zeros(3), fixed=True)
    window = SlidingWindowMax(window=1.0, storage=storage)
    for k, value in enumerate((5.0, 4.0, 3.0)):  # decreasing inside the window: all three kept
        window.push(0.1 * k, value)
    assert window.value == 5.0 and storage.state[2] == 5.0
    with pytest.raises(TestbedError, match="holds 3 samples a channel"):
        window.push(0.3, 2.0)
    assert window.push(0.35, 9.0) == 9.0  # a larger value clears the deque: room again


@pytest.mark.parametrize("compiled", [False, True], ids=["interpreted", "compiled"])
def test_a_ring_that_wrapped_grows_in_order(compiled):
    """A deque laid around the end of its ring (its front moved on by evictions) when it outgrows
    it: after the growth the suprema still match the brute force (a re-layout out of order would not)."""
    window = SlidingWindowMax(window=0.05, compiled=compiled)
    times, values = [], []
    for k in range(90):  # a falling run: 5 samples a window, evicted in turn; then 50 a window
        t, v = (0.01 * k if k < 30 else 0.3 + 0.001 * (k - 30)), 1000.0 - k
        times.append(t)
        values.append(v)
        got = window.push(t, v)
        inside = [x for tx, x in zip(times, values) if t - tx < 0.05 - 1e-9]
        assert got == max(inside), k
    assert window._ring.shape[2] > 8  # it grew


def test_equal_samples_take_one_place_and_the_open_end_is_open():
    from controllers.sliding_window import WindowStorage

    storage = WindowStorage(np.zeros((1, 2, 2)), np.zeros((1, 2)), np.zeros(3), fixed=True)
    window = SlidingWindowMax(window=1.0, storage=storage)
    for k in range(5):  # the same value again pops its twin: no room needed
        assert window.push(0.01 * k, 2.0) == 2.0
    edge = SlidingWindowMax(window=1.0)
    edge.push(1e-9, 5.0)
    assert edge.push(1.0, 1.0) == 1.0  # 1e-9 is exactly the open end 1.0 - 1.0 + 1e-9: out
    with pytest.raises(TestbedError, match="of 2 channels given storage of 1"):
        SlidingWindowMax(window=1.0, channels=2, storage=storage)


def test_sliding_window_at_250_hz_spans_eight_samples_and_resets():
    swm = SlidingWindowMax(window=0.03)
    swm.push(0.0, 10.0)
    for k in range(1, 8):
        assert swm.push(k * 0.004, 1.0) == 10.0  # 0.028 s old: still inside
    assert swm.push(8 * 0.004, 1.0) == 1.0  # 0.032 s old: gone
    swm.reset()
    assert swm.value == 0.0
    assert swm.push(0.001, 3.0) == 3.0  # before the last time of before the reset: a new window
    with pytest.raises(TestbedError):
        swm.push(0.002, np.nan)
    swm.push(1.0, 0.0)
    with pytest.raises(TestbedError, match="back from 1.0 to 0.5 s"):
        swm.push(0.5, 0.0)


# --------------------------------------------------------------------------- tightened sets
def test_rate_bounds_match_hand_computed_values_and_floor():
    bounds = rate_bounds(residue_sup=2.0, config=CONFIG)
    assert bounds.bound.shape == (21,)
    assert bounds.bound[0] == pytest.approx(15.0)
    # k = 1: 15 - (2/17)(e^0.85 - 1) = 15 - 0.117647059 * 1.339646852
    assert bounds.bound[1] == pytest.approx(14.842394488, abs=1e-8)
    for k in range(21):
        raw = 15.0 - 2.0 / 17.0 * (math.exp(17.0 * k * 0.05) - 1.0)
        assert bounds.bound[k] == pytest.approx(max(raw, 7.5), rel=1e-12)
    # (2/17)(e^{0.85 k} - 1) > 7.5  <=>  k > ln(64.75)/0.85 = 4.906: floored from k = 5 on
    np.testing.assert_array_equal(bounds.floor_hit, np.arange(21) >= 5)
    assert np.all(bounds.bound >= CONFIG.rate_floor_value)


def test_zero_residue_gives_the_nominal_sets():
    rates = rate_bounds(residue_sup=0.0, config=CONFIG)
    np.testing.assert_array_equal(rates.bound, 15.0)
    assert not rates.floor_hit.any()
    box = input_bounds(residue_sup=0.0, u_min=0.0, u_max=8.5, config=CONFIG)
    assert (box.lo, box.hi, box.floor_hit) == (0.0, 8.5, False)


def test_input_box_shrinks_by_the_residue_with_a_width_floor():
    box = input_bounds(residue_sup=1.0, u_min=0.0, u_max=8.5, config=CONFIG)
    assert (box.lo, box.hi) == pytest.approx((1.0, 7.5)) and not box.floor_hit
    # floor: keep 60 % of the width -> at most 0.2 * 8.5 = 1.7 N per side
    box = input_bounds(residue_sup=5.0, u_min=0.0, u_max=8.5, config=CONFIG)
    assert (box.lo, box.hi) == pytest.approx((1.7, 6.8)) and box.floor_hit
    assert box.lo < PARAMS.hover_thrust < box.hi  # hover stays feasible
    for residue in np.random.default_rng(1).exponential(5.0, size=50):
        box = input_bounds(residue_sup=residue, u_min=0.0, u_max=8.5, config=CONFIG)
        assert box.lo < box.hi


def test_tightener_uses_window_suprema_and_counts_floor_hits():
    tightener = ConstraintTightener(PARAMS)
    tightener.update(t=0.0, torque_residue=2.0, input_residue=5.0)
    tightener.update(t=0.004, torque_residue=0.5, input_residue=0.1)
    sets = tightener.sets()
    assert sets.torque_residue_sup == 2.0 and sets.input_residue_sup == 5.0
    assert sets.rate.bound[1] == pytest.approx(14.842394488, abs=1e-8)
    assert tightener.floor_stats == {"sets": 1, "rate_floor_sets": 1, "rate_floor_stages": 16, "input_floor_sets": 1}
    tightener.update(t=0.04, torque_residue=0.0, input_residue=0.0)  # both large ones expired
    sets = tightener.sets()
    assert sets.torque_residue_sup == 0.0 and sets.inputs.lo == 0.0
    assert tightener.floor_stats["sets"] == 2 and tightener.floor_stats["rate_floor_sets"] == 1
    tightener.reset()
    assert tightener.floor_stats["sets"] == 0


def test_bad_residues_and_configs_are_rejected():
    with pytest.raises(TestbedError):
        rate_bounds(residue_sup=np.nan, config=CONFIG)
    with pytest.raises(TestbedError):
        input_bounds(residue_sup=-1.0, u_min=0.0, u_max=8.5, config=CONFIG)
    with pytest.raises(TestbedError):
        TighteningConfig(input_min_width_fraction=0.0)
    for torque, thrust, what in ((-1.0, 0.0, "rate"), (0.0, -1.0, "input")):  # residues handed to update()
        tightener = ConstraintTightener(PARAMS)
        tightener.update(t=0.0, torque_residue=torque, input_residue=thrust)
        with pytest.raises(TestbedError, match=f"{what} tightening needs a finite residue >= 0"):
            tightener.sets()
    with pytest.raises(TestbedError, match="non-finite"):
        tightener.update(t=0.01, torque_residue=np.inf, input_residue=0.0)


# --------------------------------------------------------------------------- Lipschitz
def test_rate_jacobian_matches_finite_differences():
    rate, thrusts = np.array([3.0, -7.0, 11.0]), np.full((1, 4), 2.0)
    h = 1e-6
    numeric = np.column_stack(
        [
            (
                rotational_dynamics(PARAMS, (rate + h * e)[None], thrusts)
                - rotational_dynamics(PARAMS, (rate - h * e)[None], thrusts)
            )[0]
            / (2 * h)
            for e in np.eye(3)
        ]
    )
    np.testing.assert_allclose(rate_jacobian(PARAMS, rate), numeric, atol=1e-6)


def test_lipschitz_estimate_is_reproducible_and_bounded():
    first = estimate_lipschitz(PARAMS, n_samples=10000, rng=np.random.default_rng(7))
    again = estimate_lipschitz(PARAMS, n_samples=10000, rng=np.random.default_rng(7))
    other = estimate_lipschitz(PARAMS, n_samples=10000, rng=np.random.default_rng(8))
    assert first == again
    bound = lipschitz_upper_bound(PARAMS)
    # crude bound: ||I⁻¹|| (||[Ω]× I|| + ||[IΩ]×||) <= (2 I_max / I_min) sqrt(3) Ω_max
    crude = 2 * max(PARAMS.inertia) / min(PARAMS.inertia) * math.sqrt(3) * 15.0
    assert first <= bound <= crude and other <= bound
    # the thesis reports L = 17 from the same procedure; a sampled max is below the sup
    assert 15.0 < first < bound and abs(first - other) < 2.0


def test_torque_residue_of_an_exact_allocation_is_the_tilt_acceleration():
    """(41) with (48), (53) and an exact allocation: τ_res = ||I_v⁻¹ τ_tilt|| (thesis §4.4.1)."""
    from controllers.allocation import RotorAllocator
    from controllers.indi import FilteredSignals, NmpcSetpoint, TiltPrioritizedGains, TiltPrioritizedINDI
    from testbed.core.rotations import quat_from_axis_angle

    gains = TiltPrioritizedGains(normalise_to_disturbance=False)
    indi = TiltPrioritizedINDI(PARAMS, dt=0.004, gains=gains)
    alloc = RotorAllocator(PARAMS)
    omega_f = np.array([1150.0, 1120.0, 1180.0, 1140.0])
    indi.reset(rotor_speed=omega_f - 5.0, rate=np.array([0.2, -0.1, 0.05]))
    alloc.reset(omega_prev=omega_f)
    signals = FilteredSignals(
        specific_force=np.array([0.4, -0.3, 9.9]),
        rate=np.array([0.3, -0.2, 0.1]),
        rate_dot=np.array([1.0, -2.0, 0.5]),
        rotor_speed=omega_f,
        quat=quat_from_axis_angle(np.array([1.0, 0.5, 0.0]), 0.1),
    )
    setpoint = NmpcSetpoint(
        thrusts=np.array([1.9, 1.8, 1.85, 1.9]), rate=np.zeros(3), quat=np.array([1.0, 0.0, 0.0, 0.0])
    )
    out = indi.step(signals=signals, setpoint=setpoint)
    result = alloc.allocate(thrust=out.thrust, torque=out.torque)
    assert result.info["path"] == "exact"
    tau_res = torque_residue(
        inertia=PARAMS.inertia_matrix,
        torque_ext=out.disturbance.torque,
        torque_alloc=result.wrench[1:4],
        torque_nmpc=out.torque_nmpc,
    )
    assert np.linalg.norm(out.tilt.tilt_accel) > 0.1
    assert tau_res == pytest.approx(np.linalg.norm(out.tilt.tilt_accel), rel=1e-6)
    u_res = input_residue(thrusts_cmd=result.thrusts, thrusts_nmpc=setpoint.thrusts)
    assert u_res == pytest.approx(np.linalg.norm(result.thrusts - setpoint.thrusts))


def test_the_window_holds_a_whole_number_of_samples_whatever_the_rounding():
    """(t - W, t] at 100 Hz with W = 0.03 s: always 3 samples (t, t - 0.01, t - 0.02), even where
    t - 0.03 rounds below the float of the sample it should exclude (e.g. 0.38 - 0.03 < 0.35)."""
    window = SlidingWindowMax(window=0.03)
    for k in range(1000):
        t = k * 0.01
        window.push(t, float(k))  # increasing values: the supremum is the newest, the deque holds one
        held = SlidingWindowMax(window=0.03)
        for j in range(max(0, k - 5), k + 1):
            held.push(j * 0.01, float(-j))  # decreasing values: the supremum is the oldest one kept
        assert held.value == -float(max(0, k - 2)), t


@pytest.mark.parametrize("residue", [0.0, 1e-3, 2.0, 17.0, 60.0, 1e4])
def test_rate_bounds_equal_the_formula_of_45_to_the_bit(residue):
    """(45) written with numpy, ``Ω_max - (τ̄_res / L)(e^{L k T/N} - 1)`` floored: the compiled law
    (controllers.indi.laws.tightened_rate_bounds) rounds the same at every stage, from no
    residue to the floor at every stage but the first."""
    growth = np.expm1(CONFIG.lipschitz * np.arange(CONFIG.n_stages + 1) * CONFIG.horizon / CONFIG.n_stages)
    radius = residue / CONFIG.lipschitz * growth
    raw = CONFIG.rate_max - radius
    bounds = rate_bounds(residue_sup=residue, config=CONFIG)
    np.testing.assert_array_equal(bounds.radius, radius)
    np.testing.assert_array_equal(bounds.bound, np.maximum(raw, CONFIG.rate_floor_value))
    np.testing.assert_array_equal(bounds.floor_hit, raw < CONFIG.rate_floor_value)
    assert bounds.floor_stages == np.count_nonzero(raw < CONFIG.rate_floor_value)
    assert bounds.bound.dtype == np.float64 and bounds.floor_hit.dtype == bool
