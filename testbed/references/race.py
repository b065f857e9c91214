"""RACE1/2/3 (SPEC §8): a seven-gate track flown as a path smooth to snap, shipped as data files.

Layout: the seven gates of the public time-optimal-planning benchmark (Foehn et al., Science
Robotics 2021), in order, and the start hover point, all lifted by +2.0 m in z (a 1 m slung
load clears the floor). RACE2 and RACE3 fly the same layout scaled in plan view (x, y about
the origin; z unchanged) by the smallest scale (0.05 steps) at which the speed profile reaches
the target peak speed: 10 m/s (RACE1), 15 m/s (RACE2), 20 m/s (RACE3).

Path (design choice). The waypoints start -> gates x laps -> start are joined by one
piecewise polynomial through the gate centres, at rest at both ends. It is the exact
minimiser of ``∫ |p^(m)(t)|² dt`` for fixed passage times with ``m = min_derivative``:
for an interpolating spline of odd degree ``2m - 1`` with knots at the waypoints and the
``m - 1`` first derivatives fixed at both ends, that is a classical result (Holladay, de Boor),
so ``scipy.interpolate.make_interp_spline(k=2m-1, bc_type=...)`` solves the same KKT system
as the usual segment-wise QP, banded and well conditioned. The default m = 5 (minimum crackle,
degree 9, C8) is one order smoother than minimum snap (m = 4, degree 7, C6) and lets both ends
be at rest up to snap, so the reference is exactly hover at t = 0 and after the end;
``min_derivative=4`` gives classic minimum snap.

Speed profile (design choice). The segment times are allocated iteratively: each segment's
duration is multiplied by the factor by which its worst sample violates (or undershoots) the
binding limit among (i) the speed cap, (ii) the collective thrust ``m |a + g e3| <= 0.85 * 4 *
thrust_max`` (the factor is the exact time scaling that puts it on the limit), (iii) the
body-rate bound ``|Ω_i| <= 0.9 * body_rate_max`` (from flatness, heading included) and (iv) the
rotor-thrust range, until every segment sits on its binding limit (within 1 %); a last pass
only lengthens segments, so the result satisfies every limit. Straight segments thus reach
the speed cap; turns are thrust- or rate-limited.

Heading: along the horizontal velocity, ``atan2(v_y, v_x)`` (unwrapped), fitted by a
penalised quintic B-spline weighted by the horizontal speed (weight 0 below 0.3 m/s, 1 above
2 m/s), with ψ̇ = ψ̈ = 0 at both ends: at rest (start, end) and through the split-S between
gates 4 and 5, where the horizontal velocity reverses, the heading turns smoothly instead of
jumping. Its derivatives are analytic (of the spline).

Files: ``data/<race>.csv`` (columns :data:`CSV_COLUMNS`, 10 ms grid) and ``data/<race>.json``
(scale, peak speed reached, gates, generation parameters). :func:`load_race` resamples the flat
outputs onto a finer grid by Hermite interpolation of all stored derivatives (exact for the
polynomial pieces), builds the reference by flatness and checks its feasibility.
Generate with ``python -m testbed.references.race --generate``.
"""
from __future__ import annotations

import argparse
import functools
import json
import logging
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline

from testbed.core import TestbedError
from testbed.plants.quadrotor_params import GRAVITY, QuadrotorParams
from testbed.references.flatness import flat_to_state
from testbed.references.reference import Reference, check_feasible

log = logging.getLogger(__name__)

DATA_DIR = Path(__file__).resolve().parent / "data"
GATES_PUBLISHED = np.array([[-1.1, -1.6, 3.6], [9.2, 6.6, 1.0], [9.2, -4.0, 1.2],
                            [-4.5, -6.0, 3.5], [-4.5, -6.0, 0.8], [4.75, -0.9, 1.2],
                            [-2.8, 6.8, 1.2]])  # m, Foehn et al. 2021
START_PUBLISHED = np.array([-5.0, 4.5, 1.2])   # m
LIFT = 2.0                                     # m, added to z
TARGET_SPEEDS = {"race1": 10.0, "race2": 15.0, "race3": 20.0}  # m/s
RACE_NAMES = tuple(TARGET_SPEEDS)
CSV_COLUMNS = ("t", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "jx", "jy", "jz",
               "sx", "sy", "sz", "yaw", "yaw_rate", "yaw_acc")
_FLAT_GROUPS = (("position", ("x", "y", "z")), ("velocity", ("vx", "vy", "vz")),
                ("acceleration", ("ax", "ay", "az")), ("jerk", ("jx", "jy", "jz")),
                ("snap", ("sx", "sy", "sz")))


@dataclass(frozen=True)
class RaceGenParams:
    """Generator settings (recorded in each track's JSON sidecar).

    thrust_fraction: share of the maximum collective thrust 4 u_max the path may use [-].
    body_rate_fraction: share of body_rate_max the path may use [-] (margin for tracking).
    rotor_thrust_fraction: share of u_max any single rotor may use [-].
    target_duration: about this long, in whole laps [s]. min_derivative: m of ∫|p^(m)|².
    dt_design: sampling step of the limit checks while allocating times [s].
    dt_file: grid of the CSV file [s]. heading_*: the heading fit (see module doc).
    scale_step, scale_max: plan-view scale search [-]. speed_tolerance: relative.
    """

    thrust_fraction: float = 0.85
    body_rate_fraction: float = 0.9
    rotor_thrust_fraction: float = 0.97
    target_duration: float = 20.0
    min_derivative: int = 5
    dt_design: float = 0.01
    dt_file: float = 0.01
    heading_knot_spacing: float = 0.05
    heading_time_constant: float = 0.1
    heading_v_min: float = 0.3
    heading_v_full: float = 2.0
    scale_step: float = 0.05
    scale_max: float = 6.0
    speed_tolerance: float = 0.01
    max_iterations: int = 300


def layout(scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Gates (7, 3) and start (3,) [m], lifted +2 m and scaled by ``scale`` in x and y."""
    s = np.array([scale, scale, 1.0])
    lift = np.array([0.0, 0.0, LIFT])
    return GATES_PUBLISHED * s + lift, START_PUBLISHED * s + lift


def _waypoints(scale: float, laps: int) -> np.ndarray:
    gates, start = layout(scale)
    return np.vstack([start, np.tile(gates, (laps, 1)), start])


# --- path -------------------------------------------------------------------------------------
def min_derivative_path(waypoints: np.ndarray, durations: np.ndarray, *,
                        min_derivative: int = 5) -> BSpline:
    """The minimiser of ∫|p^(m)|² through ``waypoints`` (M, 3) with segment ``durations``
    (M-1,) [s], at rest (derivatives 1..m-1 zero) at both ends: a spline of degree 2m-1."""
    m = int(min_derivative)
    if m < 2:
        raise TestbedError(f"min_derivative must be >= 2, got {m}")
    knots = np.concatenate([[0.0], np.cumsum(durations)])
    rest = [(d, np.zeros(waypoints.shape[1])) for d in range(1, m)]
    return make_interp_spline(knots, waypoints, k=2 * m - 1, bc_type=(rest, rest))


def fit_heading(t: np.ndarray, velocity: np.ndarray, *,
                gen: RaceGenParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Heading along the horizontal velocity, smoothed: yaw, yaw_rate, yaw_acc, each (N,).

    ``t`` (N,) [s] uniform from 0, ``velocity`` (N, 3) [m/s]. Penalised quintic B-spline
    (third differences of the coefficients), weights from the horizontal speed, ψ̇ = ψ̈ = 0
    at both ends.
    """
    t = np.asarray(t, dtype=float)
    dt = float(t[1] - t[0])
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    w = np.clip((speed - gen.heading_v_min) / (gen.heading_v_full - gen.heading_v_min), 0, 1) ** 2
    valid = w > 0
    theta = np.arctan2(velocity[:, 1], velocity[:, 0])
    if valid.sum() < 2:
        return np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
    theta[valid] = np.unwrap(theta[valid])
    theta[~valid] = np.interp(t[~valid], t[valid], theta[valid])
    deg = 5
    n_int = max(int(math.ceil(t[-1] / gen.heading_knot_spacing)), 1)
    h = t[-1] / n_int
    knots = np.concatenate([[t[0]] * deg, np.linspace(t[0], t[-1], n_int + 1), [t[-1]] * deg])
    n_coef = n_int + deg
    basis = BSpline.design_matrix(t, knots, deg).toarray()
    diff3 = np.diff(np.eye(n_coef), 3, axis=0)
    lam = gen.heading_time_constant ** 6 / (h ** 5 * dt)
    lhs = basis.T @ (w[:, None] * basis) + lam * diff3.T @ diff3
    rhs = basis.T @ (w * theta)
    unit = BSpline(knots, np.eye(n_coef), deg)
    cons = np.vstack([unit.derivative(d)(x) for d in (1, 2) for x in (t[0], t[-1])])
    kkt = np.block([[lhs, cons.T], [cons, np.zeros((cons.shape[0], cons.shape[0]))]])
    sol = np.linalg.solve(kkt, np.concatenate([rhs, np.zeros(cons.shape[0])]))
    spl = BSpline(knots, sol[:n_coef], deg)
    return spl(t), spl(t, 1), spl(t, 2)


@dataclass(frozen=True, eq=False)
class _Sampled:
    """A candidate trajectory sampled on a uniform grid (internal)."""

    t: np.ndarray
    knots: np.ndarray
    flat: dict[str, np.ndarray]


def _sample(waypoints: np.ndarray, durations: np.ndarray, *, dt: float,
            gen: RaceGenParams) -> _Sampled:
    spline = min_derivative_path(waypoints, durations, min_derivative=gen.min_derivative)
    total = float(np.sum(durations))
    n = int(math.ceil(total / dt - 1e-9))
    t = np.linspace(0.0, total, n + 1)
    flat = {name: spline(t, d) for d, (name, _) in enumerate(_FLAT_GROUPS)}
    for name in ("velocity", "acceleration", "jerk", "snap"):
        flat[name][[0, -1]] = 0.0  # exactly at rest at both ends (rounding only)
    flat["yaw"], flat["yaw_rate"], flat["yaw_acc"] = fit_heading(t, flat["velocity"], gen=gen)
    return _Sampled(t=t, knots=np.concatenate([[0.0], np.cumsum(durations)]), flat=flat)


def _limit_factors(s: _Sampled, *, v_cap: float, params: QuadrotorParams,
                   gen: RaceGenParams) -> tuple[np.ndarray, dict[str, float]]:
    """Per sample: the time-scaling factor that puts its worst limit exactly on the bound
    (> 1: too fast). Returns factors (N,) and peak values."""
    f = s.flat
    a = f["acceleration"]
    c_lim = gen.thrust_fraction * 4 * params.thrust_max / params.mass
    # |a/λ² + g e3| <= c_lim  <=>  |a|² μ² + 2 a_z g μ + g² - c_lim² <= 0,  μ = 1/λ²
    aa = np.sum(a * a, axis=1)
    disc = (a[:, 2] * GRAVITY) ** 2 - aa * (GRAVITY ** 2 - c_lim ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = (-a[:, 2] * GRAVITY + np.sqrt(disc)) / aa
        r_thrust = np.where(aa > 1e-12, 1.0 / np.sqrt(mu), 0.0)
    speed = np.linalg.norm(f["velocity"], axis=1)
    r_speed = speed / v_cap
    fs = flat_to_state(acceleration=a, jerk=f["jerk"], snap=f["snap"], yaw=f["yaw"],
                       yaw_rate=f["yaw_rate"], yaw_acc=f["yaw_acc"], params=params, times=s.t)
    rate = np.abs(fs.body_rate).max(axis=1)
    r_rate = rate / (gen.body_rate_fraction * params.body_rate_max)
    hover = params.hover_thrust
    u_hi = gen.rotor_thrust_fraction * params.thrust_max
    u_lo = params.thrust_min + (1 - gen.rotor_thrust_fraction) * params.thrust_max
    r_rotor_hi = np.sqrt(np.maximum(fs.thrust.max(axis=1) - hover, 0) / (u_hi - hover))
    r_rotor_lo = np.sqrt(np.maximum(hover - fs.thrust.min(axis=1), 0) / (hover - u_lo))
    factors = np.maximum.reduce([r_speed, r_thrust, r_rate, r_rotor_hi, r_rotor_lo])
    peaks = dict(speed=float(speed.max()), collective_acc=float(fs.collective_acc.max()),
                 body_rate=float(rate.max()), thrust_max=float(fs.thrust.max()),
                 thrust_min=float(fs.thrust.min()))
    return factors, peaks


def _segment_max(s: _Sampled, values: np.ndarray) -> np.ndarray:
    seg = np.clip(np.searchsorted(s.knots, s.t, side="right") - 1, 0, s.knots.size - 2)
    out = np.zeros(s.knots.size - 1)
    np.maximum.at(out, seg, values)
    return out


def allocate_times(waypoints: np.ndarray, *, v_cap: float, params: QuadrotorParams,
                   gen: RaceGenParams,
                   durations: np.ndarray | None = None) -> tuple[np.ndarray, _Sampled, dict]:
    """Segment durations (M-1,) [s] that put every segment on its binding limit."""
    dist = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    T = np.maximum(dist / (0.5 * v_cap), 0.3) if durations is None else np.array(durations)
    converged = False
    for it in range(gen.max_iterations):
        s = _sample(waypoints, T, dt=gen.dt_design, gen=gen)
        factors, _ = _limit_factors(s, v_cap=v_cap, params=params, gen=gen)
        seg = _segment_max(s, factors)
        if np.all(np.abs(seg - 1) < gen.speed_tolerance):
            converged = True
            break
        T = T * np.clip(seg, 0.8, 1.25) ** 0.5
    iterations = it + 1
    # Last pass: only lengthen, until every sample satisfies every limit.
    for _ in range(100):
        s = _sample(waypoints, T, dt=gen.dt_design, gen=gen)
        factors, peaks = _limit_factors(s, v_cap=v_cap, params=params, gen=gen)
        seg = _segment_max(s, factors)
        if seg.max() <= 1.0:
            break
        T = T * np.maximum(seg, 1.0) ** 1.0 * np.where(seg > 1.0, 1.002, 1.0)
    else:
        raise TestbedError("race time allocation: could not satisfy the limits")
    info = dict(iterations=iterations, converged=converged, **peaks)
    return T, s, info


# --- generation -------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class RaceTrack:
    """A generated track: flat outputs on the file grid and the sidecar metadata."""

    name: str
    t: np.ndarray
    flat: dict[str, np.ndarray]
    metadata: dict[str, Any]


def _round_to_grid(T: np.ndarray, dt: float) -> np.ndarray:
    total = float(T.sum())
    return T * (math.ceil(total / dt - 1e-9) * dt / total)


def generate_race(name: str, *, params: QuadrotorParams | None = None,
                  gen: RaceGenParams | None = None) -> RaceTrack:
    """Generate one track (see module doc). Takes some seconds to a minute."""
    if name not in TARGET_SPEEDS:
        raise TestbedError(f"unknown race {name!r}; known: {', '.join(RACE_NAMES)}")
    params = params or QuadrotorParams()
    gen = gen or RaceGenParams()
    target = TARGET_SPEEDS[name]

    def peak(scale: float, laps: int = 1) -> tuple[float, np.ndarray, _Sampled, dict]:
        wp = _waypoints(scale, laps)
        T, s, info = allocate_times(wp, v_cap=target, params=params, gen=gen)
        return info["speed"], T, s, info

    # Smallest scale (multiple of scale_step, >= 1) whose profile reaches the target.
    reached_at = None
    scale = 1.0
    coarse = 4 * gen.scale_step
    last_fail = None
    while scale <= gen.scale_max + 1e-9:
        v, *_ = peak(scale)
        log.info("%s: scale %.2f -> peak %.2f m/s", name, scale, v)
        if v >= target * (1 - gen.speed_tolerance):
            reached_at = scale
            break
        last_fail = scale
        scale = round(scale + coarse, 6)
    if reached_at is not None and last_fail is not None:
        s_try = round(last_fail + gen.scale_step, 6)
        while s_try < reached_at - 1e-9:
            v, *_ = peak(s_try)
            log.info("%s: scale %.2f -> peak %.2f m/s", name, s_try, v)
            if v >= target * (1 - gen.speed_tolerance):
                reached_at = s_try
                break
            s_try = round(s_try + gen.scale_step, 6)
    if reached_at is None:
        scale = gen.scale_max
        log.warning("%s: target %.1f m/s not reached up to scale %.2f", name, target, scale)
    else:
        scale = reached_at

    # Number of laps closest to the target duration.
    T1 = peak(scale, 1)[1]
    T2 = peak(scale, 2)[1]
    lap = float(T2.sum() - T1.sum())
    laps = max(1, int(round(1 + (gen.target_duration - T1.sum()) / lap)))
    wp = _waypoints(scale, laps)
    T, _, info = allocate_times(wp, v_cap=target, params=params, gen=gen)
    T = _round_to_grid(T, gen.dt_file)
    s = _sample(wp, T, dt=gen.dt_file, gen=gen)
    _, info_file = _limit_factors(s, v_cap=target, params=params, gen=gen)
    reached = info_file["speed"]
    gates, start = layout(scale)
    knot_t = np.concatenate([[0.0], np.cumsum(T)])
    gate_times = knot_t[1:-1].reshape(laps, 7)
    vel = s.flat["velocity"]
    first_dirs = np.array([vel[int(round(tt / gen.dt_file))] for tt in gate_times[0]])
    first_dirs /= np.linalg.norm(first_dirs, axis=1, keepdims=True)
    reached_target = reached >= target * (1 - gen.speed_tolerance)
    if not reached_target:
        log.warning("%s: target peak speed %.1f m/s not reached; reached %.2f m/s",
                    name, target, reached)
    meta = dict(
        name=name, target_peak_speed=target, reached_target=bool(reached_target),
        peak_speed=reached, scale=scale, laps=laps, duration=float(s.t[-1]),
        gates=gates.tolist(), start=start.tolist(), gate_times=gate_times.tolist(),
        gate_directions_first_lap=first_dirs.tolist(), segment_durations=T.tolist(),
        lap_time_estimate=lap, min_z=float(s.flat["position"][:, 2].min()),
        peaks=info_file, allocation=dict(iterations=info["iterations"],
                                         converged=info["converged"]),
        layout_source="Foehn et al., Science Robotics 2021 (7 gates), +2.0 m in z, "
                      "x and y scaled about the origin",
        generation_parameters=asdict(gen), vehicle=dict(mass=params.mass,
                                                        thrust_max=params.thrust_max,
                                                        body_rate_max=params.body_rate_max))
    return RaceTrack(name=name, t=s.t, flat=s.flat, metadata=meta)


def write_race(track: RaceTrack, *, directory: Path = DATA_DIR) -> tuple[Path, Path]:
    """Write ``<name>.csv`` and ``<name>.json`` into ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    cols = [track.t]
    for name, names in _FLAT_GROUPS:
        cols += [track.flat[name][:, i] for i in range(3)]
    cols += [track.flat["yaw"], track.flat["yaw_rate"], track.flat["yaw_acc"]]
    csv = directory / f"{track.name}.csv"
    np.savetxt(csv, np.column_stack(cols), delimiter=",", fmt="%.10g",
               header=",".join(CSV_COLUMNS), comments="")
    side = directory / f"{track.name}.json"
    side.write_text(json.dumps(track.metadata, indent=1) + "\n")
    return csv, side


# --- loading ------------------------------------------------------------------------------------
def hermite_resample(t: np.ndarray, derivatives: list[np.ndarray],
                     t_new: np.ndarray) -> list[np.ndarray]:
    """Two-point Hermite interpolation of K stored derivatives (each (N,) or (N, d)) on the
    grid ``t`` (N,), evaluated with its first K derivatives at ``t_new`` (M,).

    Degree 2K-1 per interval: exact for polynomial pieces of that degree.
    """
    K = len(derivatives)
    t = np.asarray(t, dtype=float)
    t_new = np.clip(np.asarray(t_new, dtype=float), t[0], t[-1])
    i = np.clip(np.searchsorted(t, t_new, side="right") - 1, 0, t.size - 2)
    h = t[i + 1] - t[i]
    tau = (t_new - t[i]) / h
    deg = 2 * K - 1
    # Monomial coefficients of the 2K basis functions on [0, 1].
    powers = np.arange(deg + 1)
    rows = []
    for x in (0.0, 1.0):
        for d in range(K):
            coef = np.array([math.perm(p, d) * (x ** (p - d) if p >= d else 0.0) for p in powers])
            rows.append(coef)
    basis_coef = np.linalg.inv(np.array(rows))  # columns: basis functions
    out = []
    for d in range(K):
        # d-th derivative of tau^p: perm(p, d) tau^(p-d)
        tp = np.stack([math.perm(p, d) * tau ** max(p - d, 0) if p >= d else np.zeros_like(tau)
                       for p in powers], axis=1)
        phi = tp @ basis_coef  # (M, 2K) values of the basis functions' d-th derivative
        acc = 0.0
        for side, idx in ((0, i), (1, i + 1)):
            for k in range(K):
                val = derivatives[k][idx]
                scale = (h ** k / h ** d)
                wgt = phi[:, side * K + k] * scale
                acc = acc + (wgt[:, None] * val if val.ndim == 2 else wgt * val)
        out.append(acc)
    return out


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    path = Path(path)
    if not path.is_file():
        raise TestbedError(f"reference file {path} does not exist; generate the race files with "
                           f"`python -m testbed.references.race --generate`")
    with path.open() as fh:
        header = [h.strip() for h in fh.readline().strip().lstrip("#").split(",")]
    missing = [c for c in CSV_COLUMNS if c not in header]
    if missing:
        raise TestbedError(f"reference file {path} lacks the column(s) {', '.join(missing)}; "
                           f"expected columns: {', '.join(CSV_COLUMNS)}")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if data.shape[1] != len(header):
        raise TestbedError(f"reference file {path}: {data.shape[1]} values per row but "
                           f"{len(header)} column names")
    if data.shape[0] < 2 or not np.all(np.isfinite(data)):
        raise TestbedError(f"reference file {path}: needs >= 2 rows of finite numbers")
    return {name: data[:, header.index(name)] for name in CSV_COLUMNS}


def load_reference_file(path: Path | str, *, params: QuadrotorParams | None = None,
                        dt: float = 0.002, check: bool = True, name: str | None = None,
                        metadata: dict[str, Any] | None = None) -> Reference:
    """Load a flat-output CSV (columns :data:`CSV_COLUMNS`) into a :class:`Reference`.

    The flat outputs are resampled to the step ``dt`` [s] (Hermite, using every stored
    derivative); ``check`` runs :func:`check_feasible`.
    """
    path = Path(path)
    params = params or QuadrotorParams()
    cols = _read_csv(path)
    t = cols["t"]
    if np.any(np.diff(t) <= 0):
        raise TestbedError(f"reference file {path}: column t must be strictly increasing")
    n = int(round((t[-1] - t[0]) / dt))
    t_new = t[0] + dt * np.arange(n + 1)
    t_new[-1] = min(t_new[-1], t[-1])
    pos = [np.column_stack([cols[c] for c in names]) for _, names in _FLAT_GROUPS]
    position, velocity, acceleration, jerk, snap = hermite_resample(t, pos, t_new)
    yaw, yaw_rate, yaw_acc = hermite_resample(
        t, [cols["yaw"], cols["yaw_rate"], cols["yaw_acc"]], t_new)
    ref = Reference.from_flat_outputs(
        name=name or path.stem, t=t_new, position=position, velocity=velocity,
        acceleration=acceleration, jerk=jerk, snap=snap, yaw=yaw, yaw_rate=yaw_rate,
        yaw_acc=yaw_acc, params=params, metadata=dict(metadata or {}, source=str(path)))
    if check:
        check_feasible(ref, params)
    return ref


def _check_name(name: str) -> str:
    key = name.lower()
    if key not in TARGET_SPEEDS:
        raise TestbedError(f"unknown race {name!r}; known races: {', '.join(RACE_NAMES)}")
    return key


@functools.lru_cache(maxsize=8)
def race_metadata(name: str) -> dict[str, Any]:
    """The JSON sidecar of a shipped race (scale, peak speed, gates, parameters)."""
    key = _check_name(name)
    path = DATA_DIR / f"{key}.json"
    if not path.is_file():
        raise TestbedError(f"race sidecar {path} does not exist; generate the race files with "
                           f"`python -m testbed.references.race --generate`")
    return json.loads(path.read_text())


def race_gates(name: str) -> np.ndarray:
    """Gate centres of a race in flying order, scaled and lifted: shape (7, 3) [m]."""
    gates = np.array(race_metadata(name)["gates"], dtype=float)
    gates.setflags(write=False)
    return gates


def race_gate_directions(name: str) -> np.ndarray:
    """Unit flight direction through each gate on the first lap, shape (7, 3): a gate's
    opening can be drawn normal to it."""
    return np.array(race_metadata(name)["gate_directions_first_lap"], dtype=float)


@functools.lru_cache(maxsize=8)
def _load_race_cached(key: str, params: QuadrotorParams, dt: float) -> Reference:
    meta = race_metadata(key)
    return load_reference_file(DATA_DIR / f"{key}.csv", params=params, dt=dt, check=True,
                               name=key, metadata=dict(meta, kind="race"))


def load_race(name: str, *, params: QuadrotorParams | None = None,
              dt: float = 0.002) -> Reference:
    """The shipped race ``name`` ("race1".."race3") as a feasibility-checked Reference."""
    return _load_race_cached(_check_name(name), params or QuadrotorParams(), float(dt))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Generate the RACE1-3 reference files.")
    parser.add_argument("--generate", action="store_true", help="write data/race*.csv|json")
    parser.add_argument("--races", nargs="*", default=list(RACE_NAMES))
    parser.add_argument("--out", type=Path, default=DATA_DIR)
    args = parser.parse_args(argv)
    if not args.generate:
        parser.print_help()
        return 0
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    params = QuadrotorParams()
    for name in args.races:
        track = generate_race(name, params=params)
        csv, side = write_race(track, directory=args.out)
        m = track.metadata
        ref = load_reference_file(csv, params=params, check=False, name=name)
        from testbed.references.reference import feasibility_report
        rep = feasibility_report(ref, params)
        status = "reached" if m["reached_target"] else "NOT REACHED"
        print(f"{name}: scale {m['scale']:.2f}, {m['laps']} laps, {m['duration']:.2f} s, peak "
              f"{m['peak_speed']:.2f} m/s (target {m['target_peak_speed']:.0f}: {status}), "
              f"min z {m['min_z']:.2f} m; {rep.summary()}")
        print(f"  wrote {csv} and {side}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
