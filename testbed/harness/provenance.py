"""Where a result came from: package versions, git commit, machine, time, the compiled paths that ran."""

from __future__ import annotations

import datetime as _dt
import functools
import importlib.metadata
import os
import platform
import subprocess
from pathlib import Path

from testbed.core import cbuild

_PACKAGES = ("indi-nmpc-testbed", "mujoco", "dm-control", "casadi", "numpy", "scipy", "imageio", "matplotlib")


@functools.lru_cache(maxsize=1)
def git_commit() -> str:
    """HEAD commit of the source tree, with ``-dirty`` if it has uncommitted changes, or
    ``unknown`` outside a git checkout (e.g. a wheel install)."""
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
        return commit + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


@functools.lru_cache(maxsize=1)
def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


# the compiled paths a run may take: key -> (library name in testbed.core.cbuild, its off switch)
COMPILED_PATHS = {
    "native_indi_tick": ("indi_tick", "TESTBED_NATIVE_TICK"),  # controllers/indi/native.py (numba, laws.py)
    "native_force_model": ("quadrotor_passive", "TESTBED_NATIVE_PLANT"),  # harness/plants/quadrotor_native.py
    "native_sensor_filter": ("sensor_filter", "TESTBED_NATIVE_SENSORS"),  # harness/sensor_filter.py
    "blasfeo": ("blasfeo", "TESTBED_BLASFEO"),  # controllers/nmpc/blasfeo.py (HPIPM's BLASFEO)
    "native_nmpc_qp": ("nmpc_ocp", "TESTBED_NATIVE_QP"),  # controllers/nmpc/hpipm_ocp.py (else casadi's conic layer)
}


def compiled_paths() -> dict[str, object]:
    """Which compiled paths this process took so far (each module records its library in
    :func:`testbed.core.cbuild.loaded` when it loads it): per entry of :data:`COMPILED_PATHS` the
    library file (for the INDI tick ``"numba <version>"``: its laws are numba-compiled Python),
    ``"python: <why>"`` (switched off, not buildable, not loadable), for the BLASFEO
    ``"avx2: <file>"`` or ``"generic: ..."``, or ``"not used"``; ``casadi_codegen``: the compiled
    casadi functions (name -> file)."""
    loaded = cbuild.loaded()
    out: dict[str, object] = {}
    for key, (name, switch) in COMPILED_PATHS.items():
        instead = "generic" if key == "blasfeo" else "python"  # what runs where the switch is off
        off = os.environ.get(switch) == ("generic" if key == "blasfeo" else "0")
        out[key] = loaded.pop(name, f"{instead}: {switch}={os.environ[switch]}" if off else "not used")
    out["casadi_codegen"] = loaded
    return out


def provenance() -> dict[str, object]:
    return {
        "git_commit": git_commit(),
        "versions": package_versions(),
        "platform": platform.platform(),
        "created": _dt.datetime.now(_dt.UTC).isoformat(),
        "compiled_paths": compiled_paths(),
    }


def report_footer(rows: list[dict] | None = None) -> str:
    """A markdown line saying which commits produced a report's runs (``rows``: sweep summary
    rows with a ``git_commit`` column) and which code and packages wrote it."""
    v = package_versions()
    runs = sorted({r.get("git_commit", "unknown") for r in rows or ()})
    made = (
        f"runs by commit {', '.join(c[:10] + ('-dirty' if c.endswith('-dirty') else '') for c in runs)}; "
        if runs
        else ""
    )
    packages = ", ".join(f"{k} {v[k]}" for k in ("python", "mujoco", "casadi", "numpy", "scipy"))
    return f"_{made}report written by {git_commit()[:10]} ({packages})._"
