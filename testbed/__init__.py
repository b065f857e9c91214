"""MuJoCo testbed for robust NMPC tightly coupled with INDI on underactuated vehicles.

Import packages: ``testbed`` (plants, sensors, loop, results, scenarios, CLI) and
``controllers`` (everything that turns measurements into actuator commands).
"""
from testbed.core import ExitStatus, SimulationEnded, TestbedError

__all__ = ["ExitStatus", "SimulationEnded", "TestbedError"]
__version__ = "0.1.0"
