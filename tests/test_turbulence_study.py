"""`testbed study turbulence` (testbed/app/studies/turbulence.py): the grid the report states, the
gusts against MIL-F-8785C's moderate σ and L worked out by hand, the wing's settled response on
a known signal, and a tiny grid end to end: its still-air cells are what a direct run of the plain
scenario gives, severe Dryden turbulence (the light field x 3, same seed) costs the baseline more
than light, and the bench's moderate-turbulence row is the study's own item."""

from __future__ import annotations

import json
import math
import re
from types import SimpleNamespace

import numpy as np
import pytest

from testbed.app.bench import BUILTINS, QUICK_PLAN, bench_items
from testbed.app.cli import build_parser
from testbed.app.runs.sweep import item, run_item
from testbed.app.studies import turbulence as turb
from testbed.app.studies.race_gap import ellipse_sample
from testbed.app.thesis.reproduce import table_items

KT, FT = 0.514444, 0.3048  # m/s, m


def test_the_full_grid_counts_and_every_controller_meets_the_same_air():
    grid = turb.full_grid()
    n_ctrl = len(grid.quad_controllers)
    assert grid.quad_controllers[:3] == ("tightly-coupled", "loosely-coupled", "nmpc")
    assert grid.ellipses == ellipse_sample(10) and len(grid.ellipses) == 8
    per_quad = 3 + 4 * 3  # still and two gusts once, four turbulence conditions x 3 seeds
    per_wing = 2 + 3 * 3  # still and the gust once, three turbulence intensities x 3 seeds
    counts = grid.counts()
    assert counts["quadrotor"] == (3 + 8) * n_ctrl * per_quad
    assert counts["wing"] == 2 * 2 * per_wing
    items = grid.items()
    assert counts["total"] == len(items) == len({it.id for it in items})
    air: dict[tuple, set] = {}
    for case in grid.cases():
        air.setdefault((case.item.scenario, case.condition, case.seed), set()).add(case.item.params)
    assert all(len(v) == 1 for v in air.values())  # one wind per column, whatever the controller
    # still air is the plain scenario: Table VI's own items, shared through the run cache
    still = [c.item for c in grid.cases() if c.condition == "still"]
    assert len(still) == (3 + 8) * n_ctrl + 2 * 2 and all(it.params == () for it in still)
    coupled = {it.id for it in still if it.scenario in turb.RACES and it.controller.endswith("coupled")}
    assert len(coupled) == 6 and coupled <= {it.id for it in table_items("table6")}


def test_the_gusts_are_two_sigma_and_one_scale_length_of_moderate_turbulence_at_10_ft():
    h = 10.0  # ft: MIL-F-8785C low altitude at the floor, W20 = 30 kt (moderate)
    sigma_w = 0.1 * 30 * KT
    sigma_u = sigma_w / (0.177 + 0.000823 * h) ** 0.4
    length_u, length_w = h / (0.177 + 0.000823 * h) ** 1.2 * FT, h * FT
    assert sigma_u == pytest.approx(3.03, abs=0.01) and length_u == pytest.approx(23.05, abs=0.01)  # MODEL.md §10.1
    quad = {c.name: dict(c.wind) for c in turb.QUAD_CONDITIONS}
    assert quad["gust-x"]["wind.gust.amplitude"] == pytest.approx((2 * sigma_u, 0, 0), abs=1e-3)
    assert quad["gust-x"]["wind.gust.duration"] == pytest.approx(length_u / 5.0, abs=1e-3)  # V = 5 m/s
    assert quad["gust-down"]["wind.gust.amplitude"] == pytest.approx((0, 0, -2 * sigma_w), abs=1e-3)
    assert quad["gust-down"]["wind.gust.duration"] == pytest.approx(length_w / 5.0, abs=1e-3)
    for u in (12, 27):
        wing = dict(turb.wing_conditions(u)[-1].wind)
        assert wing["wind.gust.amplitude"] == pytest.approx((0, 0, 2 * sigma_w), abs=1e-3)
        assert wing["wind.gust.duration"] == pytest.approx(length_w / u, abs=1e-3)  # crossed at the freestream
        assert wing["wind.gust.start"] == turb.GUST_START >= turb.SETTLED
    assert all(c.wind[0][1] == i for c, i in zip(turb.TURBULENCE, ("light", "moderate", "severe", "moderate")))


def test_the_settled_response_is_the_rms_from_the_settling_time_on():
    t = np.arange(0.0, 8.0, 1e-3)
    x = np.zeros((t.size, 5))
    x[:, 1] = np.where(t < 3.0, 0.5, 0.01 * np.sin(2 * np.pi * 2.0 * t))  # α [rad]: a transient, then 2 Hz
    x[:, 0] = np.where(t < 3.0, 0.1, 0.002)  # h [m]
    x[:, 4] = np.where(t < 1.0, -0.15, 0.03 * np.cos(2 * np.pi * t))  # β [rad]
    limit = math.radians(10.0)
    command = np.where((t >= 6.0) & (t < 7.0), -limit, 0.5 * limit)[:, None]  # on the bound 1 s of the last 5
    command[:10] = np.nan  # before the controller's first update
    run = SimpleNamespace(series={"time": t, "state": x, "command": command})
    alpha, h, h_dot, flap, at_bound = turb.settled_response(run)
    assert alpha == pytest.approx(math.degrees(0.01 / math.sqrt(2)), rel=1e-3)  # 10 whole periods
    assert h == pytest.approx(0.002) and h_dot == 0.0
    assert flap == pytest.approx(math.degrees(0.03 / math.sqrt(2)), rel=1e-3)
    assert at_bound == pytest.approx(1.0 / 5.0, abs=1e-3)


def test_the_gust_deviation_is_the_largest_distance_between_the_two_paths():
    t = np.arange(0.0, 10.0, 2e-3)
    still = np.zeros((t.size, 17))
    still[:, 0] = 3.0 * t  # the path itself does not matter, only the difference
    gusty = still.copy()
    bump = 0.5 * (1 - np.cos(2 * np.pi * (t - 4.0) / 2.0)) * ((t >= 4.0) & (t <= 6.0))
    gusty[:, 1] += 0.3 * bump
    gusty[:, 2] -= 0.4 * bump  # peak 0.5 m at t = 5 s
    deviation = turb.gust_deviation(
        SimpleNamespace(series={"time": t[:4000], "state": gusty[:4000]}),  # ended at 8 s: the common time counts
        SimpleNamespace(series={"time": t, "state": still}),
    )
    assert deviation == pytest.approx(0.5, rel=1e-6)


def test_the_bench_row_is_the_studys_moderate_turbulence_item():
    study = {it.id for it in turb.full_grid().items()}
    wind = turb.moderate_turbulence_params()
    rows = [it for it in bench_items("tightly-coupled", QUICK_PLAN) if it.params == wind]
    assert {it.controller for it in rows} == set(BUILTINS) and {it.scenario for it in rows} == {"race1"}
    assert {it.id for it in rows} <= study


TINY = turb.TurbulenceGrid(
    "tiny",
    ("race1",),
    (),
    ("loosely-coupled",),
    quad_conditions=(turb.STILL, turb.TURBULENCE[0], turb.TURBULENCE[2]),
    wing_speeds=(12,),
    wing_controllers=("wing-nmpc",),
    wing_condition_names=("still", "dryden-light"),
    seeds=(2,),
    duration=0.5,
)


def test_a_tiny_grid_end_to_end_still_air_is_the_plain_run_and_severe_costs_more(tmp_path):
    args = build_parser().parse_args(["study", "turbulence", "--sample", "--report-only"])
    assert args.study == "turbulence" and args.sample  # the CLI's fast mode
    path = turb.run_turbulence(tmp_path / "out", tmp_path / "res", grid=TINY, workers=1, progress=False)
    text = path.read_text()
    record = json.loads((tmp_path / "out" / "turbulence.json").read_text())
    assert f"Grid `tiny`: {len(TINY.items())} runs (3 quadrotor, 2 wing), {len(TINY.items())} in the store" in text
    assert record["counts"] == {"quadrotor": 3, "wing": 2, "total": 5}
    for png in ("turbulence_quadrotor.png", "turbulence_quadrotor_heading.png", "turbulence_wing.png"):
        assert (tmp_path / "out" / png).stat().st_size > 5000 and f"]({png})" in text
    assert "_runs by commit" in text and "mujoco" in text  # the footer: commits and versions
    # still air: the plain scenario's metrics from a direct run, both readings and the heading
    direct = run_item(item("race1", "loosely-coupled", duration=0.5)).metrics
    row = next(line for line in text.splitlines() if line.startswith("| `loosely-coupled` |"))
    still = row.split(" | ")[1]
    expected = (
        f"{direct['avg_position_error']:.3f} / {direct['avg_position_error_axis']:.3f} · "
        f"{direct['avg_heading_error_deg']:.2f}°"
    )
    assert still == expected
    wing_direct = run_item(item("wing_lco_12", "wing-nmpc", duration=0.5)).metrics
    wing_row = next(line for line in text.splitlines() if line.startswith("| `wing-nmpc` |"))
    assert wing_row.split(" | ")[1] == (
        f"{wing_direct['rmse_alpha_deg']:.2f} / {1e3 * wing_direct['rmse_h']:.1f} / {wing_direct['rmse_h_dot']:.3f}"
    )
    # the same seed's severe field is the light one x 3 (W20 45 / 15 kt): the baseline's error grows
    cells = record["quadrotor"]["race1"]["loosely-coupled"]
    light, severe = cells["dryden-light"]["error"][0], cells["dryden-severe"]["error"][0]
    assert cells["still"]["error"][0] < light < severe
    ratio = re.search(r"\(×([0-9.]+)\)", row.split(" | ")[3]).group(1)
    assert float(ratio) == pytest.approx(severe / cells["still"]["error"][0], abs=0.006)


def test_series_measures_read_the_runs_the_folder_shows_after_a_source_change():
    """``--report-only`` after a source change: the current keys are new to the cache, the folder still
    shows the runs it recorded; the gust deviation and the wing's settled response load those."""
    t = np.arange(0.0, 8.0, 1e-3)
    x = np.zeros((t.size, 17))
    x[:, 1] = 0.01 * np.sin(2 * np.pi * 2.0 * t)
    run = SimpleNamespace(series={"time": t, "state": x, "command": np.zeros((t.size, 1))})
    gusty = SimpleNamespace(series={"time": t, "state": x + np.r_[0.2, np.zeros(16)]})
    loaded = {"old-wing": run, "old-still": run, "old-gust": gusty}
    store = SimpleNamespace(
        cache=SimpleNamespace(has=lambda key: key in loaded, load=loaded.__getitem__),
        key=lambda it: "new-" + it.id,  # what the edited source would key them by: not in the cache
    )
    wing, still, gust = (SimpleNamespace(id=i) for i in ("wing", "still", "gust"))
    shown = {"wing": "old-wing", "still": "old-still", "gust": "old-gust"}
    assert turb._settled(store, shown, wing) == turb.settled_response(run)
    assert turb._deviation(store, shown, gust, still) == pytest.approx(0.2)
    assert turb._settled(store, {}, wing) == turb.NO_SERIES  # a run the folder does not show


def test_reports_open_with_their_docstring_in_markdown():
    """The studies' reports quote their module docstrings: reST cross-references become code spans
    (a reader of the markdown sees `SEEDS`, not :data:`SEEDS`), and nothing else changes."""
    from testbed.app.studies import as_markdown, turbulence

    assert (
        as_markdown("see :data:`SEEDS` and :func:`~testbed.core.wind.wind_field`.") == "see `SEEDS` and `wind_field`."
    )
    assert (
        as_markdown(":mod:`testbed.core.wind`'s fields, ``code`` kept") == "`testbed.core.wind`'s fields, ``code`` kept"
    )
    intro = as_markdown(turbulence.__doc__)
    assert ":data:" not in intro and ":mod:" not in intro and "`GUST_START`" in intro
