"""Constraint tightening of the robust NMPC from INDI residues, thesis (41)-(46), §4.4.1.

* Residues: ``τ_res = ||I_v⁻¹ (τ_ext + τ(ω_c) - τ_NMPC)||`` (41) [rad/s²] and
  ``u_res = ||u_c(ω_c) - u_0||`` (42) [N]. Wiring: τ_ext is the inner loop's
  ``disturbance.torque`` (48) (the thesis' "(53)" is a typo), τ(ω_c) the allocation's
  ``wrench[1:4]`` (G1 and G2 terms, so an exact allocation gives ``τ_res = ||I_v⁻¹ τ_tilt||``),
  τ_NMPC ``= G1 u_0`` rows 1-3, u_c the allocation's ``thrusts``. Both are
  :mod:`controllers.indi.laws` (the one source the compiled tick runs).
* Their suprema over a sliding window (0.03 s, just under one 30 Hz filter period) stand in
  for the thesis' ``sup_s`` (:class:`SlidingWindowMax`, a monotonic deque, O(1) amortised).
* Tightened sets: the body-rate box ``[-Ω_max, Ω_max]³`` minus the 2-norm ball (45) of radius
  ``r_k = (τ̄_res / L)(e^{L k T/N} - 1)`` is the box of half-width ``Ω_max - r_k`` (k = 0..N);
  the thrust box ``[u_min, u_max]⁴`` minus the ball (46) of radius ``ū_res`` is the box
  shrunk by ``ū_res`` on each side.
* Floors (not in the thesis): with L = 17 1/s and T/N = 0.05 s the radius passes Ω_max
  within a few stages, and a large ``ū_res`` would empty the thrust box. The rate bound is
  never below ``max(rate_floor_fraction Ω_max, rate_floor)``, and the thrust box keeps at
  least ``input_min_width_fraction`` of its width (the default 0.6 keeps the Table 4.1 vehicle's
  hover thrust, 1.84 N per rotor, inside). Every use of a floor is counted and logged.
* Lipschitz constant of Assumption 6.1 by Monte Carlo (:func:`estimate_lipschitz`) and an
  analytic upper bound (:func:`lipschitz_upper_bound`).
"""

from __future__ import annotations

import functools
import itertools
import logging
import math
from dataclasses import dataclass

import numpy as np

from controllers.sliding_window import SlidingWindowMax, WindowStorage
from testbed.core import TestbedError
from testbed.core.lazy import LazyModule
from testbed.core.quadrotor_params import QuadrotorParams

logger = logging.getLogger(__name__)


# --------------------------------------------------------------------------- residues
def torque_residue(
    *, inertia: np.ndarray, torque_ext: np.ndarray, torque_alloc: np.ndarray, torque_nmpc: np.ndarray
) -> float:
    """(41) ``||I_v⁻¹ (τ_ext + τ(ω_c) - τ_NMPC)||`` [rad/s²]; torques (3,) [N m] in the body
    frame; ``torque_alloc`` is the torque the allocation predicts for ω_c."""
    from controllers.indi.attitude import _diagonal
    from controllers.indi.estimation import _vector

    torques = (_vector(torque_ext, 3), _vector(torque_alloc, 3), _vector(torque_nmpc, 3))
    return float(_laws.torque_residue(_diagonal(inertia), *torques))


def input_residue(*, thrusts_cmd: np.ndarray, thrusts_nmpc: np.ndarray) -> float:
    """(42) ``||u_c(ω_c) - u_0||`` [N]; thrusts (4,) [N], ``u_c = c_t ω_c∘²``."""
    from controllers.indi.estimation import _vector

    return float(_laws.input_residue(_vector(thrusts_cmd, 4), _vector(thrusts_nmpc, 4)))


# --------------------------------------------------------------------------- tightened sets
@dataclass(frozen=True)
class TighteningConfig:
    """(45)-(46) and the floors. Defaults: thesis §VII (T = 1 s, N = 20, Ω_max = 15 rad/s)."""

    lipschitz: float = 17.0  # 1/s, L of Assumption 6.1 (thesis' value)
    horizon: float = 1.0  # s, T
    n_stages: int = 20  # N
    rate_max: float = 15.0  # rad/s, Ω_max (per axis)
    window: float = 0.03  # s, sliding window of the residue suprema
    rate_floor_fraction: float = 0.5  # -, tightened rate bound >= this * Ω_max ...
    rate_floor: float = 0.0  # rad/s, ... and >= this
    input_min_width_fraction: float = 0.6  # -, tightened thrust box keeps this much width

    def __post_init__(self) -> None:
        if not (
            self.lipschitz > 0 and self.horizon > 0 and self.n_stages >= 1 and self.rate_max > 0 and self.window > 0
        ):
            raise TestbedError("TighteningConfig needs L, T, Ω_max, window > 0 and N >= 1")
        if not (0 <= self.rate_floor_fraction <= 1 and 0 <= self.rate_floor <= self.rate_max):
            raise TestbedError("TighteningConfig: rate_floor_fraction in [0, 1], rate_floor in [0, Ω_max] rad/s")
        if not 0 < self.input_min_width_fraction <= 1:
            raise TestbedError(
                "TighteningConfig.input_min_width_fraction must be in (0, 1] "
                "so that the tightened thrust box keeps lo < hi"
            )

    @property
    def rate_floor_value(self) -> float:
        """The lowest tightened rate bound [rad/s]."""
        return max(self.rate_floor_fraction * self.rate_max, self.rate_floor)


@dataclass(frozen=True)
class RateBounds:
    """Per-stage half-width of the tightened body-rate box, k = 0..N: ``bound`` (N+1,)
    [rad/s], the Grönwall ``radius`` (N+1,) [rad/s], ``floor_hit`` (N+1,) bool, and at how many
    stages the floor engaged."""

    bound: np.ndarray
    radius: np.ndarray
    floor_hit: np.ndarray
    floor_stages: int


@dataclass(frozen=True)
class InputBounds:
    """Tightened thrust box ``[lo, hi]`` [N] per rotor, the ``shrink`` applied per side [N]
    and whether the width floor limited it."""

    lo: float
    hi: float
    shrink: float
    floor_hit: bool


# the residues' and the rate bounds' laws, imported at the first use: the wing's controllers use
# this module's window and input bounds, not numba
_laws = LazyModule("controllers.indi.laws")


@functools.lru_cache(maxsize=16)
def _growth(config: TighteningConfig) -> np.ndarray:
    """``e^{L k T/N} - 1``, k = 0..N (N+1,), read-only: the same for every set of one config."""
    k = np.arange(config.n_stages + 1)
    L = config.lipschitz
    growth = np.expm1(L * k * config.horizon / config.n_stages)
    growth.flags.writeable = False
    return growth


def rate_bounds(*, residue_sup: float, config: TighteningConfig) -> RateBounds:
    """(45): ``Ω_max - (τ̄_res / L)(e^{L k T/N} - 1)``, floored; ``residue_sup`` τ̄_res [rad/s²]."""
    if not (math.isfinite(residue_sup) and residue_sup >= 0):
        raise TestbedError(f"rate tightening needs a finite residue >= 0, got {residue_sup!r}")
    return _rate_bounds(residue_sup, _rate_law_arguments(config))


def _rate_law_arguments(config: TighteningConfig) -> tuple:
    """What (45)'s law takes besides τ̄_res: L [1/s], ``e^{L k T/N} - 1`` (N+1,), Ω_max and the floor [rad/s]."""
    return config.lipschitz, _growth(config), config.rate_max, config.rate_floor_value


def _rate_bounds(residue_sup: float, arguments: tuple) -> RateBounds:
    """(45) of a checked τ̄_res [rad/s²] (:func:`rate_bounds`), the law's other ``arguments`` given."""
    bound, radius, floor_hit, hits = _laws.tightened_rate_bounds(residue_sup, *arguments)
    return RateBounds(bound=bound, radius=radius, floor_hit=floor_hit, floor_stages=hits)


def input_bounds(*, residue_sup: float, u_min: float, u_max: float, config: TighteningConfig) -> InputBounds:
    """(46): the box ``[u_min, u_max]`` minus the ball of radius ``ū_res`` [N], floored."""
    if not (math.isfinite(residue_sup) and residue_sup >= 0):
        raise TestbedError(f"input tightening needs a finite residue >= 0, got {residue_sup!r}")
    if not u_min < u_max:
        raise TestbedError(f"input tightening needs u_min < u_max, got {u_min}, {u_max} N")
    return _input_bounds(residue_sup, u_min, u_max, _max_shrink(u_min, u_max, config))


def _max_shrink(u_min: float, u_max: float, config: TighteningConfig) -> float:
    """The most (46) shrinks the box per side [N]: it keeps ``input_min_width_fraction`` of its width."""
    return 0.5 * (1.0 - config.input_min_width_fraction) * (u_max - u_min)


def _input_bounds(residue_sup: float, u_min: float, u_max: float, max_shrink: float) -> InputBounds:
    """(46) of a checked ū_res [N] (:func:`input_bounds`) and the box's largest shrink [N]."""
    shrink = min(residue_sup, max_shrink)
    return InputBounds(lo=u_min + shrink, hi=u_max - shrink, shrink=shrink, floor_hit=bool(residue_sup > max_shrink))


@dataclass(frozen=True)
class TightenedSets:
    """What the next NMPC solve gets: rate and thrust bounds plus the suprema they used."""

    rate: RateBounds
    inputs: InputBounds
    torque_residue_sup: float  # rad/s², τ̄_res
    input_residue_sup: float  # N, ū_res


class ConstraintTightener:
    """Keeps the residue suprema over the sliding window and builds the tightened sets;
    counts how often the floors engage (``floor_stats``)."""

    def __init__(
        self, params: QuadrotorParams, config: TighteningConfig = TighteningConfig(), *,
        storage: WindowStorage | None = None,
    ) -> None:  # fmt: skip
        """``storage``: where the residues' window (2 channels: τ_res, u_res) lives (None: its own arrays)."""
        self.params = params
        self.config = config
        self._windows = SlidingWindowMax(window=config.window, channels=2, compiled=True, storage=storage)
        # what every set's laws take besides the suprema (they are checked once, here)
        input_bounds(residue_sup=0.0, u_min=params.thrust_min, u_max=params.thrust_max, config=config)
        self._rate_arguments = _rate_law_arguments(config)
        self._box = (params.thrust_min, params.thrust_max, _max_shrink(params.thrust_min, params.thrust_max, config))
        rate_bounds(residue_sup=0.0, config=config)  # its law compiled (or loaded) now, not in the first solve
        self.reset()

    def reset(self) -> None:
        self._windows.reset()
        self._n_sets = 0
        self._n_rate_floor_sets = 0
        self._n_rate_floor_stages = 0
        self._n_input_floor_sets = 0

    def update(self, *, t: float, torque_residue: float, input_residue: float) -> None:
        """Record the residues (41) [rad/s²] and (42) [N] of the INDI step at time t [s]."""
        self._windows.push(t, torque_residue, input_residue)

    def update_many(self, times: np.ndarray, residues: np.ndarray) -> None:
        """:meth:`update` of each sample in turn, in one compiled call: times (k,) [s] and the
        residues (k, 2), [(41) [rad/s²], (42) [N]] a row, float64 arrays."""
        self._windows.push_many(times, residues)

    def sets(self) -> TightenedSets:
        """Tightened sets from the current window suprema (call once per NMPC solve)."""
        tau_sup, u_sup = self._windows.maxima
        if not (tau_sup >= 0.0 and u_sup >= 0.0):  # (finite: the windows refuse what is not) a negative residue
            rate_bounds(residue_sup=tau_sup, config=self.config)  # raises, naming it
            u_min, u_max, _ = self._box
            input_bounds(residue_sup=u_sup, u_min=u_min, u_max=u_max, config=self.config)
        rate = _rate_bounds(tau_sup, self._rate_arguments)
        inputs = _input_bounds(u_sup, *self._box)
        self._n_sets += 1
        hits = rate.floor_stages
        if hits:
            self._n_rate_floor_sets += 1
            self._n_rate_floor_stages += hits
            logger.debug(
                "rate tightening floor at %d of %d stages (τ̄_res = %.3g rad/s²)", hits, rate.floor_hit.size, tau_sup
            )
        if inputs.floor_hit:
            self._n_input_floor_sets += 1
            logger.debug("input tightening floor hit (ū_res = %.3g N > %.3g N)", u_sup, inputs.shrink)
        return TightenedSets(rate=rate, inputs=inputs, torque_residue_sup=tau_sup, input_residue_sup=u_sup)

    @property
    def floor_stats(self) -> dict[str, int]:
        """Counts since reset: sets built, sets / stages with the rate floor, input floor."""
        return {
            "sets": self._n_sets,
            "rate_floor_sets": self._n_rate_floor_sets,
            "rate_floor_stages": self._n_rate_floor_stages,
            "input_floor_sets": self._n_input_floor_sets,
        }


# --------------------------------------------------------------------------- Lipschitz
def rotational_dynamics(params: QuadrotorParams, rate: np.ndarray, thrusts: np.ndarray) -> np.ndarray:
    """Nominal ``f_Ω(Ω, u) = I_v⁻¹ (τ(u) - Ω × I_v Ω)``; ``rate`` (n, 3) [rad/s], ``thrusts``
    (n, 4) [N] -> (n, 3) [rad/s²] (G1 torques only, as in the NMPC's model)."""
    inertia = np.asarray(params.inertia)
    torque = np.asarray(thrusts) @ params.G1[1:4].T
    return (torque - np.cross(rate, rate * inertia)) / inertia


def estimate_lipschitz(
    params: QuadrotorParams, *, n_samples: int = 10000, rng: np.random.Generator, rate_max: float | None = None
) -> float:
    """Monte Carlo L of Assumption 6.1: the largest ``||f_Ω(Ω1, u) - f_Ω(Ω2, u)|| /
    ||Ω1 - Ω2||`` over ``n_samples`` uniform draws of Ω1, Ω2 in ``[-Ω_max, Ω_max]³`` and u in
    ``[u_min, u_max]⁴`` [1/s]. (τ(u) cancels in the difference, so u does not matter; it is
    drawn to follow the thesis' procedure.)"""
    if n_samples < 1:
        raise TestbedError("estimate_lipschitz needs n_samples >= 1")
    w = params.body_rate_max if rate_max is None else rate_max
    rate_1 = rng.uniform(-w, w, size=(n_samples, 3))
    rate_2 = rng.uniform(-w, w, size=(n_samples, 3))
    thrusts = rng.uniform(params.thrust_min, params.thrust_max, size=(n_samples, 4))
    num = np.linalg.norm(
        rotational_dynamics(params, rate_1, thrusts) - rotational_dynamics(params, rate_2, thrusts), axis=1
    )
    den = np.linalg.norm(rate_1 - rate_2, axis=1)
    ok = den > 1e-12
    return float(np.max(num[ok] / den[ok]))


def rate_jacobian(params: QuadrotorParams, rate: np.ndarray) -> np.ndarray:
    """``∂f_Ω/∂Ω = -I_v⁻¹ ([Ω]× I_v - [I_v Ω]×)``, (3, 3) [1/s] at ``rate`` (3,)."""

    def skew(a):
        return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])

    inertia = params.inertia_matrix
    return -np.linalg.solve(inertia, skew(rate) @ inertia - skew(inertia @ rate))


def lipschitz_upper_bound(params: QuadrotorParams, *, rate_max: float | None = None) -> float:
    """``sup_{Ω in box} ||∂f_Ω/∂Ω||_2`` [1/s], an upper bound on L by the mean-value theorem
    (the box is convex). The Jacobian is linear in Ω and the spectral norm convex, so the
    supremum sits at one of the 8 vertices of the box: this is exact, not sampled."""
    w = params.body_rate_max if rate_max is None else rate_max
    return max(
        float(np.linalg.norm(rate_jacobian(params, w * np.array(v)), 2))
        for v in itertools.product((-1.0, 1.0), repeat=3)
    )
