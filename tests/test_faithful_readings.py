"""The readings of the text behind the thesis' effect sizes (issue: faithful defaults), each
checked against an independent answer: the converged RTI against Ipopt for the NMPC without
terminal cost and with the integrated stage cost, the fractional warm-start shift against
linear interpolation by hand, the two Table VIII amplitude readings against the pulse peak."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.cascade_config import CascadeConfig
from controllers.nmpc import IpoptNMPC, NMPCConfig, QuadrotorNMPC
from controllers.nmpc.base import PlanShift, shift_plan
from controllers.nmpc.problem import NO_TERMINAL_COST, STATE_WEIGHTS, Layout
from controllers.nmpc_stage import _state_from
from testbed.app.controller_registry import make_controller, split_spec
from testbed.core import Measurement, TestbedError
from testbed.core.quadrotor_params import QuadrotorParams
from testbed.harness.scenarios import get_scenario, one_minus_cos_wrench
from testbed.harness.scenarios.overrides import apply_overrides

PARAMS = QuadrotorParams()
N = NMPCConfig().steps
HOVER = np.r_[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
X_REF = np.tile(HOVER, (N + 1, 1))
U_REF = np.full((N, 4), PARAMS.hover_thrust)
OFFSET = HOVER + np.r_[1.0, -1.0, -0.5, np.zeros(10)]


@pytest.mark.parametrize(
    "changes",
    [
        {"terminal_weights": NO_TERMINAL_COST},
        {"terminal_weights": STATE_WEIGHTS},
        {"terminal_weights": STATE_WEIGHTS, "cost_scaling": "integrated"},
    ],
    ids=["no-terminal-cost", "terminal-cost", "integrated-stage-cost"],
)
def test_the_variants_solve_the_same_ocp_as_ipopt(changes):
    fast = QuadrotorNMPC(PARAMS, NMPCConfig(sqp_iterations=200, **changes)).solve(OFFSET, X_REF, U_REF)
    ref = IpoptNMPC(PARAMS, NMPCConfig(ipopt_tol=1e-11, **changes)).solve(OFFSET, X_REF, U_REF)
    assert fast.success and ref.success
    np.testing.assert_allclose(fast.u_plan, ref.u_plan, atol=1e-6)


def _ipopt_plan(**changes) -> np.ndarray:
    return IpoptNMPC(PARAMS, NMPCConfig(ipopt_tol=1e-11, **changes)).solve(OFFSET, X_REF, U_REF).u_plan


def test_the_terminal_cost_and_its_scaling_change_the_problem_where_they_should():
    none, stage = _ipopt_plan(terminal_weights=NO_TERMINAL_COST), _ipopt_plan(terminal_weights=STATE_WEIGHTS)
    assert np.abs(none - stage).max() > 1e-3  # (5.1) and (5.2) are different problems
    integrated = _ipopt_plan(terminal_weights=STATE_WEIGHTS, cost_scaling="integrated")
    assert np.abs(integrated - stage).max() > 1e-3  # the terminal term weighs 1/dt = 20x more
    # without a terminal term, scaling every stage weight by dt leaves the minimiser where it was
    # (the soft rate bound inactive): docs/FINDINGS.md F12
    np.testing.assert_allclose(_ipopt_plan(cost_scaling="integrated"), none, atol=1e-7)
    assert NMPCConfig(cost_scaling="integrated").stage_cost_scale == NMPCConfig().dt


def test_fractional_shift_is_linear_interpolation_of_the_plan():
    layout = Layout.build(N)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(N + 1, 13))
    x[:, 6:10] = [1.0, 0.0, 0.0, 0.0]  # unit quaternions stay unit under interpolation
    u, s = rng.normal(size=(N, 4)), rng.normal(size=N)
    w = layout.pack(x, u, s)
    xs, us, ss = layout.unpack(shift_plan(layout, w, 0.2))
    np.testing.assert_allclose(xs[3], 0.8 * x[3] + 0.2 * x[4], atol=1e-15)
    np.testing.assert_allclose(us[0], 0.8 * u[0] + 0.2 * u[1], atol=1e-15)
    np.testing.assert_allclose(ss[5], 0.8 * s[5] + 0.2 * s[6], atol=1e-15)
    np.testing.assert_array_equal(xs[N], x[N])  # held beyond the end
    np.testing.assert_array_equal(us[N - 1], u[N - 1])
    one = layout.unpack(shift_plan(layout, w, 1.0))
    np.testing.assert_array_equal(one[0][:N], x[1:])  # the classic whole-stage shift
    np.testing.assert_array_equal(layout.unpack(shift_plan(layout, w, 0.0))[1], u)


def _interpolated(v: np.ndarray, stages: float) -> np.ndarray:
    """v (n, ...) at rows k + stages, linear, the last row held beyond the end (one variable)."""
    n = len(v)
    out = np.empty_like(v)
    for k in range(n):
        pos = min(k + stages, n - 1)
        i0 = int(pos)
        f = pos - i0
        out[k] = (1 - f) * v[i0] + f * v[min(i0 + 1, n - 1)]
    return out


@pytest.mark.parametrize("stages", [0.0, 0.2, 0.2000000000000002, 0.7, 1.0, 1.5, 19.3, 20.0, 27.0])
def test_plan_shift_equals_interpolating_each_variable_bit_for_bit(stages):
    layout = Layout.build(N)
    rng = np.random.default_rng(1)
    x = rng.normal(size=(N + 1, 13))
    u, s = rng.normal(size=(N, 4)), rng.normal(size=N)
    xs, us, ss = layout.unpack(PlanShift(layout)(layout.pack(x, u, s), stages))
    want_x = _interpolated(x, stages)
    if stages != 1.0:  # the whole-stage shift copies; the fractional one renormalises the quaternions
        want_x[:, 6:10] /= np.linalg.norm(want_x[:, 6:10], axis=1, keepdims=True)
    np.testing.assert_array_equal(xs, want_x)
    np.testing.assert_array_equal(us, _interpolated(u, stages))
    np.testing.assert_array_equal(ss, _interpolated(s, stages))


def test_elapsed_warm_start_changes_the_next_solve_only_through_the_guess():
    a, b = QuadrotorNMPC(PARAMS), QuadrotorNMPC(PARAMS)
    first_a, first_b = a.solve(OFFSET, X_REF, U_REF), b.solve(OFFSET, X_REF, U_REF)
    np.testing.assert_array_equal(first_a.u0, first_b.u0)
    x1 = first_a.x_plan[0] + 0.2 * (first_a.x_plan[1] - first_a.x_plan[0])
    sa, sb = a.solve(x1, X_REF, U_REF), b.solve(x1, X_REF, U_REF, elapsed=0.01)
    assert np.abs(sa.u0 - sb.u0).max() > 1e-6  # RTI: the linearisation point is the guess


@pytest.mark.parametrize("reading, factor", [("per_axis", np.sqrt(2.0)), ("total", 1.0)])
def test_table8_amplitude_readings(reading, factor):
    wrench = one_minus_cos_wrench(force=10.0, torque=0.2, reading=reading)
    force, torque = wrench(2.5)  # the peak of a 5 s pulse
    assert np.linalg.norm(force) == pytest.approx(10.0 * factor)
    assert force[0] == pytest.approx(-force[2]) and force[1] == 0.0 and force[0] > 0  # x and -z
    assert np.linalg.norm(torque) == pytest.approx(0.2 * factor) and torque[0] == pytest.approx(torque[1])
    scenario = apply_overrides(
        get_scenario("ellipse_h_n1_v10_a20"), [("disturbance.force", 10.0), ("disturbance.reading", reading)]
    )
    assert np.linalg.norm(scenario.disturbance(2.5)[0]) == pytest.approx(10.0 * factor)
    with pytest.raises(TestbedError, match="amplitude reading"):
        one_minus_cos_wrench(force=1.0, reading="half")


def test_the_nmpc_state_comes_from_the_filtered_or_the_raw_channels():
    raw = {"position": np.ones(3), "velocity": np.zeros(3), "attitude": np.r_[1.0, 0, 0, 0], "gyro": np.zeros(3)}
    filt = {"position": 2 * np.ones(3), "velocity": np.ones(3), "attitude": np.r_[2.0, 0, 0, 0], "gyro": np.ones(3)}
    m = Measurement(0.0, raw, filt)
    np.testing.assert_array_equal(_state_from(m, states="raw")[:3], 1.0)
    x = _state_from(m, states="filtered")
    np.testing.assert_array_equal(x[:6], [2, 2, 2, 1, 1, 1])
    np.testing.assert_array_equal(x[6:10], [1, 0, 0, 0])  # renormalised
    with pytest.raises(TestbedError, match="nmpc_states"):
        CascadeConfig(nmpc_states="smoothed")


def test_controller_specs_rebuild_the_variant():
    name, options = split_spec("tightly-coupled[nmpc_states='filtered',nmpc.terminal_weights=(0.0, 1.0)]")
    assert name == "tightly-coupled" and options == (("nmpc_states", "filtered"), ("nmpc.terminal_weights", (0.0, 1.0)))
    spec = "loosely-coupled[warm_start='elapsed',nmpc.cost_scaling='integrated']"
    controller = make_controller(spec, get_scenario("race1"))
    assert controller.name == spec
    assert controller.config.warm_start == "elapsed" and controller.config.nmpc.cost_scaling == "integrated"
    terminal = make_controller("tightly-coupled-terminal-cost", get_scenario("race1"))
    assert terminal.config.nmpc.terminal_weights == NMPCConfig().state_weights
    with pytest.raises(TestbedError, match="options in"):
        make_controller("pd[gain=1]", get_scenario("hover_offset"))
    with pytest.raises(TestbedError, match="unknown parameter 'colour'"):
        make_controller("nmpc[colour=1]", get_scenario("race1"))


def test_terminal_cost_tables_fly_ours_with_and_without():
    from testbed.app.thesis.reproduce import OURS, OURS_TC, table_items

    assert {i.controller for i in table_items("table5.1")} == {OURS, OURS_TC}
    assert {i.scenario for i in table_items("table5.2")} == {"race1_slung_load", "race2_slung_load"}
    total = table_items("table8-total")
    assert len(total) == len(table_items("table8")) == 76 * 7 * 2
    assert all(dict(i.params).get("disturbance.reading") == "total" for i in total if i.params)


def test_the_defaults_are_the_faithful_readings():
    """(40) has no terminal cost; "All state measurements are filtered" (§VII-A); the warm start
    follows the elapsed time; the Table III tests relax the |F| <= |d| rows (§V-C)."""
    from testbed.app.thesis.wing_table3 import TABLE3_RESIDUE_BOUND

    assert NMPCConfig().terminal_weights == NO_TERMINAL_COST == (0.0,) * 13
    config = CascadeConfig()
    assert config.nmpc_states == "filtered" and config.warm_start == "elapsed"
    assert config.nmpc.terminal_weights == NO_TERMINAL_COST
    assert TABLE3_RESIDUE_BOUND == "off"
    controller = make_controller("tightly-coupled", get_scenario("race1"))
    assert controller.config == config


def test_a_shift_of_an_all_zero_plan_gives_nan_quaternions_as_numpy_not_an_error():
    layout = Layout.build(N)
    xs = layout.unpack(PlanShift(layout)(np.zeros(layout.nw), 0.3))[0]
    assert np.isnan(xs[:, 6:10]).all() and not np.isnan(np.delete(xs, np.s_[6:10], axis=1)).any()


@pytest.mark.parametrize("states", ["filtered", "raw"])
def test_the_nmpc_state_from_stacked_readings_is_the_one_from_their_dicts(states):
    """NmpcStage.state on a measurement the compiled segment made (testbed.core.StackedChannels: one
    gather) against the same readings as dicts (_state_from): the same bits, the filtered
    quaternion made unit alike; the specific-force attitude takes the dicts' path."""
    from controllers.nmpc_stage import NmpcStage
    from testbed.core import StackedChannels
    from testbed.core.quadrotor_params import QuadrotorParams

    rng = np.random.default_rng(4)
    slices = {"accelerometer": slice(0, 3), "gyro": slice(3, 6), "attitude": slice(6, 10),
              "rotor_speed": slice(10, 14), "position": slice(14, 17), "velocity": slice(17, 20)}  # fmt: skip
    stage = NmpcStage(QuadrotorParams(), CascadeConfig(nmpc_states=states))
    tilted = NmpcStage(QuadrotorParams(), CascadeConfig(nmpc_states=states, nmpc_attitude="specific_force"))
    for _ in range(50):
        raw, filtered = rng.normal(0.0, 2.0, 20), rng.normal(0.0, 2.0, 20)
        stacked = Measurement(0.1, StackedChannels(raw, slices), StackedChannels(filtered, slices))
        eager = Measurement(0.1, dict(stacked.raw.items()), dict(stacked.filtered.items()))
        got = stage.state(stacked)
        np.testing.assert_array_equal(got, _state_from(eager, "measured", states))
        assert got.shape == (13,) and not np.shares_memory(got, raw) and not np.shares_memory(got, filtered)
        np.testing.assert_array_equal(tilted.state(stacked), _state_from(eager, "specific_force", states))
    if states == "filtered":
        assert np.linalg.norm(got[6:10]) == pytest.approx(1.0, abs=1e-15)
