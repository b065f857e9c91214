"""Provenance records which compiled paths ran (testbed.harness.provenance.compiled_paths), in
every RunResult (issue 22, item 4)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from testbed.core import cbuild
from testbed.harness import provenance

ROOT = Path(__file__).resolve().parents[1]

FLIGHT = """
import json
from testbed.app.controller_registry import make_controller
from testbed.harness.runner import run_scenario
from testbed.harness.scenarios import get_scenario
sc = get_scenario("race1").with_(duration=0.1)
result = run_scenario(sc, make_controller("tightly-coupled", sc), plant="mujoco", seed=0)
print("RESULT" + json.dumps(result.metadata["compiled_paths"]))
"""


def test_a_flight_records_its_compiled_paths():
    """A short tightly coupled flight in a fresh process with the INDI tick switched off: the
    plant's force model and the sensor filter ran compiled (their files exist), the INDI tick ran
    in Python, the NMPC's QP is built and solved by the compiled HPIPM OCP-interface library
    (the casadi linearisation inside it)."""
    env = {**os.environ, "TESTBED_NATIVE_TICK": "0", "MUJOCO_GL": "osmesa"}
    out = subprocess.run(
        [sys.executable, "-c", FLIGHT], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120, check=True
    ).stdout
    paths = json.loads(next(line for line in out.splitlines() if line.startswith("RESULT"))[6:])
    assert paths["native_indi_tick"] == "python: TESTBED_NATIVE_TICK=0"
    for key in ("native_force_model", "native_sensor_filter", "native_nmpc_qp"):
        assert Path(paths[key]).is_file() and Path(paths[key]).suffix == ".so", (key, paths[key])
    assert paths["blasfeo"].split(":")[0] in ("avx2", "generic")


def test_unused_and_failed_paths(monkeypatch):
    monkeypatch.setattr(cbuild, "_LOADED", {"sensor_filter": "python: x.so did not load", "other_fn": "/a/b.so"})
    monkeypatch.delenv("TESTBED_NATIVE_PLANT", raising=False)
    monkeypatch.setenv("TESTBED_BLASFEO", "generic")
    paths = provenance.compiled_paths()
    assert paths["native_sensor_filter"] == "python: x.so did not load"
    assert paths["native_force_model"] == "not used"
    assert paths["blasfeo"] == "generic: TESTBED_BLASFEO=generic"
    assert paths["casadi_codegen"] == {"other_fn": "/a/b.so"}
    assert provenance.provenance()["compiled_paths"] == paths
