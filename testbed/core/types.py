"""Types shared by every plant, sensor suite, controller and the loop.

The shapes are the contract between the harness and controllers:

* a plant is stepped with a :class:`Command` (actuator setpoints, plant-specific units),
* it is observed only through a :class:`Measurement` (raw and filtered sensor channels),
* a run ends with an :class:`ExitStatus`, never with a silent reset;
* a reference is read one :class:`ReferencePoint` at a time.

The protocols (``Plant``, ``Controller``, ``Reference``, ``Scenario``) are in
:mod:`testbed.core.protocols`; ``testbed.core.types.Plant`` still resolves there.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np


class ExitStatus(str, enum.Enum):
    """Why a simulation run ended. ``FINISHED`` is the only success."""

    FINISHED = "finished"
    DIVERGED = "diverged"  # MuJoCo warning (bad qacc, instability) or state out of bounds
    OFF_REFERENCE = "off_reference"  # farther from the reference than the scenario's divergence_distance
    NAN = "nan"  # non-finite state or measurement
    CRASHED = "crashed"  # vehicle or payload hit the floor
    CONTROLLER_ERROR = "controller_error"
    INTERRUPTED = "interrupted"


class VehicleKind(str, enum.Enum):
    """Which vehicle a scenario, plant or result is about (replaces probing for attributes)."""

    QUADROTOR = "quadrotor"
    WING = "wing"


class TestbedError(Exception):
    """Bad input or configuration: the message names the problem and the fix."""

    __test__ = False  # not a pytest test class


class SimulationEnded(Exception):
    """Raised inside a plant when the physics can no longer continue.

    The loop catches it and turns it into a RunResult with ``status``; everything
    recorded before the event is kept.
    """

    def __init__(self, status: ExitStatus, reason: str, *, time: float) -> None:
        super().__init__(f"{status.value} at t={time:.4f} s: {reason}")
        self.status = status
        self.reason = reason
        self.time = time


@dataclass(frozen=True)
class Command:
    """Actuator setpoints written by a controller.

    ``values``: plant-specific, e.g. commanded rotor speeds [rad/s], shape (4,) for the
    quadrotor, or commanded flap deflection [rad], shape (1,) for the wing section.
    ``info``: solver status, iterations, solve time [s], fallbacks... recorded by the loop.
    """

    values: np.ndarray
    info: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Measurement:
    """What a controller may see: sampled, delayed, noisy sensor channels.

    ``raw`` and ``filtered`` map channel name -> array (shape per channel, SI units);
    ``filtered`` is ``raw`` passed through the suite's low-pass filter (the same filter on
    every channel, so INDI increments are synchronised). ``time`` is the sample time [s].
    """

    time: float
    raw: Mapping[str, np.ndarray]
    filtered: Mapping[str, np.ndarray]

    def __getitem__(self, channel: str) -> np.ndarray:
        return self.raw[channel]


class StackedChannels(Mapping):
    """The channels of one stacked reading (n,) as a Mapping, name -> the view ``stacked[slices[name]]``,
    made at each read: a :class:`Measurement`'s ``raw`` or ``filtered`` where the loop's compiled
    segment made it (the controller's call reads a few channels; the segment logs them stacked).
    ``stacked`` and ``slices`` are the reading and its layout."""

    __slots__ = ("stacked", "slices")

    def __init__(self, stacked: np.ndarray, slices: Mapping[str, slice]) -> None:
        self.stacked, self.slices = stacked, slices

    def __getitem__(self, name: str) -> np.ndarray:
        return self.stacked[self.slices[name]]

    def __iter__(self):
        return iter(self.slices)

    def __len__(self) -> int:
        return len(self.slices)


def _zeros3() -> np.ndarray:
    return np.zeros(3)


@dataclass(frozen=True)
class ReferencePoint:
    """The reference at one time ``t`` [s]: what :meth:`Reference.sample` returns.

    Flat outputs (always given): position ζ, velocity, acceleration (3,) inertial [m, m/s, m/s²];
    yaw ψ [rad] (continuous, not wrapped). Their higher derivatives: jerk, snap (3,) [m/s³, m/s⁴],
    yaw_rate [rad/s], yaw_acc [rad/s²] (zero unless the reference gives them). From flatness
    (thesis (4.46); ``None`` where a reference does not give them): quaternion (4,) [w, x, y, z],
    body_rate Ω (3,) [rad/s], body_acc Ω̇ (3,) [rad/s²], thrust u_r (4,) rotor thrusts [N].

    The positional order (position, velocity, acceleration, yaw) is the one the flat-output
    references (``controllers.base.HoverReference``) have always used.
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: float
    t: float = 0.0
    jerk: np.ndarray = field(default_factory=_zeros3)
    snap: np.ndarray = field(default_factory=_zeros3)
    yaw_rate: float = 0.0
    yaw_acc: float = 0.0
    quaternion: np.ndarray | None = None
    body_rate: np.ndarray | None = None
    body_acc: np.ndarray | None = None
    thrust: np.ndarray | None = None

    @property
    def state(self) -> np.ndarray:
        """``[ζ, v, q, Ω]``, shape (13,) (the NMPC's state layout, thesis (40))."""
        if self.quaternion is None or self.body_rate is None:
            raise TestbedError(
                "this reference point has no attitude or body rate: use a flatness reference "
                "(testbed.harness.references.Reference) where the NMPC state is needed"
            )
        return np.concatenate([self.position, self.velocity, self.quaternion, self.body_rate])

    @property
    def input(self) -> np.ndarray:
        """Rotor thrusts u_r, shape (4,) [N]."""
        if self.thrust is None:
            raise TestbedError(
                "this reference point has no rotor thrusts: use a flatness reference "
                "(testbed.harness.references.Reference) where the NMPC input is needed"
            )
        return np.array(self.thrust, dtype=float)


def __getattr__(name: str) -> Any:
    """``testbed.core.types.Plant``: the protocol now lives in :mod:`testbed.core.protocols`
    (resolved on first use, so the two modules do not import each other at load time)."""
    if name == "Plant":
        import importlib

        return importlib.import_module("testbed.core.protocols").Plant
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
