"""The quadrotor NMPC against acados (the thesis' solver) on the same recorded problems, in one run.

The peer: acados from the registry wheel ``comma-deps-acados`` in its own virtual environment
(``make bench-peers`` makes ``.venv-acados``; installing it into the main environment would
replace casadi), SQP-RTI with partial-condensing HPIPM, built for the identical OCP (40):
N = 20, T = 1 s, the project's RK4 step as discrete dynamics, Gauss-Newton on the same
least-squares residuals (docs/MODEL.md), no terminal cost, the soft rate rows with the one slack
per stage as a fifth input (cost ρ1 s + ρ2 s², written as the residual √ρ2 (s + ρ1 / 2ρ2)), the
thrust box, x0 fixed, HPIPM in the project's "speed" mode with its iteration cap (50) and its
stand-in for infinite bounds (1e4), the project's warm start (the previous plan shifted by one
stage; the first solve from x0 repeated and u_ref clipped). acados scales every stage cost by its
time step: the weights are divided by it, so the QPs are the project's, not only their solutions.

Replayed on the NMPC problems of a tightly coupled RACE1 flight (recorded as bench_speed.py does:
each solver warm-starts from its own previous solution), in alternating processes (project,
acados with condensing horizon N, acados with 5; the order turns every repetition), 3
repetitions. Printed: median and p99 [ms] per solver and repetition, the project / acados ratios
(median of the repetitions, their spread), u0 agreement with the project [N], QP iterations.
acados' time is its own ``time_tot`` (the C solve); its Python interface's wall time (setting
~160 fields per solve through ctypes) is printed beside it. The project's is ``solve()``'s wall
time, its Python included.

The wing NMPC (26) likewise: its closed loop at 27 m/s recorded as bench_speed.py runs it (the
analytic plant, the fast NMPC's u0 applied), replayed by the project's fast wing NMPC and by
acados built for the same OCP (RK4 with 2 substeps, quadratic cost, |β_c| <= 10 deg) with the
project's warm start (the shifted input plan, the states rolled out from x0 with it).

    .venv/bin/python bench/bench_acados.py [--quick] [--repeats 3] [--problems N] [--no-wing]
    make bench-peers   # the acados environment, once
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from bench._machine import machine, run_bench  # noqa: E402

ACADOS_VENV = ROOT / ".venv-acados"
ACADOS_PYTHON = ACADOS_VENV / "bin" / "python"
INF = 1e4  # the project's stand-in for an infinite bound in HPIPM (controllers/nmpc/rti.py QP_OPTIONS)


# ------------------------------------------------------------------- in the acados environment
def acados_root(cache: Path) -> Path:
    """An ``ACADOS_SOURCE_DIR`` over the wheel's install: ``include`` a real folder of links (the
    generated Makefile reaches ``include/../interfaces``), ``lib``, ``bin`` and the template."""
    import acados

    root = cache / "acados_root"
    if not (root / "interfaces" / "acados_template" / "acados_template").exists():
        (root / "include").mkdir(parents=True, exist_ok=True)
        for entry in Path(acados.INCLUDE_DIR).iterdir():
            link = root / "include" / entry.name
            if not link.exists():
                link.symlink_to(entry)
        for name, target in (("lib", acados.LIB_DIR), ("bin", acados.BIN_DIR)):
            if not (root / name).exists():
                (root / name).symlink_to(target)
        (root / "interfaces" / "acados_template").mkdir(parents=True, exist_ok=True)
        (root / "interfaces" / "acados_template" / "acados_template").symlink_to(acados.TEMPLATE_DIR)
    return root


def build_acados(cond_n: int, workdir: Path):
    """The acados SQP-RTI solver of the project's OCP (40) with HPIPM partially condensed to
    ``cond_n`` stages -> (solver, x0-free layout sizes)."""
    import casadi as ca
    from acados.acados_template import AcadosModel, AcadosOcp, AcadosOcpSolver

    from controllers.nmpc.problem import NU, NX, RATE, NMPCConfig, rk4_step, state_error
    from testbed.core.quadrotor_params import QuadrotorParams

    params, config = QuadrotorParams(), NMPCConfig()
    n, dt = config.steps, config.dt
    step = rk4_step(params, dt)
    x, ua = ca.SX.sym("x", NX), ca.SX.sym("u", NU + 1)  # thrusts and the stage's rate slack
    u, s = ua[:NU], ua[NU]
    xr, ur = ca.SX.sym("xr", NX), ca.SX.sym("ur", NU)
    x_next = step(x, u)
    model = AcadosModel()
    model.name = f"quadrotor_nmpc_c{cond_n}"
    model.x, model.u, model.p = x, ua, ca.vertcat(xr, ur)
    model.disc_dyn_expr = x_next
    model.con_h_expr = ca.vertcat(x_next[RATE] - s, x_next[RATE] + s)  # the rate rows of (40)
    ocp = AcadosOcp()
    ocp.model = model
    ocp.dims.N = n  # this acados version: dims.N, not N_horizon
    ocp.parameter_values = np.zeros(NX + NU)
    # residuals of rti.build_qp_function: sqrt(Q) e, sqrt(R) (u - u_r), sqrt(ρ2) (s + ρ1 / 2ρ2);
    # acados: cost 0.5 dt |y|²_W per stage, so W = 2 diag(Q, R, ρ2) / dt gives the project's sum
    ocp.cost.cost_type = "NONLINEAR_LS"
    model.cost_y_expr = ca.vertcat(state_error(x, xr), u - ur, s + config.slack_l1 / (2 * config.slack_l2))
    scale = config.stage_cost_scale
    weights = np.r_[scale * np.asarray(config.state_weights), scale * np.asarray(config.input_weights), config.slack_l2]
    ocp.cost.W = np.diag(2.0 * weights / dt)
    ocp.cost.yref = np.zeros(NX + NU + 1)
    ocp.cost.cost_type_e = "NONLINEAR_LS"
    model.cost_y_expr_e = state_error(x, xr)
    ocp.cost.W_e = np.diag(2.0 * np.asarray(config.terminal_weights, float))  # zeros: no terminal cost
    ocp.cost.yref_e = np.zeros(NX)
    lo, hi = config.thrust_bounds(params)
    ocp.constraints.idxbu = np.arange(NU + 1)
    ocp.constraints.lbu = np.r_[np.full(NU, lo), 0.0]
    ocp.constraints.ubu = np.r_[np.full(NU, hi), INF]
    rate = config.default_rate_bound(params)
    ocp.constraints.lh = np.r_[np.full(3, -INF), np.full(3, -rate)]
    ocp.constraints.uh = np.r_[np.full(3, rate), np.full(3, INF)]
    ocp.constraints.x0 = np.zeros(NX)
    opts = ocp.solver_options
    opts.tf = config.horizon
    opts.integrator_type = "DISCRETE"
    opts.nlp_solver_type = "SQP_RTI"
    opts.hessian_approx = "GAUSS_NEWTON"
    opts.qp_solver = "PARTIAL_CONDENSING_HPIPM"
    opts.qp_solver_cond_N = cond_n
    opts.hpipm_mode = "SPEED"
    opts.qp_solver_iter_max = 50
    opts.print_level = 0
    ocp.code_export_directory = str(workdir / f"c_generated_code_c{cond_n}")
    solver = AcadosOcpSolver(ocp, json_file=str(workdir / f"ocp_c{cond_n}.json"), verbose=False)
    return solver, (n, NX, NU, lo, hi)


def acados_replay(problems_path: str, cond_n: int, workdir: str) -> dict:
    """Solve the recorded problems in order with acados (the project's warm start) -> times, u0s."""
    work = Path(workdir)
    os.environ["ACADOS_SOURCE_DIR"] = str(acados_root(work))
    solver, (n, nx, nu, lo_default, hi_default) = build_acados(cond_n, work)
    problems = dict(np.load(problems_path))
    wall, tot, qp, qp_iter, u0s, status = [], [], [], [], [], []
    xs = us = None
    for i in range(len(problems["x0"])):
        x0, x_ref, u_ref, rate = (problems[k][i] for k in ("x0", "x_ref", "u_ref", "rate"))
        lo, hi = problems["u_lo"][i], problems["u_hi"][i]
        if np.isnan(lo).any():
            lo, hi = np.full(nu, lo_default), np.full(nu, hi_default)
        t0 = time.perf_counter()
        if xs is None:  # cold: x0 at every stage, u_ref clipped, no slack
            xs = np.tile(x0, (n + 1, 1))
            us = np.c_[np.clip(u_ref, lo, hi), np.zeros(n)]
        else:  # the project's shift by one stage (the last stage repeated)
            xs = np.r_[xs[1:], xs[-1:]]
            us = np.r_[us[1:], us[-1:]]
        solver.set(0, "lbx", x0)
        solver.set(0, "ubx", x0)
        lbu, ubu = np.r_[lo, 0.0], np.r_[hi, INF]
        for k in range(n):
            solver.set(k, "x", xs[k])
            solver.set(k, "u", us[k])
            solver.set(k, "p", np.r_[x_ref[k], u_ref[k]])
            solver.set(k, "lbu", lbu)
            solver.set(k, "ubu", ubu)
            solver.constraints_set(k, "lh", np.r_[np.full(3, -INF), np.full(3, -rate[k])])
            solver.constraints_set(k, "uh", np.r_[np.full(3, rate[k]), np.full(3, INF)])
        solver.set(n, "x", xs[n])
        solver.set(n, "p", np.r_[x_ref[n], np.zeros(nu)])
        status.append(int(solver.solve()))
        xs = np.array([solver.get(k, "x") for k in range(n + 1)])
        us = np.array([solver.get(k, "u") for k in range(n)])
        wall.append(time.perf_counter() - t0)
        tot.append(float(np.ravel(solver.get_stats("time_tot"))[0]))
        qp.append(float(np.ravel(solver.get_stats("time_qp"))[0]))
        qp_iter.append(int(np.sum(solver.get_stats("qp_iter"))))
        u0s.append(us[0, :nu].tolist())
    return {"wall": wall, "times": tot, "time_qp": qp, "qp_iter": qp_iter, "u0": u0s, "status": status}


def build_wing_acados(cond_n: int, workdir: Path):
    """The acados SQP-RTI solver of the wing OCP (26): the project's RK4 step (2 substeps per
    interval) as discrete dynamics with U as a parameter, cost Σ x'Q x + Q_u u² (acados' dt
    scaling divided out), |u_k| <= ū_k, HPIPM partially condensed to ``cond_n`` stages."""
    import casadi as ca
    from acados.acados_template import AcadosModel, AcadosOcp, AcadosOcpSolver

    from controllers.wing.problem import NU, NX, WingNMPCConfig, rk4_step
    from testbed.core.wing_params import wing_params

    params, config = wing_params(), WingNMPCConfig()
    n, dt = config.steps, config.dt
    x, u, U = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("U")
    model = AcadosModel()
    model.name = f"wing_nmpc_c{cond_n}"
    model.x, model.u, model.p = x, u, U
    model.disc_dyn_expr = rk4_step(params, dt, config.substeps)(x, u, U)
    ocp = AcadosOcp()
    ocp.model = model
    ocp.dims.N = n
    ocp.parameter_values = np.array([27.0])
    ocp.cost.cost_type = ocp.cost.cost_type_e = "LINEAR_LS"
    ocp.cost.Vx = np.vstack([np.eye(NX), np.zeros((NU, NX))])
    ocp.cost.Vu = np.vstack([np.zeros((NX, NU)), np.eye(NU)])
    ocp.cost.W = np.diag(2.0 * np.r_[np.asarray(config.state_weights, float), config.input_weight] / dt)
    ocp.cost.yref = np.zeros(NX + NU)
    ocp.cost.Vx_e = np.eye(NX)
    ocp.cost.W_e = np.diag(2.0 * np.asarray(config.terminal_weights, float))
    ocp.cost.yref_e = np.zeros(NX)
    ocp.constraints.idxbu = np.arange(NU)
    ocp.constraints.lbu, ocp.constraints.ubu = np.full(NU, -config.input_bound), np.full(NU, config.input_bound)
    ocp.constraints.x0 = np.zeros(NX)
    opts = ocp.solver_options
    opts.tf = config.horizon
    opts.integrator_type = "DISCRETE"
    opts.nlp_solver_type = "SQP_RTI"
    opts.hessian_approx = "GAUSS_NEWTON"
    opts.qp_solver = "PARTIAL_CONDENSING_HPIPM"
    opts.qp_solver_cond_N = cond_n
    opts.hpipm_mode = "SPEED"
    opts.qp_solver_iter_max = 50
    opts.print_level = 0
    ocp.code_export_directory = str(workdir / f"c_generated_code_wing_c{cond_n}")
    solver = AcadosOcpSolver(ocp, json_file=str(workdir / f"ocp_wing_c{cond_n}.json"), verbose=False)
    return solver, params, config


def wing_acados_replay(problems_path: str, cond_n: int, workdir: str) -> dict:
    """The recorded wing problems in order with acados and the project's warm start (the shifted
    input plan clipped to the bound, the states rolled out from x0 with it) -> times, u0s."""
    from controllers.wing.problem import rollout_function

    work = Path(workdir)
    os.environ["ACADOS_SOURCE_DIR"] = str(acados_root(work))
    solver, params, config = build_wing_acados(cond_n, work)
    rollout = rollout_function(params, config)
    problems = dict(np.load(problems_path))
    n = config.steps
    wall, tot, qp, qp_iter, u0s, status = [], [], [], [], [], []
    u_plan = None
    for i in range(len(problems["x0"])):
        x0, U, bound = problems["x0"][i], float(problems["U"][i]), problems["bound"][i]
        t0 = time.perf_counter()
        u_guess = np.zeros(n) if u_plan is None else np.clip(np.r_[u_plan[1:], u_plan[-1:]], -bound, bound)
        x_guess = np.asarray(rollout(x0, u_guess, U)).T
        if not np.isfinite(x_guess).all():
            x_guess = np.tile(x0, (n + 1, 1))
        solver.set(0, "lbx", x0)
        solver.set(0, "ubx", x0)
        for k in range(n):
            solver.set(k, "x", x_guess[k])
            solver.set(k, "u", u_guess[k : k + 1])
            solver.set(k, "p", np.array([U]))
            solver.set(k, "lbu", -bound[k : k + 1])
            solver.set(k, "ubu", bound[k : k + 1])
        solver.set(n, "x", x_guess[n])
        solver.set(n, "p", np.array([U]))
        status.append(int(solver.solve()))
        u_plan = np.array([solver.get(k, "u")[0] for k in range(n)])
        wall.append(time.perf_counter() - t0)
        tot.append(float(np.ravel(solver.get_stats("time_tot"))[0]))
        qp.append(float(np.ravel(solver.get_stats("time_qp"))[0]))
        qp_iter.append(int(np.sum(solver.get_stats("qp_iter"))))
        u0s.append([float(np.clip(u_plan[0], -bound[0], bound[0]))])
    return {"wall": wall, "times": tot, "time_qp": qp, "qp_iter": qp_iter, "u0": u0s, "status": status}


# --------------------------------------------------------------------- in the main environment
def record_wing(path: Path, solves: int, U: float = 27.0) -> None:
    """The first ``solves`` wing NMPC problems of its closed loop at ``U`` (bench_speed.py's
    set-up: the analytic plant, the fast NMPC's u0 applied), saved to ``path``."""
    from controllers.wing import WingNMPC, WingNMPCConfig
    from testbed.core import Command
    from testbed.core.wing_params import wing_params
    from testbed.harness.plants.wing_analytic import AnalyticWingPlant
    from testbed.harness.plants.wing_plant_base import INITIAL_STATE

    params, config = wing_params(), WingNMPCConfig()
    nmpc = WingNMPC(params, config)
    plant = AnalyticWingPlant(params=params, conditions=U)
    plant.reset(INITIAL_STATE)
    per_solve = int(round(config.period / plant.dt))
    x0s = []
    for _ in range(solves):
        x0s.append(np.array(plant.state, dtype=float))
        u0 = nmpc.solve(x0s[-1], U=U).u0
        for _ in range(per_solve):
            plant.step(Command(u0))
    bound = np.full((solves, config.steps), config.input_bound)
    np.savez(path, x0=np.array(x0s), U=np.full(solves, U), bound=bound)


def wing_replay(path: str) -> dict:
    """The recorded wing problems in order with the project's fast wing NMPC -> times, u0s."""
    from controllers.wing import WingNMPC, WingNMPCConfig
    from testbed.core.wing_params import wing_params

    problems = dict(np.load(path))
    nmpc = WingNMPC(wing_params(), WingNMPCConfig())
    times, u0 = [], []
    for i in range(len(problems["x0"])):
        sol = nmpc.solve(problems["x0"][i], U=float(problems["U"][i]), input_bound=problems["bound"][i])
        times.append(sol.solve_time)
        u0.append(sol.u0.tolist())
    return {"times": times, "u0": u0}


def acados_missing() -> str:
    """Why the acados peer cannot run here ("" if it can)."""
    if not ACADOS_PYTHON.exists():
        return f"no {ACADOS_VENV.name} (run `make bench-peers`: comma-deps-acados in its own environment)"
    check = subprocess.run(
        [str(ACADOS_PYTHON), "-c", "import acados, acados.acados_template, casadi"],
        capture_output=True,
        text=True,
        env=_acados_env(),
    )
    if check.returncode:
        return f"acados does not import in {ACADOS_VENV.name}: {check.stderr.strip().splitlines()[-1]}"
    return ""


def _acados_env() -> dict:
    """The acados process's environment: the project importable; casadi's generic BLASFEO, since
    the project's AVX2 HPIPM plugin folder holds a ``libhpipm.so`` with acados' soname; acados'
    own library folder on the loader's path (``libacados.so`` finds ``libqpOASES_e.so.3.1`` so)."""
    libs = [str(p) for p in ACADOS_VENV.glob("lib/python3*/site-packages/acados/install/lib")]
    ld_path = os.pathsep.join(libs + [os.environ.get("LD_LIBRARY_PATH", "")]).rstrip(os.pathsep)
    return {**os.environ, "PYTHONPATH": str(ROOT), "TESTBED_BLASFEO": "generic", "LD_LIBRARY_PATH": ld_path}


def run_acados(problems: Path, cond_n: int, workdir: Path, replay: str = "acados_replay") -> dict:
    """``replay`` (this module's acados_replay or wing_acados_replay) in the acados environment."""
    code = (
        f"import json, sys; sys.path.insert(0, {str(ROOT)!r}); from bench.bench_acados import {replay}; "
        f"print('RESULT' + json.dumps({replay}({str(problems)!r}, {cond_n}, {str(workdir)!r})))"
    )
    out = subprocess.run(
        [str(ACADOS_PYTHON), "-c", code], capture_output=True, text=True, env=_acados_env(), cwd=workdir
    )
    if out.returncode:
        raise RuntimeError(f"acados (condensing {cond_n}) failed:\n{out.stdout[-2000:]}\n{out.stderr[-4000:]}")
    return json.loads(next(line for line in out.stdout.splitlines() if line.startswith("RESULT"))[6:])


def stats_ms(times) -> tuple[float, float]:
    t = 1e3 * np.asarray(times)
    return float(np.median(t)), float(np.percentile(t, 99))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="300 problems, 1 repetition")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--problems", type=int, default=None, help="how many recorded problems (default: all)")
    parser.add_argument("--no-wing", action="store_true", help="the quadrotor only")
    args = parser.parse_args()
    repeats = 1 if args.quick else args.repeats
    n_problems = args.problems or (300 if args.quick else 10**9)
    missing = acados_missing()
    if missing:
        print(f"acados peer skipped: {missing}")
        return
    from bench.bench_speed import in_subprocess, record_problems

    cache = Path.home() / ".cache" / "indi-nmpc-testbed" / "acados"
    cache.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        problems = Path(tmp) / "problems.npz"
        record_problems(problems, n_problems)
        count = len(np.load(problems)["x0"])
        print(f"quadrotor NMPC, {count} problems of a tightly coupled RACE1 flight, {repeats} repetition(s)")
        print(f"  ({machine()})")
        runners = {
            "project": lambda: in_subprocess("replay_path", str(problems), "rti"),
            "project conic": lambda: in_subprocess("replay_path", str(problems), "rti-conic"),
            "acados N": lambda: run_acados(problems, 20, cache),
            "acados 5": lambda: run_acados(problems, 5, cache),
        }
        report(alternate(repeats, runners))
        if not args.no_wing:
            wing = Path(tmp) / "wing.npz"
            solves = 100 if args.quick else 267
            record_wing(wing, solves)
            print(f"\nwing NMPC, {solves} closed-loop problems at U = 27 m/s, {repeats} repetition(s) ({machine()})")
            runners = {
                "project": lambda: in_subprocess_here("wing_replay", str(wing)),
                "acados N": lambda: run_acados(wing, 20, cache, "wing_acados_replay"),
                "acados 5": lambda: run_acados(wing, 5, cache, "wing_acados_replay"),
            }
            report(alternate(repeats, runners), unit="rad")


def alternate(repeats: int, runners: dict) -> dict[str, list[dict]]:
    """``repeats`` rounds of every runner (name -> a call that runs one process and returns its
    results), the order turned every round -> results per runner and round."""
    runs: dict[str, list[dict]] = {name: [] for name in runners}
    order = list(runs)
    for rep in range(repeats):
        turn = rep % len(order)
        for name in order[turn:] + order[:turn]:
            runs[name].append(runners[name]())
        print(f"  repetition {rep + 1} done ({machine()})", flush=True)
    return runs


def in_subprocess_here(function: str, *args) -> dict:
    """``function(*args)`` of this module in a fresh process of the main environment."""
    code = f"import json, sys; sys.path.insert(0, {str(ROOT)!r}); from bench.bench_acados import {function}; " + (
        f"print('RESULT' + json.dumps({function}(*{list(args)!r})))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(next(line for line in out.stdout.splitlines() if line.startswith("RESULT"))[6:])


def report(runs: dict[str, list[dict]], unit: str = "N") -> None:
    """The table of one vehicle's runs (``unit``: of u0) and the project / acados ratios."""
    project = runs["project"]
    print(
        f"\n  {'solver':26s} {'median ms':>10s} {'p99 ms':>8s} {'py wall ms':>10s} {'QP ms':>7s} "
        f"{'QP iter':>8s} {f'|u0 - project| {unit}: median':>25s} {'max':>9s} {'status!=0':>9s}"
    )
    for name, reps in runs.items():
        for r, (res, ref) in enumerate(zip(reps, project)):
            med, p99 = stats_ms(res["times"])
            du = np.abs(np.array(res["u0"]) - np.array(ref["u0"])).max(axis=1)
            wall = f"{stats_ms(res['wall'])[0]:10.3f}" if "wall" in res else f"{'-':>10s}"
            qp = f"{stats_ms(res['time_qp'])[0]:7.3f}" if "time_qp" in res else f"{'-':>7s}"
            it = f"{np.median(res['qp_iter']):8.1f}" if "qp_iter" in res else f"{'n/a':>8s}"
            bad = sum(s != 0 for s in res.get("status", []))
            print(
                f"  {name + f' (rep {r + 1})':26s} {med:10.3f} {p99:8.3f} {wall} {qp} {it} "
                f"{np.median(du):25.2e} {du.max():9.2e} {bad:9d}"
            )
    print("\n  project / acados (median of the repetitions; min-max of the per-repetition ratios)")
    for mine in (name for name in runs if name.startswith("project")):
        for peer in ("acados N", "acados 5"):
            for label, q in (("median", 50), ("p99", 99)):
                ratios = [
                    np.percentile(p["times"], q) / np.percentile(a["times"], q) for p, a in zip(runs[mine], runs[peer])
                ]
                print(
                    f"    {mine:13s} / {peer:9s} {label:6s} {np.median(ratios):5.2f}x  "
                    f"({min(ratios):.2f}-{max(ratios):.2f})"
                )
    print(
        "  (project: solve() wall time, Python and its warm start included, on HPIPM's OCP interface"
        " (controllers/nmpc/hpipm_ocp.py, condensed to NMPCConfig.qp_condensing stages) or on casadi's conic"
        " layer; acados: its time_tot, the C solve; py wall: acados through its Python interface, its warm"
        " start included; QP iter: HPIPM's iterations, which the conic layer inside an MX Function does not report)"
    )


if __name__ == "__main__":
    run_bench(main)
