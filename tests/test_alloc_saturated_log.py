"""The cascades log ``alloc_saturated`` at every INDI sample: 1 where the rotor command that sample
sends sits on a rotor-speed bound. Checked against the command log itself (an independent
record: the loop logs what the plant was sent), on both INDI paths, under a 15 N / 0.5 N m pulse
that drives rotors onto their bounds. (The key once read an info entry the allocator never
set, so it was always 0.)"""

import numpy as np
import pytest

from controllers.allocation import RotorAllocator
from testbed.app.controller_registry import make_controller
from testbed.core.quadrotor_params import QuadrotorParams
from testbed.harness.runner import run_scenario
from testbed.harness.scenarios import get_scenario, one_minus_cos_wrench

INDI_PERIOD = 0.004  # s, 250 Hz


def test_saturation_flags_the_rotors_on_either_bound():
    p = QuadrotorParams()
    lo, hi = p.rotor_speed_min, p.rotor_speed_max
    low, high = RotorAllocator(p).saturation(np.array([lo, hi, 0.5 * (lo + hi), hi * (1 - 1e-12)]))
    np.testing.assert_array_equal(low, [True, False, False, False])
    np.testing.assert_array_equal(high, [False, True, False, True])  # within 1e-9 of the upper bound


@pytest.mark.parametrize("native_tick", ["1", "0"])
@pytest.mark.parametrize("controller", ["tightly-coupled", "loosely-coupled"])
def test_alloc_saturated_matches_the_commands_sent(monkeypatch, controller, native_tick):
    monkeypatch.setenv("TESTBED_NATIVE_TICK", native_tick)
    scenario = get_scenario("hover_offset").with_(
        duration=0.6,
        initial_offset=(0.0, 0.0, 0.0),
        disturbance=one_minus_cos_wrench(force=15.0, torque=0.5, duration=1.0),
    )
    ctrl = make_controller(controller, scenario)
    assert (ctrl.native is not None) == (native_tick == "1")
    r = run_scenario(scenario, ctrl)
    assert r.finished, r.reason
    s, p = r.series, scenario.controller_params
    t, flag = s["ctrl_time"], s["ctrl_alloc_saturated"]
    sample = np.isfinite(flag) & (np.abs(t / INDI_PERIOD - np.round(t / INDI_PERIOD)) < 1e-6)
    rows = np.searchsorted(s["time"], t[sample] - 1e-9)  # the command logged at the sample's time
    cmd = s["command"][rows]
    tol = 1e-9 * p.rotor_speed_max
    on_bound = np.any((cmd <= p.rotor_speed_min + tol) | (cmd >= p.rotor_speed_max - tol), axis=1)
    np.testing.assert_array_equal(flag[sample], on_bound.astype(float))
    assert 20 < on_bound.sum() < on_bound.size  # the pulse saturates some samples, not all
