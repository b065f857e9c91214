"""`testbed bench CONTROLLER`: a scorecard for any quadrotor controller beside the built-in ones.

The controller ``CONTROLLER`` (a registered name, ``package.module:factory`` or an entry point's name;
docs/EXTENDING.md) flies the same fixed cases as :data:`BUILTINS` (the thesis' tightly and
loosely coupled NMPC + INDI and the NMPC alone). Every case is an item of one sweep
(:func:`testbed.app.runs.sweep.run_sweep`) over the run cache, so the built-ins' runs fly once, the
first time any bench (or table, or study holding the same items) asks for them, and a bench of
another spec flies only that spec's runs. The blocks and their fixed subsets:

``--quick`` (:data:`QUICK_PLAN`, 30 distinct runs per controller, 498 s simulated):

* RACE tracks: race1, race2, race3 with drag (Table VI) and race1-3_slung_load with the 3 N
  load (Table VII): 6 runs; race1 in moderate Dryden turbulence (wind seed 1, the item of
  `testbed study turbulence`, :func:`testbed.app.studies.turbulence.moderate_turbulence_params`): 1 run;
* Table VIII sample: ellipse_h_n1_v15_a30 (fast, horizontal) and ellipse_v_n2_v5_a30 (slow,
  vertical) at the levels baseline, torque0.2 and force10: 6 runs, the items of
  ``testbed reproduce table8`` (:func:`testbed.app.thesis.reproduce.table_items`), so they are shared;
* slung-load envelope: :meth:`testbed.app.studies.stress.StressGrid.quick` (race1, payload 0.3 and
  0.6 kg x cable 1 and 2 m, 1000 N/m, 50 N s/m, hook at the CoM): 4 runs;
* mismatch (:mod:`testbed.app.studies.mismatch`), on race1: the controllers' ``mass``,
  ``inertia``, ``thrust_coeff`` and ``arm_length`` at x0.7 and x1.3, the plant's
  ``motor_time_constant`` at x2.5: 9 runs beside the nominal (the race1 run above);
* noise (:mod:`testbed.app.studies.noise`), on race1, seed 0: ``all`` channels at 3x, 10x and
  30x the BMI088 / Vicon figures, ``imu_bias`` (both IMU offsets) at 10x: 4 runs beside the nominal.

Both smaller than the studies' ``--sample`` (race1 and two ellipses, 20 and 17 levels).
Without ``--quick`` (:data:`FULL_PLAN`): the same RACE and slung-load blocks, Table VIII on every
10th of the 76 ellipses at all 7 levels (56 runs), and the mismatch and noise ``--sample`` grids.

Output: ``<out>/bench.md`` (default ``renders/bench/<name>/``, ``name``: :func:`safe_name` of the
spec), one table per block with the spec's column first, the position error in both readings of
:data:`testbed.harness.metrics.POSITION_ERROR_READINGS` (norm / per axis), and figures beside it;
the sweep's view is ``results/bench/<name>/``. The report ends with its configuration and
:func:`testbed.harness.provenance.report_footer` (commits and versions).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from testbed.app.runs.spec_names import safe_name
from testbed.app.runs.sweep import SweepItem, read_summary, run_sweep
from testbed.app.studies import mismatch as mismatch_study
from testbed.app.studies import noise as noise_study
from testbed.app.studies.robustness import NOMINAL, Point, Study, broken, cells, heatmap, ratios
from testbed.app.studies.stress import StressGrid, heatmaps
from testbed.core import TestbedError
from testbed.harness.metrics import POSITION_ERROR_READINGS
from testbed.harness.provenance import report_footer

BUILTINS = ("tightly-coupled", "loosely-coupled", "nmpc")
RACE_TRACKS = ("race1", "race2", "race3", "race1_slung_load", "race2_slung_load", "race3_slung_load")


@dataclass(frozen=True)
class BenchPlan:
    """The fixed cases of a bench. ``table8_*``: names of Table VIII ellipses and of
    :data:`testbed.harness.scenarios.TABLE8_LEVELS`; ``stress``: the slung-load grid (its
    controllers are replaced by the bench's) or None; ``mismatch`` / ``noise``: axis -> levels
    on ``study_scenarios`` (factors of the nominal / multiples of the sensor figures), None to
    leave the block out; ``duration``: an override of every run's duration [s] (None: the
    scenarios' own; for tests)."""

    name: str
    races: tuple[str, ...] = RACE_TRACKS
    table8_ellipses: tuple[str, ...] = ("ellipse_h_n1_v15_a30", "ellipse_v_n2_v5_a30")
    table8_levels: tuple[str, ...] = ("baseline", "torque0.2", "force10")
    stress: StressGrid | None = dataclasses.field(default_factory=StressGrid.quick)
    mismatch: dict[str, tuple[float, ...]] | None = None
    noise: dict[str, tuple[float, ...]] | None = None
    study_scenarios: tuple[str, ...] = ("race1",)
    noise_seeds: tuple[int, ...] = (0,)
    duration: float | None = None
    turbulence: tuple[str, ...] = ()  # tracks flown again in moderate turbulence (the turbulence study's item)


QUICK_PLAN = BenchPlan(
    "quick",
    turbulence=("race1",),
    mismatch={
        **{a: (0.7, 1.3) for a in ("mass", "inertia", "thrust_coeff", "arm_length")},
        "motor_time_constant": (2.5,),
    },
    noise={"all": (3.0, 10.0, 30.0), "imu_bias": (10.0,)},
)


def _full_plan() -> BenchPlan:
    from testbed.app.studies.race_gap import ellipse_sample
    from testbed.app.studies.robustness import SAMPLE_SCENARIOS
    from testbed.harness.scenarios import TABLE8_LEVELS

    return BenchPlan(
        "full",
        turbulence=("race1",),
        table8_ellipses=ellipse_sample(10),
        table8_levels=tuple(TABLE8_LEVELS),
        mismatch=dict(mismatch_study.SAMPLE_LEVELS),
        noise=dict(noise_study.SAMPLE_LEVELS),
        study_scenarios=SAMPLE_SCENARIOS,
    )


FULL_PLAN = _full_plan()


def controllers_of(spec: str, builtins: Sequence[str] = BUILTINS) -> tuple[str, ...]:
    """The bench's columns: the spec first, then the built-ins (a built-in spec once)."""
    return (spec, *(b for b in builtins if b != spec))


# --- the blocks' items ----------------------------------------------------------------------------
def _duration(plan: BenchPlan) -> tuple[tuple[str, float], ...]:
    return () if plan.duration is None else (("duration", plan.duration),)


def _with_duration(items: list[SweepItem], plan: BenchPlan) -> list[SweepItem]:
    extra = _duration(plan)
    if not extra:
        return items
    return [dataclasses.replace(it, params=tuple(sorted((*it.params, *extra)))) for it in items]


def _level(params: tuple[tuple[str, object], ...]) -> str:
    """The Table VIII level an item's overrides set (docs/MODEL.md; :data:`TABLE8_LEVELS`)."""
    p = dict(params)
    force, torque = float(p.get("disturbance.force", 0.0)), float(p.get("disturbance.torque", 0.0))
    return f"force{force:g}" if force else f"torque{torque:g}" if torque else "baseline"


def race_items(plan: BenchPlan, controllers: Sequence[str]) -> list[SweepItem]:
    return _with_duration([SweepItem(s, c) for s in plan.races for c in controllers], plan)


def turbulence_items(plan: BenchPlan, controllers: Sequence[str]) -> list[SweepItem]:
    from testbed.app.studies.turbulence import moderate_turbulence_params

    wind = moderate_turbulence_params()
    return _with_duration([SweepItem(s, c, wind) for s in plan.turbulence for c in controllers], plan)


def table8_items(plan: BenchPlan, controllers: Sequence[str]) -> list[SweepItem]:
    """Table VIII's items (those of ``reproduce table8``) on the plan's ellipses and levels."""
    from testbed.app.thesis.reproduce import OURS, table_items
    from testbed.harness.scenarios import TABLE8_LEVELS, scenario_names

    for bad in set(plan.table8_levels) - set(TABLE8_LEVELS):
        raise TestbedError(f"bench: unknown Table VIII level '{bad}'; levels: {', '.join(TABLE8_LEVELS)}")
    for bad in set(plan.table8_ellipses) - set(scenario_names("table8")):
        raise TestbedError(f"bench: '{bad}' is not a Table VIII ellipse (testbed scenarios)")
    cases = [
        it
        for it in table_items("table8")
        if it.controller == OURS and it.scenario in plan.table8_ellipses and _level(it.params) in plan.table8_levels
    ]
    return _with_duration([dataclasses.replace(it, controller=c) for it in cases for c in controllers], plan)


def stress_grid(plan: BenchPlan, controllers: Sequence[str]) -> StressGrid | None:
    return None if plan.stress is None else dataclasses.replace(plan.stress, controller=tuple(controllers))


def stress_items(plan: BenchPlan, controllers: Sequence[str]) -> list[SweepItem]:
    grid = stress_grid(plan, controllers)
    return [] if grid is None else _with_duration(grid.items(), plan)


def mismatch_study_of(plan: BenchPlan, controllers: Sequence[str]) -> Study | None:
    if plan.mismatch is None:
        return None
    return _study("mismatch", mismatch_study.points(plan.mismatch), plan, controllers, (0,))


def noise_study_of(plan: BenchPlan, controllers: Sequence[str]) -> Study | None:
    if plan.noise is None:
        return None
    return _study("noise", noise_study.points(plan.noise), plan, controllers, plan.noise_seeds)


def _study(name: str, points: tuple[Point, ...], plan: BenchPlan, controllers, seeds) -> Study:
    extra = _duration(plan)
    points = tuple(Point(p.axis, p.level, tuple(sorted((*p.params, *extra)))) for p in points)
    return Study(name, points, plan.study_scenarios, tuple(controllers), tuple(seeds))


def bench_items(spec: str, plan: BenchPlan = QUICK_PLAN, builtins: Sequence[str] = BUILTINS) -> list[SweepItem]:
    """Every distinct item of the bench of ``spec`` (and the built-ins), block by block, an item
    two blocks share (race1 is the studies' nominal) once."""
    ctrls = controllers_of(spec, builtins)
    items = [*race_items(plan, ctrls), *turbulence_items(plan, ctrls), *table8_items(plan, ctrls)]
    items += stress_items(plan, ctrls)
    for study in (mismatch_study_of(plan, ctrls), noise_study_of(plan, ctrls)):
        items += study.items() if study is not None else []
    return list({it.id: it for it in items}.values())


# --- the report -----------------------------------------------------------------------------------
def _num(row: dict | None, key: str) -> float:
    value = (row or {}).get(f"metric:{key}", "")
    return float(value) if value not in ("", None, "nan") else float("nan")


def _errors(row: dict, kind: str = "avg") -> str:
    """The position error in both readings, ``norm / axis`` [m]; ``kind``: ``avg`` or ``rmse``."""
    col = 0 if kind == "avg" else 1
    return " / ".join(f"{_num(row, keys[col]):.3f}" for keys in POSITION_ERROR_READINGS.values())


def _run_cell(row: dict | None) -> str:
    if row is None:
        return "not run"
    if row["status"] != "finished":
        return f"{row['status']} at {_num(row, 'simulated_time'):.1f} s"
    return f"{_errors(row)} m, {_num(row, 'avg_heading_error_deg'):.2f}°"


def _header(first: str, ctrls: Sequence[str]) -> list[str]:
    return [f"| {first} | " + " | ".join(f"`{c}`" for c in ctrls) + " |", "|---|" + "---|" * len(ctrls)]


def races_markdown(plan: BenchPlan, ctrls: Sequence[str], rows: dict[str, dict]) -> list[str]:
    readings = " / ".join(POSITION_ERROR_READINGS)
    lines = [
        "## RACE tracks: drag (Table VI), the 3 N slung load (Table VII)",
        "",
        f"Average position error [m] ({readings} reading, docs/MODEL.md#metrics), average heading error [deg]; "
        "or how the run ended.",
        "",
        *_header("track", ctrls),
    ]
    for scen in plan.races:
        cells_ = [_run_cell(rows.get(it.id)) for it in race_items(dataclasses.replace(plan, races=(scen,)), ctrls)]
        lines.append(f"| {scen} | " + " | ".join(cells_) + " |")
    for scen in plan.turbulence:
        items = turbulence_items(dataclasses.replace(plan, turbulence=(scen,)), ctrls)
        cells_ = [_run_cell(rows.get(it.id)) for it in items]
        lines.append(f"| {scen}, moderate turbulence | " + " | ".join(cells_) + " |")
    return lines


def table8_markdown(plan: BenchPlan, ctrls: Sequence[str], rows: dict[str, dict]) -> list[str]:
    readings = " / ".join(POSITION_ERROR_READINGS)
    lines = [
        f"## Table VIII sample: {', '.join(plan.table8_ellipses)}",
        "",
        f"Per level, over the ellipses: finished / run, median position RMSE [m] ({readings}), violations "
        "(runs with any |Ω_i| > 15 rad/s or not finished).",
        "",
        *_header("level", ctrls),
    ]
    items = table8_items(plan, ctrls)
    for level in plan.table8_levels:
        cells_ = []
        for c in ctrls:
            sel = [rows.get(it.id) for it in items if it.controller == c and _level(it.params) == level]
            done = [r for r in sel if r is not None]
            fin = [r for r in done if r["status"] == "finished"]
            viol = sum(r["status"] != "finished" or _num(r, "rate_violation") > 0 for r in done)
            med = " / ".join(
                f"{np.median([_num(r, keys[1]) for r in fin]):.3f}" for keys in POSITION_ERROR_READINGS.values()
            )
            cells_.append(f"{len(fin)}/{len(sel)} · {med if fin else '-'} · {viol} viol." if done else "not run")
        lines.append(f"| {level} | " + " | ".join(cells_) + " |")
    return lines


def stress_markdown(grid: StressGrid, items: list[SweepItem], rows: dict[str, dict]) -> list[str]:
    ctrls = grid.controller
    lines = [
        "## Slung-load envelope (`testbed stress slung-load --quick`)",
        "",
        f"{', '.join(grid.track)}; stiffness {', '.join(f'{k:g}' for k in grid.stiffness)} N/m, damping "
        f"{', '.join(f'{c:g}' for c in grid.damping)} N s/m, hook offset "
        f"{', '.join(f'{h:g}' for h in grid.hook_offset)} m. Average position error [m] "
        f"({' / '.join(POSITION_ERROR_READINGS)}), heading [deg], or how the run ended.",
        "",
        *_header("payload, cable", ctrls),
    ]
    per = len(ctrls)
    for k in range(0, len(items), per):
        case = dict(items[k].params)
        label = f"{case['plant.slung_load.mass']:g} kg, {case['plant.slung_load.cable_length']:g} m"
        if len(grid.track) > 1:
            label = f"{items[k].scenario}, {label}"
        lines.append(f"| {label} | " + " | ".join(_run_cell(rows.get(it.id)) for it in items[k : k + per]) + " |")
    return lines


def study_markdown(title: str, study: Study, rows: list[dict], level_format: str) -> list[str]:
    """A robustness map's table (:mod:`testbed.app.studies.robustness`) with the RMSE in both readings."""
    table = cells(study, rows)
    readings = " / ".join(POSITION_ERROR_READINGS)
    lines = [
        f"## {title} ({', '.join(study.scenarios)})",
        "",
        f"Cells: finished / run · median position RMSE [m] ({readings}) · (×: median ratio of the norm RMSE to "
        "the nominal's on the same scenario) · ✗ broken (a run not finished, or a ratio above the break ratio; "
        "testbed/app/studies/robustness.py).",
        "",
        "| axis | level | " + " | ".join(f"`{c}`" for c in study.controllers) + " |",
        "|---|---|" + "---|" * len(study.controllers),
    ]
    for point in study.points:
        cells_ = []
        for c in study.controllers:
            cell = table[(c, point)]
            if not cell.runs:
                cells_.append("not run")
                continue
            med = " / ".join(f"{cell.median(keys[1]):.3f}" for keys in POSITION_ERROR_READINGS.values())
            text = f"{cell.finished}/{len(cell.runs)} · {med if cell.finished else '-'}"
            q = [v for v in ratios(study, table, c, point) if np.isfinite(v)]
            if point.axis != NOMINAL and q:
                text += f" (×{np.median(q):.2f})"
            cells_.append(text + (" ✗" if point.axis != NOMINAL and broken(study, table, c, point) else ""))
        level = "" if point.axis == NOMINAL else level_format.format(point.level)
        lines.append(f"| {point.axis} | {level} | " + " | ".join(cells_) + " |")
    return lines


def _races_figure(plan: BenchPlan, ctrls: Sequence[str], rows: dict[str, dict], path: Path) -> Path:
    from testbed.app.plots import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 3.6))
    width = 0.8 / len(ctrls)
    x = np.arange(len(plan.races))
    for i, c in enumerate(ctrls):
        vals = []
        for scen in plan.races:
            row = rows.get(SweepItem(scen, c, _duration(plan)).id)
            ok = row is not None and row["status"] == "finished"
            vals.append(_num(row, "avg_position_error") if ok else np.nan)
        ax.bar(x + i * width, vals, width, label=c)
    ax.set_xticks(x + 0.4 - width / 2, plan.races, fontsize=7)
    ax.set_ylabel("average position error [m]")
    ax.set_title("RACE tracks (missing bar: the run did not finish)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def bench(
    spec: str,
    *,
    quick: bool = False,
    plan: BenchPlan | None = None,
    builtins: Sequence[str] = BUILTINS,
    out_dir: Path | None = None,
    results: Path | None = None,
    workers: int | None = None,
    backend: str = "process",
    address: str | None = None,
    progress: bool = True,
) -> Path:
    """Fly (from the cache where it can) and write the scorecard of ``spec``; -> ``bench.md``.

    ``plan``: None for :data:`QUICK_PLAN` (``quick``) or :data:`FULL_PLAN`. Raises
    :class:`TestbedError` (one line) before any flight for a spec that does not resolve to a
    quadrotor controller."""
    from testbed.app.controller_registry import make_controller
    from testbed.harness.scenarios import get_scenario

    plan = plan or (QUICK_PLAN if quick else FULL_PLAN)
    make_controller(spec, get_scenario(plan.races[0] if plan.races else "race1"))  # a bad spec fails here
    name = safe_name(spec)
    out_dir = Path(out_dir or Path("renders") / "bench" / name)
    results = Path(results or Path("results") / "bench" / name)
    out_dir.mkdir(parents=True, exist_ok=True)
    ctrls = controllers_of(spec, builtins)
    items = bench_items(spec, plan, builtins)
    store = run_sweep(
        items, results, name=f"bench {spec}", workers=workers, backend=backend, address=address, progress=progress
    )
    summary = read_summary(results)
    rows = {r["id"]: r for r in summary}
    lines = [
        f"# Bench: `{spec}` beside {', '.join(f'`{b}`' for b in ctrls[1:])}",
        "",
        f"The {plan.name} plan (testbed/app/bench.py): {len(items)} runs, {store.flown} flown now, the rest read "
        f"from the run cache {store.cache.root}. MuJoCo plant, seed 0 unless said.",
        "",
    ]
    figures = []
    if plan.races:
        lines += [*races_markdown(plan, ctrls, rows), ""]
        figures.append(_races_figure(plan, ctrls, rows, out_dir / "races.png"))
    if plan.table8_ellipses and plan.table8_levels:
        lines += [*table8_markdown(plan, ctrls, rows), ""]
    grid = stress_grid(plan, ctrls)
    if grid is not None:
        s_items = stress_items(plan, ctrls)
        lines += [*stress_markdown(grid, s_items, rows), ""]
        s_rows = [rows[it.id] for it in s_items if it.id in rows]
        if s_rows:
            figures.append(heatmaps(s_rows, grid, out_dir / "slung_load.png"))
    for study, title, fmt in (
        (mismatch_study_of(plan, ctrls), "Model mismatch (`testbed study mismatch`)", "×{:g}"),
        (noise_study_of(plan, ctrls), "Sensor noise and bias (`testbed study noise`)", "{:g}x"),
    ):
        if study is None:
            continue
        lines += [*study_markdown(title, study, summary, fmt), ""]
        figures.append(
            heatmap(study, cells(study, summary), out_dir / f"{study.name}.png", title=title, level_format=fmt)
        )
    lines += [*(f"![{f.stem}]({f.name})" for f in figures), ""]
    lines += [
        "Configuration: " + _configuration(spec, plan, ctrls, workers, backend),
        "",
        report_footer(summary),
    ]
    path = out_dir / "bench.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _configuration(spec: str, plan: BenchPlan, ctrls: Sequence[str], workers, backend: str) -> str:
    parts = [
        f"spec `{spec}`",
        f"controllers {', '.join(ctrls)}",
        f"races {', '.join(plan.races) or '-'}",
        f"moderate turbulence (wind seed 1) on {', '.join(plan.turbulence) or '-'}",
        f"Table VIII {', '.join(plan.table8_ellipses) or '-'} x {', '.join(plan.table8_levels) or '-'}",
        f"stress {'-' if plan.stress is None else f'{len(plan.stress.items()) // len(plan.stress.controller)} cases'}",
        f"mismatch {plan.mismatch or '-'}",
        f"noise {plan.noise or '-'} seeds {list(plan.noise_seeds)}",
        f"studies on {', '.join(plan.study_scenarios)}",
        f"duration {'the scenarios' if plan.duration is None else f'{plan.duration:g} s'}",
        f"backend {backend}, workers {workers or 'all cores'}",
    ]
    return "; ".join(parts) + "."
