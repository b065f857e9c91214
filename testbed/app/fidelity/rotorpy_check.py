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

The plants (:func:`run_plants`): MuJoCo (lumped rotors, the aero terms in its passive callback) and
the twin plant, RK4 at 2 ms, against RotorPy in a constant wind, within twice RK4's own error.
The body wrench (:func:`wrenches`): our one law against RotorPy's ``compute_body_wrench`` at random
states, per term.

Integrators: RotorPy's own ``Multirotor.step`` (``scipy.integrate.solve_ivp``, DOP853 at rtol =
atol = 1e-12), and the twin's ODE by the same method per step: the two solve the same ODE, so the
difference is the integrators' error on two codings of it (measured 1e-13 m over 2 s; the bounds
in :data:`BOUNDS` are the tolerances' worst case, 1e-12 |x| per step).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from testbed.core import TestbedError
from testbed.core.quadrotor_model import POS, QUAT, RATE, ROTOR, VEL, QuadFeatures, full_dynamics, hover_state
from testbed.core.quadrotor_params import ROTOR_SPIN_SIGNS, QuadrotorParams
from testbed.core.rotations import quat_to_matrix
from testbed.core.rotor_aero import RotorAeroConfig
from testbed.core.wind import OneMinusCosGust, Sinusoid, WindSettings, wind_field

ROTORPY_VERSION = "3.0.0"
INSTALL_HINT = f'pip install --no-deps "rotorpy=={ROTORPY_VERSION}" (docs/DEPENDENCIES.md#rotorpy)'

# The largest RotorPy-vs-twin difference accepted, per state group (the units of fidelity.quadrotor's
# GROUPS). Both sides run DOP853 at rtol = atol = 1e-12 on the same ODE, so each step adds at most
# about 1e-12 |x| per state (|ζ| ~ 30 m, |ω| ~ 1300 rad/s) and K = 200 steps about 1e-8 m and 3e-7 rad/s;
# measured: 1e-13 m and 1e-10 rad/s (`testbed fidelity rotorpy`). Each term alone moves the vehicle by
# 0.6-19 m in 2 s (the report's "effect" column), so a wrong sign or coefficient lands far above them.
BOUNDS = {"position": 1e-8, "velocity": 1e-8, "attitude": 1e-9, "body rate": 1e-8, "rotor speed": 3e-7}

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
AERO_NAMES = ("c_Dx", "c_Dy", "c_Dz", "k_d", "k_z", "k_h", "k_flap")  # RotorPy's aero coefficients


def rotorpy_params(params: QuadrotorParams, aero: dict[str, float] | None = None) -> dict:
    """RotorPy's ``quad_params`` for our vehicle; ``aero``: RotorPy's aero coefficients by its names
    (``c_Dx, c_Dy, c_Dz, k_d, k_z, k_h, k_flap``; missing ones are 0; :func:`aero_coefficients`)."""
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


# Our switches (RotorAeroConfig) -> the RotorPy coefficients of that term (RotorPy has no ground effect).
TERMS = {
    "h_force": ("k_d", "k_z"),
    "flapping": ("k_flap",),
    "translational_lift": ("k_h",),
    "parasitic_drag": ("c_Dx", "c_Dy", "c_Dz"),
}


def aero_coefficients(params: QuadrotorParams, terms=tuple(TERMS)) -> dict[str, float]:
    """RotorPy's coefficients of our ``params.rotor_aero`` (its matched k_d, k_z, k_h resolved) for the
    switches ``terms``; the others 0, which switches that term off in RotorPy (its ``aero`` flag is
    all or nothing)."""
    unknown = set(terms) - set(TERMS)
    if unknown:
        raise TestbedError(f"unknown rotor-aero terms {sorted(unknown)} for the RotorPy check; use {tuple(TERMS)}")
    k_d, k_z, k_h = params.rotor_aero.resolve(params)
    c_dx, c_dy, c_dz = params.rotor_aero.parasitic
    # RotorPy's M_flap = -k_flap ω (v × e_z) pitches the nose down into the relative wind; ours is the
    # flap-back moment, the opposite sign: the same law with RotorPy's coefficient negated
    every = {"k_d": k_d, "k_z": k_z, "k_h": k_h, "k_flap": -params.rotor_aero.k_flap}
    every.update(c_Dx=c_dx, c_Dy=c_dy, c_Dz=c_dz)
    return {name: (every[name] if any(name in TERMS[t] for t in terms) else 0.0) for name in AERO_NAMES}


def aero_config(terms=tuple(TERMS)) -> RotorAeroConfig:
    """Our switch set with ``terms`` on (ground effect off: RotorPy has none)."""
    return RotorAeroConfig(**{t: True for t in terms})


def twin_features(terms=tuple(TERMS)) -> QuadFeatures:
    """The twin's features for the check: the rotor-aero ``terms``, no rotor gyroscopics and none of Sun
    et al.'s lumped drag (RotorPy has neither)."""
    return QuadFeatures(rotor_gyro=False, drag=False, rotor_aero=aero_config(terms))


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
        raise TestbedError("the RotorPy check's wind is a mean, a sinusoid and a 1 - cos gust (no step, no turbulence)")
    _rotorpy()  # installed, or the one-line error with the install line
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
        dw += 0.015 * roll * ((0.3 <= t < 0.45) - (0.45 <= t < 0.6))
        dw += 0.015 * pitch * ((0.8 <= t < 0.95) - (0.95 <= t < 1.1))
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


# --- the wrench at one state -----------------------------------------------------------------
def random_states(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """``n`` states for the wrench comparison: unit quaternions [w, x, y, z] (n, 4), velocity and wind
    [m/s] (n, 3) (airspeeds up to ~15 m/s), body rates [rad/s] (n, 3) up to ~5, rotor speeds (n, 4)
    around hover [rad/s], heights [m] (n, 3)."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    return {
        "q": q / np.linalg.norm(q, axis=1, keepdims=True),
        "v": rng.uniform(-6.0, 6.0, (n, 3)),
        "wind": rng.uniform(-4.0, 4.0, (n, 3)),
        "rate": rng.uniform(-5.0, 5.0, (n, 3)),
        "rotor": rng.uniform(600.0, 1800.0, (n, 4)),
        "position": np.column_stack([np.zeros((n, 2)), rng.uniform(1.0, 10.0, n)]),
    }


def wrenches(params: QuadrotorParams, terms, states: dict[str, np.ndarray], *, quad_params: dict | None = None):
    """Body force [N] and torque [N m] at each of ``states``, ours (``rotor_aero_wrench``, Sun et al.'s
    drag off) and RotorPy's (``compute_body_wrench`` on the body airspeed from scipy's rotation of its
    quaternion): ((n, 3), (n, 3)) twice."""
    from scipy.spatial.transform import Rotation

    from testbed.core.rotor_aero import rotor_aero_wrench

    ours = rotor_aero_wrench(params, aero_config(terms), drag=False)
    vehicle = _rotorpy()(
        quad_params if quad_params is not None else rotorpy_params(params, aero_coefficients(params, terms)), aero=True
    )
    f_ours, m_ours, f_rp, m_rp = [], [], [], []
    for q, v, w, rate, rotor, pos in zip(*(states[k] for k in ("q", "v", "wind", "rate", "rotor", "position"))):
        f, m = ours(q, v, w, rate, rotor, pos)
        f_ours.append(np.asarray(f).ravel())
        m_ours.append(np.asarray(m).ravel())
        R = Rotation.from_quat(to_rotorpy_state(np.concatenate([pos, v, q, rate, rotor]))["q"]).as_matrix()
        f, m = vehicle.compute_body_wrench(rate, rotor, R.T @ (v - w))
        f_rp.append(f)
        m_rp.append(m)
    return (np.array(f_ours), np.array(m_ours)), (np.array(f_rp), np.array(m_rp))


def wrench_errors(params: QuadrotorParams, terms, n: int = 200, seed: int = 0) -> tuple[float, float]:
    """The largest |force| [N] and |torque| [N m] difference, ours vs RotorPy's, at ``n`` random states."""
    (f, m), (f_rp, m_rp) = wrenches(params, terms, random_states(n, seed))
    return float(np.abs(f - f_rp).max()), float(np.abs(m - m_rp).max())


# --- the cases and the report ------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One comparison: our rotor-aero switches ``terms`` on, RotorPy with those terms' coefficients."""

    name: str
    terms: tuple[str, ...]


CASES = (
    Case("rigid body (no aero)", ()),
    Case("H-force alone", ("h_force",)),
    Case("flapping alone", ("flapping",)),
    Case("translational lift alone", ("translational_lift",)),
    Case("parasitic drag alone", ("parasitic_drag",)),
    Case("all shared terms", tuple(TERMS)),
)


@dataclass
class CaseResult:
    case: Case
    time: np.ndarray  # (K + 1,) [s]
    errors: dict[str, np.ndarray]  # group -> (K + 1,): RotorPy vs the twin
    effect: dict[str, np.ndarray]  # group -> (K + 1,): the twin with the terms vs the twin without aero
    airspeed: np.ndarray  # (K + 1,) |v_B| [m/s] on the twin
    seconds: tuple[float, float]  # wall time [s]: RotorPy, twin

    def worst(self) -> dict[str, float]:
        return {g: float(e.max()) for g, e in self.errors.items()}

    def passes(self) -> bool:
        return all(self.worst()[g] <= b for g, b in BOUNDS.items())


def check_inputs(params: QuadrotorParams, duration: float, dt: float, wind: WindSettings = CHECK_WIND):
    """(times (K + 1,), x0 (17,), commands (K, 4), winds (K, 3)) of the check; the wind of step k is
    ours (``testbed.core.wind``) sampled at its end, t_{k+1} (where RotorPy's ``simulate`` samples it)."""
    if not (duration > 0 and dt > 0 and duration >= dt):
        raise TestbedError(f"the RotorPy check needs duration >= dt > 0 [s], got {duration!r} and {dt!r}")
    k = int(round(duration / dt))
    times = np.arange(k + 1) * dt
    x0 = hover_state(params, QuadFeatures(), position=(0.0, 0.0, 30.0))
    x0[VEL] = START_VELOCITY
    ours = wind_field(wind, duration)
    winds = np.array([ours(float(t)) for t in times[1:]])
    return times, x0, command_schedule(params, times[:-1]), winds


def rotorpy_winds(wind: WindSettings, times: np.ndarray) -> np.ndarray:
    """RotorPy's own profiles for ``wind`` sampled at ``times[1:]`` (each step's end), shape (K, 3)."""
    profiles = rotorpy_wind_profiles(wind)
    return np.array([sum(p.update(float(t), None) for p in profiles) for t in times[1:]])


def body_airspeed(xs: np.ndarray, winds: np.ndarray) -> np.ndarray:
    """|Rᵀ (v - w)| [m/s] along states (K + 1, 17) with the step winds (K, 3) (the first step's at t = 0)."""
    w = np.vstack([winds[:1], winds])
    return np.array([np.linalg.norm(quat_to_matrix(x[QUAT]).T @ (x[VEL] - wk)) for x, wk in zip(xs, w)])


def run_case(
    case: Case,
    params: QuadrotorParams = QuadrotorParams(),
    *,
    duration: float = 2.0,
    dt: float = 0.01,
    baseline: np.ndarray | None = None,
) -> CaseResult:
    """Fly ``case`` on RotorPy (its wind profiles) and on the twin (ours); ``baseline``: the twin's
    states without aero (computed when None)."""
    from testbed.app.fidelity.quadrotor import group_errors

    times, x0, commands, winds = check_inputs(params, duration, dt)
    t0 = time.perf_counter()
    xs_rp = fly_rotorpy(
        params, aero_coefficients(params, case.terms), x0, commands, rotorpy_winds(CHECK_WIND, times), dt=dt
    )
    t1 = time.perf_counter()
    xs_tw = fly_twin(params, twin_features(case.terms), x0, commands, winds, dt=dt)
    t2 = time.perf_counter()
    if baseline is None:
        baseline = xs_tw if not case.terms else fly_twin(params, twin_features(()), x0, commands, winds, dt=dt)
    return CaseResult(
        case,
        times,
        group_errors(xs_rp, xs_tw),
        group_errors(xs_tw, baseline),
        body_airspeed(xs_tw, winds),
        (t1 - t0, t2 - t1),
    )


# --- the plants: MuJoCo and the twin plant (RK4 at 500 Hz) against RotorPy ------------------
# A constant wind: RotorPy holds the wind over each step and the plants sample it at every RK4 stage,
# so a varying wind would differ by that hold, not by the model.
PLANT_WIND = WindSettings(mean=CHECK_WIND.mean)


@dataclass
class PlantResult:
    """The plants against RotorPy, all shared aero terms on, the constant :data:`PLANT_WIND`."""

    errors: dict[str, dict[str, np.ndarray]]  # plant name -> group -> (K + 1,): plant vs RotorPy
    rk4: dict[str, np.ndarray]  # group -> (K + 1,): the twin plant's RK4 vs the exact (DOP853) twin

    def worst(self, plant: str) -> dict[str, float]:
        return {g: float(e.max()) for g, e in self.errors[plant].items()}

    def passes(self, plant: str) -> bool:
        """Within twice RK4's own error (measured on the twin) plus :data:`BOUNDS`."""
        return all(self.worst(plant)[g] <= 2.0 * float(self.rk4[g].max()) + b for g, b in BOUNDS.items())


def fly_plant(plant, x0: np.ndarray, commands: np.ndarray, substeps: int) -> np.ndarray:
    """A Plant (``reset``, ``step(Command)``, ``state``) over ``commands`` (K, 4), each held for
    ``substeps`` physics steps; the states at the command boundaries, (K + 1, 17)."""
    from testbed.core import Command

    plant.reset(np.asarray(x0, dtype=float))
    xs = [plant.state[:17]]
    for command in commands:
        c = Command(np.array(command, dtype=float))
        for _ in range(substeps):
            plant.step(c)
        xs.append(plant.state[:17])
    return np.array(xs)


def run_plants(params: QuadrotorParams = QuadrotorParams(), *, duration: float = 2.0, dt: float = 0.01) -> PlantResult:
    """MuJoCo (lumped rotors, Sun et al.'s drag off, the aero terms on) and the twin plant, both RK4 at
    their 2 ms, against RotorPy at ``dt`` (a multiple of 2 ms), in :data:`PLANT_WIND`."""
    from testbed.app.fidelity.quadrotor import group_errors
    from testbed.harness.plants.quadrotor_analytic import AnalyticQuadrotor
    from testbed.harness.plants.quadrotor_mjcf import QuadrotorModelConfig
    from testbed.harness.plants.quadrotor_mujoco import MujocoQuadrotor

    times, x0, commands, _ = check_inputs(params, duration, dt, PLANT_WIND)
    winds = np.tile(np.asarray(PLANT_WIND.mean, dtype=float), (len(commands), 1))
    field = wind_field(PLANT_WIND, duration)
    config = QuadrotorModelConfig(rotor_bodies=False, drag=False, rotor_aero=aero_config(), crash_height=None)
    mujoco = MujocoQuadrotor(params, config, wind=field)
    try:
        substeps = int(round(dt / mujoco.dt))
        if not abs(substeps * mujoco.dt - dt) < 1e-12:
            raise TestbedError(f"the plants' check needs dt a multiple of the physics step {mujoco.dt} s, got {dt!r}")
        xs_mj = fly_plant(mujoco, x0, commands, substeps)
    finally:
        mujoco.close()
    twin = AnalyticQuadrotor(params, twin_features(), dt=dt / substeps, wind=field, crash_height=None)
    xs_an = fly_plant(twin, x0, commands, substeps)
    xs_rp = fly_rotorpy(params, aero_coefficients(params), x0, commands, winds, dt=dt)
    xs_ex = fly_twin(params, twin_features(), x0, commands, winds, dt=dt)
    errors = {"MuJoCo": group_errors(xs_mj, xs_rp), "twin plant": group_errors(xs_an, xs_rp)}
    return PlantResult(errors, group_errors(xs_an, xs_ex))


def run_rotorpy_check(
    out_dir: Path,
    *,
    params: QuadrotorParams = QuadrotorParams(),
    duration: float = 2.0,
    dt: float = 0.01,
    progress: bool = False,
) -> Path:
    """Every case of :data:`CASES`; writes ``report.md`` under ``out_dir`` and returns it."""
    from testbed.core.progress import with_progress

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    times, x0, commands, winds = check_inputs(params, duration, dt)
    baseline = fly_twin(params, twin_features(()), x0, commands, winds, dt=dt)
    results = [
        run_case(c, params, duration=duration, dt=dt, baseline=baseline)
        for c in with_progress(CASES, "rotorpy", unit="case", enabled=progress)
    ]
    plants = run_plants(params, duration=duration, dt=dt)
    wrench = {c.name: wrench_errors(params, c.terms) for c in CASES}
    report = out_dir / "report.md"
    report.write_text(markdown(results, plants, wrench, params, duration, dt))
    return report


def markdown(
    results: list[CaseResult],
    plants: PlantResult,
    wrench: dict[str, tuple[float, float]],
    params: QuadrotorParams,
    duration: float,
    dt: float,
) -> str:
    """The report: per case the body wrench at random states and the largest RotorPy-vs-twin error
    along the flight with what the terms change; the plants against RotorPy."""
    from testbed.app.fidelity.quadrotor import GROUPS
    from testbed.harness.provenance import provenance

    meta = provenance()
    groups = list(BOUNDS)
    header = " | ".join(f"{g} [{GROUPS[g][1]}]" for g in groups)
    coeffs = aero_coefficients(params)
    lines = [
        "# Rotor aerodynamics: our twin vs RotorPy",
        "",
        f"RotorPy {_rotorpy_version()} (`rotorpy.vehicles.multirotor.Multirotor`) configured with our vehicle "
        "and rotor-aero coefficients (the mapping: `testbed/app/fidelity/rotorpy_check.py`). Commit "
        f"`{meta['git_commit']}`, casadi {meta['versions']['casadi']}, mujoco {meta['versions']['mujoco']}.",
        "",
        "Coefficients (ours, by RotorPy's names): "
        + ", ".join(f"{k} = {v:.3g}" for k, v in coeffs.items())
        + f"; k_eta = c_t = {params.thrust_coeff:.3g}, k_m = c_q = {params.torque_coeff:.3g}, "
        f"tau_m = {params.motor_time_constant:g} s, rotor_directions = s_i = {list(ROTOR_SPIN_SIGNS)}.",
        "",
        "## The body wrench at 200 random states",
        "",
        "Our one law (`rotor_aero_wrench`, Sun et al.'s drag off) against RotorPy's `compute_body_wrench` "
        "(airspeeds to ~15 m/s, body rates to 5 rad/s, rotor speeds 600-1800 rad/s): the largest component "
        "difference.",
        "",
        "| case | force [N] | torque [N m] |",
        "|---|---|---|",
        *(f"| {name} | {f:.1e} | {m:.1e} |" for name, (f, m) in wrench.items()),
        "",
        "## Open-loop flights",
        "",
        f"RotorPy's `Multirotor.step` (DOP853, rtol = atol = 1e-12) against the twin's ODE (`full_dynamics`, "
        f"DOP853 at the same tolerances), {duration:g} s at dt = {dt:g} s, the same rotor-speed commands "
        "(a collective step, roll and pitch doublets, a yaw step) and the same wind (mean, sinusoid, 1 - cos "
        "gust; RotorPy's own profiles, ours from `testbed.core.wind`), held over each step as RotorPy's "
        f"simulator does; start {START_VELOCITY[0]:g} m/s forward into a {abs(CHECK_WIND.mean[0]):g} m/s "
        "headwind. Each cell: the largest difference over the run (norm of the group; attitude as a rotation "
        "angle). 'effect': the twin with the case's terms against the twin without aero (what the terms "
        "change: the agreement is not vacuous). Open loop: no controller holds the attitude, so the flights "
        "cover large attitudes too.",
        "",
        f"| case | {header} | airspeed [m/s] | effect: position [m] | pass |",
        "|---|" + "---|" * (len(groups) + 3),
    ]
    for r in results:
        w = r.worst()
        effect = f"{r.effect['position'].max():.2e}" if r.case.terms else "-"
        cells = " | ".join(f"{w[g]:.1e}" for g in groups)
        speed = f"{r.airspeed.min():.1f}-{r.airspeed.max():.1f}"
        lines.append(f"| {r.case.name} | {cells} | {speed} | {effect} | {'yes' if r.passes() else '**no**'} |")
    lines += [
        f"| bound | {' | '.join(f'{BOUNDS[g]:.0e}' for g in groups)} | | | |",
        "",
        "The bound: both sides solve the same ODE by DOP853 at rtol = atol = 1e-12, so they differ by the "
        "two integrations' error on two codings of it, at most about 1e-12 |x| per step and state "
        f"(|position| ~ 30 m, |rotor speed| ~ 1300 rad/s, {int(round(duration / dt))} steps). A wrong sign or "
        "coefficient mapping would show as the 'effect' of its term. RotorPy has no ground effect, no "
        "linear body drag and no rotor gyroscopics: those are off on the twin here (they are checked in "
        "`testbed fidelity quadrotor` and `tests/test_aero_*.py`).",
        "",
        "## The plants against RotorPy",
        "",
        "MuJoCo (lumped rotors, all shared aero terms through the passive callback) and the twin plant, "
        f"both RK4 at 2 ms, against RotorPy at dt = {dt:g} s, the same commands, {duration:g} s, in the "
        f"constant wind {PLANT_WIND.mean} m/s (RotorPy holds the wind over each step, the plants sample it "
        "at every RK4 stage: a varying wind would differ by that hold). Bound: twice RK4's own error (the "
        "twin plant against the exact twin) plus the flights' bound.",
        "",
        f"| plant | {header} | pass |",
        "|---|" + "---|" * (len(groups) + 1),
    ]
    for name in plants.errors:
        w = plants.worst(name)
        cells = " | ".join(f"{w[g]:.1e}" for g in groups)
        lines.append(f"| {name} vs RotorPy | {cells} | {'yes' if plants.passes(name) else '**no**'} |")
    rk4 = " | ".join(f"{float(plants.rk4[g].max()):.1e}" for g in groups)
    lines += [f"| RK4's own error (twin plant vs exact twin) | {rk4} | |", ""]
    return "\n".join(lines) + "\n"


def _rotorpy_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("rotorpy")
    except PackageNotFoundError:
        return "(not installed)"
