"""The ctypes glue of the compiled INDI tick (controllers/indi/native.py): the switch, the
parameter vector's layout, the state seeding, against hand values and the Python reference.

The compiled tick and the Python objects must agree from any seed, including "no previous
sample" (None), which the recorded-flight comparison in test_native_tick.py never starts from.
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers.allocation import AllocationConfig
from controllers.indi import NmpcSetpoint, TiltPrioritizedGains, native
from controllers.quadrotor_cascade import LooselyCoupledController, TightlyCoupledController
from testbed.core import Measurement
from testbed.core.quadrotor_params import QuadrotorParams

pytestmark = pytest.mark.skipif(native._library() is None, reason="no C compiler: the Python path runs")

PARAMS = QuadrotorParams()


@pytest.mark.parametrize(("value", "on"), [(None, True), ("1", True), ("yes", True), ("0", False)])
def test_the_environment_switch(monkeypatch, value, on):
    if value is None:
        monkeypatch.delenv("TESTBED_NATIVE_TICK", raising=False)
    else:
        monkeypatch.setenv("TESTBED_NATIVE_TICK", value)
    assert native.enabled() is on
    tick = native.NativeTick.build(PARAMS, dt=0.004, gains=None, allocation=AllocationConfig())
    assert (tick is not None) is on
    if on:
        assert tick.step_code == native.OK  # nothing has failed yet


def test_no_library_means_the_python_path(monkeypatch):
    """Without a compiled library (no C compiler) build gives None: the cascade then runs the
    Python reference."""
    monkeypatch.setattr(native, "_library", lambda: None)
    assert native.NativeTick.build(PARAMS, dt=0.004, gains=None, allocation=AllocationConfig()) is None
    assert TightlyCoupledController().native is None


def test_parameter_vector_layout_by_hand():
    gains = TiltPrioritizedGains(k_r=1.5, k_y=0.7, rho=0.5, k_omega=(0.1, 0.2, 0.4), tilt_torque_floor=0.05)
    p = native.parameter_vector(PARAMS, dt=0.004, gains=gains, allocation=AllocationConfig(dt=0.008))
    assert p.shape == (native.P_SIZE,) and p.dtype == np.float64 and p.flags["C_CONTIGUOUS"]
    np.testing.assert_array_equal(p[:5], [PARAMS.mass, PARAMS.thrust_coeff, *PARAMS.inertia])
    assert p[5] == 0.004
    np.testing.assert_array_equal(p[6:22], PARAMS.G1.ravel())
    np.testing.assert_array_equal(p[22:26], PARAMS.G2[3])
    np.testing.assert_array_equal(p[26:30], PARAMS.G2[3] / 0.008)  # the allocation's own Δt
    np.testing.assert_array_equal(p[-11:], [1.5, 0.7, 0.5, 0.1, 0.2, 0.4, 1.0, 0.05, np.pi / 2, 1.0, 1.0])
    assert p[-3] == np.pi / 2 and p[-2] == 1.0 and p[-1] == 1.0  # trigger, G2 in (49) by default, tilt law on
    # the allocation without G2: zeros; no gains: the defaults, flagged attitude-only
    q = native.parameter_vector(
        PARAMS, dt=0.004, gains=None, allocation=AllocationConfig(rotor_acceleration_term=False)
    )
    np.testing.assert_array_equal(q[26:30], 0.0)
    assert q[-1] == 0.0
    d = TiltPrioritizedGains()
    np.testing.assert_array_equal(q[-11:-3], [d.k_r, d.k_y, d.rho, *d.k_omega, 1.0, d.tilt_torque_floor])
    r = native.parameter_vector(
        PARAMS, dt=0.004, gains=None, allocation=AllocationConfig(), rotor_acceleration_term=False
    )
    assert r[-2] == 0.0


def test_seed_writes_the_state_layout():
    tick = native.NativeTick.build(PARAMS, dt=0.004, gains=None, allocation=AllocationConfig())
    tick.state[:] = 7.0
    tick.seed(rotor_speed=None, rate=None, omega_prev=np.array([1.0, 2.0, 3.0, 4.0]))
    np.testing.assert_array_equal(tick.state, [0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 2, 3, 4])
    tick.seed(rotor_speed=np.array([5.0, 6.0, 7.0, 8.0]), rate=np.array([0.1, 0.2, 0.3]), omega_prev=np.zeros(4))
    np.testing.assert_array_equal(tick.state, [1, 5, 6, 7, 8, 1, 0.1, 0.2, 0.3, 0, 0, 0, 0])


def _measurement(rng):
    return Measurement(
        time=0.0,
        raw={},
        filtered={
            "accelerometer": np.array([0.3, -0.2, 9.7]) + rng.normal(0, 1, 3),
            "gyro": rng.normal(0, 1, 3),
            "rotor_speed": np.full(4, 1100.0) + rng.normal(0, 100, 4),
            "attitude": np.array([0.99, 0.05, -0.08, 0.1]) / np.linalg.norm([0.99, 0.05, -0.08, 0.1]),
        },
    )


@pytest.mark.parametrize("cls", [TightlyCoupledController, LooselyCoupledController])
@pytest.mark.parametrize("seeded", ["none", "rotor", "gyro", "both"])
def test_compiled_tick_matches_python_from_any_seed(cls, seeded):
    """Reset the Python finite differences to a seed or to None, hand the state to the compiled
    tick, and run one sample both ways: the same rotor command and residues."""
    rng = np.random.default_rng(4)
    ctrl = cls()
    tick = ctrl.native
    m = _measurement(rng)
    f = m.filtered
    setpoint = NmpcSetpoint(
        thrusts=np.array([1.9, 1.7, 2.0, 1.8]), rate=np.array([0.1, 0.0, -0.1]), quat=np.array([1.0, 0, 0, 0])
    )
    rotor = f["rotor_speed"] - 3.0 if seeded in ("rotor", "both") else None
    gyro = f["gyro"] - 0.01 if seeded in ("gyro", "both") else None
    ctrl.inner.reset(rotor_speed=rotor, rate=gyro)
    ctrl.allocator.reset(omega_prev=f["rotor_speed"])
    ctrl._python_to_native()
    compiled = ctrl._indi_native(0.0, m, setpoint)
    assert tick.step_code == native.OK
    ctrl.native = None
    ctrl.inner.reset(rotor_speed=rotor, rate=gyro)
    ctrl.allocator.reset(omega_prev=f["rotor_speed"])
    if hasattr(ctrl, "tightener"):
        ctrl.tightener.reset()
    reference = ctrl._indi_python(0.0, m, setpoint)
    np.testing.assert_allclose(compiled[0], reference[0], rtol=1e-12)
    for key in ("thrust_cmd", "force_ext", "torque_ext"):
        np.testing.assert_allclose(compiled[1][key], reference[1][key], rtol=1e-10, atol=1e-12, err_msg=key)


def test_the_flat_layouts_have_one_source():
    """P, S, X and Y are laid out once, in native.py: the C gets them as generated enums (a slot
    moved in the Python list moves in the C too) and native_tick.c writes none of its own."""
    import re

    from controllers.indi import native

    enums = native.c_layout()
    for prefix, layout in native.LAYOUTS.items():
        start = 0
        for name, size in layout:
            assert f"{prefix}_{name} = {start}," in enums
            start += size
        assert f"{prefix}_SIZE = {start} }};" in enums
    assert (native.P_SIZE, native.S_SIZE, native.X_SIZE, native.Y_SIZE) == (61, 13, 25, 30)
    source = native.SOURCE.read_text()
    assert not re.search(r"\benum\s*\{\s*[PSXY]_", source), "native_tick.c declares a layout of its own"
    assert native.offsets(native.S_LAYOUT)["CMD"] == native.S_CMD == slice(9, 13)
