"""The quadrotor NMPC's per-solve check of its references and bounds
(:meth:`controllers.nmpc.base.NMPCSolverBase._check`), in one compiled pass (numba,
:func:`testbed.core.jit.compile_module`; interpreted where it is missing): seven numpy
reductions cost ~15 us a solve, this one call ~2 us. It only says yes or no; where it says
no, ``_check`` runs its element checks again to name what is wrong."""

from __future__ import annotations

import math

from testbed.core.jit import compile_module


def references_and_bounds_valid(x_ref, u_ref, rate, u_lo, u_hi) -> bool:
    """True where x_ref (N+1, 13) and u_ref (N, 4) are finite, the rate bound (N,) [rad/s] is
    finite and >= 0, and the thrust bounds u_lo, u_hi (rows 1 or N, 4) [N] are finite with
    u_lo <= u_hi (a single row stands for every stage)."""
    for i in range(x_ref.shape[0]):
        for j in range(x_ref.shape[1]):
            if not math.isfinite(x_ref[i, j]):
                return False
    for i in range(u_ref.shape[0]):
        for j in range(u_ref.shape[1]):
            if not math.isfinite(u_ref[i, j]):
                return False
    for i in range(rate.shape[0]):
        if not (math.isfinite(rate[i]) and rate[i] >= 0.0):
            return False
    rows = max(u_lo.shape[0], u_hi.shape[0])
    for i in range(rows):
        lo_row, hi_row = min(i, u_lo.shape[0] - 1), min(i, u_hi.shape[0] - 1)
        for j in range(u_lo.shape[1]):
            lo, hi = u_lo[lo_row, j], u_hi[hi_row, j]
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                return False
    return True


# numba compiles the function above in place (lazily, at its first call); without it, it runs as written.
compile_module(globals())
