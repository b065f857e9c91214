"""A cable with mass: a chain of capsule segments on ball joints (``SlungLoadParams.cable = "chain"``).

Built with MuJoCo's own means (MjSpec), between the same hook site and the same point payload
as the massless tendon, so the two swap in any scenario:

* N segments of rest length ``l0 = L / N`` hang from the hook as a kinematic chain under the
  vehicle body; segment j has a **ball joint** at its top (bending and twisting: MuJoCo's joint
  stiffness ``EI / l0`` and damping; a twisting stiffness other than EI adds the difference on
  the twist component in the passive callback) and a **slide joint** along its axis (axial
  elasticity: stiffness ``N k``, damping ``N c``, so the N springs in series give the tendon's
  ``k`` and ``c``; bilateral, unlike the tendon);
* each segment is a capsule of mass ``μ l0`` (its inertia a thin rod's about its centre);
* the chain's end is held on the payload (which keeps its three slide joints, so the plant's
  state layout and the loop's logs are the tendon's) by an equality ``connect`` between two sites,
  with a stiff ``solref`` of two physics steps;
* the tendon stays in the model as the hook-payload chord (its length is logged as
  ``cable_length``) but carries no force.

Logged per step: ``cable_tension`` = tension at the hook (axial force of the first segment's
slide joint) [N], ``cable_sag`` = largest distance of a node from the hook-payload chord [m],
and the node positions ``cable_node{j}_{x,y,z}`` (j = 0 hook ... N end) [m].

Static hang (derived in docs/FINDINGS.md#cable-with-mass): segment j (1 at the top) carries
``T_j = g (m_L + (N - j + 1) μ l0)``, so the hook tension is ``g (m_L + μ L)`` and the payload
hangs ``L + (m_L g + μ g L (N + 1) / (2 N)) / k`` below the hook (the continuous cable's
``L + (m_L g + μ g L / 2) / k`` as N grows).
"""

from __future__ import annotations

import mujoco
import numpy as np

from testbed.core.quadrotor_params import QuadrotorParams
from testbed.harness.plants.cable_chain_model import chain_nv, chain_qpos
from testbed.harness.plants.quadrotor_mujoco import MujocoQuadrotor


class ChainCableQuadrotor(MujocoQuadrotor):
    """:class:`MujocoQuadrotor` whose slung load hangs on the chain (see the module docstring)."""

    def __init__(self, *args, **kwargs) -> None:
        self._twist_extra = 0.0
        super().__init__(*args, **kwargs)
        load = self.params.slung_load
        m = self.model
        self._cable = (np.inf, 0.0, 0.0)  # the tendon is a chord only: no force
        self._register_forces()  # the force model (C or casadi) takes the chord's cable
        self._n = load.segments
        self._chain_qpos = m.jnt_qposadr[m.joint("cable_ball_1").id]
        self._ball_qpos = np.array([m.jnt_qposadr[m.joint(f"cable_ball_{j}").id] for j in range(1, self._n + 1)])
        self._ball_dof = np.array([m.jnt_dofadr[m.joint(f"cable_ball_{j}").id] for j in range(1, self._n + 1)])
        self._chain_dofs = slice(self._ball_dof[0], self._ball_dof[0] + chain_nv(load))
        self._nq_chain = len(chain_qpos(load))
        self._bodies = np.array([m.body(f"cable_{j}").id for j in range(1, self._n + 1)])
        self._end_site = m.site("cable_end").id
        self._load_body = m.body("cable_load").id
        self._vel6 = np.zeros(6)
        gj = load.bending_stiffness if load.twisting_stiffness is None else load.twisting_stiffness
        self._twist_extra = (gj - load.bending_stiffness) / (load.cable_length / self._n)
        self.reset()

    def _passive(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        super()._passive(m, d)
        if self._twist_extra:
            vel = np.zeros(3)
            for j in range(self._n):
                a = self._ball_qpos[j]
                mujoco.mju_quat2Vel(vel, d.qpos[a : a + 4], 1.0)  # rotation vector, child frame
                d.qfrc_passive[self._ball_dof[j] + 2] -= self._twist_extra * vel[2]  # about the segment axis

    @property
    def state(self) -> np.ndarray:
        """The analytic layout; the payload is the chain's end (the follower lags it by < 1 mm)."""
        x = super().state
        d = self.data
        mujoco.mj_objectVelocity(self.model, d, mujoco.mjtObj.mjOBJ_BODY, self._load_body, self._vel6, 0)
        x[17:20], x[20:23] = d.xpos[self._load_body], self._vel6[3:6]
        return x

    def set_state(self, x: np.ndarray, *, time: float | None = None) -> None:
        """The analytic layout, the chain laid straight from the hook to the payload."""
        super().set_state(x, time=time)
        d = self.data
        hook = d.site_xpos[self._hook_site].copy()
        chord = np.asarray(x[17:20], float) - hook
        length = float(np.linalg.norm(chord))
        r = d.xmat[self._vehicle].reshape(3, 3)
        q = chain_qpos(self.params.slung_load, r.T @ chord if length > 1e-9 else None, length)
        d.qpos[self._chain_qpos : self._chain_qpos + self._nq_chain] = q
        d.qvel[self._chain_dofs] = 0.0
        mujoco.mj_forward(self.model, d)
        # chain moving with the vehicle: the payload's velocity relative to it is not kept
        # (x[20:23] applies to the follower only); a start at rest relative to the vehicle is exact

    def hook_tension(self) -> float:
        """Tension at the hook [N]: the force the vehicle exerts on the first segment (MuJoCo's
        ``cfrc_int`` after ``mj_rnePostConstraint``, at the current state)."""
        mujoco.mj_rnePostConstraint(self.model, self.data)
        return float(np.linalg.norm(self.data.cfrc_int[self._bodies[0], 3:6]))

    def cable_nodes(self) -> np.ndarray:
        """Hook, the joints between segments and the chain's end, (N + 1, 3) [m]."""
        d = self.data
        return np.vstack([d.xpos[self._bodies], d.site_xpos[self._end_site][None]])

    def log_extras(self) -> dict[str, float]:
        extras = super().log_extras()  # brings the derived quantities to the end-of-step state
        nodes = self.cable_nodes()
        a, b = nodes[0], nodes[-1]
        chord = b - a
        u = chord / max(np.linalg.norm(chord), 1e-12)
        rel = nodes - a
        extras["cable_tension"] = tension = self.hook_tension()
        extras["cable_slack"] = float(tension <= 1e-9)
        extras["cable_sag"] = float(np.max(np.linalg.norm(rel - np.outer(rel @ u, u), axis=1)))
        for j, p in enumerate(nodes):
            extras[f"cable_node{j}_x"], extras[f"cable_node{j}_y"], extras[f"cable_node{j}_z"] = map(float, p)
        return extras


def quadrotor_plant(params: QuadrotorParams, config, **kwargs) -> MujocoQuadrotor:
    """The MuJoCo quadrotor for ``params``: with the chain cable when the slung load asks for it."""
    if config.slung_load and params.slung_load.cable == "chain":
        return ChainCableQuadrotor(params, config, **kwargs)
    return MujocoQuadrotor(params, config, **kwargs)
