"""The quadrotor RTI's warm solves write their problem in one compiled pass
(controllers/nmpc/rti_problem.py): the same QP, warm start and results as the general path of
NMPCSolverBase.solve, to the bit, and the same errors and fallbacks for bad inputs."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.nmpc import NMPCConfig, QuadrotorNMPC, rti_problem
from controllers.nmpc.base import NMPCSolverBase
from testbed.core import TestbedError
from testbed.core.quadrotor_params import QuadrotorParams

PARAMS = QuadrotorParams()
N = NMPCConfig().steps
HOVER = np.r_[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]


def _problems(count: int, seed: int = 0):
    """A climbing, turning reference and a state near it; bounds of one row or per stage, whole and
    fractional elapsed times (the shift's gather and its interpolation)."""
    rng = np.random.default_rng(seed)
    for i in range(count):
        x_ref = np.tile(HOVER, (N + 1, 1))
        x_ref[:, 0] = 0.05 * i + 0.02 * np.arange(N + 1)
        x_ref[:, 2] = 1.0 + 0.1 * np.sin(0.3 * i)
        yaw = 0.05 * i
        x_ref[:, 6], x_ref[:, 9] = np.cos(yaw / 2), np.sin(yaw / 2)
        u_ref = np.full((N, 4), PARAMS.hover_thrust) + rng.normal(0.0, 0.05, (N, 4))
        x0 = x_ref[0] + np.r_[rng.normal(0.0, 0.05, 6), np.zeros(4), rng.normal(0.0, 0.3, 3)]
        x0[6:10] /= np.linalg.norm(x0[6:10])
        if i % 3 == 0:
            lo, hi = np.full(4, 0.4 + 0.01 * i), np.full(4, 6.0 - 0.02 * i)
        else:
            lo, hi = np.full((N, 4), 0.3), np.full((N, 4), 7.0)
            hi[: i % 5] = 4.0
        rate = np.full(N, 15.0) - 0.2 * np.arange(N) * (i % 2)
        elapsed = None if i % 4 == 0 else (0.01, 0.02, 0.05)[i % 3]
        yield x0, x_ref, u_ref, {"rate_bound": rate, "u_bounds": (lo, hi), "elapsed": elapsed}


@pytest.fixture
def pair():
    solvers = QuadrotorNMPC(PARAMS), QuadrotorNMPC(PARAMS)
    if solvers[0].qp_interface != "ocp":
        pytest.skip("HPIPM's OCP interface is not built here: every solve takes the general path")
    return solvers


def _same(a, b, what: str) -> None:
    assert a.status == b.status == "ok" and a.iterations == b.iterations, what
    for name in ("u0", "x_plan", "u_plan"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{name}, {what}")
    assert a.max_rate_slack == b.max_rate_slack, what


def test_solves_give_the_general_paths_bits(pair, monkeypatch):
    """The cold start (its guess given) and the warm solves (a whole stage's gather, a fraction's
    shift) against NMPCSolverBase.solve on a solver of their own."""
    fast, general = pair
    monkeypatch.setattr(fast, "_solve", lambda *a: pytest.fail("a solve of usual inputs took the general path"))
    iterated = []
    inner = fast._iterate
    monkeypatch.setattr(fast, "_iterate", lambda: iterated.append(1) or inner())
    problems = list(_problems(24))
    for i, (x0, x_ref, u_ref, kwargs) in enumerate(problems):
        a = fast.solve(x0, x_ref, u_ref, **kwargs)
        _same(a, NMPCSolverBase.solve(general, x0, x_ref, u_ref, **kwargs), f"solve {i}")
        np.testing.assert_array_equal(fast._w, general._w)
    assert len(iterated) == len(problems)


def test_a_failed_cold_start_hovers_as_the_general_path_does(pair, monkeypatch):
    fast, general = pair
    (x0, x_ref, u_ref, kwargs), *_ = _problems(1)
    failed = (np.zeros(fast.layout.nw), 1, False, "QP not solved")
    for solver in pair:  # every QP fails
        monkeypatch.setattr(solver, "_iterate", lambda: failed)
    a = fast.solve(x0, x_ref, u_ref, **kwargs)
    b = NMPCSolverBase.solve(general, x0, x_ref, u_ref, **kwargs)
    assert a.status == b.status == "fallback_hover"
    np.testing.assert_array_equal(a.u_plan, b.u_plan)
    a, b = fast.solve(x0, x_ref, u_ref, **kwargs), NMPCSolverBase.solve(general, x0, x_ref, u_ref, **kwargs)
    assert a.status == b.status == "fallback_hover"  # still no plan to shift


def test_bad_inputs_of_a_warm_solve_are_named_and_a_bad_state_falls_back_as_before(pair):
    fast, general = pair
    (x0, x_ref, u_ref, kwargs), *_ = _problems(1)
    for solver in pair:
        solver.solve(x0, x_ref, u_ref, **kwargs)
    bad_ref = x_ref.copy()
    bad_ref[5, 2] = np.nan
    with pytest.raises(TestbedError, match="x_ref contains NaN"):
        fast.solve(x0, bad_ref, u_ref, **kwargs)
    lo, hi = kwargs["u_bounds"]
    with pytest.raises(TestbedError, match="u_lo > u_hi at stage 0, rotor 0"):
        fast.solve(x0, x_ref, u_ref, rate_bound=kwargs["rate_bound"], u_bounds=(hi, lo))
    with pytest.raises(TestbedError, match="rate_bound must be >= 0"):
        fast.solve(x0, x_ref, u_ref, rate_bound=-kwargs["rate_bound"], u_bounds=(lo, hi))
    nan_state = x0.copy()
    nan_state[3] = np.nan
    a = fast.solve(nan_state, x_ref, u_ref, **{**kwargs, "elapsed": 0.02})
    b = NMPCSolverBase.solve(general, nan_state, x_ref, u_ref, **{**kwargs, "elapsed": 0.02})
    assert a.status == b.status == "invalid_state" and not a.success
    np.testing.assert_array_equal(a.x_plan, b.x_plan)  # the plan shifted by 0.4 stage, kept
    np.testing.assert_array_equal(a.u_plan, b.u_plan)


def test_the_law_compiled_writes_what_it_writes_interpreted(pair):
    fast, _ = pair
    if not hasattr(rti_problem.prepared, "py_func"):
        pytest.skip("numba does not compile here: the law runs as written")
    (x0, x_ref, u_ref, kwargs), *_ = _problems(1)
    fast.solve(x0, x_ref, u_ref, **kwargs)
    lo, hi = np.full((1, 4), 0.5), np.full((N, 4), 6.0)
    outputs = []
    for law in (rti_problem.prepared, rti_problem.prepared.py_func):
        out = [np.full(fast.layout.nw, np.nan), np.full(fast.layout.nw, np.nan), np.zeros(13), np.zeros((N, 26)),
               np.zeros(13)]  # fmt: skip
        code = law(x0, x_ref, u_ref, lo, hi, kwargs["rate_bound"], rti_problem.GUESS_SHIFT, fast._w,
                   *fast._shift.weights(0.4), fast._shift.quaternions, *out)  # fmt: skip
        outputs.append((code, out))
    (code_c, out_c), (code_i, out_i) = outputs
    assert code_c == code_i == rti_problem.PREPARED
    for compiled_array, interpreted_array in zip(out_c, out_i):
        np.testing.assert_array_equal(compiled_array, interpreted_array)
    np.testing.assert_array_equal(out_c[3][:, 13:17], u_ref)
    np.testing.assert_array_equal(out_c[3][:, 17:21], np.broadcast_to(lo, (N, 4)))
