"""The run cache (testbed/app/runs/cache.py): a run flies once whatever table, sample or study asks for
it; the key moves with the source and not with the docs; writers at once lose nothing; nothing
is unpickled; a store written before the cache is adopted; the summary reads the same as one
built from the runs themselves."""

import csv
import json
import multiprocessing
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import testbed.app.runs.cache as cache_mod
import testbed.app.runs.sweep as sweep_mod
from testbed.app.cli import main
from testbed.app.runs.cache import RunCache, hashed_files, key_inputs, run_key, source_hash
from testbed.app.runs.records import read_records
from testbed.app.runs.sweep import SweepStore, item, read_summary, run_sweep
from testbed.core import ExitStatus, TestbedError
from testbed.harness.results import RunResult

FAST = {"duration": 0.2, "plant": "analytic"}
A = [item("hover_offset", "pd", seed=s, **FAST) for s in range(3)]


def _sweep(items, folder):
    flown = []
    store = run_sweep(items, folder, workers=1, progress=False, on_result=lambda i, s, r: flown.append(i))
    assert store.flown == len(flown)
    return store, flown


def test_a_second_sweep_flies_only_the_items_the_first_did_not(tmp_path):
    _, flown_a = _sweep(A, tmp_path / "a")
    b = [*A[1:], item("hover_offset", "pd", seed=3, **FAST), item("hover_offset", "pd", seed=4, **FAST)]
    _, flown_b = _sweep(b, tmp_path / "b")
    assert len(flown_a) == 3
    assert sorted(flown_b) == sorted(i.id for i in b[2:])  # the two new seeds only
    rows_a = {r["id"]: r for r in read_summary(tmp_path / "a")}
    rows_b = {r["id"]: r for r in read_summary(tmp_path / "b")}
    assert [rows_b[i.id] for i in A[1:]] == [rows_a[i.id] for i in A[1:]]  # the same run, read twice


def test_a_sample_of_a_flown_grid_flies_nothing_and_reads_the_same_rows(tmp_path):
    _sweep(A, tmp_path / "full")
    _, flown = _sweep(A[::2], tmp_path / "every2")
    assert flown == []
    full = {r["id"]: r for r in read_summary(tmp_path / "full")}
    assert read_summary(tmp_path / "every2") == [full[i.id] for i in A[::2]]


def test_a_source_change_flies_again_and_the_old_entry_stays(tmp_path, monkeypatch):
    _sweep(A[:1], tmp_path / "v")
    with monkeypatch.context() as m:
        m.setattr(sweep_mod, "source_hash", lambda: "0" * 64)  # as if a flown file had changed
        _, flown = _sweep(A[:1], tmp_path / "v")
    assert flown == [A[0].id]
    _, flown = _sweep(A[:1], tmp_path / "v")  # back to the real source: its entry is still there
    assert flown == []


def test_after_a_source_change_the_report_still_shows_the_runs_the_folder_holds(tmp_path, monkeypatch):
    legacy = tmp_path / "legacy"  # a pre-cache store (its runs name no key), adopted by a first sweep
    (legacy / "runs").mkdir(parents=True)
    sweep_mod.run_item(A[0]).save(legacy / "runs" / f"{A[0].id}.npz")
    (legacy / "sweep.json").write_text(json.dumps({"name": "old", "items": []}))
    _sweep(A[:2], legacy)
    before = {r["id"]: r for r in read_summary(legacy)}
    with monkeypatch.context() as m:  # a flown file changed: no current key is in the cache
        m.setattr(sweep_mod, "source_hash", lambda: "0" * 64)
        store = SweepStore(legacy, "report-only", A[:2])
        assert store.done() == set()
        store.write_summary()  # what `--report-only` does
        assert {r["id"]: r for r in read_summary(legacy)} == before  # both runs, the adopted one too
        shown = store.load(A[1])
    np.testing.assert_array_equal(
        shown.series["state"], RunResult.load(legacy / "runs" / f"{A[1].id}.npz").series["state"]
    )


def _fake_packages(root: Path) -> None:
    files = {
        "testbed/harness/loop.py": "x = 1\n",
        "testbed/models/quadrotor/quadrotor.xml": "<mujoco/>\n",
        "testbed/harness/references/data/race1.csv": "t,x\n0,0\n",
        "testbed/models/quadrotor/README.md": "# docs\n",
        "testbed/app/runs/sweep.py": "y = 1\n",
        "testbed/app/thesis/reproduce.py": "z = 1\n",
        "controllers/pd_position.py": "k = 1\n",
    }
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)


@pytest.mark.parametrize(
    ("rel", "moves"),
    [
        ("testbed/harness/loop.py", True),
        ("testbed/models/quadrotor/quadrotor.xml", True),
        ("testbed/harness/references/data/race1.csv", True),
        ("controllers/pd_position.py", True),
        ("testbed/app/runs/sweep.py", True),
        ("testbed/models/quadrotor/README.md", False),  # documentation
        ("testbed/app/thesis/reproduce.py", False),  # a report: no flight imports it
    ],
)
def test_the_source_hash_moves_with_flown_files_only(tmp_path, monkeypatch, rel, moves):
    _fake_packages(tmp_path)
    monkeypatch.setattr(cache_mod, "_package_root", lambda package: tmp_path / package)
    before = source_hash()
    (tmp_path / rel).write_text((tmp_path / rel).read_text() + "# edited\n")
    assert (source_hash() != before) is moves


def test_the_keys_of_real_items_stay_through_a_docs_edit(tmp_path, monkeypatch):
    copy = tmp_path / "src"
    for rel, path in hashed_files().items():  # the packages as they are, and a docs file to edit
        (copy / rel).parent.mkdir(parents=True, exist_ok=True)
        (copy / rel).write_bytes(path.read_bytes())
    monkeypatch.setattr(cache_mod, "_package_root", lambda package: copy / package)
    keys = [run_key(key_inputs(i)) for i in A]
    (copy / "testbed" / "NOTES.md").write_text("a docs commit\n")
    assert [run_key(key_inputs(i)) for i in A] == keys
    (copy / "testbed" / "harness" / "loop.py").write_text("# a flown file edited\n")
    assert all(run_key(key_inputs(i)) != k for i, k in zip(A, keys, strict=True))


def test_every_flight_import_of_testbed_app_is_hashed():
    code = (
        "import sys; from testbed.app.runs.sweep import item, run_item; "
        "r = run_item(item('hover_offset', 'tightly-coupled', duration=0.02)); assert r.finished, r.reason; "
        "import json; app = [m.__file__ for n, m in sys.modules.items() if n.startswith('testbed.app')]; "
        "print(json.dumps(sorted(app)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    imported = json.loads(out.stdout.strip().splitlines()[-1])  # the files themselves: a package is its __init__.py
    root = Path(cache_mod.__file__).resolve().parents[3]
    files = {Path(f).resolve().relative_to(root).as_posix() for f in imported}
    hashed = set(hashed_files())
    assert {"testbed/app/runs/sweep.py", "testbed/app/runs/__init__.py"} <= files and files <= hashed
    assert "testbed/app/thesis/reproduce.py" not in hashed


def _writer(root: str, tag: str, n: int) -> None:
    cache = RunCache(Path(root))
    for i in range(n):
        for key in (f"{tag}{i:02d}".ljust(64, "0"), "f" * 64):  # its own keys, and one both write
            result = RunResult("s", "c", "analytic", ExitStatus.FINISHED, "", 0, {}, {"x": np.arange(500.0)}, {"m": i})
            cache.put(key, result, {"writer": tag})


def test_two_processes_writing_at_once_keep_every_entry(tmp_path):
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_writer, args=(str(tmp_path), tag, 15)) for tag in ("a", "b")]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=120)
        assert p.exitcode == 0
    cache = RunCache(tmp_path)
    keys = set(cache.keys())
    assert keys == {f"{t}{i:02d}".ljust(64, "0") for t in "ab" for i in range(15)} | {"f" * 64}
    for key in keys:
        assert cache.entry(key)["key"] == key
        np.testing.assert_array_equal(cache.load(key).series["x"], np.arange(500.0))
    assert not [p for p in tmp_path.rglob("*") if ".tmp" in p.name]


def test_nothing_in_the_cache_is_unpickled(tmp_path):
    cache = RunCache(tmp_path)
    key = "a" * 64
    result = RunResult("s", "c", "analytic", ExitStatus.FINISHED, "", 0, {}, {"x": np.zeros(3)})
    cache.put(key, result, {})
    meta = str(np.load(cache.npz(key))["__meta__"])
    np.savez(cache.npz(key), __meta__=np.array(meta), x=np.array([{"pickled": 1}], dtype=object))
    with pytest.raises(ValueError, match="allow_pickle"):
        cache.load(key).series["x"]
    with pytest.raises(TestbedError, match="sha256"):
        cache.put("../escape", result, {})


def test_a_store_written_before_the_cache_is_adopted_once_not_flown_again(tmp_path, monkeypatch):
    legacy = tmp_path / "legacy"
    (legacy / "runs").mkdir(parents=True)
    other = item("hover_offset", "pd", seed=7, **FAST)  # in the old store, not in the new list
    for it in [*A[:2], other]:  # as the pre-cache sweep wrote them: no key named in the run
        sweep_mod.run_item(it).save(legacy / "runs" / f"{it.id}.npz")
    (legacy / "sweep.json").write_text(json.dumps({"name": "old", "items": []}))
    store, flown = _sweep(A, legacy)
    assert flown == [A[2].id]
    adopted = [store.cache.entry(store.key(it))["adopted_from"] for it in A]
    assert adopted[:2] == [str(legacy / "runs" / f"{it.id}.npz") for it in A[:2]] and adopted[2] is None
    assert SweepStore(tmp_path / "elsewhere", "x", [other], store.cache).done() == {other.id}
    with monkeypatch.context() as m:  # the folder is a view now: a new source re-flies every item
        m.setattr(sweep_mod, "source_hash", lambda: "0" * 64)
        _, flown = _sweep(A, legacy)
    assert sorted(flown) == sorted(i.id for i in A)


def test_the_summary_reads_as_one_built_from_the_runs_and_the_records_are_typed(tmp_path):
    items = [
        *A[:2],
        item("hover_offset", "no-such-controller", **FAST),
        item("hover_offset", "pd", plant__mass=0.9, **FAST),
    ]
    store, _ = _sweep(items, tmp_path / "s")
    rows = read_summary(tmp_path / "s")
    with open(tmp_path / "s" / "summary.csv", newline="") as fh:
        assert rows == list(csv.DictReader(fh))  # the typed reader gives the file's rows back exactly
    for row, it in zip(rows, items, strict=True):  # the cache's JSON agrees with the run it describes
        run = store.load(it)
        assert row["status"] == run.status.value
        assert {k[7:]: v for k, v in row.items() if k.startswith("metric:") and v} == {
            k: str(v) for k, v in run.metrics.items()
        }
    records = read_records(tmp_path / "s")
    assert [r.seed for r in records] == [0, 1, 0, 0]
    assert records[3].params == {"duration": 0.2, "plant.mass": 0.9} and records[3].finished
    assert isinstance(records[0].metrics["avg_position_error"], float)
    assert records[2].status == "controller_error" and "unknown controller" in records[2].reason


def test_table_5_3_shares_its_tightly_coupled_runs_with_table_viii():
    from testbed.app.thesis.reproduce import OURS, table_items

    source = source_hash()

    def keys(table, every=19):
        return {run_key(key_inputs(i, source=source)): i for i in table_items(table, every=every)}

    t8, t53 = keys("table8"), keys("table5.3")
    shared = set(t8) & set(t53)
    assert len(t53) == 56 and len(shared) == 28  # 4 ellipses x 7 levels: only the terminal-cost column flies
    assert {t53[k].controller for k in shared} == {OURS}
    assert set(keys("table8", every=38)) < set(t8)  # a sample of the grid: nothing new


def test_cache_ls_and_prune_keep_current(tmp_path, capsys):
    store, _ = _sweep(A[:2], tmp_path / "s")
    stale = "e" * 64
    store.cache.put(stale, store.load(A[0]), {"source": "an older source"})
    assert main(["cache", "ls"]) == 0
    out = capsys.readouterr().out
    assert "3 runs" in out and "2 runs  (the current source)" in out and "1 runs" in out
    assert main(["cache", "prune"]) == 2
    assert main(["cache", "prune", "--keep-current"]) == 0
    assert set(store.cache.keys()) == {store.key(i) for i in A[:2]}
    assert SweepStore(tmp_path / "s", "s", A).done() == {i.id for i in A[:2]}
