"""The controllers' input checks, value by value at their boundaries.

Each configuration (and the small classes with a constructor check) must reject every value
outside its documented range and accept the values on the inclusive edges and just inside the
exclusive ones. The accepted edges are what the mutation run found untested: a check written
``> 0`` where the documentation says ``>= 0`` (or ``< 2`` for ``< 1``) passed every test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.allocation import AllocationConfig
from controllers.indi import FiniteDifference, TiltPrioritizedGains
from controllers.tightening import SlidingWindowMax, TighteningConfig, estimate_lipschitz, input_bounds, rate_bounds
from testbed.core import TestbedError
from testbed.core.quadrotor_params import QuadrotorParams

PARAMS = QuadrotorParams()


# --------------------------------------------------------------------------- allocation
@pytest.mark.parametrize(
    "kwargs",
    [
        {"weights": (5.0, 5.0, 5.0)},  # three weights
        {"weights": (5.0, 5.0, 5.0, 1.0, 1.0)},  # five
        {"weights": (5.0, 5.0, 5.0, 0.0)},  # zero is not positive
        {"weights": (-1.0, 5.0, 5.0, 1.0)},
        {"dt": 0.0},
        {"dt": -0.004},
        {"max_gauss_newton_iterations": 0},
        {"linearisation_floor": 0.0},
        {"linearisation_floor": 1.0},
        {"linearisation_floor": -0.5},
        {"nonfinite_policy": "ignore"},
    ],
)
def test_allocation_config_rejects(kwargs):
    with pytest.raises(TestbedError, match="AllocationConfig"):
        AllocationConfig(**kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"weights": (0.5, 0.5, 0.5, 0.5)},  # positive, below 1
        {"weights": (1e-6, 1.0, 1.0, 1.0)},
        {"dt": 0.5},
        {"dt": 2.0},  # no upper limit on the period
        {"max_gauss_newton_iterations": 1},
        {"linearisation_floor": 1e-6},
        {"linearisation_floor": 0.999},
        {"nonfinite_policy": "raise"},
        {"nonfinite_policy": "hold"},
    ],
)
def test_allocation_config_accepts(kwargs):
    config = AllocationConfig(**kwargs)
    for key, value in kwargs.items():
        assert getattr(config, key) == value


# --------------------------------------------------------------------------- attitude gains
@pytest.mark.parametrize(
    "kwargs",
    [
        {"k_r": -0.1},
        {"k_y": -0.1},
        {"k_omega": (0.3, -0.1, 0.3)},
        {"k_omega": (-0.1, 0.3, 0.3)},
        {"rho": 0.0},
        {"rho": -0.5},
        {"rho": 1.5},
        {"tilt_torque_floor": -1e-3},
        {"flip_trigger_angle": 0.0},
        {"flip_trigger_angle": math.pi + 1e-9},
        {"flip_trigger_angle": -1.0},
    ],
)
def test_tilt_gains_reject(kwargs):
    with pytest.raises(TestbedError, match="TiltPrioritizedGains"):
        TiltPrioritizedGains(**kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"k_r": 0.0},  # >= 0: a zero gain switches the term off
        {"k_r": 0.5},
        {"k_y": 0.0},
        {"k_y": 0.5},
        {"k_omega": (0.0, 0.0, 0.0)},
        {"k_omega": (0.3, 0.0, 0.3)},
        {"rho": 1.0},
        {"rho": 1e-6},
        {"tilt_torque_floor": 0.0},
        {"tilt_torque_floor": 0.2},
        {"flip_trigger_angle": math.pi},  # (0, π]: π included
        {"flip_trigger_angle": 0.5},
        {"flip_trigger_angle": 1e-6},
    ],
)
def test_tilt_gains_accept(kwargs):
    gains = TiltPrioritizedGains(**kwargs)
    for key, value in kwargs.items():
        assert getattr(gains, key) == value


# --------------------------------------------------------------------------- tightening
@pytest.mark.parametrize(
    "kwargs",
    [
        {"lipschitz": 0.0},
        {"horizon": 0.0},
        {"n_stages": 0},
        {"rate_max": 0.0},
        {"window": 0.0},
        {"lipschitz": -1.0},
        {"rate_floor_fraction": -0.1},
        {"rate_floor_fraction": 1.1},
        {"rate_floor": -0.1},
        {"rate_floor": 15.1},  # above Ω_max = 15 rad/s
        {"input_min_width_fraction": 0.0},
        {"input_min_width_fraction": 1.1},
    ],
)
def test_tightening_config_rejects(kwargs):
    with pytest.raises(TestbedError, match="TighteningConfig"):
        TighteningConfig(**kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"lipschitz": 0.5},  # each positive value below 1 (a check written >= 1 fails these)
        {"horizon": 0.5},
        {"n_stages": 1},
        {"rate_max": 0.5, "rate_floor": 0.0},
        {"window": 0.004},
        {"rate_floor_fraction": 0.0},
        {"rate_floor_fraction": 1.0},
        {"rate_floor": 0.0},
        {"rate_floor": 15.0},  # = Ω_max
        {"input_min_width_fraction": 1.0},
        {"input_min_width_fraction": 0.05},
    ],
)
def test_tightening_config_accepts(kwargs):
    config = TighteningConfig(**kwargs)
    for key, value in kwargs.items():
        assert getattr(config, key) == value


def test_rate_floor_value_is_the_larger_of_the_two_floors():
    assert TighteningConfig().rate_floor_value == 7.5  # 0.5 * 15 rad/s
    assert TighteningConfig(rate_floor_fraction=0.2, rate_floor=9.0).rate_floor_value == 9.0
    assert TighteningConfig(rate_floor_fraction=0.8, rate_floor=9.0).rate_floor_value == 12.0


def test_bounds_reject_bad_residues_and_boxes():
    config = TighteningConfig()
    for bad in (np.nan, np.inf, -1e-9):
        with pytest.raises(TestbedError, match="rate tightening"):
            rate_bounds(residue_sup=bad, config=config)
        with pytest.raises(TestbedError, match="input tightening"):
            input_bounds(residue_sup=bad, u_min=0.0, u_max=8.5, config=config)
    with pytest.raises(TestbedError, match="u_min < u_max"):
        input_bounds(residue_sup=0.0, u_min=2.0, u_max=2.0, config=config)  # an empty box
    with pytest.raises(TestbedError, match="u_min < u_max"):
        input_bounds(residue_sup=0.0, u_min=3.0, u_max=2.0, config=config)


def test_window_and_difference_need_a_positive_period():
    for bad in (0.0, -0.01):
        with pytest.raises(TestbedError, match="window > 0"):
            SlidingWindowMax(window=bad)
        with pytest.raises(TestbedError, match="dt > 0"):
            FiniteDifference(dt=bad, size=3)
    assert SlidingWindowMax(window=0.5).window == 0.5
    assert FiniteDifference(dt=0.5, size=3).dt == 0.5


def test_lipschitz_estimate_needs_a_sample():
    with pytest.raises(TestbedError, match="n_samples"):
        estimate_lipschitz(PARAMS, n_samples=0, rng=np.random.default_rng(0))
    # one sample is enough: its own difference quotient
    one = estimate_lipschitz(PARAMS, n_samples=1, rng=np.random.default_rng(0))
    assert np.isfinite(one) and one > 0
