"""Quadrotor NMPC (controllers.nmpc): the fast RTI solver against Ipopt on the same OCP,
closed loop on the nominal model, run-time bounds, soft rate bound, fallbacks, input checks."""

from __future__ import annotations

import numpy as np
import pytest

import controllers.nmpc.rti as rti
from controllers.nmpc import IpoptNMPC, NMPCConfig, QuadrotorNMPC
from controllers.nmpc.problem import rk4_step
from testbed.core import TestbedError
from testbed.core.quadrotor_model import POS, RATE
from testbed.core.quadrotor_params import QuadrotorParams
from testbed.core.rotations import quat_from_yaw

PARAMS = QuadrotorParams()
N = NMPCConfig().steps
HOVER = np.r_[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
X_REF = np.tile(HOVER, (N + 1, 1))
U_REF = np.full((N, 4), PARAMS.hover_thrust)
OFFSET = HOVER + np.r_[1.0, -1.0, -0.5, np.zeros(10)]  # |Δζ| = 1.5 m


@pytest.fixture(scope="module")
def converged() -> QuadrotorNMPC:
    """RTI iterated to convergence (SQP with Gauss-Newton Hessian)."""
    return QuadrotorNMPC(PARAMS, NMPCConfig(sqp_iterations=200))


@pytest.fixture(scope="module")
def ipopt() -> IpoptNMPC:
    return IpoptNMPC(PARAMS, NMPCConfig(ipopt_tol=1e-11))


def tilted_spinning_state() -> np.ndarray:
    x = OFFSET.copy()
    x[6:10] = [np.cos(0.2), np.sin(0.2), 0.0, 0.0]  # 23 deg roll
    x[RATE] = [3.0, -2.0, 1.0]
    return x


@pytest.mark.parametrize("case", ["nominal", "rate_bound_2", "tight_inputs"])
def test_converged_rti_matches_ipopt_optimum(case, converged, ipopt):
    x0, kwargs = OFFSET, {}
    if case == "rate_bound_2":  # the bound is active along the plan
        x0, kwargs = tilted_spinning_state(), {"rate_bound": np.full(N, 2.0)}
    if case == "tight_inputs":  # per-stage input bounds active at the start
        lo, hi = np.full((N, 4), 0.5), np.full((N, 4), 8.5)
        hi[:5] = 3.0
        kwargs = {"u_bounds": (lo, hi)}
    converged.reset()
    ipopt.reset()
    fast = converged.solve(x0, X_REF, U_REF, **kwargs)
    ref = ipopt.solve(x0, X_REF, U_REF, **kwargs)
    assert fast.success and ref.success, (fast.detail, ref.detail)
    assert fast.iterations < 200  # converged (max|Δw| < 5e-8), not stopped by the cap
    np.testing.assert_allclose(fast.u0, ref.u0, atol=1e-6)
    np.testing.assert_allclose(fast.u_plan, ref.u_plan, atol=1e-6)
    np.testing.assert_allclose(fast.x_plan, ref.x_plan, atol=1e-6)
    assert np.abs(fast.u0 - PARAMS.hover_thrust).max() > 0.1  # the problem is not trivial


@pytest.mark.parametrize("thrust_max", [8.5, 2.6])
def test_closed_loop_converges_to_hover_within_bounds(thrust_max):
    """Nominal plant (RK4 of the NMPC's own model at 10 ms), one RTI per 10 ms, 3 s, from a
    1 m offset; with 2.6 N per rotor (thrust-to-weight 1.4) the input bound is active."""
    nmpc = QuadrotorNMPC(PARAMS)
    plant = rk4_step(PARAMS, 0.01)
    x = HOVER + np.r_[0.6, -0.64, -0.48, np.zeros(10)]
    u_bounds = (np.zeros(4), np.full(4, thrust_max))
    inputs, errors = [], []
    for _ in range(300):
        sol = nmpc.solve(x, X_REF, U_REF, u_bounds=u_bounds)
        assert sol.success, sol.detail
        inputs.append(sol.u0)
        x = np.asarray(plant(x, sol.u0)).ravel()
        errors.append(np.linalg.norm(x[POS] - HOVER[POS]))
    inputs = np.array(inputs)
    assert errors[-1] < 0.01
    assert max(errors[-30:]) < 0.015  # settled, not passing through
    assert inputs.min() >= -1e-7 and inputs.max() <= thrust_max + 1e-7
    assert np.abs(inputs - PARAMS.hover_thrust).max() > 0.5  # not a trivial problem
    if thrust_max < 8.5:
        assert inputs.max() > thrust_max - 1e-3  # the bound was active


def test_per_rotor_bounds_apply_to_every_stage_as_the_tiled_bounds_do():
    """(4,) bounds are broadcast over the N stages (no copy per solve): the same QP, the same bits,
    as passing them tiled (N, 4); and a wrong broadcast (stage 0 only) would leave the later
    stages' thrusts free, which the active 2.6 N bound shows."""
    lo, hi = np.zeros(4), np.full(4, 2.6)
    x = HOVER + np.r_[0.6, -0.64, -0.48, np.zeros(10)]
    per_rotor, tiled = QuadrotorNMPC(PARAMS), QuadrotorNMPC(PARAMS)
    for _ in range(3):
        a = per_rotor.solve(x, X_REF, U_REF, u_bounds=(lo, hi))
        b = tiled.solve(x, X_REF, U_REF, u_bounds=(np.tile(lo, (N, 1)), np.tile(hi, (N, 1))))
        np.testing.assert_array_equal(a.u_plan, b.u_plan)
        np.testing.assert_array_equal(a.x_plan, b.x_plan)
    assert a.u_plan.max() <= 2.6 + 1e-7 and a.u_plan[1:].max() > 2.6 - 1e-3  # active beyond stage 0


def test_tightened_rate_bound_is_respected_by_the_rti_plan():
    nmpc = QuadrotorNMPC(PARAMS)
    x0 = tilted_spinning_state()
    bound = np.linspace(2.5, 1.5, N)  # per-stage, like the tightened set (45)
    free = nmpc.solve(x0, X_REF, U_REF)
    assert np.abs(free.x_plan[1:, RATE]).max() > 3.0  # unbounded, the plan rotates faster
    nmpc.reset()
    for _ in range(3):  # RTI steps on the same problem (warm start carries over)
        sol = nmpc.solve(x0, X_REF, U_REF, rate_bound=bound)
        assert sol.success, sol.detail
        assert np.all(np.abs(sol.x_plan[1:, RATE]) <= bound[:, None] + 1e-6)
        assert sol.max_rate_slack < 1e-6


def test_infeasible_rate_bound_is_soft(converged, ipopt):
    """10 rad/s of yaw rate cannot drop to 1 rad/s in 0.05 s: slack > 0, no failure."""
    x0 = HOVER.copy()
    x0[RATE] = [0.0, 0.0, 10.0]
    converged.reset()
    ipopt.reset()
    fast = converged.solve(x0, X_REF, U_REF, rate_bound=np.full(N, 1.0))
    ref = ipopt.solve(x0, X_REF, U_REF, rate_bound=np.full(N, 1.0))
    assert fast.success and ref.success
    assert fast.max_rate_slack > 5.0
    assert fast.max_rate_slack == pytest.approx(ref.max_rate_slack, abs=1e-5)


def test_per_stage_input_bounds_are_respected():
    nmpc = QuadrotorNMPC(PARAMS)
    lo, hi = np.full((N, 4), 1.0), np.full((N, 4), 8.5)
    hi[:, 0] = np.linspace(2.0, 6.0, N)  # rotor 1 tightened, differently at every stage
    lo[10:, 2] = 2.5
    for _ in range(5):
        sol = nmpc.solve(OFFSET, X_REF, U_REF, u_bounds=(lo, hi))
        assert sol.success, sol.detail
        assert np.all(sol.u_plan >= lo - 1e-7) and np.all(sol.u_plan <= hi + 1e-7)
    assert np.isclose(sol.u_plan[:, 0], hi[:, 0], atol=1e-4).any()  # some bound is active


def test_interpreted_and_compiled_linearisation_agree():
    a = QuadrotorNMPC(PARAMS, NMPCConfig(compile=False)).solve(OFFSET, X_REF, U_REF)
    b = QuadrotorNMPC(PARAMS, NMPCConfig(compile=True)).solve(OFFSET, X_REF, U_REF)
    np.testing.assert_allclose(a.x_plan, b.x_plan, atol=1e-9)


def test_solver_exception_gives_hover_then_shifted_fallback():
    nmpc = QuadrotorNMPC(PARAMS)

    def broken() -> None:
        raise RuntimeError("forced solver failure")

    good_eval = nmpc._eval
    nmpc._eval = broken
    first = nmpc.solve(OFFSET, X_REF, U_REF)
    assert not first.success and first.status == "fallback_hover"
    np.testing.assert_allclose(first.u0, PARAMS.mass * 9.81 / 4)
    nmpc._eval = good_eval
    good = nmpc.solve(OFFSET, X_REF, U_REF)
    assert good.success
    nmpc._eval = broken
    fallback = nmpc.solve(OFFSET, X_REF, U_REF)
    assert not fallback.success and fallback.status == "fallback_shifted"
    np.testing.assert_array_equal(fallback.u0, good.u_plan[1])
    np.testing.assert_array_equal(fallback.x_plan[:-1], good.x_plan[1:])


def test_qp_failure_detected_by_kkt_check(monkeypatch):
    """A real QP failure (HPIPM stopped after one iteration) is caught, not applied."""
    monkeypatch.setitem(rti.QP_OPTIONS, "hpipm", {"hpipm": {"mode": "speed", "iter_max": 1}, "inf": 1e4})
    monkeypatch.setattr(rti, "ROBUST_ITER_MAX", 1)  # the robust retry stopped after one iteration too
    sol = QuadrotorNMPC(PARAMS).solve(OFFSET, X_REF, U_REF)
    assert not sol.success and sol.status == "fallback_hover"
    assert "KKT" in sol.detail


def test_ipopt_failure_falls_back():
    nmpc = IpoptNMPC(PARAMS, NMPCConfig(ipopt_max_iter=1))
    sol = nmpc.solve(OFFSET, X_REF, U_REF)
    assert not sol.success and sol.status == "fallback_hover"
    assert "Ipopt" in sol.detail


def test_nan_state_returns_invalid_state_without_raising():
    nmpc = QuadrotorNMPC(PARAMS)
    cold = nmpc.solve(np.full(13, np.nan), X_REF, U_REF)
    assert cold.status == "invalid_state" and not cold.success
    np.testing.assert_allclose(cold.u0, PARAMS.hover_thrust)
    good = nmpc.solve(OFFSET, X_REF, U_REF)
    bad = OFFSET.copy()
    bad[3] = np.nan
    warm = nmpc.solve(bad, X_REF, U_REF)
    assert warm.status == "invalid_state" and not warm.success
    np.testing.assert_array_equal(warm.u0, good.u_plan[1])
    assert nmpc.solve(OFFSET, X_REF, U_REF).success  # recovers on the next valid state


@pytest.mark.parametrize(
    "bad, match",
    [
        (dict(x0=np.zeros(12)), "x0 has shape"),
        (dict(x_ref=np.zeros((N, 13))), "x_ref has shape"),
        (dict(u_ref=np.full((N, 4), np.nan)), "u_ref contains NaN"),
        (dict(rate_bound=np.ones(N - 1)), "rate_bound has shape"),
        (dict(rate_bound=-np.ones(N)), "rate_bound must be >= 0"),
        (dict(u_bounds=(np.full(4, 5.0), np.full(4, 4.0))), "u_lo > u_hi"),
    ],
)
def test_caller_bugs_raise_testbed_error(bad, match):
    nmpc = QuadrotorNMPC(PARAMS)
    args = dict(x0=OFFSET, x_ref=X_REF, u_ref=U_REF)
    kwargs = {k: bad.pop(k) for k in ("rate_bound", "u_bounds") if k in bad}
    args.update(bad)
    with pytest.raises(TestbedError, match=match):
        nmpc.solve(args["x0"], args["x_ref"], args["u_ref"], **kwargs)


def _input_cases(rng):
    """Valid inputs of every accepted shape, and each kind of fault at a random element."""
    valid = []
    for lo_shape, hi_shape in (((4,), (4,)), ((N, 4), (N, 4)), ((4,), (N, 4)), ((N, 4), (4,))):
        lo = rng.uniform(0.0, 2.0, lo_shape)
        hi = lo + rng.uniform(0.0, 3.0, lo_shape) if lo_shape == hi_shape else np.full(hi_shape, 6.0)
        valid.append(dict(rate_bound=rng.uniform(0, 15, N), u_bounds=(lo, hi)))
    valid += [dict(rate_bound=None, u_bounds=None), dict(rate_bound=np.zeros(N), u_bounds=(np.zeros(4), np.zeros(4)))]
    faults = []
    for value in (np.nan, np.inf, -np.inf):
        for name in ("x_ref", "u_ref", "rate_bound", "lo", "hi"):
            case = dict(rate_bound=np.full(N, 10.0), u_bounds=(np.zeros((N, 4)), np.full((N, 4), 6.0)))
            arrays = {"x_ref": X_REF.copy(), "u_ref": U_REF.copy(), "rate_bound": case["rate_bound"],
                      "lo": case["u_bounds"][0], "hi": case["u_bounds"][1]}  # fmt: skip
            target = arrays[name]
            target[np.unravel_index(rng.integers(target.size), target.shape)] = value
            faults.append(dict(x_ref=arrays["x_ref"], u_ref=arrays["u_ref"], **case))
    negative = np.full(N, 10.0)
    negative[rng.integers(N)] = -1e-12
    faults.append(dict(rate_bound=negative, u_bounds=None))
    for lo_shape in ((4,), (N, 4)):
        lo, hi = np.zeros(lo_shape), np.full((N, 4), 6.0)
        hi[rng.integers(N), rng.integers(4)] = -1e-9  # below u_lo at one stage and rotor
        faults.append(dict(rate_bound=None, u_bounds=(lo, hi)))
    return valid, faults


def test_the_compiled_input_check_accepts_and_refuses_what_the_element_checks_do(monkeypatch):
    """``_check``'s one compiled pass (the usual call) against its element checks: the same arrays
    back for valid inputs of every accepted shape; every fault (NaN, inf, a negative rate bound,
    u_lo > u_hi at one stage of mixed shapes) refused by both, the element checks naming it. A
    compiled pass that skipped a row, the last stage or a bound, or let a NaN through a
    comparison, would accept what the element checks refuse."""
    nmpc = QuadrotorNMPC(PARAMS)
    valid, faults = _input_cases(np.random.default_rng(11))
    for case in valid:
        fast = nmpc._checked_arrays(OFFSET, X_REF, U_REF, case["rate_bound"], case["u_bounds"])
        assert fast is not None
        with monkeypatch.context() as m:
            m.setattr(nmpc, "_checked_arrays", lambda *a: None)
            slow = nmpc._check(OFFSET, X_REF, U_REF, case["rate_bound"], case["u_bounds"])
        assert all(a is b for a, b in zip(fast, slow)), case
    for case in faults:
        x_ref, u_ref = case.get("x_ref", X_REF), case.get("u_ref", U_REF)
        assert nmpc._checked_arrays(OFFSET, x_ref, u_ref, case["rate_bound"], case["u_bounds"]) is None
        with pytest.raises(TestbedError, match="NaN or inf|must be >= 0|u_lo > u_hi"):
            nmpc._check(OFFSET, x_ref, u_ref, case["rate_bound"], case["u_bounds"])


def test_yaw_reference_uses_quaternion_error(converged):
    """A 90 deg heading step turns the vehicle the short way, w component unweighted."""
    x_ref = X_REF.copy()
    x_ref[:, 6:10] = quat_from_yaw(np.pi / 2)
    converged.reset()
    sol = converged.solve(HOVER, x_ref, U_REF)
    assert sol.success
    assert sol.x_plan[-1, 6:10] @ quat_from_yaw(np.pi / 2) > 0.9  # turned most of the way
    assert sol.x_plan[1:, 12].min() > -1e-3  # yaw rate positive: the short way round
