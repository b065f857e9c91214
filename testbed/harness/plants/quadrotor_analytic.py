"""The analytic twin of the quadrotor: the thesis' ODEs (quadrotor_model.full_dynamics)
integrated with RK4 at the physics rate, behind the same Plant interface as the MuJoCo plant.

With a wind field (:class:`testbed.core.wind.WindField`) the drag acts on the airspeed ``v - w``, the
wind sampled at the RK4 stage times like the disturbance (docs/MODEL.md#wind). With rotor aerodynamics
(``QuadFeatures.rotor_aero``) the ODE takes thrust, G1 torques and drag from the one law
:func:`testbed.core.rotor_aero.rotor_aero_wrench` that the MuJoCo plant evaluates too
(docs/MODEL.md#rotor-aerodynamics).

A high-accuracy reference (:func:`integrate_high_accuracy`, DOP853 at tight tolerances with the
command held over each physics step) is provided for tests and the fidelity report.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from testbed.core import Command, ExitStatus, SimulationEnded, TestbedError
from testbed.core.integrators import rk4_step
from testbed.core.quadrotor_model import (
    HOVER_POSITION,
    LOAD_POS,
    POS,
    QUAT,
    RATE,
    ROTOR,
    VEL,
    QuadFeatures,
    full_dynamics,
    hover_state,
)
from testbed.core.quadrotor_params import GRAVITY, QuadrotorParams
from testbed.core.rotations import quat_to_matrix
from testbed.core.wind import WindField
from testbed.harness.disturbances import NO_WRENCH, Wrench
from testbed.harness.plants.quadrotor_mujoco import (
    FLOOR_HEIGHT,
    MAX_BODY_RATE,
    MAX_SPEED,
    validate_rotor_command,
    wind_extras,
)


def rk4_step_function(params: QuadrotorParams, features: QuadFeatures, *, wind: bool = False) -> ca.Function:
    """One RK4 step: (x, ω_c, f0, τ0, f½, τ½, f1, τ1, h) -> x_next, with the disturbance
    sampled at the stage times t, t + h/2, t + h (the same stages MuJoCo's RK4 uses); with
    ``wind`` three more inputs, the wind [m/s] at those stage times: (..., h, w0, w½, w1)."""
    f = full_dynamics(params, features, wind=wind)
    n = features.state_dim
    x = ca.SX.sym("x", n)
    w = ca.SX.sym("omega_cmd", 4)
    dist = [ca.SX.sym(name, 3) for name in ("f0", "t0", "fh", "th", "f1", "t1")]
    h = ca.SX.sym("h")
    if not wind:
        x_next = rk4_step(lambda xs, stage: f(xs, w, dist[2 * stage], dist[2 * stage + 1])[0], x, h)
        return ca.Function("quad_rk4", [x, w, *dist, h], [x_next]).expand()
    air = [ca.SX.sym(name, 3) for name in ("w0", "wh", "w1")]
    x_next = rk4_step(lambda xs, stage: f(xs, w, dist[2 * stage], dist[2 * stage + 1], air[stage])[0], x, h)
    return ca.Function("quad_rk4_wind", [x, w, *dist, h, *air], [x_next]).expand()


class AnalyticQuadrotor:
    """The thesis model as a plant: RK4 at ``dt`` on the casadi ODE."""

    name = "analytic"

    def __init__(
        self,
        params: QuadrotorParams = QuadrotorParams(),
        features: QuadFeatures = QuadFeatures(),
        *,
        dt: float = 0.002,
        disturbance: Wrench = NO_WRENCH,
        crash_height: float | None = FLOOR_HEIGHT,
        wind: WindField | None = None,
    ) -> None:
        if not dt > 0:
            raise TestbedError(f"physics step must be > 0 s, got {dt!r}")
        self.params = params
        self.features = features
        self.dt = dt
        self.disturbance = disturbance
        self._floor = crash_height
        self.wind = wind
        self._f = full_dynamics(params, features, wind=wind is not None)
        self._rk4 = rk4_step_function(params, features, wind=wind is not None)
        self._x = np.zeros(features.state_dim)
        self._t = 0.0
        self._command = np.zeros(4)
        self._last_command: Command | None = None
        self.reset()

    @property
    def time(self) -> float:
        return self._t

    @property
    def state(self) -> np.ndarray:
        return self._x.copy()

    def hover_state(self, position=HOVER_POSITION) -> np.ndarray:
        return hover_state(self.params, self.features, position=position)

    def reset(self, state: np.ndarray | None = None, *, seed: int | None = None) -> None:
        x = self.hover_state() if state is None else np.asarray(state, dtype=float).copy()
        if x.shape != (self.features.state_dim,):
            raise TestbedError(f"quadrotor state must have shape ({self.features.state_dim},), got {x.shape}")
        self._x = x
        self._t = 0.0
        self._command = x[ROTOR].copy()
        self._last_command = None

    def _wrench(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.disturbance(t) if self.disturbance is not NO_WRENCH else (np.zeros(3), np.zeros(3))

    def step(self, command: Command) -> None:
        if command is not self._last_command:
            self._command = validate_rotor_command(command.values, self.params, time=self._t)
            self._last_command = command
        t, h = self._t, self.dt
        f0, t0 = self._wrench(t)
        fh, th = self._wrench(t + 0.5 * h)
        f1, t1 = self._wrench(t + h)
        if self.wind is None:
            x = np.asarray(self._rk4(self._x, self._command, f0, t0, fh, th, f1, t1, h)).ravel()
        else:
            air = (self.wind(t), self.wind(t + 0.5 * h), self.wind(t + h))
            x = np.asarray(self._rk4(self._x, self._command, f0, t0, fh, th, f1, t1, h, *air)).ravel()
        x[QUAT] /= np.linalg.norm(x[QUAT])
        self._x = x
        self._t = t + h
        self._check(x)

    def _check(self, x: np.ndarray) -> None:
        if not np.all(np.isfinite(x)):
            raise SimulationEnded(ExitStatus.NAN, "non-finite state", time=self._t)
        if np.abs(x[VEL]).max() > MAX_SPEED or np.abs(x[RATE]).max() > MAX_BODY_RATE:
            raise SimulationEnded(ExitStatus.DIVERGED, "speed or body rate out of bounds", time=self._t)
        if self._floor is not None and x[POS][2] < self._floor:
            raise SimulationEnded(ExitStatus.CRASHED, f"vehicle reached the floor (z = {x[2]:.3f} m)", time=self._t)
        if self._floor is not None and self.features.slung_load and x[LOAD_POS][2] < self._floor:
            raise SimulationEnded(ExitStatus.CRASHED, "payload reached the floor", time=self._t)

    def derivatives(self) -> tuple[np.ndarray, float]:
        """(ẋ, cable tension [N]) at the current state and command."""
        f_ext, tau_ext = self._wrench(self._t)
        air = () if self.wind is None else (self.wind(self._t),)
        xdot, tension = self._f(self._x, self._command, f_ext, tau_ext, *air)
        return np.asarray(xdot).ravel(), float(tension)

    def read_sensors(self) -> dict[str, np.ndarray]:
        """Ideal readings, the same channels and frames as the MuJoCo plant's."""
        x = self._x
        xdot, _ = self.derivatives()
        R = quat_to_matrix(x[QUAT])
        specific_force = R.T @ (xdot[VEL] - np.array([0.0, 0.0, -GRAVITY]))
        return {
            "accelerometer": specific_force,
            "gyro": x[RATE].copy(),
            "position": x[POS].copy(),
            "velocity": x[VEL].copy(),
            "attitude": x[QUAT].copy(),
            "rotor_speed": x[ROTOR].copy(),
        }

    def log_extras(self) -> dict[str, float]:
        """Cable length [m], tension [N], slack flag with the load; the wind [m/s] the plant felt."""
        air = {} if self.wind is None else wind_extras(self.wind, self._t)
        if not self.features.slung_load:
            return air
        x = self._x
        R = quat_to_matrix(x[QUAT])
        hook = x[POS] + R @ np.asarray(self.params.slung_load.hook_offset)
        length = float(np.linalg.norm(x[LOAD_POS] - hook))
        return {
            "cable_length": length,
            "cable_tension": self.derivatives()[1],
            "cable_slack": float(length <= self.params.slung_load.cable_length),
            **air,
        }

    def close(self) -> None:
        pass


def integrate_high_accuracy(
    params: QuadrotorParams,
    features: QuadFeatures,
    x0: np.ndarray,
    commands: np.ndarray,
    *,
    dt: float,
    disturbance: Wrench = NO_WRENCH,
    wind: WindField | None = None,
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> np.ndarray:
    """DOP853 solution with ``commands[k]`` (shape (K, 4), rad/s) held over [k dt, (k+1) dt].

    Returns the states at the step boundaries, shape (K + 1, n). Each interval is integrated
    separately so the zero-order hold's corners never fall inside a step.
    """
    from scipy.integrate import solve_ivp  # here, not at import (~0.35 s)

    f = full_dynamics(params, features, wind=wind is not None)
    xs = [np.asarray(x0, dtype=float)]
    for k, w in enumerate(np.asarray(commands, dtype=float)):

        def rhs(t, x, w=w):
            f_ext, tau_ext = disturbance(t)
            air = () if wind is None else (wind(t),)
            return np.asarray(f(x, w, f_ext, tau_ext, *air)[0]).ravel()

        sol = solve_ivp(rhs, (k * dt, (k + 1) * dt), xs[-1], method="DOP853", rtol=rtol, atol=atol)
        x = sol.y[:, -1].copy()
        x[QUAT] /= np.linalg.norm(x[QUAT])
        xs.append(x)
    return np.array(xs)
