"""The MuJoCo quadrotor's step checks (testbed/harness/plants/quadrotor_checks.py), the laws the
plant's Python step and the loop's compiled segment share: known answers at every edge, and the
plant's errors for each verdict. Which wrong check each catches: a strict bound made loose (or the
other way), a NaN let through, the tolerance's scale, a limit compared against the wrong component,
the floor or the payload ignored, the warnings' sum, the verdicts' order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from testbed.core import ExitStatus, SimulationEnded
from testbed.harness.plants import quadrotor_checks as checks

LO, HI = 100.0, 1000.0
TOL = 1e-9 * HI


@pytest.mark.parametrize(
    "w, status",
    [
        ([LO, HI, 500.0, 500.0], checks.COMMAND_OK),  # on both bounds
        ([LO - 0.5 * TOL, 500.0, 500.0, 500.0], checks.COMMAND_CLIPPED),
        ([500.0, 500.0, 500.0, HI + 0.5 * TOL], checks.COMMAND_CLIPPED),
        ([LO - TOL, 500.0, 500.0, 500.0], checks.COMMAND_CLIPPED),  # exactly the tolerance: clipped
        ([LO - 2 * TOL, 500.0, 500.0, 500.0], checks.COMMAND_REFUSED),
        ([500.0, 500.0, HI + 2 * TOL, 500.0], checks.COMMAND_REFUSED),
        ([500.0, math.nan, 500.0, 500.0], checks.COMMAND_REFUSED),
        ([500.0, 500.0, math.inf, 500.0], checks.COMMAND_REFUSED),
        ([500.0, 500.0, 500.0, -math.inf], checks.COMMAND_REFUSED),
        ([1e308, 1e308, 1e308, 1e308], checks.COMMAND_REFUSED),  # the sum overflows
        ([500.0, 500.0, 500.0, HI + TOL], checks.COMMAND_CLIPPED),  # exactly the tolerance above
    ],
)
def test_rotor_command_status(w, status):
    assert checks.rotor_command_status(np.array(w), LO, HI) == status


@pytest.mark.parametrize("at", range(4))
@pytest.mark.parametrize(
    "bad, status",
    [
        (math.nan, checks.COMMAND_REFUSED),
        (-math.inf, checks.COMMAND_REFUSED),
        (LO - 2 * TOL, checks.COMMAND_REFUSED),
        (HI + 2 * TOL, checks.COMMAND_REFUSED),
        (LO - 0.5 * TOL, checks.COMMAND_CLIPPED),
        (HI + 0.5 * TOL, checks.COMMAND_CLIPPED),
    ],
)
def test_every_rotor_is_checked(at, bad, status):
    w = np.full(4, 500.0)
    w[at] = bad
    assert checks.rotor_command_status(w, LO, HI) == status


def test_clip_rotor_command_is_numpys_clip():
    w = np.array([LO - 1e-8, HI + 1e-8, 300.0, LO])
    out = np.empty(4)
    checks.clip_rotor_command(w, LO, HI, out)
    np.testing.assert_array_equal(out, np.clip(w, LO, HI))


def _status(qvel=(0.0,) * 6, z=1.0, load_z=math.nan, floor=0.0, warnings=(0, 0), seen=0):
    counts = np.array(warnings, np.int32)
    return checks.state_status(np.array(qvel, float), z, load_z, floor, 200.0, 500.0, counts, seen)


@pytest.mark.parametrize(
    "kwargs, status",
    [
        ({}, checks.STATE_OK),
        ({"qvel": (199.99, 0, 0, 0, 0, 0)}, checks.STATE_OK),
        ({"qvel": (200.0, 0, 0, 0, 0, 0)}, checks.STATE_BAD_MOTION),  # at the limit: not below it
        ({"qvel": (0, 120.0, 160.0, 0, 0, 0)}, checks.STATE_BAD_MOTION),  # |v| = 200 from two components
        ({"qvel": (0, 0, 0, 0, 0, 499.0)}, checks.STATE_OK),
        ({"qvel": (0, 0, 0, 300.0, 400.0, 0)}, checks.STATE_BAD_MOTION),  # |Ω| = 500
        ({"qvel": (0, 0, math.nan, 0, 0, 0)}, checks.STATE_BAD_MOTION),
        ({"qvel": (0, 0, 0, 0, math.nan, 0)}, checks.STATE_BAD_MOTION),
        ({"z": -1e-9}, checks.STATE_FLOOR),
        ({"z": 0.0}, checks.STATE_OK),  # on the floor is not below it
        ({"z": -5.0, "floor": math.nan}, checks.STATE_OK),  # no floor
        ({"load_z": -0.01}, checks.STATE_FLOOR),
        ({"load_z": 0.5}, checks.STATE_OK),
        ({"load_z": 0.0}, checks.STATE_OK),  # the payload on the floor is not below it
        ({"warnings": (0, 2), "seen": 1}, checks.STATE_WARNING),
        ({"warnings": (1, 1), "seen": 2}, checks.STATE_OK),
        ({"qvel": (250.0, 0, 0, 0, 0, 0), "z": -1.0, "warnings": (3, 0)}, checks.STATE_BAD_MOTION),  # the order
        ({"z": -1.0, "warnings": (3, 0)}, checks.STATE_FLOOR),
    ],
)
def test_state_status(kwargs, status):
    assert _status(**kwargs) == status


@pytest.mark.parametrize("at", range(6))
def test_every_velocity_component_is_checked(at):
    """Each component alone at its limit (200 m/s for v, 500 rad/s for Ω) fails; just below, passes."""
    limit = 200.0 if at < 3 else 500.0
    for value, status in ((limit, checks.STATE_BAD_MOTION), (0.999 * limit, checks.STATE_OK)):
        qvel = np.zeros(6)
        qvel[at] = value
        assert _status(qvel=qvel) == status


@pytest.mark.parametrize(
    "change, status, words",
    [
        (lambda x: x.__setitem__(3, 250.0), ExitStatus.DIVERGED, "speed or body rate"),
        (lambda x: x.__setitem__(12, 600.0), ExitStatus.DIVERGED, "speed or body rate"),
        (lambda x: x.__setitem__(4, math.nan), ExitStatus.NAN, "non-finite"),
        (lambda x: x.__setitem__(2, -0.5), ExitStatus.CRASHED, "vehicle reached the floor"),
    ],
)
def test_the_plant_names_what_its_check_found(change, status, words):
    from testbed.harness.plants.quadrotor_mujoco import MujocoQuadrotor

    plant = MujocoQuadrotor()
    x = plant.hover_state()
    change(x)
    plant.set_state(x)
    with pytest.raises(SimulationEnded, match=words) as end:
        plant._check(plant.data)
    assert end.value.status is status
