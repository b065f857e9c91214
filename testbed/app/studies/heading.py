"""`testbed study heading`: where ours' heading error exceeds SOTA's, and a test of the thesis' cause.

The thesis reports ours with the lower heading error on all three RACE tracks (Table VI); here ours
is higher on RACE2, RACE3 and RACE1 with the load. The thesis' own explanation for its torque
cases is the tilt-prioritised attitude law (55) giving up yaw first. Two things are measured:

1. **Is it the metric?** The reported heading error is the difference of the ZYX yaw angles of the
   attitude and the reference attitude, which a pure tilt error also moves. Each logged attitude
   error ``q_e = q⁻¹ ⊗ q_r`` is split as (4.19)-(4.21) into the tilt that aligns the thrust axes and
   the yaw about the aligned body z; both parts are averaged over the run (every 10th step).
2. **Is it the tilt priority?** Ours is flown again with each of the law's two yaw-giving-up
   mechanisms removed: the §4.4.1 normalisation that caps the whole tilt torque (yaw included) at
   |τ_ext| (``gains.normalise_to_disturbance=False``), and the yaw gain raised to the tilt gain
   (``gains.k_y=3.0`` = k_r, Table IV). If the priority were the cause, either would bring ours'
   heading down towards SOTA's.
3. **Is it the tightened sets?** Ours' NMPC plans inside the residue-tightened rate and thrust sets
   (45)-(46), whose floors bind in every solve (docs/FINDINGS.md F6), SOTA's inside the nominal
   ones; a slower plan in yaw would show as a yaw error that INDI's gains cannot remove (it tracks
   the plan). Ours is flown with both floors at the nominal bounds (no tightening left, as
   ``testbed study floors`` at f = 1); if the sets were the cause, ours' yaw part would fall to SOTA's.

Ours and SOTA are read from the Table VI / VII stores (`testbed reproduce table6|table7`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.indi.attitude import attitude_error, decompose_attitude_error
from testbed.app.runs.sweep import SweepStore, item, read_summary, run_sweep
from testbed.app.studies import as_markdown
from testbed.app.studies.floors import floor_controller
from testbed.app.thesis.reproduce import OURS, SOTA
from testbed.core import TestbedError
from testbed.core.rotations import wrap_angle, yaw_from_quat
from testbed.harness.results import RunResult

TRACKS = ("race1", "race2", "race3", "race1_slung_load", "race2_slung_load")
VARIANTS = (f"{OURS}[gains.normalise_to_disturbance=False]", f"{OURS}[gains.k_y=3.0]", floor_controller(1.0))


def split_attitude_errors(quat: np.ndarray, q_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """|ZYX yaw difference|, |yaw part| and tilt part [rad], (M,) each, of attitudes ``quat`` against
    ``q_ref`` (M, 4) [w, x, y, z], the split (4.19)-(4.21) of ``q_e = q⁻¹ ⊗ q_r``."""
    zyx = np.abs(wrap_angle(yaw_from_quat(quat) - yaw_from_quat(q_ref)))
    parts = [decompose_attitude_error(attitude_error(q_cmd=qr, q_meas=q)) for q, qr in zip(quat, q_ref)]
    return zyx, np.abs([p.yaw_angle for p in parts]), np.array([p.tilt_angle for p in parts])


def attitude_error_split(result: RunResult, *, stride: int = 10) -> tuple[float, float, float]:
    """Mean ZYX heading error, mean yaw part and mean tilt part of a run's attitude error [deg]."""
    from testbed.harness.scenarios import get_scenario

    reference = get_scenario(result.scenario).reference()
    t = result.series["time"][::stride]
    _, q_ref = reference.positions_and_quaternions(t)
    return tuple(
        float(np.rad2deg(v.mean())) for v in split_attitude_errors(result.series["state"][::stride, 6:10], q_ref)
    )


def _store_runs(folder: Path) -> dict[tuple[str, str], RunResult]:
    out = {}
    for path in sorted((folder / "runs").glob("*.npz")):
        if path.name.endswith(".partial.npz"):
            continue
        r = RunResult.load(path)
        out[(r.scenario, r.controller)] = r
    return out


def run_heading(out_dir: Path, results: Path, *, tables: Path = Path("results"), workers=None, report_only=False):
    """Fly the two variants on the five tracks (10 runs), split every run's error, write the report."""
    for t in ("table6", "table7"):
        if not (tables / t / "summary.csv").exists():
            raise TestbedError(f"no store in {tables / t}: run `testbed reproduce {t}` first")
    items = [item(s, c) for s in TRACKS for c in VARIANTS]
    if report_only:
        SweepStore(results, "heading", items).write_summary()
    else:
        run_sweep(items, results, name="heading", workers=workers, resume=True)
    runs = {**_store_runs(tables / "table6"), **_store_runs(tables / "table7"), **_store_runs(results)}
    ctrls = (OURS, SOTA, *VARIANTS)
    lines = [
        "# Heading: ours against SOTA, split into its tilt and yaw parts",
        "",
        as_markdown(__doc__.split("\n\n", 1)[1].strip()),
        "",
        "Mean heading error as reported (ZYX yaw difference) / mean yaw part / mean tilt part of the attitude "
        "error [deg]:",
        "",
        "| track | " + " | ".join(f"`{c}`" for c in ctrls) + " |",
        "|---|" + "---|" * len(ctrls),
    ]
    for track in TRACKS:
        cells = []
        for c in ctrls:
            r = runs.get((track, c))
            if r is None or r.status.value != "finished":
                cells.append("-" if r is None else r.status.value)
                continue
            cells.append(" / ".join(f"{v:.2f}" for v in attitude_error_split(r)))
        lines.append(f"| {track} | " + " | ".join(cells) + " |")
    rows = read_summary(results)
    out_dir.mkdir(parents=True, exist_ok=True)
    from testbed.harness.provenance import report_footer

    path = out_dir / "heading.md"
    path.write_text("\n".join(lines) + "\n\n" + report_footer(rows) + "\n")
    return path
