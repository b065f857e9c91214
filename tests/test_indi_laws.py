"""The INDI laws (controllers/indi/laws.py) against independent answers where the mutation run
found the fused-tick-versus-API comparison blind: that comparison composes the same laws on both
sides, so a wrong law agrees with itself there, and only an answer from outside catches it.

* Brent's root of the allocation's yaw row against scipy's ``brentq`` (the algorithm the law
  follows): the same root to the bit and the same iteration count on random demands, so a
  mutated step (interpolation, bisection, the tolerance, the bracket update) shows.
* The commanded attitude from a tilted heading, against its definition: body z along the
  thrust direction, reached from the heading by a rotation about an axis normal to both.
* The antiparallel shortest rotation of a vector with an x component (180 degrees, axis normal
  to it, unit quaternion).
* The tick's input checks, channel by channel, on both laws: a non-finite signal is refused
  before anything is computed or committed (the attitude-only law never reads the
  accelerometer into its command, so only the check stops a NaN there).
* The shapes the laws return (their docstrings').
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from controllers.allocation import AllocationConfig, RotorAllocator
from controllers.indi import TiltPrioritizedGains, laws, native
from controllers.indi.attitude import commanded_attitude, shortest_rotation
from testbed.core.quadrotor_params import ROTOR_SPIN_SIGNS, QuadrotorParams
from testbed.core.rotations import quat_from_axis_angle, quat_to_matrix

PARAMS = QuadrotorParams()
SPIN = ROTOR_SPIN_SIGNS.astype(float)


def test_brent_root_is_scipys_brentq_to_the_bit_with_its_iteration_count():
    alloc = RotorAllocator(PARAMS)
    rng = np.random.default_rng(5)
    checked = iterations = 0
    for _ in range(300):
        w_prev = rng.uniform(600.0, 1800.0, 4)
        target = np.array([rng.uniform(5.0, 30.0), *rng.normal(0.0, 0.3, 2), rng.normal(0.0, 0.05)])
        u_a, lo, hi = laws.thrust_line(target, alloc._G1_inv3, SPIN, PARAMS.thrust_min, PARAMS.thrust_max)
        if lo > hi:
            continue
        args = (u_a, SPIN, PARAMS.G1[3].copy(), alloc._K_yaw, PARAMS.thrust_coeff, target[3], w_prev)
        f_lo, f_hi = laws.yaw_mismatch(lo, *args), laws.yaw_mismatch(hi, *args)
        if not f_lo < 0.0 < f_hi:
            continue
        root, its = laws.brent_root(lo, hi, f_lo, f_hi, *args)
        expected, info = brentq(
            laws.yaw_mismatch,
            lo,
            hi,
            args=args,
            xtol=1e-14,
            rtol=4 * np.finfo(float).eps,
            full_output=True,
        )
        assert root == expected and its == info.iterations
        checked += 1
        iterations += its
    assert checked >= 200 and iterations / checked > 4  # real searches, not end points


@pytest.mark.parametrize("tilt_deg", [15.0, 60.0, 120.0])
def test_commanded_attitude_from_a_tilted_heading(tilt_deg):
    rng = np.random.default_rng(int(tilt_deg))
    for _ in range(20):
        heading = quat_from_axis_angle(rng.normal(size=3), math.radians(tilt_deg))
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        q_c = commanded_attitude(thrust_direction=direction, heading=heading)
        np.testing.assert_allclose(np.linalg.norm(q_c), 1.0, atol=1e-12)
        np.testing.assert_allclose(quat_to_matrix(q_c)[:, 2], direction, atol=1e-12)
        # q_c = q_rot ⊗ q_h with q_rot the smallest rotation from z(q_h) to the direction: its
        # axis is normal to both and its angle is the angle between them
        z_h = quat_to_matrix(heading)[:, 2]
        R_rot = quat_to_matrix(q_c) @ quat_to_matrix(heading).T
        angle = math.acos(np.clip((np.trace(R_rot) - 1.0) / 2.0, -1.0, 1.0))
        assert angle == pytest.approx(math.acos(np.clip(z_h @ direction, -1.0, 1.0)), abs=1e-9)
        axis = np.array([R_rot[2, 1] - R_rot[1, 2], R_rot[0, 2] - R_rot[2, 0], R_rot[1, 0] - R_rot[0, 1]])
        assert abs(axis @ z_h) < 1e-9 and abs(axis @ direction) < 1e-9


@pytest.mark.parametrize("a", [[0.6, 0.0, 0.8], [0.36, -0.48, 0.8], [1.0, 1e-9, 0.0]])
def test_antiparallel_shortest_rotation_of_vectors_with_an_x_component(a):
    a = np.array(a) / np.linalg.norm(a)
    q = shortest_rotation(3.0 * a, -0.5 * a)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
    assert abs(q[0]) < 1e-12  # 180 degrees
    assert abs(q[1:] @ a) < 1e-9  # about an axis normal to a
    np.testing.assert_allclose(quat_to_matrix(q) @ a, -a, atol=1e-9)


CHANNELS = {"specific_force": 0, "rate": 1, "rotor_speed": 2, "quat": 3, "thrusts": 0}


@pytest.mark.parametrize("tilt_law", [True, False], ids=["tightly-coupled", "loosely-coupled"])
@pytest.mark.parametrize("channel", sorted(CHANNELS))
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_the_tick_refuses_a_non_finite_input_before_committing_anything(tilt_law, channel, bad):
    gains = TiltPrioritizedGains() if tilt_law else None
    tick = native.NativeTick(native.parameters(PARAMS, dt=0.004, gains=gains, allocation=AllocationConfig()))
    inputs = dict(
        specific_force=np.array([0.1, -0.2, 9.8]),
        rate=np.array([0.1, 0.0, -0.1]),
        rotor_speed=np.full(4, PARAMS.hover_rotor_speed),
        quat=np.array([1.0, 0.0, 0.0, 0.0]),
        thrusts=np.full(4, PARAMS.mass * 9.81 / 4),
        setpoint_rate=np.zeros(3),
        setpoint_quat=np.array([1.0, 0.0, 0.0, 0.0]),
    )
    tick.seed(rotor_speed=inputs["rotor_speed"], rate=inputs["rate"], omega_prev=inputs["rotor_speed"])
    assert tick.step(**inputs) == native.OK  # the same sample, finite, is fine
    tick.seed(rotor_speed=inputs["rotor_speed"], rate=inputs["rate"], omega_prev=inputs["rotor_speed"])
    state, outputs = tick.state.copy(), tick.outputs.copy()
    inputs[channel] = inputs[channel].copy()
    inputs[channel][CHANNELS[channel]] = bad
    assert tick.step(**inputs) == native.INVALID
    np.testing.assert_array_equal(tick.state, state)
    np.testing.assert_array_equal(tick.outputs, outputs)


def test_the_laws_return_their_documented_shapes():
    q = np.array([0.9, 0.1, -0.2, 0.3])
    v = np.array([0.3, -0.4, 0.5])
    I = np.array(PARAMS.inertia, dtype=float)
    R = laws.rotation_matrix(q / np.linalg.norm(q))
    shapes = {
        "cross": (laws.cross(v, v[::-1].copy()), (3,)),
        "quat_multiply": (laws.quat_multiply(q, q), (4,)),
        "rotation_matrix": (R, (3, 3)),
        "matvec3": (laws.matvec3(R, v), (3,)),
        "matvec4": (laws.matvec4(PARAMS.G1, q), (4,)),
        "unit_quaternion": (laws.unit_quaternion(q), (4,)),
        "rotor_wrench": (laws.rotor_wrench(PARAMS.G1, PARAMS.G2[3], 1e-6, q, q, True), (4,)),
        "specific_force_to_acceleration": (laws.specific_force_to_acceleration(R, v), (3,)),
        "desired_acceleration": (laws.desired_acceleration(1.0, 10.0, R), (3,)),
        "force_disturbance": (laws.force_disturbance(1.0, R, v, 10.0), (3,)),
        "torque_disturbance": (laws.torque_disturbance(I, v, v, v), (3,)),
        "desired_rate_acceleration": (laws.desired_rate_acceleration(I, v, v), (3,)),
        "torque_command": (laws.torque_command(I, v, v, v), (3,)),
        "shortest_rotation": (laws.shortest_rotation(v, v[::-1].copy()), (4,)),
        "attitude_error": (laws.attitude_error(q, q[::-1].copy()), (4,)),
        "predicted_wrench": (laws.predicted_wrench(q, q, PARAMS.G1, q, 1e-6), (4,)),
    }
    for name, (value, shape) in shapes.items():
        assert np.shape(value) == shape, name
    vector, _, direction = laws.thrust_vector(1.0, 10.0, R, v, 9.0)
    assert vector.shape == direction.shape == (3,)
    reduced, yaw, *_ = laws.decompose_attitude_error(q)
    assert reduced.shape == yaw.shape == (4,)
    assert laws.torque_residue(I, v, v, v) == pytest.approx(np.linalg.norm(v / I))
    assert laws.input_residue(q, 2 * q) == pytest.approx(np.linalg.norm(q))


@pytest.mark.parametrize("beyond", [-0.02, 0.02])
def test_a_yaw_demand_just_outside_the_attainable_range_is_not_taken_as_exact(beyond):
    """The exact path holds only where the yaw row changes sign over the λ interval: a yaw
    demand just below its smallest (or above its largest) attainable value, by 0.02 N m, is
    refused there, and the allocator goes to its saturated path."""
    alloc = RotorAllocator(PARAMS)
    rng = np.random.default_rng(8)
    checked = 0
    for _ in range(40):
        w_prev = rng.uniform(800.0, 1600.0, 4)
        target = np.array([rng.uniform(10.0, 25.0), *rng.normal(0.0, 0.3, 2), 0.0])
        u_a, lo, hi = laws.thrust_line(target, alloc._G1_inv3, SPIN, PARAMS.thrust_min, PARAMS.thrust_max)
        if lo > hi:
            continue
        end = lo if beyond < 0 else hi
        target[3] = laws.yaw_mismatch(
            end, u_a, SPIN, PARAMS.G1[3].copy(), alloc._K_yaw, PARAMS.thrust_coeff, 0.0, w_prev
        )
        target[3] += beyond
        solved, *_ = laws.allocate_exact(
            target, w_prev, alloc._G1_inv3, PARAMS.G1[3].copy(), alloc._K_yaw, SPIN, PARAMS.thrust_coeff,
            PARAMS.thrust_min, PARAMS.thrust_max, PARAMS.rotor_speed_min, PARAMS.rotor_speed_max,
        )  # fmt: skip
        assert not solved
        result = alloc.allocate(thrust=target[0], torque=target[1:], omega_prev=w_prev)
        assert result.info["path"] == "bounded"
        checked += 1
    assert checked >= 20


@pytest.mark.parametrize("tilt_law", [True, False], ids=["tightly-coupled", "loosely-coupled"])
def test_the_tick_outputs_by_their_definitions(tilt_law):
    """Each output slot of the fused tick against its definition, computed here with numpy: the
    NMPC wrench G1 u_0, the allocation's predicted wrench of the ω it wrote, c_t ω², the root
    finder's iterations as the allocator reports them, the trigger flag (0 for the attitude-only
    law), and the state it commits."""
    gains = TiltPrioritizedGains() if tilt_law else None
    config = AllocationConfig()
    tick = native.NativeTick(native.parameters(PARAMS, dt=0.004, gains=gains, allocation=config))
    rng = np.random.default_rng(21)
    Y = native.Y
    for _ in range(30):
        w_prev = PARAMS.hover_rotor_speed + rng.normal(0.0, 30.0, 4)
        rotor = PARAMS.hover_rotor_speed + rng.normal(0.0, 30.0, 4)
        rate = rng.normal(0.0, 0.3, 3)
        u0 = PARAMS.mass * 9.81 / 4 + rng.normal(0.0, 0.1, 4)
        tick.seed(rotor_speed=rotor, rate=rate, omega_prev=w_prev)
        code = tick.step(
            specific_force=np.array([0.0, 0.0, 9.81]) + rng.normal(0.0, 0.2, 3),
            rate=rate,
            rotor_speed=rotor,
            quat=np.array([1.0, 0.0, 0.0, 0.0]),
            thrusts=u0,
            setpoint_rate=np.zeros(3),
            setpoint_quat=np.array([1.0, 0.0, 0.0, 0.0]),
        )
        assert code == native.OK
        y = tick.outputs
        np.testing.assert_allclose(y[Y["thrust_nmpc"]], PARAMS.G1[0] @ u0, rtol=1e-14)
        np.testing.assert_allclose(y[Y["torque_nmpc"]], PARAMS.G1[1:] @ u0, rtol=1e-12, atol=1e-15)
        omega = y[Y["omega"]]
        wrench = PARAMS.G1 @ (PARAMS.thrust_coeff * omega**2) + PARAMS.G2 @ (omega - w_prev) / config.dt
        np.testing.assert_allclose(y[Y["wrench"]], wrench, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(y[Y["thrusts"]], PARAMS.thrust_coeff * omega**2, rtol=1e-15)
        np.testing.assert_allclose(y[Y["wrench"]], np.r_[y[Y["thrust"]], y[Y["torque"]]], atol=1e-9)  # exact path
        allocated = RotorAllocator(PARAMS, config).allocate(
            thrust=y[Y["thrust"]], torque=y[Y["torque"]], omega_prev=w_prev
        )
        np.testing.assert_array_equal(allocated.omega, omega)
        assert y[Y["iter"]] == allocated.info["iterations"]
        assert y[Y["triggered"]] in ((0.0, 1.0) if tilt_law else (0.0,))
        np.testing.assert_array_equal(tick.state[native.S_CMD], omega)
        np.testing.assert_array_equal(tick.state[native.S_W], rotor)
        np.testing.assert_array_equal(tick.state[native.S_G], rate)
        assert tick.state[native.S_HAVE_W] == tick.state[native.S_HAVE_G] == 1.0


def test_a_non_finite_previous_command_is_refused_before_committing_anything():
    tick = native.NativeTick(native.parameters(PARAMS, dt=0.004, gains=None, allocation=AllocationConfig()))
    hover = np.full(4, PARAMS.hover_rotor_speed)
    tick.seed(rotor_speed=hover, rate=np.zeros(3), omega_prev=np.array([np.nan, *hover[1:]]))
    state = tick.state.copy()
    code = tick.step(
        specific_force=np.array([0.0, 0.0, 9.81]),
        rate=np.zeros(3),
        rotor_speed=hover,
        quat=np.array([1.0, 0.0, 0.0, 0.0]),
        thrusts=np.full(4, PARAMS.mass * 9.81 / 4),
        setpoint_rate=np.zeros(3),
        setpoint_quat=np.array([1.0, 0.0, 0.0, 0.0]),
    )
    assert code == native.INVALID
    np.testing.assert_array_equal(tick.state, state)


def test_the_plan_setpoint_is_numpys_interpolation_and_unit_attitude_to_the_bit():
    """``(1 - s) x_0 + s x_1`` and ``q / sqrt(q . q)`` in numpy, the NMPC stage's setpoint before it
    was a law: the same bits at interior fractions and at both ends; a degenerate attitude is NaN."""
    rng = np.random.default_rng(8)
    for s in (0.0, 0.08, 0.16, 0.5, 1.0):
        x0, x1 = rng.normal(size=13), rng.normal(size=13)
        x = (1 - s) * x0 + s * x1
        rate, quat = laws.plan_setpoint(x0, x1, s)
        np.testing.assert_array_equal(rate, x[10:13])
        np.testing.assert_array_equal(quat, x[6:10] / math.sqrt(x[6:10].dot(x[6:10])))
    zero = np.zeros(13)
    assert np.isnan(laws.plan_setpoint(zero, zero, 0.3)[1]).all()
