"""Issue 22 item 5, the loop: the tightly coupled RACE1 loop's real-time factor and its Python share,
this tree beside a baseline commit's git worktree (default afecd8d), in alternating fresh processes.

Python share = (loop wall time - time inside the compiled calls) / loop wall time, the loop wall
time being the loop's own clock (``RunResult.metrics["wall_time"]``). The compiled calls are timed
by ``time.perf_counter_ns`` accumulators wrapped around them in the child process only (the
project's code carries no timer): ``mujoco.mj_step`` / ``mj_forward`` / ``mj_rnePostConstraint``
(with whatever passive callback the plant installed: its kind is printed), every casadi
``Function`` call and ``FunctionBuffer`` evaluation (the NMPC's SQP steps, HPIPM inside), and every
ctypes function and numba-compiled function found on the controller and the sensor suite (the
INDI tick, the sensor filter, the warm start's shift) or named in :data:`MODULE_LAWS` (the
reference's interpolation). The real-time factor comes from unwrapped flights; the wrapped flight's wall time beside
it is the timers' own cost. Beside them the bench prints the CPU seconds each tree's ``simulate()``
took in the unwrapped flights (``time.process_time``) and their ratio: on a shared machine the wall
clock also holds the time others ran, the CPU time does not.

    .venv/bin/python bench/bench_loop.py [--baseline afecd8d] [--repeats 3] [--scenario race1] [--buckets]

``--buckets`` adds one flight of this tree with the main Python-level calls timed as well
(:data:`BUCKETS`: where the Python share sits, by file; its wrappers cost ~1 us a call).

The baseline runs on this tree's ``.venv`` with ``PYTHONPATH`` at ``/tmp/wt-<commit>`` (made with
``git worktree add`` if missing); the child checks that the worktree's ``testbed`` is imported.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------------- the child
# Python-level calls timed by --buckets (module, class or None, attribute, label): where the
# Python share sits, by file; nested calls are inside their parents' times.
BUCKETS = (
    ("controllers.quadrotor_cascade", "_IndiCascade", "compute", "controller.compute"),
    ("controllers.nmpc_stage", "NmpcStage", "solve", "  NmpcStage.solve"),
    ("testbed.harness.references.reference", "Reference", "horizon", "    Reference.horizon"),
    ("controllers.nmpc", "QuadrotorNMPC", "solve", "    QuadrotorNMPC.solve (nmpc/base.py)"),
    ("controllers.nmpc.rti", None, "run_sqp", "      rti.run_sqp (the casadi buffer inside)"),
    ("controllers.quadrotor_cascade", "_IndiCascade", "_indi_sample", "  _IndiCascade._indi_sample"),
    ("controllers.quadrotor_cascade", "_IndiCascade", "_indi_native", "  _IndiCascade._indi_native"),
    ("controllers.indi.native", "NativeTick", "sample", "    NativeTick.sample (the compiled sample inside)"),
    ("controllers.indi.native", "NativeTick", "step", "    NativeTick.step (the compiled tick inside)"),
    ("controllers.tightening", "ConstraintTightener", "update", "    ConstraintTightener.update"),
    ("controllers.tightening", "ConstraintTightener", "sets", "  ConstraintTightener.sets"),
    ("controllers.nmpc_stage", "NmpcStage", "setpoint", "  NmpcStage.setpoint"),
    ("testbed.harness.sensors", "SensorSuite", "_measure_now", "  SensorSuite._measure_now (the filter inside)"),
    ("testbed.harness.plants.quadrotor_mujoco", "MujocoQuadrotor", "step", "plant.step (mj_step inside)"),
    ("testbed.harness.sensors", "SensorSuite", "tick", "sensors.tick (read_sensors, filter inside)"),
    ("testbed.harness.plants.quadrotor_mujoco", "MujocoQuadrotor", "read_sensors", "  plant.read_sensors"),
)


# numba-compiled laws the loop calls as module functions (timed as compiled calls, like the tick)
MODULE_LAWS = (("testbed.harness.references.interpolation", "horizon"),)


def _wrap_buckets(wrap) -> None:
    """Wrap the :data:`BUCKETS` that exist in this tree (class attributes: every instance)."""
    import importlib

    for module, cls, attr, label in BUCKETS:
        try:
            owner = importlib.import_module(module)
            owner = owner if cls is None else getattr(owner, cls)
            setattr(owner, attr, wrap(getattr(owner, attr), f"py {label}"))
        except (ImportError, AttributeError):
            continue


def _child(scenario: str, controller: str, timed: bool, buckets: bool = False) -> dict:
    """Fly one run in this process (the tree on PYTHONPATH) -> its wall time, RTF, timed shares."""
    import ctypes

    acc: dict[str, list[int]] = {}  # what -> [ns, calls]
    pc = time.perf_counter_ns

    def wrap(fn, what: str):
        slot = acc.setdefault(what, [0, 0])

        def timed_call(*args, **kwargs):
            t0 = pc()
            try:
                return fn(*args, **kwargs)
            finally:
                slot[0] += pc() - t0
                slot[1] += 1

        return timed_call

    if buckets:
        _wrap_buckets(wrap)
    if timed:
        import casadi
        import mujoco

        for name in ("mj_step", "mj_forward", "mj_rnePostConstraint"):
            setattr(mujoco, name, wrap(getattr(mujoco, name), name))
        call, buffer = casadi.Function.__call__, casadi.Function.buffer
        casadi.Function.__call__ = lambda self, *a, _c=wrap(call, "casadi call"), **k: _c(self, *a, **k)

        def timed_buffer(self):  # every buffer's evaluate wrapped
            buf, evaluate = buffer(self)
            return buf, wrap(evaluate, "casadi buffer (NMPC SQP step)")

        casadi.Function.buffer = timed_buffer
        try:  # the compiled segment's steps (absent in older trees): one compiled call each
            from testbed.harness import segment as compiled_segment
        except ImportError:
            compiled_segment = None
        if compiled_segment is not None:
            built = compiled_segment.Segment.__init__

            def timed_init(self, *a, _built=built, **k):
                _built(self, *a, **k)
                self._run = wrap(self._run, "numba segment (run_steps: sensors, tick, mj_step)")

            compiled_segment.Segment.__init__ = timed_init

    def wrap_ctypes(root, label: str) -> None:
        """Wrap every ctypes function reachable through instance attributes of ``root``."""
        seen: set[int] = set()
        todo = [(root, label)]
        while todo:
            obj, path = todo.pop()
            if id(obj) in seen or not hasattr(obj, "__dict__"):
                continue
            seen.add(id(obj))
            for key, value in list(vars(obj).items()):
                if isinstance(value, ctypes._CFuncPtr):
                    setattr(obj, key, wrap(value, f"C {type(obj).__name__}.{key}"))
                elif hasattr(value, "py_func") and hasattr(value, "overloads"):  # a numba-compiled law
                    setattr(obj, key, wrap(value, f"numba {type(obj).__name__}.{key}"))
                elif (
                    hasattr(value, "__dict__")
                    and not isinstance(value, (type, types.ModuleType))  # a module's laws may call one another
                    and type(value).__module__ != "mujoco"
                ):
                    todo.append((value, f"{path}.{key}"))
                elif isinstance(value, (list, tuple, dict)):
                    for item in value.values() if isinstance(value, dict) else value:
                        if hasattr(item, "__dict__") and not isinstance(item, type):
                            todo.append((item, path))

    import testbed
    import testbed.harness.loop as loop

    simulate = loop.simulate
    seen_callback = {}

    def wrap_module_laws() -> None:
        """Compiled laws the loop calls as module functions rather than through an object: each
        (module, name) below is a numba dispatcher that no other compiled function calls (so the
        Python wrapper never reaches numba's typing); absent in older trees."""
        import importlib

        for module, name in MODULE_LAWS:
            try:
                mod = importlib.import_module(module)
            except ImportError:
                continue
            law = getattr(mod, name, None)
            if hasattr(law, "py_func") and hasattr(law, "overloads"):
                setattr(mod, name, wrap(law, f"numba {module.rsplit('.', 1)[-1]}.{name}"))
        # laws read through a testbed.core.lazy.LazyModule (absent in older trees): it keeps each
        # attribute it has read on itself, so its kept dispatchers are wrapped there
        for mod in list(sys.modules.values()):
            if not getattr(mod, "__name__", "").startswith(("testbed", "controllers")):
                continue
            for lazy in list(vars(mod).values()):
                if type(lazy).__name__ != "LazyModule":
                    continue
                for name, law in list(vars(lazy).items()):
                    if hasattr(law, "py_func") and hasattr(law, "overloads"):
                        setattr(lazy, name, wrap(law, f"numba {lazy._name.rsplit('.', 1)[-1]}.{name}"))

    def simulate_timed(plant, sensors, ctrl, *args, **kwargs):
        if timed:
            wrap_ctypes(ctrl, "controller")
            wrap_ctypes(sensors, "sensors")
            wrap_module_laws()
            import mujoco

            cb = mujoco.get_mjcb_passive() if hasattr(mujoco, "get_mjcb_passive") else None
            seen_callback["passive"] = "none" if cb is None else type(cb).__name__
        for slot in acc.values():
            slot[:] = [0, 0]  # set-up calls do not count: only the loop's
        c0 = time.process_time()
        try:
            return simulate(plant, sensors, ctrl, *args, **kwargs)
        finally:
            seen_callback["cpu"] = time.process_time() - c0

    loop.simulate = simulate_timed
    from testbed.app.controller_registry import make_controller
    from testbed.harness import runner
    from testbed.harness.scenarios import get_scenario

    runner.simulate = simulate_timed  # runner imported simulate by name
    sc = get_scenario(scenario)
    result = runner.run_scenario(sc, make_controller(controller, sc), plant="mujoco", seed=0)
    m = result.metrics
    return {
        "testbed": testbed.__file__,
        "status": result.status.name,
        "wall": m["wall_time"],
        "rtf": m["real_time_factor"],
        "avg_position_error": m.get("avg_position_error"),
        "compiled": {k: v for k, v in acc.items() if v[1]},
        "passive_callback": seen_callback.get("passive", "not checked"),
        "cpu": seen_callback.get("cpu", float("nan")),  # s of CPU in simulate(): what preemption leaves out
    }


# --------------------------------------------------------------------------------- the parent
def worktree(commit: str) -> Path:
    path = Path(f"/tmp/wt-{commit}")
    if not (path / "testbed").is_dir():
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(path), commit], check=True)
    return path


def fly(tree: Path, args, timed: bool, buckets: bool = False) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa")}
    cmd = [sys.executable, __file__, "--child", "--scenario", args.scenario, "--controller", args.controller]
    cmd += ["--timed"] if timed else []
    cmd += ["--buckets"] if buckets else []
    with tempfile.TemporaryDirectory() as cwd:
        out = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    if out.returncode:
        raise RuntimeError(f"{tree}: child failed (rc {out.returncode}): {out.stderr.strip()[-3000:]}")
    res = json.loads(out.stdout.strip().splitlines()[-1])
    if not Path(res["testbed"]).resolve().is_relative_to(tree.resolve()):
        raise RuntimeError(f"{tree}: imported testbed from {res['testbed']}, not the tree; check PYTHONPATH")
    return res


def main() -> None:
    from bench._machine import load

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="afecd8d")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenario", default="race1")
    ap.add_argument("--controller", default="tightly-coupled")
    ap.add_argument("--buckets", action="store_true", help="then one flight of this tree with Python calls timed")
    args = ap.parse_args()
    trees = {args.baseline: worktree(args.baseline), "this tree": ROOT}
    for tree in trees.values():
        fly(tree, args, timed=False)  # warm-up: compiled pieces and caches of that tree
    runs: dict[str, dict[str, list]] = {name: {"plain": [], "timed": []} for name in trees}
    loads = []
    for _ in range(args.repeats):
        for name, tree in trees.items():  # alternating: both trees see the same load
            runs[name]["plain"].append(fly(tree, args, timed=False))
            runs[name]["timed"].append(fly(tree, args, timed=True))
        loads.append(load())
    print(f"{args.scenario} {args.controller}: loop real-time factor (unwrapped flights) and Python share (wrapped)")
    summary = {}
    for name, r in runs.items():
        rtf = [x["rtf"] for x in r["plain"]]
        timed = min(r["timed"], key=lambda x: x["wall"])  # the least disturbed wrapped flight
        compiled = sum(ns for ns, _ in timed["compiled"].values()) * 1e-9
        share = 1.0 - compiled / timed["wall"]
        cpu = [x["cpu"] for x in r["plain"]]
        summary[name] = {
            "rtf": statistics.median(rtf),
            "rtf_best": max(rtf),
            "share": share,
            "cpu": statistics.median(cpu),
        }
        print(
            f"\n{name}: RTF median {statistics.median(rtf):.2f}x (spread {min(rtf):.2f}-{max(rtf):.2f}), "
            f"loop {statistics.median(x['wall'] for x in r['plain']):.3f} s; wrapped loop {timed['wall']:.3f} s; "
            f"avg_position_error {r['plain'][0]['avg_position_error']!r}; passive callback {timed['passive_callback']}"
        )
        print(f"  CPU time in simulate(): median {statistics.median(cpu):.3f} s (spread {min(cpu):.3f}-{max(cpu):.3f})")
        for what, (ns, calls) in sorted(timed["compiled"].items(), key=lambda kv: -kv[1][0]):
            print(f"  {what:<42} {ns * 1e-9:7.3f} s {100 * ns * 1e-9 / timed['wall']:5.1f} %  {calls:7d} calls")
        python = timed["wall"] - compiled
        print(f"  {'Python share (outside the compiled calls)':<42} {python:7.3f} s {100 * share:5.1f} %")
    base, this = summary[args.baseline], summary["this tree"]
    print(
        f"\nthis tree / {args.baseline}: RTF {this['rtf'] / base['rtf']:.2f}x median, "
        f"{this['rtf_best'] / base['rtf_best']:.2f}x best of {args.repeats} (target >= 2); Python share "
        f"{100 * this['share']:.1f} % vs {100 * base['share']:.1f} % (target <= 25 %)"
    )
    print(
        f"CPU time in simulate(), {args.baseline} / this tree: {base['cpu'] / this['cpu']:.2f}x median "
        "(the process's own CPU seconds: time the machine gave to others is not in it)"
    )
    print("loads during the samples: " + "; ".join(loads))
    if args.buckets:
        res = fly(ROOT, args, timed=True, buckets=True)
        print(f"\nthis tree, one flight with the Python buckets wrapped too (loop {res['wall']:.3f} s; {load()}):")
        for what, (ns, calls) in res["compiled"].items():
            per = ns / calls / 1e3
            print(f"  {what:<56} {ns * 1e-9:7.3f} s {100 * ns * 1e-9 / res['wall']:5.1f} %  {calls:6d} x {per:7.1f} us")
    print(json.dumps(summary))


if __name__ == "__main__":
    if "--child" in sys.argv:
        ap = argparse.ArgumentParser()
        ap.add_argument("--child", action="store_true")
        ap.add_argument("--timed", action="store_true")
        ap.add_argument("--buckets", action="store_true")
        ap.add_argument("--scenario", default="race1")
        ap.add_argument("--controller", default="tightly-coupled")
        a = ap.parse_args()
        sys.path.remove(str(Path(__file__).resolve().parent))  # bench/ itself: not a package path
        print(json.dumps(_child(a.scenario, a.controller, a.timed or a.buckets, a.buckets)))
    else:
        sys.path.insert(0, str(ROOT))
        os.environ.setdefault("MUJOCO_GL", "osmesa")
        from bench._machine import run_bench

        run_bench(main)
