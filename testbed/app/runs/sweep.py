"""Sweeps: lists of (scenario, controller, parameters, seed) items, each a pure function of its
configuration, run on a local process pool or a Ray cluster; every run is stored once in the run
cache (:mod:`testbed.app.runs.cache`, content-addressed) the moment it finishes, and a sweep's folder
is a view of it.

A sweep's folder (a view: any item list may be written over it, nothing is refused)::

    <folder>/sweep.json        the sweep's name, its items and their cache keys
    <folder>/runs/<id>.npz     links to the items' cache entries (id: a hash of the item)
    <folder>/summary.csv       one row per finished item: config, seed, status, metrics, commit

Only the items whose key the cache lacks fly: a run another table, sample or study flew is read
from the cache. ``resume=False`` refuses a folder that already holds results of these items (a
sweep meant to be fresh); a killed sweep resumes where it stopped. A store written before the
cache (``runs/<id>.npz`` not naming a key) is adopted into it under the current keys when opened,
as the store's own resume counted those runs done. A failing item records its exit status and
error (``ExitStatus.CONTROLLER_ERROR`` with the traceback for an exception in the harness) and the
sweep goes on.

An item names its scenario and controller by the strings the CLI takes (registered names,
``package.module:attr`` specs, entry-point names): only the strings travel to a worker, which
resolves them itself (:func:`run_item`), so a spec resolves the same in a spawn-started process
and in a Ray worker, provided the worker can import the module (a local pool and a local Ray
cluster inherit ``PYTHONPATH``; a remote cluster needs the module installed or shipped with
Ray's ``runtime_env``).
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import os
import sys
import traceback
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from testbed.app.runs.cache import (
    KEY_FORMAT,
    RunCache,
    default_root,
    key_inputs,
    link,
    run_key,
    selected_compiled_paths,
    source_hash,
)
from testbed.app.runs.records import RunRecord, read_records, read_summary
from testbed.core import ExitStatus, TestbedError
from testbed.core.progress import progress_bar
from testbed.harness.provenance import package_versions, provenance
from testbed.harness.results import RunResult, _metric_from_json
from testbed.harness.scenarios.overrides import apply_overrides

__all__ = ["RunRecord", "SweepItem", "SweepStore", "item", "read_records", "read_summary", "run_item", "run_sweep"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SweepItem:
    """One run. ``scenario``, ``controller``: names or ``module:attr`` specs, resolved where the item
    runs; ``params``: dotted overrides of the scenario
    (:func:`testbed.harness.scenarios.overrides.apply_overrides`: ``plant.mass``, ``controller.mass``, ...)."""

    scenario: str
    controller: str
    params: tuple[tuple[str, Any], ...] = ()
    seed: int = 0
    plant: str = "mujoco"

    @property
    def id(self) -> str:
        text = json.dumps(asdict(self), sort_keys=True, default=str)
        return hashlib.sha1(text.encode()).hexdigest()[:16]

    def label(self) -> str:
        extra = ",".join(f"{k}={v}" for k, v in self.params)
        return f"{self.scenario}/{self.controller}/{self.plant}/seed{self.seed}" + (f"[{extra}]" if extra else "")


def item(scenario: str, controller: str, *, seed: int = 0, plant: str = "mujoco", **params) -> SweepItem:
    """Convenience constructor: ``item("race1", "tightly-coupled", plant__slung_load__mass=0.5)``
    (``__`` stands for the dot of a nested parameter)."""
    return SweepItem(
        scenario, controller, tuple(sorted((k.replace("__", "."), v) for k, v in params.items())), seed, plant
    )


# --- running one item (a pure function of its configuration) --------------------------------------
def run_item(sweep_item: SweepItem) -> RunResult:
    """Run one item, resolving its scenario and controller from their strings here (in the worker).
    Never raises for a failure inside the run: it becomes the exit status."""
    from testbed.app.controller_registry import make_controller
    from testbed.harness.runner import run_scenario
    from testbed.harness.scenarios import get_scenario

    scenario = apply_overrides(get_scenario(sweep_item.scenario), sweep_item.params)
    controller = make_controller(sweep_item.controller, scenario)
    result = run_scenario(scenario, controller, plant=sweep_item.plant, seed=sweep_item.seed)
    result.config["sweep_item"] = asdict(sweep_item)
    return result


def _fly(sweep_item: SweepItem, key: str, inputs: dict, cache_root: str, runs_dir: str) -> tuple[str, str, str]:
    """Worker entry point: run, store in the cache (linked into ``runs_dir``), return (id, status,
    reason). Exceptions are recorded as the run's exit status."""
    try:
        result = run_item(sweep_item)
    except Exception as exc:  # a harness error must not stop the sweep
        result = RunResult(
            scenario=sweep_item.scenario,
            controller=sweep_item.controller,
            plant=sweep_item.plant,
            status=ExitStatus.CONTROLLER_ERROR,
            reason=f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}",
            seed=sweep_item.seed,
            config={"sweep_item": asdict(sweep_item)},
            series={},
            metadata=provenance(),
        )
    result.config["run_key"] = key
    RunCache(Path(cache_root)).put(key, result, inputs, sweep_item, mirror=Path(runs_dir) / f"{sweep_item.id}.npz")
    return sweep_item.id, result.status.value, result.reason.splitlines()[0] if result.reason else ""


# --- the view -----------------------------------------------------------------------------------
@dataclass
class SweepStore:
    """A sweep's folder: a view of ``items`` in ``cache`` (None: :func:`testbed.app.runs.cache.default_root`)."""

    folder: Path
    name: str
    items: list[SweepItem] = field(default_factory=list)
    cache: RunCache | None = None
    flown: int = field(default=0, init=False)  # items flown by the last run_sweep over this view

    def __post_init__(self) -> None:
        self.folder = Path(self.folder)
        if self.cache is None:
            self.cache = RunCache(default_root())
        self._keys: dict[str, tuple[str, dict]] | None = None

    @property
    def runs_dir(self) -> Path:
        return self.folder / "runs"

    def keys(self) -> dict[str, tuple[str, dict]]:
        """Item id -> (cache key, the key's inputs), computed once."""
        if self._keys is None:
            source, compiled = source_hash(), selected_compiled_paths()
            self._keys = {}
            for it in self.items:
                inputs = _inputs(it, source, compiled)
                self._keys[it.id] = (run_key(inputs), inputs)
        return self._keys

    def key(self, sweep_item: SweepItem) -> str:
        return self.keys()[sweep_item.id][0]

    def open(self) -> None:
        """Create the folder, adopt a pre-cache store's runs, and write the view over whatever was there."""
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        for stale in [*self.runs_dir.glob("*.partial.npz"), *self.runs_dir.glob(".*.tmp")]:  # killed mid-write
            stale.unlink(missing_ok=True)
        self.adopt()
        self._write_view()

    def _write_view(self) -> None:
        shown = self.shown_keys()  # read before the view is rewritten: it keeps the keys of older runs
        doc = {
            "name": self.name,
            "view": {"cache": str(self.cache.root), "keys": [self.key(it) for it in self.items], "shown": shown},
            "items": [asdict(i) for i in self.items],
        }
        tmp = self.folder / f".sweep.json.{os.getpid()}.tmp"
        tmp.write_text(json.dumps(doc, indent=1, default=str))
        os.replace(tmp, self.folder / "sweep.json")

    def shown_keys(self) -> dict[str, str]:
        """Item id -> the cache key of the run this folder shows for it: the current key where the
        cache holds it; else, for a run flown before a source change (``runs/<id>.npz`` an older
        entry), the key the folder's view recorded or the run names. Items with no run are left out."""
        recorded = self._recorded_keys()
        out = {}
        for it in self.items:
            key = self.key(it)
            if self.cache.has(key):
                out[it.id] = key
                continue
            path = self.runs_dir / f"{it.id}.npz"
            if not path.is_file():
                continue
            for older in (recorded.get(it.id), _run_meta(path)[0]):
                if older and self.cache.has(older):
                    out[it.id] = older
                    break
        return out

    def adopt(self) -> int:
        """Put into the cache the runs of ``runs/`` it lacks: in a store written before the cache
        (its ``sweep.json`` is not a view), each run under the current key of the item it records;
        in a view, a run that names its key (one killed before its entry was written). -> how many."""
        legacy = not self.is_view()
        by_id = {it.id: it for it in self.items}
        cached = {i for i, it in by_id.items() if self.cache.has(self.key(it))}
        adopted = 0
        for path in sorted(self.runs_dir.glob("*.npz")) if self.runs_dir.is_dir() else ():
            if path.name.endswith(".partial.npz") or path.stem in cached:
                continue
            named, recorded = _run_meta(path)
            it = by_id.get(path.stem) or _item_of(recorded)
            if it is None or (named is None and not legacy):
                continue
            key, inputs = self.keys()[it.id] if it.id in by_id else _keyed(it)
            if named in (None, key) and not self.cache.has(key):
                self.cache.adopt(key, path, inputs, it)
                adopted += 1
        if adopted:
            log.info("%s: %d runs adopted into the cache %s", self.folder, adopted, self.cache.root)
        return adopted

    def is_view(self) -> bool:
        """Whether ``sweep.json`` was written as a view of the cache (not by a sweep from before it)."""
        try:
            return "view" in json.loads((self.folder / "sweep.json").read_text())
        except (OSError, ValueError):
            return False

    def held(self) -> set[str]:
        """Ids of the items whose result this folder already shows (``runs/<id>.npz``)."""
        return {it.id for it in self.items if (self.runs_dir / f"{it.id}.npz").is_file()}

    def done(self) -> set[str]:
        """Ids of the items the cache holds."""
        return {it.id for it in self.items if self.cache.has(self.key(it))}

    def mirror(self) -> None:
        """Link each cached item's entry into ``runs/`` (nothing is done for one already linked)."""
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        for it in self.items:
            if self.cache.has(self.key(it)):
                link(self.cache.npz(self.key(it)), self.runs_dir / f"{it.id}.npz")

    def _recorded_keys(self) -> dict[str, str]:
        """Item id -> key, as the folder's ``sweep.json`` view last recorded them ({} for none)."""
        try:
            doc = json.loads((self.folder / "sweep.json").read_text())
            view = doc["view"]
        except (OSError, ValueError, KeyError, TypeError):
            return {}
        out = {}
        for recorded, key in zip(doc.get("items", ()), view.get("keys", ())):  # written by every view
            it = _item_of(recorded)
            if it is not None:
                out[it.id] = key
        out.update(view.get("shown", {}))
        return out

    def load(self, sweep_item: SweepItem) -> RunResult:
        """The run this folder shows for ``sweep_item`` (:meth:`shown_keys`)."""
        return self.cache.load(self.shown_keys().get(sweep_item.id, self.key(sweep_item)))

    def write_summary(self) -> Path:
        """``summary.csv`` from the cache entries' JSON (no run is loaded); a pre-cache store in
        the folder is adopted first."""
        if self.runs_dir.is_dir():
            self.adopt()
        shown = self.shown_keys()
        rows = []
        for it in self.items:
            key = shown.get(it.id)
            if key is None:
                continue
            entry = self.cache.entry(key)
            row = {
                "id": it.id,
                "scenario": it.scenario,
                "controller": it.controller,
                "plant": it.plant,
                "seed": it.seed,
                **{f"param:{k}": v for k, v in it.params},
                "status": entry["status"],
                "reason": entry["reason"],
                "git_commit": entry["git_commit"],
                "versions": json.dumps(entry["versions"]),
            }
            row.update({f"metric:{k}": _metric_from_json(v) for k, v in entry["metrics"].items()})
            rows.append(row)
        keys: list[str] = []
        for row in rows:
            keys += [k for k in row if k not in keys]
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / "summary.csv"
        tmp = self.folder / f".summary.csv.{os.getpid()}.tmp"
        with open(tmp, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=keys)
            writer.writeheader()
            writer.writerows(rows)
        os.replace(tmp, path)
        return path


def _inputs(sweep_item: SweepItem, source: str, compiled: dict) -> dict:
    """The item's key inputs; an item that does not resolve (unknown name, bad override) gets
    inputs naming it and why, so it still flies once and records its error."""
    try:
        return key_inputs(sweep_item, source=source, compiled=compiled)
    except Exception as exc:  # e.g. a user's factory that raises: the flight records it
        return {
            "format": KEY_FORMAT,
            "unresolved": f"{type(exc).__name__}: {exc}",
            "item": json.loads(json.dumps(asdict(sweep_item), default=str)),
            "source": source,
            "versions": package_versions(),
            "compiled": compiled,
        }


def _keyed(sweep_item: SweepItem) -> tuple[str, dict]:
    inputs = _inputs(sweep_item, source_hash(), selected_compiled_paths())
    return run_key(inputs), inputs


def _run_meta(path: Path) -> tuple[str | None, dict | None]:
    """(the cache key a stored run names, None for one from before the cache; the sweep item it records)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            config = json.loads(str(data["__meta__"]))["config"]
    except (OSError, ValueError, KeyError):
        return "unreadable", None
    return config.get("run_key"), config.get("sweep_item")


def _item_of(recorded: dict | None) -> SweepItem | None:
    try:
        return SweepItem(**{**recorded, "params": tuple(tuple(p) for p in recorded.get("params", ()))})
    except (TypeError, AttributeError):
        return None


# --- backends -----------------------------------------------------------------------------------
def run_sweep(
    items: list[SweepItem],
    folder: str | Path,
    *,
    name: str = "sweep",
    workers: int | None = None,
    backend: str = "process",
    address: str | None = None,
    resume: bool = True,
    progress: bool = True,
    on_result: Callable[[str, str, str], None] | None = None,
    cache: str | Path | RunCache | None = None,
) -> SweepStore:
    """Fly the items whose key ``cache`` (None: :func:`testbed.app.runs.cache.default_root`) lacks,
    each stored as it lands; write ``folder`` as the view of all ``items``. ``on_result(id,
    status, reason)`` is called for each item flown; the store's ``flown`` says how many."""
    if not items:
        raise TestbedError("the sweep has no items: check that no grid axis is empty")
    ids = [i.id for i in items]
    if len(set(ids)) != len(ids):
        raise TestbedError("the sweep lists the same item twice")
    cache = cache if isinstance(cache, RunCache) or cache is None else RunCache(Path(cache))
    store = SweepStore(Path(folder), name, list(items), cache)
    held = store.held()
    if held and not resume:
        raise TestbedError(
            f"{folder} already holds {len(held)} results of this sweep; pass resume=True "
            "(--resume) to continue it, or use another folder"
        )
    store.open()
    todo, seen = [], set()
    for it in items:  # one flight per key, none for a key the cache holds
        key = store.key(it)
        if key not in seen and not store.cache.has(key):
            todo.append(it)
        seen.add(key)
    store.mirror()
    store.flown = len(todo)
    cached = len(items) - len(todo)
    message = f"sweep {name}: {len(items)} runs, {cached} from the cache {store.cache.root}, {len(todo)} to fly"
    log.info(message)
    if progress:
        print(message, file=sys.stderr)
    bar = _bar(len(items), len(items) - len(todo), name, progress)
    callback = on_result or (lambda *a: None)
    try:
        if backend == "process":
            _run_process_pool(todo, store, workers or os.cpu_count() or 1, bar, callback)
        elif backend == "ray":
            _run_ray(todo, store, address, bar, callback)
        else:
            raise TestbedError(f"unknown backend '{backend}'; use 'process' or 'ray'")
    finally:
        if bar is not None:
            bar.close()
        store.mirror()  # items sharing a key with one flown
        store.write_summary()
    return store


def _job(store: SweepStore, it: SweepItem) -> tuple:
    key, inputs = store.keys()[it.id]
    return it, key, inputs, str(store.cache.root.resolve()), str(store.runs_dir.resolve())


def _run_process_pool(todo, store, workers, bar, callback) -> None:
    if workers == 1:
        for it in todo:
            callback(*_fly(*_job(store, it)))
            if bar is not None:
                bar.update(1)
        return
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")  # MuJoCo/OpenGL state never crosses a fork
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        pending = {pool.submit(_fly, *_job(store, it)) for it in todo}
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                callback(*fut.result())
                if bar is not None:
                    bar.update(1)


def _run_ray(todo, store, address, bar, callback) -> None:
    try:
        import ray
    except ImportError:
        raise TestbedError("the Ray backend needs Ray: pip install 'ray>=2.40' (or use --backend process)") from None
    started = not ray.is_initialized()
    if started:
        ray.init(
            address=address,
            include_dashboard=False,
            log_to_driver=False,
            ignore_reinit_error=True,
            **({} if address else {"num_cpus": os.cpu_count()}),
        )
    try:
        remote = ray.remote(_fly)
        refs = [remote.remote(*_job(store, it)) for it in todo]
        while refs:
            ready, refs = ray.wait(refs, num_returns=1)
            callback(*ray.get(ready[0]))
            if bar is not None:
                bar.update(1)
    finally:
        if started:
            ray.shutdown()


def _bar(total: int, initial: int, name: str, enabled: bool):
    return progress_bar(total, name, unit="run", enabled=enabled, initial=initial, leave=True)
