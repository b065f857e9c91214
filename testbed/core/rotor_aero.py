"""Rotor aerodynamics relative to the air, written once in casadi (docs/MODEL.md#rotor-aerodynamics).

One law, :func:`rotor_aero_wrench`, gives the body-frame force and torque of the four rotors and of
the air on the vehicle: thrust (with translational lift and ground effect), the thrust lever-arm
torques and the rotor drag reaction (the G1 torques of (4.7)), the rotor H-force, the blade-flapping
moments, the quadratic parasitic drag of the body and what is left of Sun et al.'s lumped drag. The
analytic twin (:func:`testbed.core.quadrotor_model.full_dynamics`) calls it on its symbolic state,
the MuJoCo plant (:class:`testbed.harness.plants.quadrotor_mujoco.MujocoQuadrotor`) evaluates the
same :class:`casadi.Function` from its passive callback: there is no second, hand-kept copy.

The forms are RotorPy's (``rotorpy.vehicles.multirotor.Multirotor.compute_body_wrench``), body frame,
rotor i at hub ``r_i`` (:attr:`QuadrotorParams.rotor_positions`), speed ``ω_i ≥ 0`` [rad/s]:

* local airspeed ``v_i = v_B + Ω × r_i``, ``v_B = Rᵀ (v - w)`` the body airspeed;
* thrust ``T_i = (c_t ω_i² + k_h (v_ix² + v_iy²)) · η(h_i)`` along z_B, ``η`` the ground-effect ratio
  (Cheeseman & Bennett 1955) of the hub height ``h_i`` above the floor z = 0;
* H-force at the hub ``H_i = -ω_i diag(k_d, k_d, k_z) v_i``;
* flapping moment ``M_flap,i = k_flap ω_i (v_i × e_z)``: flap-back, nose up into the relative wind (RotorPy
  prints the opposite sign; its check runs it with -k_flap, docs/MODEL.md#rotor-aerodynamics);
* parasitic drag at the CoM ``D = -|v_B| diag(c_Dx, c_Dy, c_Dz) v_B``;
* torque ``Σ r_i × (T_i e_z + H_i) + Σ s_i c_q ω_i² e_z + Σ M_flap,i``.

Every term has its switch in :class:`RotorAeroConfig`, all off by default. The H-force *replaces*
the linear term of Sun et al.'s drag (2022, eq. (9)) and translational lift its k_h term, so neither
is counted twice; at hover the four H-forces equal the lumped term (:meth:`RotorAeroParams.resolve`).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

import casadi as ca
import numpy as np

from testbed.core.quadrotor_params import QuadrotorParams, RotorAeroParams
from testbed.core.rotations import ca_quat_to_matrix
from testbed.core.types import TestbedError

__all__ = [
    "AERO_KEYS",
    "FLOOR_Z",
    "RotorAeroConfig",
    "RotorAeroParams",  # defined beside QuadrotorParams, whose field it is
    "ground_effect_ratio",
    "rotor_aero_wrench",
    "set_aero",
    "stacked",
    "sun_drag_body",
]

FLOOR_Z = 0.0  # m: the ground plane the ground effect sees (the plants' floor)


@dataclass(frozen=True)
class RotorAeroConfig:
    """Which rotor-aerodynamic terms act (docs/MODEL.md#rotor-aerodynamics); all off by default."""

    h_force: bool = False  # rotor drag per rotor; replaces Sun et al.'s linear drag term
    flapping: bool = False  # blade-flapping moment per rotor
    translational_lift: bool = False  # k_h (v_ix² + v_iy²) per rotor; replaces Sun et al.'s k_h term
    parasitic_drag: bool = False  # quadratic body drag at the CoM
    ground_effect: bool = False  # Cheeseman-Bennett thrust ratio at each hub's height

    def __post_init__(self) -> None:
        for f in fields(self):
            if not isinstance(getattr(self, f.name), bool):
                raise TestbedError(f"RotorAeroConfig.{f.name} must be True or False, got {getattr(self, f.name)!r}")

    @property
    def any(self) -> bool:
        """Whether any term is on (then the plants evaluate :func:`rotor_aero_wrench`)."""
        return any(getattr(self, f.name) for f in fields(self))

    @classmethod
    def all_on(cls) -> RotorAeroConfig:
        return cls(**{f.name: True for f in fields(cls)})


AERO_KEYS = (*(f.name for f in fields(RotorAeroConfig)), "all")  # the ``aero.<key>`` CLI settings


def set_aero(config: RotorAeroConfig, key: str, value: Any) -> RotorAeroConfig:
    """``config`` with switch ``key`` (or ``all``) set from a CLI value (True/False, "true"/"false",
    1/0); a bad key or value is a one-line :class:`TestbedError` naming the valid ones."""
    if key not in AERO_KEYS:
        raise TestbedError(f"unknown setting 'aero.{key}'; valid: {', '.join(f'aero.{k}' for k in AERO_KEYS)}")
    flag = {"true": True, "false": False, "1": True, "0": False}.get(str(value).strip().lower())
    if isinstance(value, bool):
        flag = value
    if flag is None:
        raise TestbedError(f"bad value for 'aero.{key}': {value!r} is not true or false; write e.g. aero.{key}=true")
    if key == "all":
        return RotorAeroConfig(**{f.name: flag for f in fields(RotorAeroConfig)})
    return replace(config, **{key: flag})


def ground_effect_ratio(height, radius: float, min_height: float = 0.5):
    """Cheeseman & Bennett (1955): T_IGE / T_OGE = 1 / (1 - (R / 4z)²) at constant power, z the hub
    height [m] above the floor, R the rotor radius [m]; z is held at ``min_height · R`` below it.
    casadi or float in, the same out."""
    if isinstance(height, (float, int, np.floating)):
        z = max(float(height), min_height * radius)
        return 1.0 / (1.0 - (radius / (4.0 * z)) ** 2)
    z = ca.fmax(height, min_height * radius)
    return 1.0 / (1.0 - (radius / (4.0 * z)) ** 2)


def sun_drag_body(vehicle: QuadrotorParams, v_body, *, linear: bool = True, quadratic: bool = True):
    """Sun et al. 2022 eq. (9), f_a,B [N] for the body airspeed v_B (casadi or numpy): the linear term
    ``-diag(k_dx, k_dy, k_dz) v_B`` and the k_h term ``k_h (v_x² + v_y²) e_z``, each switchable."""
    kdx, kdy, kdz = vehicle.drag_coeffs
    lin = [-kdx * v_body[0], -kdy * v_body[1], -kdz * v_body[2]] if linear else [0.0, 0.0, 0.0]
    lift = vehicle.drag_quadratic * (v_body[0] ** 2 + v_body[1] ** 2) if quadratic else 0.0
    return ca.vertcat(lin[0], lin[1], lin[2] + lift)


def rotor_aero_wrench(vehicle: QuadrotorParams, config: RotorAeroConfig, *, drag: bool = True) -> ca.Function:
    """The one law: f(q, v, wind, Omega, rotor, position) -> (force_B, torque_B).

    Inputs (casadi SX/DM or numpy):

    * ``q`` (4,): attitude quaternion [w, x, y, z], body -> inertial;
    * ``v`` (3,): velocity of the CoM [m/s], inertial (z up);
    * ``wind`` (3,): air velocity at the vehicle [m/s], inertial (zeros for still air);
    * ``Omega`` (3,): body rate [rad/s], body frame;
    * ``rotor`` (4,): rotor speeds ω_i >= 0 [rad/s], the rotors of :attr:`QuadrotorParams.rotor_positions`;
    * ``position`` (3,): CoM position [m], inertial; only its z enters (the hub heights of the ground effect).

    Outputs, body frame, about and at the CoM: ``force_B`` (3,) [N] and ``torque_B`` (3,) [N m] of the
    rotors (thrust, the G1 torques of (4.7)) and the air (the terms ``config`` switches on, and, with
    ``drag``, Sun et al.'s drag less the terms they replace). Gravity, the rotor inertia torques
    G2 ω̇ + G3 ω and external disturbances are not part of it. With ``config`` all off and ``drag`` it
    equals G1 c_t ω² plus Sun et al.'s drag on ``v_B``.
    """
    k_d, k_z, k_h = vehicle.rotor_aero.resolve(vehicle)
    aero = vehicle.rotor_aero
    q = ca.SX.sym("q", 4)
    v = ca.SX.sym("v", 3)
    wind = ca.SX.sym("wind", 3)
    rate = ca.SX.sym("Omega", 3)
    rotor = ca.SX.sym("rotor", 4)
    position = ca.SX.sym("position", 3)

    R = ca_quat_to_matrix(q)
    v_body = R.T @ (v - wind)
    e_z = ca.DM([0.0, 0.0, 1.0])
    yaw_lever = vehicle.G1[3]  # (c_q / c_t) s_i, the yaw row of (4.7)

    force = ca.SX.zeros(3)
    torque = ca.SX.zeros(3)
    for i, r_np in enumerate(vehicle.rotor_positions):
        r = ca.DM(r_np)
        w_i = rotor[i]
        v_i = v_body + ca.cross(rate, r)  # local airspeed at the hub
        thrust = vehicle.thrust_coeff * w_i**2
        if config.translational_lift:
            thrust = thrust + k_h * (v_i[0] ** 2 + v_i[1] ** 2)
        if config.ground_effect:
            hub_height = position[2] + (R @ r)[2] - FLOOR_Z
            thrust = thrust * ground_effect_ratio(hub_height, aero.rotor_radius, aero.ground_effect_min_height)
        f_i = thrust * e_z
        if config.h_force:
            f_i = f_i - w_i * ca.vertcat(k_d * v_i[0], k_d * v_i[1], k_z * v_i[2])
        force = force + f_i
        torque = torque + ca.cross(r, f_i) + float(yaw_lever[i]) * vehicle.thrust_coeff * w_i**2 * e_z
        if config.flapping:
            torque = torque + aero.k_flap * w_i * ca.cross(v_i, e_z)
    if config.parasitic_drag:
        c = aero.parasitic
        speed = ca.sqrt(ca.dot(v_body, v_body))
        force = force - speed * ca.vertcat(c[0] * v_body[0], c[1] * v_body[1], c[2] * v_body[2])
    if drag and not (config.h_force and config.translational_lift):
        force = force + sun_drag_body(
            vehicle, v_body, linear=not config.h_force, quadratic=not config.translational_lift
        )
    return ca.Function(
        "rotor_aero",
        [q, v, wind, rate, rotor, position],
        [force, torque],
        ["q", "v", "wind", "Omega", "rotor", "position"],
        ["force_B", "torque_B"],
    )


def stacked(law: ca.Function) -> ca.Function:
    """``law`` (:func:`rotor_aero_wrench`) with one input, ``[q, v, wind, Omega, rotor, position]`` (20,),
    and one dense output, ``[force_B, torque_B]`` (6,): the same expressions, cheaper to call from Python
    (one argument: ~47 µs against ~330 µs for six), as the MuJoCo plant does at every RK4 stage."""
    x = ca.SX.sym("x", 20)
    force, torque = law(x[0:4], x[4:7], x[7:10], x[10:13], x[13:17], x[17:20])
    return ca.Function(f"{law.name()}_stacked", [x], [ca.densify(ca.vertcat(force, torque))], ["x"], ["wrench"])
