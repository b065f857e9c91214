"""Tightening figures the mutation run found unchecked: the window's rounding tolerance (1e-9 s
per second of window), the floor flags at equality, the shrink reported, and the Lipschitz
estimate and bound against independent computations."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from controllers.tightening import (
    SlidingWindowMax,
    TighteningConfig,
    estimate_lipschitz,
    input_bounds,
    lipschitz_upper_bound,
    rate_bounds,
)
from testbed.core.quadrotor_params import QuadrotorParams

PARAMS = QuadrotorParams()


@pytest.mark.parametrize("window", [0.03, 2.0])
def test_window_edge_tolerance_is_1e9_s_per_second_of_window(window):
    """A sample older than the newest by W - 1.5e-9 W is inside the window; one older by
    W - 0.5e-9 W is taken as on the open end (rounding of sample times), so out."""
    tol = 1e-9 * max(1.0, window)
    inside = SlidingWindowMax(window=window)
    inside.push(0.0, 10.0)
    assert inside.push(window - 1.5 * tol, 1.0) == 10.0
    on_edge = SlidingWindowMax(window=window)
    on_edge.push(0.0, 10.0)
    assert on_edge.push(window - 0.5 * tol, 1.0) == 1.0


def test_rate_floor_is_not_counted_where_the_bound_only_touches_it():
    """rate_floor_fraction = 1: the floor is Ω_max itself; with no residue the raw bound equals
    it, and the floor limits nothing (floor_hit only where raw < floor)."""
    config = TighteningConfig(rate_floor_fraction=1.0)
    bounds = rate_bounds(residue_sup=0.0, config=config)
    np.testing.assert_array_equal(bounds.bound, 15.0)
    assert not bounds.floor_hit.any()
    bounds = rate_bounds(residue_sup=1e-3, config=config)
    np.testing.assert_array_equal(bounds.floor_hit, np.arange(21) >= 1)  # k = 0 has radius 0


def test_input_shrink_is_reported_and_the_floor_flag_needs_a_residue_beyond_it():
    config = TighteningConfig()
    box = input_bounds(residue_sup=1.0, u_min=0.0, u_max=8.5, config=config)
    assert box.shrink == 1.0
    max_shrink = 0.5 * (1.0 - config.input_min_width_fraction) * 8.5  # 1.7 N
    box = input_bounds(residue_sup=max_shrink, u_min=0.0, u_max=8.5, config=config)
    assert box.shrink == max_shrink and not box.floor_hit  # exactly at the floor: not limited
    box = input_bounds(residue_sup=3.0, u_min=0.0, u_max=8.5, config=config)
    assert box.shrink == max_shrink and box.floor_hit


def _f_omega(rate):
    """Nominal f_Ω's rate part I⁻¹(-Ω × I Ω), (n, 3) -> (n, 3); τ(u) cancels in the quotient."""
    inertia = np.asarray(PARAMS.inertia)
    return -np.cross(rate, rate * inertia) / inertia


def test_lipschitz_estimate_is_the_largest_sampled_quotient():
    """Redone from the documented procedure: Ω1, Ω2 uniform in the box, then u (unused), the
    largest ||f(Ω1) - f(Ω2)|| / ||Ω1 - Ω2||; the default sample count is the thesis' 10 000."""
    for n, w in ((10000, 15.0), (500, 3.0)):
        rng = np.random.default_rng(21)
        r1 = rng.uniform(-w, w, size=(n, 3))
        r2 = rng.uniform(-w, w, size=(n, 3))
        expected = np.max(np.linalg.norm(_f_omega(r1) - _f_omega(r2), axis=1) / np.linalg.norm(r1 - r2, axis=1))
        kwargs = {} if n == 10000 else {"n_samples": n}
        got = estimate_lipschitz(PARAMS, rng=np.random.default_rng(21), rate_max=w, **kwargs)
        assert got == pytest.approx(expected, rel=1e-12)


def test_lipschitz_bound_is_the_largest_jacobian_norm_over_the_vertices():
    inertia = PARAMS.inertia_matrix

    def skew(a):
        return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])

    def norm_at(rate):
        return np.linalg.norm(np.linalg.inv(inertia) @ (skew(rate) @ inertia - skew(inertia @ rate)), 2)

    for w in (15.0, 4.0):
        vertices = max(norm_at(w * np.array(v)) for v in itertools.product((-1.0, 1.0), repeat=3))
        assert lipschitz_upper_bound(PARAMS, rate_max=w) == pytest.approx(vertices, rel=1e-12)
    assert lipschitz_upper_bound(PARAMS, rate_max=3.0) == pytest.approx(lipschitz_upper_bound(PARAMS) / 5.0, rel=1e-12)
    # and it bounds the Jacobian norm inside the box (a grid)
    grid = np.linspace(-15.0, 15.0, 7)
    inner = max(norm_at(np.array(r)) for r in itertools.product(grid, repeat=3))
    assert inner <= lipschitz_upper_bound(PARAMS) * (1 + 1e-12)
