"""Generator of the RACE tracks (run once; the results ship as data files). See :mod:`.race`.

Three steps, each with one job:

1. **Path** (geometry). Piecewise polynomials of degree 2m-1 through start -> gates x laps ->
   start that minimise ``∫ |p^(m)|² dσ`` for given passage "times" σ_i, at rest at both ends
   (derivatives 1..m-1 zero), solved as one linear KKT system per axis (Mellinger & Kumar
   2011; Richter, Bry & Roy 2016). m = 5 by default (minimum crackle, degree 9): one order
   smoother than minimum snap (m = 4, degree 7) and at rest up to snap at both ends, so the
   reference is exactly hover at its start and end. Continuity of derivatives 1..m-1 is
   imposed; the optimum is C(2m-2) (C8) at the gates by itself (C7 where a derivative is
   fixed). The gates are passed level (vertical velocity zero, ``level_gates``): without it the
   vertical swings between gates 1-2-3 and 6-7 dip the path to ~0.9 m above the floor. The
   relative segment durations minimise the scale-free cost ``J(T) (ΣT)^(2m-1)`` (the same
   optimum as Richter et al.'s ``J + ρ ΣT`` for any ρ), which spreads time where the path
   must turn (e.g. the split-S between gates 4 and 5).

2. **Speed profile** (timing) σ̇ = λ(σ): a time-optimal path parametrisation (TOPP, phase
   plane ``x = σ̇²``, forward/backward integration; Bobrow et al. 1985, Pham 2014) along the
   fixed path under the speed cap ``|v| <= V_target`` and the collective thrust
   ``|a + g e3| <= 0.85 * 4 u_max / m``; smoothed by a minimum filter then repeated moving
   averages of the same total width (the result is C5 and never above its caps); fitted by a
   least-squares quintic B-spline, so jerk and snap stay continuous. The full reference
   (flatness, heading included) is then checked against the body-rate bound (0.9 x
   body_rate_max), the rotor range (3 % margin) and the thrust limit; where a sample violates
   one, the cap on λ around it is lowered by the violation factor (at most 10 % per pass) and
   the profile recomputed, until nothing is violated. The binding limit in practice is the
   rotors' small yaw-torque authority (c_q/c_t = 1.6 cm): keeping the ZYX heading in banked
   turns needs ``α_z ≈ α_y tan φ``. Time derivatives by the chain rule: ``σ̈ = λλ'``,
   ``σ⃛ = λ(λ'² + λλ'')``, ``σ⁗ = λ(λ'³ + 4λλ'λ'' + λ²λ''')``; ``σ(t)`` is inverted to machine
   precision (Gauss-Legendre + Newton), so that the stored derivatives are consistent.

3. **Heading** along the horizontal velocity: ``atan2(v_y, v_x)`` unwrapped, fitted by a
   penalised quintic B-spline weighted by the horizontal speed (weight 0 below 0.3 m/s) with
   ψ̇ = ψ̈ = 0 at both ends. At rest and where the horizontal velocity reverses (the split-S)
   the heading turns smoothly instead of jumping.

Scale: the smallest plan-view scale, a multiple of ``scale_step`` >= 1, whose profile reaches
the target peak speed (within ``speed_tolerance``), searched on one lap and confirmed on the
final number of laps (the whole number whose duration is closest to ``target_duration``).
"""

from __future__ import annotations

import argparse
import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy

from testbed.core import TestbedError
from testbed.core.quadrotor_params import QuadrotorParams
from testbed.harness.references.race import (
    CSV_COLUMNS,
    DATA_DIR,
    GATES_PUBLISHED,
    LIFT,
    RACE_NAMES,
    START_PUBLISHED,
    TARGET_SPEEDS,
    layout,
    load_reference_file,
)
from testbed.harness.references.race_path import Geometry, RaceGenParams, make_geometry, waypoints
from testbed.harness.references.race_speed import (
    Timing,
    _timing,
    limit_factors,
    sample_trajectory,
    speed_profile,
)
from testbed.harness.references.reference import feasibility_report

log = logging.getLogger(__name__)

_FLAT = ("position", "velocity", "acceleration", "jerk", "snap")


# --- generation -------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class RaceTrack:
    """A generated track: flat outputs on the file grid (N,) and the sidecar metadata."""

    name: str
    t: np.ndarray
    flat: dict[str, np.ndarray]
    metadata: dict[str, Any] = field(default_factory=dict)


def _plan(
    scale: float, laps: int, *, v_target: float, params: QuadrotorParams, gen: RaceGenParams
) -> tuple[Geometry, Timing, dict]:
    geo = make_geometry(waypoints(scale, laps), v_target=v_target, gen=gen)
    timing, info = speed_profile(geo, v_cap=v_target, params=params, gen=gen)
    return geo, timing, info


def generate_race(name: str, *, params: QuadrotorParams | None = None, gen: RaceGenParams | None = None) -> RaceTrack:
    """Generate one track (see module doc); logs its progress at INFO level."""
    if name not in TARGET_SPEEDS:
        raise TestbedError(f"unknown race {name!r}; known: {', '.join(RACE_NAMES)}")
    params = params or QuadrotorParams()
    gen = gen or RaceGenParams()
    target = TARGET_SPEEDS[name]

    def reached(info: dict) -> bool:
        return info["speed"] >= target * (1 - gen.speed_tolerance)

    def attempt(scale: float) -> bool:
        info = _plan(scale, 1, v_target=target, params=params, gen=gen)[2]
        log.info(
            "%s: scale %.2f -> peak %.2f m/s, mean %.2f m/s (target %.1f)",
            name,
            scale,
            info["speed"],
            info["mean_speed"],
            target,
        )
        return reached(info)

    # Smallest scale on the scale_step grid (>= 1) that reaches the target: coarse, then fine.
    coarse = 4 * gen.scale_step
    scale, last_fail, found = 1.0, None, None
    while scale <= gen.scale_max + 1e-9:
        if attempt(scale):
            found = scale
            break
        last_fail, scale = scale, round(scale + coarse, 6)
    if found is not None and last_fail is not None:
        s = round(last_fail + gen.scale_step, 6)
        while s < found - 1e-9:
            if attempt(s):
                found = s
                break
            s = round(s + gen.scale_step, 6)
    scale = found if found is not None else gen.scale_max

    # Final plan with whole laps; the profile of several laps can differ from the one-lap plan
    # of the search, so if it misses the target go on to the next scale.
    while True:
        d1 = _plan(scale, 1, v_target=target, params=params, gen=gen)[1].duration
        d2 = _plan(scale, 2, v_target=target, params=params, gen=gen)[1].duration
        lap = d2 - d1
        laps = max(1, int(round(1 + (gen.target_duration - d1) / lap)))
        geo, timing, info = _plan(scale, laps, v_target=target, params=params, gen=gen)
        timing = _timing(geo, timing.lam, dt=gen.dt_file)
        t, flat, sig = sample_trajectory(geo, timing, dt=gen.dt_file, gen=gen)
        factors, peaks = limit_factors(flat, t, v_cap=target, params=params, gen=gen)
        reached_target = reached(peaks)
        log.info(
            "%s: final plan, scale %.2f, %d lap(s): peak %.2f m/s, mean %.2f m/s",
            name,
            scale,
            laps,
            peaks["speed"],
            peaks["mean_speed"],
        )
        if reached_target or scale >= gen.scale_max - 1e-9:
            break
        scale = round(scale + gen.scale_step, 6)
    if not reached_target:
        log.warning(
            "%s: target %.1f m/s NOT reached up to scale %.2f: peak %.2f m/s, mean %.2f m/s",
            name,
            target,
            scale,
            peaks["speed"],
            peaks["mean_speed"],
        )
    gates, start = layout(scale)
    # Gate passage times: σ at the gate knots -> t.
    knot_sigma = geo.knots[1:-1]
    t_gates = np.interp(knot_sigma, geo.sigma, timing.t_of_sigma).reshape(laps, 7)
    vel_g = geo.spline(knot_sigma[:7], 1)
    dirs = vel_g / np.linalg.norm(vel_g, axis=1, keepdims=True)
    meta = dict(
        name=name,
        target_peak_speed=target,
        reached_target=bool(reached_target),
        peak_speed=peaks["speed"],
        mean_speed=peaks["mean_speed"],
        scale=scale,
        laps=laps,
        duration=float(t[-1]),
        gates=gates.tolist(),
        start=start.tolist(),
        gate_times=t_gates.tolist(),
        gate_directions_first_lap=dirs.tolist(),
        lap_time_estimate=lap,
        min_z=float(flat["position"][:, 2].min()),
        max_worst_factor=float(factors.max()),
        peaks=peaks,
        profile_iterations=info["iterations"],
        layout_source=(
            f"Foehn et al., Science Robotics 2021, 7 gates; +{LIFT:.1f} m in z; x, y scaled about the origin"
        ),
        gates_published=GATES_PUBLISHED.tolist(),
        start_published=START_PUBLISHED.tolist(),
        columns=list(CSV_COLUMNS),
        generation_parameters=asdict(gen),
        vehicle=dict(
            mass=params.mass,
            thrust_min=params.thrust_min,
            thrust_max=params.thrust_max,
            body_rate_max=params.body_rate_max,
        ),
    )
    return RaceTrack(name=name, t=t, flat=flat, metadata=meta)


def write_race(track: RaceTrack, *, directory: Path = DATA_DIR) -> tuple[Path, Path]:
    """Write ``<name>.csv`` (columns CSV_COLUMNS) and ``<name>.json`` into ``directory``."""
    import json

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    cols = [track.t]
    for name in _FLAT:
        cols += [track.flat[name][:, i] for i in range(3)]
    cols += [track.flat["yaw"], track.flat["yaw_rate"], track.flat["yaw_acc"]]
    csv = directory / f"{track.name}.csv"
    np.savetxt(csv, np.column_stack(cols), delimiter=",", fmt="%.17g", header=",".join(CSV_COLUMNS), comments="")
    side = directory / f"{track.name}.json"
    # the optimisers behind the track (scipy.optimize, scipy.interpolate) move its last digits
    # between versions: the sidecar says which made it
    made_with = {"numpy": np.__version__, "scipy": scipy.__version__}
    side.write_text(json.dumps({**track.metadata, "generated_with": made_with}, indent=1) + "\n")
    return csv, side


def main(argv: list[str] | None = None) -> int:
    """``python -m testbed.harness.references.race_generator --generate``: write data/race*.csv and .json."""
    parser = argparse.ArgumentParser(description="Generate the RACE1-3 reference files.")
    parser.add_argument("--generate", action="store_true", help="write data/race*.csv|json")
    parser.add_argument("--races", nargs="*", default=list(RACE_NAMES), choices=RACE_NAMES)
    parser.add_argument("--out", type=Path, default=DATA_DIR, help="output folder")
    args = parser.parse_args(argv)
    if not args.generate:
        parser.print_help()
        return 0
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    params = QuadrotorParams()
    gen = RaceGenParams()
    for name in args.races:
        track = generate_race(name, params=params, gen=gen)
        csv, side = write_race(track, directory=args.out)
        ref = load_reference_file(csv, params=params, check=False, name=name)
        rep = feasibility_report(ref, params)
        meta = dict(
            track.metadata,
            feasibility_at_2ms=dict(
                ok=rep.ok,
                max_thrust=rep.max_thrust,
                min_thrust=rep.min_thrust,
                max_body_rate=rep.max_body_rate,
                max_speed=rep.max_speed,
            ),
        )
        side.write_text(json.dumps(meta, indent=1) + "\n")
        m = track.metadata
        status = "reached" if m["reached_target"] else "NOT REACHED"
        print(
            f"{name}: scale {m['scale']:.2f}, {m['laps']} lap(s), {m['duration']:.2f} s, peak "
            f"{m['peak_speed']:.2f} m/s, mean {m['mean_speed']:.2f} m/s (target "
            f"{m['target_peak_speed']:.0f}: {status}), min z "
            f"{m['min_z']:.2f} m; {rep.summary()}"
        )
        print(f"  wrote {csv} and {side}")
        if not rep.ok:
            print(f"  WARNING: {name} is infeasible at 2 ms: {rep.first_violation}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
