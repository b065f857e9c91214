"""The INDI tick the flights run: :func:`controllers.indi.laws.indi_tick`, one compiled call
per INDI sample, with its parameters, state and outputs.

The tick is made of the same law functions the readable API calls (:mod:`controllers.indi.laws`
is their one source, compiled by numba). The cascade runs the API path instead (the laws one by
one, with their dataclasses and error messages) where the tick cannot: ``TESTBED_NATIVE_TICK=0``,
an invalid input (the API path then raises or holds exactly as it always did), and the
allocation's saturated path (Gauss-Newton with bounded least squares, rare, done by
:class:`controllers.allocation.RotorAllocator` on the tick's wrench).

Measured (docs/FINDINGS.md#f-speed): the API path costs ~0.5 ms a sample, the fused tick ~3 µs
plus ~1 µs to call it from Python.
"""

from __future__ import annotations

import os

import numpy as np

from controllers.allocation import AllocationConfig
from controllers.indi import laws
from controllers.indi.attitude import TiltPrioritizedGains
from controllers.sliding_window import WindowStorage
from testbed.core import cbuild, jit
from testbed.core.quadrotor_params import ROTOR_SPIN_SIGNS, QuadrotorParams

OK, SATURATED, INVALID = laws.TICK_OK, laws.TICK_SATURATED, laws.TICK_INVALID
S_SIZE, X_SIZE, Y_SIZE = laws.S_SIZE, laws.X_SIZE, laws.Y_SIZE
S_HAVE_W, S_HAVE_G = laws.S_HAVE_W, laws.S_HAVE_G
S_W, S_G, S_CMD = slice(laws.S_W, laws.S_W + 4), slice(laws.S_G, laws.S_G + 3), slice(laws.S_CMD, laws.S_CMD + 4)
X = {
    name: slice(start, start + size)
    for name, start, size in (
        ("SF", laws.X_SF, 3), ("RATE", laws.X_RATE, 3), ("ROTOR", laws.X_ROTOR, 4), ("QUAT", laws.X_QUAT, 4),
        ("U0", laws.X_U0, 4), ("SPRATE", laws.X_SPRATE, 3), ("SPQUAT", laws.X_SPQUAT, 4),
    )
}  # fmt: skip
Y = {
    "thrust": laws.Y_THRUST, "torque": slice(laws.Y_TORQUE, laws.Y_TORQUE + 3), "thrust_nmpc": laws.Y_THRUST_NMPC,
    "torque_nmpc": slice(laws.Y_TORQUE_NMPC, laws.Y_TORQUE_NMPC + 3),
    "force_ext": slice(laws.Y_FORCE_EXT, laws.Y_FORCE_EXT + 3),
    "torque_ext": slice(laws.Y_TORQUE_EXT, laws.Y_TORQUE_EXT + 3), "triggered": laws.Y_TRIGGERED,
    "omega": slice(laws.Y_OMEGA, laws.Y_OMEGA + 4), "thrusts": slice(laws.Y_THRUSTS, laws.Y_THRUSTS + 4),
    "wrench": slice(laws.Y_WRENCH, laws.Y_WRENCH + 4), "tau_res": laws.Y_TAU_RES, "u_res": laws.Y_U_RES,
    "iter": laws.Y_ITER, "saturated": laws.Y_SATURATED,
}  # fmt: skip  # output layout, by name

PARAMETERS = laws.PARAMETERS  # the tick's parameter record (its layout lives with the laws)


def enabled() -> bool:
    """False where ``TESTBED_NATIVE_TICK=0`` asks for the API path (the laws one by one)."""
    return os.environ.get("TESTBED_NATIVE_TICK", "1") != "0"


def parameters(
    params: QuadrotorParams,
    *,
    dt: float,
    gains: TiltPrioritizedGains | None,
    allocation: AllocationConfig,
    rotor_acceleration_term: bool = True,
) -> np.ndarray:
    """The tick's parameter record (shape (1,), dtype :data:`PARAMETERS`); ``gains`` None:
    attitude-only INDI."""
    g = gains or TiltPrioritizedGains()
    values = {
        "mass": params.mass,
        "thrust_coeff": params.thrust_coeff,
        "inertia": params.inertia,
        "dt": dt,
        "G1": params.G1,
        "G2z": params.G2[3],
        "rotor_acceleration_term": rotor_acceleration_term,
        "K_yaw": params.G2[3] / allocation.dt if allocation.rotor_acceleration_term else np.zeros(4),
        "G1_inv3": np.linalg.inv(params.G1)[:, :3],
        "spin": ROTOR_SPIN_SIGNS,
        "u_min": params.thrust_min,
        "u_max": params.thrust_max,
        "w_min": params.rotor_speed_min,
        "w_max": params.rotor_speed_max,
        "tilt_law": gains is not None,
        "k_r": g.k_r,
        "k_y": g.k_y,
        "rho": g.rho,
        "k_omega": g.k_omega,
        "normalise": g.normalise_to_disturbance,
        "torque_floor": g.tilt_torque_floor,
        "flip_angle": g.flip_trigger_angle,
    }
    record = np.zeros(1, dtype=PARAMETERS)
    for name in PARAMETERS.names:  # by name: every field filled, none unknown
        record[name] = values.pop(name)
    assert not values, f"values with no field in PARAMETERS: {sorted(values)}"
    return record


class NativeTick:
    """The fused INDI tick of one controller; its state (previous filtered rotor speeds and gyro,
    previous rotor command) lives in :attr:`state` (layout ``laws.S_*``)."""

    def __init__(self, parameters: np.ndarray) -> None:
        self._fn = laws.indi_tick
        self._sample = laws.indi_sample
        self.parameters = parameters
        # state, inputs and outputs are views of one workspace, which the loop's compiled segment
        # reads whole (laws.cascade_tick; its header is written by the cascade)
        self.workspace = np.zeros(laws.W_SIZE)
        self.state = self.workspace[laws.W_S : laws.W_X]
        self.inputs = self.workspace[laws.W_X : laws.W_Y]
        self.outputs = self.workspace[laws.W_Y : laws.W_SIZE]
        self.step_code = OK  # the last step's return code
        # (the flights sample through laws.cascade_sample, which the cascade compiles or loads at its
        # construction; step and sample, its fallbacks, load at their first call)

    def window_storage(self, window: float) -> WindowStorage:
        """The residues' window (2 channels, ``laws.WINDOW_CAPACITY`` samples each) in the workspace,
        which the compiled sample pushes into from now on (laws.cascade_sample); ``window`` [s]."""
        W = self.workspace
        W[laws.W_WINDOW_ON], W[laws.W_WINDOW_LENGTH] = 1.0, window
        return WindowStorage(
            W[laws.W_WINDOW_RING : laws.W_S].reshape(2, 2, laws.WINDOW_CAPACITY),
            W[laws.W_WINDOW_ENDS : laws.W_WINDOW_RING].reshape(2, 2),
            W[laws.W_WINDOW_STATE : laws.W_WINDOW_ENDS],
            fixed=True,
        )

    @classmethod
    def build(cls, params: QuadrotorParams, **kwargs) -> NativeTick | None:
        """The tick for these parameters, or None (the API path) where it is switched off.
        ``kwargs``: as :func:`parameters`."""
        if not enabled():
            return None
        cbuild.record("indi_tick", jit.path())  # provenance: numba <version>, or why interpreted
        return cls(parameters(params, **kwargs))

    def seed(self, *, rotor_speed, rate, omega_prev) -> None:
        """The finite differences' previous samples (None: none) and the previous command."""
        s = self.state
        s[S_HAVE_W] = rotor_speed is not None
        s[S_W] = 0.0 if rotor_speed is None else rotor_speed
        s[S_HAVE_G] = rate is not None
        s[S_G] = 0.0 if rate is None else rate
        s[S_CMD] = omega_prev

    def step(self, *, specific_force, rate, rotor_speed, quat, thrusts, setpoint_rate, setpoint_quat) -> int:
        """One tick on the filtered signals and the NMPC setpoint; -> OK, SATURATED or INVALID.
        Results in :attr:`outputs` (layout :data:`Y`)."""
        x = self.inputs
        x[X["SF"]] = specific_force
        x[X["RATE"]] = rate
        x[X["ROTOR"]] = rotor_speed
        x[X["QUAT"]] = quat
        x[X["U0"]] = thrusts
        x[X["SPRATE"]] = setpoint_rate
        x[X["SPQUAT"]] = setpoint_quat
        self.step_code = self._fn(self.parameters, self.state, x, self.outputs)
        return self.step_code

    def sample(self, specific_force, rate, rotor_speed, quat, thrusts, plan0, plan1, s: float) -> int:
        """:meth:`step` with the setpoint taken from the NMPC's plan in the same compiled call
        (:func:`controllers.indi.laws.indi_sample`): the filtered f_B, Ω_f (3,), ω_f, q_f (4,), u_0
        (4,) [N], the plan's first two states (13,) and the fraction ``s`` in [0, 1] of its first
        stage; float64 vectors. Also writes ``outputs[Y["saturated"]]`` where the code is OK."""
        self.step_code = self._sample(
            self.parameters, self.state, self.inputs, self.outputs, specific_force, rate, rotor_speed, quat, thrusts,
            plan0, plan1, s,
        )  # fmt: skip
        return self.step_code
