"""The quadrotor RTI's problem written into HPIPM's OCP arrays (:class:`controllers.nmpc.hpipm_ocp.OcpQp`)
in one compiled pass (numba, :func:`testbed.core.jit.compile_module`; interpreted where it is
missing): the references' and bounds' check, the warm start, the state's check and the stage
parameters of :func:`controllers.nmpc.rti.stage_functions` (dense). It is the work the general
path (:meth:`controllers.nmpc.base.NMPCSolverBase.solve`) does in a dozen numpy calls, made of the
same laws (:mod:`controllers.nmpc.input_checks`, :mod:`controllers.nmpc.shift_law`), so the two
hand HPIPM the same bits; it says where that path must run instead."""

from __future__ import annotations

import math

from controllers.nmpc.input_checks import references_and_bounds_valid
from controllers.nmpc.shift_law import gather_into, shift_into
from testbed.core.jit import compile_module

# how the solve's guess is made from the plan given (PlanShift.weights): itself (a cold start's), a
# whole stage later, a fraction of a stage later
GUESS_GIVEN, GUESS_GATHER, GUESS_SHIFT = 0, 1, 2
# what prepared() found
PREPARED, INPUTS_INVALID, STATE_NOT_FINITE = 0, 1, 2


def prepared(
    x0, x_ref, u_ref, u_lo, u_hi, rate, mode, w_last, src0, g, src1, f, quat, guess, w, x0_in, p, p_terminal
) -> int:
    """The solve of x0 (13), x_ref (N+1, 13), u_ref (N, 4) [N], u_lo, u_hi (rows 1 or N, 4) [N] and
    the rate bound (N,) [rad/s] from the guess made of the plan ``w_last`` (nw,) (``mode``
    GUESS_GIVEN: itself; GUESS_GATHER: ``w_last[src0]``; GUESS_SHIFT:
    :func:`controllers.nmpc.shift_law.shift_into` by the weights ``src0, g, src1, f``, the
    quaternions at ``quat``) into the OCP's arrays: the
    guess into ``guess`` and ``w`` (nw,), x0 into ``x0_in``, each stage's row [x_ref_k, u_ref_k,
    u_lo_k, u_hi_k, rate_k] into ``p`` (N, 26) and x_ref_N into ``p_terminal`` (13,).
    -> PREPARED; INPUTS_INVALID (the references or bounds fail
    :func:`controllers.nmpc.input_checks.references_and_bounds_valid`: nothing written);
    STATE_NOT_FINITE (x0 is not finite: only ``guess`` written)."""
    if not references_and_bounds_valid(x_ref, u_ref, rate, u_lo, u_hi):
        return INPUTS_INVALID
    if mode == GUESS_GIVEN:
        for i in range(guess.shape[0]):
            guess[i] = w_last[i]
    elif mode == GUESS_GATHER:
        gather_into(guess, w_last, src0)
    else:
        shift_into(guess, w_last, src0, g, src1, f, quat)
    nx, nu = x_ref.shape[1], u_ref.shape[1]
    for i in range(nx):
        if not math.isfinite(x0[i]):
            return STATE_NOT_FINITE
    for i in range(guess.shape[0]):
        w[i] = guess[i]
    for i in range(nx):
        x0_in[i] = x0[i]
    n = u_ref.shape[0]
    for k in range(n):
        lo_row, hi_row = min(k, u_lo.shape[0] - 1), min(k, u_hi.shape[0] - 1)
        for i in range(nx):
            p[k, i] = x_ref[k, i]
        for j in range(nu):
            p[k, nx + j] = u_ref[k, j]
            p[k, nx + nu + j] = u_lo[lo_row, j]
            p[k, nx + 2 * nu + j] = u_hi[hi_row, j]
        p[k, p.shape[1] - 1] = rate[k]
    for i in range(nx):
        p_terminal[i] = x_ref[n, i]
    return PREPARED


# numba compiles the function above in place (lazily, at its first call); without it, it runs as written.
compile_module(globals())
