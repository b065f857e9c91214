"""Build a C source once into a shared library, cached on disk, and load it guarded (used for
casadi's generated code by :mod:`controllers.nmpc.codegen` and for the hand-written kernels: the
INDI tick, the MuJoCo quadrotor's force model, the sensor filter).

The library is keyed by a hash of the source, the compiler and its version (first line of
``$CC --version``), the flags, the CPU architecture (``platform.machine()``) and the casadi
version, built with the system C compiler (``$CC``, default ``cc``) into ``$NMPC_CODEGEN_CACHE``
(default ``~/.cache/indi-nmpc-testbed/casadi``); without a compiler, or on any build error,
callers get None (with a warning) and use their interpreted path: slower, same results.
:func:`load_library` is the one ``ctypes.CDLL`` of these libraries: a missing or broken file
(or one lacking a symbol) gives None and one ``RuntimeWarning``, never an exception.
:func:`loaded` says which libraries this process loaded (for the provenance of a run).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca

logger = logging.getLogger(__name__)

CFLAGS = ("-O2", "-fPIC", "-shared")


def cache_dir() -> Path:
    """Where compiled libraries live (``$NMPC_CODEGEN_CACHE`` overrides the default)."""
    env = os.environ.get("NMPC_CODEGEN_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "indi-nmpc-testbed" / "casadi"


_LOADED: dict[str, str] = {}  # library name -> its file, or "python: <why>" where it could not be used
_WARNED: set[str] = set()  # files whose load failure was already warned about


@functools.cache
def compiler_version(compiler: str) -> str:
    """First line of ``<compiler> --version`` (e.g. ``cc (Debian 12.2.0-14) 12.2.0``), "" if it
    cannot be asked; once per process and compiler."""
    try:
        out = subprocess.run([compiler, "--version"], capture_output=True, text=True, timeout=30, check=False)
    except (OSError, subprocess.SubprocessError):
        return ""
    return next(iter(out.stdout.splitlines()), "").strip()


def cache_key(compiler: str, flags: tuple[str, ...], source: str) -> str:
    """The build cache key (hex sha256): casadi version, CPU architecture, compiler and its
    version, flags and source; a library built for another CPU or compiler is never reused."""
    parts = [ca.__version__, platform.machine(), compiler, compiler_version(compiler), *flags, source]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def build_library(
    name: str, source: str, *, extra_flags: tuple[str, ...] = (), link_flags: tuple[str, ...] = ()
) -> Path | None:
    """C ``source`` built once into a shared library in :func:`cache_dir` (keyed by
    :func:`cache_key`) -> its path, or None (with a warning) when there is no compiler or the
    build fails. ``extra_flags`` go before the source (``-I``, ``-D``), ``link_flags`` after it
    (``-L``, ``-l``: libraries must follow the objects that use them)."""
    compiler = os.environ.get("CC", "cc")
    if shutil.which(compiler) is None:
        logger.warning("no C compiler %r on PATH: %s runs interpreted (slower)", compiler, name)
        _LOADED[name] = f"python: no C compiler {compiler!r}"
        return None
    flags = (*CFLAGS, *extra_flags)
    key = cache_key(compiler, (*flags, *link_flags), source)
    library = cache_dir() / f"{name}_{key[:20]}.so"
    try:
        if not library.exists():
            library.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=library.parent) as tmp:
                c_file = Path(tmp) / f"{name}.c"
                c_file.write_text(source)
                out = Path(tmp) / library.name
                subprocess.run(
                    [compiler, *flags, str(c_file), "-o", str(out), *link_flags, "-lm"],
                    check=True,
                    capture_output=True,
                    text=True,
                    timeout=300,
                )
                os.replace(out, library)  # atomic: parallel processes never see half a file
            logger.info("compiled %s -> %s", name, library)
        return library
    except (OSError, subprocess.SubprocessError) as err:
        detail = getattr(err, "stderr", "") or err
        logger.warning("compiling %s failed, running it interpreted: %s", name, detail)
        _LOADED[name] = "python: build failed"
        return None


def load_library(
    path: Path | None, *symbols: str, instead: str = "its Python path (slower, same results)"
) -> ctypes.CDLL | None:
    """``ctypes.CDLL(path)`` with each of ``symbols`` present -> the library, or None where
    ``path`` is None (not built: :func:`build_library` said why), the file is missing or not a
    loadable library, or a symbol is missing: then one ``RuntimeWarning`` per file names the
    problem, what runs ``instead`` and the fix, and the caller runs that path (and says nothing
    more about it)."""
    if path is None:
        return None
    path = Path(path)
    name = path.stem.rsplit("_", 1)[0]
    try:
        lib = ctypes.CDLL(str(path))
        for symbol in symbols:
            getattr(lib, symbol)
    except (OSError, AttributeError) as err:
        _LOADED[name] = f"python: {path.name} did not load"
        if str(path) not in _WARNED:
            _WARNED.add(str(path))
            warnings.warn(
                f"compiled library {path} did not load ({err}); running {name} on {instead}; "
                f"delete the file to have it rebuilt",
                RuntimeWarning,
                stacklevel=2,
            )
        return None
    _LOADED[name] = str(path)
    return lib


def record(name: str, what: str) -> None:
    """Note a compiled path this process uses that is not loaded by :func:`load_library` (a casadi
    ``external``, the BLASFEO behind HPIPM): ``what`` is its file or ``"python: <why>"``."""
    _LOADED[name] = what


def loaded() -> dict[str, str]:
    """Every library this process built or loaded so far: name -> file, or ``"python: <why>"``
    where the interpreted path runs instead."""
    return dict(_LOADED)
