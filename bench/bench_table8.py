"""Issue 22 item 5, the sweep: Table VIII throughput on 2 workers, this tree beside a baseline
commit's git worktree (default afecd8d), in alternating fresh processes, the same fixed sample.

The sample is Table VIII's grid on every ``--every``-th of its 76 ellipses (every level, both
controllers), as ``testbed reproduce table8 --every`` draws it. Items whose start differs between
the two trees (the science issue's physical-start rule moved the vertical ellipses' initial
states) are left out on both sides: each tree prints the initial state of every sampled
ellipse, and only those equal to 1e-12 in both are flown. Each repetition flies the kept items
with ``run_sweep(..., workers=2)`` into a fresh store and a fresh run cache (nothing comes from
an earlier run) and times it; the ratio is of the median wall times.

    .venv/bin/python bench/bench_table8.py [--baseline afecd8d] [--every 19] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from bench._machine import load, machine, run_bench  # noqa: E402
from bench.bench_startup import worktree  # noqa: E402

CHILD = r"""
import json, sys, time
import numpy as np
try:  # this tree
    from testbed.app.runs.sweep import run_sweep
    from testbed.app.thesis.reproduce import table_items
except ImportError:  # the baseline's layout (before the app/ packages moved)
    from testbed.app.reproduce import table_items
    from testbed.app.sweep import run_sweep
from testbed.harness.scenarios import get_scenario
import testbed

mode, every, store = sys.argv[1], int(sys.argv[2]), sys.argv[3]
items = table_items("table8", every=every)
print("TESTBED", testbed.__file__, flush=True)
if mode == "starts":
    starts = {}
    for it in items:
        if it.scenario not in starts:
            *_, x0 = get_scenario(it.scenario).build("mujoco", seed=it.seed)
            starts[it.scenario] = np.asarray(x0, float).tolist()
    print("RESULT " + json.dumps(starts))
else:
    keep = set(json.loads(sys.argv[4]))
    sample = [it for it in items if it.scenario in keep]
    t0 = time.perf_counter()
    run_sweep(sample, store, workers=2, progress=False)
    print("RESULT " + json.dumps({"wall": time.perf_counter() - t0, "runs": len(sample)}))
"""


def child(tree: Path, *args: str) -> object:
    """The CHILD on ``tree`` in a fresh process, a fresh run cache -> its RESULT."""
    with tempfile.TemporaryDirectory() as cwd:
        env = {
            **os.environ,
            "PYTHONPATH": str(tree),
            "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa"),
            "TESTBED_CACHE": str(Path(cwd) / "cache"),
        }
        out = subprocess.run(
            [sys.executable, "-c", CHILD, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=3600
        )
    lines = {line.split(" ", 1)[0]: line.split(" ", 1)[1] for line in out.stdout.splitlines() if " " in line}
    if "RESULT" not in lines:
        raise RuntimeError(f"{tree}: rc {out.returncode}: {out.stderr.strip()[-2000:]}")
    imported = Path(lines["TESTBED"]).resolve()
    if not imported.is_relative_to(tree.resolve()):
        raise RuntimeError(f"{tree}: imported testbed from {imported}, not the tree; check PYTHONPATH")
    return json.loads(lines["RESULT"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="afecd8d", help="commit to compare with (a worktree in /tmp)")
    ap.add_argument("--every", type=int, default=19, help="every n-th of the 76 ellipses")
    ap.add_argument("--repeats", type=int, default=3, help="timed sweeps per tree (median)")
    args = ap.parse_args()
    trees = {args.baseline: worktree(args.baseline), "this tree": ROOT}
    starts = {name: child(tree, "starts", str(args.every), "-") for name, tree in trees.items()}
    base, mine = starts[args.baseline], starts["this tree"]
    keep = sorted(
        s for s in base if s in mine and max(abs(a - b) for a, b in zip(base[s], mine[s], strict=True)) < 1e-12
    )
    left_out = sorted((set(base) | set(mine)) - set(keep))
    print(f"Table VIII sample: every {args.every}th ellipse, kept {keep}; left out (start moved): {left_out}")
    for tree in trees.values():  # untimed: numba compiles (or loads) each tree's laws in its workers
        with tempfile.TemporaryDirectory() as store:
            child(tree, "sweep", str(args.every), store, json.dumps(keep[:1]))
    walls: dict[str, list[float]] = {name: [] for name in trees}
    runs, loads = 0, []
    for _ in range(args.repeats):
        for name, tree in trees.items():  # alternating: both see the same load
            with tempfile.TemporaryDirectory() as store:
                r = child(tree, "sweep", str(args.every), store, json.dumps(keep))
            walls[name].append(r["wall"])
            runs = r["runs"]
        loads.append(load())
    print(f"{runs} runs on 2 workers, wall [s] per repetition ({machine()})")
    med = {name: statistics.median(w) for name, w in walls.items()}
    for name, w in walls.items():
        print(
            f"  {name:>12}: median {med[name]:6.1f} s ({' '.join(f'{v:.1f}' for v in w)}), "
            f"{runs / med[name] * 60:.1f} runs/min"
        )
    print(f"throughput this tree / {args.baseline}: {med[args.baseline] / med['this tree']:.2f}x (target >= 2)")
    print("loads during the samples: " + "; ".join(loads))
    print(json.dumps({"wall_s": med, "runs": runs}))


if __name__ == "__main__":
    run_bench(main)
