"""The MuJoCo quadrotor's force model compiled (``quadrotor_passive.c`` beside this file).

:class:`MujocoQuadrotor`'s force model has one source: this C (thrust, the G1 torques, Sun et al.'s
drag on the airspeed of a sampled wind, the cable, and the zero, :class:`~testbed.harness.disturbances.Constant`
and ``OneMinusCosPulse`` disturbance components). A plain plant hands MuJoCo the C dispatcher itself,
with no Python call at the four RK4 stages (the plant step falls from ~4.5x to ~1.x a bare
``mj_step``; docs/FINDINGS.md#f-speed); a subclass that extends the forces (faults, the cable chain) or
a disturbance of another kind keeps ``MujocoQuadrotor._passive`` in Python, which calls this C and adds
its own. Where the C is not built (no compiler, a library that does not load, ``TESTBED_NATIVE_PLANT=0``)
or the rotor aerodynamics are on, the plant runs the analytic twin's casadi laws instead
(``MujocoQuadrotor._law_forces``): an independent source, equal to the C in rounding
(``tests/test_native_plant.py``).

The C dispatcher is MuJoCo's one process-wide passive callback while every registered plant is
native; otherwise the Python dispatcher runs and calls the C force model for the native plants
(:mod:`testbed.harness.plants.mujoco_callbacks`).
"""

from __future__ import annotations

import ctypes
import logging
import os
from functools import cache
from pathlib import Path

import mujoco
import numpy as np

from testbed.core.cbuild import build_library, load_library

log = logging.getLogger(__name__)

SOURCE = Path(__file__).with_name("quadrotor_passive.c")
PASSIVE = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)  # mjfGeneric


def enabled() -> bool:
    return os.environ.get("TESTBED_NATIVE_PLANT", "1") != "0"


@cache
def library() -> ctypes.CDLL | None:
    include = Path(mujoco.__file__).parent / "include"
    source = f"/* mujoco {mujoco.__version__} */\n" + SOURCE.read_text()  # rebuilt for another MuJoCo
    path = build_library("quadrotor_passive", source, extra_flags=("-ffp-contract=off", f"-I{include}"))
    lib = load_library(path, "qp_add", "qp_remove", "qp_evaluate", "qp_set_fallback", "qp_dispatch")
    if lib is None:
        return None
    lib.qp_add.restype = ctypes.c_int
    lib.qp_add.argtypes = [ctypes.c_void_p] * 5
    lib.qp_remove.argtypes = [ctypes.c_void_p]
    lib.qp_evaluate.restype = ctypes.c_int
    lib.qp_evaluate.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    lib.qp_set_fallback.argtypes = [ctypes.c_void_p]
    lib.qp_set_wind.restype = ctypes.c_int
    lib.qp_set_wind.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_double]
    return lib


def _wrench_vector(wrench) -> np.ndarray | None:
    """The C layout of a disturbance (flag, then force and torque: kind and 6 numbers each), or
    None for one the C code does not know (any other callable: the Python handler runs it)."""
    from testbed.harness import disturbances as dist

    if wrench is dist.NO_WRENCH:
        return np.zeros(15)
    if type(wrench) is not dist.Wrench:
        return None
    out = [1.0]
    for part in (wrench.force, wrench.torque):
        if part is dist._zero:
            out += [0.0] * 7
        elif type(part) is dist.Constant and len(part.value) == 3:
            out += [1.0, *map(float, part.value), 0.0, 0.0, 0.0]
        elif type(part) is dist.OneMinusCosPulse and len(part.direction) == 3:
            out += [2.0, float(part.amplitude), *map(float, part.direction), float(part.start), float(part.duration)]
        else:
            return None
    return np.array(out)


@cache
def dispatch_callback():
    """The C dispatcher as a callback object for ``mujoco.set_mjcb_passive`` (kept alive here)."""
    return PASSIVE(("qp_dispatch", library()))


class NativeForces:
    """One plant's entry in the C force model's table."""

    def __init__(
        self,
        lib: ctypes.CDLL,
        data: mujoco.MjData,
        reals: np.ndarray,
        ints: np.ndarray,
        wrench: np.ndarray,
        disturbance,
    ) -> None:
        self._lib = lib
        self.data = data
        self.disturbance = disturbance  # the plant's wrench these forces were built for
        self._wrench = np.ascontiguousarray(wrench, dtype=float)
        self._reals = np.ascontiguousarray(reals, dtype=float)
        self._ints = np.ascontiguousarray(ints, dtype=np.int32)
        self._tension = np.zeros(1)
        self._wind = None  # set by build: the plant's WindField, whose samples the C code reads
        self.has_wrench = True  # set by build: False where the plant's disturbance is left to Python
        self.active = False
        self.c_callback = dispatch_callback()  # the C dispatcher, for mujoco.set_mjcb_passive

    @classmethod
    def build(cls, plant) -> NativeForces | None:
        """The compiled force model of a :class:`MujocoQuadrotor` (its coefficients, body, site
        and dof indices), or None where it cannot be used."""
        if not enabled():
            return None
        wrench = _wrench_vector(plant.disturbance)  # None: one the C does not know (Python adds it)
        lib = library()
        if lib is None:
            return None
        (ax, ay), p = plant._tilt_arms, plant.params
        rest, k, c = plant._cable
        reals = np.array([plant._ct, plant._cq, *ax, *ay, *plant._kd, plant._kh, rest, k, c, *plant._hook_offset])
        load = plant._load_dofs is not None
        ints = np.array(
            [
                int(plant.config.rotor_bodies),
                plant._vehicle,
                int(bool(plant._drag)),
                int(load),
                int(plant._load_dofs[0]) if load else -1,
                plant._hook_site if load else -1,
                plant._payload_site if load else -1,
            ]
        )
        assert reals.size == 20 and p is plant.params
        forces = cls(lib, plant.data, reals, ints, np.zeros(15) if wrench is None else wrench, plant.disturbance)
        forces.has_wrench = wrench is not None
        forces._wind = plant.wind
        return forces

    def add(self) -> None:
        slot = self._lib.qp_add(
            self.data._address,
            self._reals.ctypes.data,
            self._ints.ctypes.data,
            self._tension.ctypes.data,
            self._wrench.ctypes.data,
        )
        if slot < 0:
            raise RuntimeError("the compiled quadrotor force model's table is full")
        if self._wind is not None:  # the samples stay alive in the WindField the plant holds
            samples = self._wind.samples
            self._lib.qp_set_wind(self.data._address, samples.ctypes.data, samples.shape[0], self._wind.dt)
        self.active = True

    def remove(self) -> None:
        self._lib.qp_remove(self.data._address)
        self.active = False

    @property
    def tension(self) -> float:
        """The cable tension of the last force evaluation [N]."""
        return float(self._tension[0])

    def __call__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """The force model as a Python handler (for the Python dispatcher)."""
        self._lib.qp_evaluate(model._address, data._address)
