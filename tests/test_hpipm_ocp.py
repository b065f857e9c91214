"""The NMPC's QP on HPIPM's own OCP interface (controllers/nmpc/hpipm_ocp.{py,c}) against casadi's
conic layer, the independent assembly of the same Gauss-Newton QP (stacked sparse H and A, every
bound a box), at every partial-condensing horizon; and its fallbacks."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.nmpc import NMPCConfig, QuadrotorNMPC
from controllers.nmpc.problem import NU, NX
from testbed.core import TestbedError
from testbed.core.quadrotor_model import RATE
from testbed.core.quadrotor_params import QuadrotorParams
from testbed.harness.provenance import compiled_paths

PARAMS = QuadrotorParams()
N = NMPCConfig().steps
HOVER = np.r_[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]


def problems(count: int, seed: int = 0):
    """Random tilted, spinning, displaced starts toward a moving reference, with per-stage thrust
    bounds and a rate bound that binds on some of them (x0, x_ref, u_ref, rate, (u_lo, u_hi))."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        x0 = HOVER.copy()
        x0[:6] += rng.normal(0.0, [0.8, 0.8, 0.4, 1.0, 1.0, 0.5])
        axis = rng.normal(size=3)
        angle = rng.uniform(0.0, 0.6)
        x0[6:10] = np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis / np.linalg.norm(axis)]
        x0[RATE] = rng.normal(0.0, 1.5, 3)
        x_ref = np.tile(HOVER, (N + 1, 1))
        x_ref[:, 0] = np.linspace(0.0, rng.uniform(0.0, 3.0), N + 1)
        x_ref[:, 3] = x_ref[1, 0] / NMPCConfig().dt
        u_ref = np.full((N, NU), PARAMS.hover_thrust)
        rate = np.full(N, rng.uniform(1.5, 6.0))
        lo = np.full((N, NU), PARAMS.thrust_min + rng.uniform(0.0, 0.5))
        hi = np.full((N, NU), PARAMS.thrust_max - rng.uniform(0.0, 2.0))
        yield x0, x_ref, u_ref, rate, (lo, hi)


@pytest.mark.parametrize("condensing", [N, 5, 2, 1])
def test_ocp_interface_steps_equal_the_conic_layers(condensing: int):
    """Cold RTI steps, each QP assembled and solved both ways: a block put in the wrong place (S
    transposed, a sign of the defect b, a bound of the slack, the x0 box, the condensed
    expansion) moves the plans by 1e-3 and more. Where both QPs are solved to KKT residuals below
    1e-9 the two agree to 1e-6 (N, m, m/s, rad/s). (Both accept residuals up to rti.KKT_TOL; on
    a few ill-conditioned QPs a solution at 1e-6 stationarity is 1e-4 from the exact one.)"""
    ocp = QuadrotorNMPC(PARAMS, NMPCConfig(qp_condensing=condensing))
    conic = QuadrotorNMPC(PARAMS, NMPCConfig(qp_interface="conic"))
    assert (ocp.qp_interface, conic.qp_interface) == ("ocp", "conic")
    diffs, rate_active = [], 0
    for x0, x_ref, u_ref, rate, bounds in problems(30):
        ocp.reset()
        conic.reset()
        a = ocp.solve(x0, x_ref, u_ref, rate_bound=rate, u_bounds=bounds)
        b = conic.solve(x0, x_ref, u_ref, rate_bound=rate, u_bounds=bounds)
        assert a.success and b.success, (a.detail, b.detail)
        if max(ocp._kkt.max(), conic._kkt.max()) < 1e-9:  # both solved tightly
            diffs.append(max(np.abs(a.x_plan - b.x_plan).max(), np.abs(a.u_plan - b.u_plan).max()))
            rate_active += bool(np.any(np.abs(b.x_plan[1:, RATE]) > rate[0] - 1e-6))
    assert len(diffs) >= 25 and max(diffs) < 1e-6, diffs
    assert rate_active > 0  # the rate rows were exercised, not only the boxes


def test_switch_and_compile_off_give_the_conic_layer(monkeypatch: pytest.MonkeyPatch):
    from controllers.wing import WingNMPC
    from testbed.core.wing_params import wing_params

    monkeypatch.setenv("TESTBED_NATIVE_QP", "0")
    assert QuadrotorNMPC(PARAMS).qp_interface == "conic"
    assert WingNMPC(wing_params()).qp_interface == "conic"
    assert compiled_paths()["native_nmpc_qp"].startswith("python: TESTBED_NATIVE_QP=0")
    monkeypatch.delenv("TESTBED_NATIVE_QP")
    assert QuadrotorNMPC(PARAMS, NMPCConfig(compile=False)).qp_interface == "conic"
    assert QuadrotorNMPC(PARAMS, NMPCConfig(qp_solver="osqp")).qp_interface == "conic"


def test_a_library_that_does_not_build_falls_back_to_the_conic_layer(monkeypatch: pytest.MonkeyPatch):
    from controllers.nmpc import hpipm_ocp

    monkeypatch.setattr(hpipm_ocp, "build_library", lambda *a, **k: None)  # as without a compiler
    solver = QuadrotorNMPC(PARAMS)
    assert solver.qp_interface == "conic"
    x0, x_ref, u_ref, rate, bounds = next(problems(1))
    assert solver.solve(x0, x_ref, u_ref, rate_bound=rate, u_bounds=bounds).success


def test_provenance_names_the_library():
    QuadrotorNMPC(PARAMS)
    assert compiled_paths()["native_nmpc_qp"].endswith(".so")


@pytest.mark.parametrize("bad", [{"qp_interface": "dense"}, {"qp_condensing": 0}])
def test_bad_interface_settings_raise(bad: dict):
    with pytest.raises(TestbedError, match=next(iter(bad))):
        NMPCConfig(**bad)


def test_x0_is_met_exactly_and_the_plan_is_the_qp_step():
    """The x0 equality box: the plan's first state is x0 to rounding, whatever the guess."""
    solver = QuadrotorNMPC(PARAMS)
    for x0, x_ref, u_ref, rate, bounds in problems(4, seed=3):
        sol = solver.solve(x0, x_ref, u_ref, rate_bound=rate, u_bounds=bounds)
        np.testing.assert_allclose(sol.x_plan[0], x0, atol=1e-12)
        assert sol.x_plan.shape == (N + 1, NX)


@pytest.mark.parametrize("condensing", [20, 5])
def test_wing_ocp_interface_steps_equal_the_conic_layers(condensing: int):
    """The wing NMPC (26) on the same C (5 states, 1 input, no general rows): RTI steps from
    states across the flutter envelope's start region, cold then warm-started, agree with casadi's
    conic layer to 1e-5 (rad, m, m/s, rad/s; a warm start carries each solver's own last digits,
    1e-9 on the cold steps) where both are solved to residuals below 1e-8, the flap bound active
    on some (a box written wrong moves the plans by 1 and more)."""
    from controllers.wing import WingNMPC, WingNMPCConfig
    from testbed.core.wing_params import wing_params

    params = wing_params()
    ocp = WingNMPC(params, WingNMPCConfig(qp_condensing=condensing))
    conic = WingNMPC(params, WingNMPCConfig(qp_interface="conic"))
    assert (ocp.qp_interface, conic.qp_interface) == ("ocp", "conic")
    rng = np.random.default_rng(2)
    diffs, bound_active = [], 0
    for _ in range(30):
        x0 = rng.normal(0.0, [0.005, 0.05, 0.05, 0.5, 0.02])
        ocp.reset()
        conic.reset()
        for _ in range(3):  # a cold solve from u = 0, then warm starts (the plan's flap angles)
            a, b = ocp.solve(x0, U=27.0), conic.solve(x0, U=27.0)
            if a.success and b.success and max(ocp._kkt.max(), conic._kkt.max()) < 1e-8:
                diffs.append(max(np.abs(a.u_plan - b.u_plan).max(), np.abs(a.x_plan - b.x_plan).max()))
                bound_active += bool(np.abs(b.u_plan).max() > WingNMPCConfig().input_bound - 1e-6)
    assert len(diffs) >= 60 and max(diffs) < 1e-5, max(diffs)
    assert bound_active > 0


def test_a_long_horizon_and_a_fine_condensing_are_set_up():
    """N = 80 stages condensed to 40 (no fixed-size tables in the C): the plan still meets x0 and
    equals the conic layer's to 1e-6 on a hover-like start."""
    config = dict(steps=80, horizon=2.0)
    ocp = QuadrotorNMPC(PARAMS, NMPCConfig(**config, qp_condensing=40))
    conic = QuadrotorNMPC(PARAMS, NMPCConfig(**config, qp_interface="conic"))
    assert ocp.qp_interface == "ocp"
    x0 = HOVER + np.r_[0.3, -0.2, 0.1, np.zeros(10)]
    x_ref = np.tile(HOVER, (81, 1))
    u_ref = np.full((80, NU), PARAMS.hover_thrust)
    a, b = ocp.solve(x0, x_ref, u_ref), conic.solve(x0, x_ref, u_ref)
    assert a.success and b.success
    np.testing.assert_allclose(a.x_plan, b.x_plan, atol=1e-6)
