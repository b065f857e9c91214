"""The thesis' Euler-angle reference (4.40)-(4.46) against the flatness reference (an
independent construction of the same outputs) and against what the one-argument arctangent
must give over the top of a vertical ellipse."""

import numpy as np
import pytest

from testbed.core import TestbedError
from testbed.core.quadrotor_params import GRAVITY
from testbed.harness.references.ellipses import ellipse_reference
from testbed.harness.references.euler_attitude import euler_to_state
from testbed.harness.scenarios import get_scenario
from testbed.harness.scenarios.overrides import apply_overrides


def _same_rotation(a, b) -> float:
    """Largest |q_a - ±q_b| over the samples (a quaternion and its negative are one rotation)."""
    return float(np.minimum(np.abs(a - b).max(1), np.abs(a + b).max(1)).max())


@pytest.mark.parametrize("name", ["ellipse_h_n2_v10_a20", "ellipse_h_n1_v20_a40", "ellipse_v_n5_v10_a10"])
def test_where_thrust_points_up_it_is_the_flatness_reference(name):
    flat = ellipse_reference(name, check=False)
    euler = ellipse_reference(name, check=False, attitude="euler")
    assert _same_rotation(flat.quaternion, euler.quaternion) < 1e-12
    np.testing.assert_allclose(euler.body_rate, flat.body_rate, atol=1e-12)
    # Ω̇ by central differences on the 2 ms grid: O(dt²) against flatness' analytic snap term
    scale = np.abs(flat.body_acc).max()
    assert np.abs(euler.body_acc - flat.body_acc).max() < 1e-4 * max(scale, 1.0)
    np.testing.assert_allclose(euler.thrust, flat.thrust, atol=1e-4)


def test_over_the_inverted_top_the_one_argument_arctangent_stays_upright():
    name = "ellipse_v_n1_v10_a20"  # a/n = 20 m/s² > g: the thrust must point down at the top
    flat = ellipse_reference(name, check=False)
    euler = ellipse_reference(name, check=False, attitude="euler")
    t_vec = flat.acceleration + GRAVITY * np.array([0.0, 0.0, 1.0])
    down = t_vec[:, 2] < 0
    assert 0 < down.sum() < down.size
    z_flat = np.stack([_z_axis(q) for q in flat.quaternion])
    z_euler = np.stack([_z_axis(q) for q in euler.quaternion])
    unit = t_vec / np.linalg.norm(t_vec, axis=1, keepdims=True)
    np.testing.assert_allclose(z_flat, unit, atol=1e-9)  # flatness: inverted, along a + g e3
    np.testing.assert_allclose(z_euler[down], -unit[down], atol=1e-9)  # (4.40): upright, along -(a + g e3)
    np.testing.assert_allclose(z_euler[~down], unit[~down], atol=1e-9)
    assert np.all(z_euler[:, 2] > 0)
    np.testing.assert_allclose(euler.body_rate, flat.body_rate, atol=1e-9)  # (4.43)-(4.45): the same rates


def _z_axis(q):
    w, x, y, z = q
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def test_bad_input_and_overrides_are_clear_errors():
    t = np.linspace(0, 1, 5)
    a = np.zeros((5, 3))
    a[:, 2] = -GRAVITY  # free fall: (4.40) divides by a_z + g = 0
    from testbed.core.quadrotor_params import QuadrotorParams

    with pytest.raises(TestbedError, match="a_z \\+ g = 0"):
        euler_to_state(
            t=t, acceleration=a, jerk=np.zeros((5, 3)), yaw=np.zeros(5), yaw_rate=np.zeros(5), params=QuadrotorParams()
        )
    with pytest.raises(TestbedError, match="attitude must be one of"):
        ellipse_reference("ellipse_v_n1_v10_a20", check=False, attitude="atan2")
    scenario = apply_overrides(get_scenario("ellipse_v_n1_v10_a20"), [("reference.attitude", "euler")])
    assert scenario.reference().metadata["attitude"] == "euler"
    with pytest.raises(TestbedError, match="applies to the Table VIII ellipses"):
        apply_overrides(get_scenario("race1"), [("reference.attitude", "euler")])
    with pytest.raises(TestbedError, match="use one of flatness, euler"):
        apply_overrides(get_scenario("ellipse_v_n1_v10_a20"), [("reference.attitude", "atan")])
