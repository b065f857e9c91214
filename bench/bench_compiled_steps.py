"""Issue 22 item 5, the design question: what calling MuJoCo from compiled code would save per step.

The loop's 2x needs its 500 Hz inner loop (sensors, INDI tick, plant step, logging) in one compiled
call between NMPC solves; this bench measures the floor of that idea on the RACE1 plant (its C
passive callback installed): ``mj_step`` every step and ``mj_forward`` plus a copy of the sensor
readings every second step, as the loop's sensor schedule does, with the position and velocity
logged, once from a Python loop through mujoco's bindings and once from a numba-compiled loop
calling libmujoco through ctypes (``MjModel._address``, ``MjData._address``). Alternating, 3
repetitions, one compile first; the two must give the same bits (printed). A measurement for the
design of the loop's compiled segment (``testbed/harness/segment.py``, which calls libmujoco the
same way), not the segment itself.

    .venv/bin/python bench/bench_compiled_steps.py [--steps 7100] [--repeats 3]
"""

from __future__ import annotations

import argparse
import ctypes
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench._machine import run_bench  # noqa: E402


def _libmujoco():
    import mujoco

    found = sorted(Path(mujoco.__file__).parent.glob("libmujoco.so*"))
    return ctypes.CDLL(str(found[0])) if found else None


def measurable_libmujoco():
    """libmujoco for a numba loop to call, or None (why printed): numba missing, no libmujoco.so."""
    try:
        import numba  # noqa: F401
    except ImportError:
        print("numba is not installed: nothing to measure")
        return None
    lib = _libmujoco()
    if lib is None:
        print("no libmujoco.so beside the mujoco package (not Linux?): nothing to measure")
    return lib


def _compiled_loop(lib):
    """The numba loop over libmujoco's mj_step / mj_forward (pointers passed as uint64)."""
    import numba

    step, forward = lib.mj_step, lib.mj_forward
    for fn in (step, forward):
        fn.argtypes, fn.restype = [ctypes.c_uint64, ctypes.c_uint64], None

    @numba.njit
    def loop(m, d, n, qpos, qvel, sensordata, states, readings):
        for k in range(n):
            if k % 2 == 0:
                forward(m, d)
                for i in range(sensordata.shape[0]):
                    readings[k // 2, i] = sensordata[i]
            for i in range(3):
                states[k, i] = qpos[i]
                states[k, 3 + i] = qvel[i]
            step(m, d)

    return loop


def _python_loop(mujoco, m, d, n, states, readings):
    for k in range(n):
        if k % 2 == 0:
            mujoco.mj_forward(m, d)
            readings[k // 2] = d.sensordata
        states[k, :3] = d.qpos[:3]
        states[k, 3:] = d.qvel[:3]
        mujoco.mj_step(m, d)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=7100, help="physics steps a repetition (RACE1: 7,105)")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    lib = measurable_libmujoco()
    if lib is None:
        return
    import mujoco

    from testbed.harness.scenarios import get_scenario

    plant, _, _, x0 = get_scenario("race1").build("mujoco", seed=0)
    m, d, n = plant.model, plant.data, args.steps
    compiled = _compiled_loop(lib)

    def fly(which: str) -> tuple[float, np.ndarray, np.ndarray]:
        plant.reset(x0)
        d.ctrl[:] = 1.01 * plant.state[13:17]  # a little above hover: the vehicle climbs
        states, readings = np.zeros((n, 6)), np.zeros(((n + 1) // 2, m.nsensordata))
        t0 = time.perf_counter()
        if which == "compiled":
            compiled(m._address, d._address, n, d.qpos, d.qvel, d.sensordata, states, readings)
        else:
            _python_loop(mujoco, m, d, n, states, readings)
        return time.perf_counter() - t0, states, readings

    fly("compiled")  # numba compiles here
    times: dict[str, list[float]] = {"python": [], "compiled": []}
    same = True
    for _ in range(args.repeats):
        t_py, s_py, r_py = fly("python")
        t_c, s_c, r_c = fly("compiled")
        times["python"].append(t_py)
        times["compiled"].append(t_c)
        same &= np.array_equal(s_py, s_c) and np.array_equal(r_py, r_c)
    per_step = {k: 1e6 * statistics.median(v) / n for k, v in times.items()}
    print(f"RACE1 plant, {n} steps (mj_step; mj_forward and the sensor copy every 2nd), {args.repeats} repetitions:")
    for k, us in per_step.items():
        print(f"  {k:9s} loop  {us:6.2f} us a step (median)")
    print(f"  python / compiled: {per_step['python'] / per_step['compiled']:.2f}x; the same bits: {same}")


if __name__ == "__main__":
    run_bench(main)
