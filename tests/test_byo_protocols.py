"""The contracts in one place (issue 20, item 2): every built-in plant, controller, reference and
scenario satisfies its protocol in testbed.core.protocols; one ReferencePoint under every old
import path; both scenario classes give initial_state as a method; and a controller written
only against the protocol (below, nothing imported from controllers/) flies."""

from __future__ import annotations

import math

import numpy as np
import pytest

import controllers.base
import testbed.core.types
import testbed.harness.references
import testbed.harness.references.reference
from testbed.app.controller_registry import controller_names, controller_vehicle, make_controller
from testbed.core import (
    Command,
    Controller,
    HorizonReference,
    Measurement,
    Plant,
    Reference,
    ReferencePoint,
    Scenario,
    TestbedError,
    VehicleKind,
)
from testbed.core.protocols import missing_members
from testbed.core.rotations import quat_to_matrix
from testbed.harness.faults import RotorThrustFault
from testbed.harness.references import ellipse_reference, load_reference
from testbed.harness.runner import run_scenario
from testbed.harness.scenarios import all_scenarios, get_scenario, hover_reference
from testbed.harness.scenarios.overrides import apply_overrides

GRAVITY = 9.81  # m/s²


class UserHoverPD:
    """What a newcomer writes from docs/EXTENDING.md: a PD on position with a tilt-to-thrust
    attitude PD, from the four measured channels and the reference point only."""

    name = "user-pd"
    period = 0.004  # s: 250 Hz, a whole number of 1 ms physics steps

    def __init__(self, params) -> None:
        self.mass, self.inertia = params.mass, params.inertia_matrix
        self.mix = np.linalg.inv(params.G1)  # [T; τ] = G1 u (thesis (4.7))
        self.lo, self.hi, self.ct = params.thrust_min, params.thrust_max, params.thrust_coeff
        self.resets = 0

    def reset(self, *, t0: float, measurement: Measurement, reference: Reference) -> None:
        self.resets += 1

    def compute(self, t: float, measurement: Measurement, reference: Reference) -> Command:
        ref: ReferencePoint = reference.sample(t)
        p, v, w = measurement["position"], measurement["velocity"], measurement["gyro"]
        rot = quat_to_matrix(measurement["attitude"])
        f = self.mass * (ref.acceleration + 6.0 * (ref.position - p) + 4.0 * (ref.velocity - v) + [0, 0, GRAVITY])
        z_d = f / np.linalg.norm(f)
        x_c = np.array([math.cos(ref.yaw), math.sin(ref.yaw), 0.0])
        y_d = np.cross(z_d, x_c) / np.linalg.norm(np.cross(z_d, x_c))
        rot_d = np.column_stack([np.cross(y_d, z_d), y_d, z_d])
        e = rot_d.T @ rot - rot.T @ rot_d
        e_rot = 0.5 * np.array([e[2, 1], e[0, 2], e[1, 0]])
        torque = self.inertia @ (-np.array([120.0, 120.0, 30.0]) * e_rot - np.array([18.0, 18.0, 8.0]) * w)
        thrusts = np.clip(self.mix @ np.concatenate([[f @ rot[:, 2]], torque]), self.lo, self.hi)
        return Command(np.sqrt(thrusts / self.ct))


def test_a_controller_written_against_the_protocol_flies_a_short_scenario():
    scenario = get_scenario("hover_offset").with_(duration=2.5)  # starts 1 m off in x
    controller = UserHoverPD(scenario.controller_params)
    assert isinstance(controller, Controller) and not missing_members(controller, Controller)
    result = run_scenario(scenario, controller, plant="mujoco")
    assert result.finished and controller.resets == 1
    error = np.linalg.norm(result.series["state"][:, :3] - hover_reference().sample(0.0).position, axis=1)
    assert error[0] == pytest.approx(1.0, abs=1e-9)
    assert error[-1] < 0.1 * error[0]  # a PD with ω_n ≈ 2.4 rad/s closes 90 % of the gap in 2.5 s


def _plants():
    hover, wing = get_scenario("hover_offset"), get_scenario("wing_lco_12")
    chain = apply_overrides(get_scenario("hover_slung_load"), [("plant.slung_load.cable", "chain")])
    faulty = hover.with_(faults=(RotorThrustFault(rotor=1, fraction=0.5, onset=1.0),))
    for scenario, kinds in ((hover, ("mujoco", "analytic")), (wing, ("mujoco", "analytic")), (chain, ("mujoco",))):
        for kind in kinds:
            yield scenario, kind
    yield faulty, "mujoco"  # FaultyMujocoQuadrotor (actuator faults are MuJoCo-only)


PLANT_IDS = ["quad-mujoco", "quad-analytic", "wing-mujoco", "wing-analytic", "chain", "faulty"]


@pytest.mark.parametrize("scenario, kind", list(_plants()), ids=PLANT_IDS)
def test_every_builtin_plant_satisfies_the_plant_protocol(scenario, kind):
    plant, _suite, _reference, x0 = scenario.build(kind)
    try:
        assert isinstance(plant, Plant), missing_members(plant, Plant)
        assert plant.name == kind
        np.testing.assert_array_equal(x0, scenario.initial_state(_reference))
    finally:
        plant.close()


def test_every_builtin_controller_satisfies_the_controller_protocol():
    quad, wing = get_scenario("hover_offset"), get_scenario("wing_lco_12")
    names = list(controller_names())
    assert {"pd", "nmpc", "loosely-coupled", "tightly-coupled", "wing-nmpc", "wing-tightly-coupled"} <= set(names)
    for name in names:
        controller = make_controller(name, wing if controller_vehicle(name) is VehicleKind.WING else quad)
        assert isinstance(controller, Controller), (name, missing_members(controller, Controller))
        assert controller.period > 0


def test_every_builtin_reference_satisfies_its_protocol():
    for ref in (load_reference("race1"), ellipse_reference("ellipse_h_n1_v5_a10"), hover_reference()):
        assert isinstance(ref, HorizonReference), missing_members(ref, HorizonReference)
        x_ref, u_ref = ref.horizon(0.0, 0.05, 10)
        assert x_ref.shape == (11, 13) and u_ref.shape == (10, 4)
        point = ref.sample(0.3)
        assert isinstance(point, ReferencePoint) and point.state.shape == (13,) and point.input.shape == (4,)
    hover = controllers.base.HoverReference(yaw=math.pi / 2)
    assert isinstance(hover, Reference) and not isinstance(hover, HorizonReference)
    point = hover.sample(1.0)
    # a level attitude at ψ = 90 deg: the body x axis along the inertial y axis
    np.testing.assert_allclose(quat_to_matrix(point.quaternion)[:, 0], [0.0, 1.0, 0.0], atol=1e-12)
    with pytest.raises(TestbedError, match="no rotor thrusts"):
        _ = point.input


def test_one_reference_point_under_every_old_import_path():
    assert (
        ReferencePoint
        is controllers.base.ReferencePoint
        is testbed.harness.references.ReferencePoint
        is testbed.harness.references.reference.ReferencePoint
        is testbed.core.types.ReferencePoint
    )
    assert testbed.core.types.Plant is Plant and controllers.base.Controller is Controller
    assert controllers.base.TrajectoryReference is Reference
    # the harness' fields by keyword, the flat-output references' four by position: the same class
    flat = ReferencePoint(np.zeros(3), np.ones(3), np.zeros(3), 0.5)
    assert flat.t == 0.0 and flat.quaternion is None and flat.yaw_rate == 0.0
    full = load_reference("race1").sample(2.0)
    assert full.t == 2.0 and full.thrust.shape == (4,)


def test_every_builtin_scenario_satisfies_the_scenario_protocol():
    scenarios = all_scenarios()
    # every family: Table VIII's 76 ellipses, the tracks with and without the load, the hovers,
    # the take-off, and the wing's four cases at both speeds
    families = {
        "ellipse_": 76,
        "race": 6,
        "hover_": 3,
        "takeoff": 1,
        "wing_": 8,
    }
    for prefix, count in families.items():
        assert sum(name.startswith(prefix) for name in scenarios) == count, prefix
    assert len(scenarios) == sum(families.values())
    for name, scenario in scenarios.items():
        assert isinstance(scenario, Scenario), (name, missing_members(scenario, Scenario))
    assert {s.kind for s in scenarios.values()} == {VehicleKind.QUADROTOR, VehicleKind.WING}


def test_the_wing_initial_state_is_a_method_like_the_quadrotors():
    wing = get_scenario("wing_lco_12")
    # the thesis' initial state [-0.02 m, 10 deg, 0, 0, 0] (§V-B)
    np.testing.assert_allclose(wing.initial_state(None), [-0.02, math.radians(10.0), 0.0, 0.0, 0.0])
    moved = wing.with_(start_state=(0.01, 0.0, 0.0, 0.0, 0.0))
    _plant, _suite, reference, x0 = moved.build("analytic")
    np.testing.assert_array_equal(x0, [0.01, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(x0, moved.initial_state(reference))
    assert moved.config()["initial_state"] == [0.01, 0.0, 0.0, 0.0, 0.0]
    with pytest.raises(TestbedError, match="start_state must be"):
        wing.with_(start_state=(0.0, 0.0))


def test_the_runner_refuses_what_is_not_a_controller_naming_what_it_lacks():
    class Half:
        name = "half"

        def compute(self, t, measurement, reference):
            return Command(np.zeros(4))

    with pytest.raises(TestbedError, match="lacks period, reset: see testbed.core.Controller") as err:
        run_scenario(get_scenario("hover_offset"), Half())
    assert "\n" not in str(err.value)
