"""The MuJoCo quadrotor's step checks, their one source: the rotor command a step accepts and the
state after it. :class:`~testbed.harness.plants.quadrotor_mujoco.MujocoQuadrotor` calls them on
every step of the Python loop, the loop's compiled segment (:mod:`testbed.harness.segment`) inside
its compiled steps; compiled by numba (:func:`testbed.core.jit.compile_module`), interpreted
where it is off. The errors they lead to are raised by the plant, which names what is wrong."""

from __future__ import annotations

import math

from testbed.core.jit import compile_module

COMMAND_OK, COMMAND_CLIPPED, COMMAND_REFUSED = 0, 1, 2
STATE_OK, STATE_BAD_MOTION, STATE_FLOOR, STATE_WARNING = 0, 1, 2, 3


def rotor_command_status(w, lo, hi) -> int:
    """A rotor-speed command ω (4,) [rad/s] against the speed bounds [lo, hi]: COMMAND_OK within
    them, COMMAND_CLIPPED beyond them by round-off only (1e-9 hi: the plant clips it),
    COMMAND_REFUSED non-finite or farther out (a NaN or inf makes the sum non-finite, so does an
    overflow)."""
    tol = 1e-9 * hi
    w_min = min(min(w[0], w[1]), min(w[2], w[3]))
    w_max = max(max(w[0], w[1]), max(w[2], w[3]))
    if not (math.isfinite(w[0] + w[1] + w[2] + w[3]) and w_min >= lo - tol and w_max <= hi + tol):
        return COMMAND_REFUSED
    return COMMAND_OK if w_min >= lo and w_max <= hi else COMMAND_CLIPPED


def clip_rotor_command(w, lo, hi, out) -> None:
    """``out`` (4,) = ω clipped to [lo, hi] (= np.clip for finite values)."""
    for i in range(4):
        v = w[i]
        out[i] = lo if v < lo else hi if v > hi else v


def state_status(qvel, z, load_z, floor, max_speed, max_rate, warnings, warnings_seen) -> int:
    """The state after a step: STATE_BAD_MOTION where the speed (``qvel[0:3]`` [m/s]) or the body
    rate (``qvel[3:6]`` [rad/s]) is not below its limit (NaN included), STATE_FLOOR where the
    vehicle's height ``z`` or the payload's ``load_z`` [m] (NaN: none) is below ``floor`` (NaN:
    none), STATE_WARNING where MuJoCo's warning counters sum to more than ``warnings_seen``."""
    vx, vy, vz, wx, wy, wz = qvel[0], qvel[1], qvel[2], qvel[3], qvel[4], qvel[5]
    if not (vx * vx + vy * vy + vz * vz < max_speed * max_speed and wx * wx + wy * wy + wz * wz < max_rate * max_rate):
        return STATE_BAD_MOTION
    if z < floor or load_z < floor:  # false for a NaN floor or load height
        return STATE_FLOOR
    total = 0
    for n in warnings:
        total += n
    return STATE_WARNING if total != warnings_seen else STATE_OK


# numba compiles the functions above in place (lazily, at their first call)
compile_module(globals())
