"""Linear interpolation on a reference's uniform grid: the one law behind
:meth:`~testbed.harness.references.reference.Reference.sample`, ``states``, ``inputs``,
``positions_and_quaternions`` and ``horizon``.

A time ``t`` [s] on the grid ``t_first + i spacing`` (i = 0..size-1) falls at the fractional index
``x = (t - t_first) / spacing``, clamped to ``[0, size - 1]`` (before the first sample the first
is held, after the last the last); the lower neighbour is ``i0 = min(floor(x), size - 2)`` and a
row is ``a[i0] (1 - f) + a[i0 + 1] f`` with ``f = x - i0``. Quaternions are interpolated the same
way and normalised (neighbours share a hemisphere, so this nlerp is close to slerp on a dense
grid).

The functions are compiled by numba (:func:`testbed.core.jit.compile_module`, at the end of
this file) and interpreted where it is missing; they round operation by operation as numpy's
element-wise forms of the same formulas do, so both paths give the same numbers. Times must be
finite: the callers check (an index from a NaN would read outside the arrays).
"""

from __future__ import annotations

import math

import numpy as np

from testbed.core.jit import compile_module


def grid_weights(times, t_first, spacing, size):
    """Lower neighbours (M,) int64 and fractions (M,) of the finite ``times`` (M,) [s] on the grid."""
    m = times.shape[0]
    i0 = np.empty(m, np.int64)
    f = np.empty(m)
    last = float(size - 1)
    for k in range(m):
        x = (times[k] - t_first) / spacing
        if x < 0.0:
            x = 0.0
        elif x > last:
            x = last
        i = int(math.floor(x))
        if i > size - 2:
            i = size - 2
        i0[k] = i
        f[k] = x - i
    return i0, f


def interpolate_rows(table, i0, f):
    """Rows of ``table`` (N, W) at the weights of :func:`grid_weights`: (M, W)."""
    m, w = i0.shape[0], table.shape[1]
    out = np.empty((m, w))
    for k in range(m):
        g = 1.0 - f[k]
        for j in range(w):
            out[k, j] = table[i0[k], j] * g + table[i0[k] + 1, j] * f[k]
    return out


def normalise_rows(q, first, width):
    """Divide columns ``first .. first + width - 1`` of each row of ``q`` (M, W) by their norm, in place."""
    for k in range(q.shape[0]):
        s = 0.0
        for j in range(first, first + width):
            s = s + q[k, j] * q[k, j]
        norm = math.sqrt(s)
        for j in range(first, first + width):
            # numpy's 0 / 0 = NaN where numba would raise ZeroDivisionError: an all-zero row is NaN
            q[k, j] = q[k, j] / norm if norm != 0.0 else math.nan


def horizon(block, t_first, spacing, t0, dt, n):
    """The NMPC's reference over ``n`` stages of ``dt`` [s] from ``t0`` [s] (all finite), from
    ``block`` (N, 17) = ``[ζ, v, q, Ω, u]`` on the grid: ``x_ref`` (n + 1, 13) at ``t0 + i dt``
    (i = 0..n; its quaternion normalised) and ``u_ref`` (n, 4) at ``t0 + i dt`` (i = 0..n-1)."""
    times = np.empty(n + 1)
    for i in range(n + 1):
        times[i] = t0 + dt * i
    i0, f = grid_weights(times, t_first, spacing, block.shape[0])
    rows = interpolate_rows(block, i0, f)
    normalise_rows(rows, 6, 4)
    return np.ascontiguousarray(rows[:, 0:13]), np.ascontiguousarray(rows[:n, 13:17])


# numba compiles every function above in place (lazily, at its first call); without it they run as written.
compile_module(globals())
