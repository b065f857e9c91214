"""Our quadrotor against RotorPy: an independent implementation of the same rotor aerodynamics.

RotorPy (Folk et al., ``rotorpy`` 3.0.0, ``rotorpy.vehicles.multirotor.Multirotor``) models rotor
drag (the H-force), blade flapping, translational lift, quadratic parasitic drag and wind with the
forms of docs/MODEL.md#rotor-aerodynamics (it has no ground effect, no linear body drag and no
rotor gyroscopics). Configured with our vehicle and coefficients, flown open loop on the same
rotor-speed commands in the same deterministic wind, its trajectory and our analytic twin's
(``quadrotor_model.full_dynamics``, the ODE the twin plant integrates) must agree to integrator
accuracy, with all shared terms on and with each term alone (so a disagreement names its term).

State mapping (ours -> RotorPy's state dict; both inertial z up, g = 9.81 m/s², SI units):

=========================  ==========================  =========================================
ours (17,)                 RotorPy                     note
=========================  ==========================  =========================================
x[0:3]  ζ  [m]             ``x``                       inertial position
x[3:6]  v  [m/s]           ``v``                       inertial velocity
x[6:10] q = [w, x, y, z]   ``q`` = [x, y, z, w]        body -> inertial, scalar last in RotorPy
x[10:13] Ω [rad/s]         ``w``                       body rates, body frame
x[13:17] ω [rad/s]         ``rotor_speeds``            same rotor order
(wind input) w [m/s]       ``wind``                    inertial; a state held over each step
=========================  ==========================  =========================================

Parameter mapping (``QuadrotorParams`` -> RotorPy's ``quad_params``): ``mass``; ``inertia`` ->
``Ixx, Iyy, Izz`` (products zero); ``rotor_positions`` -> ``rotor_pos`` r1..r4; ``thrust_coeff`` c_t ->
``k_eta``; ``torque_coeff`` c_q -> ``k_m``; ``ROTOR_SPIN_SIGNS`` s_i -> ``rotor_directions`` (our
yaw reaction +s_i c_q ω_i² z_B, RotorPy's ``rotor_dir k_m ω²`` about z_B); ``motor_time_constant``
-> ``tau_m``; ``rotor_speed_min/max``; motor noise 0. Our twin runs with ``rotor_gyro=False`` and
Sun et al.'s lumped drag off (RotorPy has neither); RotorPy with ``enable_ground=False``.

Wind: both sides get the same deterministic wind (a constant, a sinusoid and a 1 - cos gust),
RotorPy's from its own profiles (``ConstantWind`` + ``SinusoidWind``, plus a 1 - cos profile here),
ours from ``testbed.core.wind``. RotorPy holds the wind constant over each step (a state with zero
derivative); its ``simulate`` samples it at the step's end, and so does this check, for both sides.

Integrators: RotorPy's own ``Multirotor.step`` (``scipy.integrate.solve_ivp``, DOP853 at rtol =
atol = 1e-12), and the twin's ODE by the same method per step: the two solve the same ODE, so the
difference is the integrators' error on two codings of it (~1e-10 over a few seconds; the bounds
in :data:`BOUNDS` leave a factor ~100).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from testbed.core import TestbedError
from testbed.core.quadrotor_model import POS, QUAT, RATE, ROTOR, VEL, QuadFeatures, full_dynamics, hover_state
from testbed.core.quadrotor_params import ROTOR_SPIN_SIGNS, QuadrotorParams
from testbed.core.wind import OneMinusCosGust, Sinusoid, WindSettings, wind_field

ROTORPY_VERSION = "3.0.0"
INSTALL_HINT = f'pip install --no-deps "rotorpy=={ROTORPY_VERSION}" (docs/DEPENDENCIES.md#rotorpy)'

# The largest agreement error accepted, per state group (units of GROUPS in fidelity.quadrotor).
BOUNDS = {"position": 1e-7, "velocity": 1e-7, "attitude": 1e-7, "body rate": 1e-6, "rotor speed": 1e-6}

# The check's deterministic air [m/s]: a 4 m/s head- and crosswind on a vehicle flying 3 m/s forward
# (airspeed ~7 m/s), a 0.8 Hz sinusoid and a 1 - cos gust peaking at 2.5 m/s.
CHECK_WIND = WindSettings(
    mean=(-4.0, 1.5, 0.0),
    sine=Sinusoid((1.5, 1.0, 0.5), frequency=0.8, phase=0.4),
    gust=OneMinusCosGust((2.0, -1.5, -1.0), start=0.5, duration=0.8),
)
START_VELOCITY = (3.0, 0.0, 0.0)  # m/s, inertial: forward flight at the start


def _rotorpy():
    try:
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError as exc:
        raise TestbedError(f"the RotorPy check needs rotorpy: {INSTALL_HINT}") from exc
    return Multirotor


# --- the mapping ------------------------------------------------------------------------------
def rotorpy_params(params: QuadrotorParams, aero: dict[str, float] | None = None) -> dict:
    """RotorPy's ``quad_params`` for our vehicle; ``aero``: RotorPy's aero coefficients by its names
    (``c_Dx, c_Dy, c_Dz, k_d, k_z, k_h, k_flap``; missing ones are 0)."""
    aero = dict(aero or {})
    unknown = set(aero) - set(AERO_NAMES)
    if unknown:
        raise TestbedError(f"unknown RotorPy aero coefficients {sorted(unknown)}; use {AERO_NAMES}")
    ixx, iyy, izz = params.inertia
    return {
        "mass": params.mass,
        "Ixx": ixx,
        "Iyy": iyy,
        "Izz": izz,
        "Ixy": 0.0,
        "Ixz": 0.0,
        "Iyz": 0.0,
        "num_rotors": 4,
        "rotor_pos": {f"r{i + 1}": np.array(r, dtype=float) for i, r in enumerate(params.rotor_positions)},
        "rotor_directions": np.array(ROTOR_SPIN_SIGNS, dtype=float),
        "k_eta": params.thrust_coeff,
        "k_m": params.torque_coeff,
        "tau_m": params.motor_time_constant,
        "rotor_speed_min": params.rotor_speed_min,
        "rotor_speed_max": params.rotor_speed_max,
        "motor_noise_std": 0.0,
        **{name: float(aero.get(name, 0.0)) for name in AERO_NAMES},
    }


AERO_NAMES = ("c_Dx", "c_Dy", "c_Dz", "k_d", "k_z", "k_h", "k_flap")


def to_rotorpy_state(x: np.ndarray, wind=(0.0, 0.0, 0.0)) -> dict[str, np.ndarray]:
    """Our state (17,) and the wind [m/s] -> RotorPy's state dict (quaternion scalar last)."""
    x = np.asarray(x, dtype=float)
    if x.shape != (17,):
        raise TestbedError(f"the RotorPy check takes the 17-state vehicle (no payload), got shape {x.shape}")
    q = x[QUAT]
    return {
        "x": x[POS].copy(),
        "v": x[VEL].copy(),
        "q": np.array([q[1], q[2], q[3], q[0]]),
        "w": x[RATE].copy(),
        "wind": np.array(wind, dtype=float),
        "rotor_speeds": x[ROTOR].copy(),
    }


def from_rotorpy_state(state: dict) -> np.ndarray:
    """RotorPy's state dict -> our state (17,) (quaternion scalar first)."""
    qx, qy, qz, qw = np.asarray(state["q"], dtype=float)
    return np.concatenate([state["x"], state["v"], [qw, qx, qy, qz], state["w"], state["rotor_speeds"]]).astype(float)


# --- the RotorPy side's wind: its own profiles ----------------------------------------------
class _OneMinusCos:
    """RotorPy-style wind profile (``update(t, position)``) of the 1 - cos gust (RotorPy has none)."""

    def __init__(self, gust: OneMinusCosGust) -> None:
        self.amplitude = np.asarray(gust.amplitude, dtype=float)
        self.start, self.duration = gust.start, gust.duration

    def update(self, t: float, position) -> np.ndarray:
        s = t - self.start
        if not 0.0 <= s <= self.duration:
            return np.zeros(3)
        return 0.5 * self.amplitude * (1.0 - np.cos(2.0 * np.pi * s / self.duration))


def rotorpy_wind_profiles(settings: WindSettings) -> list:
    """The deterministic parts of ``settings`` (mean, sinusoid, 1 - cos gust) as RotorPy wind profiles."""
    if settings.turbulence != "none" or any(settings.step.amplitude):
        raise TestbedError("the RotorPy check takes a mean, a sinusoid and a 1 - cos gust only (no step, no turbulence)")
    from rotorpy.wind.default_winds import ConstantWind, SinusoidWind

    sine = settings.sine
    # RotorPy's sinusoid is A sin(2π f (t + p)) with the phase p in seconds: ours is sin(2π f t + φ).
    phase_s = sine.phase / (2.0 * np.pi * sine.frequency)
    return [
        ConstantWind(*settings.mean),
        SinusoidWind(np.asarray(sine.amplitude), np.full(3, sine.frequency), np.full(3, phase_s)),
        _OneMinusCos(settings.gust),
    ]


# --- the two integrations ---------------------------------------------------------------------
def command_schedule(params: QuadrotorParams, times: np.ndarray) -> np.ndarray:
    """Open-loop rotor-speed commands [rad/s] at ``times`` [s], shape (K, 4): hover, a collective
    step, roll and pitch doublets and a yaw step (body rates of a few rad/s), all within limits."""
    w0 = params.hover_rotor_speed
    roll, pitch, yaw = np.array([1, -1, -1, 1]), np.array([-1, -1, 1, 1]), np.array(ROTOR_SPIN_SIGNS)
    out = []
    for t in map(float, np.asarray(times, dtype=float)):
        dw = 0.04 * (t >= 0.2)
        dw += 0.03 * roll * ((0.3 <= t < 0.45) - (0.45 <= t < 0.6))
        dw += 0.03 * pitch * ((0.8 <= t < 0.95) - (0.95 <= t < 1.1))
        dw += 0.05 * yaw * (t >= 1.3)
        out.append(w0 * (1.0 + dw))
    return np.clip(np.array(out), params.rotor_speed_min, params.rotor_speed_max)


def fly_rotorpy(
    params: QuadrotorParams,
    aero: dict[str, float] | None,
    x0: np.ndarray,
    commands: np.ndarray,
    winds: np.ndarray,
    *,
    dt: float,
    tol: float = 1e-12,
    quad_params: dict | None = None,
) -> np.ndarray:
    """RotorPy's ``Multirotor.step`` over ``commands`` (K, 4) with ``winds[k]`` (K, 3) held over step k;
    returns our states (K + 1, 17). ``quad_params`` overrides the mapped parameters (for tests)."""
    Multirotor = _rotorpy()
    vehicle = Multirotor(
        quad_params if quad_params is not None else rotorpy_params(params, aero),
        control_abstraction="cmd_motor_speeds",
        aero=True,
        enable_ground=False,
        integrator_kwargs={"method": "DOP853", "rtol": tol, "atol": tol},
    )
    state = to_rotorpy_state(x0)
    xs = [np.asarray(x0, dtype=float)]
    for command, wind in zip(commands, winds):
        state["wind"] = np.array(wind, dtype=float)
        state = vehicle.step(state, {"cmd_motor_speeds": np.array(command, dtype=float)}, dt)
        xs.append(from_rotorpy_state(state))
    return np.array(xs)


def fly_twin(
    params: QuadrotorParams,
    features: QuadFeatures,
    x0: np.ndarray,
    commands: np.ndarray,
    winds: np.ndarray,
    *,
    dt: float,
    tol: float = 1e-12,
) -> np.ndarray:
    """Our twin's ODE (``full_dynamics`` with the wind input), DOP853 per step with ``commands[k]``
    and ``winds[k]`` held over step k and the quaternion renormalised after it, as RotorPy does;
    returns the states (K + 1, 17)."""
    from scipy.integrate import solve_ivp  # here, not at import (~0.35 s)

    f = full_dynamics(params, features, wind=True)
    zero = np.zeros(3)
    xs = [np.asarray(x0, dtype=float)]
    for command, wind in zip(commands, winds):

        def rhs(t, x, command=command, wind=wind):
            return np.asarray(f(x, command, zero, zero, wind)[0]).ravel()

        x = solve_ivp(rhs, (0.0, dt), xs[-1], method="DOP853", rtol=tol, atol=tol).y[:, -1].copy()
        x[QUAT] /= np.linalg.norm(x[QUAT])
        xs.append(x)
    return np.array(xs)


# --- one case ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One comparison: which aero terms are on (RotorPy's names of their coefficients)."""

    name: str
    terms: tuple[str, ...]  # subset of TERMS
    question: str = ""


@dataclass
class CaseResult:
    case: Case
    time: np.ndarray  # (K + 1,) s
    errors: dict[str, np.ndarray]  # group -> (K + 1,) RotorPy vs twin
    effect: dict[str, np.ndarray]  # group -> (K + 1,) twin with the terms vs without any aero
    airspeed: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (K + 1,) |v_B| [m/s]

    def worst(self) -> dict[str, float]:
        return {g: float(e.max()) for g, e in self.errors.items()}

    def passes(self) -> bool:
        return all(self.worst()[g] <= b for g, b in BOUNDS.items())


def check_inputs(params: QuadrotorParams, duration: float, dt: float, wind: WindSettings = CHECK_WIND):
    """(times (K + 1,), x0 (17,), commands (K, 4), winds (K, 3)) of the check; the wind of step k is
    sampled at its end, t_{k+1} (where RotorPy's ``simulate`` samples it)."""
    if not (duration > 0 and dt > 0 and duration >= dt):
        raise TestbedError(f"the RotorPy check needs duration >= dt > 0 [s], got {duration!r}, {dt!r}")
    k = int(round(duration / dt))
    times = np.arange(k + 1) * dt
    x0 = hover_state(params, QuadFeatures(), position=(0.0, 0.0, 30.0))
    x0[VEL] = START_VELOCITY
    field_ = wind_field(wind, duration)
    winds = np.array([field_(float(t)) for t in times[1:]])
    return times, x0, command_schedule(params, times[:-1]), winds


def rotorpy_winds(wind: WindSettings, times: np.ndarray) -> np.ndarray:
    """RotorPy's profiles for ``wind`` sampled at ``times[1:]`` (each step's end), shape (K, 3)."""
    profiles = rotorpy_wind_profiles(wind)
    return np.array([sum(p.update(float(t), None) for p in profiles) for t in times[1:]])


def _airspeed(xs: np.ndarray, winds: np.ndarray) -> np.ndarray:
    from testbed.core.rotations import quat_to_matrix

    w = np.vstack([winds[:1], winds])
    return np.array([np.linalg.norm(quat_to_matrix(x[QUAT]).T @ (x[VEL] - wk)) for x, wk in zip(xs, w)])


def group_errors(xa: np.ndarray, xb: np.ndarray) -> dict[str, np.ndarray]:
    """Per-group error norms over time (fidelity.quadrotor's groups, the 17-state vehicle)."""
    from testbed.app.fidelity.quadrotor import group_errors as groups

    return groups(xa[:, :17], xb[:, :17])
