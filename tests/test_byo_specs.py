"""Bring your own controller (issue 20, item 1): controllers and scenarios named as
``module:attr`` specs or offered by an installed package's entry points, resolved the same in
the CLI, in spawn-started pool workers and in Ray workers; built-ins registered explicitly on
first lookup; bad specs end in one-line errors."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from testbed.app import controller_registry as registry
from testbed.app.cli import main
from testbed.app.controller_registry import controller_names, make_controller, register_controller
from testbed.app.runs.sweep import SweepItem, run_sweep
from testbed.core import ExitStatus, TestbedError, VehicleKind
from testbed.harness.results import RunResult
from testbed.harness.runner import run_scenario
from testbed.harness.scenarios import get_scenario

# A user's module: only testbed.core and numpy, nothing registered anywhere.
MYMOD = '''
"""A controller that lives outside the repository."""
import numpy as np

from testbed.core import Command


class FeedForward:
    """Rotor speeds from the reference's rotor thrusts, no feedback."""

    def __init__(self, params):
        self.name = "mymod-feedforward"
        self.period = 0.004
        self._p = params

    def reset(self, *, t0, measurement, reference):
        pass

    def compute(self, t, measurement, reference):
        p = self._p
        thrust = np.clip(reference.sample(t).thrust, p.thrust_min, p.thrust_max)
        return Command(np.sqrt(thrust / p.thrust_coeff))


def make(scenario):
    """feed-forward rotor speeds from the reference thrusts (a test controller)"""
    return FeedForward(scenario.controller_params)


def broken(scenario):
    raise ValueError("no gains for this vehicle")


def not_a_controller(scenario):
    return 42


NOT_CALLABLE = 3


def for_wing(scenario):
    return FeedForward(scenario.controller_params)


for_wing.vehicle = "wing"
'''

MYSCEN = '''
"""A scenario that lives outside the repository: a short hover, as an object and as a factory."""
from testbed.harness.scenarios import get_scenario

short_hover = get_scenario("hover_offset").with_(name="my_short_hover", duration=0.2)


def make_scenario():
    return short_hover.with_(name="my_factory_hover")


NUMBER = 7
'''

NO_WALL_TIME = ("wall_time", "controller_wall_time", "real_time_factor")


def _write_modules(folder: Path) -> Path:
    folder.mkdir()
    (folder / "mymod.py").write_text(textwrap.dedent(MYMOD))
    (folder / "myscen.py").write_text(textwrap.dedent(MYSCEN))
    return folder


@pytest.fixture
def user_modules(tmp_path, monkeypatch):
    """mymod and myscen importable from a folder on sys.path and PYTHONPATH (for subprocesses)."""
    folder = _write_modules(tmp_path / "user")
    monkeypatch.syspath_prepend(str(folder))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(folder), os.environ.get("PYTHONPATH", "")]))
    for name in ("mymod", "myscen"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    return folder


def _steady(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in NO_WALL_TIME}


def test_a_module_on_pythonpath_flies_the_same_in_run_and_in_a_two_worker_sweep(tmp_path):
    """The issue's done-when: `testbed run race1 --controller mymod:make` and
    `testbed sweep race1 race2 --controllers mymod:make --workers 2`, the same metrics."""
    user = _write_modules(tmp_path / "user")
    env = {**os.environ, "PYTHONPATH": str(user), "MUJOCO_GL": "osmesa"}
    short = ["--set", "duration=0.3"]
    cli = [sys.executable, "-m", "testbed"]
    run = subprocess.run(
        [*cli, "run", "race1", "--controller", "mymod:make", *short, "--quiet", "--out", str(tmp_path / "run")],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    assert "status: finished" in run.stdout
    sweep = subprocess.run(
        [*cli, "sweep", "race1", "race2", "--controllers", "mymod:make", "--workers", "2", *short]
        + ["--out", str(tmp_path / "sweep")],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=120,
    )
    assert sweep.returncode == 0, sweep.stderr
    assert "2 of 2 runs" in sweep.stdout
    alone = RunResult.load(next((tmp_path / "run").glob("race1__mymod-make__mujoco__seed0.npz")))
    swept = {r.scenario: r for r in map(RunResult.load, (tmp_path / "sweep" / "runs").glob("*.npz"))}
    assert set(swept) == {"race1", "race2"}
    assert {r.status for r in swept.values()} == {ExitStatus.FINISHED}
    assert alone.controller == swept["race1"].controller == "mymod-feedforward"
    assert alone.metrics["simulated_time"] == pytest.approx(0.3)
    assert _steady(alone.metrics) == _steady(swept["race1"].metrics)
    np.testing.assert_array_equal(alone.series["state"], swept["race1"].series["state"])
    # race2 really is another track: the same controller gives other states
    assert not np.array_equal(swept["race2"].series["state"][-1], alone.series["state"][-1])


def test_a_spec_resolves_in_spawn_started_workers_from_sys_path_alone(user_modules, tmp_path, monkeypatch):
    monkeypatch.delenv("PYTHONPATH")  # spawn hands the parent's sys.path to its children
    items = [SweepItem("myscen:short_hover", "mymod:make", seed=s) for s in (0, 1)]
    serial = run_sweep(items, tmp_path / "serial", workers=1, progress=False)
    pool = run_sweep(items, tmp_path / "pool", workers=2, progress=False)
    for it in items:
        a, b = serial.load(it), pool.load(it)
        assert a.status is b.status is ExitStatus.FINISHED
        assert a.scenario == "my_short_hover" and a.controller == "mymod-feedforward"
        np.testing.assert_array_equal(a.series["state"], b.series["state"])


@pytest.mark.slow  # a Ray cluster's start (5 s); the Ray backend itself stays in the fast suite (test_sweep.py)
def test_a_spec_resolves_in_ray_workers(user_modules, tmp_path):
    pytest.importorskip("ray", reason="Ray is an optional extra (in the test extra): pip install '.[ray]'")
    items = [SweepItem("myscen:short_hover", "mymod:make")]
    serial = run_sweep(items, tmp_path / "serial", workers=1, progress=False)
    ray = run_sweep(items, tmp_path / "ray", backend="ray", progress=False)
    a, b = serial.load(items[0]), ray.load(items[0])
    assert b.status is ExitStatus.FINISHED, b.reason
    assert b.controller == "mymod-feedforward"
    np.testing.assert_array_equal(a.series["state"], b.series["state"])


@pytest.mark.parametrize(
    "spec, message",
    [
        ("nomodule:make", "no module named 'nomodule'; put its folder on PYTHONPATH"),
        ("mymod:missing", "module 'mymod' has no attribute 'missing'"),
        ("mymod:broken", "its factory raised ValueError: no gains for this vehicle; fix the factory"),
        ("mymod:not_a_controller", "its factory returned a int, not a controller"),
        ("mymod:NOT_CALLABLE", "names a int, not a factory"),
        ("my mod:make", "is not of the form package.module:attr"),
    ],
)
def test_bad_controller_specs_are_one_line_errors(user_modules, spec, message, capsys):
    scenario = get_scenario("hover_offset")
    with pytest.raises(TestbedError) as err:
        make_controller(spec, scenario)
    assert message in str(err.value) and "\n" not in str(err.value)
    assert main(["run", "hover_offset", "--controller", spec, "--out", str(user_modules / "out")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]


def test_a_factory_states_its_vehicle_and_is_refused_on_the_other(user_modules):
    with pytest.raises(TestbedError, match="flies wing scenarios only; 'race1' is a quadrotor scenario: use one of pd"):
        make_controller("mymod:for_wing", get_scenario("race1"))
    with pytest.raises(TestbedError, match="options in \\[...\\] are for the quadrotor cascades \\(loosely-coupled"):
        make_controller("mymod:make[gain=2]", get_scenario("race1"))


def test_a_module_that_fails_to_import_names_the_failing_import(tmp_path, monkeypatch):
    (tmp_path / "needsdep.py").write_text("import no_such_dependency_xyz\n\ndef make(s):\n    return None\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(TestbedError, match="importing 'needsdep' failed: No module named 'no_such_dependency_xyz'"):
        make_controller("needsdep:make", get_scenario("hover_offset"))


def test_scenario_specs_give_an_object_or_call_a_factory(user_modules):
    assert get_scenario("myscen:short_hover").name == "my_short_hover"
    assert get_scenario("myscen:make_scenario").name == "my_factory_hover"
    result = run_scenario(get_scenario("myscen:short_hover"), make_controller("pd", get_scenario("hover_offset")))
    assert result.finished and result.metrics["simulated_time"] == pytest.approx(0.2)
    with pytest.raises(TestbedError, match="gives a int, not a scenario") as err:
        get_scenario("myscen:NUMBER")
    assert "\n" not in str(err.value)
    with pytest.raises(TestbedError, match="no module named 'nomodule'"):
        get_scenario("nomodule:s")


def test_entry_points_offer_controllers_and_scenarios_found_only_when_asked(user_modules, monkeypatch, capsys):
    dist = user_modules / "byo_example-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: byo-example\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[testbed.controllers]\nbyo-ff = mymod:make\nbyo-broken = mymod:no_such\n\n"
        "[testbed.scenarios]\nbyo_hover = myscen:short_hover\n"
    )
    assert controller_names()["byo-ff"] == "feed-forward rotor speeds from the reference thrusts (a test controller)"
    assert make_controller("byo-ff", get_scenario("hover_offset")).name == "mymod-feedforward"
    # a broken entry point is listed with why, and refused in one line where it is asked for
    assert controller_names()["byo-broken"].startswith("(does not load: controller 'byo-broken' (entry point mymod:")
    with pytest.raises(TestbedError, match="failed to load: AttributeError") as err:
        make_controller("byo-broken", get_scenario("hover_offset"))
    assert "\n" not in str(err.value)
    assert get_scenario("byo_hover").name == "my_short_hover"
    assert main(["controllers"]) == 0 and "byo-ff" in capsys.readouterr().out
    assert main(["scenarios"]) == 0 and "byo_hover" in capsys.readouterr().out  # the name to type

    def no_scan(**kwargs):
        raise AssertionError("entry points scanned for a built-in name")

    monkeypatch.setattr("testbed.core.specs.metadata.entry_points", no_scan)
    assert make_controller("pd", get_scenario("race1")).name == "pd"  # built-ins never scan


def test_importing_registers_nothing_and_the_first_lookup_registers_the_builtins():
    code = textwrap.dedent(
        """
        import testbed.app.controller_registry as c
        import testbed.harness.scenarios as s
        import testbed.harness.scenarios.registry as r
        assert not c._ENTRIES and not r._REGISTRY, "registered at import"
        assert s.get_scenario("race1").name == "race1"
        names = set(r._REGISTRY)  # every family of built-ins at the first lookup, no controller yet
        assert sum(n.startswith("ellipse_") for n in names) == 76 and not c._ENTRIES, sorted(names)
        assert {"race3_slung_load", "hover_offset", "takeoff", "wing_moment_27"} <= names, sorted(names)
        assert len(c.controller_names()) >= 9 and c.controller_vehicle("wing-nmpc").value == "wing"
        """
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr


def test_register_controller_states_its_vehicle(monkeypatch):
    registry.register_builtin_controllers()
    monkeypatch.setattr(registry, "_ENTRIES", dict(registry._ENTRIES))
    wing, quad = get_scenario("wing_lco_12"), get_scenario("hover_offset")
    wing_nmpc = lambda s: make_controller("wing-nmpc", s)  # noqa: E731
    register_controller("byo-wing-pd", wing_nmpc, "a wing one", vehicle=VehicleKind.WING)
    assert make_controller("byo-wing-pd", wing).period > 0
    with pytest.raises(TestbedError, match="flies wing scenarios only; 'hover_offset' is a quadrotor scenario"):
        make_controller("byo-wing-pd", quad)
    with pytest.raises(TestbedError, match="already registered"):
        register_controller("pd", lambda s: None, "again")
    with pytest.raises(TestbedError, match="without ':' or '\\['"):
        register_controller("a:b", lambda s: None, "a spec is not a name")
