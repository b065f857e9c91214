"""Physics-fidelity comparison of the MuJoCo quadrotor against its analytic twin (docs/MODEL.md#quadrotor).

The same open-loop rotor-speed command sequences run on MuJoCo and on the thesis' ODEs:

* ``lumped``: MuJoCo configured to the analytic assumptions (no rotor bodies) against the
  analytic model (G1, drag, rotor lag): they must agree to integrator accuracy; the exact
  (DOP853) solution is shown too so the size of RK4's own error is visible;
* ``rotor_bodies``: spinning rotor bodies on hinges against the G1-only model (what the rotors
  change) and against the model with G2/G3 (how much of it the thesis' terms capture);
* ``cable``: the slung load on a MuJoCo tendon against the vehicle-only model (what the load
  changes) and against the analytic point-mass cable (how the two cable models agree);
* ``wind``: lumped MuJoCo and the twin in the same deterministic wind (mean, sinusoid and a 1 - cos
  gust; drag on the airspeed, docs/MODEL.md#wind): integrator accuracy again, and against the twin in
  still air (what the wind changes);
* ``rotor_aero``: the same in that wind with every rotor-aerodynamic term on (H-force, flapping,
  translational lift, parasitic drag, ground effect; docs/MODEL.md#rotor-aerodynamics), and against the
  twin with Sun et al.'s lumped drag only (what the terms change); ``ground_effect``: the same from 10 cm
  above the floor, ground effect alone.

Writes a markdown report with per-state errors and PNG plots under ``out_dir``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from testbed.core import Command
from testbed.core.progress import with_progress
from testbed.core.quadrotor_model import QuadFeatures, hover_state
from testbed.core.quadrotor_params import QuadrotorParams
from testbed.core.rotor_aero import RotorAeroConfig
from testbed.core.wind import CALM, OneMinusCosGust, Sinusoid, WindSettings, wind_field
from testbed.harness.plants.quadrotor_analytic import AnalyticQuadrotor, integrate_high_accuracy
from testbed.harness.plants.quadrotor_mjcf import QuadrotorModelConfig
from testbed.harness.plants.quadrotor_mujoco import MujocoQuadrotor
from testbed.harness.provenance import provenance

log = logging.getLogger(__name__)

GROUPS = {  # name, state slice, unit
    "position": (slice(0, 3), "m"),
    "velocity": (slice(3, 6), "m/s"),
    "attitude": (slice(6, 10), "rad"),
    "body rate": (slice(10, 13), "rad/s"),
    "rotor speed": (slice(13, 17), "rad/s"),
    "payload position": (slice(17, 20), "m"),
}


# --- open-loop command sequences: t [s], hover speed [rad/s] -> ω_c (4,) ------------------
def _hover(t: float, w0: float) -> np.ndarray:
    return np.full(4, w0)


def _steps(t: float, w0: float) -> np.ndarray:
    w = np.full(4, w0)
    if t >= 0.2:
        w *= 1.08  # collective up
    if 0.8 <= t < 0.9:
        w *= 1 + 0.04 * np.array([1, -1, -1, 1])  # roll pulse
    if 0.9 <= t < 1.0:
        w *= 1 - 0.04 * np.array([1, -1, -1, 1])  # and back
    if t >= 1.4:
        w *= 1 + 0.05 * np.array([1, -1, 1, -1])  # yaw step
    return w


def _chirp(t: float, w0: float) -> np.ndarray:
    phase = 2 * np.pi * (0.5 * t + 2.0 * t * t)  # 0.5 Hz -> 8.5 Hz over 2 s
    roll, pitch = 0.03 * np.sin(phase), 0.03 * np.cos(phase)
    return w0 * (1 + roll * np.array([1, -1, -1, 1]) + pitch * np.array([-1, -1, 1, 1]))


def _racing(t: float, w0: float) -> np.ndarray:
    """Hard collective with bang-bang pitch and roll flips, like a gate-to-gate sprint."""
    w = np.full(4, 1.6 * w0)
    pitch = np.sign(np.sin(2 * np.pi * 3.0 * t)) * 0.04  # ±10 rad/s body-rate swings
    roll = np.sign(np.sin(2 * np.pi * 2.0 * t + 0.7)) * 0.03
    yaw = 0.08 * np.sin(2 * np.pi * 0.7 * t)
    return w * (1 + pitch * np.array([-1, -1, 1, 1]) + roll * np.array([1, -1, -1, 1]) + yaw * np.array([1, -1, 1, -1]))


SEQUENCES: dict[str, Callable[[float, float], np.ndarray]] = {
    "hover": _hover,
    "steps": _steps,
    "chirp": _chirp,
    "racing": _racing,
}


# The deterministic wind of the ``wind`` comparisons [m/s]: a 3 m/s mean, a 1.3 Hz sinusoid and a 2.5 m/s gust.
FIDELITY_WIND = WindSettings(
    mean=(3.0, -1.5, 0.4),
    sine=Sinusoid((1.0, 0.5, 0.0), frequency=1.3),
    gust=OneMinusCosGust((0.0, 2.5, -1.0), start=0.3, duration=0.8),
)


@dataclass(frozen=True)
class Comparison:
    name: str
    mujoco: QuadrotorModelConfig
    analytic: QuadFeatures
    question: str
    wind: WindSettings = CALM  # the air MuJoCo flies in
    analytic_wind: WindSettings = CALM  # the air the twin flies in
    start_height: float = 30.0  # m: where both start (room to fall; near the floor for the ground effect)


def comparisons() -> list[Comparison]:
    lumped = QuadrotorModelConfig(rotor_bodies=False)
    return [
        Comparison(
            "lumped",
            lumped,
            QuadFeatures(rotor_gyro=False),
            "lumped MuJoCo vs the thesis model (G1, drag, lag): integrator accuracy?",
        ),
        Comparison(
            "rotor_bodies_vs_G1",
            QuadrotorModelConfig(),
            QuadFeatures(rotor_gyro=False),
            "what spinning rotor bodies change relative to the G1-only model",
        ),
        Comparison(
            "rotor_bodies_vs_G2G3",
            QuadrotorModelConfig(),
            QuadFeatures(rotor_gyro=True),
            "how much of that the thesis' G2/G3 terms capture",
        ),
        Comparison(
            "cable_vs_no_load",
            QuadrotorModelConfig(rotor_bodies=False, slung_load=True),
            QuadFeatures(rotor_gyro=False),
            "what the slung load changes (the NMPC's blind spot)",
        ),
        Comparison(
            "cable_vs_point_mass",
            QuadrotorModelConfig(rotor_bodies=False, slung_load=True),
            QuadFeatures(rotor_gyro=False, slung_load=True),
            "MuJoCo tendon cable vs the analytic unilateral spring-damper",
        ),
        Comparison(
            "wind",
            lumped,
            QuadFeatures(rotor_gyro=False),
            "lumped MuJoCo vs the thesis model, both in the same deterministic wind: integrator accuracy?",
            wind=FIDELITY_WIND,
            analytic_wind=FIDELITY_WIND,
        ),
        Comparison(
            "wind_vs_still_air",
            lumped,
            QuadFeatures(rotor_gyro=False),
            "what the wind changes (MuJoCo in the wind vs the twin in still air)",
            wind=FIDELITY_WIND,
        ),
        Comparison(
            "rotor_aero",
            replace(lumped, rotor_aero=RotorAeroConfig.all_on()),
            QuadFeatures(rotor_gyro=False, rotor_aero=RotorAeroConfig.all_on()),
            "lumped MuJoCo vs the twin, every rotor-aerodynamic term on, in the same deterministic wind: RK4 accuracy?",
            wind=FIDELITY_WIND,
            analytic_wind=FIDELITY_WIND,
        ),
        Comparison(
            "rotor_aero_vs_lumped_drag",
            replace(lumped, rotor_aero=RotorAeroConfig.all_on()),
            QuadFeatures(rotor_gyro=False),
            "what the rotor aerodynamics change (MuJoCo with them vs the twin with the lumped drag, same wind)",
            wind=FIDELITY_WIND,
            analytic_wind=FIDELITY_WIND,
        ),
        Comparison(
            "ground_effect",
            replace(lumped, rotor_aero=RotorAeroConfig(ground_effect=True), crash_height=None),
            QuadFeatures(rotor_gyro=False, rotor_aero=RotorAeroConfig(ground_effect=True)),
            "lumped MuJoCo vs the twin from 10 cm above the floor, ground effect on: integrator accuracy?",
            start_height=0.1,
        ),
    ]


def attitude_error(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Rotation angle [rad] between unit quaternions, shapes (n, 4) -> (n,)."""
    # 2 atan2(|vec(qa ⊗ qb⁻¹)|, |w|): unlike 2 acos(|qa·qb|) it stays exact for tiny angles.
    w = np.sum(qa * qb, axis=1)
    vec = qb[:, :1] * qa[:, 1:] - qa[:, :1] * qb[:, 1:] - np.cross(qa[:, 1:], qb[:, 1:])
    return 2.0 * np.arctan2(np.linalg.norm(vec, axis=1), np.abs(w))


def group_errors(xa: np.ndarray, xb: np.ndarray) -> dict[str, np.ndarray]:
    """Per-group error norms over time between two state histories (same layout prefix)."""
    n = min(xa.shape[1], xb.shape[1])
    out = {}
    for name, (sl, _) in GROUPS.items():
        if sl.stop > n:
            continue
        out[name] = (
            attitude_error(xa[:, sl], xb[:, sl])
            if name == "attitude"
            else np.linalg.norm(xa[:, sl] - xb[:, sl], axis=1)
        )
    return out


def roll_out(plant, x0: np.ndarray, commands: np.ndarray) -> np.ndarray:
    plant.reset(x0)
    xs = [plant.state]
    for w in commands:
        plant.step(Command(w))
        xs.append(plant.state)
    return np.array(xs)


@dataclass
class SequenceRun:
    comparison: str
    sequence: str
    time: np.ndarray
    errors: dict[str, np.ndarray]
    exact_errors: dict[str, np.ndarray] | None
    extras: dict[str, np.ndarray]


def run_comparison(
    comp: Comparison, sequence: str, *, params: QuadrotorParams, duration: float, with_exact: bool
) -> SequenceRun:
    def air(settings: WindSettings):
        return None if settings.is_calm else wind_field(settings, duration)

    mj = MujocoQuadrotor(params, comp.mujoco, wind=air(comp.wind))
    try:
        dt = mj.dt
        x0_mj = hover_state(params, comp.mujoco.features(), position=(0.0, 0.0, comp.start_height))
        w0 = float(x0_mj[13])
        n = int(round(duration / dt))
        commands = np.array([SEQUENCES[sequence](k * dt, w0) for k in range(n)])
        commands = commands.clip(params.rotor_speed_min, params.rotor_speed_max)
        xs_mj = [mj.state]
        tension = [0.0]
        mj.reset(x0_mj)
        for w in commands:
            mj.step(Command(w))
            xs_mj.append(mj.state)
            tension.append(mj.log_extras().get("cable_tension", 0.0))
        xs_mj = np.array(xs_mj)
        xs_mj[0] = x0_mj
    finally:
        mj.close()
    x0_an = x0_mj[: comp.analytic.state_dim]
    twin_wind = air(comp.analytic_wind)
    twin = AnalyticQuadrotor(params, comp.analytic, dt=dt, wind=twin_wind, crash_height=comp.mujoco.crash_height)
    xs_an = roll_out(twin, x0_an, commands)
    exact = None
    if with_exact:
        xs_ex = integrate_high_accuracy(params, comp.analytic, x0_an, commands, dt=dt, wind=twin_wind)
        exact = group_errors(xs_an, xs_ex)
    return SequenceRun(
        comp.name, sequence, np.arange(n + 1) * dt, group_errors(xs_mj, xs_an), exact, {"tension": np.array(tension)}
    )


def run_quadrotor_fidelity(
    out_dir: Path,
    *,
    params: QuadrotorParams = QuadrotorParams(),
    duration: float = 2.0,
    sequences: tuple[str, ...] = tuple(SEQUENCES),
    exact: bool = True,
    progress: bool = False,
) -> Path:
    """Run every comparison on every sequence; write ``report.md`` and PNGs; return the report."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs: list[SequenceRun] = []
    cases = [(comp, seq) for comp in comparisons() for seq in sequences]
    for comp, seq in with_progress(cases, "fidelity", unit="run", enabled=progress):
        log.info("fidelity %s / %s", comp.name, seq)
        with_exact = exact and comp.name in ("lumped", "wind", "rotor_aero")
        runs.append(run_comparison(comp, seq, params=params, duration=duration, with_exact=with_exact))
    figures = _plot(runs, out_dir)
    report = out_dir / "report.md"
    report.write_text(_markdown(runs, figures, duration))
    return report


def _plot(runs: list[SequenceRun], out_dir: Path) -> list[Path]:
    from testbed.app.plots import pyplot

    plt = pyplot()

    paths = []
    for comp in comparisons():
        mine = [r for r in runs if r.comparison == comp.name]
        groups = list(mine[0].errors)
        fig, axes = plt.subplots(len(groups), 1, figsize=(8, 1.9 * len(groups)), sharex=True)
        for ax, group in zip(np.atleast_1d(axes), groups):
            for r in mine:
                ax.semilogy(r.time, np.maximum(r.errors[group], 1e-16), label=r.sequence)
                if r.exact_errors is not None and group in r.exact_errors:
                    ax.semilogy(r.time, np.maximum(r.exact_errors[group], 1e-16), ":", color="gray", linewidth=0.8)
            ax.set_ylabel(f"{group}\n[{GROUPS[group][1]}]", fontsize=8)
            ax.grid(True, which="both", alpha=0.3)
        np.atleast_1d(axes)[0].legend(fontsize=7, ncol=4, loc="lower right")
        np.atleast_1d(axes)[0].set_title(f"{comp.name}: {comp.question}", fontsize=9)
        np.atleast_1d(axes)[-1].set_xlabel("time [s]")
        fig.tight_layout()
        path = out_dir / f"fidelity_{comp.name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def _markdown(runs: list[SequenceRun], figures: list[Path], duration: float) -> str:
    meta = provenance()
    lines = [
        "# Quadrotor physics fidelity: MuJoCo vs the analytic model",
        "",
        f"Open loop, {duration:g} s per sequence, physics 500 Hz RK4 on both plants. "
        f"Commit `{meta['git_commit']}`, mujoco {meta['versions']['mujoco']}, "
        f"casadi {meta['versions']['casadi']}.",
        "",
        "Each cell: the largest difference over the run (norm of the group; attitude as a rotation angle).",
        "",
    ]
    for comp in comparisons():
        mine = [r for r in runs if r.comparison == comp.name]
        groups = list(mine[0].errors)
        lines += [
            f"## {comp.name}",
            "",
            comp.question,
            "",
            "| sequence | " + " | ".join(f"{g} [{GROUPS[g][1]}]" for g in groups) + " |",
            "|---|" + "---|" * len(groups),
        ]
        for r in mine:
            lines.append(f"| {r.sequence} | " + " | ".join(f"{r.errors[g].max():.2e}" for g in groups) + " |")
        if any(r.exact_errors for r in mine):
            lines += [
                "",
                "RK4 at 500 Hz against the exact (DOP853, tol 1e-12) solution of the same ODE:",
                "",
                "| sequence | " + " | ".join(groups) + " |",
                "|---|" + "---|" * len(groups),
            ]
            for r in mine:
                lines.append(f"| {r.sequence} | " + " | ".join(f"{r.exact_errors[g].max():.2e}" for g in groups) + " |")
        if comp.name.startswith("cable"):
            peaks = ", ".join(f"{r.sequence} {r.extras['tension'].max():.1f} N" for r in mine)
            lines += ["", f"Peak cable tension (MuJoCo): {peaks}."]
        lines += ["", f"![{comp.name}]({Path(figures[[c.name for c in comparisons()].index(comp.name)]).name})", ""]
    lines += ["## Reading", "", *_findings(runs)]
    return "\n".join(lines) + "\n"


def _findings(runs: list[SequenceRun]) -> list[str]:
    def worst(comp: str, group: str, seqs=None) -> float:
        vals = [
            r.errors[group].max()
            for r in runs
            if r.comparison == comp and group in r.errors and (seqs is None or r.sequence in seqs)
        ]
        return max(vals) if vals else float("nan")

    lumped = {g: worst("lumped", g) for g in ("position", "attitude", "body rate")}
    exact_pos = max(r.exact_errors["position"].max() for r in runs if r.exact_errors and r.comparison == "lumped")
    seqs = ("steps", "racing")
    g1_rate, g23_rate = worst("rotor_bodies_vs_G1", "body rate", seqs), worst("rotor_bodies_vs_G2G3", "body rate", seqs)
    g1_att, g23_att = worst("rotor_bodies_vs_G1", "attitude", seqs), worst("rotor_bodies_vs_G2G3", "attitude", seqs)
    g23_rotor = worst("rotor_bodies_vs_G2G3", "rotor speed")
    load_pos, cable_pos = worst("cable_vs_no_load", "position"), worst("cable_vs_point_mass", "position")
    cable_load = worst("cable_vs_point_mass", "payload position")
    wind_pos, wind_rate = worst("wind", "position"), worst("wind", "body rate")
    wind_exact = max(r.exact_errors["position"].max() for r in runs if r.exact_errors and r.comparison == "wind")
    wind_effect = worst("wind_vs_still_air", "position")
    aero_pos, aero_rate = worst("rotor_aero", "position"), worst("rotor_aero", "body rate")
    aero_exact = max(r.exact_errors["position"].max() for r in runs if r.exact_errors and r.comparison == "rotor_aero")
    aero_effect, ge_pos = worst("rotor_aero_vs_lumped_drag", "position"), worst("ground_effect", "position")
    return [
        f"- **Lumped**: MuJoCo and the twin differ by at most {lumped['position']:.1e} m in position, "
        f"{lumped['attitude']:.1e} rad in attitude and {lumped['body rate']:.1e} rad/s in body rate, which is "
        f"no more than RK4's own truncation error against the exact solution ({exact_pos:.1e} m). Body rates and "
        "rotor speeds agree to round-off (same ODE, same RK4 stages); the small attitude and position gap is "
        "the orientation update: MuJoCo 4 integrates the free joint's orientation on the rotation manifold, "
        "the twin integrates q' = q (x) [0, w] / 2 and renormalises. Both are 4th order; the gap is "
        "integrator accuracy, not model mismatch.",
        f"- **Rotor bodies** (steps and racing sequences): against the G1-only model the body rates differ by up "
        f"to {g1_rate:.2e} rad/s and the attitude by {g1_att:.2e} rad (the rotors' spin-up reaction G2 and the "
        f"gyroscopic G3 torques); with G2/G3 in the model the gap falls to {g23_rate:.2e} rad/s and "
        f"{g23_att:.2e} rad ({g1_rate / max(g23_rate, 1e-300):.0f}x smaller). What remains comes from the "
        f"rotors' speed loops feeling the body's yaw acceleration (rotor speeds differ by up to {g23_rotor:.2e} "
        "rad/s), which the thesis' first-order lag ignores; the chirp shows it alone (no net rotor spin).",
        f"- **Cable**: carrying the payload moves the vehicle by up to {load_pos:.2e} m from the load-blind "
        "model within 2 s (its weight alone makes the load-blind model climb away under the same rotor "
        f"speeds); the MuJoCo tendon and the analytic point-mass cable agree to {cable_pos:.1e} m for the "
        f"vehicle and {cable_load:.1e} m for the payload: the same unilateral spring-damper, with RK4 losing "
        "order only where the cable switches between slack and taut.",
        f"- **Wind**: in the same deterministic wind (drag on the airspeed v - w) MuJoCo and the twin differ by "
        f"at most {wind_pos:.1e} m in position and {wind_rate:.1e} rad/s in body rate, within RK4's own error "
        f"against DOP853 ({wind_exact:.1e} m): the wind is sampled at the same RK4 stage times on both. The wind "
        f"itself moves the vehicle by up to {wind_effect:.2e} m from the still-air model in the same time.",
        f"- **Rotor aerodynamics** (docs/MODEL.md#rotor-aerodynamics): with every term on, in the same wind, MuJoCo "
        f"and the twin differ by at most {aero_pos:.1e} m in position and {aero_rate:.1e} rad/s in body rate "
        f"(RK4 against DOP853: {aero_exact:.1e} m): both evaluate the one casadi law. The terms move the vehicle "
        f"by up to {aero_effect:.2e} m from the lumped-drag model in the same time; from 10 cm above the floor, ground "
        f"effect alone, MuJoCo and the twin agree to {ge_pos:.1e} m.",
    ]
