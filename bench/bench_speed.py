"""Issue 14's numbers in one run: NMPC solvers, loop real-time factors, plant step, Table VIII throughput.

1. NMPC median / p99 [ms] of each solver on the same problems, and the ratio to casadi + Ipopt:
   the quadrotor's on NMPC problems recorded in a tightly coupled RACE1 flight (each solver
   warm-starts from its own previous solution), RTI + HPIPM on the AVX2 BLASFEO (where installed,
   controllers/nmpc/blasfeo.py) and on casadi's generic BLASFEO (another process: one BLASFEO per
   process), Ipopt; the wing's on its closed loop at 27 m/s (bench_wing_nmpc.py's set-up).
2. RACE1 real-time factor per controller (nmpc, loosely coupled, tightly coupled), the median of
   three flights (their spread beside it), each in a fresh process: loop only (the loop's own wall
   clock) and whole process (start-up, imports, build, run, metrics), for the fused INDI tick
   and (tightly coupled) the API path's (the same laws one by one, ``TESTBED_NATIVE_TICK=0``).
3. The quadrotor plant step with sensors, drag and the slung-load cable (the loop's per-step
   work: sensor tick, mj_step with the passive callback, exit checks, cable log) against a truly
   bare mj_step of the same model (fresh MjData, no Python callback installed).
4. Table VIII throughput on 1 and 2 workers from a fixed sample of its items (every 76th of 1,064)
   and the whole table's time extrapolated from it.

Every figure comes with the load averages when it was measured and every section with the machine
(CPU model, cores: ``bench/_machine.py``): the machine is shared, and only ratios measured side by
side are comparable.

    .venv/bin/python bench/bench_speed.py [--quick] [--sections nmpc loop plant table8]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "osmesa")
from bench._machine import load, machine, run_bench  # noqa: E402


def stats_ms(times) -> tuple[float, float]:
    t = 1e3 * np.asarray(times)
    return float(np.median(t)), float(np.percentile(t, 99))


# ------------------------------------------------------------------------------------- 1. NMPC
def record_problems(path: Path, n: int) -> None:
    """The first ``n`` NMPC problems of a tightly coupled RACE1 flight, saved to ``path``."""
    from testbed.app.controller_registry import make_controller
    from testbed.harness.runner import run_scenario
    from testbed.harness.scenarios import get_scenario

    sc = get_scenario("race1")
    ctrl = make_controller("tightly-coupled", sc)
    solver = ctrl.nmpc.solver
    rec: dict[str, list] = {k: [] for k in ("x0", "x_ref", "u_ref", "rate", "u_lo", "u_hi")}
    solve = solver.solve

    def recording(x0, x_ref, u_ref, *, rate_bound=None, u_bounds=None, **kw):
        if len(rec["x0"]) < n:
            lo, hi = u_bounds if u_bounds is not None else (np.full(4, np.nan), np.full(4, np.nan))
            for key, v in zip(rec, (x0, x_ref, u_ref, rate_bound, lo, hi)):
                rec[key].append(np.array(v, dtype=float))
        return solve(x0, x_ref, u_ref, rate_bound=rate_bound, u_bounds=u_bounds, **kw)

    solver.solve = recording
    run_scenario(sc, ctrl, plant="mujoco", seed=0)
    np.savez(path, **{k: np.array(v) for k, v in rec.items()})


def replay(path: Path, solver_name: str) -> dict:
    """Solve the recorded problems in order with one solver -> times [s], u0s and (HPIPM's OCP
    interface) QP iterations. ``solver_name``: "ipopt", "rti" (the default NMPC: HPIPM's OCP
    interface) or "rti-conic" (casadi's conic layer over HPIPM)."""
    from controllers.nmpc import IpoptNMPC, NMPCConfig, QuadrotorNMPC, blasfeo
    from testbed.core.quadrotor_params import QuadrotorParams

    problems = dict(np.load(path))  # in memory: reading the npz per problem would time the zip too
    cls = IpoptNMPC if solver_name == "ipopt" else QuadrotorNMPC
    solver = cls(QuadrotorParams(), NMPCConfig(qp_interface="conic" if solver_name == "rti-conic" else "ocp"))
    ocp = getattr(solver, "_ocp", None)
    times, u0, qp_iter = [], [], []
    for i in range(len(problems["x0"])):
        lo, hi = problems["u_lo"][i], problems["u_hi"][i]
        bounds = None if np.isnan(lo).any() else (lo, hi)
        sol = solver.solve(
            problems["x0"][i],
            problems["x_ref"][i],
            problems["u_ref"][i],
            rate_bound=problems["rate"][i],
            u_bounds=bounds,
        )
        times.append(sol.solve_time)
        u0.append(sol.u0.tolist())
        if ocp is not None:
            qp_iter.append(float(ocp.stats[0]))
    out = {"times": times, "u0": u0, "blasfeo_avx2": blasfeo.activate()}
    return out | ({"qp_iter": qp_iter} if ocp is not None else {})


def in_subprocess(function: str, *args, env: dict | None = None) -> dict:
    code = f"import json, sys; sys.path.insert(0, {str(ROOT)!r}); from bench.bench_speed import {function}; " + (
        f"print('RESULT' + json.dumps({function}(*{list(args)!r})))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env={**os.environ, **(env or {})}, check=True
    )
    return json.loads(next(line for line in out.stdout.splitlines() if line.startswith("RESULT"))[6:])


def replay_path(path: str, solver_name: str) -> dict:
    return replay(Path(path), solver_name)


def section_nmpc(quick: bool) -> None:
    n = 150 if quick else 400
    print(f"\n== 1. NMPC solve time on the same problems ({machine()})")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "problems.npz"
        record_problems(path, n)
        results = {
            "rti (AVX2 BLASFEO)": in_subprocess("replay_path", str(path), "rti"),
            "rti, casadi's conic layer (AVX2 BLASFEO)": in_subprocess("replay_path", str(path), "rti-conic"),
            "rti (generic BLASFEO)": in_subprocess("replay_path", str(path), "rti", env={"TESTBED_BLASFEO": "generic"}),
            "ipopt": in_subprocess("replay_path", str(path), "ipopt"),
        }
    if not results["rti (AVX2 BLASFEO)"]["blasfeo_avx2"]:
        results["rti (AVX2 BLASFEO: not installed, generic)"] = results.pop("rti (AVX2 BLASFEO)")
    ipopt_med, ipopt_p99 = stats_ms(results["ipopt"]["times"])
    u_ref = np.array(results["ipopt"]["u0"])
    print(f"quadrotor, {n} problems of a tightly coupled RACE1 flight ({load()}):")
    print(
        f"  {'solver':40s} {'median ms':>10s} {'p99 ms':>8s} {'x Ipopt (median)':>17s} {'max |u0 - u0_ipopt| N':>22s}"
    )
    for name, r in results.items():
        med, p99 = stats_ms(r["times"])
        du = np.abs(np.array(r["u0"]) - u_ref).max()
        print(f"  {name:40s} {med:10.3f} {p99:8.3f} {ipopt_med / med:17.1f} {du:22.2e}")
    section_wing_nmpc(quick)


def section_wing_nmpc(quick: bool) -> None:
    from controllers.wing import WingIpoptNMPC, WingNMPC, WingNMPCConfig
    from testbed.core import Command
    from testbed.core.wing_params import wing_params
    from testbed.harness.plants.wing_analytic import AnalyticWingPlant
    from testbed.harness.plants.wing_plant_base import INITIAL_STATE

    U, solves = 27.0, 100 if quick else 267
    params, config = wing_params(), WingNMPCConfig()
    fast, ipopt = WingNMPC(params, config), WingIpoptNMPC(params, config)
    plant = AnalyticWingPlant(params=params, conditions=U)
    plant.reset(INITIAL_STATE)
    per_solve = int(round(config.period / plant.dt))
    times = {"rti": [], "ipopt": []}
    for _ in range(solves):
        x0 = plant.state
        a, b = fast.solve(x0, U=U), ipopt.solve(x0, U=U)
        times["rti"].append(a.solve_time)
        times["ipopt"].append(b.solve_time)
        for _ in range(per_solve):
            plant.step(Command(a.u0))
    (rm, rp), (im, ip) = stats_ms(times["rti"]), stats_ms(times["ipopt"])
    print(f"wing, {solves} closed-loop solves at U = {U:g} m/s ({load()}):")
    print(f"  rti    median {rm:.3f} ms, p99 {rp:.3f} ms;  ipopt median {im:.3f} ms, p99 {ip:.3f} ms")
    print(f"  ratio ipopt / rti: median {im / rm:.1f}x")


# ------------------------------------------------------------------------------------- 2. loop
def race1_run(controller: str) -> dict:
    """One RACE1 flight in this process -> loop RTF, simulated time, NMPC median."""
    from testbed.app.controller_registry import make_controller
    from testbed.harness.runner import run_scenario
    from testbed.harness.scenarios import get_scenario

    sc = get_scenario("race1")
    result = run_scenario(sc, make_controller(controller, sc), plant="mujoco", seed=0)
    m = result.metrics
    return {k: float(m.get(k, np.nan)) for k in ("real_time_factor", "simulated_time", "solve_time_median")} | {
        "avg_position_error": float(m["avg_position_error"])
    }


def section_loop(quick: bool) -> None:
    repeats = 1 if quick else 3
    print(f"\n== 2. RACE1 real-time factor, one fresh process per flight, median of {repeats} ({machine()})")
    cases = [("nmpc", {}), ("loosely-coupled", {}), ("tightly-coupled", {})]
    if not quick:
        cases.append(("tightly-coupled", {"TESTBED_NATIVE_TICK": "0"}))
    print(
        f"  {'controller':38s} {'loop x':>7s} {'(min-max)':>11s} {'process x':>9s} {'NMPC med ms':>11s} "
        f"{'avg pos err m':>19s}  load"
    )
    for controller, env in cases:
        loop, process, nmpc = [], [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            r = in_subprocess("race1_run", controller, env=env)
            wall = time.perf_counter() - t0
            loop.append(r["real_time_factor"])
            process.append(r["simulated_time"] / wall)
            nmpc.append(r["solve_time_median"])
        label = controller + (" (Python INDI tick)" if env else "")
        print(
            f"  {label:38s} {np.median(loop):7.2f} {f'({min(loop):.1f}-{max(loop):.1f})':>11s} "
            f"{np.median(process):9.2f} {1e3 * np.median(nmpc):11.3f} {r['avg_position_error']:19.16f}  {load()}"
        )


# ------------------------------------------------------------------------------------ 3. plant
def section_plant(quick: bool) -> None:
    import mujoco

    from testbed.core import Command
    from testbed.harness.scenarios import get_scenario

    n = 2000 if quick else 5000
    print(f"\n== 3. quadrotor plant step vs a bare mj_step of the same model ({machine()})")
    sc = get_scenario("race1_slung_load")
    plant, suite, _, x0 = sc.build("mujoco", seed=0)
    plant.reset(x0)
    suite.reset(np.random.default_rng(0))
    p = plant.params
    # hover thrust of the vehicle and its payload: the flight stays near rest; chunks of 1000
    # steps from the same state (the resets are not timed)
    cmd = Command(np.full(4, p.hover_rotor_speed * np.sqrt(1.0 + p.slung_load.mass / p.mass)))
    features = (
        f"drag {plant.config.drag}, slung load {plant.config.slung_load}, rotor bodies {plant.config.rotor_bodies}"
    )

    def timed(work) -> float:
        total = 0.0
        for _chunk in range(n // 1000):
            plant.reset(x0)
            suite.reset(np.random.default_rng(0))
            t0 = time.perf_counter()
            for k in range(1000):
                work(k)
            total += time.perf_counter() - t0
        return total / (n // 1000 * 1000)

    def loop_step(k):
        suite.tick(k, plant.read_sensors)
        plant.step(cmd)
        plant.log_extras()

    full = timed(loop_step)
    step_only = timed(lambda k: plant.step(cmd))
    model = plant.model
    plant.close()
    assert mujoco.get_mjcb_passive() is None, "a Python callback is still installed"
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(model, data)
    bare = (time.perf_counter() - t0) / n
    integrator = mujoco.mjtIntegrator(model.opt.integrator).name
    print(f"  model: {features}, dt {model.opt.timestep * 1e3:g} ms, integrator {integrator}")
    print(f"  bare mj_step (no callback)                 {bare * 1e6:7.1f} us")
    print(f"  plant.step (callback: rotors, drag, cable) {step_only * 1e6:7.1f} us  = {step_only / bare:.2f}x bare")
    print(f"  + sensor tick + cable log (the loop's)     {full * 1e6:7.1f} us  = {full / bare:.2f}x bare  ({load()})")


# ----------------------------------------------------------------------------------- 4. table 8
def section_table8(quick: bool) -> None:
    from testbed.app.runs.sweep import run_sweep
    from testbed.app.thesis.reproduce import table_items

    items = table_items("table8")
    sample = items[:: 266 if quick else 76]
    every = len(items) // len(sample)
    print(f"\n== 4. Table VIII throughput: {len(sample)} of {len(items)} items (every {every}th) ({machine()})")
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            t0 = time.perf_counter()
            run_sweep(sample, Path(tmp) / f"w{workers}", workers=workers, progress=False)
            wall = time.perf_counter() - t0
            print(
                f"  {workers} worker(s): {wall:6.1f} s = {len(sample) / wall * 60:5.1f} runs/min; the whole table "
                f"at this rate: {len(items) * wall / len(sample) / 60:5.1f} min  ({load()})"
            )


SECTIONS = {"nmpc": section_nmpc, "loop": section_loop, "plant": section_plant, "table8": section_table8}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer problems, steps and items")
    parser.add_argument("--sections", nargs="+", default=list(SECTIONS), choices=list(SECTIONS))
    args = parser.parse_args()
    start = time.perf_counter()
    for name in args.sections:
        SECTIONS[name](args.quick)
    print(f"\n(total {time.perf_counter() - start:.0f} s, {load()})")


if __name__ == "__main__":
    run_bench(main)
