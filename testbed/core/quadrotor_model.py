"""The thesis' quadrotor equations (34)-(39) with G1, G2, G3 (4.7)-(4.9), drag and the slung
load, written once in casadi.

The same expressions give

* :func:`nominal_dynamics`: the NMPC's model, 13 states ``[ζ, v, q, Ω]``, input the four rotor
  thrusts ``u`` [N]; G1 only, no drag, no load (thesis §VI-B);
* :func:`full_dynamics`: the numerical plant, state ``[ζ, v, q, Ω, ω]`` (17) or with the payload
  ``[ζ, v, q, Ω, ω, ζ_L, v_L]`` (23), input the commanded rotor speeds ``ω_c`` [rad/s] and the
  external force (inertial) and torque (body frame); with ``wind=True`` also the wind velocity
  ``w`` [m/s] (inertial), the drag then acting on the airspeed ``v - w`` (docs/MODEL.md#wind); with
  any :class:`~testbed.core.rotor_aero.RotorAeroConfig` term on, thrust, G1 torques and drag come from
  the one rotor-aerodynamics law :func:`testbed.core.rotor_aero.rotor_aero_wrench`
  (docs/MODEL.md#rotor-aerodynamics).

Conventions: inertial z up, q = [w, x, y, z] body -> inertial, Ω in the body frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from testbed.core.quadrotor_params import GRAVITY, ROTOR_SPIN_SIGNS, QuadrotorParams
from testbed.core.rotations import ca_quat_multiply, ca_quat_to_matrix
from testbed.core.rotor_aero import RotorAeroConfig, rotor_aero_wrench, sun_drag_body

# Index slices into the state vectors, named so nobody writes magic numbers.
POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
RATE = slice(10, 13)
ROTOR = slice(13, 17)
LOAD_POS = slice(17, 20)
LOAD_VEL = slice(20, 23)
NOMINAL_DIM = 13
VEHICLE_DIM = 17
WITH_LOAD_DIM = 23


@dataclass(frozen=True)
class QuadFeatures:
    """Which physical effects the analytic plant includes."""

    rotor_gyro: bool = True  # G2 ω̇ and G3(Ω) ω torques
    drag: bool = True  # Sun et al. body-frame drag
    slung_load: bool = False  # point payload on a unilateral spring-damper cable
    rotor_aero: RotorAeroConfig = RotorAeroConfig()  # rotor aerodynamics (docs/MODEL.md#rotor-aerodynamics), all off

    @property
    def state_dim(self) -> int:
        return WITH_LOAD_DIM if self.slung_load else VEHICLE_DIM


def _rigid_body_rates(params: QuadrotorParams, x, thrust, torque, force_ext, torque_ext):
    """ζ̇, v̇, q̇, Ω̇ of (34)-(37) for collective thrust T and body torque τ."""
    R = ca_quat_to_matrix(x[QUAT])
    inertia = ca.DM(params.inertia_matrix)
    omega = x[RATE]
    v_dot = (R @ ca.vertcat(0, 0, thrust) + force_ext) / params.mass + ca.DM([0, 0, -GRAVITY])
    q_dot = 0.5 * ca_quat_multiply(x[QUAT], ca.vertcat(0, omega))
    rate_dot = ca.solve(inertia, -ca.cross(omega, inertia @ omega) + torque + torque_ext)
    return ca.vertcat(x[VEL], v_dot, q_dot, rate_dot)


def nominal_dynamics(params: QuadrotorParams) -> ca.Function:
    """f(x[13], u[4]) -> ẋ[13]: G1 only, no drag, no disturbance (the NMPC's model)."""
    x = ca.SX.sym("x", NOMINAL_DIM)
    u = ca.SX.sym("u", 4)
    wrench = ca.DM(params.G1) @ u
    xdot = _rigid_body_rates(params, x, wrench[0], wrench[1:4], ca.DM.zeros(3), ca.DM.zeros(3))
    return ca.Function("quad_nominal", [x, u], [xdot], ["x", "u"], ["xdot"])


def drag_force_body(params: QuadrotorParams, v_body):
    """Sun et al. 2022 eq. (9): f_a,B [N] for the body-frame velocity v_B (casadi or numpy)."""
    return sun_drag_body(params, v_body)


def cable_tension(params: QuadrotorParams, length, length_rate):
    """Unilateral spring-damper: max(0, k (l - L) + c l̇) when l > L, else exactly 0 [N]."""
    load = params.slung_load
    return spring_damper_tension(load.cable_length, load.stiffness, load.damping, length, length_rate)


def spring_damper_tension(rest: float, stiffness: float, damping: float, length, length_rate):
    """The cable law of :func:`cable_tension` for a rest length ``rest`` [m], ``stiffness`` [N/m] and
    ``damping`` [N s/m] (casadi): ``max(0, k (l - L) + c l̇)`` for ``l > L``, else exactly 0 [N]."""
    stretch = length - rest
    return ca.if_else(stretch > 0, ca.fmax(0, stiffness * stretch + damping * length_rate), 0)


def full_dynamics(
    params: QuadrotorParams, features: QuadFeatures = QuadFeatures(), *, wind: bool = False
) -> ca.Function:
    """f(x, ω_c[4], f_ext[3] inertial, τ_ext[3] body) -> (ẋ, cable tension [N]); with ``wind`` a fifth
    input, the wind velocity w[3] [m/s] (inertial): Sun et al.'s drag then acts on the airspeed
    ``Rᵀ (v - w)`` instead of ``Rᵀ v`` (docs/MODEL.md#wind)."""
    x = ca.SX.sym("x", features.state_dim)
    omega_cmd = ca.SX.sym("omega_cmd", 4)
    force_ext = ca.SX.sym("f_ext", 3)
    torque_ext = ca.SX.sym("tau_ext", 3)
    wind_velocity = ca.SX.sym("wind", 3) if wind else None

    rotor = x[ROTOR]
    rotor_dot = (omega_cmd - rotor) / params.motor_time_constant
    aero = features.rotor_aero.any
    if aero:  # thrust, G1 torques and drag from the one law (docs/MODEL.md#rotor-aerodynamics)
        air = ca.DM.zeros(3) if wind_velocity is None else wind_velocity
        law = rotor_aero_wrench(params, features.rotor_aero, drag=features.drag)
        aero_force, aero_torque = law(x[QUAT], x[VEL], air, x[RATE], rotor, x[POS])
        wrench = ca.vertcat(0, aero_torque)
    else:
        u = params.thrust_coeff * rotor**2
        wrench = ca.DM(params.G1) @ u
    if features.rotor_gyro:
        G2 = ca.DM(params.G2)
        spin = ca.DM(ROTOR_SPIN_SIGNS).T @ rotor  # Σ s_i ω_i
        omega = x[RATE]
        gyro = params.rotor_inertia * spin * ca.vertcat(0, omega[1], -omega[0], 0)  # G3(Ω) ω
        wrench = wrench + G2 @ rotor_dot + gyro

    R = ca_quat_to_matrix(x[QUAT])
    force = force_ext
    torque = torque_ext
    if aero:
        force = force + R @ aero_force
    elif features.drag:
        airspeed = x[VEL] if wind_velocity is None else x[VEL] - wind_velocity
        force = force + R @ drag_force_body(params, R.T @ airspeed)

    tension = ca.SX(0)
    extra = []
    if features.slung_load:
        hook = ca.DM(params.slung_load.hook_offset)
        hook_pos = x[POS] + R @ hook
        hook_vel = x[VEL] + R @ ca.cross(x[RATE], hook)
        rel = x[LOAD_POS] - hook_pos
        length = ca.norm_2(rel)
        direction = rel / length
        tension = cable_tension(params, length, ca.dot(direction, x[LOAD_VEL] - hook_vel))
        cable_force = tension * direction  # on the vehicle, towards the payload
        force = force + cable_force
        torque = torque + ca.cross(hook, R.T @ cable_force)
        load_acc = -cable_force / params.slung_load.mass + ca.DM([0, 0, -GRAVITY])
        extra = [x[LOAD_VEL], load_acc]

    body = _rigid_body_rates(params, x, wrench[0], wrench[1:4], force, torque)
    xdot = ca.vertcat(body, rotor_dot, *extra)
    inputs, names = [x, omega_cmd, force_ext, torque_ext], ["x", "omega_cmd", "f_ext", "tau_ext"]
    if wind_velocity is not None:
        inputs, names = [*inputs, wind_velocity], [*names, "wind"]
    return ca.Function("quad_full_wind" if wind else "quad_full", inputs, [xdot, tension], names, ["xdot", "tension"])


HOVER_POSITION = (0.0, 0.0, 2.0)  # m: where hover scenarios, the keyframe and the plants' rest state sit


def hover_state(
    params: QuadrotorParams, features: QuadFeatures = QuadFeatures(), *, position=HOVER_POSITION
) -> np.ndarray:
    """Equilibrium state at ``position`` [m]: level, at rest, rotors at hover speed.

    With the payload, it hangs at rest below the hook with the cable stretched by m_L g / k,
    and the rotors carry vehicle and payload.
    """
    x = np.zeros(features.state_dim)
    x[POS] = position
    x[QUAT] = [1.0, 0.0, 0.0, 0.0]
    weight = params.mass * GRAVITY
    if features.slung_load:
        load = params.slung_load
        weight += load.mass * GRAVITY
        hang = load.cable_length + load.mass * GRAVITY / load.stiffness
        x[LOAD_POS] = np.asarray(position) + np.asarray(load.hook_offset) + [0.0, 0.0, -hang]
    x[ROTOR] = np.sqrt(weight / 4.0 / params.thrust_coeff)
    return x
