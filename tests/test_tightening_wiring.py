"""The tightening is wired into the solvers, in closed loop on the MuJoCo plants.

For each NMPC solve we record the bounds the solver's ``_solve`` receives (the arrays that
become the QP/NLP bounds) and recompute, from the residues the controller logged at its INDI
updates, what the thesis' (45)-(46) give for that solve: the supremum of the residues of the
INDI steps before the solve over the 0.03 s window that ends at the newest of them, the rate
box ``Ω_max - (τ̄_res / L)(e^{L k T/N} - 1)`` for k = 1..N floored at Ω_max / 2, and the thrust
box shrunk by ``ū_res`` per side down to 60 % of its width; for the wing ``u_b - ū_res``, the
same floor. A controller whose bounds are cut off from its solver (``_nmpc_bounds`` returning
nothing, ``input_bound`` not passed) solves with the nominal bounds and fails these tests.
The scenarios are chosen so the residues are large: a 10 N / 0.3 N m 1 - cos pulse at hover
and the 27 m/s wing under the Table III gust.
"""

import math

import numpy as np
import pytest

from controllers.nmpc.problem import NU, NX
from controllers.quadrotor_cascade import TightlyCoupledController
from testbed.app.controller_registry import make_controller
from testbed.harness.plants.wing_plant_base import INITIAL_STATE
from testbed.harness.runner import run_scenario
from testbed.harness.scenarios import get_scenario, one_minus_cos_wrench

WINDOW = 0.03  # s (thesis §4.4.1: the residue suprema's sliding window)
L, HORIZON, STAGES, RATE_MAX = 17.0, 1.0, 20, 15.0  # 1/s, s, -, rad/s: thesis §VII, Table IV


def _pulse_scenario():
    return get_scenario("hover_offset").with_(
        duration=1.0,
        initial_offset=(0.0, 0.0, 0.0),
        disturbance=one_minus_cos_wrench(force=10.0, torque=0.3, duration=1.0),
    )


def _window_sup(times, values, t_solve):
    """sup of the residues of the INDI steps before ``t_solve`` within the window
    ``(t_last - W, t_last]``, t_last the newest of them; 0 when there is none. At 100 Hz (the wing)
    a sample lies on the open end, which is out however ``t - W`` rounds: 3 samples of 0.01 s in a
    0.03 s window (docs/FINDINGS.md, "The residue window")."""
    before = times < t_solve
    if not before.any():
        return 0.0
    t_last = times[before].max()
    inside = before & (t_last - times < WINDOW - 1e-9)
    return float(values[inside].max())


def _record_solve_args(solver):
    """Wrap the wing NMPC so every solve records the arguments handed to its _solve."""
    calls = []
    inner = solver._solve

    def _solve(*args):
        calls.append(args)
        return inner(*args)

    solver._solve = _solve
    return calls


def _record_qp_bounds(solver):
    """Wrap the quadrotor NMPC so every solve records the bounds its QP was given: (u_lo, u_hi)
    (N, 4) [N] and the rate bound (N,) [rad/s], read from the QP's own parameters."""
    calls = []
    inner = solver._iterate

    def _iterate():
        if solver._ocp is not None:  # HPIPM's OCP interface: each stage's row [x_ref, u_ref, u_lo, u_hi, rate]
            p = solver._ocp.p
            calls.append((p[:, NX + NU : NX + 2 * NU].copy(), p[:, NX + 2 * NU : NX + 3 * NU].copy(), p[:, -1].copy()))
        else:  # casadi's conic layer
            calls.append((solver._ulo_in.reshape(-1, NU).copy(), solver._uhi_in.reshape(-1, NU).copy(),
                          solver._rate_in.copy()))  # fmt: skip
        return inner()

    solver._iterate = _iterate
    return calls


def _indi_residues(series, key, period):
    """The residues of the INDI updates (every ``period`` s); the loop also logs the held
    command's info at the calls in between, which are not new samples."""
    ct, v = series["ctrl_time"], series[key]
    ok = np.isfinite(v) & (np.abs(ct / period - np.round(ct / period)) < 1e-6)
    return ct[ok], v[ok]


@pytest.fixture(scope="module")
def quad_runs():
    scenario = _pulse_scenario()
    on = make_controller("tightly-coupled", scenario)
    assert isinstance(on, TightlyCoupledController)
    solve_times = []
    stage_solve = on.nmpc.solve

    def solve(t, *args, **kw):
        solve_times.append(t)
        return stage_solve(t, *args, **kw)

    on.nmpc.solve = solve
    calls = _record_qp_bounds(on.nmpc.solver)
    result_on = run_scenario(scenario, on)
    off = make_controller("tightly-coupled", scenario)
    off._nmpc_bounds = lambda: {}  # tightening switched off: the nominal sets every solve
    calls_off = _record_qp_bounds(off.nmpc.solver)
    result_off = run_scenario(scenario, off)
    return {
        "on": result_on,
        "off": result_off,
        "calls": calls,
        "calls_off": calls_off,
        "times": solve_times,
        "params": scenario.controller_params,
    }


def test_quadrotor_nmpc_solves_with_the_bounds_tightened_from_that_steps_residues(quad_runs):
    r = quad_runs["on"]
    assert r.finished, r.reason
    p = quad_runs["params"]
    calls, times = quad_runs["calls"], quad_runs["times"]
    assert len(calls) == len(times) == 101  # 0..1 s inclusive at 100 Hz
    tau_t, tau = _indi_residues(r.series, "ctrl_tau_res", 0.004)
    u_t, u = _indi_residues(r.series, "ctrl_u_res", 0.004)
    k = np.arange(1, STAGES + 1)
    full_width = p.thrust_max - p.thrust_min
    tightened_rate = tightened_thrust = rate_floor = 0
    for t, (u_lo, u_hi, rate) in zip(times, calls):
        tau_sup = _window_sup(tau_t, tau, t)
        u_sup = _window_sup(u_t, u, t)
        raw = RATE_MAX - tau_sup / L * (np.exp(L * k * HORIZON / STAGES) - 1.0)  # (45), Ω_1..Ω_N
        expected_rate = np.maximum(raw, 0.5 * RATE_MAX)
        shrink = min(u_sup, 0.5 * (1 - 0.6) * full_width)  # (46), the 60 % width floor
        np.testing.assert_allclose(rate, expected_rate, rtol=1e-12, atol=1e-12, err_msg=f"rate bound at t={t}")
        # the box of every stage ((4,) bounds are broadcast over the stages into the QP)
        u_lo, u_hi = np.broadcast_to(u_lo, (STAGES, 4)), np.broadcast_to(u_hi, (STAGES, 4))
        np.testing.assert_allclose(u_lo, np.full((STAGES, 4), p.thrust_min + shrink), atol=1e-12)
        np.testing.assert_allclose(u_hi, np.full((STAGES, 4), p.thrust_max - shrink), atol=1e-12)
        tightened_rate += bool(raw[0] < RATE_MAX - 0.01)
        rate_floor += bool((raw < 0.5 * RATE_MAX).any())
        tightened_thrust += bool(0.05 < shrink < 0.5 * (1 - 0.6) * full_width)
    # the run exercised the unfloored and the floored parts of both sets
    assert tightened_rate > 20 and rate_floor > 20 and tightened_thrust > 5


def test_switching_the_tightening_off_changes_the_flight(quad_runs):
    on, off = quad_runs["on"], quad_runs["off"]
    assert off.finished
    p = quad_runs["params"]
    # off: every solve got the nominal sets
    for u_lo, u_hi, rate in quad_runs["calls_off"]:
        assert np.all(rate == RATE_MAX) and np.all(u_hi == p.thrust_max) and np.all(u_lo == p.thrust_min)
    diff = np.abs(on.series["command"] - off.series["command"]).max()
    assert diff > 50.0, diff  # rad/s of rotor speed
    assert abs(on.metrics["max_body_rate"] - off.metrics["max_body_rate"]) > 1e-3


_VB_START = tuple(INITIAL_STATE.tolist())


@pytest.fixture(scope="module")
def wing_run():
    # from §V-B's start (not Table III's limit-cycle start): its transient drives the residue past the
    # floor, so both the tightened and the floored branch of (46) are exercised
    scenario = get_scenario("wing_gust_27").with_(duration=1.0, start_state=_VB_START)
    ctrl = make_controller("wing-tightly-coupled", scenario)
    calls = _record_solve_args(ctrl.solver)
    result = run_scenario(scenario, ctrl)
    return result, calls, ctrl


def test_wing_nmpc_solves_with_the_input_bound_tightened_from_the_residue(wing_run):
    result, calls, ctrl = wing_run
    assert result.finished, result.reason
    u_b = math.radians(10.0)  # thesis Table I: |β| <= 10 deg
    assert ctrl.config.nmpc.input_bound == pytest.approx(u_b)
    s = result.series
    t_res, res = _indi_residues(s, "ctrl_u_res", 0.01)
    solve_t = s["ctrl_time"][np.isfinite(s["ctrl_nmpc_solve_time"])]
    assert len(calls) == len(solve_t) >= 30  # 33.33 Hz for 1 s
    tightened = floored = 0
    for t, (_guess, _x0, _U, bound) in zip(solve_t, calls):
        sup = _window_sup(t_res, res, t)
        expected = u_b - min(sup, 0.5 * (1 - 0.6) * 2 * u_b)
        np.testing.assert_allclose(bound, np.full(bound.shape, expected), rtol=0, atol=1e-15, err_msg=f"t={t}")
        tightened += bool(1e-3 < u_b - expected < 0.4 * u_b - 1e-9)
        floored += bool(sup > 0.4 * u_b)
    assert tightened > 5 and floored > 3


def test_wing_tightening_changes_the_flight(wing_run):
    result, _, _ = wing_run
    scenario = get_scenario("wing_gust_27").with_(duration=1.0, start_state=_VB_START)
    ctrl = make_controller("wing-tightly-coupled", scenario)
    solve = ctrl.solver.solve
    ctrl.solver.solve = lambda x0, *, U, input_bound=None: solve(x0, U=U)  # bound cut off: nominal u_b
    off = run_scenario(scenario, ctrl)
    assert off.finished
    assert np.nanmax(np.abs(result.series["command"] - off.series["command"])) > math.radians(0.5)
