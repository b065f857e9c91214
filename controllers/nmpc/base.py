"""What both NMPC solvers share: input checks, warm start by shifting, fallbacks, the result type.

Errors: wrong shapes, non-finite references or bounds, and inverted bounds are caller bugs and
raise :class:`TestbedError`. A non-finite ``x0`` is a run-time measurement fault, not a bug: it
never raises but returns ``success=False``, ``status="invalid_state"`` and the fallback input.
A solver failure (exception, non-finite result, status not OK) never raises either: the result
has ``success=False``, the status ``"fallback_shifted"`` (the previous plan, shifted by one
stage, when there is one) or ``"fallback_hover"`` (``m g / 4`` per rotor, clipped into the
stage-0 bounds), and ``detail`` says what went wrong.

:class:`WarmStartSolver` is the part that does not depend on the OCP (config, warm-start plan,
``reset``, the guarded solver call, rate-limited failure logging); the wing NMPC
(:mod:`controllers.wing.nmpc`) builds on it too.
"""

from __future__ import annotations

import logging
import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from controllers.nmpc.problem import NU, NX, QUAT, Layout, NMPCConfig
from testbed.core import TestbedError
from testbed.core.quadrotor_params import QuadrotorParams

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class NMPCSolution:
    """One solve. Plans are on the grid t_k = k T/N from the time of ``x0``."""

    u0: np.ndarray  # (4,) rotor thrusts to apply now [N]
    x_plan: np.ndarray  # (N+1, 13) predicted states
    u_plan: np.ndarray  # (N, 4) planned thrusts [N]
    status: str  # "ok", "invalid_state", "fallback_shifted" or "fallback_hover"
    iterations: int  # SQP iterations (fast solver) or Ipopt iterations
    solve_time: float  # s, wall clock of the whole solve() call
    success: bool  # True only if the solver converged (RTI: its QP(s) solved)
    max_rate_slack: float  # rad/s, largest violation of the body-rate bound in the plan
    detail: str = ""  # solver message (why it failed, fallback taken)
    qp_retries: int = 0  # QPs solved again in this solve (balance-mode near misses, the robust retry)
    qp_robust_retries: int = 0  # of those, robust-mode retries (at most 1 per solve)
    qp_retry_time: float = 0.0  # s, wall clock of those re-solves (in solve_time; a re-solver's first-use build not)

    def info(self) -> dict:
        """Scalars for ``Command.info`` (status, iterations, solve time [s], ...)."""
        return {
            "nmpc_status": self.status,
            "nmpc_success": self.success,
            "nmpc_iterations": self.iterations,
            "nmpc_solve_time": self.solve_time,
            "nmpc_max_rate_slack": self.max_rate_slack,
            "nmpc_qp_retries": self.qp_retries,
            "nmpc_qp_robust_retries": self.qp_robust_retries,
            "nmpc_qp_retry_time": self.qp_retry_time,
        }


@dataclass(slots=True)
class RetryStats:
    """The QP re-solves of one solve (mutable: the solver counts into it)."""

    count: int = 0  # all re-solves
    robust: int = 0  # robust-mode retries (0 or 1)
    time: float = 0.0  # s, their wall clock


def shift_stages(v: np.ndarray, n: int, block: int) -> np.ndarray:
    """Drop stage 0 of ``n`` stage-major blocks of length ``block``, repeat the last block."""
    out = np.empty_like(v)
    out[: (n - 1) * block] = v[block : n * block]
    out[(n - 1) * block :] = v[(n - 1) * block :]
    return out


class PlanShift:
    """w later by ``stages`` stages (a fraction of a stage too): each of x_k (k = 0..N), u_k and
    s_k is the plan interpolated linearly at k + ``stages``, holding the last value beyond the end
    (quaternions renormalised). ``stages = 1`` is the classic shift x_k <- x_{k+1}.

    The per-element stage, offset and last stage of ``w`` are computed once for the layout, so a
    shift is one compiled pass over w (:mod:`controllers.nmpc.shift_law`, ~2 µs; numpy's vector
    form of it took ~25 µs, interpolating x, u and s one by one ~35 µs); element by element it
    is the same arithmetic, so the same bits.
    """

    def __init__(self, layout: Layout) -> None:
        nz = NX + NU + 1
        nw = layout.nw
        stage, offset, last = np.empty(nw), np.empty(nw, dtype=int), np.empty(nw)
        for idx, n_rows in ((layout.x, layout.steps + 1), (layout.u, layout.steps), (layout.s, layout.steps)):
            rows = np.broadcast_to(np.arange(n_rows).reshape((-1,) + (1,) * (idx.ndim - 1)), idx.shape)
            stage[idx], offset[idx], last[idx] = rows, idx - rows * nz, n_rows - 1
        self._nz, self._stage, self._offset, self._last = nz, stage, offset, last
        self._quat = np.ascontiguousarray(layout.x[:, QUAT], dtype=np.int64)
        from controllers.nmpc import shift_law  # here: the wing's solvers import this module, not numba

        self._shifted = shift_law.shifted
        # (source indices and weights) per shift: a loop's elapsed times take a dozen float values
        self._weights: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}

    def warm(self) -> None:
        """Compile the shift, or load it from numba's cache (~0.04 s a process), now rather than in
        a loop's second solve: on a plan of unit quaternions (so no 0/0 where the law runs
        interpreted)."""
        plan = np.zeros(self._stage.shape[0])
        plan[self._quat[:, 0]] = 1.0
        self(plan, 0.5)

    @property
    def quaternions(self) -> np.ndarray:
        """The plan's quaternion entries, (N + 1, 4) indices into w."""
        return self._quat

    def weights(self, stages: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(src0, g, src1, f) (nw,) each of a shift by ``stages``: entry i is
        ``g_i w[src0_i] + f_i w[src1_i]``."""
        weights = self._weights.get(stages)
        if weights is None:
            pos = np.minimum(self._stage + stages, self._last)
            i0 = pos.astype(int)  # floor: pos >= 0
            f = pos - i0
            i1 = np.minimum(i0 + 1, self._last).astype(int)
            weights = (i0 * self._nz + self._offset, 1 - f, i1 * self._nz + self._offset, f)
            if len(self._weights) >= 64:  # bounded: elapsed times that never repeat cannot grow it
                self._weights.clear()
            self._weights[stages] = weights
        return weights

    def __call__(self, w: np.ndarray, stages: float = 1.0) -> np.ndarray:
        src0, g, src1, f = self.weights(stages)
        if stages == 1.0:  # the classic shift: a gather (its weights are 1 and 0), no renormalising
            return w[src0]
        return self._shifted(w, src0, g, src1, f, self._quat)  # the quaternions kept unit


def shift_plan(layout: Layout, w: np.ndarray, stages: float = 1.0) -> np.ndarray:
    """w ``stages`` stages later (:class:`PlanShift`; build one to shift many times)."""
    return PlanShift(layout)(w, stages)


class WarmStartSolver(ABC):  # noqa: B024 (abstract by intent: the subclasses define the solve)
    """What every NMPC solver here shares, whatever its OCP: ``params``, ``config`` (with
    ``steps``), ``layout``, the warm-start plan ``_w``, :meth:`reset`, the guarded call of the
    subclass's ``_solve`` (:meth:`_attempt`) and the rate-limited logging of failures and of
    the recovery after them (:meth:`_count_failure`, :meth:`_count_success`).

    Subclasses set ``log_name`` (the solver's name in log messages), ``log_every`` (warn on the
    first and on every ``log_every``-th consecutive failure: about once a second at the
    controller's rate) and ``log`` (the logger of their module).
    """

    log_name = "NMPC"
    log_every = 100
    log = logger

    def __init__(self, params, config, layout) -> None:
        self.params = params
        self.config = config
        self.layout = layout
        self._w: np.ndarray | None = None  # last accepted solution (or shifted fallback plan)
        self._failures = 0  # consecutive unsuccessful solves (for rate-limited logging)
        self._retries = RetryStats()  # the current solve's QP re-solves (solvers that retry count them)

    @property
    def steps(self) -> int:
        return self.config.steps

    def reset(self) -> None:
        """Forget the warm start: the next solve starts cold."""
        self._w = None
        self._reset_solver()

    def _reset_solver(self) -> None:  # noqa: B027 (optional hook)
        """Drop solver-specific warm-start data (multipliers)."""

    def _attempt(self, guess: np.ndarray, *args, solve=None) -> tuple[np.ndarray, int, bool, str]:
        """``self._solve(guess, *args)`` (``solve``: ``solve()`` instead, the problem of this guess
        already written); an exception is a failed solve (w = guess), never raised."""
        try:
            return self._solve(guess, *args) if solve is None else solve()
        except Exception as err:  # noqa: BLE001 -- a solver failure must never raise
            return guess, 0, False, f"solver raised {err!r}"

    def _count_success(self) -> None:
        """A solve succeeded: log the recovery if failures came before it."""
        if self._failures:
            self.log.info(f"{self.log_name} solved again after %d unsuccessful solves", self._failures)
            self._failures = 0

    def _count_failure(self, reason: str, status: str, detail: str, taken: str) -> str:
        """Count an unsuccessful solve and log it (rate-limited); -> the status to report:
        ``"invalid_state"`` where that is the ``reason``, else the fallback's ``status``."""
        if reason == "invalid_state":
            status = "invalid_state"
        self._failures += 1
        if self._failures == 1 or self._failures % self.log_every == 0:
            self.log.warning(
                f"{self.log_name} %s (%d in a row): %s; using the %s", status, self._failures, detail, taken
            )
        return status


class NMPCSolverBase(WarmStartSolver):
    """``solve(x0, x_ref, u_ref, *, rate_bound, u_bounds) -> NMPCSolution`` and ``reset()``."""

    log_name, log_every, log = "NMPC", 100, logger  # at 100 Hz: once a second at most

    def __init__(self, params: QuadrotorParams, config: NMPCConfig = NMPCConfig()) -> None:
        super().__init__(params, config, Layout.build(config.steps))
        self._shift = PlanShift(self.layout)
        n = config.steps
        lo, hi = config.thrust_bounds(params)
        self._u_lo = np.full((n, NU), lo)
        self._u_hi = np.full((n, NU), hi)
        self._rate = np.full(n, config.default_rate_bound(params))
        from controllers.nmpc import input_checks  # here: the wing's solvers import this module, not numba

        self._inputs_valid = input_checks.references_and_bounds_valid

    def _warm_general_path(self) -> None:
        """Compile the general path's laws (the input check, the shift), or load them from numba's
        cache, now rather than in the loop's first solves: for a solver that takes that path at
        every solve (bounds of one row, as (4,) ones become, are the same compiled signature: 2-D C
        arrays)."""
        n = self.steps
        self._inputs_valid(np.zeros((n + 1, NX)), self._u_lo, self._rate, self._u_lo, self._u_hi)
        self._shift.warm()

    def solve(
        self,
        x0: np.ndarray,
        x_ref: np.ndarray,
        u_ref: np.ndarray,
        *,
        rate_bound: np.ndarray | float | None = None,
        u_bounds: tuple[np.ndarray, np.ndarray] | None = None,
        elapsed: float | None = None,
    ) -> NMPCSolution:
        """x0 (13), x_ref (N+1, 13), u_ref (N, 4) [N]; rate_bound (N,) [rad/s] on Ω_1..Ω_N;
        u_bounds = (u_lo, u_hi), each (N, 4) or (4,) [N]. Defaults: the config's bounds.
        ``elapsed`` [s]: time since the previous solve; the warm start is the previous plan
        shifted by that much (None: by one whole stage)."""
        start = time.perf_counter()
        self._retries = RetryStats()
        x0, x_ref, u_ref, rate, u_lo, u_hi = self._check(x0, x_ref, u_ref, rate_bound, u_bounds)
        stages = 1.0 if elapsed is None else float(elapsed) / self.config.dt
        shifted = None if self._w is None else self._shifted(stages)
        if not finite(x0):
            return self._fallback("invalid_state", shifted, x0, u_lo, u_hi, start, "x0 is not finite")
        guess = self._cold_guess(x0, u_ref, u_lo, u_hi) if shifted is None else shifted
        w, iterations, ok, detail = self._attempt(guess, x0, x_ref, u_ref, u_lo, u_hi, rate)
        if not ok or not finite(w):
            return self._fallback("solver_failure", shifted, x0, u_lo, u_hi, start, detail or "non-finite solution")
        return self._solution(w, iterations, detail, start)

    def _solution(self, w: np.ndarray, iterations: int, detail: str, start: float) -> NMPCSolution:
        """The solve that converged to w (nw,) in ``iterations``, started at ``start`` [s,
        perf_counter]: w becomes the warm start."""
        self._w = w
        self._count_success()
        x_plan, u_plan, slack = self.layout.unpack(w)
        return NMPCSolution(
            u_plan[0].copy(),
            x_plan,
            u_plan,
            "ok",
            iterations,
            time.perf_counter() - start,
            True,
            float(max(slack.max(), 0.0)),
            detail,
            *self._retry_fields(),
        )

    # --- for subclasses ------------------------------------------------------------------
    @abstractmethod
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
        """From the initial guess w (nw) -> (w, iterations, converged, detail). May raise."""

    # --- helpers ---------------------------------------------------------------------------
    def _cold_guess(self, x0: np.ndarray, u_ref: np.ndarray, u_lo: np.ndarray, u_hi: np.ndarray) -> np.ndarray:
        """A cold start's guess (nw,): x0 at every stage, u_ref clipped into the bounds, no slack."""
        return self.layout.pack(np.tile(x0, (self.steps + 1, 1)), np.clip(u_ref, u_lo, u_hi), np.zeros(self.steps))

    def _shifted(self, stages: float = 1.0) -> np.ndarray:
        return self._shift(self._w, stages)

    def _fallback(
        self,
        reason: str,
        guess: np.ndarray | None,
        x0: np.ndarray,
        u_lo: np.ndarray,
        u_hi: np.ndarray,
        start: float,
        detail: str,
    ) -> NMPCSolution:
        n = self.steps
        if guess is not None:
            self._w = guess  # keep shifting it while failures last
            x_plan, u_plan, slack = self.layout.unpack(guess)
            u_plan = np.clip(u_plan, u_lo, u_hi)  # the bounds may have been tightened since
            status, taken = "fallback_shifted", "shifted previous plan"
            max_slack = float(max(slack.max(), 0.0))
        else:
            lo, hi = np.broadcast_to(u_lo, (n, NU))[0], np.broadcast_to(u_hi, (n, NU))[0]
            hover = np.clip(np.full(NU, self.params.hover_thrust), lo, hi)
            x_plan = np.tile(x0, (n + 1, 1))
            u_plan = np.tile(hover, (n, 1))
            status, taken, max_slack = "fallback_hover", "hover thrust", 0.0
        status = self._count_failure(reason, status, detail, taken)
        return NMPCSolution(
            u_plan[0].copy(),
            x_plan,
            u_plan,
            status,
            0,
            time.perf_counter() - start,
            False,
            max_slack,
            f"{detail}; {taken}",
            *self._retry_fields(),
        )

    def _retry_fields(self) -> tuple[int, int, float]:
        """(qp_retries, qp_robust_retries, qp_retry_time) of the current solve, for NMPCSolution."""
        r = self._retries
        return r.count, r.robust, r.time

    def _check(self, x0, x_ref, u_ref, rate_bound, u_bounds):
        """The inputs as float arrays, checked (:class:`TestbedError` names the bad one). The rate
        bound comes back (N,); u_lo and u_hi (N, 4), or (4,) where given so (broadcast over the
        stages by whoever uses them: no copy per solve)."""
        checked = self._checked_arrays(x0, x_ref, u_ref, rate_bound, u_bounds)
        if checked is not None:  # the usual call
            return checked
        n = self.steps
        x0 = _array("x0", x0, (NX,), allow_nan=True)
        x_ref = _array("x_ref", x_ref, (n + 1, NX))
        u_ref = _array("u_ref", u_ref, (n, NU))
        if rate_bound is None:
            rate = self._rate
        else:
            rate = (
                np.full(n, _array("rate_bound", rate_bound, ()))
                if np.ndim(rate_bound) == 0
                else _array("rate_bound", rate_bound, (n,))
            )
            if rate.min() < 0:
                raise TestbedError(
                    f"rate_bound must be >= 0 [rad/s] at every stage, got min "
                    f"{rate.min():.3g}; floor the tightened bound before solving"
                )
        if u_bounds is None:
            u_lo, u_hi = self._u_lo, self._u_hi
        else:
            if len(u_bounds) != 2:
                raise TestbedError("u_bounds must be a pair (u_lo, u_hi), each (N, 4) or (4,) [N]")
            lo, hi = u_bounds
            u_lo = _array("u_lo", lo, (NU,) if np.shape(lo) == (NU,) else (n, NU))
            u_hi = _array("u_hi", hi, (NU,) if np.shape(hi) == (NU,) else (n, NU))
            if (u_lo > u_hi).any():
                k, j = np.argwhere(np.broadcast_to(u_lo > u_hi, (n, NU)))[0]
                lo, hi = np.broadcast_to(u_lo, (n, NU)), np.broadcast_to(u_hi, (n, NU))
                raise TestbedError(
                    f"u_bounds: u_lo > u_hi at stage {k}, rotor {j} "
                    f"({lo[k, j]:.4g} > {hi[k, j]:.4g} N); pass u_lo <= u_hi"
                )
        return x0, x_ref, u_ref, rate, u_lo, u_hi

    def _checked_arrays(self, x0, x_ref, u_ref, rate_bound, u_bounds):
        """:meth:`_check` of the usual call in one compiled pass: float64 arrays of the expected
        shapes (:meth:`_usual_arrays`) that pass
        :func:`controllers.nmpc.input_checks.references_and_bounds_valid`; None for anything else
        (whose element checks then accept it or name what is wrong)."""
        arrays = self._usual_arrays(x0, x_ref, u_ref, rate_bound, u_bounds)
        if arrays is None:
            return None
        x0, x_ref, u_ref, rate, u_lo, u_hi = arrays
        if not self._inputs_valid(x_ref, u_ref, rate, u_lo.reshape(-1, NU), u_hi.reshape(-1, NU)):
            return None
        return arrays

    def _usual_arrays(self, x0, x_ref, u_ref, rate_bound, u_bounds):
        """(x0, x_ref, u_ref, rate, u_lo, u_hi) where the inputs are float64 arrays of the expected
        shapes (the rate bound (N,), each thrust bound (4,) or (N, 4); None: the config's), else
        None. Their values unchecked."""
        n = self.steps
        rate = self._rate if rate_bound is None else rate_bound
        if u_bounds is None:
            u_lo, u_hi = self._u_lo, self._u_hi
        elif type(u_bounds) is tuple and len(u_bounds) == 2:
            u_lo, u_hi = u_bounds
        else:
            return None
        for a in (x0, x_ref, u_ref, rate, u_lo, u_hi):
            if type(a) is not np.ndarray or a.dtype != np.float64:
                return None
        if x0.shape != (NX,) or x_ref.shape != (n + 1, NX) or u_ref.shape != (n, NU) or rate.shape != (n,):
            return None
        if u_lo.shape not in ((NU,), (n, NU)) or u_hi.shape not in ((NU,), (n, NU)):
            return None
        return x0, x_ref, u_ref, rate, u_lo, u_hi


def _array(name: str, value, shape: tuple[int, ...] | None, *, allow_nan: bool = False) -> np.ndarray:
    if type(value) is np.ndarray and value.dtype == np.float64:  # the usual case, at every solve
        arr = value
    else:
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as err:
            raise TestbedError(f"{name} must be a float array, got {type(value).__name__}") from err
    if shape is not None and arr.shape != shape:
        raise TestbedError(f"{name} has shape {arr.shape}, expected {shape}")
    if not allow_nan and not finite(arr):
        raise TestbedError(f"{name} contains NaN or inf; references and bounds must be finite")
    return arr


def finite(arr: np.ndarray) -> bool:
    """True if every element of ``arr`` is finite: its sum is (a NaN or inf propagates into it),
    or, where the sum overflowed, each element is (``np.isfinite``: twice the cost of the sum)."""
    return math.isfinite(arr.sum()) or bool(np.isfinite(arr).all())
