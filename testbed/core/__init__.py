"""The shared layer: what both the harness (plants, sensors, loop) and the controllers stand on.

Types that cross the plant/controller boundary (:mod:`.types`), the contracts between the layers
(:mod:`.protocols`: Plant, Controller, Reference, Scenario), rotations, the vehicles' parameter
dataclasses and their casadi equations written once (:mod:`.quadrotor_params`,
:mod:`.quadrotor_model`, :mod:`.wing_params`, :mod:`.wing_model`), sample-timing helpers, the
progress bar and the ``module:attr`` specs (:mod:`.specs`). Nothing here imports mujoco, the
harness or a controller.
"""

from testbed.core.protocols import Controller, HorizonReference, Plant, Reference, Scenario
from testbed.core.types import (
    Command,
    ExitStatus,
    Measurement,
    ReferencePoint,
    SimulationEnded,
    StackedChannels,
    TestbedError,
    VehicleKind,
)

__all__ = [
    "Command",
    "Controller",
    "ExitStatus",
    "HorizonReference",
    "Measurement",
    "Plant",
    "Reference",
    "ReferencePoint",
    "StackedChannels",
    "Scenario",
    "SimulationEnded",
    "TestbedError",
    "VehicleKind",
]
