"""An NMPC's QP on HPIPM's own OCP-QP interface (stage-wise, partial condensing), in C: the
quadrotor's (40) (:class:`controllers.nmpc.rti.QuadrotorNMPC`) and the wing's (26)
(:class:`controllers.wing.nmpc.WingNMPC`).

casadi's conic layer hands HPIPM the QP in stacked form and HPIPM gets every variable's bound
(infinite ones as +-1e4), the whole QP is rebuilt through an MX Function per solve, and the KKT
check runs in casadi's MX virtual machine. Here one compiled library per NMPC holds casadi's
generated code of its stage linearisation (``ocp_stage``/``ocp_terminal``, dense outputs, from
the same symbolic stage as its conic path) and ``hpipm_ocp.c``, which writes each stage's
matrices into HPIPM's ``d_ocp_qp`` (x_k, u_k, the general rows, x_0 as an equality box, no
bounds on x_1..x_N), partially condenses it to ``condensing`` stages (``d_part_cond_qp``),
solves it (``d_ocp_qp_ipm``, the project's speed mode with its balance and robust re-solves),
expands the solution and computes the KKT residuals of the full QP with HPIPM's residual
routine. For the quadrotor it is the QP of acados' SQP-RTI with PARTIAL_CONDENSING_HPIPM
(bench/bench_acados.py), on the same HPIPM and BLASFEO the conic plugin uses
(:mod:`controllers.nmpc.blasfeo`), built against the HPIPM headers casadi's wheel ships.

:meth:`OcpQp.build` gives None (the caller keeps the conic path: slower, the same QP solutions
to the solver's tolerance) where ``TESTBED_NATIVE_QP=0``, there is no compiler, the headers or
``libhpipm.so`` are missing, the library does not load or the QP cannot be set up (a warning
says which).
"""

from __future__ import annotations

import ctypes
import logging
import os
import weakref
from pathlib import Path

import casadi as ca
import numpy as np

from controllers.nmpc import blasfeo
from testbed.core.cbuild import build_library, load_library, record

logger = logging.getLogger(__name__)

SOURCE = Path(__file__).with_name("hpipm_ocp.c")
MODES = {"speed": 0, "balance": 1, "robust": 2}
_SYMBOLS = ("ocp_new", "ocp_free", "ocp_solve", "ocp_step")


def enabled(name: str = "nmpc_ocp") -> bool:
    """False where ``TESTBED_NATIVE_QP=0`` asks for casadi's conic layer (recorded for ``name``)."""
    if os.environ.get("TESTBED_NATIVE_QP", "1") == "0":
        record(name, "python: TESTBED_NATIVE_QP=0 (casadi's conic layer)")
        return False
    return True


def hpipm_dir() -> Path:
    """The folder of the ``libhpipm.so`` this process's HPIPM plugin uses (the AVX2 one where
    :func:`controllers.nmpc.blasfeo.activate` put it, else casadi's own)."""
    return blasfeo.plugin_dir() if blasfeo.activate() else Path(ca.__file__).parent


def build(name: str, stage: ca.Function, terminal: ca.Function) -> ctypes.CDLL | None:
    """The compiled library ``name`` of ``stage`` and ``terminal`` (dense outputs, named
    ``ocp_stage`` and ``ocp_terminal``, the signatures of ``hpipm_ocp.c``) with ``hpipm_ocp.c``
    -> the loaded library, or None (why: logged)."""
    include = Path(ca.__file__).parent / "include"
    lib_dir = hpipm_dir()
    missing = [str(f) for f in (include / "hpipm_d_ocp_qp_ipm.h", lib_dir / "libhpipm.so") if not f.exists()]
    if missing:
        logger.warning("HPIPM's OCP interface needs %s; %s uses casadi's conic layer", ", ".join(missing), name)
        record(name, f"python: missing {', '.join(missing)}")
        return None
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    gen.add(stage)
    gen.add(terminal)
    path = build_library(
        name,
        gen.dump() + SOURCE.read_text(),
        extra_flags=(f"-I{include}",),
        link_flags=(f"-L{lib_dir}", "-l:libhpipm.so", f"-Wl,-rpath,{lib_dir}", "-Wl,-Bsymbolic"),
    )
    lib = load_library(path, *_SYMBOLS, instead="casadi's conic layer (the same QP solutions, slower)")
    if lib is None:
        return None
    c_int, c_double, ptr = ctypes.c_int, ctypes.c_double, ctypes.c_void_p
    lib.ocp_new.restype = ptr
    lib.ocp_new.argtypes = [c_int] * 6 + [c_double, ctypes.POINTER(c_int)]
    lib.ocp_free.restype = None
    lib.ocp_free.argtypes = [ptr]
    lib.ocp_solve.restype = c_int
    lib.ocp_solve.argtypes = [ptr, c_int] + [ptr] * 4
    lib.ocp_step.restype = c_int
    lib.ocp_step.argtypes = [ptr] * 8
    return lib


class OcpQp:
    """One horizon's QP in HPIPM's OCP interface, bound to preallocated arrays.

    Write the SQP iterate and the problem into ``w`` (N nz + nx, the stage blocks [x_k, u_k] then
    x_N), ``x0`` (nx), ``p`` (N, np: each stage's parameters) and ``p_terminal`` (npt), call
    :meth:`step` (the QP linearised at ``w`` and solved in speed mode), then :meth:`solve` where
    the same QP is to be solved again in another mode; read ``w_next``, ``kkt`` (3) and
    ``stats`` = [IPM iterations, HPIPM status].
    """

    def __init__(
        self,
        lib: ctypes.CDLL,
        steps: int,
        dims: tuple[int, int, int, int, int],
        condensing: int,
        inf: float,
        iter_max: tuple[int, int, int],
    ):
        nx, nu, ng, n_p, n_pt = dims
        handle = lib.ocp_new(steps, condensing, nx, nu, ng, n_p, inf, (ctypes.c_int * 3)(*iter_max))
        if not handle:  # out of memory, or casadi's work sizes beyond the C's fixed tables
            raise MemoryError(f"HPIPM's OCP QP for N = {steps}, condensed to {condensing}, could not be set up")
        self._lib, self._handle = lib, handle
        self._finalizer = weakref.finalize(self, lib.ocp_free, handle)
        nw = steps * (nx + nu) + nx
        self.w, self.w_next, self.x0 = np.zeros(nw), np.zeros(nw), np.zeros(nx)
        self.p, self.p_terminal = np.zeros((steps, n_p)), np.zeros(max(n_pt, 1))
        self.kkt, self.stats = np.zeros(3), np.zeros(2)
        inputs = tuple(a.ctypes.data for a in (self.w, self.x0, self.p, self.p_terminal))
        self._out = tuple(a.ctypes.data for a in (self.w, self.w_next, self.kkt, self.stats))
        self._step_fn, self._step_args = lib.ocp_step, (handle, *inputs, *self._out[1:])

    @classmethod
    def build(
        cls,
        name: str,
        stage: ca.Function,
        terminal: ca.Function,
        steps: int,
        condensing: int,
        *,
        iter_max: tuple[int, int, int],
        inf: float = 1e4,
    ) -> OcpQp | None:
        """The QP of ``stage`` (z_k, x_{k+1}, p_k) and ``terminal`` (x_N, p_N) over ``steps``
        stages, its library ``name`` -> None where it is switched off or cannot be built,
        loaded or set up."""
        if not enabled(name):
            return None
        lib = build(name, stage, terminal)
        if lib is None:
            return None
        nz, nx = stage.nnz_in(0), stage.nnz_in(1)
        dims = (nx, nz - nx, stage.nnz_out(3) - nx, stage.nnz_in(2), terminal.nnz_in(1))
        try:
            return cls(lib, steps, dims, condensing, inf, iter_max)
        except MemoryError as err:
            logger.warning("%s; the NMPC uses casadi's conic layer", err)
            record(name, f"python: {err}")
            return None

    def solve(self, mode: str = "speed") -> int:
        """Solve the last step's QP again in HPIPM's ``mode`` -> HPIPM's status (0: solved)."""
        return self._lib.ocp_solve(self._handle, MODES[mode], *self._out)

    def step(self) -> None:
        """One SQP iteration: the QP at ``w`` linearised and solved in speed mode, in one call
        (``run_sqp``'s ``evaluate``)."""
        self._step_fn(*self._step_args)


class OcpQpUser:
    """What an NMPC solving on an :class:`OcpQp` (its ``_ocp``, None where it fell back to
    casadi's conic layer) shares: the binding of ``run_sqp``'s arrays and evaluation to it, and
    :attr:`qp_interface`."""

    _ocp: OcpQp | None = None

    def _use_ocp(self, qp: OcpQp) -> None:
        """Solve on ``qp``: the SQP's iterate, x0, step and KKT residuals are its arrays, one
        SQP iteration is its :meth:`OcpQp.step`."""
        self._ocp = qp
        self._w_in, self._x0_in, self._w_next, self._kkt = qp.w, qp.x0, qp.w_next, qp.kkt
        self._eval = qp.step

    @property
    def qp_interface(self) -> str:
        """The QP interface in use: "ocp" (HPIPM's own, compiled) or "conic" (casadi's)."""
        return "ocp" if self._ocp is not None else "conic"
