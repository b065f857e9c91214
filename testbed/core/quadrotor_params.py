"""Quadrotor and slung-load parameters (thesis Table 4.1, §VII-D; Sun et al. 2022, T-RO).

Rotor layout (thesis (4.7)): rotor i sits at ``l (cos β s_x_i, sin β s_y_i)`` with
``s_x = [1, 1, -1, -1]``, ``s_y = [1, -1, -1, 1]``, and spins about ``-s_i z_B`` with
``s = [1, -1, 1, -1]``, so that its drag reaction on the body is ``+s_i c_q ω_i² z_B``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

GRAVITY = 9.81  # m/s^2, inertial z up
ROTOR_X_SIGNS = np.array([1.0, 1.0, -1.0, -1.0])
ROTOR_Y_SIGNS = np.array([1.0, -1.0, -1.0, 1.0])
ROTOR_SPIN_SIGNS = np.array([1.0, -1.0, 1.0, -1.0])  # s_i of (4.7)-(4.9)


@dataclass(frozen=True)
class SlungLoadParams:
    """Point payload on a unilateral spring-damper cable (article §VII-D)."""

    mass: float = 3.0 / GRAVITY  # kg (3 N weight)
    cable_length: float = 1.0  # m, rest length L
    stiffness: float = 1000.0  # N/m, k
    damping: float = 50.0  # N s/m, c (acts only while taut)
    hook_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, body frame, from the CoM
    # The cable model: "tendon" (default: massless, unilateral, the thesis') or "chain" (capsule
    # segments on ball joints with axial springs, testbed.harness.plants.cable_chain; the fields
    # below apply to it only; stiffness/damping above stay the whole cable's axial k and c).
    cable: str = "tendon"
    mass_per_length: float = 0.0  # kg/m, μ
    segments: int = 10  # N
    bending_stiffness: float = 0.0  # N m², EI (ball-joint stiffness EI / (L/N))
    twisting_stiffness: float | None = None  # N m², GJ (None: = EI)
    bending_damping: float = 0.0  # N m s/rad per joint

    def __post_init__(self) -> None:
        for name in ("mass", "cable_length", "stiffness"):
            if not getattr(self, name) > 0:
                raise ValueError(f"SlungLoadParams.{name} must be > 0, got {getattr(self, name)!r}")
        if self.damping < 0:
            raise ValueError(f"SlungLoadParams.damping must be >= 0, got {self.damping!r}")
        if self.cable not in ("tendon", "chain"):
            raise ValueError(f"SlungLoadParams.cable must be 'tendon' or 'chain', got {self.cable!r}")
        if not (isinstance(self.segments, int) and self.segments >= 1):
            raise ValueError(f"SlungLoadParams.segments must be an integer >= 1, got {self.segments!r}")
        for name in ("mass_per_length", "bending_stiffness", "bending_damping"):
            if getattr(self, name) < 0:
                raise ValueError(f"SlungLoadParams.{name} must be >= 0, got {getattr(self, name)!r}")
        if len(self.hook_offset) != 3:
            raise ValueError("SlungLoadParams.hook_offset must be a 3-vector [m] in the body frame")


@dataclass(frozen=True)
class RotorAeroParams:
    """Coefficients of the rotor aerodynamics (testbed/core/rotor_aero.py), SI units; sources in
    docs/MODEL.md#rotor-aerodynamics.

    ``None`` for ``k_d``, ``k_z``, ``k_h``: matched to the vehicle's lumped Sun et al. drag
    (:meth:`resolve`), so that switching a per-rotor term on changes nothing at hover."""

    k_d: float | None = None  # N/(m/s)/(rad/s), in-plane H-force; None: mean(k_dx, k_dy) / (4 ω_hover)
    k_z: float | None = None  # N/(m/s)/(rad/s), induced-inflow (axial) H-force; None: k_dz / (4 ω_hover)
    k_h: float | None = None  # N/(m/s)², translational lift per rotor; None: Sun et al.'s k_h / 4
    k_flap: float = 5.0e-7  # N m/(m/s)/(rad/s), flapping moment per rotor (assumed, docs/MODEL.md)
    parasitic: tuple[float, float, float] = (0.5e-2, 0.5e-2, 1.0e-2)  # N/(m/s)², c_Dx, c_Dy, c_Dz (RotorPy)
    rotor_radius: float = 0.0635  # m, R (5-inch propeller, the MJCF's 0.064 m discs)
    ground_effect_min_height: float = 0.5  # z/R below which η is held at η(0.5 R) = 4/3 (singular at R/4)

    def __post_init__(self) -> None:
        for name in ("k_d", "k_z", "k_h"):
            value = getattr(self, name)
            if value is not None and not value >= 0:
                raise ValueError(f"RotorAeroParams.{name} must be >= 0 or None (matched to the drag), got {value!r}")
        if not self.k_flap >= 0:
            raise ValueError(f"RotorAeroParams.k_flap must be >= 0, got {self.k_flap!r}")
        if len(self.parasitic) != 3 or not all(c >= 0 for c in self.parasitic):
            raise ValueError(f"RotorAeroParams.parasitic must be three coefficients >= 0, got {self.parasitic!r}")
        if not self.rotor_radius > 0:
            raise ValueError(f"RotorAeroParams.rotor_radius must be > 0 m, got {self.rotor_radius!r}")
        if not self.ground_effect_min_height > 0.25:
            raise ValueError(
                "RotorAeroParams.ground_effect_min_height must be > 0.25 (z/R; the ratio is singular at R/4), "
                f"got {self.ground_effect_min_height!r}"
            )

    def resolve(self, vehicle: QuadrotorParams) -> tuple[float, float, float]:
        """(k_d, k_z, k_h) for ``vehicle``, the ``None`` ones matched to its lumped drag: four H-forces
        at hover speed ``ω_h`` equal the linear term (k_d = mean(k_dx, k_dy) / (4 ω_h), k_z = k_dz / (4 ω_h))
        and four translational lifts the k_h term (k_h / 4)."""
        kdx, kdy, kdz = vehicle.drag_coeffs
        hover = 4.0 * vehicle.hover_rotor_speed
        k_d = 0.5 * (kdx + kdy) / hover if self.k_d is None else self.k_d
        k_z = kdz / hover if self.k_z is None else self.k_z
        k_h = 0.25 * vehicle.drag_quadratic if self.k_h is None else self.k_h
        return float(k_d), float(k_z), float(k_h)


@dataclass(frozen=True)
class QuadrotorParams:
    """Vehicle parameters, SI units. Defaults: docs/MODEL.md#quadrotor-parameters."""

    mass: float = 0.75  # kg
    arm_length: float = 0.14  # m, l
    arm_angle: float = np.deg2rad(56.0)  # rad, β
    inertia: tuple[float, float, float] = (2.5e-3, 2.1e-3, 4.3e-3)  # kg m^2, diag I_v
    thrust_coeff: float = 1.51e-6  # N s^2, c_t
    torque_coeff: float = 2.37e-8  # N m s^2, c_q
    rotor_inertia: float = 1.07e-5  # kg m^2, I_p (about the spin axis)
    rotor_mass: float = 0.005  # kg, per rotor body (not in the thesis: assumed)
    drag_coeffs: tuple[float, float, float] = (0.26, 0.28, 0.42)  # kg/s, k_dx, k_dy, k_dz
    drag_quadratic: float = 0.01  # kg/m, k_h
    thrust_min: float = 0.0  # N per rotor
    thrust_max: float = 8.5  # N per rotor
    motor_time_constant: float = 0.02  # s, first-order lag on rotor speed
    body_rate_max: float = 15.0  # rad/s, |Ω| bound of the NMPC
    slung_load: SlungLoadParams = field(default_factory=SlungLoadParams)
    # rotor-aerodynamic coefficients, used only where a RotorAeroConfig term is on (docs/MODEL.md#rotor-aerodynamics)
    rotor_aero: RotorAeroParams = field(default_factory=RotorAeroParams)

    def __post_init__(self) -> None:
        positive = (
            "mass",
            "arm_length",
            "thrust_coeff",
            "torque_coeff",
            "rotor_inertia",
            "motor_time_constant",
            "thrust_max",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"QuadrotorParams.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 <= self.thrust_min < self.thrust_max:
            raise ValueError("QuadrotorParams needs 0 <= thrust_min < thrust_max [N]")
        if 4 * self.rotor_mass >= self.mass:
            raise ValueError("QuadrotorParams.rotor_mass: four rotors must weigh less than the vehicle")

    def __getstate__(self) -> dict:
        """Pickle the fields only (not the cached matrices: they are rebuilt, read-only, on use)."""
        return {f: self.__dict__[f] for f in self.__dataclass_fields__}

    def with_(self, **changes) -> QuadrotorParams:
        """A copy with some fields changed (dataclasses.replace)."""
        return replace(self, **changes)

    # --- derived quantities -------------------------------------------------------------
    # The matrices are computed once per instance (functools.cached_property stores them in the
    # instance __dict__, which a frozen dataclass allows; hashing and equality still use the
    # fields only) and returned read-only, so a caller cannot corrupt the cache in place.
    @cached_property
    def inertia_matrix(self) -> np.ndarray:
        """I_v, shape (3, 3) [kg m^2]."""
        return _read_only(np.diag(self.inertia))

    @cached_property
    def rotor_positions(self) -> np.ndarray:
        """Rotor centres in the body frame, shape (4, 3) [m]."""
        l, b = self.arm_length, self.arm_angle
        return _read_only(np.stack([l * np.cos(b) * ROTOR_X_SIGNS, l * np.sin(b) * ROTOR_Y_SIGNS, np.zeros(4)], axis=1))

    @cached_property  # read at every new rotor command: computed once
    def rotor_speed_min(self) -> float:
        return math.sqrt(self.thrust_min / self.thrust_coeff)  # = float(np.sqrt(...)): IEEE sqrt either way

    @cached_property  # read at every new rotor command: computed once
    def rotor_speed_max(self) -> float:
        """ω_max = sqrt(u_max / c_t) [rad/s] (≈ 2372.6 for the defaults)."""
        return math.sqrt(self.thrust_max / self.thrust_coeff)  # = float(np.sqrt(...)): IEEE sqrt either way

    @property
    def hover_thrust(self) -> float:
        """Per-rotor thrust at hover without payload [N]."""
        return self.mass * GRAVITY / 4.0

    @cached_property  # read at every new rotor command: computed once
    def hover_rotor_speed(self) -> float:
        return math.sqrt(self.hover_thrust / self.thrust_coeff)  # = float(np.sqrt(...)): IEEE sqrt either way

    @cached_property
    def G1(self) -> np.ndarray:
        """(4.7): [T, τ_x, τ_y, τ_z] = G1 u, u the rotor thrusts [N]. Shape (4, 4)."""
        pos = self.rotor_positions
        return _read_only(
            np.vstack([np.ones(4), pos[:, 1], -pos[:, 0], (self.torque_coeff / self.thrust_coeff) * ROTOR_SPIN_SIGNS])
        )

    @cached_property
    def G2(self) -> np.ndarray:
        """(4.8): rotor-acceleration torque G2 ω̇. Shape (4, 4) [kg m^2]."""
        g2 = np.zeros((4, 4))
        g2[3] = self.rotor_inertia * ROTOR_SPIN_SIGNS
        return _read_only(g2)

    def G3(self, body_rate: np.ndarray) -> np.ndarray:
        """(4.9): gyroscopic torque G3(Ω) ω. Shape (4, 4) [kg m^2 / s]."""
        g3 = np.zeros((4, 4))
        g3[1] = self.rotor_inertia * body_rate[1] * ROTOR_SPIN_SIGNS
        g3[2] = -self.rotor_inertia * body_rate[0] * ROTOR_SPIN_SIGNS
        return g3


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a
