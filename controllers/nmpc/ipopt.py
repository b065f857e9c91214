"""Reference NMPC solver: the same OCP (:func:`controllers.nmpc.problem.build_ocp`) with Ipopt.

casadi ``nlpsol`` with ``expand=True`` (SX derivatives, exact Hessian, MUMPS), warm-started from
the shifted previous primal solution and multipliers. Slow (~10-20 ms a solve here), but an
independent check of the fast solver: both solve the identical NLP, so at convergence they
must agree to solver tolerance.

:class:`WarmStartedIpopt` (the solver, its options and the multiplier warm start) is shared
with the wing NMPC's reference solver (:class:`controllers.wing.nmpc.WingIpoptNMPC`).
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca
import numpy as np

from controllers.nmpc.base import NMPCSolverBase, shift_plan, shift_stages
from controllers.nmpc.problem import NG, NX, NMPCConfig, bounds, build_ocp, pack_parameters
from testbed.core.quadrotor_params import QuadrotorParams


class WarmStartedIpopt:
    """casadi + Ipopt on an OCP, warm-started from the last successful solve's multipliers.

    ``ocp`` has ``w``, ``p``, ``cost`` and ``constraints`` (as both ``build_ocp`` return);
    ``tol`` and ``max_iter`` are Ipopt's. ``shift_lam_x`` shifts the bound multipliers (laid
    out like ``w``) by one stage; the constraint multipliers are shifted by
    :func:`controllers.nmpc.base.shift_stages` over ``steps`` blocks of ``g_block`` rows.
    """

    def __init__(
        self,
        name: str,
        ocp,
        *,
        tol: float,
        max_iter: int,
        shift_lam_x: Callable[[np.ndarray], np.ndarray],
        steps: int,
        g_block: int,
    ) -> None:
        nlp = {"x": ocp.w, "p": ocp.p, "f": ocp.cost, "g": ocp.constraints}
        opts = {
            "expand": True,
            "print_time": False,
            "error_on_fail": False,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "tol": tol,
                "max_iter": max_iter,
                "warm_start_init_point": "yes",
                "warm_start_bound_push": 1e-6,
                "warm_start_mult_bound_push": 1e-6,
            },
        }
        self.solver = ca.nlpsol(name, "ipopt", nlp, opts)
        self._shift_lam_x = shift_lam_x
        self._steps, self._g_block = steps, g_block
        self.lam_x: np.ndarray | None = None
        self.lam_g: np.ndarray | None = None

    def reset(self) -> None:
        """Drop the multipliers: the next solve starts them cold."""
        self.lam_x = self.lam_g = None

    def solve(self, guess: np.ndarray, p, lbx, ubx, lbg, ubg, *, warm: bool) -> tuple[np.ndarray, int, bool, str]:
        """-> (w, iterations, converged, detail). ``warm``: the caller's plan (``guess``) is a
        shifted previous solution, so the shifted multipliers go with it (where there are any)."""
        args = dict(x0=guess, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        if self.lam_x is not None and warm:
            args["lam_x0"] = self._shift_lam_x(self.lam_x)
            args["lam_g0"] = shift_stages(self.lam_g, self._steps, self._g_block)
        sol = self.solver(**args)
        stats = self.solver.stats()
        ok = bool(stats.get("success", False))
        if ok:
            self.lam_x = np.asarray(sol["lam_x"]).ravel()
            self.lam_g = np.asarray(sol["lam_g"]).ravel()
        else:
            self.lam_x = self.lam_g = None
        detail = "" if ok else f"Ipopt: {stats.get('return_status', 'unknown status')}"
        return np.asarray(sol["x"]).ravel(), int(stats.get("iter_count", 0)), ok, detail


class IpoptNMPC(NMPCSolverBase):
    """Ipopt on (40). Same ``solve``/``reset`` API and fallbacks as :class:`QuadrotorNMPC`."""

    def __init__(self, params: QuadrotorParams, config: NMPCConfig = NMPCConfig()) -> None:
        super().__init__(params, config)
        self._warm_general_path()
        self._ipopt = WarmStartedIpopt(
            "nmpc_ipopt",
            build_ocp(params, config),
            tol=config.ipopt_tol,
            max_iter=config.ipopt_max_iter,
            shift_lam_x=lambda lam: shift_plan(self.layout, lam),
            steps=self.steps,
            g_block=NX + NG,
        )

    def _reset_solver(self) -> None:
        self._ipopt.reset()

    def _solve(
        self,
        guess: np.ndarray,
        x0: np.ndarray,
        x_ref: np.ndarray,
        u_ref: np.ndarray,
        u_lo: np.ndarray,
        u_hi: np.ndarray,
        rate: np.ndarray,
    ) -> tuple[np.ndarray, int, bool, str]:
        lbw, ubw, lbg, ubg = bounds(self.layout, x0, u_lo, u_hi, rate)
        return self._ipopt.solve(guess, pack_parameters(x_ref, u_ref), lbw, ubw, lbg, ubg, warm=self._w is not None)
