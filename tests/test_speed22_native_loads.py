"""Every compiled library loads through one guarded loader (testbed.core.cbuild.load_library): a
missing or broken library gives the Python path and one warning, never a crash; the build cache
key names the CPU architecture and the compiler's version; provenance records which compiled
paths ran (issue 22, item 4)."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest

from testbed.core import cbuild

needs_cc = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")


@pytest.fixture
def corrupt_so(tmp_path: Path) -> Path:
    path = tmp_path / "broken_0123456789abcdefghij.so"
    path.write_bytes(b"\x7fELF" + bytes(range(256)) * 4)  # an ELF magic and garbage
    return path


def _runtime_warnings(record) -> list[str]:
    return [str(w.message) for w in record if issubclass(w.category, RuntimeWarning)]


def test_corrupt_library_gives_none_and_one_warning(corrupt_so: Path):
    with pytest.raises(OSError):
        ctypes.CDLL(str(corrupt_so))  # what an unguarded load does
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        assert cbuild.load_library(corrupt_so, "anything") is None
        assert cbuild.load_library(corrupt_so, "anything") is None  # warned once only
    messages = _runtime_warnings(record)
    assert len(messages) == 1 and str(corrupt_so) in messages[0] and "delete the file" in messages[0]
    assert cbuild.loaded()["broken"].startswith("python:")


def test_missing_file_and_unbuilt_library(tmp_path: Path):
    with pytest.warns(RuntimeWarning, match="did not load"):
        assert cbuild.load_library(tmp_path / "absent_0123456789abcdefghij.so") is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # None (not built) is said by build_library, not again here
        assert cbuild.load_library(None, "f") is None


@needs_cc
def test_library_missing_a_symbol_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("NMPC_CODEGEN_CACHE", str(tmp_path))
    path = cbuild.build_library("speed22_probe", "int probe_answer(void) { return 42; }\n")
    assert path is not None and path.parent == tmp_path
    lib = cbuild.load_library(path, "probe_answer")
    assert lib is not None and lib.probe_answer() == 42
    with pytest.warns(RuntimeWarning, match="probe_missing"):
        assert cbuild.load_library(path, "probe_answer", "probe_missing") is None


@needs_cc
def test_cache_key_names_the_architecture_and_the_compiler_version(monkeypatch: pytest.MonkeyPatch):
    first_line = subprocess.run(["cc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    assert cbuild.compiler_version("cc") == first_line.strip() != ""
    key = cbuild.cache_key("cc", cbuild.CFLAGS, "int x;")
    assert cbuild.cache_key("cc", cbuild.CFLAGS, "int x;") == key  # deterministic
    monkeypatch.setattr(cbuild.platform, "machine", lambda: "riscv64")
    assert cbuild.cache_key("cc", cbuild.CFLAGS, "int x;") != key
    monkeypatch.undo()
    monkeypatch.setattr(cbuild, "compiler_version", lambda compiler: "cc (other) 99.0")
    assert cbuild.cache_key("cc", cbuild.CFLAGS, "int x;") != key


def test_compiler_version_of_a_missing_compiler_is_empty():
    assert cbuild.compiler_version("/nonexistent/cc") == ""


def _with_corrupt_library(monkeypatch, module, loader, corrupt_so: Path):
    """``loader()`` of ``module`` with its build pointed at ``corrupt_so`` (caches cleared around)."""
    monkeypatch.setattr(module, "build_library", lambda *args, **kwargs: corrupt_so)
    loader.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="did not load"):
            return loader()
    finally:
        loader.cache_clear()


def test_sensor_filter_falls_back_to_scipy(monkeypatch: pytest.MonkeyPatch, corrupt_so: Path):
    from testbed.core import sos_filter as sensor_filter
    from testbed.harness.sensors import ButterworthFilter

    assert _with_corrupt_library(monkeypatch, sensor_filter, sensor_filter._library, corrupt_so) is None
    sensor_filter._library.cache_clear()
    monkeypatch.setattr(sensor_filter, "_library", lambda: None)  # as it stays in that process
    assert sensor_filter.CompiledSections.build(np.ones((1, 6)), 3) is None
    from scipy import signal

    filt = ButterworthFilter(cutoff_hz=30.0, sample_rate_hz=250.0, order=2, dim=3)
    assert filt._compiled is None  # scipy's sosfilt runs, sample by sample, and says so once
    x = np.random.default_rng(0).normal(size=(200, 3))
    zi = signal.sosfilt_zi(filt.sos)[:, :, None] * x[0]  # steady state of the first sample
    expected, _ = signal.sosfilt(filt.sos, x, axis=0, zi=zi)
    monkeypatch.setattr(sensor_filter, "_WARNED_SCIPY", False)
    with pytest.warns(RuntimeWarning, match="runs on scipy.signal.sosfilt"):
        got = np.array([filt(xi) for xi in x])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


def test_force_model_falls_back_to_python(monkeypatch: pytest.MonkeyPatch, corrupt_so: Path):
    from testbed.harness.plants import quadrotor_native

    assert _with_corrupt_library(monkeypatch, quadrotor_native, quadrotor_native.library, corrupt_so) is None


def test_every_cdll_goes_through_the_guarded_loader():
    root = Path(__file__).resolve().parents[1]
    offenders = [
        f"{path.relative_to(root)}:{n}"
        for top in ("testbed", "controllers")
        for path in (root / top).rglob("*.py")
        if path.name != "cbuild.py"
        for n, line in enumerate(path.read_text().splitlines(), 1)
        if "ctypes.CDLL(" in line or "ctypes.cdll." in line
    ]
    assert offenders == [], f"load compiled libraries with testbed.core.cbuild.load_library: {offenders}"


def test_a_broken_sensor_filter_library_warns_once(monkeypatch: pytest.MonkeyPatch, corrupt_so: Path):
    """One event, one warning: the loader's names the fallback (scipy's sosfilt), and the filter's
    first samples on it say nothing more."""
    from testbed.core import sos_filter as sensor_filter
    from testbed.harness.sensors import ButterworthFilter

    monkeypatch.setattr(sensor_filter, "build_library", lambda *args, **kwargs: corrupt_so)
    monkeypatch.setattr(sensor_filter, "_WARNED_SCIPY", False)
    sensor_filter._library.cache_clear()
    try:
        with warnings.catch_warnings(record=True) as record:
            warnings.simplefilter("always")
            filt = ButterworthFilter(cutoff_hz=30.0, sample_rate_hz=250.0, order=2, dim=3)
            for x in np.random.default_rng(1).normal(size=(5, 3)):
                filt(x)
    finally:
        sensor_filter._library.cache_clear()
    messages = _runtime_warnings(record)
    assert len(messages) == 1 and "scipy.signal.sosfilt" in messages[0] and str(corrupt_so) in messages[0], messages
