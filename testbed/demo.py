"""`make demo`: the main job.

Until the NMPC/INDI controllers land (issue 4) the demo shows the foundation: the fidelity
report of the MuJoCo quadrotor against its analytic model, and the PD controller carrying the
slung load on both plants, with a figure comparing them.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from controllers.registry import make_controller
from testbed.fidelity import run_quadrotor_fidelity
from testbed.runner import run_scenario
from testbed.scenarios import get_scenario


def _figure(results, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for label, r in results.items():
        t, x = r.series["time"], r.series["state"]
        axes[0].plot(t, np.linalg.norm(x[:, 0:3] - [0, 0, 2.0], axis=1), label=label)
        if "cable_tension" in r.series:
            axes[1].plot(t, r.series["cable_tension"], label=label)
    axes[0].set_ylabel("position error [m]")
    axes[1].set_ylabel("cable tension [N]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle("PD controller, hover with the 3 N slung load from a 1 m offset")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_demo(out: Path) -> int:
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    report = run_quadrotor_fidelity(out / "fidelity_quadrotor")
    print(f"fidelity report: {report}")
    scenario = get_scenario("hover_slung_load")
    results = {}
    for plant in ("mujoco", "analytic"):
        r = run_scenario(scenario, make_controller("pd", scenario), plant=plant, progress=True)
        r.save(out / f"hover_slung_load__pd__{plant}")
        results[plant] = r
    _figure(results, out / "hover_slung_load.png")
    print(f"{'plant':10s} {'status':10s} {'avg pos err [m]':>16s} {'RMSE [m]':>9s} {'RTF':>6s}")
    for plant, r in results.items():
        m = r.metrics
        print(f"{plant:10s} {r.status.value:10s} {m['avg_position_error']:16.4f} {m['position_rmse']:9.4f} "
              f"{m['real_time_factor']:6.1f}")
    print(f"figure: {out / 'hover_slung_load.png'}; demo took {time.perf_counter() - t0:.1f} s")
    return 0
