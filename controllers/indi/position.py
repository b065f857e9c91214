"""INDI position (thrust-vector) control, thesis (50), (52), (54) / (4.13), (4.15), (4.17).

Substituting (47) into (52) gives the compact form the code checks against:
``T_c z_B(q_c) = m (v̇_d - v̇_f) + T_f z_B(q_f) = T_NMPC z_B(q_f) - T_ext``: the NMPC's
thrust along the current body axis, minus the estimated external force. The laws are
:mod:`controllers.indi.laws` (their one source).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.indi import laws
from controllers.indi.estimation import _rotation, _vector
from testbed.core.quadrotor_params import QuadrotorParams


@dataclass(frozen=True)
class ThrustCommand:
    """(52)/(54): ``vector`` T_c z_B(q_c), (3,) [N] inertial; ``magnitude`` T_c [N];
    ``direction`` z_B(q_c), (3,) unit (the current body z when the vector vanishes)."""

    vector: np.ndarray
    magnitude: float
    direction: np.ndarray


def desired_acceleration(*, params: QuadrotorParams, thrust_nmpc: float, quat: np.ndarray) -> np.ndarray:
    """(50) ``v̇_d = T_NMPC z_B(q_f) / m + g``, (3,) [m/s²] inertial."""
    return laws.desired_acceleration(params.mass, float(thrust_nmpc), _rotation(quat))


def thrust_vector_command(
    *, params: QuadrotorParams, thrust_nmpc: float, quat: np.ndarray, specific_force: np.ndarray, rotor_thrust: float
) -> ThrustCommand:
    """(52) ``T_c z_B(q_c) = m (v̇_d - v̇_f) + T_f z_B(q_f)`` and (54) ``T_c = ||·||``.

    ``thrust_nmpc`` [N]: collective thrust of the NMPC's first input u_0; ``quat``: q_f;
    ``specific_force``: filtered accelerometer f_B (3,) [m/s²]; ``rotor_thrust``: T_f [N]
    from (49)."""
    vector, magnitude, direction = laws.thrust_vector(
        params.mass, float(thrust_nmpc), _rotation(quat), _vector(specific_force, 3), float(rotor_thrust)
    )
    return ThrustCommand(vector=vector, magnitude=float(magnitude), direction=direction)
