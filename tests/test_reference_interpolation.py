"""The reference's interpolation law (testbed/harness/references/interpolation.py) against answers
from outside it: numpy's element-wise form of the same formulas (to the bit: the law claims it
rounds as they do), linear data (interpolated exactly), the clamping at both ends, unit quaternions."""

from __future__ import annotations

import numpy as np
import pytest

from testbed.core import TestbedError
from testbed.harness.references import ellipse_reference
from testbed.harness.references import interpolation as law


def _numpy_weights(times, t_first, spacing, size):
    x = np.clip((times - t_first) / spacing, 0.0, size - 1)
    i0 = np.minimum(np.floor(x).astype(int), size - 2)
    return i0, x - i0


def _numpy_rows(table, i0, f):
    return table[i0] * (1 - f)[:, None] + table[i0 + 1] * f[:, None]


@pytest.fixture(scope="module")
def reference():
    return ellipse_reference("ellipse_h_n1_v10_a10", dt=0.01, duration=2.0)


def test_weights_and_rows_equal_numpys_to_the_bit():
    rng = np.random.default_rng(4)
    t_first, spacing, size = 0.3, 0.01, 251
    times = np.concatenate([rng.uniform(-1.0, 3.5, 400), t_first + spacing * np.arange(size)])  # off and on the grid
    i0, f = law.grid_weights(times, t_first, spacing, size)
    j0, g = _numpy_weights(times, t_first, spacing, size)
    np.testing.assert_array_equal(i0, j0)
    np.testing.assert_array_equal(f, g)
    table = rng.normal(size=(size, 17))
    np.testing.assert_array_equal(law.interpolate_rows(table, i0, f), _numpy_rows(table, i0, f))
    q = rng.normal(size=(50, 7))
    expected = q.copy()
    expected[:, 2:6] /= np.linalg.norm(q[:, 2:6], axis=1, keepdims=True)
    law.normalise_rows(q, 2, 4)
    np.testing.assert_array_equal(q, expected)


def test_linear_data_is_interpolated_exactly_and_clamped_at_both_ends():
    t_first, spacing, size = -0.5, 0.02, 101
    grid = t_first + spacing * np.arange(size)
    table = np.stack([2.0 + 3.0 * grid, -grid], axis=1)
    times = np.array([-3.0, -0.5, -0.4999, 0.123, 1.5, 1.52, 9.0])
    i0, f = law.grid_weights(times, t_first, spacing, size)
    rows = law.interpolate_rows(table, i0, f)
    held = np.clip(times, grid[0], grid[-1])
    np.testing.assert_allclose(rows, np.stack([2.0 + 3.0 * held, -held], axis=1), rtol=0, atol=1e-12)
    assert (i0[0], f[0]) == (0, 0.0) and (i0[-1], f[-1]) == (size - 2, 1.0)


def test_horizon_is_states_and_inputs_at_its_times(reference):
    for t0 in (0.0, 0.737, 1.9, 5.0):  # inside, between samples, running past the end, after it
        x_ref, u_ref = reference.horizon(t0, 0.05, 20)
        times = t0 + 0.05 * np.arange(21)
        np.testing.assert_array_equal(x_ref, reference.states(times))
        np.testing.assert_array_equal(u_ref, reference.inputs(times[:-1]))
        np.testing.assert_allclose(np.linalg.norm(x_ref[:, 6:10], axis=1), 1.0, atol=1e-15)
        assert x_ref.flags.c_contiguous and u_ref.flags.c_contiguous


def test_non_finite_times_are_refused(reference):
    with pytest.raises(TestbedError, match="finite start time"):
        reference.horizon(float("nan"), 0.05, 20)
    with pytest.raises(TestbedError, match="finite dt"):
        reference.horizon(0.0, float("inf"), 20)
    with pytest.raises(TestbedError, match="times must be finite"):
        reference.states(np.array([0.1, np.nan]))
    with pytest.raises(TestbedError, match="times must be 1-D"):
        reference.states(np.zeros((2, 2)))


def test_an_all_zero_quaternion_is_nan_as_numpys_0_over_0_not_an_error():
    q = np.array([[0.0, 0.0, 0.0, 0.0, 5.0], [1.0, 2.0, 2.0, 4.0, 7.0]])
    law.normalise_rows(q, 0, 4)
    assert np.isnan(q[0, :4]).all() and q[0, 4] == 5.0
    np.testing.assert_array_equal(q[1, :4], np.array([1.0, 2.0, 2.0, 4.0]) / 5.0)
