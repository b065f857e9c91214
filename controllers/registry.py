"""Controllers by name, each built from the scenario it will fly (for its parameters only:
a controller gets the *nominal* vehicle parameters, never the plant object)."""
from __future__ import annotations

import difflib
from typing import Callable

from testbed.core import TestbedError

ControllerFactory = Callable[..., object]
_FACTORIES: dict[str, tuple[ControllerFactory, str]] = {}


def register_controller(name: str, factory: ControllerFactory, description: str) -> None:
    _FACTORIES[name] = (factory, description)


def controller_names() -> dict[str, str]:
    return {name: desc for name, (_, desc) in _FACTORIES.items()}


def make_controller(name: str, scenario) -> object:
    """A fresh controller ``name`` configured for ``scenario`` (a QuadrotorScenario)."""
    try:
        factory, _ = _FACTORIES[name]
    except KeyError:
        close = difflib.get_close_matches(name, _FACTORIES, n=3)
        hint = f" Did you mean {', '.join(close)}?" if close else ""
        raise TestbedError(f"unknown controller '{name}'.{hint} Known: {', '.join(_FACTORIES)}") from None
    return factory(scenario)


def _pd(scenario):
    from controllers.pd_position import PDPositionController
    return PDPositionController(scenario.params)


register_controller("pd", _pd, "cascaded geometric PD position controller (exercises the loop)")
