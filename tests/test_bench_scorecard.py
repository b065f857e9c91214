"""`testbed bench CONTROLLER` (testbed/app/bench.py) and the `--controllers` / `--with` plumbing.

The bench's items: the spec's and the built-ins' on the same fixed cases, each once, Table VIII's
shared with `reproduce table8`, the studies' subsets smaller than their `--sample`. With a tiny
plan (0.3 s runs): the markdown puts the spec's column beside the built-ins' with the numbers a
direct run gives, and a second bench of another spec flies that spec's runs and nothing else
(flights counted as tests/test_cache.py counts them). `--with` adds exactly the spec's items and
flights. A bad spec is a one-line error before any flight.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import pytest

import testbed.app.bench as bench_mod
import testbed.app.runs.sweep as sweep_mod
import testbed.app.thesis.reproduce as reproduce_mod
from testbed.app.bench import BUILTINS, QUICK_PLAN, BenchPlan, bench_items
from testbed.app.cli import main
from testbed.app.runs.spec_names import safe_name
from testbed.app.runs.sweep import item, read_summary, run_item
from testbed.app.studies import mismatch as mismatch_study
from testbed.app.studies import noise as noise_study
from testbed.app.studies.stress import StressGrid

EXAMPLE_SRC = Path(__file__).resolve().parents[1] / "examples" / "testbed-dfbc" / "src"
if str(EXAMPLE_SRC) not in sys.path:  # the example as a module:factory spec, installed or not
    sys.path.insert(0, str(EXAMPLE_SRC))

DFBC, DFBC_NODRAG = "testbed_dfbc:make", "testbed_dfbc:make_nodrag"
TINY = BenchPlan(
    "tiny",
    races=("race1",),
    table8_ellipses=("ellipse_h_n1_v15_a30",),
    table8_levels=("force10",),
    stress=dataclasses.replace(StressGrid.quick(), mass=(0.3,), cable_length=(1.0,)),
    mismatch={"mass": (1.3,)},
    noise=None,
    duration=0.3,
)
TINY_PER_CONTROLLER = 4  # race1, one ellipse at one level, one slung-load case, one mismatch level


def _case(it) -> tuple:
    return it.scenario, it.params, it.seed, it.plant


def test_the_quick_items_are_the_spec_and_the_builtins_on_the_same_fixed_cases_once():
    items = bench_items(DFBC)
    assert len({it.id for it in items}) == len(items)
    assert bench_items(DFBC) == items  # fixed: the same list every time
    by_ctrl = {c: sorted(_case(it) for it in items if it.controller == c) for c in (DFBC, *BUILTINS)}
    assert {it.controller for it in items} == {DFBC, *BUILTINS}
    assert all(cases == by_ctrl[DFBC] for cases in by_ctrl.values())
    plan = QUICK_PLAN
    n_mismatch = sum(map(len, plan.mismatch.values()))
    n_noise = sum(map(len, plan.noise.values()))  # the studies' nominal is the race1 run
    expected = 6 + len(plan.turbulence) + len(plan.table8_ellipses) * len(plan.table8_levels) + 4 + n_mismatch + n_noise
    assert len(by_ctrl[DFBC]) == expected == 30
    # smaller than the studies' --sample, per controller
    assert n_mismatch + 1 < len(mismatch_study.sample_study().points) * len(mismatch_study.sample_study().scenarios)
    assert n_noise + 1 < len(noise_study.sample_study().points) * len(noise_study.sample_study().scenarios)
    # Table VIII's cases are reproduce table8's own items (shared through the run cache)
    table8 = {it.id for it in reproduce_mod.table_items("table8")}
    ours = [it for it in items if it.controller == "tightly-coupled" and it.scenario.startswith("ellipse")]
    assert len(ours) == 6 and {it.id for it in ours} <= table8
    # the module docstring states the subsets it flies
    for name in (*plan.table8_ellipses, *plan.table8_levels, *plan.mismatch, *plan.noise):
        assert name in bench_mod.__doc__
    # a built-in benched is one column, not two
    assert {it.controller for it in bench_items("nmpc")} == set(BUILTINS)


def test_a_bench_writes_the_spec_beside_the_builtins_and_a_second_flies_only_its_spec(tmp_path, monkeypatch):
    flown: list[str] = []
    real = sweep_mod.run_sweep

    def counting(items, folder, **kw):
        return real(items, folder, on_result=lambda i, s, r: flown.append(i), **kw)

    monkeypatch.setattr(bench_mod, "run_sweep", counting)
    monkeypatch.setattr(bench_mod, "QUICK_PLAN", TINY)
    argv = [
        "bench",
        DFBC,
        "--quick",
        "--workers",
        "1",
        "--out",
        str(tmp_path / "a"),
        "--results",
        str(tmp_path / "ra"),
    ]
    assert main(argv) == 0
    assert len(flown) == 4 * TINY_PER_CONTROLLER
    text = (tmp_path / "a" / "bench.md").read_text()
    header = "| track | " + " | ".join(f"`{c}`" for c in (DFBC, *BUILTINS)) + " |"
    assert header in text
    for block in ("## RACE tracks", "## Table VIII sample", "## Slung-load envelope", "## Model mismatch"):
        assert block in text
    assert {p.name for p in (tmp_path / "a").glob("*.png")} == {"races.png", "slung_load.png", "mismatch.png"}
    # the spec's race1 cell, both readings, is what a direct run of the same item gives
    direct = run_item(item("race1", DFBC, duration=0.3)).metrics
    race_row = next(line for line in text.splitlines() if line.startswith("| race1 |"))
    cells = [c.strip() for c in race_row.strip("|").split("|")][1:]
    assert len(cells) == 4
    assert cells[0].startswith(f"{direct['avg_position_error']:.3f} / {direct['avg_position_error_axis']:.3f} m")
    assert "commit" in text and "mujoco" in text and "Configuration: spec `testbed_dfbc:make`" in text

    flown.clear()
    argv_b = [
        "bench",
        DFBC_NODRAG,
        "--quick",
        "--workers",
        "1",
        "--out",
        str(tmp_path / "b"),
        "--results",
        str(tmp_path / "rb"),
    ]
    assert main(argv_b) == 0
    spec_b = {it.id for it in bench_items(DFBC_NODRAG, TINY) if it.controller == DFBC_NODRAG}
    assert sorted(flown) == sorted(spec_b) and len(spec_b) == TINY_PER_CONTROLLER
    race_b = next(
        line for line in (tmp_path / "b" / "bench.md").read_text().splitlines() if line.startswith("| race1 |")
    )
    assert race_b.split("|")[3:] == race_row.split("|")[3:]  # the built-ins' cells, read from the cache
    assert len(read_summary(tmp_path / "rb")) == 4 * TINY_PER_CONTROLLER


@pytest.mark.parametrize("table, cases", [("table6", 3), ("table7", 3), ("table8", 76 * 7), ("table8-total", 76 * 7)])
def test_with_adds_exactly_the_specs_items(table, cases):
    plain = reproduce_mod.table_items(table)
    with_ = reproduce_mod.table_items(table, with_=DFBC)
    added = {it.id: it for it in with_}.keys() - {it.id for it in plain}
    assert {it.id for it in plain} <= {it.id for it in with_}
    mine = [it for it in with_ if it.controller == DFBC]
    assert added == {it.id for it in mine} and len(mine) == cases == len(with_) - len(plain)
    thesis_cases = {_case(it) for it in plain if it.controller == reproduce_mod.OURS}
    assert {_case(it) for it in mine} == thesis_cases


def test_reproduce_with_flies_the_specs_runs_only_and_adds_its_column(tmp_path, monkeypatch):
    flown: list[str] = []
    real = sweep_mod.run_sweep
    monkeypatch.setattr(reproduce_mod, "TABLE6", {"race1": reproduce_mod.TABLE6["race1"]})
    monkeypatch.setattr(reproduce_mod, "item", lambda s, c, **p: sweep_mod.item(s, c, duration=0.3, **p))
    monkeypatch.setattr(
        reproduce_mod,
        "run_sweep",
        lambda items, folder, **kw: real(items, folder, on_result=lambda *a: flown.append(a[0]), **kw),
    )
    common = dict(results_dir=tmp_path / "res", out_dir=tmp_path / "out", workers=1)
    plain = reproduce_mod.reproduce("table6", **common).read_text()
    assert len(flown) == 4 and DFBC not in plain
    flown.clear()
    path = reproduce_mod.reproduce("table6", with_=DFBC, **common)
    assert len(flown) == 1 and path.name == f"table6-with-{safe_name(DFBC)}.md"
    text = path.read_text()
    header = next(line for line in text.splitlines() if line.startswith("| track |"))
    assert header.endswith(f"| loosely-coupled-sf | {DFBC} | thesis ours | thesis SOTA |")
    row = next(line for line in text.splitlines() if line.startswith("| race1 |"))
    assert row.count("|") == header.count("|") and "not run" not in row
    assert (tmp_path / "out" / "table6.md").read_text() == plain  # the thesis' report is left as it was


@pytest.mark.parametrize(
    "argv, says",
    [
        (["bench", "no_such_module_h7:make", "--quick"], "no module named 'no_such_module_h7'"),
        (["bench", "wing-nmpc", "--quick"], "flies wing scenarios only"),
        (["stress", "slung-load", "--quick", "--controllers", "no_such_module_h7:make"], "no module named"),
        (["study", "mismatch", "--sample", "--controllers", "tightly-coupld"], "unknown controller 'tightly-coupld'"),
        (["study", "heading", "--controllers", "pd"], "--controllers is for the mismatch and noise studies"),
        (["reproduce", "table6", "--with", "no_such_module_h7:make"], "no module named"),
        (["reproduce", "table5.1", "--with", "pd"], "--with adds a column to table6"),
    ],
)
def test_a_bad_spec_is_a_one_line_error_before_any_flight(argv, says, capsys, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # nothing may be written into the repository
    monkeypatch.setattr(sweep_mod, "_fly", lambda *a: pytest.fail("flew despite the bad spec"))
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and says in err


def test_safe_name_is_a_plain_folder_name():
    assert safe_name("testbed_dfbc:make") == "testbed_dfbc-make"
    assert safe_name("tightly-coupled[nmpc_states='filtered']") == "tightly-coupled-nmpc_states-filtered"
    assert "/" not in safe_name("../a/b:c")


@pytest.mark.slow
def test_bench_of_the_example_quick_for_real(tmp_path):
    """The whole `--quick` scorecard of the DFBC example (minutes on 2 cores)."""
    argv = ["bench", DFBC, "--quick", "--out", str(tmp_path / "out"), "--results", str(tmp_path / "res")]
    assert main(argv) == 0
    text = (tmp_path / "out" / "bench.md").read_text()
    n = len(bench_items(DFBC))
    assert len(read_summary(tmp_path / "res")) == n
    for scen in QUICK_PLAN.races:
        row = next(line for line in text.splitlines() if line.startswith(f"| {scen} |"))
        assert "not run" not in row
    assert "| nominal |" in text and "(×" in text
    assert {p.name for p in (tmp_path / "out").glob("*.png")} == {
        "races.png",
        "slung_load.png",
        "mismatch.png",
        "noise.png",
    }
