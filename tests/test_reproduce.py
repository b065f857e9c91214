"""`testbed reproduce` and `testbed stress`: their grids, and clear errors for bad input."""
import pytest

from testbed.cli import main
from testbed.core import TestbedError
from testbed.reproduce import table_items
from testbed.stress import StressGrid


def test_table_grids_have_the_thesis_sizes():
    assert len(table_items("table8")) == 76 * 7 * 2 == 1064
    assert {i.scenario for i in table_items("table6")} == {"race1", "race2", "race3"}
    assert {i.controller for i in table_items("table7")} >= {"tightly-coupled", "loosely-coupled"}
    levels = {dict(i.params).get("disturbance.force", 0) for i in table_items("table8")}
    assert levels == {0, 5.0, 10.0, 15.0}


def test_unknown_table_is_a_clear_error(capsys):
    assert main(["reproduce", "table9"]) == 2
    assert "unknown table 'table9'" in capsys.readouterr().err


def test_stress_grid_sizes_and_empty_axis():
    assert len(StressGrid().items()) == 3 * 3 * 3 * 2 * 2 * 3 * 2
    with pytest.raises(TestbedError, match="axis 'damping' is empty"):
        StressGrid(damping=())
