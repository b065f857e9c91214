"""Mutation scores per module from a `mutmut run` (the `mutants/*.meta` files), for `make mutate`.

Score = killed / (killed + survived + timeout + suspicious); mutants no test reaches ("no
tests") are counted apart: they are code the targeted fast tests do not run at all. For the wing
scenario module only ``wing_metrics`` (the metrics) is scored. Survivors are listed by name so
`mutmut show NAME` gives the diff; they are counted by function at the end.
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path

STATUS = {1: "killed", 3: "killed", 0: "survived", 5: "no tests", 33: "no tests", None: "not checked", 34: "skipped"}
STATUS.update({36: "timeout", -24: "timeout", 24: "timeout", 152: "timeout", 255: "timeout", 37: "type check"})
ONLY = {"testbed/harness/scenarios/wing.py": ("x_wing_metrics", "x__rms")}  # scored functions of a module


def main(root: Path = Path("mutants")) -> int:
    metas = sorted(root.rglob("*.py.meta"))
    if not metas:
        print("no mutants/ results: run `mutmut run` first", file=sys.stderr)
        return 1
    rows, survivors = [], []
    for meta in metas:
        module = str(meta.relative_to(root))[: -len(".meta")]
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        keep = ONLY.get(module)
        if keep:
            codes = {k: v for k, v in codes.items() if any(f".{f}__mutmut_" in k for f in keep)}
        count = Counter(STATUS.get(v, "suspicious") for v in codes.values())
        tried = count["killed"] + count["survived"] + count["timeout"] + count["suspicious"]
        score = count["killed"] / tried if tried else float("nan")
        rows.append((module, len(codes), count, score))
        survivors += [k for k, v in codes.items() if STATUS.get(v) == "survived"]
    print(
        f"{'module':42s} {'mutants':>7s} {'killed':>6s} {'survived':>8s} {'no tests':>8s} {'other':>5s} {'score':>6s}"
    )
    for module, n, c, score in rows:
        other = n - c["killed"] - c["survived"] - c["no tests"]
        print(f"{module:42s} {n:7d} {c['killed']:6d} {c['survived']:8d} {c['no tests']:8d} {other:5d} {score:6.1%}")
    print(f"\n{len(survivors)} survivors (`mutmut show NAME`):")
    for name in survivors:
        print("  " + name)
    by_function = Counter(name.rpartition("__mutmut_")[0] for name in survivors)
    print("\nsurvivors by function:")
    for function, n in by_function.most_common():
        print(f"  {n:4d}  {function}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
