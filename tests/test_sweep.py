"""Sweeps: resume without loss or duplication, failures recorded, the store readable without
simulating, clear errors, and the same results on every backend."""

import multiprocessing
import os
import signal
import time

import numpy as np
import pytest

from testbed.app.runs.sweep import item, read_summary, run_sweep
from testbed.core import TestbedError
from testbed.harness.scenarios import get_scenario
from testbed.harness.scenarios.overrides import apply_overrides

ITEMS = [item("hover_offset", "pd", seed=s, duration=0.5) for s in range(3)] + [
    item("hover_slung_load", "pd", duration=0.5, plant__slung_load__mass=m) for m in (0.1, 0.4)
]


def test_sweep_writes_each_result_and_a_summary(tmp_path):
    store = run_sweep(ITEMS, tmp_path / "s", workers=1, progress=False)
    rows = read_summary(tmp_path / "s")
    assert len(rows) == len(ITEMS)
    assert {r["status"] for r in rows} == {"finished"}
    assert all(r["git_commit"] for r in rows)
    masses = sorted(float(r["param:plant.slung_load.mass"]) for r in rows if r["scenario"] == "hover_slung_load")
    assert masses == [0.1, 0.4]
    # a heavier unknown payload sags the PD controller further: the override really reached the plant
    sag = {
        float(r["param:plant.slung_load.mass"]): float(r["metric:avg_position_error"])
        for r in rows
        if r["scenario"] == "hover_slung_load"
    }
    assert sag[0.4] > sag[0.1]
    assert len(store.done()) == len(ITEMS)


def _killed_sweep(folder, results_before_kill=2):
    """The sweep, held after its first results are stored so that the kill lands between items
    however slow the machine (a timed kill let a loaded machine finish them all first)."""
    stored = []

    def hold(*_):
        stored.append(1)
        if len(stored) == results_before_kill:
            time.sleep(600)  # the test kills the process here

    run_sweep(ITEMS, folder, workers=1, progress=False, on_result=hold)


def test_killed_sweep_resumes_with_every_item_done_once(tmp_path):
    folder = tmp_path / "k"
    proc = multiprocessing.get_context("spawn").Process(target=_killed_sweep, args=(folder,))
    proc.start()
    deadline = time.time() + 120

    def finished():
        runs = folder / "runs"
        return [p for p in runs.glob("*.npz") if not p.name.endswith(".partial.npz")] if runs.exists() else []

    while time.time() < deadline and len(finished()) < 2:
        time.sleep(0.05)
    time.sleep(0.2)  # a third result, if the hold failed, would land here and fail the count below
    os.kill(proc.pid, signal.SIGKILL)
    proc.join()
    before = {p.name: p.stat().st_mtime_ns for p in finished()}
    assert len(before) == 2
    ran = []
    run_sweep(ITEMS, folder, workers=1, progress=False, on_result=lambda i, s, r: ran.append(i))
    after = {p.name: p.stat().st_mtime_ns for p in (folder / "runs").glob("*.npz")}
    assert len(after) == len(ITEMS) and not list((folder / "runs").glob("*.partial.npz"))
    assert all(after[name] == mtime for name, mtime in before.items())  # nothing redone or lost
    assert len(ran) == len(ITEMS) - len(before)


def test_failing_items_are_recorded_and_the_rest_finish(tmp_path):
    items = [
        item("hover_offset", "pd", duration=0.5),
        item("hover_offset", "no-such-controller", duration=0.5),
        item("hover_offset", "pd", duration=3.0, plant__thrust_max=1.0),
    ]  # cannot lift: crashes
    run_sweep(items, tmp_path / "f", workers=1, progress=False)
    rows = {(r["controller"], r.get("param:plant.thrust_max", "")): r for r in read_summary(tmp_path / "f")}
    assert rows[("pd", "")]["status"] == "finished"
    assert rows[("no-such-controller", "")]["status"] == "controller_error"
    assert "unknown controller" in rows[("no-such-controller", "")]["reason"]
    assert rows[("pd", "1.0")]["status"] in ("crashed", "controller_error")


def test_bad_sweeps_are_clear_errors_and_never_overwrite(tmp_path):
    with pytest.raises(TestbedError, match="no items"):
        run_sweep([], tmp_path / "e", progress=False)
    with pytest.raises(TestbedError, match="unknown parameter 'plant.slung_load.colour'"):
        apply_overrides(get_scenario("hover_offset"), [("plant.slung_load.colour", 1)])
    run_sweep(ITEMS[:1], tmp_path / "d", workers=1, progress=False)
    with pytest.raises(TestbedError, match="already holds 1 results"):
        run_sweep(ITEMS[:2], tmp_path / "d", workers=1, progress=False, resume=False)
    # a folder is a view of the run cache: another item list rewrites it, and nothing is lost
    run_sweep(ITEMS[1:2], tmp_path / "d", workers=1, progress=False)
    assert [r["id"] for r in read_summary(tmp_path / "d")] == [ITEMS[1].id]
    assert len(list((tmp_path / "d" / "runs").glob("*.npz"))) == 2


def test_process_pool_matches_serial_results(tmp_path):
    a = run_sweep(ITEMS[:2], tmp_path / "serial", workers=1, progress=False)
    b = run_sweep(ITEMS[:2], tmp_path / "pool", workers=2, progress=False)
    for it in ITEMS[:2]:
        np.testing.assert_array_equal(a.load(it).series["state"], b.load(it).series["state"])


def test_ray_backend_matches_the_process_pool(tmp_path):
    pytest.importorskip("ray", reason="Ray is an optional extra: pip install '.[ray]'")
    a = run_sweep(ITEMS[:2], tmp_path / "p", workers=1, progress=False)
    b = run_sweep(ITEMS[:2], tmp_path / "r", backend="ray", progress=False)
    for it in ITEMS[:2]:
        np.testing.assert_array_equal(a.load(it).series["state"], b.load(it).series["state"])
