"""The MuJoCo quadrotor plant (docs/MODEL.md#quadrotor): high-fidelity (spinning rotor bodies) or lumped,
optionally with the slung load on a spatial-tendon cable.

Forces the MJCF cannot express are added in a passive callback, so every RK4 stage sees them:

* rotor thrust ``c_t ω_i²`` along z_B and the G1 torques (roll, pitch from the thrust lever
  arms, yaw from the rotor drag reaction ``s_i c_q ω_i²``), ω the *actual* rotor speeds
  (hinge velocities, or the lag actuators' activations in the lumped model);
* Sun et al. body drag ``f_a,B`` at the centre of mass, on the airspeed ``Rᵀ (v - w)`` when a wind
  field ``w(t)`` is given (docs/MODEL.md#wind; the wind is logged, the controllers never see it);
* with any rotor-aerodynamic term on (``config.rotor_aero``, docs/MODEL.md#rotor-aerodynamics): thrust,
  G1 torques and drag instead from the one casadi law :func:`testbed.core.rotor_aero.rotor_aero_wrench`
  (the analytic twin's), evaluated at each stage; the compiled force model (quadrotor_native.py) is not
  extended with it (one source per law), so such a plant runs the casadi laws (:meth:`_law_forces`);
* the cable: a unilateral spring-damper ``T = max(0, k (l - L) + c l̇)`` for ``l > L`` and exactly
  zero when slack (MuJoCo's own tendon damping is not dead-banded, so the whole cable force
  lives here), applied through the tendon Jacobian;
* external disturbances: a force in the inertial frame and a torque in the body frame.

Each law has one source (:meth:`_register_forces`): the C of ``quadrotor_passive.c`` where it is built,
else the analytic twin's casadi laws; there is no hand-written Python copy of them.

State, in the analytic twin's layout: ``[ζ, v, q, Ω, ω]`` (17) or ``[..., ζ_L, v_L]`` (23).
"""

from __future__ import annotations

import logging
import math

import casadi as ca
import mujoco
import numpy as np

from testbed.core import Command, ExitStatus, SimulationEnded, TestbedError
from testbed.core.compiled_steps import FROM_ACT, FROM_QPOS, FROM_QVEL, FROM_SENSORDATA, CompiledPlantSteps
from testbed.core.lazy import LazyModule
from testbed.core.quadrotor_model import HOVER_POSITION, hover_state, spring_damper_tension
from testbed.core.quadrotor_params import QuadrotorParams
from testbed.core.rotor_aero import rotor_aero_wrench, stacked
from testbed.core.wind import WindField
from testbed.harness.disturbances import NO_WRENCH, Wrench
from testbed.harness.plants import mujoco_callbacks, quadrotor_native
from testbed.harness.plants.quadrotor_mjcf import QuadrotorModelConfig, build_model

log = logging.getLogger(__name__)


# the step checks, imported at the first check: they load numba, which a process that only names
# this module (the wing's) must not pay for
checks = LazyModule("testbed.harness.plants.quadrotor_checks")

MAX_SPEED = 200.0  # m/s: beyond this the run is declared diverged
MAX_BODY_RATE = 500.0  # rad/s
FLOOR_HEIGHT = 0.0  # m


def wind_extras(wind: WindField, time: float) -> dict[str, float]:
    """The wind [m/s] (inertial) at ``time`` [s] as the per-step log entries ``wind_x, wind_y, wind_z``."""
    wx, wy, wz = wind(time)
    return {"wind_x": wx, "wind_y": wy, "wind_z": wz}


def validate_rotor_command(values: np.ndarray, params: QuadrotorParams, *, time: float) -> np.ndarray:
    """Check a rotor-speed command [rad/s], shape (4,); clip round-off, refuse anything else."""
    cmd = np.asarray(values, dtype=float).reshape(-1)
    if cmd.shape == (4,):  # the usual case (this runs at every new command)
        lo, hi = params.rotor_speed_min, params.rotor_speed_max
        status = checks.rotor_command_status(cmd, lo, hi)
        if status == checks.COMMAND_OK:
            return cmd.copy()
        if status == checks.COMMAND_CLIPPED:
            out = np.empty(4)
            checks.clip_rotor_command(cmd, lo, hi, out)
            return out
    if cmd.shape != (4,):
        raise TestbedError(
            f"rotor command at t={time:.4f} s must have 4 rotor speeds [rad/s], got shape {np.shape(values)}"
        )
    if not np.all(np.isfinite(cmd)):
        raise TestbedError(
            f"rotor command at t={time:.4f} s is not finite: {cmd}; the controller "
            "must output finite rotor speeds (check its inputs for NaN)"
        )
    lo, hi = params.rotor_speed_min, params.rotor_speed_max
    tol = 1e-9 * hi
    if np.any(cmd < lo - tol) or np.any(cmd > hi + tol):
        raise TestbedError(
            f"rotor command at t={time:.4f} s is outside [{lo:.1f}, {hi:.1f}] rad/s: "
            f"{np.round(cmd, 3)}; clip it in the controller's allocation"
        )
    return np.clip(cmd, lo, hi)


class MujocoQuadrotor:
    """Quadrotor plant stepped by MuJoCo. See the module docstring for the force model."""

    name = "mujoco"

    def __init__(
        self,
        params: QuadrotorParams = QuadrotorParams(),
        config: QuadrotorModelConfig = QuadrotorModelConfig(),
        *,
        disturbance: Wrench = NO_WRENCH,
        wind: WindField | None = None,
    ) -> None:
        self.params = params
        self.config = config
        self.wind = wind  # the air the drag acts in (None: still air)
        self.disturbance = disturbance
        self.model = build_model(params, config)
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)
        m = self.model
        self._vehicle = m.body("vehicle").id
        if config.rotor_bodies:
            self._rotor_dofs = np.array([m.jnt_dofadr[m.joint(f"rotor{i + 1}").id] for i in range(4)])
            if self._rotor_dofs.tolist() != [6, 7, 8, 9]:
                raise AssertionError("the rotor hinges must be dofs 6..9 (the callback reads qvel[6:10])")
        self._load_dofs = (
            np.array([m.jnt_dofadr[m.joint(n).id] for n in ("payload_x", "payload_y", "payload_z")])
            if config.slung_load
            else None
        )
        self._load_qpos = (
            np.array([m.jnt_qposadr[m.joint(n).id] for n in ("payload_x", "payload_y", "payload_z")])
            if config.slung_load
            else None
        )
        self._sensor = {
            name: slice(
                m.sensor_adr[m.sensor(name).id], m.sensor_adr[m.sensor(name).id] + m.sensor_dim[m.sensor(name).id]
            )
            for name in ("accelerometer", "gyro", "position", "velocity", "attitude")
        }
        # Constant force-model coefficients, bound once for the callback's hot path.
        p = params
        self._ct = p.thrust_coeff
        self._cq = p.torque_coeff
        self._tilt_arms = tuple(tuple(row) for row in p.G1[1:3].tolist())  # τ_x, τ_y per unit thrust
        self._kd = tuple(p.drag_coeffs)
        self._kh = p.drag_quadratic
        self._drag = config.drag
        self._aero_on = config.rotor_aero.any  # then the casadi law runs: the C has no rotor aerodynamics
        self._law: ca.Function | None = None  # the casadi force law, built on first use (_law_forces)
        self._floor = config.crash_height
        load = p.slung_load
        self._cable = (load.cable_length, load.stiffness, load.damping)
        self._hook_offset = tuple(float(v) for v in load.hook_offset)
        if config.slung_load:
            self._hook_site, self._payload_site = m.site("hook").id, m.site("payload").id
            self._payload_body = int(m.site_bodyid[self._payload_site])
            if self._load_dofs.tolist() != list(range(self._load_dofs[0], self._load_dofs[0] + 3)) or (
                self._load_qpos.tolist() != list(range(self._load_qpos[0], self._load_qpos[0] + 3))
            ):
                raise AssertionError("the payload's slide joints must be three consecutive dofs and qpos entries")
        self._state_parts = self._views_of_state()
        # views of MjData for the step's checks, its command and the sensor readings (each MjData
        # attribute read makes a new array object)
        self._qvel6, self._ctrl, self._sensordata = self.data.qvel[0:6], self.data.ctrl, self.data.sensordata
        self._rotor_view = self._rotor_speeds(self.data)
        self.cable_tension = 0.0
        self._derived_stale = False  # after mj_step: ten_length, cable_tension are the last RK4 stage's
        self._warnings_seen = 0
        self._command = np.zeros(4)
        self._last_command: Command | None = None
        self._register_forces()
        self.reset()
        # the step checks compiled, or loaded from numba's cache, now rather than at the first step
        validate_rotor_command(self._command, params, time=0.0)
        self._check(self.data)

    @property
    def disturbance(self) -> Wrench:
        """The external wrench (force inertial, torque body) the force model adds."""
        return self._disturbance

    @disturbance.setter
    def disturbance(self, wrench: Wrench) -> None:
        self._disturbance = wrench
        if hasattr(self, "_native"):  # after construction: the force model follows the new wrench
            self._register_forces()

    def _register_forces(self) -> None:
        """Route MuJoCo's passive callback for this plant's data to its force model.

        The force model has one source per law: the C of ``quadrotor_passive.c`` (thrust, the G1
        torques, Sun et al.'s drag on the airspeed, the cable, the disturbances it knows), or,
        where it is not built or the rotor aerodynamics are on, the analytic twin's casadi law
        (:meth:`_law_forces`). A plain plant hands MuJoCo the C dispatcher directly; a subclass or
        a disturbance the C does not know keeps :meth:`_passive` in Python, which still runs the
        C for everything the C knows."""
        compiled = None if self._aero_on else quadrotor_native.NativeForces.build(self)
        self._compiled = compiled
        self._python_wrench = self.disturbance is not NO_WRENCH and (compiled is None or not compiled.has_wrench)
        direct = compiled is not None and not self._python_wrench and type(self)._passive is MujocoQuadrotor._passive
        self._native = compiled if direct else None
        mujoco_callbacks.register(self.data, self._passive, native=self._native)
        if compiled is not None and not direct:
            compiled.add()  # its entry in the C table, evaluated from _passive (after register: it removes old ones)

    # --- the force model (runs at every integrator stage) ---------------------------------
    def _rotor_speeds(self, d: mujoco.MjData) -> np.ndarray:
        """The actual rotor speeds (4,) [rad/s], a view of ``d``: the hinge velocities (dofs 6..9,
        checked at construction) or the lag actuators' activations."""
        return d.qvel[6:10] if self.config.rotor_bodies else d.act

    def _passive(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """This stage's forces into ``d.qfrc_passive``: the compiled model, else the casadi law,
        then a disturbance the C does not know. Subclasses add their own after ``super()``."""
        if self._compiled is not None:
            self._compiled(m, d)
        else:
            self._law_forces(m, d)
        if self._python_wrench:
            f_ext, tau_ext = self.disturbance(d.time)
            frc = d.qfrc_passive
            frc[0:3] += f_ext  # inertial force at the centre of mass
            frc[3:6] += tau_ext  # body torque (the free joint's rotational dofs are body-frame)

    def _law_forces(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """The force model from the analytic twin's laws, for a plant without the compiled one:
        :func:`~testbed.core.rotor_aero.rotor_aero_wrench` (thrust, G1 torques, drag, the rotor
        aerodynamics switched on) and :func:`~testbed.core.quadrotor_model.cable_tension`
        applied at the cable's ends by ``mj_applyFT``. Differs from the C in rounding only
        (``tests/test_native_plant.py``)."""
        if self._law is None:
            self._law = stacked(rotor_aero_wrench(self.params, self.config.rotor_aero, drag=self._drag))
            length, rate = ca.SX.sym("length"), ca.SX.sym("rate")  # the cable as self._cable has it (the
            tension = spring_damper_tension(*self._cable, length, rate)  # chain plant's: no force)
            self._tension_law = ca.Function("cable_tension", [length, rate], [tension])
        wind = [0.0, 0.0, 0.0] if self.wind is None else list(self.wind(d.time))
        qpos, qvel = d.qpos.tolist(), d.qvel.tolist()
        rotor = qvel[6:10] if self.config.rotor_bodies else d.act.tolist()
        x = qpos[3:7] + qvel[0:3] + wind + qvel[3:6] + rotor + qpos[0:3]
        wrench = np.asarray(self._law(x)).reshape(6)
        frc = d.qfrc_passive
        frc[0:3] += d.xmat[self._vehicle].reshape(3, 3) @ wrench[0:3]  # R f_B
        frc[3:6] += wrench[3:6]
        if self._load_dofs is not None:
            length = float(d.ten_length[0])
            tension = float(self._tension_law(length, float(d.ten_velocity[0])))
            self.cable_tension = tension
            if tension > 0.0:
                hook, payload = d.site_xpos[self._hook_site], d.site_xpos[self._payload_site]
                pull = (tension / length) * (payload - hook)  # on the vehicle at the hook, towards the payload
                zero = np.zeros(3)
                mujoco.mj_applyFT(m, d, pull, zero, hook, self._vehicle, frc)
                mujoco.mj_applyFT(m, d, -pull, zero, payload, self._payload_body, frc)

    # --- Plant interface --------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def state(self) -> np.ndarray:
        return np.concatenate(self._state_parts)

    def _views_of_state(self) -> tuple[np.ndarray, ...]:
        """The state's parts as views of MjData's arrays, in the analytic layout (their memory is
        MjData's for its lifetime, so they are taken once: :attr:`state` is one concatenation)."""
        d = self.data
        parts = [d.qpos[0:3], d.qvel[0:3], d.qpos[3:7], d.qvel[3:6], self._rotor_speeds(d)]
        if self.config.slung_load:
            q0, v0 = int(self._load_qpos[0]), int(self._load_dofs[0])
            parts += [d.qpos[q0 : q0 + 3], d.qvel[v0 : v0 + 3]]
        return tuple(parts)

    def set_state(self, x: np.ndarray, *, time: float | None = None) -> None:
        """Write a state in the analytic layout (17 or 23) into MuJoCo (also used as a puppet)."""
        x = np.asarray(x, dtype=float)
        expected = 23 if self.config.slung_load else 17
        if x.shape != (expected,):
            raise TestbedError(f"quadrotor state must have shape ({expected},), got {x.shape}")
        d = self.data
        d.qpos[0:3], d.qvel[0:3] = x[0:3], x[3:6]
        d.qpos[3:7] = x[6:10] / np.linalg.norm(x[6:10])
        d.qvel[3:6] = x[10:13]
        if self.config.rotor_bodies:
            d.qvel[self._rotor_dofs] = x[13:17]
        else:
            d.act[:] = x[13:17]
        if self.config.slung_load:
            d.qpos[self._load_qpos], d.qvel[self._load_dofs] = x[17:20], x[20:23]
        if time is not None:
            d.time = time
        mujoco.mj_forward(self.model, d)

    def reset(self, state: np.ndarray | None = None, *, seed: int | None = None) -> None:
        """Reset to ``state`` or to the hover keyframe. ``seed`` is unused (the plant is
        deterministic; sensor noise has its own generator)."""
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, m.key("hover").id)
        if state is not None:
            self.set_state(state, time=0.0)
        self._command = self._rotor_speeds(d).copy()
        self._last_command = None
        d.ctrl[:] = self._command
        self._warning_count = d.warning.number  # a view of MjData's counters, read after every step
        self._warnings_seen = int(self._warning_count.sum())
        mujoco.mj_forward(m, d)

    def step(self, command: Command) -> None:
        d = self.data
        if command is not self._last_command:  # the loop holds one Command between updates
            self._command = validate_rotor_command(command.values, self.params, time=d.time)
            self._last_command = command
            self._ctrl[:] = self._command
        mujoco.mj_step(self.model, d)
        self._derived_stale = True
        self._check(d)

    def _check(self, d: mujoco.MjData) -> None:
        """The state after a step (:func:`quadrotor_checks.state_status`); raises SimulationEnded
        naming what failed."""
        z, load_z = self._state_parts[0][2], math.nan if self._load_qpos is None else d.qpos[self._load_qpos[2]]
        floor = math.nan if self._floor is None else self._floor
        status = checks.state_status(
            self._qvel6, z, load_z, floor, MAX_SPEED, MAX_BODY_RATE, self._warning_count, self._warnings_seen
        )
        if status == checks.STATE_BAD_MOTION:
            self._raise_bad_state(d)
        if status == checks.STATE_FLOOR and z < floor:
            raise SimulationEnded(ExitStatus.CRASHED, f"vehicle reached the floor (z = {d.qpos[2]:.3f} m)", time=d.time)
        if status == checks.STATE_FLOOR:
            raise SimulationEnded(ExitStatus.CRASHED, "payload reached the floor", time=d.time)
        if status == checks.STATE_WARNING:
            names = [mujoco.mjtWarning(i).name for i, n in enumerate(d.warning.number) if n]
            raise SimulationEnded(ExitStatus.DIVERGED, f"MuJoCo warning {names}", time=d.time)

    @staticmethod
    def _raise_bad_state(d: mujoco.MjData) -> None:
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            raise SimulationEnded(ExitStatus.NAN, "non-finite state", time=d.time)
        raise SimulationEnded(
            ExitStatus.DIVERGED, f"speed or body rate beyond {MAX_SPEED} m/s, {MAX_BODY_RATE} rad/s", time=d.time
        )

    def read_sensors(self) -> dict[str, np.ndarray]:
        """Ideal readings at the current time: accelerometer (specific force, body) [m/s²],
        gyro [rad/s], position [m], velocity [m/s] (inertial), attitude quaternion, rotor
        speeds [rad/s]."""
        mujoco.mj_forward(self.model, self.data)  # sensordata after mj_step lag by one step
        self._derived_stale = False
        sd = self._sensordata.copy()  # one copy; the readings are views of it, not of MjData
        readings = {name: sd[s] for name, s in self._sensor.items()}
        readings["rotor_speed"] = self._rotor_view.copy()
        return readings

    def log_extras(self) -> dict[str, float]:
        """Per-step quantities worth logging: cable length [m], tension [N], slack flag; the wind
        [m/s] the plant felt (``wind_x, wind_y, wind_z``) when it has one."""
        air = {} if self.wind is None else wind_extras(self.wind, self.time)
        if not self.config.slung_load:
            return air
        if self._derived_stale:  # recompute tendon and cable from the end-of-step state
            mujoco.mj_fwdPosition(self.model, self.data)
            mujoco.mj_fwdVelocity(self.model, self.data)  # runs the passive callback: cable_tension
            self._derived_stale = False
        return {
            "cable_length": float(self.data.ten_length[0]),
            "cable_tension": self.cable_tension if self._compiled is None else self._compiled.tension,
            "cable_slack": float(self.data.ten_length[0] <= self.params.slung_load.cable_length),
            **air,
        }

    def compiled_steps(self) -> CompiledPlantSteps | None:
        """This plant's part of the loop's compiled segment (testbed/core/compiled_steps.py), or None
        where a step needs Python: the force model not the C dispatcher alone (a subclass, a
        disturbance the C does not know, the rotor aerodynamics), a wind or a cable to log."""
        if type(self) is not MujocoQuadrotor or self._native is None or self.wind is not None:
            return None
        if self.config.slung_load:
            return None
        d = self.data
        sources = ((FROM_QPOS, d.qpos), (FROM_QVEL, d.qvel), (FROM_ACT, d.act), (FROM_SENSORDATA, d.sensordata))

        def gather(views):
            """(source, index) of every entry of the MjData views ``views``, in order: where the
            state's and the readings' views (taken once, above) lie in MjData."""
            source, index = [], []
            for view in views:
                src, base = next((src, a) for src, a in sources if a.size and np.shares_memory(view, a))
                start = (view.ctypes.data - base.ctypes.data) // base.itemsize
                source += [src] * view.size
                index += range(start, start + view.size)
            return np.array(source, dtype=np.int64), np.array(index, dtype=np.int64)

        readings = {name: gather([self._sensordata[sl]]) for name, sl in self._sensor.items()}
        readings["rotor_speed"] = gather([self._rotor_view])
        floor = math.nan if self._floor is None else self._floor
        return CompiledPlantSteps(
            model_address=self.model._address,
            data_address=d._address,
            qpos=d.qpos,
            qvel=d.qvel,
            act=d.act if d.act.size else np.zeros(1),
            sensordata=d.sensordata,
            ctrl=self._ctrl,
            warnings=self._warning_count,
            state_gather=gather(self._state_parts),
            reading_gather=readings,
            limits=np.array(
                [MAX_SPEED, MAX_BODY_RATE, floor, self.params.rotor_speed_min, self.params.rotor_speed_max]
            ),
            warnings_seen=self._warnings_seen,
            check=lambda: self._check(self.data),
            adopt=self._adopt,
        )

    def _adopt(self, command: Command | None) -> None:
        """The compiled steps ended with ``command`` in MjData's ctrl (None: the next step checks its
        command again); MjData is past an mj_step."""
        self._command = self._ctrl.copy()
        self._last_command = command
        self._derived_stale = True

    def hover_state(self, position=HOVER_POSITION) -> np.ndarray:
        """The hover equilibrium in the analytic layout (the one the keyframe is built from)."""
        return hover_state(self.params, self.config.features(), position=position)

    def close(self) -> None:
        mujoco_callbacks.unregister(self.data)
        if getattr(self, "_compiled", None) is not None:
            self._compiled.remove()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown
            pass
