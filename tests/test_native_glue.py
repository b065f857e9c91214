"""The glue of the fused INDI tick (controllers/indi/native.py): the switch, the parameter
record, the state seeding, the flat layouts, the interpreted fallback, against hand values and
the API path.

The fused tick and the API path's objects must agree from any seed, including "no previous
sample" (None), which the recorded-flight comparison in test_native_tick.py never starts from.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controllers.allocation import AllocationConfig
from controllers.indi import NmpcSetpoint, TiltPrioritizedGains, native
from controllers.quadrotor_cascade import LooselyCoupledController, TightlyCoupledController
from testbed.core import Measurement
from testbed.core.quadrotor_params import QuadrotorParams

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


_INTERPRETED = """
import json, sys
import numpy as np
from testbed.core import jit
from tests.test_native_glue import tick_outputs_on_random_samples
print(json.dumps({"path": jit.path(), "outputs": tick_outputs_on_random_samples().tolist()}))
"""


def tick_outputs_on_random_samples(n: int = 40) -> np.ndarray:
    """The fused tick's outputs and states on ``n`` random samples (both laws), (2 n, Y + S)."""
    rng = np.random.default_rng(11)
    rows = []
    for gains in (TiltPrioritizedGains(), None):
        tick = native.NativeTick(native.parameters(PARAMS, dt=0.004, gains=gains, allocation=AllocationConfig()))
        for _ in range(n):
            tick.seed(rotor_speed=rng.uniform(800, 1600, 4), rate=rng.normal(0, 1, 3), omega_prev=np.full(4, 1100.0))
            q = rng.normal(0, 1, 4)
            tick.step(
                specific_force=np.array([0.0, 0.0, 9.81]) + rng.normal(0, 2, 3),
                rate=rng.normal(0, 1, 3),
                rotor_speed=rng.uniform(800, 1600, 4),
                quat=q / np.linalg.norm(q),
                thrusts=rng.uniform(0.5, 4.0, 4),
                setpoint_rate=rng.normal(0, 1, 3),
                setpoint_quat=np.array([1.0, 0.0, 0.0, 0.0]),
            )
            rows.append(np.r_[tick.outputs, tick.state, tick.step_code])
    return np.array(rows)


@pytest.mark.parametrize(
    ("env", "path"),
    [
        ({"NUMBA_DISABLE_JIT": "1"}, "python: NUMBA_DISABLE_JIT=1"),
        ({"TESTBED_BLOCK_NUMBA": "1"}, "python: numba cannot"),
    ],
)
def test_the_laws_run_interpreted_without_numba_with_the_same_results(env, path):
    """numba switched off (its own NUMBA_DISABLE_JIT) or not importable: the same Python source
    runs interpreted and gives the compiled tick's results (to rounding: the interpreter's
    math.hypot is not libm's), and provenance says which ran."""
    import json
    import os
    import subprocess
    import sys

    code = _INTERPRETED
    if "TESTBED_BLOCK_NUMBA" in env:  # a broken install: importing numba fails
        code = "import sys; sys.modules['numba'] = None\n" + code
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=240,
        env={**os.environ, **env},
        cwd=str(Path(__file__).resolve().parents[1]),
        check=True,
    )
    got = json.loads(out.stdout.splitlines()[-1])
    assert got["path"].startswith(path)
    assert ("numba cannot be imported" in out.stderr) is ("TESTBED_BLOCK_NUMBA" in env)  # one warning, named
    interpreted, compiled = np.array(got["outputs"]), tick_outputs_on_random_samples()
    assert set(compiled[:, -1]) >= {native.OK, native.SATURATED}
    np.testing.assert_allclose(interpreted, compiled, rtol=1e-12, atol=1e-12)


def test_the_tick_records_what_ran():
    from testbed.core import cbuild, jit

    native.NativeTick.build(PARAMS, dt=0.004, gains=None, allocation=AllocationConfig())
    assert cbuild.loaded()["indi_tick"] == jit.path()
    assert jit.path().startswith("numba ") == jit.compiled()


def test_parameter_record_by_hand():
    gains = TiltPrioritizedGains(k_r=1.5, k_y=0.7, rho=0.5, k_omega=(0.1, 0.2, 0.4), tilt_torque_floor=0.05)
    p = native.parameters(PARAMS, dt=0.004, gains=gains, allocation=AllocationConfig(dt=0.008))[0]
    assert (p["mass"], p["thrust_coeff"], p["dt"]) == (PARAMS.mass, PARAMS.thrust_coeff, 0.004)
    np.testing.assert_array_equal(p["inertia"], PARAMS.inertia)
    np.testing.assert_array_equal(p["G1"], PARAMS.G1)
    np.testing.assert_array_equal(p["G2z"], PARAMS.G2[3])
    np.testing.assert_array_equal(p["K_yaw"], PARAMS.G2[3] / 0.008)  # the allocation's own Δt
    np.testing.assert_allclose(p["G1_inv3"] @ PARAMS.G1[:3], np.eye(4) - np.outer(p["spin"], p["spin"]) / 4, atol=1e-12)
    assert (p["u_min"], p["u_max"]) == (PARAMS.thrust_min, PARAMS.thrust_max)
    assert (p["w_min"], p["w_max"]) == (PARAMS.rotor_speed_min, PARAMS.rotor_speed_max)
    assert (p["k_r"], p["k_y"], p["rho"], p["torque_floor"], p["flip_angle"]) == (1.5, 0.7, 0.5, 0.05, np.pi / 2)
    np.testing.assert_array_equal(p["k_omega"], [0.1, 0.2, 0.4])
    assert p["normalise"] and p["tilt_law"] and p["rotor_acceleration_term"]
    # the allocation without G2: zeros; no gains: the defaults, flagged attitude-only
    q = native.parameters(PARAMS, dt=0.004, gains=None, allocation=AllocationConfig(rotor_acceleration_term=False))[0]
    np.testing.assert_array_equal(q["K_yaw"], 0.0)
    assert not q["tilt_law"]
    d = TiltPrioritizedGains()
    assert (q["k_r"], q["k_y"], q["rho"], q["torque_floor"]) == (d.k_r, d.k_y, d.rho, d.tilt_torque_floor)
    r = native.parameters(PARAMS, dt=0.004, gains=None, allocation=AllocationConfig(), rotor_acceleration_term=False)
    assert not r[0]["rotor_acceleration_term"]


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
    np.testing.assert_array_equal(compiled[0], reference[0])  # the same laws in the same order: the same bits
    for key in ("thrust_cmd", "force_ext", "torque_ext"):
        np.testing.assert_array_equal(compiled[1][key], reference[1][key], err_msg=key)


def test_the_flat_layouts_tile_their_arrays():
    """S, X and Y are laid out once, in laws.py, and native.py's names point into them: every
    slot of each array is named exactly once (a slot moved or resized onto another is caught)."""
    from controllers.indi import laws

    def tiles(slots, size):
        covered = np.zeros(size, int)
        for where in slots:
            covered[where] += 1
        return np.all(covered == 1)

    assert tiles(native.X.values(), laws.X_SIZE)
    assert tiles(native.Y.values(), laws.Y_SIZE)
    assert tiles([native.S_HAVE_W, native.S_W, native.S_HAVE_G, native.S_G, native.S_CMD], laws.S_SIZE)
    assert (laws.S_SIZE, laws.X_SIZE, laws.Y_SIZE) == (13, 25, 31)


def test_laws_numba_cannot_cache_still_compile_with_one_warning():
    """A module numba finds no cache folder for (here: one with no source file) is compiled
    anyway, uncached, with one warning naming the fix, instead of failing at import."""
    import types
    import warnings

    from testbed.core import jit

    if not jit.compiled():
        pytest.skip(f"the laws run interpreted here ({jit.path()})")
    module = types.ModuleType("uncachable_laws")
    exec("def twice(x):\n    return 2.0 * x\n\ndef four_times(x):\n    return twice(twice(x))\n", module.__dict__)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        jit.compile_module(module.__dict__)
    assert module.four_times(1.5) == 6.0
    assert hasattr(module.four_times, "overloads")  # numba's, not the Python function
    messages = [str(w.message) for w in caught if "cannot cache uncachable_laws" in str(w.message)]
    assert len(messages) == 1 and "NMPC_CODEGEN_CACHE" in messages[0]


def test_a_wing_process_does_not_import_numba():
    """numba's import and first cache load cost ~0.7 s of a process start: a process that flies the
    wing (naming scenarios, building its controller and plant) must not pay them; a quadrotor
    flight's reference does (its interpolation is a compiled law)."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from testbed.app.controller_registry import make_controller\n"
        "from testbed.harness.scenarios import get_scenario\n"
        "sc = get_scenario('wing_gust_27'); make_controller('wing-nmpc', sc); sc.build('mujoco', seed=0)\n"
        "print('numba' in sys.modules)\n"
        "get_scenario('race1').build('mujoco', seed=0)[2].horizon(0.0, 0.05, 20)\n"
        "print('numba' in sys.modules)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=240, check=True,
        cwd=str(Path(__file__).resolve().parents[1]),
    )  # fmt: skip
    assert out.stdout.split() == ["False", "True"]
