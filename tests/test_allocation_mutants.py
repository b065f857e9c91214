"""The allocation (56) against independent answers, path by path (what the mutation run left).

* The bounded least squares ``_box_lsq`` against brute force over all 3⁴ active sets, for every
  active-set guess (the guess may only make it faster, never change the answer).
* The saturated path against a reference written from the module's documentation with scipy's
  BVLS: the convex surrogate (G2 linearised at the previous command), the cheaper start, the
  Gauss-Newton steps with their backtracking line search and stopping rule.
* The exact path at the ends of its λ interval (a demand on the edge of the attainable set).
* The outputs: ``thrusts = c_t ω²``, the saturation flags, the info fields; the hold policy
  when the remembered command is itself unusable; input shapes; ``reset`` clipping.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from controllers.allocation import AllocationConfig, RotorAllocator
from controllers.indi import laws
from testbed.core.quadrotor_params import ROTOR_SPIN_SIGNS, QuadrotorParams

PARAMS = QuadrotorParams()
W_MAX = PARAMS.rotor_speed_max
CT = PARAMS.thrust_coeff
NO_G2 = AllocationConfig(rotor_acceleration_term=False)


# --------------------------------------------------------------------------- bounded least squares
def _brute_box_lsq(A, y, lo, hi):
    """min ||A x - y|| on [lo, hi] by enumerating the 81 active sets (A square, full rank: the
    convex problem has one minimiser); -> (x, active set)."""
    best = None
    for act in itertools.product((-1, 0, 1), repeat=4):
        act = np.array(act)
        x = np.where(act < 0, lo, np.where(act > 0, hi, 0.0))
        free = act == 0
        if free.any():
            x[free] = np.linalg.lstsq(A[:, free], y - A[:, ~free] @ x[~free], rcond=None)[0]
        if np.any(x < lo - 1e-12) or np.any(x > hi + 1e-12):
            continue
        cost = float(np.sum((A @ x - y) ** 2))
        if best is None or cost < best[0] - 1e-12 * (1.0 + cost):
            best = (cost, x, act)
    return best[1], best[2]


def _problems():
    rng = np.random.default_rng(0)
    lo, hi = np.zeros(4), np.full(4, 8.5)
    out = []
    for _ in range(4):  # random matrices, mostly saturated optima
        out.append((rng.normal(size=(4, 4)), rng.normal(size=4) * 20.0, lo, hi))
    # the allocation's own matrices: the weighted Jacobian at a saturated point, rotor-speed box
    alloc = RotorAllocator(PARAMS)
    S = np.sqrt(np.asarray(alloc.config.weights))
    omega = np.array([2300.0, 400.0, 1800.0, 900.0])
    A = S[:, None] * alloc._jacobian(omega)
    for y in (S * np.array([40.0, 0.8, -0.5, 0.3]), S * (PARAMS.G1 @ (CT * omega**2))):
        out.append((A, y + A @ omega - S * (PARAMS.G1 @ (CT * omega**2)), np.zeros(4), np.full(4, W_MAX)))
    # an interior optimum: every variable free
    A = rng.normal(size=(4, 4))
    out.append((A, A @ np.array([1.0, 2.0, 3.0, 4.0]), lo, hi))
    # a box whose lower bounds are not 0 (a vehicle with thrust_min > 0)
    out.append((rng.normal(size=(4, 4)), rng.normal(size=4) * 20.0, np.full(4, 0.5), np.full(4, 8.5)))
    return out


@pytest.mark.parametrize("case", range(8))
def test_box_lsq_finds_the_brute_force_optimum_from_any_active_set_guess(case):
    A, y, lo, hi = _problems()[case]
    x_ref, act_ref = _brute_box_lsq(A, y, lo, hi)
    alloc = RotorAllocator(PARAMS)
    scale = 1e-9 * (1.0 + np.max(np.abs(x_ref)))
    for guess in [None, *(np.array(g) for g in itertools.product((-1, 0, 1), repeat=4))]:
        x, active = alloc._box_lsq(A, y, guess, lo, hi)
        np.testing.assert_allclose(x, x_ref, rtol=0, atol=scale, err_msg=f"guess {guess}")
        np.testing.assert_array_equal(active, act_ref, err_msg=f"guess {guess}")  # the next step's guess
    if case == 6:
        assert not act_ref.any()


# --------------------------------------------------------------------------- saturated path
def _reference_bounded(alloc: RotorAllocator, target, w_prev):
    """(56)'s saturated path from the module docstring, with scipy's BVLS for each bounded
    linear least-squares problem; -> (ω, Gauss-Newton iterations)."""
    cfg = alloc.config
    S = np.sqrt(np.asarray(cfg.weights, float))
    K = PARAMS.G2 / cfg.dt if cfg.rotor_acceleration_term else np.zeros((4, 4))
    w_lo, w_hi = PARAMS.rotor_speed_min, W_MAX
    floor = cfg.linearisation_floor * w_hi

    def residual(w):
        return target - PARAMS.G1 @ (CT * w * w) - K @ (w - w_prev)

    def cost(w):
        return float(np.sum((S * residual(w)) ** 2))

    def bvls(A, y, lo, hi):
        return np.clip(lsq_linear(A, y, bounds=(lo, hi), method="bvls", tol=1e-14).x, lo, hi)

    # surrogate: ω ≈ ω_p + (u - u_p) / (2 c_t ω_p) at ω_p = clip(ω_prev), a linear model in u
    w_p = np.clip(w_prev, w_lo, w_hi)
    u_p = CT * w_p**2
    dw_du = 1.0 / (2.0 * CT * np.maximum(w_p, floor))
    # wrench(u) ≈ G1 u + K (ω_p - ω_prev) + K diag(dw_du) (u - u_p)
    A = PARAMS.G1 + K * dw_du[None, :]
    y = target - K @ (w_p - w_prev) + (K * dw_du[None, :]) @ u_p
    u = bvls(S[:, None] * A, S * y, np.full(4, PARAMS.thrust_min), np.full(4, PARAMS.thrust_max))
    candidates = [np.sqrt(u / CT), w_p]
    omega = min(candidates, key=cost)  # the cheaper start (the surrogate on a tie)
    if not np.any(K):
        return omega, 0
    c = cost(omega)
    it = 0
    for it in range(1, cfg.max_gauss_newton_iterations + 1):  # noqa: B007
        J = PARAMS.G1 * (2.0 * CT * np.maximum(omega, floor))[None, :] + K
        w_gn = bvls(S[:, None] * J, S * (residual(omega) + J @ omega), np.full(4, w_lo), np.full(4, w_hi))
        alpha, c_new, w_new = 1.0, np.inf, omega
        while alpha >= 1e-2:
            w_new = omega + alpha * (w_gn - omega)
            c_new = cost(w_new)
            if c_new <= c:
                break
            alpha *= 0.5
        if c_new > c:
            break
        step = np.max(np.abs(w_new - omega))
        omega, c = w_new, c_new
        if step < cfg.speed_tolerance:
            break
    return omega, it


def _saturated_cases():
    rng = np.random.default_rng(11)
    cases = []
    for _ in range(12):
        w_prev = rng.uniform(500.0, 2200.0, 4)
        target = np.concatenate([[rng.uniform(20.0, 45.0)], rng.normal(0.0, 0.6, 3)])
        cases.append((target, w_prev))
    # previous commands outside the box (an explicit omega_prev is not clipped)
    cases.append((np.array([30.0, 0.5, -0.4, 0.3]), np.array([2500.0, -50.0, 1200.0, 2400.0])))
    cases.append((np.array([5.0, -0.6, 0.5, -0.2]), np.array([-20.0, 300.0, 2600.0, 100.0])))
    # two where the previous command (clipped) costs less than the surrogate: the start is ω_prev
    cases.append((np.array([2.213, 0.571, -0.056, -0.841]), np.array([-52.3, 31.1, 1225.8, -156.4])))
    cases.append((np.array([12.849, 0.535, 0.68, 1.158]), np.array([160.4, 686.0, 2423.3, 1390.0])))
    return cases


@pytest.mark.parametrize(
    "config",
    [
        AllocationConfig(),
        NO_G2,
        AllocationConfig(max_gauss_newton_iterations=1),
        AllocationConfig(max_gauss_newton_iterations=2),
        AllocationConfig(linearisation_floor=0.3),
    ],
    ids=["default", "no_G2", "one_step", "two_steps", "floor_0.3"],
)
def test_saturated_path_matches_the_reference_step_by_step(config):
    alloc = RotorAllocator(PARAMS, config)
    bounded = 0
    for target, w_prev in _saturated_cases():
        result = alloc.allocate(thrust=target[0], torque=target[1:], omega_prev=w_prev)
        if result.info["path"] != "bounded":
            continue
        bounded += 1
        omega_ref, iterations_ref = _reference_bounded(alloc, target, w_prev)
        np.testing.assert_allclose(result.omega, omega_ref, rtol=1e-9, atol=1e-9)
        assert result.info["iterations"] == iterations_ref
    assert bounded >= 10


def test_gauss_newton_stops_on_the_step_tolerance_before_its_iteration_limit():
    alloc = RotorAllocator(PARAMS)
    counts = []
    for target, w_prev in _saturated_cases():
        result = alloc.allocate(thrust=target[0], torque=target[1:], omega_prev=w_prev)
        if result.info["path"] == "bounded":
            counts.append(result.info["iterations"])
    assert min(counts) >= 1 and max(counts) < alloc.config.max_gauss_newton_iterations


def test_without_g2_the_saturated_path_is_the_global_optimum_in_thrust_space():
    """G2 off: (56) is a convex least-squares problem in the thrusts u = c_t ω², solved once
    (no Gauss-Newton iteration); its optimum is the brute-force one over the 81 active sets."""
    alloc = RotorAllocator(PARAMS, NO_G2)
    S = np.sqrt(np.asarray(NO_G2.weights))
    for target in (np.array([PARAMS.mass * 9.81, 0.15, -0.1, 0.25]), np.array([40.0, 0.3, 0.3, 0.1])):
        result = alloc.allocate(thrust=target[0], torque=target[1:])
        assert result.info["path"] == "bounded" and result.info["iterations"] == 0
        u_ref, _ = _brute_box_lsq(S[:, None] * PARAMS.G1, S * target, np.zeros(4), np.full(4, PARAMS.thrust_max))
        np.testing.assert_allclose(result.thrusts, u_ref, rtol=1e-9, atol=1e-12)


def test_jacobian_floors_the_rotor_speed_at_the_linearisation_floor():
    alloc = RotorAllocator(PARAMS)
    K = PARAMS.G2 / alloc.config.dt
    omega = np.array([0.0, 50.0, 1000.0, W_MAX])  # two below the floor 0.05 ω_max = 118.6 rad/s
    floored = np.array([0.05 * W_MAX, 0.05 * W_MAX, 1000.0, W_MAX])
    np.testing.assert_allclose(alloc._jacobian(omega), PARAMS.G1 * (2.0 * CT * floored) + K, rtol=1e-15)


# --------------------------------------------------------------------------- exact path, edges
@pytest.mark.parametrize("end", ["low", "high"])
def test_demand_on_the_edge_of_the_attainable_set_is_met_exactly(end):
    """The yaw demand set to the largest (smallest) yaw the rotors can give with T, τ_x, τ_y
    met: the root lies on an end of the λ interval, one rotor on a bound, zero residual, no
    root-finder iteration."""
    rng = np.random.default_rng(2)
    alloc = RotorAllocator(PARAMS)
    checked = 0
    for _ in range(10):
        w_prev = rng.uniform(800.0, 1600.0, 4)
        target = np.array([rng.uniform(10.0, 25.0), *rng.normal(0.0, 0.3, 2), 0.0])
        # the line u = u_a + λ s and its λ interval, checked against numpy from the docstring;
        # the yaw set with the law's own arithmetic, so the root is the interval's end to the bit
        spin = ROTOR_SPIN_SIGNS.astype(float)
        args = (alloc._G1_inv3, spin, PARAMS.thrust_min, PARAMS.thrust_max)
        u_a, lam_lo, lam_hi = laws.thrust_line(target, *args)
        ends = np.stack([spin * (PARAMS.thrust_min - u_a), spin * (PARAMS.thrust_max - u_a)])
        np.testing.assert_allclose(u_a, np.linalg.inv(PARAMS.G1)[:, :3] @ target[:3], rtol=1e-13, atol=1e-13)
        assert (lam_lo, lam_hi) == (np.max(ends.min(axis=0)), np.min(ends.max(axis=0)))
        if lam_lo > lam_hi:
            continue
        lam = lam_lo if end == "low" else lam_hi
        k_yaw = PARAMS.G2[3] / alloc.config.dt
        target[3] = laws.yaw_mismatch(lam, u_a, spin, PARAMS.G1[3].copy(), k_yaw, CT, 0.0, w_prev)
        result = alloc.allocate(thrust=target[0], torque=target[1:], omega_prev=w_prev)
        assert result.info["path"] == "exact" and result.info["iterations"] == 0
        assert np.all(np.isfinite(result.omega))
        assert result.info["residual_norm"] < 1e-12 * (1.0 + np.linalg.norm(target))
        np.testing.assert_allclose(
            PARAMS.G1 @ (CT * result.omega**2) + PARAMS.G2 @ (result.omega - w_prev) / alloc.config.dt,
            target,
            rtol=0,
            atol=1e-11,
        )
        assert result.info["n_saturated"] == 1
        checked += 1
    assert checked >= 5


# --------------------------------------------------------------------------- outputs
def test_result_fields_by_hand():
    alloc = RotorAllocator(PARAMS, NO_G2)
    omega_true = np.array([900.0, 1100.0, 1300.0, 1000.0])
    target = PARAMS.G1 @ (CT * omega_true**2)
    result = alloc.allocate(thrust=target[0], torque=target[1:])
    np.testing.assert_allclose(result.thrusts, CT * omega_true**2, rtol=1e-12)
    np.testing.assert_allclose(result.wrench, target, rtol=1e-12)
    info = result.info
    assert info["status"] == "ok" and info["path"] == "exact"
    assert isinstance(info["iterations"], int) and info["iterations"] >= 1  # Brent's iterations
    assert 0.0 <= info["solve_time_s"] < 1.0
    assert info["n_saturated"] == 0
    assert not info["saturated_low"].any() and not info["saturated_high"].any()
    # a saturated result: rotors on the bounds are flagged, the others not
    high = alloc.allocate(thrust=60.0, torque=np.zeros(3))  # above 4 x 8.5 N
    np.testing.assert_array_equal(high.info["saturated_high"], [True] * 4)
    assert not high.info["saturated_low"].any() and high.info["n_saturated"] == 4
    np.testing.assert_allclose(high.thrusts, np.full(4, PARAMS.thrust_max), rtol=1e-12)
    low = alloc.allocate(thrust=-5.0, torque=np.zeros(3))
    np.testing.assert_array_equal(low.info["saturated_low"], [True] * 4)
    assert low.info["n_saturated"] == 4


def test_column_and_row_shaped_inputs_are_accepted():
    alloc = RotorAllocator(PARAMS)
    torque = np.array([0.02, -0.01, 0.005])
    w_prev = np.array([1100.0, 1050.0, 1150.0, 1120.0])
    flat = alloc.allocate(thrust=9.0, torque=torque, omega_prev=w_prev)
    shaped = alloc.allocate(thrust=9.0, torque=torque.reshape(3, 1), omega_prev=w_prev.reshape(1, 4))
    np.testing.assert_array_equal(shaped.omega, flat.omega)
    assert shaped.omega.shape == (4,)


def test_reset_clips_the_remembered_command_to_the_rotor_bounds():
    alloc = RotorAllocator(PARAMS)
    alloc.reset(omega_prev=np.array([-100.0, 500.0, 3000.0, W_MAX]))
    np.testing.assert_array_equal(alloc.omega_prev, [0.0, 500.0, W_MAX, W_MAX])
    alloc.reset()
    np.testing.assert_array_equal(alloc.omega_prev, np.full(4, PARAMS.hover_rotor_speed))


def test_hold_policy_falls_back_to_hover_when_the_remembered_command_is_unusable():
    alloc = RotorAllocator(PARAMS, AllocationConfig(nonfinite_policy="hold"))
    alloc.reset(omega_prev=np.array([np.nan, 1000.0, 1000.0, 1000.0]))  # clip keeps the NaN
    held = alloc.allocate(thrust=np.nan, torque=np.zeros(3))
    assert held.info["status"] == "nonfinite_input" and held.info["path"] == "hold"
    np.testing.assert_array_equal(held.omega, np.full(4, PARAMS.hover_rotor_speed))
    np.testing.assert_array_equal(alloc.omega_prev, held.omega)
    # a non-finite explicit previous command is a non-finite input too; the remembered one is held
    alloc.reset(omega_prev=np.full(4, 1000.0))
    held = alloc.allocate(thrust=9.0, torque=np.zeros(3), omega_prev=np.array([np.inf, 0.0, 0.0, 0.0]))
    assert held.info["status"] == "nonfinite_input"
    np.testing.assert_array_equal(held.omega, np.full(4, 1000.0))


def test_held_result_reports_the_finite_part_of_the_demand():
    """The hold policy's residual is the demand with its non-finite entries read as 0, minus the
    wrench of the held command (no G2 term: the command does not change), no iteration."""
    alloc = RotorAllocator(PARAMS, AllocationConfig(nonfinite_policy="hold"))
    alloc.reset(omega_prev=np.full(4, 1000.0))
    held = alloc.allocate(thrust=8.0, torque=np.array([np.nan, 0.01, np.inf]))
    wrench = PARAMS.G1 @ (CT * np.full(4, 1000.0) ** 2)
    np.testing.assert_allclose(held.wrench, wrench, rtol=1e-15)
    np.testing.assert_allclose(held.residual, np.array([8.0, 0.0, 0.01, 0.0]) - wrench, rtol=1e-15, atol=1e-15)
    assert held.info["iterations"] == 0
    assert held.info["residual_norm"] == pytest.approx(np.linalg.norm(held.residual), rel=1e-15)


def test_saturation_tolerance_is_1e9_of_the_top_speed():
    """A command within 1e-9 ω_max (2.4e-6 rad/s) of a bound counts as on it, one 3e-6 rad/s away
    does not (the log's alloc_saturated and the info flags read this)."""
    alloc = RotorAllocator(PARAMS)
    low, high = alloc.saturation(np.array([1e-6, 3e-6, W_MAX - 1e-6, W_MAX - 3e-6]))
    np.testing.assert_array_equal(low, [True, False, False, False])
    np.testing.assert_array_equal(high, [False, False, True, False])
    assert low.dtype == bool and high.dtype == bool  # flags, as the info dict reports them
    # exactly on the tolerance's edge counts as on the bound, on either side
    tol = 1e-9 * W_MAX
    w_min = PARAMS.rotor_speed_min
    low, high = alloc.saturation(np.array([w_min + tol, W_MAX - tol, 0.5 * W_MAX, 0.5 * W_MAX]))
    np.testing.assert_array_equal(low, [True, False, False, False])
    np.testing.assert_array_equal(high, [False, True, False, False])
    assert alloc.saturated(np.array([0.5, 0.5, 0.5, W_MAX - tol])) == 1.0
    assert alloc.saturated(np.full(4, 0.5 * W_MAX)) == 0.0
