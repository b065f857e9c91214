"""The protocol's arithmetic and its candidate lists (testbed.app.studies.protocol)."""

import math

import numpy as np
import pytest

from testbed.app.studies.protocol import START_CANDIDATES, race_pairs, refused_ellipses, score, start_items
from testbed.harness.scenarios import get_scenario, scenario_names


def test_score_weighs_twice_too_large_and_half_too_small_alike():
    assert score([(2.0, 1.0)]) == pytest.approx(math.log(2))
    assert score([(0.5, 1.0)]) == pytest.approx(math.log(2))
    assert score([(1.0, 1.0), (2.0, 1.0)]) == pytest.approx(math.log(2) / 2)
    assert score([(math.nan, 1.0)]) == math.inf  # a missing figure never wins
    assert score([(0.0, 1.0)]) == math.inf


def test_refused_ellipses_are_those_whose_reference_start_needs_more_than_the_rate_limit():
    names = list(scenario_names("table8"))
    expected = set()
    for n in names:
        s = get_scenario(n)
        ref = s.reference().sample(0.0)
        if np.max(np.abs(ref.body_rate)) > s.plant_params.body_rate_max:
            expected.add(n)
    assert refused_ellipses(names) == expected
    assert len(expected) == 13 and all("_v_" in n for n in expected)  # vertical tops where a/n ≈ g and tight ellipses


def test_start_items_fly_each_distinct_start_once_on_sota():
    names = ["ellipse_h_n1_v5_a10", "ellipse_v_n2_v10_a20"]
    items = start_items(names, refused={"ellipse_v_n2_v10_a20"})
    got = {(i.scenario, dict(i.params).get("start", "reference")) for i in items}
    want = {(names[0], c.others) for c in START_CANDIDATES} | {(names[1], c.refused) for c in START_CANDIDATES}
    assert got == want and len(items) == len(want)
    assert {i.controller for i in items} == {"loosely-coupled"}


def test_race_pairs_read_the_chosen_reading_and_skip_tracks_the_thesis_did_not_fly():
    rows = [
        {"scenario": "race1", "controller": "loosely-coupled", "status": "finished",
         "metric:avg_position_error": "0.2", "metric:avg_position_error_axis": "0.1"},
    ]  # fmt: skip
    thesis = {"race1": (0.071, 5.57, 0.087, 6.62), "race3_slung_load": None}
    assert race_pairs(rows, thesis, "loosely-coupled", "axis") == [(0.1, 0.087)]
    assert race_pairs(rows, thesis, "loosely-coupled", "norm") == [(0.2, 0.087)]
    assert math.isnan(race_pairs(rows, thesis, "tightly-coupled", "norm")[0][0])  # not run: nan, scored inf


def test_the_floors_grid_is_the_full_table8_force_grid_at_four_fractions_both_floors_together():
    from testbed.app.controller_registry import make_controller
    from testbed.app.studies.floors import FORCES, FRACTIONS, floor_controller, floor_items

    items = floor_items()
    assert len(items) == 76 * len(FORCES) * len(FRACTIONS) == 912
    assert {dict(i.params)["disturbance.force"] for i in items} == {5.0, 10.0, 15.0}
    for f in FRACTIONS:  # the spec rebuilds exactly that variant in a worker
        t = make_controller(floor_controller(f), get_scenario("ellipse_h_n1_v5_a10")).config.tightening
        assert t.rate_floor_fraction == t.input_min_width_fraction == f
        assert t.rate_floor_value == pytest.approx(f * 15.0)


def _q(axis: str, angle: float) -> np.ndarray:
    v = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}[axis]
    return np.array([math.cos(angle / 2), *(math.sin(angle / 2) * np.array(v, dtype=float))])


def test_heading_split_separates_a_body_tilt_from_a_yaw_about_body_z():
    """A vehicle tilted by 0.2 rad about its body y from a banked reference has no yaw error, yet
    its ZYX yaw differs from the reference's; one yawed by 0.1 rad about body z has no tilt."""
    from testbed.app.studies.heading import split_attitude_errors
    from testbed.core.rotations import quat_multiply

    q_ref = quat_multiply(_q("z", 0.3), _q("x", 0.5))
    tilted = quat_multiply(q_ref, _q("y", 0.2))
    yawed = quat_multiply(q_ref, _q("z", 0.1))
    zyx, yaw, tilt = split_attitude_errors(np.array([tilted, yawed]), np.array([q_ref, q_ref]))
    assert yaw == pytest.approx([0.0, 0.1], abs=1e-12)
    assert tilt == pytest.approx([0.2, 0.0], abs=1e-12)
    assert zyx[0] > 0.05  # the reported heading error reads part of a pure tilt as yaw


def test_the_vertical_top_grid_flies_each_vertical_ellipse_under_both_attitudes_and_all_three_controllers():
    from testbed.app.controller_registry import make_controller
    from testbed.app.studies.vertical_top import CONTROLLERS, TRIGGER_OFF, study_items, vertical_names
    from testbed.harness.scenarios import get_scenario

    names = vertical_names()
    assert len(names) == 36 and all(n.startswith("ellipse_v_") for n in names)
    items = study_items(names)
    assert len(items) == 216 and len({i.id for i in items}) == 216
    euler = [i for i in items if dict(i.params).get("reference.attitude") == "euler"]
    assert len(euler) == 108 and {i.controller for i in euler} == set(CONTROLLERS)
    # the trigger-off variant really removes the §4.4.1 trigger: no reduced error exceeds π
    ctrl = make_controller(TRIGGER_OFF, get_scenario(names[0]))
    assert ctrl.config.gains.flip_trigger_angle == pytest.approx(np.pi)
