"""`testbed study turbulence`: every controller of each vehicle in the air of MIL-F-8785C.

The wind fields are :mod:`testbed.core.wind`'s (docs/MODEL.md §10.1, docs/FINDINGS.md F18); the
plants feel them, the controllers only see their sensors. Conditions, the same for every
controller so that each cell of a column meets the same air (common random numbers):

* **still** air: the plain scenario (its runs are those of `testbed reproduce table6` / the
  wing's §V-B cases, shared through the run cache);
* **continuous turbulence**, Dryden light / moderate / severe (W20 = 15 / 30 / 45 kt) and von Kármán
  moderate, at the standard's 10 ft floor (L_u = L_v = 23.05 m, L_w = 3.05 m), crossed at the
  default V = 5 m/s (quadrotor) or at the freestream U (wing); each flown with the wind seeds
  :data:`SEEDS` (``wind.seed``; the same seeds on every scenario and controller);
* **discrete 1 - cos gusts** (MIL-F-8785C §3.7.5, deterministic, flown once), sized by the moderate
  turbulence they stand beside: peak 2σ (a level moderate turbulence passes about 5 % of the
  time) and length one scale length L crossed at the crossing speed, starting at
  :data:`GUST_START` (the vehicles are past their start-up transients and every track and
  ellipse is still flying). The quadrotor meets a *horizontal* gust along inertial +x (the u
  axis, 2σ_u = 6.06 m/s over L_u / V = 4.61 s) and a vertical *downdraft* (-z, 2σ_w = 3.09 m/s over
  L_w / V = 0.61 s: towards the floor, the side that ends a low flight); the wing an *up-gust*
  (+z, 2σ_w = 3.09 m/s over L_w / U: 0.25 s at 12 m/s, 0.11 s at 27 m/s).

Vehicles:

* **quadrotor**: the thesis' controllers (tightly-coupled, loosely-coupled, nmpc) and the
  example package's ``dfbc`` where it is registered (`testbed controllers`), on RACE1-3 and every
  :data:`EVERY`-th Table VIII ellipse (8 of 76, the mismatch and noise studies' sample, no force
  pulse); metrics: average position error in both readings (docs/MODEL.md#readings), average
  heading error, violations (any |Ω_i| > 15 rad/s, or not finished); the ellipses by the median
  position RMSE, as Table VIII;
* **wing**: ``wing-nmpc`` and ``wing-tightly-coupled`` at U = 12 and 27 m/s (Table III's speeds) on
  the §V-B LCO-suppression case (``wing_lco_<U>``: from [-0.02 m, 10°, 0, 0, 0], no §V-C
  sinusoid), the quasi-steady plant (the gust enters as the angle w/U; Küssner's lag is the
  unsteady plant's, not a scenario setting); metrics: RMSE of α, h, ḣ over the whole run (Table
  III's, the LCO suppression included) and from 3 s on (:data:`SETTLED`: the response to the air),
  the flap's RMS and time on its 10° bound from then on (flap use), means over the seeds.

`--sample`: RACE1 and one ellipse, one seed, both wing speeds (a few minutes); the full grid is
:func:`full_grid` (counts in the report). Resumable: one sweep over the run cache
(:mod:`testbed.app.runs.sweep`).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from testbed.app.runs.sweep import SweepItem, SweepStore, read_summary, run_sweep
from testbed.app.studies import as_markdown
from testbed.core import TestbedError
from testbed.core.quadrotor_model import POS
from testbed.core.wind import ALTITUDE_FLOOR, WindSettings, low_altitude_scales
from testbed.core.wing_params import FLAP_LIMIT_DEFAULT
from testbed.harness.metrics import POSITION_ERROR_READINGS
from testbed.harness.provenance import provenance, report_footer

THESIS_CONTROLLERS = ("tightly-coupled", "loosely-coupled", "nmpc")
EXAMPLE_CONTROLLER = "dfbc"  # examples/testbed-dfbc, an entry point once installed
WING_CONTROLLERS = ("wing-nmpc", "wing-tightly-coupled")
RACES = ("race1", "race2", "race3")
WING_SPEEDS = (12, 27)  # m/s, Table III
SEEDS = (1, 2, 3)  # wind seeds of every turbulence condition
EVERY = 10  # every n-th Table VIII ellipse
GUST_START = 4.0  # s
TABLE8 = "table8"  # the group of the Table VIII ellipses


@dataclass(frozen=True)
class Condition:
    """The air of one column: ``wind`` (``wind.*`` overrides, docs/MODEL.md#wind); ``seeded``: flown
    once per wind seed (turbulence) rather than once (still air, a deterministic gust)."""

    name: str
    label: str
    wind: tuple[tuple[str, Any], ...] = ()
    seeded: bool = False

    def params(self, seed: int) -> tuple[tuple[str, Any], ...]:
        return self.wind + ((("wind.seed", seed),) if self.seeded else ())


def _turbulence(intensity: str, form: str = "dryden") -> Condition:
    wind = (("wind.turbulence", intensity),) + ((("wind.form", form),) if form != "dryden" else ())
    label = f"{'Dryden' if form == 'dryden' else 'von Kármán'} {intensity}"
    return Condition(f"{form}-{intensity}", label, wind, seeded=True)


def moderate_scales(crossing_speed: float):
    """The standard's moderate σ, L at the 10 ft floor, crossed at ``crossing_speed`` [m/s]."""
    return low_altitude_scales("moderate", ALTITUDE_FLOOR, crossing_speed)


def gust(name: str, label: str, axis: int, sign: float, crossing_speed: float) -> Condition:
    """A 1 - cos gust on inertial ``axis`` (0: x, 2: z) of peak ``sign`` 2σ and length L of moderate
    turbulence's component on that axis, crossed at ``crossing_speed`` [m/s] (see the module doc)."""
    sc = moderate_scales(crossing_speed)
    amplitude = [0.0, 0.0, 0.0]
    amplitude[axis] = round(sign * 2.0 * sc.sigma[axis], 4)
    duration = round(sc.length[axis] / crossing_speed, 4)
    wind = (
        ("wind.gust.amplitude", tuple(amplitude)),
        ("wind.gust.duration", duration),
        ("wind.gust.start", GUST_START),
    )
    return Condition(name, label, wind)


STILL = Condition("still", "still")
TURBULENCE = tuple(_turbulence(i) for i in ("light", "moderate", "severe")) + (_turbulence("moderate", "von_karman"),)
CROSSING = WindSettings().airspeed  # m/s, the quadrotor's (docs/MODEL.md#wind)
QUAD_CONDITIONS = (
    STILL,
    *TURBULENCE,
    gust("gust-x", "gust +x", 0, +1.0, CROSSING),
    gust("gust-down", "gust down", 2, -1.0, CROSSING),
)
WING_TURBULENCE = TURBULENCE[:3]  # the wing takes the vertical component: Dryden's light / moderate / severe


def wing_conditions(speed: float) -> tuple[Condition, ...]:
    """Still, Dryden light / moderate / severe and the up-gust crossed at the freestream ``speed``."""
    return (STILL, *WING_TURBULENCE, gust("gust-up", "gust up", 2, +1.0, float(speed)))


def moderate_turbulence_params(seed: int = SEEDS[0]) -> tuple[tuple[str, Any], ...]:
    """The overrides of Dryden moderate turbulence with wind seed ``seed`` (the bench's row uses them)."""
    return tuple(sorted(TURBULENCE[1].params(seed)))


def quadrotor_controllers() -> tuple[str, ...]:
    """The thesis' three and the example's ``dfbc`` where it is registered."""
    from testbed.app.controller_registry import controller_names

    return THESIS_CONTROLLERS + ((EXAMPLE_CONTROLLER,) if EXAMPLE_CONTROLLER in controller_names() else ())


# --- the grid --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One run of the grid: its ``group`` (a track, ``table8`` or ``U12``/``U27``), condition and wind seed."""

    vehicle: str  # "quadrotor" | "wing"
    group: str
    controller: str
    condition: str
    seed: int | None
    item: SweepItem


@dataclass(frozen=True)
class TurbulenceGrid:
    """What the study flies. ``races`` and ``ellipses``: quadrotor scenarios; ``wing_speeds``: U [m/s]
    of ``wing_lco_<U>``; ``seeds``: wind seeds of the seeded conditions; ``duration``: an override of
    every run's duration [s] (None: the scenarios' own; for tests)."""

    name: str
    races: tuple[str, ...]
    ellipses: tuple[str, ...]
    quad_controllers: tuple[str, ...]
    quad_conditions: tuple[Condition, ...] = QUAD_CONDITIONS
    wing_speeds: tuple[int, ...] = WING_SPEEDS
    wing_controllers: tuple[str, ...] = WING_CONTROLLERS
    wing_condition_names: tuple[str, ...] | None = None  # None: all of wing_conditions(U)
    seeds: tuple[int, ...] = SEEDS
    duration: float | None = None

    def __post_init__(self) -> None:
        if not self.seeds:
            raise TestbedError("turbulence grid: no wind seeds; give at least one (e.g. seeds=(1,))")

    def wing_conditions(self, speed: float) -> tuple[Condition, ...]:
        every = wing_conditions(speed)
        keep = self.wing_condition_names
        return every if keep is None else tuple(c for c in every if c.name in keep)

    @property
    def groups(self) -> tuple[str, ...]:
        """The quadrotor's panels: each track, then the ellipses together."""
        return self.races + ((TABLE8,) if self.ellipses else ())

    def _item(self, scenario: str, controller: str, params: tuple[tuple[str, Any], ...]) -> SweepItem:
        extra = () if self.duration is None else (("duration", self.duration),)
        return SweepItem(scenario, controller, tuple(sorted(params + extra)))

    def _runs(self, vehicle: str, group: str, scenario: str, controllers, conditions, seeds) -> list[Case]:
        """The runs of ``scenario`` under ``conditions``, the seeded ones with the wind ``seeds`` only."""
        out = []
        for cond in conditions:
            for seed in seeds if cond.seeded else (None,):
                for c in controllers:
                    params = cond.params(seed) if cond.seeded else cond.wind
                    out.append(Case(vehicle, group, c, cond.name, seed, self._item(scenario, c, params)))
        return out

    def cases(self) -> list[Case]:
        """Every run: the wing's, then the quadrotor's in rounds, the first with every condition once
        (the first wind seed) on every scenario, then one round per further seed, so a sweep stopped
        part-way has whole tables at fewer seeds."""
        out = []
        for u in self.wing_speeds:
            out += self._runs(
                "wing", f"U{u}", f"wing_lco_{u}", self.wing_controllers, self.wing_conditions(u), self.seeds
            )
        for k, seed in enumerate(self.seeds):
            conds = self.quad_conditions if k == 0 else tuple(c for c in self.quad_conditions if c.seeded)
            for s in self.races:
                out += self._runs("quadrotor", s, s, self.quad_controllers, conds, (seed,))
            for s in self.ellipses:
                out += self._runs("quadrotor", TABLE8, s, self.quad_controllers, conds, (seed,))
        return out

    def items(self) -> list[SweepItem]:
        return [c.item for c in self.cases()]

    def counts(self) -> dict[str, int]:
        """Runs per vehicle and in all (the report states them)."""
        cases = self.cases()
        quad = sum(c.vehicle == "quadrotor" for c in cases)
        return {"quadrotor": quad, "wing": len(cases) - quad, "total": len(cases)}


def full_grid(every: int = EVERY) -> TurbulenceGrid:
    from testbed.app.studies.race_gap import ellipse_sample

    return TurbulenceGrid("full", RACES, ellipse_sample(every), quadrotor_controllers())


def sample_grid() -> TurbulenceGrid:
    return TurbulenceGrid("sample", ("race1",), ("ellipse_h_n1_v15_a30",), quadrotor_controllers(), seeds=SEEDS[:1])


# --- reading the store -----------------------------------------------------------------------------
def _num(row: dict | None, key: str) -> float:
    value = (row or {}).get(f"metric:{key}", "")
    return float(value) if value not in ("", None, "nan") else float("nan")


def _violation(row: dict) -> bool:
    return row["status"] != "finished" or _num(row, "rate_violation") > 0


@dataclass(frozen=True)
class QuadCell:
    """A (group, controller, condition): runs, finished, violations; position error (norm, axis) [m]
    and heading [deg]: a track's mean average error over its finished runs, the ellipses' median RMSE."""

    runs: int
    expected: int
    finished: int
    violations: int
    error: tuple[float, float]
    heading: float
    deviation: float = float("nan")  # a gust's: the largest distance from the still-air flight [m] (gust_deviation)


@dataclass(frozen=True)
class WingCell:
    """A (speed, controller, condition): means over the finished seeds of the whole run's RMSE of α
    [deg], h [m], ḣ [m/s] (Table III's), of the same from :data:`SETTLED` s on (``settled_*``, the
    response to the air once the LCO is suppressed), of the flap's RMS [deg] and of the fraction of time
    its command sits on the bound |β_c| = 10° from then on (``flap_bound``)."""

    runs: int
    expected: int
    finished: int
    alpha: float
    h: float
    h_dot: float
    settled_alpha: float
    settled_h: float
    settled_h_dot: float
    flap_rms: float
    flap_bound: float


def _stat(values: list[float], how) -> float:
    values = [v for v in values if np.isfinite(v)]
    return float(how(values)) if values else float("nan")


def gust_deviation(result, still) -> float:
    """The largest distance [m] between the positions of two runs of one scenario (a gust's and the
    still air's, same controller) over the time both flew: the gust's own effect on the path."""
    n = min(len(result.series["time"]), len(still.series["time"]))
    a, b = np.asarray(result.series["state"])[:n, POS], np.asarray(still.series["state"])[:n, POS]
    return float(np.max(np.linalg.norm(a - b, axis=1))) if n else float("nan")


def quad_cell(rows: list[dict], group: str, expected: int, deviations: Sequence[float] = ()) -> QuadCell:
    fin = [r for r in rows if r["status"] == "finished"]
    ellipses = group == TABLE8
    how = np.median if ellipses else np.mean
    col = 1 if ellipses else 0  # RMSE (Table VIII) or the average error (Tables VI, VII)
    error = tuple(_stat([_num(r, keys[col]) for r in fin], how) for keys in POSITION_ERROR_READINGS.values())
    heading = _stat([_num(r, "avg_heading_error_deg") for r in fin], how)
    deviation = _stat(list(deviations), how)
    return QuadCell(len(rows), expected, len(fin), sum(map(_violation, rows)), error, heading, deviation)


SETTLED = 3.0  # s: in still air the LCO is suppressed by then (measured: |α| < 0.22°, |h| < 3.6 mm after 3 s)
NO_SERIES = (float("nan"),) * 5


def settled_response(
    result, *, since: float = SETTLED, flap_limit: float = FLAP_LIMIT_DEFAULT
) -> tuple[float, float, float, float, float]:
    """A wing run's RMS of α [deg], h [m], ḣ [m/s] and β [deg] over t >= ``since`` [s] (state
    [h, α, ḣ, α̇, β]), and the fraction of those steps whose flap command |β_c| is on ``flap_limit`` [rad]."""
    t, x = np.asarray(result.series["time"]), np.asarray(result.series["state"])
    tail = t >= since
    if not tail.any():
        return NO_SERIES

    def rms(v):
        return float(np.sqrt(np.mean(v**2)))

    command = np.asarray(result.series["command"])[tail, 0]
    command = command[np.isfinite(command)]
    at_bound = float(np.mean(np.abs(command) >= (1.0 - 1e-6) * flap_limit)) if command.size else float("nan")
    x = x[tail]
    return float(np.degrees(rms(x[:, 1]))), rms(x[:, 0]), rms(x[:, 2]), float(np.degrees(rms(x[:, 4]))), at_bound


def wing_cell(rows: list[dict], series: list[tuple[float, ...]], expected: int) -> WingCell:
    """``series``: each row's :func:`settled_response` (NaN where its run could not be loaded)."""
    fin = [i for i, r in enumerate(rows) if r["status"] == "finished"]

    def mean(values):
        return _stat([values[i] for i in fin], np.mean)

    whole = [mean([_num(r, k) for r in rows]) for k in ("rmse_alpha_deg", "rmse_h", "rmse_h_dot")]
    return WingCell(len(rows), expected, len(fin), *whole, *(mean([s[k] for s in series]) for k in range(5)))


@dataclass(frozen=True)
class Tables:
    """The grid's cells, by (group, controller, condition), and each run's row by item id."""

    grid: TurbulenceGrid
    quad: dict[tuple[str, str, str], QuadCell]
    wing: dict[tuple[str, str, str], WingCell]
    rows: dict[str, dict]


def tables(grid: TurbulenceGrid, rows: Sequence[dict], store: SweepStore | None = None) -> Tables:
    """Aggregate ``rows`` (the sweep's summary) into cells; ``store``: where the wing runs are loaded
    from for their settled response (None: not loaded, NaN)."""
    by_id = {r["id"]: r for r in rows}
    groups: dict[tuple[str, str, str], list[Case]] = {}
    still: dict[tuple[str, str], SweepItem] = {}
    for case in grid.cases():
        groups.setdefault((case.group, case.controller, case.condition), []).append(case)
        if case.condition == STILL.name:
            still[(case.item.scenario, case.controller)] = case.item
    gusts = {c.name for c in grid.quad_conditions if not c.seeded and c.name != STILL.name}
    shown = {} if store is None else store.shown_keys()  # after a source change: the runs the folder shows
    quad, wing = {}, {}
    for key, cases in groups.items():
        present = [c for c in cases if c.item.id in by_id]
        found = [by_id[c.item.id] for c in present]
        if cases[0].vehicle == "quadrotor":
            deviations = []
            if key[2] in gusts and store is not None:
                deviations = [
                    _deviation(store, shown, c.item, still.get((c.item.scenario, c.controller))) for c in present
                ]
            quad[key] = quad_cell(found, key[0], len(cases), deviations)
        else:
            wing[key] = wing_cell(found, [_settled(store, shown, c.item) for c in present], len(cases))
    return Tables(grid, quad, wing, by_id)


def _deviation(store: SweepStore, shown: dict[str, str], it: SweepItem, still: SweepItem | None) -> float:
    if still is None or it.id not in shown or still.id not in shown:
        return float("nan")
    return gust_deviation(store.cache.load(shown[it.id]), store.cache.load(shown[still.id]))


def _settled(store: SweepStore | None, shown: dict[str, str], it: SweepItem) -> tuple[float, ...]:
    if store is None or it.id not in shown:
        return NO_SERIES
    result = store.cache.load(shown[it.id])
    return settled_response(result) if result.series.get("state") is not None else NO_SERIES


# --- the report ------------------------------------------------------------------------------------
def _f(v: float, fmt: str = ".3f") -> str:
    return format(v, fmt) if np.isfinite(v) else "-"


def quad_text(cell: QuadCell, still: QuadCell | None) -> str:
    """``norm / axis m · heading° (×ratio of the norm to still air) · k viol. [finished/run]``."""
    if not cell.runs:
        return "not run"
    text = f"{_f(cell.error[0])} / {_f(cell.error[1])} · {_f(cell.heading, '.2f')}°"
    if still is not None and still is not cell and np.isfinite(still.error[0]) and np.isfinite(cell.error[0]):
        text += f" (×{cell.error[0] / still.error[0]:.2f})"
    if cell.violations:
        text += f" · {cell.violations} viol."
    if cell.finished < cell.runs:
        text += f" [{cell.finished}/{cell.runs} fin.]"
    if cell.runs < cell.expected:
        text += f" [{cell.runs} of {cell.expected} run]"
    return text


def wing_text(cell: WingCell, *, settled: bool = False) -> str:
    """``α° / h mm / ḣ m/s`` of the whole run, or (``settled``) from :data:`SETTLED` s on ``· β RMS° / % at bound``."""
    if not cell.runs:
        return "not run"
    if settled:
        text = (
            f"{_f(cell.settled_alpha, '.2f')} / {_f(1e3 * cell.settled_h, '.1f')} / "
            f"{_f(cell.settled_h_dot, '.3f')} · {_f(cell.flap_rms, '.2f')}° / {_f(100 * cell.flap_bound, '.0f')} %"
        )
    else:
        text = f"{_f(cell.alpha, '.2f')} / {_f(1e3 * cell.h, '.1f')} / {_f(cell.h_dot, '.3f')}"
    if cell.finished < cell.runs:
        text += f" [{cell.finished}/{cell.runs} fin.]"
    if cell.runs < cell.expected:
        text += f" [{cell.runs} of {cell.expected} run]"
    return text


def _group_title(group: str, grid: TurbulenceGrid) -> str:
    if group == TABLE8:
        n = len(grid.ellipses)
        return f"Table VIII sample ({n} ellipse{'s' if n != 1 else ''}, no force pulse)"
    return group.upper()


def _conditions_markdown(grid: TurbulenceGrid) -> list[str]:
    lines = ["| vehicle | condition | wind overrides (`--set`) | runs per controller and scenario |"]
    lines.append("|---|---|---|---|")
    speeds = [(f"quadrotor (V = {CROSSING:g} m/s)", grid.quad_conditions)] if grid.groups else []
    speeds += [(f"wing, U = {u} m/s", grid.wing_conditions(u)) for u in grid.wing_speeds]
    for vehicle, conds in speeds:
        for c in conds:
            sets = ", ".join(f"`{k}={v}`" for k, v in c.wind) or "(none)"
            if c.seeded:
                sets += f", `wind.seed` in {list(grid.seeds)}"
            n = len(grid.seeds) if c.seeded else 1
            lines.append(f"| {vehicle} | {c.label} | {sets} | {n} |")
    return lines


def _all_finished(cell: QuadCell) -> bool:
    return cell.runs > 0 and cell.finished == cell.runs


def summary_lines(t: Tables) -> list[str]:
    """Computed statements: per controller the RACE mean of the norm error per condition over still
    air, and which controller is lowest in each condition on each group."""
    grid = t.grid
    lines = []
    names = [c.name for c in grid.quad_conditions]
    if grid.races and "still" in names:
        lines += ["Mean over the RACE tracks of the average position error (norm) over its still-air value:", ""]
        lines += ["| controller | " + " | ".join(c.label for c in grid.quad_conditions[1:]) + " |"]
        lines += ["|---|" + "---|" * (len(names) - 1)]
        for ctrl in grid.quad_controllers:
            cells = []
            for cond in names[1:]:
                q = [
                    t.quad[(g, ctrl, cond)].error[0] / t.quad[(g, ctrl, "still")].error[0]
                    for g in grid.races
                    if t.quad[(g, ctrl, cond)].finished and t.quad[(g, ctrl, "still")].finished
                ]
                cells.append(f"×{np.mean(q):.2f}" if q else "-")
            lines.append(f"| `{ctrl}` | " + " | ".join(cells) + " |")
        lines.append("")
    best = []
    for g in grid.groups:
        parts = []
        for cond in grid.quad_conditions:
            vals = {c: t.quad[(g, c, cond.name)].error[0] for c in grid.quad_controllers}
            vals = {c: v for c, v in vals.items() if np.isfinite(v) and _all_finished(t.quad[(g, c, cond.name)])}
            if vals:
                parts.append(f"{cond.label}: `{min(vals, key=vals.get)}`")
        if parts:
            best.append(f"- {_group_title(g, grid)}: " + "; ".join(parts))
    if best:
        lines += ["Lowest position error (norm) among the controllers that finished every run, per condition:", ""]
        lines += [*best, ""]
    return lines


def report_markdown(t: Tables, *, commit_rows: Sequence[dict], figures: Sequence[Path]) -> str:
    grid = t.grid
    counts = grid.counts()
    readings = " / ".join(POSITION_ERROR_READINGS)
    lines = [
        "# Turbulence: every controller in the air of MIL-F-8785C",
        "",
        as_markdown(__doc__.split("\n\n", 1)[1].split("\n\n`--sample`")[0].strip()),
        "",
        f"Grid `{grid.name}`: {counts['total']} runs ({counts['quadrotor']} quadrotor, {counts['wing']} wing), "
        f"{len(t.rows)} in the store. Quadrotor controllers {', '.join(f'`{c}`' for c in grid.quad_controllers)} "
        f"on {', '.join(grid.races) or '-'}"
        + (f" and the ellipses {', '.join(grid.ellipses)}" if grid.ellipses else "")
        + f"; wing controllers {', '.join(f'`{c}`' for c in grid.wing_controllers)} at U = "
        f"{', '.join(str(u) for u in grid.wing_speeds) or '-'} m/s. Wind seeds {list(grid.seeds)}; every sweep "
        "item's own seed 0 (no sensor noise). MuJoCo plant"
        + (f"; every run cut to {grid.duration:g} s" if grid.duration is not None else "")
        + ".",
        "",
        *_conditions_markdown(grid),
        "",
    ]
    for g in grid.groups:
        kind = (
            f"median position RMSE [m] ({readings}) over ellipses x seeds"
            if g == TABLE8
            else f"average position error [m] ({readings}), mean over the seeds"
        )
        lines += [
            f"## Quadrotor, {_group_title(g, grid)}",
            "",
            f"Cells: {kind} · heading error [deg] (× the norm over the same controller's still air) · violation "
            "cases (any |Ω_i| > 15 rad/s, or not finished).",
            "",
            "| controller | " + " | ".join(c.label for c in grid.quad_conditions) + " |",
            "|---|" + "---|" * len(grid.quad_conditions),
        ]
        for ctrl in grid.quad_controllers:
            still = t.quad.get((g, ctrl, "still"))
            cells = [quad_text(t.quad[(g, ctrl, c.name)], still) for c in grid.quad_conditions]
            lines.append(f"| `{ctrl}` | " + " | ".join(cells) + " |")
        lines.append("")
        gusts = [c for c in grid.quad_conditions if not c.seeded and c.name != STILL.name]
        if gusts:
            how = "median over the ellipses" if g == TABLE8 else "one run"
            lines += [
                f"Gust response ({how}): the largest distance [m] of the path from the same controller's still-air "
                "path: "
                + "; ".join(
                    f"`{ctrl}` " + " / ".join(_f(t.quad[(g, ctrl, c.name)].deviation) for c in gusts)
                    for ctrl in grid.quad_controllers
                )
                + f" ({' / '.join(c.label for c in gusts)}).",
                "",
            ]
    for u in grid.wing_speeds:
        conds = grid.wing_conditions(u)
        lines += [
            f"## Wing, U = {u} m/s (`wing_lco_{u}`)",
            "",
            "Whole run (Table III's RMSE, the LCO suppression from 10° included): RMSE of α [deg] / h [mm] / "
            "ḣ [m/s], means over the seeds.",
            "",
            "| controller | " + " | ".join(c.label for c in conds) + " |",
            "|---|" + "---|" * len(conds),
        ]
        for ctrl in grid.wing_controllers:
            lines.append(
                f"| `{ctrl}` | " + " | ".join(wing_text(t.wing[(f"U{u}", ctrl, c.name)]) for c in conds) + " |"
            )
        lines += [
            "",
            f"From {SETTLED:g} s on (the response to the air once the LCO is suppressed; the gust starts at "
            f"{GUST_START:g} s): RMS of α [deg] / h [mm] / ḣ [m/s] · flap RMS [deg] / the time its command is on "
            "the 10° bound.",
            "",
            "| controller | " + " | ".join(c.label for c in conds) + " |",
            "|---|" + "---|" * len(conds),
        ]
        for ctrl in grid.wing_controllers:
            cells = [wing_text(t.wing[(f"U{u}", ctrl, c.name)], settled=True) for c in conds]
            lines.append(f"| `{ctrl}` | " + " | ".join(cells) + " |")
        lines.append("")
    lines += summary_lines(t)
    lines += [*(f"![{f.stem}]({f.name})" for f in figures), ""]
    lines += [report_footer(list(commit_rows))]
    return "\n".join(lines) + "\n"


RATIO_CLIP = 2.0  # the quadrotor heat map's colour: × still air, 1 (green) to 2 and beyond (red)


def _quad_panels(t: Tables, *, heading: bool = False):
    """Panels of the norm position error (or the heading error) coloured by its ratio to the same
    controller's still air (linear, clipped at :data:`RATIO_CLIP`), the value and the ratio written in."""
    from testbed.app.plots import HeatmapPanel

    grid, panels = t.grid, []
    has_still = STILL.name in [c.name for c in grid.quad_conditions]

    def value(cell: QuadCell) -> float:
        return cell.heading if heading else cell.error[0]

    for g in grid.groups:
        values = np.full((len(grid.quad_controllers), len(grid.quad_conditions)), np.nan)
        texts = []
        for i, ctrl in enumerate(grid.quad_controllers):
            base = value(t.quad[(g, ctrl, STILL.name)]) if has_still else float("nan")
            row = []
            for j, cond in enumerate(grid.quad_conditions):
                cell = t.quad[(g, ctrl, cond.name)]
                v = value(cell)
                text = _f(v, ".2f" if heading else ".3f")
                if np.isfinite(base) and np.isfinite(v) and base > 0:
                    values[i, j] = v / base
                    text += f"\n×{v / base:.2f}" if cond.name != STILL.name else ""
                if cell.violations:
                    text += f"\n{cell.violations} viol."
                row.append(text)
            texts.append(tuple(row))
        what = "heading" if heading else ("median RMSE" if g == TABLE8 else "avg error")
        conds = tuple(c.label for c in grid.quad_conditions)
        title = _group_title(g, grid)
        panels.append(
            HeatmapPanel(
                title,
                values,
                tuple(texts),
                grid.quad_controllers,
                conds,
                f"{what} / still air",
                log=False,
                vmin=1.0,
                vmax=RATIO_CLIP,
            )
        )
    return panels


WING_METRICS = (  # the heat maps': from SETTLED s on
    ("settled_alpha", "α RMS [deg]", ".2f", 1.0),
    ("settled_h", "h RMS [mm]", ".2f", 1e3),
    ("settled_h_dot", "ḣ RMS [m/s]", ".3f", 1.0),
    ("flap_rms", "flap RMS [deg]", ".2f", 1.0),
)


def _wing_panels(t: Tables):
    from testbed.app.plots import HeatmapPanel

    grid, panels = t.grid, []
    for attr, label, fmt, scale in WING_METRICS:
        for u in grid.wing_speeds:
            conds = grid.wing_conditions(u)
            values = np.array(
                [[scale * getattr(t.wing[(f"U{u}", c, k.name)], attr) for k in conds] for c in grid.wing_controllers]
            )
            texts = tuple(tuple(_f(v, fmt) for v in row) for row in values)
            panels.append(
                HeatmapPanel(
                    f"U = {u} m/s: {label}",
                    values,
                    texts,
                    grid.wing_controllers,
                    tuple(c.label for c in conds),
                    label,
                    log=False,
                )
            )
    return panels


def figures(t: Tables, out_dir: Path) -> list[Path]:
    """The heat maps (controller x condition): quadrotor position and heading error per group, wing per speed."""
    from testbed.app.plots import annotated_heatmaps

    out = []
    if t.grid.groups:
        title = (
            "Quadrotor in turbulence: position error (norm) [m] and × the same controller's still air (colour, "
            f"clipped at ×{RATIO_CLIP:g}); violation cases"
        )
        out.append(annotated_heatmaps(_quad_panels(t), out_dir / "turbulence_quadrotor.png", title=title))
        title = (
            "Quadrotor in turbulence: average heading error [deg] and × the same controller's still air (colour, "
            f"clipped at ×{RATIO_CLIP:g}); violation cases"
        )
        out.append(
            annotated_heatmaps(_quad_panels(t, heading=True), out_dir / "turbulence_quadrotor_heading.png", title=title)
        )
    if t.grid.wing_speeds:
        title = f"Wing section (wing_lco_U) in vertical turbulence, from {SETTLED:g} s on: means over the seeds"
        out.append(
            annotated_heatmaps(
                _wing_panels(t), out_dir / "turbulence_wing.png", title=title, ncols=len(t.grid.wing_speeds)
            )
        )
    return out


def record(t: Tables) -> dict:
    """The cells as JSON (for FINDINGS and tests): ``quadrotor`` / ``wing`` -> group -> controller -> condition."""
    quad: dict = {}
    for (g, c, k), cell in t.quad.items():
        quad.setdefault(g, {}).setdefault(c, {})[k] = cell.__dict__
    wing: dict = {}
    for (g, c, k), cell in t.wing.items():
        wing.setdefault(g, {}).setdefault(c, {})[k] = cell.__dict__
    return {"quadrotor": quad, "wing": wing}


def run_turbulence(
    out_dir: Path = Path("renders/turbulence"),
    results: Path = Path("results/turbulence"),
    *,
    sample: bool = False,
    every: int = EVERY,
    grid: TurbulenceGrid | None = None,
    workers: int | None = None,
    report_only: bool = False,
    progress: bool = True,
) -> Path:
    """Fly (or resume) the grid into ``results/<grid>`` and write ``turbulence.md``, ``.json`` and the
    heat maps into ``out_dir``; ``grid``: None for :func:`sample_grid` (``sample``) or :func:`full_grid`."""
    grid = grid or (sample_grid() if sample else full_grid(every))
    folder = Path(results) / grid.name
    items = grid.items()
    if report_only:
        store = SweepStore(folder, f"turbulence_{grid.name}", items)
        store.write_summary()
    else:
        store = run_sweep(items, folder, name=f"turbulence_{grid.name}", workers=workers, progress=progress)
    rows = read_summary(folder)
    mine = {it.id for it in items}
    rows = [r for r in rows if r["id"] in mine]
    t = tables(grid, rows, store)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    pngs = figures(t, out_dir)
    path = out_dir / "turbulence.md"
    path.write_text(report_markdown(t, commit_rows=rows, figures=pngs))
    payload = {
        "grid": grid.name,
        "counts": grid.counts(),
        "seeds": list(grid.seeds),
        "quad_controllers": list(grid.quad_controllers),
        "wing_controllers": list(grid.wing_controllers),
        "races": list(grid.races),
        "ellipses": list(grid.ellipses),
        "wing_speeds": list(grid.wing_speeds),
        "duration": grid.duration,
        "conditions": {
            "quadrotor": [c.__dict__ for c in grid.quad_conditions],
            **{f"U{u}": [c.__dict__ for c in grid.wing_conditions(u)] for u in grid.wing_speeds},
        },
        **record(t),
        "provenance": provenance(),
    }
    (out_dir / "turbulence.json").write_text(json.dumps(payload, indent=1, default=str))
    return path
