"""Issue 22 item 5, the design question, one step further than bench_compiled_steps.py: what the
physics steps between two NMPC solves would cost as one compiled segment, with the same bits.

On the RACE1 plant (its C passive callback installed) and the RACE1 sensor suite, with the
tightly coupled controller's INDI tick following a fixed NMPC plan (hover, a little thrust above
it: no NMPC solve, which stays in Python in any design), every physics step does what the flights
do between solves:

* every 2nd step (250 Hz): ``mj_forward``, the readings stacked in the suite's channel order, its
  bias added, the Butterworth step (the C of ``testbed/core/sos_filter.c``), then the INDI sample
  (``controllers.indi.laws.indi_sample``, the flights' compiled call) and its rotor command;
* every step: the state and command logged, ``mj_step``.

Once through the project's Python objects (``SensorSuite.tick``, ``NativeTick.sample``, the
plant's command check and step: what ``simulate()`` runs for these steps, less the controller's
info dict and the NMPC) and once as one numba-compiled loop calling libmujoco and the filter's C
through ctypes and the INDI law directly. Alternating, 3 repetitions, one compile first; the two
must give the same bits (printed). The measurement the design of the loop's compiled segment
started from (docs/FINDINGS.md F17 round 8); the segment itself is ``testbed/harness/segment.py``,
timed in the flights by ``bench/bench_loop.py`` (round 9).

    .venv/bin/python bench/bench_compiled_segment.py [--steps 7100] [--repeats 3] [--noise]

``--noise``: the suite with the datasheet noise on every channel, drawn up front for the compiled
loop from the same generator, sample by sample and channel by channel as the suite draws them; 2,500
steps by default (5 s: with noise and no position loop on the fixed plan, the vehicle drifts down to
the floor after about 10 s).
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
from bench.bench_compiled_steps import measurable_libmujoco  # noqa: E402


def _compiled_segment(lib, sos_fn):
    """The numba loop: MuJoCo and the filter's C through ctypes (pointers as uint64), the INDI law."""
    import numba

    from controllers.indi import laws

    step, forward = lib.mj_step, lib.mj_forward
    for fn in (step, forward):
        fn.argtypes, fn.restype = [ctypes.c_uint64, ctypes.c_uint64], None
    sos = ctypes.CFUNCTYPE(None, ctypes.c_int, ctypes.c_int, *[ctypes.c_uint64] * 4)(
        ctypes.cast(sos_fn, ctypes.c_void_p).value
    )
    sample = laws.indi_sample
    ok = laws.TICK_OK
    y_omega = laws.Y_OMEGA

    @numba.njit
    def segment(m, d, n, every, qpos, qvel, ctrl, sensordata, source, index, noise, bias, coef, zi, fstate, raw,
                filt, P, S, X, Y, plan0, plan1, u0, w_lo, w_hi, states, commands):  # fmt: skip
        dim = raw.shape[1]
        n_sections = coef.shape[0]
        x = np.empty(dim)
        y = np.empty(dim)
        j = 0
        for k in range(n):
            if k % every == 0:
                forward(m, d)
                for c in range(dim):
                    v = sensordata[index[c]] if source[c] == 0 else qvel[index[c]]
                    x[c] = (v + noise[j, c]) + bias[c]  # the suite's order: reading + noise, then + bias
                if j == 0:  # the filter starts at the steady state of its first sample
                    for s in range(n_sections):
                        for r in range(2):
                            for c in range(dim):
                                fstate[s, r, c] = zi[s, r] * x[c]
                sos(n_sections, dim, coef.ctypes.data, fstate.ctypes.data, x.ctypes.data, y.ctypes.data)
                for c in range(dim):
                    raw[j, c] = x[c]
                    filt[j, c] = y[c]
                code = sample(P, S, X, Y, y[0:3], y[3:6], y[16:20], y[12:16], u0, plan0, plan1, 0.0)
                if code != ok:
                    return k  # the saturated path or an invalid input: Python's, in any design
                for i in range(4):  # the plant's command check: within the bounds, kept
                    w = Y[y_omega + i]
                    ctrl[i] = w_lo if w < w_lo else w_hi if w > w_hi else w
                j += 1
            for i in range(7):
                states[k, i] = qpos[i]
            for i in range(6):
                states[k, 7 + i] = qvel[i]
            for i in range(4):
                commands[k, i] = ctrl[i]
            step(m, d)
        return n

    return segment


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=None, help="physics steps a repetition (7100; 2500 with --noise)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--noise", action="store_true", help="the suite with the datasheet noise (drawn up front)")
    args = ap.parse_args()
    lib = measurable_libmujoco()
    if lib is None:
        return
    from controllers.quadrotor_cascade import TightlyCoupledController
    from testbed.core import Command
    from testbed.harness.scenarios import get_scenario

    scenario = get_scenario("race1")
    if args.noise:
        import dataclasses

        from testbed.harness.plants.quadrotor_sensors import quadrotor_sensors

        scenario = dataclasses.replace(scenario, sensors=quadrotor_sensors(noise=True))
    plant, suite, _, x0 = scenario.build("mujoco", seed=0)
    names = suite.channel_names
    if names != ("accelerometer", "gyro", "position", "velocity", "attitude", "rotor_speed") or not suite._direct:
        print(f"the RACE1 suite is not the one this bench was written for: {names}")
        return
    filt = suite._filter
    if filt._compiled is None:
        print("the sensor filter's C is not built: nothing to measure")
        return
    tick = TightlyCoupledController(scenario.controller_params).native
    m, d = plant.model, plant.data
    n = args.steps or (2500 if args.noise else 7100)
    every = suite.period
    p = plant.params
    hover = plant.hover_state()
    plan = np.zeros(13)
    plan[6:10], plan[10:13] = hover[6:10], 0.0
    u0 = np.full(4, 1.02 * p.hover_thrust)  # a little above hover: the vehicle climbs
    # where each stacked channel comes from: sensordata (0) or qvel (1), and its index there
    source, index = [], []
    for name in names:
        if name == "rotor_speed":
            source += [1] * 4
            index += [6, 7, 8, 9]
        else:
            sl = plant._sensor[name]
            source += [0] * (sl.stop - sl.start)
            index += list(range(sl.start, sl.stop))
    source, index = np.array(source), np.array(index)
    segment = _compiled_segment(lib, filt._compiled._fn)

    def fly(which: str):
        plant.reset(x0)
        suite.reset(np.random.default_rng(0))
        tick.seed(rotor_speed=None, rate=None, omega_prev=plant.state[13:17])
        states, commands = np.zeros((n, 13)), np.zeros((n, 4))
        samples = (n + every - 1) // every
        raw, filtered = np.zeros((samples, 20)), np.zeros((samples, 20))
        t0 = time.perf_counter()
        if which == "compiled":
            # the suite's draws, made up front: per sample, channel by channel (one batch is the
            # same numbers as the draws one by one), scaled by each channel's std as the suite does
            noise = np.zeros((samples, 20))
            rng = np.random.default_rng(0)
            for j in range(samples):
                for sl, ch in suite._noisy:
                    noise[j, sl] = rng.normal(0.0, 1.0, ch.spec.dim) * ch.noise_std
            fstate = np.zeros((filt.sos.shape[0], 2, 20))
            done = segment(
                m._address, d._address, n, every, d.qpos, d.qvel, d.ctrl, d.sensordata, source, index, noise,
                suite._bias, filt._compiled._coef, filt._zi_unit, fstate, raw, filtered, tick.parameters, tick.state,
                tick.inputs, tick.outputs, plan, plan, u0, p.rotor_speed_min, p.rotor_speed_max, states, commands,
            )  # fmt: skip
        else:
            done, j, command = n, 0, None
            for k in range(n):
                measurement = suite.tick(k, plant.read_sensors)
                if measurement is not None:
                    f = measurement.filtered
                    code = tick.sample(
                        f["accelerometer"], f["gyro"], f["rotor_speed"], f["attitude"], u0, plan, plan, 0.0
                    )
                    if code != 0:
                        done = k
                        break
                    command = Command(tick.outputs[15:19].copy(), {})
                    raw[j] = np.concatenate(list(measurement.raw.values()))
                    filtered[j] = np.concatenate(list(measurement.filtered.values()))
                    j += 1
                state = plant.state
                states[k, :7] = state[[0, 1, 2, 6, 7, 8, 9]]
                states[k, 7:] = np.r_[state[3:6], state[10:13]]
                plant.step(command)
                commands[k] = d.ctrl
        return time.perf_counter() - t0, done, (states, commands, raw, filtered)

    fly("compiled")  # numba compiles here
    times: dict[str, list[float]] = {"python": [], "compiled": []}
    same, finished = True, True
    for _ in range(args.repeats):
        t_py, n_py, out_py = fly("python")
        t_c, n_c, out_c = fly("compiled")
        times["python"].append(t_py)
        times["compiled"].append(t_c)
        finished &= n_py == n_c == n
        same &= all(np.array_equal(a, b) for a, b in zip(out_py, out_c))
    per_step = {k: 1e6 * statistics.median(v) / n for k, v in times.items()}
    print(
        f"RACE1 plant and sensors{' with noise' if args.noise else ''}, INDI on a fixed hover plan, {n} steps "
        f"(a sample every {every} steps), {args.repeats} repetitions:"
    )
    for k, us in per_step.items():
        print(f"  {k:9s} segment {us:6.2f} us a step (median)")
    print(
        f"  python / compiled: {per_step['python'] / per_step['compiled']:.2f}x; every step flown: {finished}; "
        f"the same bits: {same}"
    )


if __name__ == "__main__":
    run_bench(main)
