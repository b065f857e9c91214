"""The compiled segment's steps (:mod:`testbed.harness.segment`): :func:`run_steps`, the loop body
of :func:`testbed.harness.loop.simulate` for the steps between a controller's Python calls.

One function, compiled by numba for one signature (``segment._compiled``, cached on disk; the
plant's checks it calls are laws of :mod:`testbed.harness.plants.quadrotor_checks`). MuJoCo, the
sensor filter's C and the controller's tick come in as function arguments, so the compiled code
is the same for every run."""

from __future__ import annotations

import numpy as np

from testbed.core.compiled_steps import (
    FROM_ACT,
    FROM_QPOS,
    FROM_QVEL,
    STAGE_CHECK,
    STAGE_CONTROL,
    STAGE_LOG,
    STAGE_SENSE,
    STAGE_STEP,
    STAGE_STEPPED,
    TICK_EXIT,
    TICK_NEW,
)
from testbed.harness.plants import quadrotor_checks as checks

# out[]: the counters run_steps reads and writes
OUT_STEP, OUT_STAGE, OUT_MEASUREMENTS, OUT_CALLS, OUT_NEW, OUT_LEADING = 0, 1, 2, 3, 4, 5

DIVERGENCE_MARGIN = 0.999  # the segment hands a check to Python from this fraction of the distance²


def _read(source, i, qpos, qvel, act, sensordata) -> float:
    """The value a gather (source FROM_*, index ``i``) points at."""
    if source == FROM_QPOS:
        return qpos[i]
    if source == FROM_QVEL:
        return qvel[i]
    if source == FROM_ACT:
        return act[i]
    return sensordata[i]


def run_steps(
    k, start, n_end, tick, functions, model, data,
    qpos, qvel, act, sensordata, ctrl, warnings, state_source, state_index, read_source, read_index, bias,
    ints, reals, filter_ptrs, x, y, command, times, states, commands, checked,
    raw, filtered, measured_at, called_at, held, new_at, rows, workspace, parameters, out,
):  # fmt: skip
    """The steps ``k`` .. ``n_end - 1`` as the loop body runs them, until one needs Python; step
    ``k`` from the stage ``start`` (STAGE_SENSE, or STAGE_LOG after the controller's Python call).

    ``functions``: the addresses of the controller's tick (C wrapper, numba entry), ``mj_step``,
    ``mj_forward`` and the filter's step (testbed/core/sos_filter.c; 0: none). ``ints``: [sensor
    period, controller period, divergence check period (steps), divergence check on (0/1), filter
    sections (0: no filter), MuJoCo's warnings seen]; ``reals``: [dt [s],
    divergence distance [m], max speed [m/s], max body rate [rad/s], floor [m] (NaN: none), rotor
    speed bounds lo, hi [rad/s]]; ``filter_ptrs``: the filter's coefficient and state addresses
    and those of ``x``, ``y`` (the raw and the filtered stacked measurement (n,); ``y`` the latest
    one on entry). ``command`` (4,): the command held, as logged. The reads (``state_*``,
    ``read_*``): (source FROM_*, index) per value. Writes the logs (``times``, ``states``,
    ``commands``; the measurements' ``raw``, ``filtered`` rows and times; the calls' times and the
    row of the command each holds (-1: the one held on entry); the new commands' rows and times) at
    the counters in ``out`` and leaves there the step, the stage (STAGE_*) Python goes on at and
    the number of calls before the first new command. -> the stage."""
    tick_fn = _tick_at(functions[0], functions[1])
    step_fn, forward_fn, filter_fn = _mj_at(functions[2], 0), _mj_at(functions[3], 0), _sos_at(functions[4], 0)
    period, ctrl_steps, check_steps, check_on, sections, warnings_seen = (
        ints[0], ints[1], ints[2], ints[3], ints[4], ints[5]
    )  # fmt: skip
    dt, limit, max_speed, max_rate, floor, w_lo, w_hi = (
        reals[0],
        reals[1],
        reals[2],
        reals[3],
        reals[4],
        reals[5],
        reals[6],
    )
    n_meas, n_calls, n_new = out[OUT_MEASUREMENTS], out[OUT_CALLS], out[OUT_NEW]
    first_new = n_new
    leading = 0  # calls before this run's first new command
    dim = x.shape[0]
    n_state = state_source.shape[0]
    new_command = np.empty(4)
    stage = STAGE_SENSE
    resumed = start >= STAGE_LOG  # the first step's measurement and call are done
    fresh = resumed  # a command the plant has not checked (the Python call's: checked again, the same ctrl)
    while k < n_end:
        t = k * dt
        if not resumed and k % period == 0:  # the measurement: the readings after mj_forward, the bias, the filter
            forward_fn(model, data)
            for c in range(dim):
                x[c] = _gathered(read_source[c], read_index[c], qpos, qvel, act, sensordata) + bias[c]
            if sections > 0:
                filter_fn(
                    np.int32(sections), np.int32(dim), filter_ptrs[0], filter_ptrs[1], filter_ptrs[2], filter_ptrs[3]
                )
            else:
                for c in range(dim):
                    y[c] = x[c]
            for c in range(dim):
                raw[n_meas, c] = x[c]
                filtered[n_meas, c] = y[c]
            measured_at[n_meas] = t
            n_meas += 1
        if not resumed and k % ctrl_steps == 0:  # the controller's call
            kind = tick_fn(tick, t, y, new_command, rows[n_new], workspace, parameters)
            if kind == TICK_EXIT:
                stage = STAGE_CONTROL
                break
            tick += 1
            if kind == TICK_NEW:
                new_at[n_new] = t
                n_new += 1
                for i in range(4):
                    command[i] = new_command[i]
                fresh = True
            called_at[n_calls] = t
            held[n_calls] = n_new - 1 if n_new > first_new else -1
            leading += n_new == first_new
            n_calls += 1
        resumed = False
        times[k] = t  # the log
        for j in range(n_state):
            states[k, j] = _gathered(state_source[j], state_index[j], qpos, qvel, act, sensordata)
        for i in range(4):
            commands[k, i] = command[i]
        if check_on and k % check_steps == 0:  # the divergence check: Python's wherever it may fail
            target = checked[k // check_steps]
            g0, g1, g2 = states[k, 0] - target[0], states[k, 1] - target[1], states[k, 2] - target[2]
            if not (g0 * g0 + g1 * g1 + g2 * g2 < DIVERGENCE_MARGIN * limit * limit):
                stage = STAGE_CHECK
                break
        if fresh:  # the plant's command check, where its step makes it
            if checks.rotor_command_status(command, w_lo, w_hi) == checks.COMMAND_REFUSED:
                stage = STAGE_STEP
                break
            checks.clip_rotor_command(command, w_lo, w_hi, ctrl)
            fresh = False
        step_fn(model, data)
        if (
            checks.state_status(qvel, qpos[2], np.nan, floor, max_speed, max_rate, warnings, warnings_seen)
            != checks.STATE_OK
        ):
            stage = STAGE_STEPPED
            break
        k += 1
    out[OUT_STEP], out[OUT_STAGE] = k, stage
    out[OUT_MEASUREMENTS], out[OUT_CALLS], out[OUT_NEW], out[OUT_LEADING] = n_meas, n_calls, n_new, leading
    return stage


# --- the signature run_steps is compiled for, and its functions from their addresses -------------
def _function_types():
    from numba import types

    f8, i8, i4, u64 = types.float64, types.int64, types.int32, types.uint64
    v8 = f8[::1]
    tick = types.FunctionType(i8(i8, f8, v8, v8, v8, v8, types.uint8[::1]))  # testbed/core/compiled_steps.py
    mj = types.FunctionType(types.void(u64, u64))  # mj_step(m, d), mj_forward(m, d)
    sos = types.FunctionType(types.void(i4, i4, u64, u64, u64, u64))  # sos_step(n, dim, coef, state, x, y)
    return tick, mj, sos


def _function_at(fnty):
    """A compiled helper making a first-class function of type ``fnty`` from its C address and its
    numba entry (0: none): an argument of FunctionType would cost ~30 us a call to unbox."""
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.extending import intrinsic

    @intrinsic
    def function_at(typingctx, c_address, jit_address):
        def codegen(context, builder, sig, args):
            pointer = context.get_value_type(types.voidptr)
            value = cgutils.create_struct_proxy(fnty)(context, builder)
            value.c_addr = builder.inttoptr(args[0], pointer)
            value.py_addr = ir.Constant(pointer, None)
            value.jit_addr = builder.inttoptr(args[1], pointer)
            return value._getvalue()

        return fnty(types.uint64, types.uint64), codegen

    return function_at


def signature():
    """run_steps' numba signature (its function arguments as addresses, uint64)."""
    from numba import types

    f8, i8, i4, u8, u64 = types.float64, types.int64, types.int32, types.uint8, types.uint64
    v8, m8, vi = f8[::1], f8[:, ::1], i8[::1]
    return i8(
        i8, i8, i8, i8, u64[::1], u64, u64,
        v8, v8, v8, v8, v8, i4[:], vi, vi, vi, vi, v8,
        vi, v8, u64[::1], v8, v8, v8, v8, m8, m8, m8,
        m8, m8, v8, v8, vi, v8, m8, v8, u8[::1], vi,
    )  # fmt: skip


def _bind() -> None:
    """The compiled helpers run_steps calls (only where numba compiles it: segment._compiled)."""
    import numba

    global TICK, _tick_at, _mj_at, _sos_at, _gathered
    TICK, mj, sos = _function_types()
    _tick_at, _mj_at, _sos_at = _function_at(TICK), _function_at(mj), _function_at(sos)
    _gathered = numba.njit(inline="always", cache=True)(_read)


TICK = _tick_at = _mj_at = _sos_at = _gathered = None  # bound by _bind()
