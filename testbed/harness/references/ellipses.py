"""The ellipse family of the thesis (4.33)-(4.37), Tables 4.3-4.4 (Sun et al. 2022).

Horizontal: ``ζ = [r_max sin kt, r_min cos kt, 5]``, ``ψ = -π/2 - kt``.
Vertical:   ``ζ = [r_max sin kt, 0, 5 + r_min cos kt]``, ``ψ = 0``.
``r_max = V²/a`` (docs/MODEL.md#ellipses; the thesis' (4.35) prints V/a, a typo: only V²/a gives the peak
speed V and peak acceleration a), ``r_min = r_max / n``, ``k = a / V``. n ∈ {1, 2, 5},
V ∈ {5, 10, 15, 20} m/s, a ∈ {10, 20, 30, 40} m/s² (horizontal) or {10, 20, 30} (vertical).
The horizontal cases that Table 4.3 marks infeasible are excluded from :data:`ELLIPSE_CASES`
(40 horizontal + 36 vertical = 76), but stay reachable with ``include_excluded=True`` so that
our own feasibility check can be compared with the table (``python -m
testbed.harness.references.ellipses`` prints that comparison). All derivatives are analytic.

Names: ``ellipse_{h|v}_n{n}_v{V}_a{a}``, e.g. ``ellipse_h_n2_v10_a20``.
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass

import numpy as np

from testbed.core import TestbedError
from testbed.core.quadrotor_params import QuadrotorParams
from testbed.harness.references.euler_attitude import euler_to_state
from testbed.harness.references.reference import FeasibilityReport, Reference, check_feasible, feasibility_report

ELLIPTICITIES = (1, 2, 5)
SPEEDS = (5, 10, 15, 20)  # V_max [m/s]
ACCELERATIONS_H = (10, 20, 30, 40)  # a_max [m/s²], horizontal
ACCELERATIONS_V = (10, 20, 30)  # a_max [m/s²], vertical
CENTRE_HEIGHT = 5.0  # m
DURATION = 20.0  # s
# Table 4.3 'x' marks: (n, a_max, V_max)
TABLE_4_3_INFEASIBLE = frozenset(
    {(2, 30, 5), (2, 40, 5), (5, 20, 5), (5, 30, 5), (5, 30, 10), (5, 40, 5), (5, 40, 10), (5, 40, 15)}
)
# How the reference attitude is built from the outputs (docs/MODEL.md#ellipses)
ATTITUDE_CONSTRUCTIONS = ("flatness", "euler")
_NAME_RE = re.compile(r"^ellipse_([hv])_n(\d+)_v(\d+)_a(\d+)$")


@dataclass(frozen=True)
class EllipseCase:
    """One ellipse: orientation 'h' (horizontal, (4.33)) or 'v' (vertical, (4.34)),
    ellipticity n [-], peak speed v_max [m/s], peak acceleration a_max [m/s²]."""

    orientation: str
    n: int
    v_max: float
    a_max: float

    def __post_init__(self) -> None:
        if self.orientation not in ("h", "v"):
            raise TestbedError(f"EllipseCase.orientation must be 'h' or 'v', got {self.orientation!r}")
        if not (self.n >= 1 and self.v_max > 0 and self.a_max > 0):
            raise TestbedError(f"EllipseCase needs n >= 1, v_max > 0, a_max > 0; got {self}")

    @property
    def name(self) -> str:
        return f"ellipse_{self.orientation}_n{self.n:g}_v{self.v_max:g}_a{self.a_max:g}"

    @property
    def r_max(self) -> float:
        """Semi-axis along x, V²/a [m]."""
        return self.v_max**2 / self.a_max

    @property
    def r_min(self) -> float:
        """Semi-axis along y (horizontal) or z (vertical), r_max / n [m]."""
        return self.r_max / self.n

    @property
    def k(self) -> float:
        """Angular rate a/V [rad/s]."""
        return self.a_max / self.v_max

    def lowest_z(self, centre_height: float = CENTRE_HEIGHT) -> float:
        """Lowest altitude of the path [m] for the given centre height [m]."""
        return centre_height - (self.r_min if self.orientation == "v" else 0.0)

    @property
    def in_table(self) -> bool:
        """False for the horizontal cases Table 4.3 marks infeasible."""
        return not (self.orientation == "h" and (self.n, int(self.a_max), int(self.v_max)) in TABLE_4_3_INFEASIBLE)


def _all_cases() -> tuple[EllipseCase, ...]:
    cases = [EllipseCase("h", n, v, a) for n in ELLIPTICITIES for a in ACCELERATIONS_H for v in SPEEDS]
    cases += [EllipseCase("v", n, v, a) for n in ELLIPTICITIES for a in ACCELERATIONS_V for v in SPEEDS]
    return tuple(cases)


ALL_ELLIPSE_CASES: tuple[EllipseCase, ...] = _all_cases()  # 48 horizontal + 36 vertical
ELLIPSE_CASES: tuple[EllipseCase, ...] = tuple(c for c in ALL_ELLIPSE_CASES if c.in_table)
ELLIPSE_NAMES: tuple[str, ...] = tuple(c.name for c in ELLIPSE_CASES)


def ellipse_case(name: str, *, include_excluded: bool = False) -> EllipseCase:
    """The case called ``name`` (e.g. "ellipse_h_n2_v10_a20")."""
    m = _NAME_RE.match(name)
    pool = ALL_ELLIPSE_CASES if include_excluded else ELLIPSE_CASES
    for case in pool:
        if case.name == name:
            return case
    hint = (
        "it is one Table 4.3 marks infeasible (pass include_excluded=True to build it anyway)"
        if m and any(c.name == name for c in ALL_ELLIPSE_CASES)
        else "names look like ellipse_{h|v}_n{1,2,5}_v{5,10,15,20}_a{10,20,30[,40]}"
    )
    raise TestbedError(
        f"unknown ellipse {name!r}: {hint}; {len(ELLIPSE_NAMES)} known cases, "
        f"e.g. {ELLIPSE_NAMES[0]}, {ELLIPSE_NAMES[-1]}"
    )


def ellipse_flat_outputs(
    case: EllipseCase, t: np.ndarray, *, centre_height: float = CENTRE_HEIGHT
) -> dict[str, np.ndarray]:
    """Analytic flat outputs at times t (N,) [s]: position..snap (N, 3), yaw.. (N,).

    ``centre_height`` [m]: z of the centre (5 m in the thesis).
    """
    t = np.asarray(t, dtype=float)
    k, rx, rm = case.k, case.r_max, case.r_min
    s, c = np.sin(k * t), np.cos(k * t)
    zero, one = np.zeros_like(t), np.ones_like(t)
    # d^m/dt^m of [sin kt, cos kt]: k^m [sin, cos] rotated by m quarter turns
    sin_d = [s, k * c, -(k**2) * s, -(k**3) * c, k**4 * s]
    cos_d = [c, -k * s, -(k**2) * c, k**3 * s, k**4 * c]
    height = [centre_height * one] + [zero] * 4
    if case.orientation == "h":
        derivs = [np.stack([rx * sin_d[m], rm * cos_d[m], height[m]], 1) for m in range(5)]
        yaw, yaw_rate = -np.pi / 2 - k * t, -k * one
    else:
        derivs = [np.stack([rx * sin_d[m], zero, height[m] + rm * cos_d[m]], 1) for m in range(5)]
        yaw, yaw_rate = zero.copy(), zero.copy()
    return dict(
        position=derivs[0],
        velocity=derivs[1],
        acceleration=derivs[2],
        jerk=derivs[3],
        snap=derivs[4],
        yaw=yaw,
        yaw_rate=yaw_rate,
        yaw_acc=zero.copy(),
    )


def ellipse_reference(
    case: EllipseCase | str,
    *,
    params: QuadrotorParams | None = None,
    dt: float = 0.002,
    duration: float = DURATION,
    check: bool = True,
    include_excluded: bool = False,
    centre_height: float = CENTRE_HEIGHT,
    attitude: str = "flatness",
) -> Reference:
    """The ellipse as a :class:`Reference` on [0, duration] s with step dt [s].

    ``check``: run :func:`check_feasible` (raises InfeasibleReferenceError if the vehicle
    cannot fly it). ``centre_height`` [m]: the thesis' 5 m puts the bottom of the large
    vertical ellipses below the floor (:meth:`EllipseCase.lowest_z`); lift it where a floor
    exists. ``attitude`` (:data:`ATTITUDE_CONSTRUCTIONS`): "flatness" (exact, inverted over the
    top where a/n > g) or "euler", the thesis' (4.40)-(4.46) as printed
    (:mod:`~testbed.harness.references.euler_attitude`: upright there).
    """
    if isinstance(case, str):
        case = ellipse_case(case, include_excluded=include_excluded)
    if attitude not in ATTITUDE_CONSTRUCTIONS:
        raise TestbedError(f"ellipse_reference: attitude must be one of {ATTITUDE_CONSTRUCTIONS}, got {attitude!r}")
    params = params or QuadrotorParams()
    n = int(round(duration / dt))
    if n < 1 or abs(n * dt - duration) > 1e-9 * duration:
        raise TestbedError(f"ellipse_reference: duration {duration} s is not a multiple of dt {dt} s")
    t = np.linspace(0.0, duration, n + 1)
    flat = ellipse_flat_outputs(case, t, centre_height=centre_height)
    euler = None
    if attitude == "euler":
        keep = ("acceleration", "jerk", "yaw", "yaw_rate")
        euler = euler_to_state(t=t, params=params, **{k: flat[k] for k in keep})
    ref = Reference.from_flat_outputs(
        name=case.name,
        t=t,
        params=params,
        **flat,
        attitude=euler,
        metadata=dict(
            kind="ellipse",
            orientation=case.orientation,
            n=case.n,
            v_max=case.v_max,
            a_max=case.a_max,
            r_max=case.r_max,
            r_min=case.r_min,
            k=case.k,
            in_table=case.in_table,
            centre_height=centre_height,
            attitude=attitude,
        ),
    )
    if check:
        check_feasible(ref, params)
    return ref


def feasibility_table(
    *, params: QuadrotorParams | None = None, dt: float = 0.002, duration: float = DURATION
) -> list[tuple[EllipseCase, FeasibilityReport]]:
    """(case, FeasibilityReport) for every case of Tables 4.3-4.4, excluded ones included.

    The ellipses are periodic with period 2π/k, so one period (or ``duration`` if shorter)
    is enough; ``dt`` [s] is the check's sampling step.
    """
    params = params or QuadrotorParams()
    out = []
    for case in ALL_ELLIPSE_CASES:
        period = 2 * np.pi / case.k
        span = min(duration, period)
        t = np.arange(0.0, span + dt, dt)
        ref = Reference.from_flat_outputs(name=case.name, t=t, params=params, **ellipse_flat_outputs(case, t))
        out.append((case, feasibility_report(ref, params)))
    return out


def main(argv: list[str] | None = None) -> int:
    """Print our feasibility check next to Table 4.3/4.4's marks."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.parse_args(argv)
    rows = feasibility_table()
    disagree = 0
    print(
        f"{'case':26s} {'table':6s} {'ours':6s} {'u_min':>6s} {'u_max':>6s} {'|Ω|max':>7s} "
        f"{'min z':>6s}  first violation"
    )
    for case, rep in rows:
        min_z = case.lowest_z()
        table = "ok" if case.in_table else "x"
        ours = "ok" if rep.ok else "x"
        flag = "" if table == ours else "  <-- disagrees"
        disagree += bool(flag)
        print(
            f"{case.name:26s} {table:6s} {ours:6s} {rep.min_thrust:6.2f} {rep.max_thrust:6.2f} "
            f"{rep.max_body_rate:7.2f} {min_z:6.2f}  {rep.first_violation}{flag}"
        )
    print(f"{len(rows)} cases, {len(ELLIPSE_CASES)} in the tables, {disagree} disagreements")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
