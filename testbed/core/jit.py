"""numba for laws written once in Python: :func:`compile_module` and what ran.

A module of laws compiled by :func:`compile_module` is their one source: numba compiles its
Python functions (LLVM, no C compiler needed, cached on disk beside the compiled C libraries)
and the same functions run interpreted where numba is not installed or fails to import, where
numba's own ``NUMBA_DISABLE_JIT=1`` switches it off (debugging), and in mutation runs. Tests
and mutants therefore exercise the code the flights run.

Why numba (docs/DEPENDENCIES.md#numba): casadi's code generation cannot express a root finder
or the laws' branches without changing them, and a hand-written C twin of Python laws is the
double source this module exists to remove. numba compiles plain float arithmetic without
fused multiply-adds (no ``fastmath``), so it rounds operation by operation as the interpreter
does: the INDI tick it compiles gives the bits of the C it replaced."""

from __future__ import annotations

import inspect
import os
import warnings
from typing import Any

from testbed.core import cbuild

_NUMBA: Any = None  # the numba module, or False where it cannot be imported
_WHY_NOT = ""
_UNCACHED: set[str] = set()  # modules whose laws numba could not cache (warned about once)


def _numba():
    """numba, imported once (with its cache beside the compiled C libraries), or None."""
    global _NUMBA, _WHY_NOT
    if _NUMBA is None:
        os.environ.setdefault("NUMBA_CACHE_DIR", str(cbuild.cache_dir() / "numba"))
        try:
            import numba
        except Exception as exc:  # ImportError, or a broken llvmlite: interpret instead
            _NUMBA, _WHY_NOT = False, f"numba cannot be imported ({type(exc).__name__}: {exc})"
            warnings.warn(
                f"{_WHY_NOT}: the INDI laws run interpreted, about 100x slower a sample (the same results "
                "to rounding); install it with `pip install numba` (make setup does)",
                RuntimeWarning,
                stacklevel=2,
            )
        else:
            _NUMBA = numba
            if numba.config.DISABLE_JIT:
                _WHY_NOT = "NUMBA_DISABLE_JIT=1"
    return _NUMBA or None


def compile_module(namespace: dict[str, Any]) -> None:
    """Replace every function defined in the module of ``namespace`` (its ``globals()``) by
    ``numba.njit(cache=True)`` of it, in place, so the compiled functions call one another
    compiled. Nothing is replaced without numba, with ``NUMBA_DISABLE_JIT=1``, or in a mutation
    run (mutmut's ``MUTANT_UNDER_TEST``: its trampolines are not numba code, and the mutants must
    run as written). Compilation happens at each function's first call, then comes from the
    cache. The functions are not decorated: mutation tools skip decorated functions."""
    if not compiled():
        return
    numba, module = _numba(), namespace["__name__"]
    for name, value in list(namespace.items()):
        if inspect.isfunction(value) and value.__module__ == module:
            try:
                namespace[name] = numba.njit(cache=True)(value)
            except RuntimeError as exc:  # numba found no folder it can write its cache to
                if module not in _UNCACHED:
                    _UNCACHED.add(module)
                    warnings.warn(
                        f"numba cannot cache {module} ({exc}): it compiles again in every process; point "
                        "$NMPC_CODEGEN_CACHE at a writable folder",
                        RuntimeWarning,
                        stacklevel=2,
                    )
                namespace[name] = numba.njit(value)


def compiled_function(fn):
    """``fn`` compiled by numba (cached on disk) where :func:`compile_module` compiles, else ``fn``
    itself: a law of a module that must not import numba for its other users (they run it
    interpreted), compiled for the callers that ask. It must call no other Python function."""
    if not compiled():
        return fn
    numba = _numba()
    try:
        return numba.njit(cache=True)(fn)
    except RuntimeError:  # no folder numba can write its cache to (compile_module warns of it)
        return numba.njit(fn)


def compiled() -> bool:
    """True where :func:`compile_module` compiles (numba imported, not disabled, not a mutation run)."""
    return _numba() is not None and not _WHY_NOT and "MUTANT_UNDER_TEST" not in os.environ


def path() -> str:
    """What the compiled modules' laws run on, for provenance: ``numba <version>`` or why they
    run interpreted."""
    numba = _numba()
    if compiled():
        return f"numba {numba.__version__}"
    return f"python: {_WHY_NOT or 'a mutation run (MUTANT_UNDER_TEST)'}"
