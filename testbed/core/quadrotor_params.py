"""Quadrotor and slung-load parameters (thesis Table 4.1, §VII-D; Sun et al. 2022, T-RO).

Rotor layout (thesis (4.7)): rotor i sits at ``l (cos β s_x_i, sin β s_y_i)`` with
``s_x = [1, 1, -1, -1]``, ``s_y = [1, -1, -1, 1]``, and spins about ``-s_i z_B`` with
``s = [1, -1, 1, -1]``, so that its drag reaction on the body is ``+s_i c_q ω_i² z_B``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from testbed.core.rotor_aero import RotorAeroParams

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

    @property
    def rotor_speed_min(self) -> float:
        return float(np.sqrt(self.thrust_min / self.thrust_coeff))

    @property
    def rotor_speed_max(self) -> float:
        """ω_max = sqrt(u_max / c_t) [rad/s] (≈ 2372.6 for the defaults)."""
        return float(np.sqrt(self.thrust_max / self.thrust_coeff))

    @property
    def hover_thrust(self) -> float:
        """Per-rotor thrust at hover without payload [N]."""
        return self.mass * GRAVITY / 4.0

    @property
    def hover_rotor_speed(self) -> float:
        return float(np.sqrt(self.hover_thrust / self.thrust_coeff))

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
