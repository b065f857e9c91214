"""Reference NMPC solver: the same OCP (:func:`controllers.nmpc.problem.build_ocp`) with Ipopt.

casadi ``nlpsol`` with ``expand=True`` (SX derivatives, exact Hessian, MUMPS), warm-started from
the shifted previous primal solution and multipliers. Slow (~10-20 ms a solve here), but an
independent check of the fast solver: both solve the identical NLP, so at convergence they
must agree to solver tolerance.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from controllers.nmpc.base import NMPCSolverBase, shift_plan, shift_stages
from controllers.nmpc.problem import NG, NX, NMPCConfig, bounds, build_ocp, pack_parameters
from testbed.plants.quadrotor_params import QuadrotorParams


class IpoptNMPC(NMPCSolverBase):
    """Ipopt on (40). Same ``solve``/``reset`` API and fallbacks as :class:`QuadrotorNMPC`."""

    def __init__(self, params: QuadrotorParams, config: NMPCConfig = NMPCConfig()) -> None:
        super().__init__(params, config)
        ocp = build_ocp(params, config)
        nlp = {"x": ocp.w, "p": ocp.p, "f": ocp.cost, "g": ocp.constraints}
        opts = {"expand": True, "print_time": False, "error_on_fail": False,
                "ipopt": {"print_level": 0, "sb": "yes", "tol": config.ipopt_tol,
                          "max_iter": config.ipopt_max_iter, "warm_start_init_point": "yes",
                          "warm_start_bound_push": 1e-6, "warm_start_mult_bound_push": 1e-6}}
        self._solver = ca.nlpsol("nmpc_ipopt", "ipopt", nlp, opts)
        self._lam_x: np.ndarray | None = None
        self._lam_g: np.ndarray | None = None

    def _reset_solver(self) -> None:
        self._lam_x = self._lam_g = None

    def _solve(self, guess: np.ndarray, x0: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray,
               u_lo: np.ndarray, u_hi: np.ndarray, rate: np.ndarray
               ) -> tuple[np.ndarray, int, bool, str]:
        lbw, ubw, lbg, ubg = bounds(self.layout, x0, u_lo, u_hi, rate)
        args = dict(x0=guess, p=pack_parameters(x_ref, u_ref), lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
        if self._lam_x is not None and self._w is not None:
            args["lam_x0"] = shift_plan(self.layout, self._lam_x)
            args["lam_g0"] = shift_stages(self._lam_g, self.steps, NX + NG)
        sol = self._solver(**args)
        stats = self._solver.stats()
        ok = bool(stats.get("success", False))
        if ok:
            self._lam_x = np.asarray(sol["lam_x"]).ravel()
            self._lam_g = np.asarray(sol["lam_g"]).ravel()
        else:
            self._lam_x = self._lam_g = None
        detail = "" if ok else f"Ipopt: {stats.get('return_status', 'unknown status')}"
        return np.asarray(sol["x"]).ravel(), int(stats.get("iter_count", 0)), ok, detail
