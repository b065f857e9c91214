"""`testbed`: the command line. Every command has a one-line description and an example."""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path

from testbed.core import TestbedError, VehicleKind

_LOADED = time.perf_counter()

EXAMPLES = {
    "scenarios": "testbed scenarios",
    "controllers": "testbed controllers",
    "run": "testbed run hover_offset --controller pd --plant mujoco",
    "fidelity": "testbed fidelity quadrotor --out renders/fidelity_quadrotor",
    "render": "testbed render hover_slung_load --controller pd --out renders/pd.mp4",
    "view": "testbed view race1 --controller tightly-coupled",
    "reproduce": "testbed reproduce table6",
    "sweep": "testbed sweep race1 race2 --controllers tightly-coupled loosely-coupled --seeds 0 1 --out results/my_sweep",  # noqa: E501
    "stress": "testbed stress slung-load --quick",
    "bench": "testbed bench testbed_dfbc:make --quick",
    "study": "testbed study race-gap --races-only",
    "stability": "testbed stability wing",
    "wing-figures": "testbed wing-figures --out renders/wing",
    "demo": "testbed demo",
    "cache": "testbed cache ls",
}


def _cmd_scenarios(args) -> int:
    from testbed.harness.scenarios.registry import all_scenarios, entry_point_scenarios

    for name, s in {**all_scenarios(), **entry_point_scenarios()}.items():
        print(f"{name:28s} {s.duration:5.1f} s  {s.description}")
    print("(or your own: any scenario named as package.module:attr; docs/EXTENDING.md)")
    return 0


def _cmd_controllers(args) -> int:
    from testbed.app.controller_registry import controller_names

    for name, desc in controller_names().items():
        print(f"{name:18s} {desc}")
    print("(or your own: any factory named as package.module:factory; docs/EXTENDING.md)")
    return 0


def _check_writable_dir(path: Path) -> Path:
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TestbedError(f"cannot create output folder {path}: {exc.strerror}; choose another --out") from None
    probe = path / ".write_test"
    try:
        probe.write_text("")
        probe.unlink()
    except OSError:
        raise TestbedError(f"output folder {path} is not writable; choose another --out") from None
    return path


CONTROLLER_HELP = (
    "a registered name (testbed controllers), a variant name[option=value,...], or your own as "
    "package.module:factory (the factory takes the scenario; docs/EXTENDING.md)"
)
SCENARIO_HELP = "a registered name (testbed scenarios) or your own as package.module:attr (a scenario or a factory)"

SET_HELP = (
    "override a scenario setting, repeatable: plant.<field> changes the simulated vehicle, controller.<field> "
    "what the controllers believe (e.g. --set plant.mass=0.9 --set controller.mass=0.8); also duration, "
    "model.<field>, sensors.noise, disturbance.force|torque, divergence_distance [m] or None, start, "
    "reference.attitude (ellipses), aero.<term>|all=true (rotor aerodynamics) (quadrotor), freestream (wing), "
    "wind.<field> (both: wind.turbulence=moderate, wind.seed=3; docs/MODEL.md#wind)"
)


def _cmd_run(args) -> int:
    from testbed.app.controller_registry import make_controller
    from testbed.harness.runner import run_scenario

    out = _check_writable_dir(args.out)
    from testbed.harness.scenarios import get_scenario

    scenario = _scenario_with_overrides(get_scenario(args.scenario), args.set)
    controller = make_controller(args.controller, scenario)
    result = run_scenario(scenario, controller, plant=args.plant, seed=args.seed, progress=not args.quiet)
    path = result.save(out / f"{scenario.name}__{_file_part(args.controller)}__{args.plant}__seed{args.seed}")
    print(f"status: {result.status.value}" + (f" ({result.reason.splitlines()[0]})" if result.reason else ""))
    for key, value in result.metrics.items():
        print(f"  {key:24s} {value:.6g}")
    print(_real_time_line(result.metrics))
    print(f"saved {path}")
    if args.plot:
        from testbed.app.plots import plot_run

        figure = path.with_suffix(".png")
        plot_run(result, figure)
        print(f"figure {figure}")
    return 0 if result.finished else 3


def _cmd_view(args) -> int:
    from testbed.app.controller_registry import make_controller
    from testbed.app.viewer import ViewOptions, view_scenario
    from testbed.harness.scenarios import get_scenario

    options = ViewOptions(
        speed=args.speed, hold=args.hold, paused=args.paused, camera=args.camera, state_out=args.state_out
    )
    scenario = _scenario_with_overrides(get_scenario(args.scenario), args.set)
    if args.duration is not None:
        scenario = scenario.with_(duration=args.duration)
    controller = make_controller(args.controller, scenario)
    result = view_scenario(scenario, controller, plant=args.plant, seed=args.seed, options=options)
    print(f"status: {result.status.value}" + (f" ({result.reason.splitlines()[0]})" if result.reason else ""))
    for key in ("avg_position_error", "max_position_error", "simulated_time", "real_time_factor"):
        if key in result.metrics:
            print(f"  {key:24s} {result.metrics[key]:.6g}")
    return 0 if result.finished else 3


def _file_part(spec: str) -> str:
    """A controller spec as a file-name part (``mymod:make`` -> ``mymod-make``)."""
    return spec.replace(":", "-").replace("/", "-")


def _real_time_line(metrics: dict) -> str:
    """Simulated time over wall time: of the loop alone and of the whole process so far (start-up,
    imports, model and controller build, the run, the metrics)."""
    simulated, loop = metrics.get("simulated_time", float("nan")), metrics.get("real_time_factor", float("nan"))
    whole = simulated / _process_seconds()
    return f"real time: {loop:.2f}x (loop only), {whole:.2f}x (whole process) for {simulated:.2f} s simulated"


def _process_seconds() -> float:
    """Seconds since this process started (Linux /proc; elsewhere since this module loaded)."""
    try:
        start_ticks = float(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        return max(uptime - start_ticks / os.sysconf("SC_CLK_TCK"), 1e-9)
    except (OSError, ValueError, IndexError, AttributeError):
        return time.perf_counter() - _LOADED


def _scenario_with_overrides(scenario, assignments: list[str] | None):
    """``scenario`` with the ``--set NAME=VALUE`` overrides applied (plant.* / controller.* ...)."""
    from testbed.harness.scenarios.overrides import apply_overrides, parse_assignment

    return apply_overrides(scenario, [parse_assignment(a) for a in assignments or ()])


def _cmd_fidelity(args) -> int:
    out = _check_writable_dir(args.out or f"renders/fidelity_{args.plant}")
    t0 = time.perf_counter()
    if args.plant == "quadrotor":
        from testbed.app.fidelity.quadrotor import run_quadrotor_fidelity

        report = run_quadrotor_fidelity(
            out, progress=True, **({} if args.duration is None else {"duration": args.duration})
        )
    elif args.plant == "rotorpy":
        from testbed.app.fidelity.rotorpy_check import run_rotorpy_check

        report = run_rotorpy_check(out, progress=True, **({} if args.duration is None else {"duration": args.duration}))
    else:
        from testbed.app.fidelity.wing import run_wing_fidelity

        report = run_wing_fidelity(out, progress=True, **({} if args.duration is None else {"duration": args.duration}))
    print(report.read_text())
    print(f"wrote {report} in {time.perf_counter() - t0:.1f} s")
    return 0


def _cmd_render(args) -> int:
    from testbed.app.controller_registry import make_controller
    from testbed.harness.render import (
        QUAD_CAMERAS,
        WING_CAMERAS,
        VideoSpec,
        check_output_path,
        render_quadrotor_run,
        render_wing_run,
    )
    from testbed.harness.runner import run_scenario
    from testbed.harness.scenarios import get_scenario
    from testbed.harness.video import check_workers

    # Every check before any simulation time is spent.
    scenario = _scenario_with_overrides(get_scenario(args.scenario), args.set)
    wing = scenario.kind is VehicleKind.WING
    spec = VideoSpec(
        width=args.width,
        height=args.height,
        fps=args.fps,
        camera=args.camera or ("side" if wing else "chase"),
        overlay=not args.no_overlay,
    )
    spec.check(WING_CAMERAS if wing else QUAD_CAMERAS)
    check_workers(args.workers)
    out = check_output_path(args.out)
    controller = make_controller(args.controller, scenario)
    t0 = time.perf_counter()
    result = run_scenario(scenario, controller, plant=args.plant, seed=args.seed, progress=True)
    t_sim = time.perf_counter() - t0
    if wing:
        render_wing_run(result, out, spec, params=scenario.plant_params, workers=args.workers, progress=True)
    else:
        render_quadrotor_run(result, scenario, out, spec, workers=args.workers, progress=True)
    t_render = time.perf_counter() - t0 - t_sim
    print(
        f"status: {result.status.value}; simulated {result.duration:.2f} s in {t_sim:.1f} s, "
        f"rendered in {t_render:.1f} s -> {out}"
    )
    return 0 if result.finished else 3


def _cmd_reproduce(args) -> int:
    from testbed.app.thesis.reproduce import reproduce

    t0 = time.perf_counter()
    path = reproduce(
        args.table,
        results_dir=args.results,
        out_dir=args.out,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
        report_only=args.report_only,
        every=args.every,
        with_=args.with_,
    )
    print(path.read_text())
    print(f"wrote {path} in {time.perf_counter() - t0:.0f} s")
    return 0


def _cmd_sweep(args) -> int:
    from testbed.app.controller_registry import make_controller
    from testbed.app.runs.sweep import SweepItem, run_sweep
    from testbed.harness.scenarios import get_scenario
    from testbed.harness.scenarios.overrides import apply_overrides, parse_assignment

    overrides = tuple(sorted(parse_assignment(a) for a in args.set or ()))
    for name in args.scenarios:  # unknown names and overrides fail here, before any simulation
        scenario = apply_overrides(get_scenario(name), overrides)
        for c in args.controllers:
            make_controller(c, scenario)
    items = [
        SweepItem(s, c, overrides, seed, args.plant)
        for s in args.scenarios
        for c in args.controllers
        for seed in args.seeds
    ]
    store = run_sweep(
        items,
        args.out,
        name=args.name or args.out.name,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
        resume=args.resume,
    )
    print(f"{len(store.done())} of {len(items)} runs in {store.folder}; summary: {store.folder / 'summary.csv'}")
    return 0


def _cmd_cache(args) -> int:
    from testbed.app.runs.cache import RunCache, default_root, source_hash

    cache, current = RunCache(default_root()), source_hash()
    if args.action == "ls":
        summary = cache.summary()
        print(f"{cache.root}: {summary['entries']} runs, {summary['bytes'] / 1e6:.1f} MB")
        for source, n in sorted(summary["by_source"].items(), key=lambda kv: -kv[1]):
            print(f"  source {source[:12]}  {n:6d} runs" + ("  (the current source)" if source == current else ""))
        return 0
    if not (args.keep_current or args.all):
        raise TestbedError("cache prune: say what stays: --keep-current (the current source's runs) or --all (none)")
    removed = cache.prune(keep_source=current if args.keep_current else None)
    print(f"removed {removed} runs from {cache.root}")
    return 0


def _cmd_stress(args) -> int:
    from testbed.app.studies.stress import StressGrid, run_stress

    cable = {"cable": args.cable, "chain_mass_per_length": args.mass_per_length, "chain_segments": args.segments}
    if args.controllers:  # every spec resolves before any flight
        _check_controllers(args.controllers, "race1_slung_load")
        cable["controller"] = tuple(args.controllers)
    grid = StressGrid.quick(**cable) if args.quick else StressGrid(**cable)
    t0 = time.perf_counter()
    suffix = "" if args.cable == "tendon" else f"_{args.cable}"
    results = args.results or Path("results") / (
        ("stress_slung_load_quick" if args.quick else "stress_slung_load") + suffix
    )
    path = run_stress(
        args.out,
        results,
        grid=grid,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
        report_only=args.report_only,
    )
    print(path.read_text())
    print(f"wrote {path} in {time.perf_counter() - t0:.0f} s")
    return 0


def _cmd_study(args) -> int:
    t0 = time.perf_counter()
    name = args.study.replace("-", "_")
    out = _check_writable_dir(args.out or Path("renders") / name)
    results = args.results or Path("results") / name
    common = dict(workers=args.workers, report_only=args.report_only)
    if args.controllers and args.study not in ("mismatch", "noise"):
        raise TestbedError(f"--controllers is for the mismatch and noise studies, not {args.study}; drop it")
    if args.controllers:
        _check_controllers(args.controllers, "race1")
        common["controllers"] = tuple(args.controllers)
    if args.study == "race-gap":
        from testbed.app.studies.race_gap import run_race_gap

        path = run_race_gap(out, results, every=args.every, races_only=args.races_only, **common)
    elif args.study == "mismatch":
        from testbed.app.studies.mismatch import run_mismatch

        path = run_mismatch(out, results, sample=args.sample, every=args.every, **common)
    elif args.study == "heading":
        from testbed.app.studies.heading import run_heading

        path = run_heading(out, results, **common)
    elif args.study == "floors":
        from testbed.app.studies.floors import run_floors

        path = run_floors(out, results, **common)
    elif args.study == "wing-setup":
        from testbed.app.studies.wing_protocol import run_wing_setup

        path = run_wing_setup(out, results, **common)
    elif args.study == "vertical-top":
        from testbed.app.studies.vertical_top import run_vertical_top

        path = run_vertical_top(out, results, **common)
    elif args.study == "protocol":
        from testbed.app.studies.protocol import run_protocol

        path = run_protocol(out, results, **common)
    elif args.study == "turbulence":
        from testbed.app.studies.turbulence import run_turbulence

        path = run_turbulence(out, results, sample=args.sample, every=args.every, **common)
    else:
        from testbed.app.studies.noise import run_noise

        path = run_noise(out, results, sample=args.sample, every=args.every, **common)
    print(path.read_text())
    print(f"wrote {path} in {time.perf_counter() - t0:.0f} s")
    return 0


def _check_controllers(specs: list[str], scenario_name: str) -> None:
    """Build each controller spec once for ``scenario_name``: a bad one is a one-line error before any flight."""
    from testbed.app.controller_registry import make_controller
    from testbed.harness.scenarios import get_scenario

    scenario = get_scenario(scenario_name)
    for spec in specs:
        make_controller(spec, scenario)


def _cmd_bench(args) -> int:
    from testbed.app.bench import bench

    t0 = time.perf_counter()
    path = bench(
        args.spec,
        quick=args.quick,
        out_dir=None if args.out is None else _check_writable_dir(args.out),
        results=args.results,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
    )
    print(path.read_text())
    print(f"wrote {path} in {time.perf_counter() - t0:.0f} s")
    return 0


def _cmd_stability(args) -> int:
    from testbed.app.thesis.stability import run_stability

    path = run_stability(args.system, _check_writable_dir(args.out))
    print(path.read_text())
    return 0


def _cmd_wing_figures(args) -> int:
    from testbed.app.thesis.wing_figures import run_wing_figures

    path = run_wing_figures(_check_writable_dir(args.out))
    print(f"figures written under {path}")
    return 0


def _cmd_demo(args) -> int:
    from testbed.app.demo import run_demo

    return run_demo(Path(args.out))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="testbed",
        description="MuJoCo testbed for robust NMPC + INDI on underactuated vehicles.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n" + "\n".join(f"  {e}" for e in EXAMPLES.values()),
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress (INFO)")
    parser.add_argument(
        "--cache",
        type=Path,
        default=None,
        help="the run cache every sweep reads and fills (default $TESTBED_CACHE, else results/cache)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def add(name: str, help_: str):
        p = sub.add_parser(
            name, help=f"{help_}  (e.g. `{EXAMPLES[name]}`)", description=help_, epilog=f"example: {EXAMPLES[name]}"
        )
        return p

    add("scenarios", "list the registered scenarios (and those installed packages offer)").set_defaults(
        func=_cmd_scenarios
    )
    add("controllers", "list the registered controllers (and those installed packages offer)").set_defaults(
        func=_cmd_controllers
    )
    p = add("run", "run a scenario with a controller, print the thesis metrics, save the RunResult")
    p.add_argument("scenario", help=SCENARIO_HELP)
    p.add_argument("--controller", required=True, help=CONTROLLER_HELP)
    p.add_argument("--plant", choices=("mujoco", "analytic"), default="mujoco")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("results"))
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--plot", action="store_true", help="also save a PNG of the run beside the RunResult")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", default=None, help=SET_HELP)
    p.set_defaults(func=_cmd_run)
    p = add("view", "fly a scenario live in MuJoCo's interactive viewer (space: pause, right arrow: step)")
    p.add_argument("scenario", help=SCENARIO_HELP)
    p.add_argument("--controller", required=True, help=CONTROLLER_HELP)
    p.add_argument("--plant", choices=("mujoco", "analytic"), default="mujoco")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=None, help="seconds to fly (default: the scenario's)")
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall-clock second (1: real time)")
    p.add_argument("--camera", choices=("track", "fixed"), default="track", help="follow the vehicle or see the path")
    p.add_argument("--paused", action="store_true", help="start paused")
    p.add_argument("--hold", type=float, default=None, help="close this many s after the run (default: stay open)")
    p.add_argument("--state-out", type=Path, default=None, help="write the final state and camera as JSON")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", default=None, help=SET_HELP)
    p.set_defaults(func=_cmd_view)
    p = add("fidelity", "open-loop physics-fidelity report: MuJoCo plant vs its analytic model")
    p.add_argument("plant", choices=("quadrotor", "wing", "rotorpy"), help="rotorpy: the twin vs RotorPy's rotor aero")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="seconds per open-loop run (default: 2 for the quadrotor and rotorpy, 10 for the wing)",
    )
    p.set_defaults(func=_cmd_fidelity)
    p = add("render", "run a scenario and write a headless (OSMesa) video of it")
    p.add_argument("scenario", help=SCENARIO_HELP)
    p.add_argument("--controller", required=True, help=CONTROLLER_HELP)
    p.add_argument("--out", type=Path, required=True, help="an .mp4 path in an existing folder")
    p.add_argument("--plant", choices=("mujoco", "analytic"), default="mujoco")
    p.add_argument(
        "--camera", default=None, help="quadrotor: chase (default) or overview; wing: side (default) or three_quarter"
    )
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--fps", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-overlay", action="store_true")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", default=None, help=SET_HELP)
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="render processes, each drawing a segment of the video (default: all cores)",
    )
    p.set_defaults(func=_cmd_render)
    p = add("reproduce", "run (or resume) the sweep behind a thesis table and write it beside the thesis' figures")
    p.add_argument(
        "table",
        help="table2, table3, table3-unsteady, table5, table6, table7, table8, table8-total (the other "
        "amplitude reading), table5.1, table5.2 or table5.3 (Part III: terminal cost)",
    )
    p.add_argument("--results", type=Path, default=Path("results"), help="sweep result stores")
    p.add_argument("--out", type=Path, default=Path("renders/tables"))
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--backend", choices=("process", "ray"), default="process")
    p.add_argument("--address", default=None, help="Ray cluster address (with --backend ray)")
    p.add_argument("--report-only", action="store_true", help="rebuild the table from the store, run nothing")
    p.add_argument("--every", type=int, default=1, help="table8*: every n-th of the 76 ellipses only (a sample)")
    p.add_argument(
        "--with",
        dest="with_",
        default=None,
        metavar="CONTROLLER",
        help="table6, table7, table8*: a column for this controller too (" + CONTROLLER_HELP + ")",
    )
    p.set_defaults(func=_cmd_reproduce)
    p = add("sweep", "run scenarios x controllers x seeds on a process pool or Ray, resumable")
    p.add_argument("scenarios", nargs="+", help=SCENARIO_HELP)
    p.add_argument("--controllers", nargs="+", required=True, help=CONTROLLER_HELP)
    p.add_argument("--seeds", nargs="+", type=int, default=[0])
    p.add_argument("--plant", choices=("mujoco", "analytic"), default="mujoco")
    p.add_argument("--out", type=Path, required=True, help="the sweep's result folder")
    p.add_argument("--name", default=None)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--backend", choices=("process", "ray"), default="process")
    p.add_argument("--address", default=None)
    p.add_argument("--resume", action="store_true", help="continue a sweep already in --out")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", default=None, help=SET_HELP)
    p.set_defaults(func=_cmd_sweep)
    p = add("stress", "slung-load stress grid (mass, cable, stiffness, damping, hook, track, controller)")
    p.add_argument("study", choices=("slung-load",))
    p.add_argument("--quick", action="store_true", help="a small grid on RACE1 (minutes)")
    p.add_argument(
        "--cable", choices=("tendon", "chain"), default="tendon", help="massless tendon (default) or the chain"
    )
    p.add_argument("--mass-per-length", type=float, default=0.05, help="chain: kg/m (default 0.05)")
    p.add_argument("--segments", type=int, default=10, help="chain: number of segments (default 10)")
    p.add_argument("--out", type=Path, default=Path("renders/stress"))
    p.add_argument("--results", type=Path, default=None)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--backend", choices=("process", "ray"), default="process")
    p.add_argument("--address", default=None)
    p.add_argument("--report-only", action="store_true")
    p.add_argument(
        "--controllers",
        nargs="+",
        default=None,
        metavar="CONTROLLER",
        help="the controllers flown (default tightly-coupled loosely-coupled); " + CONTROLLER_HELP,
    )
    p.set_defaults(func=_cmd_stress)
    p = add("study", "ablation and robustness studies, resumable, reports under renders/")
    p.add_argument(
        "study",
        choices=(
            "race-gap",
            "mismatch",
            "noise",
            "protocol",
            "floors",
            "heading",
            "wing-setup",
            "turbulence",
            "vertical-top",
        ),
        help="race-gap: which reading of the text explains the RACE gap; mismatch: plant vs controller parameters; "
        "noise: BMI088 IMU and Vicon noise and biases; protocol: the set-up's unknowns (error reading, ellipse "
        "start) chosen on the baseline controller, from the table stores of results/; floors: Table VIII's force "
        "levels with both tightening floors at 0.25-1.0 of the nominal bounds (912 runs); heading: ours' heading "
        "error split into tilt and yaw, and flown without the tilt priority's yaw give-up or the tightening "
        "(15 runs); wing-setup: "
        "Table III's start state and disturbance onset chosen on the wing NMPC, ours there, the 12 m/s flap test; "
        "turbulence: every controller of both vehicles in MIL-F-8785C turbulence and 1 - cos gusts; vertical-top: "
        "the vertical ellipses' reference attitude over the top (flatness or the thesis' Euler construction) "
        "chosen on SOTA, ours with and without the 90-degree trigger (216 runs)",
    )
    p.add_argument("--out", type=Path, default=None, help="report folder (default renders/<study>)")
    p.add_argument("--results", type=Path, default=None, help="result store (default results/<study>)")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--races-only", action="store_true", help="race-gap: RACE1-3 only, no Table VIII ellipses")
    p.add_argument("--every", type=int, default=10, help="every n-th of the 76 ellipses (1: all)")
    p.add_argument(
        "--sample",
        action="store_true",
        help="mismatch/noise: the documented sample (RACE1 + 2 ellipses, fewer levels); turbulence: RACE1 + 1 "
        "ellipse, one wind seed",
    )
    p.add_argument("--report-only", action="store_true", help="rebuild the report from the store, run nothing")
    p.add_argument(
        "--controllers",
        nargs="+",
        default=None,
        metavar="CONTROLLER",
        help="mismatch/noise: the controllers flown (default tightly-coupled loosely-coupled nmpc); " + CONTROLLER_HELP,
    )
    p.set_defaults(func=_cmd_study)
    p = add("bench", "a scorecard for any controller beside the built-in ones (RACE, Table VIII, slung load, maps)")
    p.add_argument("spec", help=CONTROLLER_HELP)
    p.add_argument("--quick", action="store_true", help="the small fixed subsets (minutes; testbed/app/bench.py)")
    p.add_argument("--out", type=Path, default=None, help="report folder (default renders/bench/<spec>)")
    p.add_argument("--results", type=Path, default=None, help="the sweep's view (default results/bench/<spec>)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--backend", choices=("process", "ray"), default="process")
    p.add_argument("--address", default=None, help="Ray cluster address (with --backend ray)")
    p.set_defaults(func=_cmd_bench)
    p = add("stability", "estimate gamma_k from closed-loop states and print alpha_N, N = 2..20 (thesis §II-A, (9))")
    p.add_argument("system", choices=("wing", "quadrotor"))
    p.add_argument("--out", type=Path, default=Path("renders/wing"))
    p.set_defaults(func=_cmd_stability)
    p = add("wing-figures", "the wing figures like the thesis' Figs. 3-7 (phase portraits, histories, flap, residues)")
    p.add_argument("--out", type=Path, default=Path("renders/wing"))
    p.set_defaults(func=_cmd_wing_figures)
    p = add("cache", "list the run cache (runs by source hash, size) or prune the runs of other sources")
    p.add_argument("action", choices=("ls", "prune"))
    p.add_argument("--keep-current", action="store_true", help="prune: keep the runs of the current source only")
    p.add_argument("--all", action="store_true", help="prune: remove every run")
    p.set_defaults(func=_cmd_cache)
    p = add("demo", "the main job: set-up check, a flight comparison, videos and a figure")
    p.add_argument("--out", type=Path, default=Path("renders/demo"))
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    if args.cache is not None:  # the environment carries it to spawn-started and Ray workers too
        os.environ["TESTBED_CACHE"] = str(args.cache)
    try:
        return args.func(args)
    except TestbedError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
