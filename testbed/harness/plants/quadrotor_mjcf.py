"""Build the quadrotor MuJoCo model from the shipped MJCF and a :class:`QuadrotorParams`.

The XML files in ``testbed/models/quadrotor`` are the structure; this module writes the
parameters into them with ``mujoco.MjSpec`` (so QuadrotorParams stays the single source of
truth), optionally adds the slung payload and the cable tendon, the RACE gates, and a ``hover``
keyframe consistent with what was added.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from testbed.core import TestbedError
from testbed.core.quadrotor_model import HOVER_POSITION, QuadFeatures, hover_state
from testbed.core.quadrotor_params import ROTOR_SPIN_SIGNS, QuadrotorParams
from testbed.core.rotor_aero import RotorAeroConfig
from testbed.harness.plants.mujoco_callbacks import compile_model

GATE_OPENING = 1.0  # m, inner side of the square gate frames
GATE_BAR = 0.06  # m, frame bar thickness


def model_dir() -> Path:
    """Folder of the shipped quadrotor MJCF (inside the installed package)."""
    return Path(str(resources.files("testbed") / "models" / "quadrotor"))


@dataclass(frozen=True)
class QuadrotorModelConfig:
    """Which MuJoCo model to build."""

    rotor_bodies: bool = True  # False: the lumped model (G1 thrust and torque only)
    slung_load: bool = False  # payload on a spatial-tendon cable
    drag: bool = True  # Sun et al. body drag in the passive callback
    timestep: float = 0.002  # s (500 Hz)
    integrator: str = "RK4"  # "RK4", "implicitfast", "implicit" or "Euler"
    gates: tuple[tuple[float, ...], ...] = ()  # RACE gates as (x, y, z, yaw) [m, rad]
    crash_height: float | None = 0.0  # m: the run ends CRASHED below it; None: no floor (free space)
    # rotor aerodynamics relative to the air (docs/MODEL.md#rotor-aerodynamics); all off by default
    rotor_aero: RotorAeroConfig = RotorAeroConfig()

    def with_gates(self, gates) -> QuadrotorModelConfig:
        """A copy showing ``gates`` ((x, y, z[, yaw]) each) as visual-only frames."""
        return replace(self, gates=tuple(tuple(float(v) for v in g) for g in gates))

    def features(self) -> QuadFeatures:
        """The analytic-twin features this model corresponds to."""
        return QuadFeatures(
            rotor_gyro=self.rotor_bodies, drag=self.drag, slung_load=self.slung_load, rotor_aero=self.rotor_aero
        )


_INTEGRATORS = {
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}


def _scene_file(config: QuadrotorModelConfig) -> Path:
    path = model_dir() / ("scene.xml" if config.rotor_bodies else "scene_lumped.xml")
    if not path.is_file():
        raise TestbedError(
            f"quadrotor model file {path} is missing: reinstall the package "
            "(pip install .) or restore testbed/models/quadrotor/"
        )
    return path


def _write_vehicle(spec: mujoco.MjSpec, params: QuadrotorParams, config: QuadrotorModelConfig) -> None:
    vehicle = spec.body("vehicle")
    pos = params.rotor_positions
    inertia = np.array(params.inertia, dtype=float)
    tau = params.motor_time_constant
    if config.rotor_bodies:
        m_r, i_p = params.rotor_mass, params.rotor_inertia
        i_t = 0.5 * i_p  # thin-disc transverse inertia (assumed; only its sum with the frame matters)
        rotors = np.array(
            [
                4 * i_t + m_r * (pos[:, 1] ** 2).sum(),
                4 * i_t + m_r * (pos[:, 0] ** 2).sum(),
                4 * i_p + m_r * (pos[:, :2] ** 2).sum(),
            ]
        )
        vehicle.mass = params.mass - 4 * m_r
        vehicle.inertia = inertia - rotors  # so that frame + rotors = I_v exactly
        for i in range(4):
            body = spec.body(f"rotor{i + 1}")
            body.pos = pos[i]
            body.mass = m_r
            body.inertia = [i_t, i_t, i_p]
            spec.joint(f"rotor{i + 1}").axis = [0.0, 0.0, -ROTOR_SPIN_SIGNS[i]]
            act = spec.actuator(f"rotor{i + 1}")
            act.gainprm[0] = i_p / tau
            act.biasprm[2] = -i_p / tau
            act.ctrlrange = [params.rotor_speed_min, params.rotor_speed_max]
    else:
        vehicle.mass = params.mass
        vehicle.inertia = inertia
        for i in range(4):
            spec.site(f"thrust{i + 1}").pos = [pos[i, 0], pos[i, 1], 0.01]
            act = spec.actuator(f"rotor{i + 1}")
            act.dynprm[0] = tau
            act.ctrlrange = [params.rotor_speed_min, params.rotor_speed_max]
    spec.site("hook").pos = list(params.slung_load.hook_offset)


def _add_payload(spec: mujoco.MjSpec, params: QuadrotorParams) -> None:
    load = params.slung_load
    body = spec.worldbody.add_body(name="payload", pos=[0.0, 0.0, 0.0])
    for axis, name in zip(np.eye(3), ("payload_x", "payload_y", "payload_z")):
        body.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis)
    body.mass = load.mass
    body.inertia = [1e-6, 1e-6, 1e-6]  # a point mass: no torque ever acts on it
    body.explicitinertial = True
    body.add_site(name="payload", size=[0.01, 0.01, 0.01])
    body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.045, 0, 0],
        rgba=[0.8, 0.45, 0.1, 1],
        contype=0,
        conaffinity=0,
        group=2,
    )
    cable = spec.add_tendon(name="cable", width=0.004, rgba=[0.1, 0.1, 0.1, 1])
    cable.wrap_site("hook")
    cable.wrap_site("payload")


def _add_gates(spec: mujoco.MjSpec, gates) -> None:
    half = 0.5 * (GATE_OPENING + GATE_BAR)
    bar = [0.5 * GATE_BAR, 0.5 * GATE_BAR, half + 0.5 * GATE_BAR]
    for k, gate in enumerate(gates):
        x, y, z, yaw = (list(gate) + [0.0])[:4]
        body = spec.worldbody.add_body(
            name=f"gate{k + 1}", pos=[x, y, z], quat=[np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
        )
        for dy, dz, size in (
            (0, half, [bar[0], bar[2], bar[1]]),
            (0, -half, [bar[0], bar[2], bar[1]]),
            (half, 0, bar),
            (-half, 0, bar),
        ):
            body.add_geom(
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=[0, dy, dz],
                size=size,
                rgba=[0.95, 0.35, 0.1, 0.9],
                contype=0,
                conaffinity=0,
                group=1,
            )


def build_model(params: QuadrotorParams, config: QuadrotorModelConfig) -> mujoco.MjModel:
    """Compile the quadrotor model described by ``params`` and ``config``."""
    if config.integrator not in _INTEGRATORS:
        raise TestbedError(f"unknown integrator '{config.integrator}'; use one of {sorted(_INTEGRATORS)}")
    if not config.timestep > 0:
        raise TestbedError(f"physics timestep must be > 0 s, got {config.timestep!r}")
    spec = mujoco.MjSpec.from_file(str(_scene_file(config)))
    spec.option.timestep = config.timestep
    spec.option.integrator = _INTEGRATORS[config.integrator]
    _write_vehicle(spec, params, config)
    if config.slung_load:
        _add_payload(spec, params)
        if params.slung_load.cable == "chain":
            from testbed.harness.plants.cable_chain_model import add_chain

            add_chain(spec, params, timestep=config.timestep)
    if config.gates:
        _add_gates(spec, config.gates)
    for key in list(spec.keys):
        spec.delete(key)
    qpos, qvel, rotor = hover_qpos_qvel(params, config)
    key = spec.add_key(name="hover", qpos=qpos, qvel=qvel, ctrl=rotor)
    if not config.rotor_bodies:
        key.act = rotor
    return compile_model(spec=spec)


def hover_qpos_qvel(
    params: QuadrotorParams, config: QuadrotorModelConfig, *, position=HOVER_POSITION
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(qpos, qvel, act-or-ctrl rotor speeds) of the hover equilibrium at ``position`` [m]."""
    x = hover_state(params, config.features(), position=position)
    qpos = [x[0:3], x[6:10]]
    qvel = [x[3:6], x[10:13]]
    rotor = x[13:17]
    if config.rotor_bodies:
        qpos.append(np.zeros(4))
        qvel.append(rotor)
    if config.slung_load and params.slung_load.cable == "chain":  # the chain's joints come before the payload's
        from testbed.harness.plants.cable_chain_model import chain_nv, chain_qpos

        qpos.append(chain_qpos(params.slung_load))
        qvel.append(np.zeros(chain_nv(params.slung_load)))
    if config.slung_load:
        qpos.append(x[17:20])
        qvel.append(x[20:23])
    return np.concatenate(qpos), np.concatenate(qvel), rotor
