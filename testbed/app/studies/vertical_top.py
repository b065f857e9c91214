"""`testbed study vertical-top`: how the top of the vertical ellipses is flown, fixed on SOTA.

The thesis flies all 36 vertical ellipses (4.34) and gives the reference construction (4.40)-(4.46)
for the horizontal ellipse only; at the top of a vertical ellipse with a/n > g the thrust must
point down. The candidates, stated before they were flown (the rule of docs/FINDINGS.md F15: chosen
on the baseline controller, SOTA, ours then read at the choice, never used to choose):

1. **The reference attitude** (:data:`~testbed.harness.references.ellipses.ATTITUDE_CONSTRUCTIONS`):
   ``flatness`` (exact: inverted over the top) or ``euler``, the thesis' (4.40)-(4.46) as printed,
   with the one-argument arctangent (upright over the top, the same body rates; angular
   accelerations by finite differences; docs/MODEL.md#ellipses). Flown on SOTA on the 36 vertical
   ellipses at Table VIII's baseline level; the 40 horizontal ones are the same under both (tested
   to 1e-12 in attitude and rates) and are read from the Table VIII store. Scored as the protocol
   study scores the start (RMSE mean, std and violation cases over the 76 against the thesis'
   baseline SOTA figures, mean |ln ratio|), at the per-axis reading chosen there.
2. **The §4.4.1 trigger** (the tilt-prioritised law off beyond a 90° reduced error, ours only, so it
   cannot be chosen on SOTA): ours flown with it (the thesis) and without it, under both
   attitudes, to show what it does on the tops it was written for.

The start is the protocol's choice (``bounded``, the Table VIII scenarios' default). "Flies its
whole duration" means the run finishes (no ``off_reference``, no crash, no divergence).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from testbed.app.runs.sweep import SweepItem, SweepStore, item, read_summary, run_sweep
from testbed.app.studies import as_markdown
from testbed.app.studies.protocol import TABLE8_BASELINE_SOTA, score
from testbed.app.thesis.reproduce import OURS, SOTA
from testbed.core import TestbedError
from testbed.harness.metrics import POSITION_ERROR_READINGS
from testbed.harness.references.ellipses import ATTITUDE_CONSTRUCTIONS

READING = "axis"  # the protocol's choice (docs/results/protocol.md)
TRIGGER_OFF = f"{OURS}[gains.flip_trigger_angle={math.pi!r}]"  # the reduced error never exceeds π
CONTROLLERS = (SOTA, OURS, TRIGGER_OFF)


def vertical_names() -> list[str]:
    from testbed.harness.scenarios import scenario_names

    return [n for n in scenario_names("table8") if n.startswith("ellipse_v_")]


def study_items(names: list[str]) -> list[SweepItem]:
    """Every vertical ellipse under every attitude construction and controller (216 runs)."""
    return [
        item(n, c, **({} if a == "flatness" else {"reference__attitude": a}))
        for a in ATTITUDE_CONSTRUCTIONS
        for c in CONTROLLERS
        for n in names
    ]


def _num(row: dict, key: str) -> float:
    value = row.get(f"metric:{key}", "")
    return float(value) if value not in ("", None) else float("nan")


def _violation(row: dict) -> bool:
    return row["status"] != "finished" or _num(row, "rate_violation") > 0


def _select(rows: list[dict], controller: str, attitude: str) -> list[dict]:
    want = "" if attitude == "flatness" else attitude
    return [r for r in rows if r["controller"] == controller and (r.get("param:reference.attitude") or "") == want]


def run_vertical_top(
    out_dir: Path, results: Path, *, tables: Path = Path("results"), workers: int | None = None, report_only=False
) -> Path:
    """Fly the candidates on the 36 vertical ellipses, score them on SOTA, write the report."""
    store8 = tables / "table8"
    if not (store8 / "summary.csv").exists():
        raise TestbedError(f"no Table VIII store in {store8}: run `testbed reproduce table8` first")
    baseline8 = [
        r
        for r in read_summary(store8)
        if not r.get("param:disturbance.force") and not r.get("param:disturbance.torque")
    ]
    horizontal = [r for r in baseline8 if r["controller"] == SOTA and r["scenario"].startswith("ellipse_h_")]
    names = vertical_names()
    items = study_items(names)
    if report_only:
        SweepStore(results, "vertical-top", items).write_summary()
    else:
        run_sweep(items, results, name="vertical-top", workers=workers, resume=True)
    rows = read_summary(results)
    key = POSITION_ERROR_READINGS[READING][1]

    lines = ["# The top of the vertical ellipses, fixed on the baseline controller (SOTA)", ""]
    lines += [as_markdown(__doc__.split("\n\n", 1)[1].strip()), ""]
    lines += ["## 1. The reference attitude, on SOTA", ""]
    lines += [
        f"SOTA at Table VIII's baseline level, position RMSE in the `{READING}` reading; the 40 horizontal "
        f"ellipses from {store8} ({len(horizontal)} rows). Thesis: {TABLE8_BASELINE_SOTA[0]}±"
        f"{TABLE8_BASELINE_SOTA[1]} m, {TABLE8_BASELINE_SOTA[2]} violation cases, all 76 flown.",
        "",
        "| attitude | vertical finished | vertical violations | violations (76) | RMSE mean±std (76) | "
        "RMSE vertical mean±std | score |",
        "|---|---|---|---|---|---|---|",
    ]
    scores = {}
    for a in ATTITUDE_CONSTRUCTIONS:
        vert = _select(rows, SOTA, a)
        every = vert + horizontal
        rmse = np.array([_num(r, key) for r in every if r["status"] == "finished"])
        rmse_v = np.array([_num(r, key) for r in vert if r["status"] == "finished"])
        viol = sum(map(_violation, every))
        s = score(
            [
                (float(rmse.mean()), TABLE8_BASELINE_SOTA[0]),
                (float(rmse.std()), TABLE8_BASELINE_SOTA[1]),
                (viol, TABLE8_BASELINE_SOTA[2]),
            ]
        )
        scores[a] = s
        fin = sum(r["status"] == "finished" for r in vert)
        lines.append(
            f"| {a} | {fin}/{len(vert)} | {sum(map(_violation, vert))} | {viol} | {rmse.mean():.3f}±{rmse.std():.3f} | "
            f"{_mean_std(rmse_v)} | {s:.3f} |"
        )
    best = min(scores, key=scores.get)
    lines += ["", f"**Chosen on SOTA: `{best}`.**", ""]
    lines += ["## 2. Ours at both attitudes, with and without the §4.4.1 trigger", ""]
    lines += [
        "The 36 vertical ellipses, baseline level.",
        "",
        "| attitude | controller | finished | violations | RMSE mean±std | median | heading [deg] |",
        "|---|---|---|---|---|---|---|",
    ]
    for a in ATTITUDE_CONSTRUCTIONS:
        for c in CONTROLLERS:
            sel = _select(rows, c, a)
            fin = [r for r in sel if r["status"] == "finished"]
            rmse = np.array([_num(r, key) for r in fin])
            heading = np.array([_num(r, "avg_heading_error_deg") for r in fin])
            lines.append(
                f"| {a} | `{c}` | {len(fin)}/{len(sel)} | {sum(map(_violation, sel))} | {_mean_std(rmse)} | "
                f"{np.median(rmse) if rmse.size else math.nan:.3f} | "
                f"{np.mean(heading) if heading.size else math.nan:.2f} |"
            )
    lines += ["", "Runs that did not finish, by attitude and controller:", ""]
    for a in ATTITUDE_CONSTRUCTIONS:
        for c in CONTROLLERS:
            bad = [f"{r['scenario']} ({r['status']})" for r in _select(rows, c, a) if r["status"] != "finished"]
            lines.append(f"- {a}, `{c}`: {', '.join(bad) if bad else 'none'}")
    from testbed.harness.provenance import report_footer

    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "vertical_top.md"
    path.write_text("\n".join(lines) + "\n\n" + report_footer(rows) + "\n")
    return path


def _mean_std(values: np.ndarray) -> str:
    return f"{values.mean():.3f}±{values.std():.3f}" if values.size else "-"
