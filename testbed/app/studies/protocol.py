"""`testbed study protocol`: what the thesis' text leaves open, fixed on the baseline controller.

The rule (docs/FINDINGS.md F15): for each unknown of the set-up, the candidates are stated here
before they are flown; the one chosen is the one under which the *baseline* controller (SOTA,
``loosely-coupled``) agrees best with the thesis' figures for it; ours (``tightly-coupled``) is
then read at that choice, as the test of the thesis' claim, never used to choose.

Two unknowns, in this order:

1. **The reading of the position error** (docs/MODEL.md#readings): ``norm`` or ``axis``. Scored on
   SOTA in Tables VI and VII (their runs do not depend on the second unknown) and Table VIII's
   baseline level, read from the tables' stores (``testbed reproduce table6|table7|table8``).
2. **The state the vertical ellipses start in** where the reference's top needs a body rate
   beyond Ω_max (13 of the 36, (4.34)): :data:`START_CANDIDATES`, flown on SOTA at Table VIII's
   baseline level over all 76 ellipses and scored at the reading chosen in 1.

Agreement score: the mean of ``|ln(ours_figure / thesis_figure)|`` over the compared figures (0 is
exact; 0.1 is about 10 % off), so that a figure twice too large and one half too small weigh the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from testbed.app.runs.sweep import SweepItem, SweepStore, item, read_summary, run_sweep
from testbed.app.studies import as_markdown
from testbed.app.thesis.reproduce import OURS, SOTA, TABLE6, TABLE7, TABLE8, store_row
from testbed.core import TestbedError
from testbed.harness.metrics import POSITION_ERROR_READINGS
from testbed.harness.provenance import report_footer


@dataclass(frozen=True)
class StartCandidate:
    """A rule for the start state of the ellipses: ``refused`` for the ellipses whose reference
    start is beyond the limits, ``others`` for the rest (QuadrotorScenario.start values)."""

    name: str
    refused: str
    others: str
    description: str


START_CANDIDATES = (
    StartCandidate("bounded", "bounded", "reference", "on the reference; rate scaled into Ω_max where beyond it"),
    StartCandidate("rest-where-refused", "rest", "reference", "on the reference; hovering at the start where refused"),
    StartCandidate("rest", "rest", "rest", "every ellipse from hover at its start point"),
)
TABLE8_BASELINE_SOTA = (0.17, 0.080, 6)  # Table VIII baseline, SOTA: RMSE mean, std [m], violation cases


def score(pairs: list[tuple[float, float]]) -> float:
    """Mean |ln(ours / thesis)| over (ours, thesis) pairs; inf where a figure is missing or zero."""
    logs = [abs(math.log(a / b)) if a > 0 and b > 0 and np.isfinite(a) else math.inf for a, b in pairs]
    return float(np.mean(logs)) if logs else math.inf


def _num(row: dict, key: str) -> float:
    value = row.get(f"metric:{key}", "")
    return float(value) if value not in ("", None) else float("nan")


def _finished(rows: list[dict], scenario: str, controller: str) -> dict | None:
    r = store_row(rows, scenario, controller)  # a store holds one row per scenario and controller
    return r if r is not None and r["status"] == "finished" else None


def race_pairs(rows: list[dict], thesis: dict, controller: str, reading: str) -> list[tuple[float, float]]:
    """(ours, thesis) average position errors [m] of ``controller`` on the tracks the thesis flew."""
    col = 0 if controller == OURS else 2
    key = POSITION_ERROR_READINGS[reading][0]
    out = []
    for scen, figures in thesis.items():
        if figures is None:
            continue
        r = _finished(rows, scen, controller)
        out.append((_num(r, key) if r else math.nan, figures[col]))
    return out


def table8_baseline(rows: list[dict], controller: str, reading: str) -> tuple[float, float, int, int]:
    """Baseline level of Table VIII: RMSE mean, std [m] over the finished runs, violation cases, runs."""
    sel = [
        r
        for r in rows
        if r["controller"] == controller
        and not r.get("param:disturbance.force")
        and not r.get("param:disturbance.torque")
    ]
    key = POSITION_ERROR_READINGS[reading][1]
    rmse = np.array([_num(r, key) for r in sel if r["status"] == "finished"])
    viol = sum(1 for r in sel if r["status"] != "finished" or _num(r, "rate_violation") > 0)
    return (float(rmse.mean()), float(rmse.std()), viol, len(sel)) if rmse.size else (math.nan, math.nan, viol, 0)


def _thesis_mean_std(text: str) -> tuple[float, float]:
    mean, std = text.split("±")
    return float(mean), float(std)


def start_items(names: list[str], refused: set[str]) -> list[SweepItem]:
    """SOTA at Table VIII's baseline, every ellipse under every distinct start the candidates use."""
    out = []
    for n in names:
        starts = {c.refused if n in refused else c.others for c in START_CANDIDATES}
        for start in sorted(starts):
            out.append(item(n, SOTA) if start == "reference" else item(n, SOTA, start=start))
    return out


def refused_ellipses(names: list[str]) -> set[str]:
    """The ellipses whose reference start needs a rate or thrust beyond the vehicle's limits."""
    from testbed.harness.scenarios import get_scenario

    out = set()
    for n in names:
        s = get_scenario(n).with_(start="reference")
        try:
            s.initial_state(s.reference())
        except TestbedError:
            out.add(n)
    return out


def run_protocol(
    out_dir: Path, results: Path, *, tables: Path = Path("results"), workers: int | None = None, report_only=False
) -> Path:
    """Score the readings on the tables' stores, fly the start candidates on SOTA, write the report."""
    from testbed.harness.scenarios import scenario_names

    stores = {t: tables / t for t in ("table6", "table7", "table8")}
    missing = [str(p) for p in stores.values() if not (p / "summary.csv").exists()]
    if missing:
        raise TestbedError(
            f"no table store in {', '.join(missing)}: run `testbed reproduce table6`, `table7` and `table8` first "
            f"(the stores are read from {tables}/)"
        )
    rows = {t: read_summary(p) for t, p in stores.items()}
    names = list(scenario_names("table8"))
    refused = refused_ellipses(names)
    items = start_items(names, refused)
    folder = results / "start"
    if report_only:
        SweepStore(folder, "protocol-start", items).write_summary()
    else:
        run_sweep(items, folder, name="protocol-start", workers=workers, resume=True)
    start_rows = read_summary(folder)

    lines = [
        "# The protocol: the set-up's unknowns fixed on the baseline controller (SOTA)",
        "",
        as_markdown(__doc__.split("\n\n", 1)[1]),
    ]
    lines += ["", "## 1. The reading of the position error", ""]
    lines += [
        "| table | figure | reading | SOTA / thesis | score SOTA | ours / thesis | score ours |",
        "|---|---|---|---|---|---|---|",
    ]
    thesis8 = _thesis_mean_std(TABLE8["baseline"][1]), _thesis_mean_std(TABLE8["baseline"][0])
    totals = {}
    for reading in POSITION_ERROR_READINGS:
        all_sota, all_ours = [], []
        for table, thesis in (("table6", TABLE6), ("table7", TABLE7)):
            sota = race_pairs(rows[table], thesis, SOTA, reading)
            ours = race_pairs(rows[table], thesis, OURS, reading)
            all_sota += sota
            all_ours += ours
            lines.append(
                f"| {table} | avg error, tracks | {reading} | {_pairs(sota)} | {score(sota):.3f} | {_pairs(ours)} | "
                f"{score(ours):.3f} |"
            )
        s8 = table8_baseline(rows["table8"], SOTA, reading)
        o8 = table8_baseline(rows["table8"], OURS, reading)
        sota8 = [(s8[0], thesis8[0][0]), (s8[1], thesis8[0][1])]
        ours8 = [(o8[0], thesis8[1][0]), (o8[1], thesis8[1][1])]
        all_sota += sota8
        all_ours += ours8
        lines.append(
            f"| table8 baseline | RMSE mean, std | {reading} | {_pairs(sota8)} | {score(sota8):.3f} | "
            f"{_pairs(ours8)} | {score(ours8):.3f} |"
        )
        totals[reading] = (score(all_sota), score(all_ours))
    reading = min(totals, key=lambda k: totals[k][0])
    races_only = {
        k: score(race_pairs(rows["table6"], TABLE6, SOTA, k) + race_pairs(rows["table7"], TABLE7, SOTA, k))
        for k in POSITION_ERROR_READINGS
    }
    lines += [
        "",
        "All figures together: "
        + "; ".join(f"{k}: SOTA {s:.3f}, ours {o:.3f}" for k, (s, o) in totals.items())
        + f". **Chosen on SOTA: `{reading}`.** The race tables alone (their runs do not depend on 2) choose "
        f"`{min(races_only, key=races_only.get)}` (" + "; ".join(f"{k} {v:.3f}" for k, v in races_only.items()) + ").",
        "",
        "## 2. The start state of the ellipses",
        "",
        f"{len(refused)} ellipses start beyond the limits on their reference: {', '.join(sorted(refused))}.",
        "",
        f"SOTA at Table VIII's baseline over the 76 ellipses, position RMSE in the `{reading}` reading; thesis "
        f"{TABLE8_BASELINE_SOTA[0]}±{TABLE8_BASELINE_SOTA[1]} m, {TABLE8_BASELINE_SOTA[2]} violation cases, all flown.",
        "",
        "| candidate | rule | finished | vertical finished | violations | RMSE mean±std | median | score |",
        "|---|---|---|---|---|---|---|---|",
    ]
    scores = {}
    key = POSITION_ERROR_READINGS[reading][1]
    for c in START_CANDIDATES:
        sel = []
        for n in names:
            start = c.refused if n in refused else c.others
            want = "" if start == "reference" else start
            sel += [r for r in start_rows if r["scenario"] == n and (r.get("param:start") or "") == want]
        fin = [r for r in sel if r["status"] == "finished"]
        rmse = np.array([_num(r, key) for r in fin])
        viol = sum(1 for r in sel if r["status"] != "finished" or _num(r, "rate_violation") > 0)
        s = score(
            [
                (float(rmse.mean()), TABLE8_BASELINE_SOTA[0]),
                (float(rmse.std()), TABLE8_BASELINE_SOTA[1]),
                (viol, TABLE8_BASELINE_SOTA[2]),
            ]
        )
        scores[c.name] = s
        vert = [r for r in fin if "_v_" in r["scenario"]]
        lines.append(
            f"| {c.name} | {c.description} | {len(fin)}/{len(sel)} | {len(vert)}/36 | {viol} | "
            f"{rmse.mean():.3f}±{rmse.std():.3f} | {np.median(rmse):.3f} | {s:.3f} |"
        )
    best = min(scores, key=scores.get)
    lines += ["", f"**Chosen on SOTA: `{best}`** (the ellipse scenarios' default, `QuadrotorScenario.start`)."]
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "protocol.md"
    path.write_text("\n".join(lines) + "\n\n" + report_footer(start_rows) + "\n")
    return path


def _pairs(pairs: list[tuple[float, float]]) -> str:
    return ", ".join(f"{a:.3f}/{b:.3g}" for a, b in pairs)
