"""MuJoCo testbed for robust NMPC tightly coupled with INDI on underactuated vehicles.

Import packages: ``testbed`` (plants, sensors, loop, results, scenarios, CLI) and
``controllers`` (everything that turns measurements into actuator commands).
"""

import os as _os
import sys as _sys

_GL_OFF = ("disable", "disabled", "off", "false", "0")  # mujoco's own words for "no GL"


def _default_gl_backend() -> None:
    """Headless GL must be chosen before mujoco is first imported: OSMesa by default, EGL
    where OSMesa is missing but EGL is there. An explicit MUJOCO_GL always wins.

    The chosen backend is kept in ``TESTBED_GL_BACKEND``, and mujoco is imported with
    ``MUJOCO_GL=disable``: otherwise its import loads the GL backend (PyOpenGL: ~0.6 s of a
    flight's process start) in every process, rendering or not. The one place that renders,
    :func:`testbed.harness.render.make_renderer`, loads the backend at its first frame. (A
    process started from this one inherits both variables and makes the same choice.)"""
    requested = _os.environ.get("MUJOCO_GL")
    inherited = _os.environ.get("TESTBED_GL_BACKEND")
    if requested is not None and (requested.lower().strip() not in _GL_OFF or inherited is None):
        backend = requested  # the user's choice (a "disable" of their own included)
    elif inherited is not None:
        backend = inherited  # deferred by the testbed process that started this one
    else:
        import ctypes.util

        backend = "osmesa"
        if ctypes.util.find_library("OSMesa") is None and ctypes.util.find_library("EGL") is not None:
            backend = "egl"
    _os.environ["TESTBED_GL_BACKEND"] = backend
    if backend in ("osmesa", "egl"):
        _os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    if "mujoco" not in _sys.modules:  # already imported: its GL is loaded, nothing to defer
        _os.environ["MUJOCO_GL"] = "disable"


_default_gl_backend()

from testbed.core import ExitStatus, SimulationEnded, TestbedError  # noqa: E402

__all__ = ["ExitStatus", "SimulationEnded", "TestbedError"]
__version__ = "0.1.0"
