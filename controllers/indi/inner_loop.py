"""The two INDI inner loops the controllers are built from, one step per INDI sample.

* :class:`TiltPrioritizedINDI` ("ours", thesis §VI-C / §4.3.1): position INDI (47), (50),
  (52), (54) gives the thrust vector, tilt-prioritised attitude INDI (55) with the §4.4.1
  normalisation and 90-degree trigger gives Ω̇_c, and (53) the torque.
* :class:`AttitudeINDI` (the loosely coupled baseline, Sun et al. 2022, thesis Fig. 4.1):
  ``τ_c = τ_f + I_v (Ω̇_NMPC - Ω̇_f)``, with Ω̇_NMPC from (51), and ``T_c = T_NMPC``.

Both return ``(T_c, τ_c)`` for :class:`controllers.allocation.RotorAllocator` and expose the
disturbance estimates (T_ext, τ_ext) for the residues of :mod:`controllers.tightening`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.indi import laws
from controllers.indi.attitude import (
    TiltPrioritizedGains,
    TiltPrioritizedResult,
    commanded_attitude,
    desired_rate_acceleration,
    tilt_prioritized_acceleration,
    torque_command,
)
from controllers.indi.estimation import (
    DisturbanceEstimate,
    FilteredSignals,
    FiniteDifference,
    RotorWrenchEstimator,
    estimate_disturbance,
)
from controllers.indi.position import ThrustCommand, thrust_vector_command
from testbed.core import TestbedError
from testbed.core.quadrotor_params import QuadrotorParams


@dataclass(frozen=True)
class NmpcSetpoint:
    """What the NMPC hands the inner loop: ``thrusts`` u_0 (4,) [N]; ``rate`` Ω_ref for
    Ω_e (3,) [rad/s]; ``quat`` the attitude whose heading q_c keeps (4,) [w, x, y, z]."""

    thrusts: np.ndarray
    rate: np.ndarray
    quat: np.ndarray

    def wrench(self, params: QuadrotorParams) -> tuple[float, np.ndarray]:
        """``(T_NMPC [N], τ_NMPC (3,) [N m]) = G1 u_0`` (nominal, G1 only)."""
        thrusts = np.asarray(self.thrusts, dtype=float).reshape(4)
        if not np.all(np.isfinite(thrusts)):
            raise TestbedError(f"INDI got non-finite NMPC thrusts u_0 = {thrusts}")
        w = laws.matvec4(params.G1, np.ascontiguousarray(thrusts))
        return float(w[0]), w[1:4]


@dataclass(frozen=True)
class InnerLoopCommand:
    """``thrust`` T_c [N] and ``torque`` τ_c (3,) [N m] for the allocation, with what led
    to them: ``rate_dot_cmd`` Ω̇_c, ``rate_dot`` Ω̇_f (3,) [rad/s²], the NMPC wrench, the
    disturbance estimate, and (tilt-prioritised loop only) the thrust vector and tilt law."""

    thrust: float
    torque: np.ndarray
    rate_dot_cmd: np.ndarray
    rate_dot: np.ndarray
    thrust_nmpc: float
    torque_nmpc: np.ndarray
    disturbance: DisturbanceEstimate
    thrust_vector: ThrustCommand | None = None
    tilt: TiltPrioritizedResult | None = None


class _IndiBase:
    """Shared state: the (49) rotor-speed and gyro finite differences."""

    def __init__(self, params: QuadrotorParams, *, dt: float, rotor_acceleration_term: bool = True) -> None:
        self.params = params
        self.dt = float(dt)
        self._rotor = RotorWrenchEstimator(params, dt=dt, rotor_acceleration_term=rotor_acceleration_term)
        self._gyro = FiniteDifference(dt=dt, size=3)

    def reset(self, *, rotor_speed: np.ndarray | None = None, rate: np.ndarray | None = None) -> None:
        """Forget (or seed) the previous filtered rotor speed (4,) and gyro (3,) samples."""
        self._rotor.reset(rotor_speed)
        self._gyro.reset(rate)

    @property
    def difference_state(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The previous filtered rotor speed (4,) and gyro (3,) samples (copies; None: none yet),
        what :meth:`reset` seeds."""
        return self._rotor.previous_speed, self._gyro.previous

    def _measure(self, signals: FilteredSignals) -> tuple[np.ndarray, DisturbanceEstimate]:
        signals.check_finite()
        rate_dot_fd = self._gyro.update(signals.rate)
        rate_dot = rate_dot_fd if signals.rate_dot is None else np.asarray(signals.rate_dot, float)
        rotor = self._rotor.update(signals.rotor_speed)
        return rate_dot, estimate_disturbance(params=self.params, signals=signals, rate_dot=rate_dot, rotor=rotor)


class TiltPrioritizedINDI(_IndiBase):
    """Position INDI + tilt-prioritised attitude INDI of the tightly coupled controller."""

    def __init__(
        self,
        params: QuadrotorParams,
        *,
        dt: float,
        gains: TiltPrioritizedGains = TiltPrioritizedGains(),
        rotor_acceleration_term: bool = True,
    ) -> None:
        super().__init__(params, dt=dt, rotor_acceleration_term=rotor_acceleration_term)
        self.gains = gains

    def step(self, *, signals: FilteredSignals, setpoint: NmpcSetpoint) -> InnerLoopCommand:
        rate_dot, dist = self._measure(signals)
        inertia = self.params.inertia_matrix
        thrust_nmpc, torque_nmpc = setpoint.wrench(self.params)
        vector = thrust_vector_command(
            params=self.params,
            thrust_nmpc=thrust_nmpc,
            quat=signals.quat,
            specific_force=signals.specific_force,
            rotor_thrust=dist.rotor.thrust,
        )
        q_cmd = commanded_attitude(thrust_direction=vector.direction, heading=setpoint.quat)
        feedforward = desired_rate_acceleration(inertia=inertia, torque_nmpc=torque_nmpc, rate=signals.rate)
        tilt = tilt_prioritized_acceleration(
            gains=self.gains,
            inertia=inertia,
            q_cmd=q_cmd,
            q_meas=signals.quat,
            rate_error=np.asarray(setpoint.rate, float) - signals.rate,
            rate_dot_ff=feedforward,
            torque_ext=dist.torque,
        )
        torque = torque_command(
            inertia=inertia, rate_dot_cmd=tilt.rate_dot_cmd, rate_dot=rate_dot, rotor_torque=dist.rotor.torque
        )
        thrust = thrust_nmpc if tilt.triggered else vector.magnitude
        return InnerLoopCommand(
            thrust=thrust,
            torque=torque,
            rate_dot_cmd=tilt.rate_dot_cmd,
            rate_dot=rate_dot,
            thrust_nmpc=thrust_nmpc,
            torque_nmpc=torque_nmpc,
            disturbance=dist,
            thrust_vector=vector,
            tilt=tilt,
        )


class AttitudeINDI(_IndiBase):
    """Attitude-only INDI of the loosely coupled baseline: the NMPC's thrust is used as is."""

    def step(self, *, signals: FilteredSignals, setpoint: NmpcSetpoint) -> InnerLoopCommand:
        rate_dot, dist = self._measure(signals)
        inertia = self.params.inertia_matrix
        thrust_nmpc, torque_nmpc = setpoint.wrench(self.params)
        rate_dot_ref = desired_rate_acceleration(inertia=inertia, torque_nmpc=torque_nmpc, rate=signals.rate)
        torque = torque_command(
            inertia=inertia, rate_dot_cmd=rate_dot_ref, rate_dot=rate_dot, rotor_torque=dist.rotor.torque
        )
        return InnerLoopCommand(
            thrust=thrust_nmpc,
            torque=torque,
            rate_dot_cmd=rate_dot_ref,
            rate_dot=rate_dot,
            thrust_nmpc=thrust_nmpc,
            torque_nmpc=torque_nmpc,
            disturbance=dist,
        )
