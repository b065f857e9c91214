"""The warm start's shift by a fraction of a stage (:class:`controllers.nmpc.base.PlanShift`): its one
source, compiled by numba (:func:`testbed.core.jit.compile_module`; interpreted where it is missing).

Element by element it is numpy's ``g * w[src0] + f * w[src1]`` followed by dividing each
quaternion by ``np.linalg.norm`` of it, and it rounds the same way (no fused multiply-adds;
the norm's squares summed left to right), so both give the same bits."""

from __future__ import annotations

import math

import numpy as np

from testbed.core.jit import compile_module


def shifted(w, src0, g, src1, f, quat):
    """``g_i w[src0_i] + f_i w[src1_i]`` for every entry i of the plan w (nw,), then each
    quaternion (the rows of the index array ``quat`` (N + 1, 4)) made unit: (nw,)."""
    out = np.empty(w.shape[0])
    shift_into(out, w, src0, g, src1, f, quat)
    return out


def shift_into(out, w, src0, g, src1, f, quat):
    """:func:`shifted` of w written into ``out`` (nw,), another array."""
    for i in range(w.shape[0]):
        out[i] = g[i] * w[src0[i]] + f[i] * w[src1[i]]
    for k in range(quat.shape[0]):
        s = 0.0
        for j in range(quat.shape[1]):
            s = s + out[quat[k, j]] * out[quat[k, j]]
        norm = math.sqrt(s)
        for j in range(quat.shape[1]):
            # numpy's 0 / 0 = NaN where numba would raise ZeroDivisionError: an all-zero quaternion is NaN
            out[quat[k, j]] = out[quat[k, j]] / norm if norm != 0.0 else math.nan


def gather_into(out, w, src):
    """``w[src]`` (numpy's gather) written into ``out`` (nw,): the whole-stage shift, whose weights
    are 1 and 0 (no renormalising: the quaternions are the plan's own)."""
    for i in range(src.shape[0]):
        out[i] = w[src[i]]


# numba compiles the function above in place (lazily, at its first call); without it, it runs as written.
compile_module(globals())
