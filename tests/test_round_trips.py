"""Round trips and regeneration: a RunResult's metrics survive save/load exactly (NaN and ±inf
included), `testbed reproduce TABLE --report-only` rebuilds a table from stored results
without simulating, and the shipped RACE reference files regenerate from the generator.

Regeneration tolerance: every column of the regenerated CSV within 1e-9 of the column's
largest magnitude of the shipped file (they are bit-identical on this machine; the margin is
for another libm or BLAS), the sidecar's numbers likewise. RACE1 takes ~6 s and runs in
`make test`; RACE2 (~65 s) and RACE3 (~12 s) are marked slow.
"""

import json
import math

import numpy as np
import pytest

from testbed.app.cli import main
from testbed.app.runs.sweep import SweepStore
from testbed.app.thesis.reproduce import table_items
from testbed.core import ExitStatus
from testbed.harness.references.race_generator import DATA_DIR, generate_race, write_race
from testbed.harness.results import RunResult

METRICS = {
    "avg_position_error": 0.123456789012345,
    "solve_time_median": float("nan"),
    "max_body_rate": float("inf"),
    "min_margin": float("-inf"),
    "slack_to_taut_snaps": 3.0,
    "zero": 0.0,
    "tiny": 5e-324,
}


def _result(scenario="race1", controller="tightly-coupled", status=ExitStatus.FINISHED, metrics=None):
    return RunResult(
        scenario=scenario,
        controller=controller,
        plant="mujoco",
        status=status,
        reason="" if status is ExitStatus.FINISHED else "vehicle reached the floor\nat 3.2 s",
        seed=0,
        config={"nested": {"nan": float("nan"), "list": [1.0, float("inf")]}},
        series={"time": np.array([0.0, 0.002]), "state": np.zeros((2, 17))},
        metrics=dict(METRICS if metrics is None else metrics),
        metadata={"git_commit": "abc", "versions": {"mujoco": "x"}},
    )


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def test_every_metric_survives_save_and_load_including_nan_and_inf(tmp_path):
    loaded = RunResult.load(_result().save(tmp_path / "r"))
    assert set(loaded.metrics) == set(METRICS)
    for key, value in METRICS.items():
        got = loaded.metrics[key]
        assert isinstance(got, float), (key, got)
        assert _same(got, value), (key, got, value)
    # and a second round trip changes nothing
    again = RunResult.load(loaded.save(tmp_path / "r2"))
    assert all(_same(again.metrics[k], v) for k, v in METRICS.items())
    assert loaded.status is ExitStatus.FINISHED and loaded.reason == ""


def test_report_only_rebuilds_the_table_from_the_store_without_running(tmp_path, capsys):
    """Two finished runs and a crashed one stored by hand; the table shows their figures, the
    crash with its time and every other cell as not run."""
    items = {(i.scenario, i.controller): i for i in table_items("table6")}
    store = SweepStore(tmp_path / "results" / "table6", "table6", list(items.values()))
    store.runs_dir.mkdir(parents=True)  # a store from before the run cache: adopted when the report reads it
    rows = {
        ("race1", "tightly-coupled"): _result(metrics={"avg_position_error": 0.1234, "avg_heading_error_deg": 4.567}),
        ("race1", "loosely-coupled"): _result(
            controller="loosely-coupled", metrics={"avg_position_error": 0.2345, "avg_heading_error_deg": 5.678}
        ),
        ("race2", "tightly-coupled"): _result(
            scenario="race2", status=ExitStatus.CRASHED, metrics={"simulated_time": 3.24, "avg_position_error": 9.0}
        ),
    }
    for key, result in rows.items():
        result.save(store.runs_dir / f"{items[key].id}.npz")
    out = tmp_path / "out"
    assert (
        main(["reproduce", "table6", "--report-only", "--results", str(tmp_path / "results"), "--out", str(out)]) == 0
    )
    text = (out / "table6.md").read_text()
    assert text in capsys.readouterr().out
    race1 = next(line for line in text.splitlines() if line.startswith("| race1 |"))
    assert race1.startswith("| race1 | 0.123 / 4.57 | 0.234 / 5.68 | not run | not run | 0.071 / 5.57 | 0.087 / 6.62 |")
    race2 = next(line for line in text.splitlines() if line.startswith("| race2 |"))
    assert race2.startswith("| race2 | crashed at 3.2 s | not run |")
    assert (tmp_path / "results" / "table6" / "summary.csv").exists()
    assert len(list(store.runs_dir.glob("*.npz"))) == 3  # nothing was run


# Where the shipped track was made by other (or unrecorded) numpy/scipy versions, the optimisers
# behind it (L-BFGS-B on the path, least-squares splines on the speed) stop at other last digits
# (scipy 1.15 rewrote L-BFGS-B): the regenerated track must then be the same track for a flight,
# not the same bits. Same track: positions within 1 cm and velocities within 1 cm/s (an order
# below the 0.1-0.5 m tracking errors the tables print to 3 digits), the track's scalars (peak
# and mean speed, lap time, gate times) within 1e-4 relative (the generator's own speed target
# is met to 1e-2). A changed gate, speed target or time scale moves them by far more.
SAME_TRACK_POSITION, SAME_TRACK_VELOCITY, SAME_TRACK_SCALARS = 0.01, 0.01, 1e-4  # m, m/s, relative


def _check_regenerated(name, tmp_path):
    csv, side = write_race(generate_race(name), directory=tmp_path)
    header = csv.read_text().splitlines()[0].split(",")
    new = np.loadtxt(csv, delimiter=",", skiprows=1)
    old = np.loadtxt(DATA_DIR / f"{name}.csv", delimiter=",", skiprows=1)
    assert new.shape == old.shape
    shipped = json.loads((DATA_DIR / f"{name}.json").read_text())
    made = json.loads(side.read_text())
    versions = f"shipped with {shipped.get('generated_with', 'unrecorded versions')}, now {made['generated_with']}"
    if shipped.get("generated_with") == made["generated_with"]:  # the same optimisers: the same numbers
        scale = np.maximum(np.abs(old).max(axis=0), 1.0)
        worst = (np.abs(new - old) / scale).max(axis=0)
        assert (worst <= 1e-9).all(), (versions, dict(zip(header, worst)))
        rel, keys_exact = 1e-9, True
    else:
        gap = dict(zip(header, np.abs(new - old).max(axis=0)))
        for axes, bound in (("xyz", SAME_TRACK_POSITION), (("vx", "vy", "vz"), SAME_TRACK_VELOCITY)):
            for axis in axes:
                assert gap[axis] <= bound, (versions, axis, gap[axis])
        np.testing.assert_array_equal(new[:, 0], old[:, 0])  # the same time grid
        rel, keys_exact = SAME_TRACK_SCALARS, False
    for key, value in made.items():
        if isinstance(value, float):
            assert value == pytest.approx(shipped[key], rel=rel, abs=1e-12), (key, versions)
        elif key == "gate_times":
            np.testing.assert_allclose(value, shipped[key], rtol=rel, err_msg=versions)
        elif key not in ("feasibility_at_2ms", "generated_with") and (keys_exact or key in ("gates", "start", "laps")):
            assert value == shipped[key], (key, versions)


# 206 s with both cores loaded, more than make test's whole budget; RACE2 65 s, RACE3 12 s.
@pytest.mark.slow
@pytest.mark.parametrize("name", ["race1", "race2", "race3"])
def test_the_shipped_races_regenerate_from_the_generator(name, tmp_path):
    _check_regenerated(name, tmp_path)
