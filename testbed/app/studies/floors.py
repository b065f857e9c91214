"""`testbed study floors`: how much Table VIII's result rests on the tightening floors.

The thesis gives no floor for the tightened sets (45)-(46); the project's defaults (0.5 Ω_max for
the rate bound, 60 % of the thrust box's width kept: `controllers/tightening.py`,
docs/MODEL.md#departures) are its own choice, and the rate floor binds in every solve
(docs/FINDINGS.md F6). Here both floors move together, to a fraction f of the nominal bounds
(f = 1: no tightening left), and ours flies the full Table VIII grid at the force levels (5, 10,
15 N on each axis), 76 ellipses x 3 levels x 4 fractions = 912 runs. The defaults and SOTA are
read from Table VIII's store (`testbed reproduce table8`) where it exists, not flown again.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from testbed.app.runs.sweep import SweepItem, SweepStore, item, read_summary, run_sweep
from testbed.app.studies import as_markdown
from testbed.app.thesis.reproduce import OURS, SOTA
from testbed.harness.metrics import POSITION_ERROR_READINGS
from testbed.harness.provenance import report_footer

FRACTIONS = (0.25, 0.5, 0.75, 1.0)  # both floors, as fractions of the nominal bounds
FORCES = (5.0, 10.0, 15.0)  # N, Table VIII's force levels


def floor_controller(fraction: float) -> str:
    """``tightly-coupled`` with both floors at ``fraction`` of the nominal bounds (a spec the workers rebuild)."""
    return f"{OURS}[tightening.rate_floor_fraction={fraction:g},tightening.input_min_width_fraction={fraction:g}]"


def floor_items() -> list[SweepItem]:
    """The 912 runs, ellipse-major (a sweep stopped part-way still covers every fraction and level)."""
    from testbed.harness.scenarios import scenario_names

    return [
        item(s, floor_controller(f), disturbance__force=force)
        for s in scenario_names("table8")
        for force in FORCES
        for f in FRACTIONS
    ]


def _num(row: dict, key: str) -> float:
    value = row.get(f"metric:{key}", "")
    return float(value) if value not in ("", None) else float("nan")


def _cell(rows: list[dict], controller: str, force: float) -> str:
    sel = [r for r in rows if r["controller"] == controller and _num_param(r) == force]
    if not sel:
        return "not run"
    fin = [r for r in sel if r["status"] == "finished"]
    viol = sum(1 for r in sel if r["status"] != "finished" or _num(r, "rate_violation") > 0)
    medians = [
        np.median([_num(r, rmse) for r in fin]) if fin else np.nan for _, rmse in POSITION_ERROR_READINGS.values()
    ]
    return " / ".join(f"{m:.3f}" for m in medians) + f" ({viol}; {len(sel)})"


def _num_param(row: dict) -> float:
    value = row.get("param:disturbance.force") or ""
    return float(value) if value else 0.0


def run_floors(out_dir: Path, results: Path, *, table8: Path = Path("results/table8"), workers=None, report_only=False):
    """Fly (or resume) the 912 runs and write the sensitivity table; returns the report's path."""
    items = floor_items()
    if report_only:
        SweepStore(results, "floors", items).write_summary()
    else:
        run_sweep(items, results, name="floors", workers=workers, resume=True)
    rows = read_summary(results)
    base = read_summary(table8) if (table8 / "summary.csv").exists() else []
    readings = " / ".join(POSITION_ERROR_READINGS)
    lines = [
        "# Table VIII at the force levels: the tightening floors moved together",
        "",
        as_markdown(__doc__.split("\n\n", 1)[1].strip()),
        "",
        f"Median position RMSE [m] over the 76 ellipses ({readings} readings; docs/MODEL.md#readings), "
        "(violation cases: any |Ω_i| > 15 rad/s or not finished; runs).",
        "",
        "| floors | " + " | ".join(f"{f:g} N" for f in FORCES) + " |",
        "|---|" + "---|" * len(FORCES),
    ]
    for f in FRACTIONS:
        lines.append(f"| f = {f:g} | " + " | ".join(_cell(rows, floor_controller(f), force) for force in FORCES) + " |")
    if base:
        lines.append(
            "| defaults (0.5 Ω_max, 60 %), Table VIII | " + " | ".join(_cell(base, OURS, x) for x in FORCES) + " |"
        )
        lines.append("| SOTA (no tightening), Table VIII | " + " | ".join(_cell(base, SOTA, x) for x in FORCES) + " |")
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "floors.md"
    path.write_text("\n".join(lines) + "\n\n" + report_footer(rows) + "\n")
    return path
