"""Run a registered scenario with a controller on either plant: the one function the CLI,
the demo, sweeps and the Python API share."""
from __future__ import annotations

from functools import partial

from testbed.loop import RunSpec, simulate
from testbed.metrics import quadrotor_metrics
from testbed.results import RunResult


def run_scenario(scenario, controller, *, plant: str = "mujoco", seed: int = 0,
                 progress: bool = False) -> RunResult:
    """Build ``scenario`` on ``plant`` ('mujoco' or 'analytic'), fly ``controller``, return the result."""
    plant_obj, suite, reference, x0 = scenario.build(plant, seed=seed)
    try:
        spec = RunSpec(duration=scenario.duration, seed=seed, scenario=scenario.name,
                       config={**scenario.config(), "plant": plant, "controller": controller.name})
        p = scenario.params
        metrics = partial(quadrotor_metrics, rate_limit=p.body_rate_max,
                          rotor_speed_bounds=(p.rotor_speed_min, p.rotor_speed_max))
        return simulate(plant_obj, suite, controller, reference, spec, initial_state=x0,
                        metrics=metrics, progress=progress)
    finally:
        plant_obj.close()
