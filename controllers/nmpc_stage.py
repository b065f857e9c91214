"""The NMPC stage of the quadrotor cascades: the state the NMPC starts from (raw, filtered or
delayed measurements; measured or specific-force attitude), the solve on the reference horizon
with the elapsed-time warm start, and the plan's setpoint between solves."""

from __future__ import annotations

import math

import numpy as np

from controllers.cascade_config import CascadeConfig
from controllers.indi import (
    FilteredSignals,
    NmpcSetpoint,
    laws,
)
from controllers.nmpc import NMPCSolution, QuadrotorNMPC
from testbed.core import Measurement, StackedChannels
from testbed.core.quadrotor_params import QuadrotorParams


class _DelayedStates:
    """The raw NMPC state of ``samples`` measurements ago (the newest while fewer have arrived)."""

    def __init__(self, samples: int) -> None:
        from collections import deque

        self._buffer: deque = deque(maxlen=samples + 1)
        self._last_time: float | None = None

    def reset(self) -> None:
        self._buffer.clear()
        self._last_time = None

    def __call__(self, measurement: Measurement, attitude: str) -> np.ndarray:
        if measurement.time != self._last_time:
            self._buffer.append(_state_from(measurement, attitude, "raw"))
            self._last_time = measurement.time
        return self._buffer[0]


def _unit(q: np.ndarray) -> np.ndarray:
    """q / |q|, |q| = sqrt(q.q) as ``np.linalg.norm`` computes it for a vector (same bits), without
    its dispatch (this runs at every INDI sample)."""
    return q / math.sqrt(q.dot(q))


def _state_from(measurement: Measurement, attitude: str = "measured", states: str = "raw") -> np.ndarray:
    """The NMPC's 13-state [ζ, v, q, Ω] from the raw or the filtered measurement."""
    m = measurement.raw if states == "raw" else measurement.filtered
    q = np.asarray(m["attitude"], dtype=float)
    if states == "filtered":  # a filtered quaternion is no longer of unit norm
        q = _unit(q)
    if attitude == "specific_force":
        q = _equivalent_attitude(q, m["accelerometer"])
    return np.concatenate([m["position"], m["velocity"], q, m["gyro"]])


def _equivalent_attitude(quat: np.ndarray, specific_force: np.ndarray) -> np.ndarray:
    """q rotated by the smallest tilt that takes z_B onto the measured specific force.

    The non-gravity force on the vehicle is m R f_B = T z_B + F_ext. In the nominal model
    (no F_ext) the same force needs the attitude whose z_B is along R f_B; giving the NMPC that
    attitude turns an unknown force into an attitude the NMPC already knows how to correct,
    so a constant force is rejected without a steady position error. At hover without
    disturbance f_B is along z_B and nothing changes."""
    from controllers.indi.attitude import shortest_rotation
    from testbed.core.rotations import quat_multiply, quat_to_matrix

    q = quat / np.linalg.norm(quat)
    R = quat_to_matrix(q)
    f = R @ np.asarray(specific_force, dtype=float)
    if np.linalg.norm(f) < 1.0:  # near free fall the direction is meaningless
        return q
    return quat_multiply(shortest_rotation(R[:, 2], f / np.linalg.norm(f)), q)


def _signals_from(measurement: Measurement) -> FilteredSignals:
    f = measurement.filtered
    quat = np.asarray(f["attitude"], dtype=float)
    return FilteredSignals(
        specific_force=f["accelerometer"],
        rate=f["gyro"],
        rotor_speed=f["rotor_speed"],
        quat=quat / np.linalg.norm(quat),
    )


class NmpcStage:
    """Solves the NMPC every ``period`` on the reference horizon and interpolates its plan."""

    def __init__(self, params: QuadrotorParams, config: CascadeConfig) -> None:
        self.params = params
        self.period = config.nmpc_period
        self.solver = QuadrotorNMPC(params, config.nmpc)
        self._dt = config.nmpc.horizon / config.nmpc.steps
        self._n = config.nmpc.steps
        self._shift_elapsed = config.warm_start == "elapsed"
        self._attitude, self._states = config.nmpc_attitude, config.nmpc_states
        self._delayed = _DelayedStates(config.nmpc_delay_samples) if config.nmpc_states == "delayed" else None
        self._stacked_layout: object = None  # the channel layout _stacked_index gathers from
        self._stacked_index = np.zeros(0, dtype=np.int64)
        self.solution: NMPCSolution | None = None
        self.t_solved = 0.0
        self.failures = 0
        level = np.zeros(13)
        level[6] = 1.0
        laws.plan_fraction(0.0, 0.0, 1.0)
        laws.plan_setpoint(level, level, 0.5)  # compiled, or loaded from numba's cache, now: not in the loop

    def reset(self) -> None:
        self.solver.reset()
        self.solution = None
        self.failures = 0
        if self._delayed is not None:
            self._delayed.reset()

    def state(self, measurement: Measurement) -> np.ndarray:
        """The 13-state the NMPC starts from (CascadeConfig.nmpc_states, .nmpc_attitude)."""
        if self._delayed is not None:
            return self._delayed(measurement, self._attitude)
        channels = measurement.raw if self._states == "raw" else measurement.filtered
        if type(channels) is StackedChannels and self._attitude == "measured":
            return self._stacked_state(channels)
        return _state_from(measurement, self._attitude, self._states)

    def _stacked_state(self, channels: StackedChannels) -> np.ndarray:
        """:func:`_state_from` of a measurement the compiled segment made, in one gather from its
        stacked readings (the quaternion of filtered states made unit as :func:`_unit` does)."""
        if channels.slices is not self._stacked_layout:
            parts = [channels.slices[name] for name in ("position", "velocity", "attitude", "gyro")]
            self._stacked_index = np.concatenate([np.arange(sl.start, sl.stop) for sl in parts])
            self._stacked_layout = channels.slices
        x = channels.stacked[self._stacked_index]
        if self._states == "filtered":
            x[6:10] = _unit(x[6:10])
        return x

    def solve(self, t: float, x0: np.ndarray, reference, *, rate_bound=None, u_bounds=None) -> NMPCSolution:
        x_ref, u_ref = reference.horizon(t, self._dt, self._n)
        elapsed = t - self.t_solved if self._shift_elapsed and self.solution is not None else None
        sol = self.solver.solve(x0, x_ref, u_ref, rate_bound=rate_bound, u_bounds=u_bounds, elapsed=elapsed)
        if not sol.success:
            self.failures += 1
        self.solution, self.t_solved = sol, t
        return sol

    def setpoint(self, t: float) -> NmpcSetpoint:
        """u_0 and the plan's body rate and attitude at time t (linear between stages 0 and 1:
        :func:`controllers.indi.laws.plan_setpoint`)."""
        thrusts, x0, x1, s = self.plan_point(t)
        rate, quat = laws.plan_setpoint(x0, x1, s)
        return NmpcSetpoint(thrusts=thrusts, rate=rate, quat=quat)

    def plan_point(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """What the setpoint at time t is made of: u_0 (4,) [N], the plan's states x_0, x_1 (13,)
        and the fraction s in [0, 1] of its first stage elapsed since the solve."""
        sol = self.solution
        x_plan = sol.x_plan
        return sol.u_plan[0], x_plan[0], x_plan[1], laws.plan_fraction(t, self.t_solved, self._dt)

    def write_plan(self, workspace: np.ndarray) -> None:
        """What :meth:`plan_point` reads, into the compiled tick's workspace (``laws.W_*``)."""
        sol = self.solution
        workspace[laws.W_T_SOLVED], workspace[laws.W_STAGE_DT] = self.t_solved, self._dt
        workspace[laws.W_U0 : laws.W_U0 + 4] = sol.u_plan[0]
        workspace[laws.W_X0 : laws.W_X1 + 13] = sol.x_plan[:2].reshape(26)  # x_0 then x_1 (W_X1 = W_X0 + 13)

    def info(self, sol: NMPCSolution) -> dict:
        return {
            "solve_time": sol.solve_time,
            "iterations": sol.iterations,
            "nmpc_status": sol.status,
            "success": sol.success,
            "max_rate_slack": sol.max_rate_slack,
            "solver_failures": self.failures,
            "qp_retries": sol.qp_retries,
            "qp_robust_retries": sol.qp_robust_retries,
            "qp_retry_time": sol.qp_retry_time,
        }
