"""Wing-flap section plants: the MuJoCo model and the analytic twin, same interface.

State ``[h, α, ḣ, α̇, β]`` (m, rad, m/s, rad/s, rad); command ``Command(values=[β_c])`` [rad],
clamped to ±``flap_limit`` (10 deg) and flagged (:attr:`last_command_clamped`,
:attr:`clamp_count`, :attr:`info`). Both plants start from the thesis' initial state
``[-0.02 m, 10 deg, 0, 0, 0]`` unless told otherwise.

MuJoCo plant (:class:`MujocoWingPlant`): carriage on a slide (plunge, down), wing on a hinge at
the elastic axis, flap on a hinge; RK4 at 1 kHz. Springs, dampers, the quasi-steady aerodynamics
(23)-(24), the disturbances and the flap servo torque are generalised forces written by a passive
callback (:mod:`testbed.plants.mujoco_callbacks`), so every RK4 stage sees them. The servo (25)
is the MuJoCo actuator's activation ``act`` (``dyntype="filter"``, τ_β = 30 ms). Two switchable
high-fidelity features (:class:`WingFeatures`):

* ``exact_kinematics``: MuJoCo's own rigid-body dynamics, ``M(q)`` with ``M_hα = S_α cos α`` and
  the centrifugal term. Off: the callback writes the generalised force that makes MuJoCo's
  accelerations equal those of the constant, small-angle mass matrix of (22) (``M(q) q̈_lin + c``).
* ``flap_inertia``: the flap is a rigid body (mass, CoM aft of the hinge, inertia; WingParams)
  driven along the servo output by an ideal, irreversible servo (computed torque, with tracking
  error dynamics of bandwidth ``servo_bandwidth``); the aerodynamics see the flap's actual hinge
  angle. Off: the flap body is massless and kinematic (its hinge is set to ``act`` every step) and
  the aerodynamics see the servo output ``act`` directly, exactly as in (22)-(25).

With both off (:meth:`WingFeatures.analytic`) the MuJoCo plant reproduces the analytic model to
integrator accuracy. Analytic plant (:class:`AnalyticWingPlant`): the casadi model of
:mod:`testbed.plants.wing_model` integrated with RK4 at the physics rate;
:func:`simulate_reference` integrates it with DOP853 as a high-accuracy reference.

Sensors (:func:`wing_sensor_config`): plunge and pitch angles and rates (encoders), plunge
acceleration from the carriage accelerometer (``plunge_acc = -a_z`` of the ``imu`` site), flap
angle; 100 Hz through the 30 Hz Butterworth. There is no angular accelerometer: the pitch
acceleration comes from differentiating the *filtered* pitch rate, done by
:class:`PitchAccelerationEstimator` on the controller side of the sensor suite.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import casadi as ca
import mujoco
import numpy as np

from testbed.core import Command, ExitStatus, Measurement, SimulationEnded, TestbedError
from testbed.plants import mujoco_callbacks
from testbed.plants import wing_model
from testbed.plants.wing_params import WingConditions, WingParams, wing_params
from testbed.sensors import ChannelSpec, SensorSuiteConfig

log = logging.getLogger(__name__)

MODEL_DIR = Path(__file__).resolve().parent.parent / "models" / "wing_section"
SCENE_XML = MODEL_DIR / "scene.xml"
INITIAL_STATE = np.array([-0.02, math.radians(10.0), 0.0, 0.0, 0.0])  # thesis §V-B
PHYSICS_DT = 0.001                      # s (1000 Hz)
SENSOR_CHANNELS = ("plunge", "pitch", "plunge_rate", "pitch_rate", "plunge_acc", "flap")
_MASSLESS_FLAP = (1e-8, 1e-10)          # kg, kg m^2: what "massless" means to MuJoCo
_MIN_BODY_MASS = 1e-6                   # kg: carriage mass when m_t == m_w (single-mass sets)


@dataclass(frozen=True)
class WingFeatures:
    """Which high-fidelity effects the MuJoCo plant includes (see the module docstring)."""

    exact_kinematics: bool = True        # rigid-body M(q) and velocity-product terms
    flap_inertia: bool = True            # flap as a rigid body behind an ideal servo
    servo_bandwidth: float = 1000.0      # rad/s, flap tracking error poles (double, critically damped)
    aero: bool = True                    # quasi-steady lift and moment (off only for checks)
    damping: bool = True                 # c_h, c_α (off only for checks)

    def __post_init__(self) -> None:
        if not self.servo_bandwidth > 0:
            raise TestbedError(f"WingFeatures.servo_bandwidth must be > 0 rad/s, got {self.servo_bandwidth!r}")

    @classmethod
    def analytic(cls, **changes) -> "WingFeatures":
        """MuJoCo configured to the analytic model's assumptions (both features off)."""
        return cls(exact_kinematics=False, flap_inertia=False, **changes)

    @classmethod
    def high_fidelity(cls, **changes) -> "WingFeatures":
        return cls(exact_kinematics=True, flap_inertia=True, **changes)

    @property
    def label(self) -> str:
        parts = [name for name, on in (("exact kinematics", self.exact_kinematics),
                                       ("flap inertia", self.flap_inertia)) if on]
        return " + ".join(parts) if parts else "analytic assumptions"


def _as_params(params: WingParams | str) -> WingParams:
    return wing_params(params) if isinstance(params, str) else params


def _as_conditions(conditions: WingConditions | float | Callable[[float], float]) -> WingConditions:
    return conditions if isinstance(conditions, WingConditions) else WingConditions(conditions)


def wing_sensor_config(*, rate_hz: float = 100.0, cutoff_hz: float | None = 30.0) -> SensorSuiteConfig:
    """Default rig sensors: 100 Hz, second-order Butterworth at 30 Hz, no noise (thesis §V-A)."""
    return SensorSuiteConfig(tuple(ChannelSpec(name, 1) for name in SENSOR_CHANNELS),
                             rate_hz=rate_hz, filter_cutoff_hz=cutoff_hz)


class PitchAccelerationEstimator:
    """α̈_f from the backward difference of the filtered pitch rate [rad/s²].

    Lives on the controller side of the sensor suite (a rig has no angular accelerometer); call it
    once per measurement. The difference adds half a sample (5 ms at 100 Hz) of delay; the first
    call returns 0.
    """

    def __init__(self, *, channel: str = "pitch_rate") -> None:
        self.channel = channel
        self._last: tuple[float, float] | None = None

    def reset(self) -> None:
        self._last = None

    def __call__(self, measurement: Measurement) -> float:
        rate = float(np.asarray(measurement.filtered[self.channel]).reshape(-1)[0])
        last, self._last = self._last, (measurement.time, rate)
        if last is None or measurement.time <= last[0]:
            return 0.0
        return (rate - last[1]) / (measurement.time - last[0])


# --- MuJoCo model -----------------------------------------------------------------------
def build_wing_model(params: WingParams | str = "default", features: WingFeatures = WingFeatures(),
                     *, dt: float = PHYSICS_DT, integrator: str = "RK4") -> mujoco.MjModel:
    """Compile ``scene.xml`` with inertials, geometry and servo set from ``params``.

    Masses are placed so that at β = 0 MuJoCo's (h, α) mass-matrix block is exactly
    ``[[m_t, m_w x_α b], [m_w x_α b, I_α]]``; with ``flap_inertia`` off the flap body is massless
    (1e-8 kg, 1e-10 kg m², centre of mass on the hinge axis) and its mass is in the wing body.
    """
    p = _as_params(params)
    spec = mujoco.MjSpec.from_file(str(SCENE_XML))
    try:
        spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
    except AttributeError:
        raise TestbedError(f"unknown integrator {integrator!r}; use RK4, Euler, implicit or "
                           "implicitfast") from None
    spec.option.timestep = dt
    b, a = p.semichord, p.elastic_axis
    x_hinge = p.flap_hinge_offset
    if features.flap_inertia:
        m_f, e_f, i_f = p.flap_mass, p.flap_cg_offset, p.flap_inertia_cg
    else:
        m_f, e_f, i_f = _MASSLESS_FLAP[0], 0.0, _MASSLESS_FLAP[1]
    m_wing = p.wing_mass - m_f
    carriage_mass = p.total_mass - p.wing_mass
    if carriage_mass < _MIN_BODY_MASS:   # single-mass sets: take a token mass from the wing
        carriage_mass = _MIN_BODY_MASS
        m_wing -= _MIN_BODY_MASS
    x_wing = (p.static_moment - m_f * (x_hinge + e_f)) / m_wing
    i_wing = p.pitch_inertia - m_wing * x_wing ** 2 - i_f - m_f * (x_hinge + e_f) ** 2
    if i_wing <= 0:
        raise TestbedError(f"the flap ({m_f} kg, {e_f} m aft of the hinge) carries more pitch inertia "
                           f"than I_α = {p.pitch_inertia} kg m² allows; lighten the flap")

    def set_inertial(name: str, mass: float, x: float, inertia: float) -> None:
        body = spec.body(name)
        body.mass, body.ipos, body.inertia = mass, [x, 0.0, 0.0], [inertia] * 3
        body.iquat = [1.0, 0.0, 0.0, 0.0]
        body.explicitinertial = True

    set_inertial("carriage", carriage_mass, 0.0, 0.01)
    set_inertial("wing", m_wing, x_wing, i_wing)
    set_inertial("flap", m_f, e_f, i_f)
    spec.body("flap").pos = [x_hinge, 0.0, 0.0]
    leading_edge, trailing_edge = -(1.0 + a) * b, (1.0 - a) * b
    half_span = 0.5 * p.span
    wing_geom = spec.geom("wing")
    wing_geom.pos = [0.5 * (leading_edge + x_hinge), 0.0, 0.0]
    wing_geom.size = [0.5 * (x_hinge - leading_edge), half_span, wing_geom.size[2]]
    flap_geom = spec.geom("flap")
    flap_geom.pos = [0.5 * (trailing_edge - x_hinge), 0.0, 0.0]
    flap_geom.size = [0.5 * (trailing_edge - x_hinge), half_span, flap_geom.size[2]]
    servo = spec.actuator("flap_servo")
    servo.dynprm = [p.servo_time_constant] + [0.0] * (len(servo.dynprm) - 1)
    servo.ctrlrange = [-p.flap_limit, p.flap_limit]
    return mujoco_callbacks.compile_model(spec=spec)


class _WingForces:
    """The passive-callback force model (called at every integrator stage)."""

    def __init__(self, model: mujoco.MjModel, params: WingParams, features: WingFeatures,
                 conditions: WingConditions) -> None:
        self.p, self.features, self.conditions = params, features, conditions
        self.mass = np.zeros((model.nv, model.nv))
        self.bias = np.zeros(model.nv)
        # small-angle mass matrix: (22)'s block, plus the flap column at q = 0 if it has inertia
        data0 = mujoco.MjData(model)
        mujoco.mj_forward(model, data0)
        m0 = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data0, m0)
        m0[:2, :2] = params.mass_matrix
        if not features.flap_inertia:
            m0[:2, 2] = 0.0
        self.m0_inv = np.linalg.inv(m0[:2, :2]).tolist()
        self.m0_flap = m0[:2, 2].tolist()
        self.tau = params.servo_time_constant
        self.w = features.servo_bandwidth
        self.last = (0.0, 0.0, 0.0, 0.0, 0.0)  # U, lift, moment, d1, d2 at the last call

    def beta(self, data: mujoco.MjData) -> float:
        """The flap angle the aerodynamics see [rad]."""
        return float(data.qpos[2]) if self.features.flap_inertia else float(data.act[0])

    def loads(self, data: mujoco.MjData) -> tuple[float, float, float, float]:
        """(Q_h, Q_α, lift, moment) at the data's state and time (Python floats)."""
        p = self.p
        h, alpha, beta_hinge = data.qpos.tolist()
        h_dot, alpha_dot, _ = data.qvel.tolist()
        U, d1, d2 = self.conditions.at(data.time)
        if self.features.aero:
            beta = beta_hinge if self.features.flap_inertia else float(data.act[0])
            lift, moment = wing_model.aero_loads(p, h_dot, alpha, alpha_dot, beta, U)
        else:
            lift = moment = 0.0
        q_h = -lift - p.plunge_stiffness * h + d1
        q_a = moment - wing_model.pitch_stiffness(p, alpha) * alpha + d2
        if self.features.damping:
            q_h -= p.plunge_damping * h_dot
            q_a -= p.pitch_damping * alpha_dot
        self.last = (U, lift, moment, d1, d2)
        return q_h, q_a, lift, moment

    def __call__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        q_h, q_a, _, _ = self.loads(data)
        # flap: follow the servo output act (first-order lag), error poles at -w (double)
        ref = float(data.act[0])
        ref_dot = (float(data.ctrl[0]) - ref) / self.tau
        w = self.w
        beta_dd = (-ref_dot / self.tau + w * w * (ref - float(data.qpos[2]))
                   + 2.0 * w * (ref_dot - float(data.qvel[2])))
        mujoco.mj_fullM(model, data, self.mass)
        mujoco.mj_rne(model, data, 0, self.bias)
        (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = self.mass.tolist()
        c0, c1, c2 = self.bias.tolist()
        if self.features.exact_kinematics:
            r0 = q_h - c0 - m02 * beta_dd
            r1 = q_a - c1 - m12 * beta_dd
            det = m00 * m11 - m01 * m10
            h_dd = (m11 * r0 - m01 * r1) / det
            a_dd = (m00 * r1 - m10 * r0) / det
            servo = m20 * h_dd + m21 * a_dd + m22 * beta_dd + c2
            data.qfrc_passive += (q_h, q_a, servo)
        else:  # accelerations of the constant mass matrix; force that makes MuJoCo produce them
            (i00, i01), (i10, i11) = self.m0_inv
            col0, col1 = self.m0_flap
            r0 = q_h - col0 * beta_dd
            r1 = q_a - col1 * beta_dd
            h_dd = i00 * r0 + i01 * r1
            a_dd = i10 * r0 + i11 * r1
            data.qfrc_passive += (m00 * h_dd + m01 * a_dd + m02 * beta_dd + c0,
                                  m10 * h_dd + m11 * a_dd + m12 * beta_dd + c1,
                                  m20 * h_dd + m21 * a_dd + m22 * beta_dd + c2)


class _CommandClamp:
    """Clamps β_c to ±limit and counts the clamps."""

    def __init__(self, limit: float) -> None:
        self.limit = limit
        self.count = 0
        self.last_clamped = False

    def reset(self) -> None:
        self.count, self.last_clamped = 0, False

    def __call__(self, command: Command, *, time: float) -> float:
        values = np.asarray(command.values, dtype=float).reshape(-1)
        if values.shape != (1,):
            raise TestbedError(f"wing command must hold one value (β_c [rad]), got shape {values.shape}")
        beta_c = float(values[0])
        if not math.isfinite(beta_c):
            raise SimulationEnded(ExitStatus.NAN, f"non-finite flap command {beta_c!r}", time=time)
        self.last_clamped = abs(beta_c) > self.limit
        if self.last_clamped:
            self.count += 1
            if self.count == 1:
                log.warning("flap command %.2f deg outside ±%.1f deg at t=%.3f s: clamped (counted "
                            "in clamp_count)", math.degrees(beta_c), math.degrees(self.limit), time)
            beta_c = math.copysign(self.limit, beta_c)
        return beta_c


def _check_state(x: np.ndarray, *, time: float, max_plunge: float, max_pitch: float) -> None:
    if not all(map(math.isfinite, x.tolist())):
        raise SimulationEnded(ExitStatus.NAN, f"non-finite state {x}", time=time)
    if abs(x[0]) > max_plunge:
        raise SimulationEnded(ExitStatus.DIVERGED, f"|h| = {abs(x[0]):.3f} m > {max_plunge} m", time=time)
    if abs(x[1]) > max_pitch:
        raise SimulationEnded(ExitStatus.DIVERGED, f"|α| = {math.degrees(abs(x[1])):.1f} deg > "
                              f"{math.degrees(max_pitch):.0f} deg", time=time)


def _initial_state(state: np.ndarray | None) -> np.ndarray:
    """``state`` for a plant's reset as [h, α, ḣ, α̇, β] (5,); None: the thesis' initial state."""
    x = INITIAL_STATE if state is None else np.asarray(state, dtype=float).reshape(-1)
    if x.shape != (5,):
        raise TestbedError(f"wing state must be [h, α, ḣ, α̇, β], got shape {x.shape}")
    return x


class _FlapCommandMixin:
    """What both wing plants report about the flap command, from their ``_clamp``
    (:class:`_CommandClamp`) and ``info``."""

    _clamp: _CommandClamp

    @property
    def clamp_count(self) -> int:
        """Number of steps whose flap command was outside ±flap_limit (and clamped)."""
        return self._clamp.count

    @property
    def last_command_clamped(self) -> bool:
        return self._clamp.last_clamped

    def log_extras(self) -> dict[str, float]:
        """:attr:`info` as floats, for the loop's per-step log (flag and count as 0/1, n)."""
        return {key: float(value) for key, value in self.info.items()}


class MujocoWingPlant(_FlapCommandMixin):
    """The wing section in MuJoCo (Plant interface). Call :meth:`close` (or use ``with``)."""

    name = "mujoco"

    def __init__(self, *, params: WingParams | str = "default",
                 conditions: WingConditions | float | Callable[[float], float] = 12.0,
                 features: WingFeatures = WingFeatures(), dt: float = PHYSICS_DT,
                 integrator: str = "RK4", max_plunge: float = 0.5,
                 max_pitch: float = math.pi / 2) -> None:
        self.params = _as_params(params)
        self.features = features
        self.dt = dt
        self.max_plunge, self.max_pitch = max_plunge, max_pitch
        limit = 2.0 if integrator.upper() == "RK4" else 0.5  # explicit stability of the servo loop
        if features.flap_inertia and features.servo_bandwidth * dt > limit:
            raise TestbedError(
                f"servo_bandwidth {features.servo_bandwidth:g} rad/s is too stiff for {integrator} at "
                f"dt = {dt:g} s (bandwidth * dt must be <= {limit}); use WingFeatures("
                f"servo_bandwidth={limit / dt:g}) or a smaller step")
        self.model = build_wing_model(self.params, features, dt=dt, integrator=integrator)
        self.data = mujoco.MjData(self.model)
        self._forces = _WingForces(self.model, self.params, features, _as_conditions(conditions))
        self._clamp = _CommandClamp(self.params.flap_limit)
        self._sensor_adr = {self.model.sensor(i).name: int(self.model.sensor_adr[i])
                            for i in range(self.model.nsensor)}
        self._warnings = np.zeros_like(self.data.warning.number)
        mujoco_callbacks.register(self.data, self._forces)
        self._open = True
        self.reset()

    # --- lifecycle ----------------------------------------------------------------------
    def close(self) -> None:
        if self._open:
            mujoco_callbacks.unregister(self.data)
            self._open = False

    def __enter__(self) -> "MujocoWingPlant":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # best effort; close() is the contract
        try:
            self.close()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass

    # --- Plant interface ----------------------------------------------------------------
    @property
    def conditions(self) -> WingConditions:
        return self._forces.conditions

    @conditions.setter
    def conditions(self, value: WingConditions | float | Callable[[float], float]) -> None:
        self._forces.conditions = _as_conditions(value)

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def state(self) -> np.ndarray:
        """[h, α, ḣ, α̇, β] (m, rad, m/s, rad/s, rad), β the flap angle the aerodynamics see."""
        d = self.data
        return np.array([d.qpos[0], d.qpos[1], d.qvel[0], d.qvel[1], self._forces.beta(d)])

    @property
    def info(self) -> dict[str, float | int | bool]:
        """Loop-recordable extras of the last step."""
        U, lift, moment, d1, d2 = self._forces.last
        return {"command_clamped": self._clamp.last_clamped, "clamp_count": self._clamp.count,
                "U": U, "lift": lift, "moment": moment, "d_lift": d1, "d_moment": d2,
                "servo_output": float(self.data.act[0])}

    def reset(self, state: np.ndarray | None = None, *, seed: int | None = None) -> None:
        """Set [h, α, ḣ, α̇, β] (default: the thesis' initial state); servo at rest at β."""
        x = _initial_state(state)
        if abs(x[4]) > self.params.flap_limit:
            raise TestbedError(f"initial flap angle {math.degrees(x[4]):.2f} deg is outside "
                               f"±{math.degrees(self.params.flap_limit):.1f} deg")
        self.rng = np.random.default_rng(seed)  # the plant itself draws nothing
        mujoco.mj_resetData(self.model, self.data)
        d = self.data
        d.qpos[:] = [x[0], x[1], x[4]]
        d.qvel[:] = [x[2], x[3], 0.0]
        d.act[0] = d.ctrl[0] = x[4]
        self._clamp.reset()
        self._warnings[:] = d.warning.number
        mujoco.mj_forward(self.model, d)

    def step(self, command: Command) -> None:
        """One physics step dt with β_c held; raises SimulationEnded on divergence or NaN."""
        d = self.data
        d.ctrl[0] = self._clamp(command, time=self.time)
        mujoco.mj_step(self.model, d)
        if not self.features.flap_inertia:   # kinematic flap: the hinge shows the servo output
            d.qpos[2] = d.act[0]
            d.qvel[2] = (d.ctrl[0] - d.act[0]) / self.params.servo_time_constant
        counts = d.warning.number
        if np.any(counts > self._warnings):
            names = [mujoco.mjtWarning(i).name for i in np.flatnonzero(counts > self._warnings)]
            self._warnings[:] = counts
            raise SimulationEnded(ExitStatus.DIVERGED, f"MuJoCo warning {', '.join(names)}", time=self.time)
        _check_state(self.state, time=self.time, max_plunge=self.max_plunge, max_pitch=self.max_pitch)

    def read_sensors(self) -> dict[str, np.ndarray]:
        """Ideal readings now: MuJoCo sensors evaluated at the current state (mj_forward)."""
        mujoco.mj_forward(self.model, self.data)
        sd, adr = self.data.sensordata, self._sensor_adr
        acc_z = sd[adr["carriage_accelerometer"] + 2]  # site frame = world frame (no rotation)
        return {"plunge": sd[adr["plunge"]:adr["plunge"] + 1].copy(),
                "pitch": sd[adr["pitch"]:adr["pitch"] + 1].copy(),
                "plunge_rate": sd[adr["plunge_rate"]:adr["plunge_rate"] + 1].copy(),
                "pitch_rate": sd[adr["pitch_rate"]:adr["pitch_rate"] + 1].copy(),
                "plunge_acc": np.array([-acc_z]),
                "flap": np.array([self._forces.beta(self.data)])}

    # --- analysis helpers -----------------------------------------------------------------
    def loads(self) -> dict[str, float]:
        """Generalised forces [N, N m] and aerodynamic loads at the current state and time."""
        q_h, q_a, lift, moment = self._forces.loads(self.data)
        return {"Q_h": q_h, "Q_alpha": q_a, "lift": lift, "moment": moment}

    def mass_matrix(self) -> np.ndarray:
        """MuJoCo's joint-space mass matrix at the current pose, (3, 3) over (h, α, β)."""
        mujoco.mj_forward(self.model, self.data)
        full = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, full)
        return full

    def mechanical_energy(self) -> float:
        """½ q̇ᵀ M(q) q̇ + ½ k_h h² + ∫ k_α(α) α dα [J]."""
        v = self.data.qvel
        h, alpha = self.data.qpos[0], self.data.qpos[1]
        return float(0.5 * v @ self.mass_matrix() @ v + 0.5 * self.params.plunge_stiffness * h * h
                     + self.params.pitch_spring_potential(alpha))

    def linearize(self, *, eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
        """Continuous-time Jacobians of MuJoCo's dynamics at the current state, central FD.

        ``A`` (7, 7) = ∂ẋ/∂x and ``B`` (7, 1) = ∂ẋ/∂β_c over the MuJoCo state
        x = [h, α, β_hinge, ḣ, α̇, β̇_hinge, β_servo], ẋ = [q̇, qacc, act_dot] from mj_forward
        (the passive callback included). ``mjd_transitionFD`` refuses RK4 models in MuJoCo 4.0.1,
        so this is done here. The state is restored afterwards.
        """
        m, d = self.model, self.data
        nv, na = m.nv, m.na
        x0 = np.concatenate([d.qpos, d.qvel, d.act])
        u0 = d.ctrl.copy()

        def xdot(x: np.ndarray, u: np.ndarray) -> np.ndarray:
            d.qpos[:], d.qvel[:], d.act[:], d.ctrl[:] = x[:nv], x[nv:2 * nv], x[2 * nv:], u
            mujoco.mj_forward(m, d)
            return np.concatenate([d.qvel, d.qacc, d.act_dot])

        n = 2 * nv + na
        A, B = np.zeros((n, n)), np.zeros((n, m.nu))
        for i in range(n):
            dx = np.zeros(n)
            dx[i] = eps
            A[:, i] = (xdot(x0 + dx, u0) - xdot(x0 - dx, u0)) / (2 * eps)
        for i in range(m.nu):
            du = np.zeros(m.nu)
            du[i] = eps
            B[:, i] = (xdot(x0, u0 + du) - xdot(x0, u0 - du)) / (2 * eps)
        xdot(x0, u0)  # restore
        return A, B

    def eigenvalues(self, *, eps: float = 1e-6) -> np.ndarray:
        """Eigenvalues of :meth:`linearize`'s A at the current state [1/s], largest real part first."""
        ev = np.linalg.eigvals(self.linearize(eps=eps)[0])
        return ev[np.argsort(-ev.real)]


# --- analytic twin --------------------------------------------------------------------------
def _rk4_step(f: ca.Function, dt: float) -> ca.Function:
    """One classic RK4 step of f(x, β_c, d, U) as a casadi Function.

    Inputs: x (5,), β_c, and ``stages`` (3, 3): rows U, d1, d2; columns t, t + dt/2, t + dt.
    """
    x = ca.SX.sym("x", wing_model.STATE_DIM)
    u = ca.SX.sym("u")
    st = ca.SX.sym("stages", 3, 3)
    k1 = f(x, u, st[1:3, 0], st[0, 0])
    k2 = f(x + 0.5 * dt * k1, u, st[1:3, 1], st[0, 1])
    k3 = f(x + 0.5 * dt * k2, u, st[1:3, 1], st[0, 1])
    k4 = f(x + dt * k3, u, st[1:3, 2], st[0, 2])
    return ca.Function("wing_rk4", [x, u, st], [x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)])


class AnalyticWingPlant(_FlapCommandMixin):
    """(22)-(25) integrated with classic RK4 at dt (Plant interface); U(t), d(t) per stage."""

    name = "analytic"

    def __init__(self, *, params: WingParams | str = "default",
                 conditions: WingConditions | float | Callable[[float], float] = 12.0,
                 dt: float = PHYSICS_DT, exact_kinematics: bool = False,
                 max_plunge: float = 0.5, max_pitch: float = math.pi / 2) -> None:
        self.params = _as_params(params)
        self.conditions = _as_conditions(conditions)
        self.dt = dt
        self.max_plunge, self.max_pitch = max_plunge, max_pitch
        self._f = wing_model.dynamics(self.params, exact_kinematics=exact_kinematics)
        self._rk4 = _rk4_step(self._f, dt)
        self._clamp = _CommandClamp(self.params.flap_limit)
        self.reset()

    @property
    def time(self) -> float:
        return self._k * self.dt

    @property
    def state(self) -> np.ndarray:
        return self._x.copy()

    @property
    def info(self) -> dict[str, float | int | bool]:
        U, d1, d2 = self.conditions.at(self.time)
        lift, moment = wing_model.aero_loads(self.params, self._x[2], self._x[1], self._x[3], self._x[4], U)
        return {"command_clamped": self._clamp.last_clamped, "clamp_count": self._clamp.count,
                "U": U, "lift": float(lift), "moment": float(moment), "d_lift": d1, "d_moment": d2}

    def close(self) -> None:
        """Nothing to release (same interface as :class:`MujocoWingPlant`)."""

    def reset(self, state: np.ndarray | None = None, *, seed: int | None = None) -> None:
        x = _initial_state(state)
        self.rng = np.random.default_rng(seed)
        self._x = x.astype(float).copy()
        self._k = 0
        self._beta_c = float(x[4])
        self._clamp.reset()

    def derivative(self, x: np.ndarray, t: float, beta_c: float) -> np.ndarray:
        """ẋ at (x, t) with β_c held, shape (5,)."""
        U, d1, d2 = self.conditions.at(t)
        return np.asarray(self._f(x, beta_c, [d1, d2], U)).reshape(-1)

    def step(self, command: Command) -> None:
        t, dt = self.time, self.dt
        u = self._beta_c = self._clamp(command, time=t)
        stages = np.array([self.conditions.at(t), self.conditions.at(t + 0.5 * dt),
                           self.conditions.at(t + dt)]).T  # (3: U, d1, d2) x (3 stage times)
        self._x = np.asarray(self._rk4(self._x, u, stages)).reshape(-1)
        self._k += 1
        _check_state(self._x, time=self.time, max_plunge=self.max_plunge, max_pitch=self.max_pitch)

    def read_sensors(self) -> dict[str, np.ndarray]:
        x = self._x
        h_dd = self.derivative(x, self.time, self._beta_c)[2]
        return {"plunge": x[0:1].copy(), "pitch": x[1:2].copy(), "plunge_rate": x[2:3].copy(),
                "pitch_rate": x[3:4].copy(), "plunge_acc": np.array([h_dd]), "flap": x[4:5].copy()}


def simulate_reference(*, params: WingParams | str = "default",
                       conditions: WingConditions | float | Callable[[float], float] = 12.0,
                       x0: np.ndarray = INITIAL_STATE, t_eval: np.ndarray,
                       beta_c: float | Callable[[float], float] = 0.0,
                       exact_kinematics: bool = False, rtol: float = 1e-11,
                       atol: float = 1e-13) -> np.ndarray:
    """(22)-(25) by DOP853 at tight tolerances: states at ``t_eval``, shape (len(t_eval), 5).

    ``beta_c`` constant or a callable of t (it should be smooth or piecewise constant on
    ``t_eval``'s grid); it is not clamped here.
    """
    p = _as_params(params)
    cond = _as_conditions(conditions)
    f = wing_model.dynamics(p, exact_kinematics=exact_kinematics)
    command = beta_c if callable(beta_c) else (lambda t: float(beta_c))

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        U, d1, d2 = cond.at(t)
        return np.asarray(f(x, command(t), [d1, d2], U)).reshape(-1)

    from scipy.integrate import solve_ivp  # here, not at import (~0.35 s)
    t_eval = np.asarray(t_eval, dtype=float)
    sol = solve_ivp(rhs, (0.0, float(t_eval[-1])), np.asarray(x0, float), method="DOP853",
                    t_eval=t_eval, rtol=rtol, atol=atol)
    if not sol.success:
        raise TestbedError(f"reference integration failed: {sol.message}")
    return sol.y.T
