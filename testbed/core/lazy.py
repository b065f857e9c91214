"""A module imported at its first use (:class:`LazyModule`), for modules whose import costs what
some processes must not pay: the compiled laws import numba, which a process that only flies the
wing (or names scenarios) never needs."""

from __future__ import annotations

import importlib
from typing import Any


class LazyModule:
    """``LazyModule("package.module")`` stands for the module: the first read of an attribute
    imports it; each attribute read is then kept on this object, so later reads cost an instance
    attribute's lookup. (The module's attributes must not be rebound after its import.)"""

    def __init__(self, name: str) -> None:
        self._name = name

    def __getattr__(self, attribute: str) -> Any:  # only for attributes not kept yet
        value = getattr(importlib.import_module(self._name), attribute)
        setattr(self, attribute, value)
        return value

    def __repr__(self) -> str:
        return f"LazyModule({self._name!r})"
