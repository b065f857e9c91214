"""Named, registered scenarios: a plant configuration, sensors, a reference, an initial state
and disturbances, runnable on the MuJoCo plant or the analytic twin with one switch.

Controllers are not named here (testbed core never imports a controller): the CLI and
:mod:`testbed.app.controller_registry` wire a controller to a scenario.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np

from testbed.core import TestbedError, VehicleKind
from testbed.core.quadrotor_model import HOVER_POSITION, hover_state
from testbed.core.quadrotor_params import QuadrotorParams
from testbed.core.rotor_aero import RotorAeroConfig
from testbed.core.wind import CALM, WindSettings, wind_field
from testbed.harness.disturbances import NO_WRENCH, Constant, Wrench
from testbed.harness.faults import fault_dict
from testbed.harness.metrics import quadrotor_metrics
from testbed.harness.plants.cable_chain import quadrotor_plant
from testbed.harness.plants.quadrotor_analytic import AnalyticQuadrotor
from testbed.harness.plants.quadrotor_mjcf import QuadrotorModelConfig
from testbed.harness.plants.quadrotor_sensors import quadrotor_sensors
from testbed.harness.scenarios.common import DIVERGENCE_DISTANCE, PLANTS
from testbed.harness.sensors import SensorSuite, SensorSuiteConfig

START_STATES = ("reference", "bounded", "rest")  # QuadrotorScenario.start


def hover_reference(
    position=HOVER_POSITION, *, yaw: float = 0.0, duration: float = 30.0, params: QuadrotorParams = QuadrotorParams()
):
    """Hold ``position`` [m] at ``yaw`` [rad]: a full (flatness) reference, NMPC horizon included."""
    from testbed.harness.references.reference import Reference

    t = np.arange(0.0, duration + 1e-9, 0.01)
    n = t.size
    zeros3 = np.zeros((n, 3))
    return Reference.from_flat_outputs(
        name="hover",
        t=t,
        position=np.tile(position, (n, 1)),
        velocity=zeros3,
        acceleration=zeros3,
        jerk=zeros3,
        snap=zeros3,
        yaw=np.full(n, yaw),
        yaw_rate=np.zeros(n),
        yaw_acc=np.zeros(n),
        params=params,
    )


TAKEOFF_WAYPOINTS = ((0.0, 0.05), (1.0, 0.05), (4.0, 1.0), (6.0, 1.0), (9.0, 0.15), (15.0, 0.15))  # (t [s], z [m])


def takeoff_reference(*, params: QuadrotorParams = QuadrotorParams()):
    """Lift off at z = 5 cm (hub height 0.79 R: the Cheeseman-Bennett ratio is 1.11 there), climb to
    1 m, come down to hover at 15 cm (ratio 1.011), over x = y = 0, yaw 0: each move a 7th-order
    smoothstep (zero velocity, acceleration and jerk at both ends), ``TAKEOFF_WAYPOINTS``."""
    from testbed.harness.references.reference import Reference

    t = np.arange(0.0, TAKEOFF_WAYPOINTS[-1][0] + 1e-9, 0.01)
    z = np.zeros((5, t.size))  # z and its first four derivatives
    for (t0, z0), (t1, z1) in zip(TAKEOFF_WAYPOINTS[:-1], TAKEOFF_WAYPOINTS[1:]):
        inside = (t >= t0) & (t <= t1)
        tau = (t[inside] - t0) / (t1 - t0)
        # s(τ) = 35τ⁴ - 84τ⁵ + 70τ⁶ - 20τ⁷ and its derivatives in τ, scaled by (z1 - z0) / (t1 - t0)^k
        s = np.polynomial.Polynomial([0, 0, 0, 0, 35, -84, 70, -20])
        for k in range(5):
            z[k, inside] = (z0 if k == 0 else 0.0) + (z1 - z0) * s.deriv(k)(tau) / (t1 - t0) ** k
    n = t.size
    flat = [np.zeros((n, 3)) for _ in range(5)]
    for k in range(5):
        flat[k][:, 2] = z[k]
    return Reference.from_flat_outputs(
        name="takeoff",
        t=t,
        position=flat[0],
        velocity=flat[1],
        acceleration=flat[2],
        jerk=flat[3],
        snap=flat[4],
        yaw=np.zeros(n),
        yaw_rate=np.zeros(n),
        yaw_acc=np.zeros(n),
        params=params,
    )


@dataclass(frozen=True)
class QuadrotorScenario:
    """Everything that defines a quadrotor run except the controller.

    Truth and belief are kept apart: ``plant_params`` is what the simulated vehicle *is*;
    ``controller_params`` is what the controllers are built from (their nominal model). By
    default the two are equal (a copy, never the same object); changing one leaves the other
    as it was (:func:`testbed.harness.scenarios.overrides.apply_overrides`, ``plant.mass=0.9``
    against ``controller.mass=0.8``). The slung load is part of the plant only: the controllers
    treat it as an unknown disturbance.
    """

    kind: ClassVar[VehicleKind] = VehicleKind.QUADROTOR
    name: str
    description: str
    duration: float  # s
    reference: Callable[[], object]  # factory: the reference to fly
    model: QuadrotorModelConfig = QuadrotorModelConfig()
    plant_params: QuadrotorParams = QuadrotorParams()
    controller_params: QuadrotorParams | None = None  # None: a copy of plant_params
    sensors: SensorSuiteConfig = field(default_factory=quadrotor_sensors)
    disturbance: Wrench = NO_WRENCH
    initial_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, from the reference start
    tags: tuple[str, ...] = ()
    gates: tuple[tuple[float, float, float, float], ...] = ()  # (x, y, z, yaw) [m, rad], shown in videos
    faults: tuple = ()  # testbed.harness.faults: actuator and sensor faults with onset times (none by default)
    wind: WindSettings = CALM  # the air the plant's drag acts in (docs/MODEL.md#wind); the controllers never see it
    # the state the plant starts in (docs/MODEL.md#scenarios): "reference" (on the reference at t = 0,
    # refused where that needs a body rate or thrust beyond the vehicle's limits), "bounded" (the same,
    # the body rate scaled into the rate limit) or "rest" (hovering, level, at the reference's start point)
    start: str = "reference"
    # farther than this from the reference [m] ends the run, ExitStatus.OFF_REFERENCE (None: never);
    # docs/MODEL.md#scenarios says why 10 m
    divergence_distance: float | None = DIVERGENCE_DISTANCE

    def __post_init__(self) -> None:
        if self.start not in START_STATES:
            raise TestbedError(f"scenario {self.name!r}: start must be one of {START_STATES}, got {self.start!r}")
        if self.controller_params is None:
            object.__setattr__(self, "controller_params", replace(self.plant_params))

    def with_(self, **changes) -> QuadrotorScenario:
        return replace(self, **changes)

    def config(self) -> dict:
        """A JSON-able description saved with every result (both parameter sets)."""

        aero = self.model.rotor_aero.any  # recorded only where a term is on (older configs unchanged)

        def params(p: QuadrotorParams) -> dict:
            nested = ("slung_load", "rotor_aero")
            own = {k: v for k, v in p.__dict__.items() if k not in nested}
            return {
                **own,
                "slung_load": p.slung_load.__dict__,
                **({"rotor_aero": p.rotor_aero.__dict__} if aero else {}),
            }

        model = {k: v for k, v in self.model.__dict__.items() if k != "rotor_aero"}
        return {
            "scenario": self.name,
            "vehicle": self.kind.value,
            "duration": self.duration,
            "model": {**model, **({"rotor_aero": self.model.rotor_aero.__dict__} if aero else {})},
            "plant_params": params(self.plant_params),
            "controller_params": params(self.controller_params),
            "sensors": repr(self.sensors),
            "disturbance": repr(self.disturbance),
            "initial_offset": self.initial_offset,
            "divergence_distance": self.divergence_distance,
            **({"faults": [fault_dict(f) for f in self.faults]} if self.faults else {}),
            **({"wind": repr(self.wind)} if not self.wind.is_calm else {}),
        }

    def metrics(self, series: dict, reference) -> dict[str, float]:
        p = self.plant_params
        return quadrotor_metrics(
            series, reference, rate_limit=p.body_rate_max, rotor_speed_bounds=(p.rotor_speed_min, p.rotor_speed_max)
        )

    def initial_state(self, reference) -> np.ndarray:
        """The plant's state at t = 0 (docs/MODEL.md#scenarios), by ``start``:

        - "reference": the reference's position (plus ``initial_offset``), velocity, attitude,
          body rate and rotor speeds; refused with a :class:`TestbedError` where that body rate
          exceeds Ω_max or the thrust leaves the rotors' range (no vehicle can be in that state);
        - "bounded": the same, the body rate scaled down (direction kept) to max |Ω_i| = Ω_max
          and each rotor's thrust clipped to its range;
        - "rest": hovering level at the reference's start point, heading ψ_r(0), at rest.

        A payload hangs at rest relative to the vehicle, the cable stretched by its weight."""
        start = reference.sample(0.0)
        p = self.plant_params
        x0 = hover_state(p, self.model.features(), position=tuple(np.asarray(start.position) + self.initial_offset))
        if self.start == "rest":
            yaw = float(getattr(start, "yaw", 0.0))
            x0[6:10] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
            return x0
        rate = np.asarray(start.body_rate, dtype=float)
        thrust = np.asarray(start.thrust, dtype=float)
        peak = float(np.max(np.abs(rate)))
        if self.start == "reference":
            beyond = []
            if peak > p.body_rate_max:
                beyond.append(f"max |Ω_i| = {peak:.1f} rad/s > Ω_max = {p.body_rate_max:g} rad/s")
            if np.any(thrust > p.thrust_max) or np.any(thrust < p.thrust_min):
                beyond.append(f"rotor thrusts {np.round(thrust, 2)} N outside [{p.thrust_min:g}, {p.thrust_max:g}] N")
            if beyond:
                raise TestbedError(
                    f"scenario {self.name!r} would start the plant in a state no vehicle can be in "
                    f"({'; '.join(beyond)}): use --set start=bounded (rates scaled into the limit) or "
                    "--set start=rest (hovering at the start point)"
                )
        elif peak > p.body_rate_max:
            rate = rate * (p.body_rate_max / peak)
        x0[3:6] = start.velocity
        x0[6:10] = start.quaternion
        x0[10:13] = rate
        x0[13:17] = np.sqrt(np.clip(thrust, p.thrust_min, p.thrust_max) / p.thrust_coeff)
        if self.model.slung_load:
            x0[20:23] = start.velocity
        return x0

    def build(self, plant: str = "mujoco", *, seed: int = 0):
        """(plant, sensor suite, reference, initial state) ready for :func:`testbed.harness.loop.simulate`."""
        if plant not in PLANTS:
            raise TestbedError(f"unknown plant '{plant}'; use one of {PLANTS}")
        reference = self.reference()
        x0 = self.initial_state(reference)
        air = {} if self.wind.is_calm else {"wind": wind_field(self.wind, self.duration)}
        if self.faults and air:
            raise TestbedError("wind and faults in one run are not wired yet: drop the wind.* or the faults setting")
        if self.faults:
            from testbed.harness.plants.quadrotor_faults import build_faulty

            return (*build_faulty(self, plant, seed=seed), reference, x0)
        if plant == "mujoco":
            p = quadrotor_plant(self.plant_params, self.model, disturbance=self.disturbance, **air)
        else:
            if self.model.slung_load and self.plant_params.slung_load.cable != "tendon":
                raise TestbedError("the analytic twin has the tendon cable only: use plant='mujoco' for the chain")
            p = AnalyticQuadrotor(
                self.plant_params,
                self.model.features(),
                dt=self.model.timestep,
                disturbance=self.disturbance,
                crash_height=self.model.crash_height,
                **air,
            )
        suite = SensorSuite(self.sensors, physics_dt=p.dt, rng=np.random.default_rng(seed))
        return p, suite, reference, x0


def register_builtin_scenarios(register: Callable[[QuadrotorScenario], object]) -> None:
    """Register the quadrotor's built-in scenarios with ``register`` (the registry calls this once,
    on its first lookup; importing this module registers nothing): hover, take-off, RACE1-3 [_slung_load] and
    the 76 Table VIII ellipses."""
    _register_hover_scenarios(register)
    _register_thesis_scenarios(register)


def _register_hover_scenarios(register) -> None:
    register(
        QuadrotorScenario(
            "hover_offset",
            "recover hover from a 1 m offset in x (drag on, no load)",
            5.0,
            hover_reference,
            initial_offset=(1.0, 0.0, 0.0),
            tags=("basic",),
        )
    )
    register(
        QuadrotorScenario(
            "hover_slung_load",
            "hover with the 3 N slung load, starting 1 m off",
            5.0,
            hover_reference,
            model=QuadrotorModelConfig(slung_load=True),
            initial_offset=(1.0, 0.0, 0.0),
            tags=("basic", "slung_load"),
        )
    )
    register(
        QuadrotorScenario(
            "takeoff",
            "lift off 5 cm above the floor, climb to 1 m, hover 15 cm above it (ground effect on)",
            TAKEOFF_WAYPOINTS[-1][0],
            takeoff_reference,
            model=QuadrotorModelConfig(rotor_aero=RotorAeroConfig(ground_effect=True)),
            tags=("basic", "aero"),
        )
    )
    register(
        QuadrotorScenario(
            "hover_lateral_force",
            "hold hover against a constant 2 N lateral force (inertial x)",
            6.0,
            hover_reference,
            disturbance=Wrench(force=Constant((2.0, 0.0, 0.0))),
            tags=("basic",),
        )
    )


# --- the thesis' scenarios (Tables VI-VIII) --------------------------------------------------
TABLE8_LEVELS = {  # name -> (force amplitude [N], torque amplitude [N m]); 1 - cos over 5 s
    "baseline": (0.0, 0.0),
    "torque0.1": (0.0, 0.1),
    "torque0.2": (0.0, 0.2),
    "torque0.3": (0.0, 0.3),
    "force5": (5.0, 0.0),
    "force10": (10.0, 0.0),
    "force15": (15.0, 0.0),
}


AMPLITUDE_READINGS = ("per_axis", "total")


def one_minus_cos_wrench(
    *, force: float = 0.0, torque: float = 0.0, duration: float = 5.0, reading: str = "per_axis"
) -> Wrench:
    """Table VIII disturbances: 1 - cos pulses over the first ``duration`` s, peak at the middle;
    ``force`` [N] "applied along the x and -z-axis in the inertia frame", ``torque`` [N m]
    "exerted in the body frame's x and y directions" (§VII-D, §4.4.2).

    The text does not say how the amplitude A is shared between the two axes, so both readings
    are offered: ``reading="per_axis"``: A on each axis (|F| = √2 A at the peak);
    ``reading="total"``: A in magnitude along the diagonal (A/√2 on each axis)."""
    from testbed.harness.disturbances import OneMinusCosPulse

    if reading not in AMPLITUDE_READINGS:
        raise TestbedError(f"Table VIII amplitude reading must be one of {AMPLITUDE_READINGS}, got {reading!r}")
    if force == 0.0 and torque == 0.0:
        return NO_WRENCH
    per_axis = 1.0 if reading == "per_axis" else 1.0 / np.sqrt(2.0)
    fd = (per_axis, 0.0, -per_axis)
    td = (per_axis, per_axis, 0.0)
    f = OneMinusCosPulse(force, fd, 0.0, duration) if force else Constant((0.0, 0.0, 0.0))
    m = OneMinusCosPulse(torque, td, 0.0, duration) if torque else Constant((0.0, 0.0, 0.0))
    return Wrench(force=f, torque=m)


@dataclass(frozen=True)
class _NamedReference:
    """Builds a shipped reference by name when called (a picklable factory, so scenarios can be
    sent to worker processes)."""

    name: str
    check: bool = True
    attitude: str = "flatness"  # an ellipse's attitude construction (ellipses.ATTITUDE_CONSTRUCTIONS)

    def __call__(self):
        if self.check:
            from testbed.harness.references import load_reference

            return load_reference(self.name)
        from testbed.harness.references import ellipse_reference

        return ellipse_reference(self.name, check=False, attitude=self.attitude)


def _race_gates(name: str) -> tuple:
    from testbed.harness.references.race import race_gate_directions, race_gates

    gates, dirs = race_gates(name), race_gate_directions(name)
    return tuple((float(g[0]), float(g[1]), float(g[2]), float(np.arctan2(d[1], d[0]))) for g, d in zip(gates, dirs))


def _race_duration(name: str) -> float:
    from testbed.harness.references.race import race_metadata

    return float(race_metadata(name)["duration"])


def _register_thesis_scenarios(register) -> None:
    for k in (1, 2, 3):
        name = f"race{k}"
        base = QuadrotorScenario(
            name,
            f"RACE{k}: the 7-gate track at up to {5 + 5 * k} m/s, drag as the unknown disturbance",
            _race_duration(name),
            _NamedReference(name),
            tags=("race", "table6"),
            gates=_race_gates(name),
        )
        register(base)
        register(
            base.with_(
                name=f"{name}_slung_load",
                description=base.description.replace(
                    "drag as the unknown disturbance", "with the unknown 3 N slung load (and drag)"
                ),
                model=QuadrotorModelConfig(slung_load=True),
                tags=("race", "table7", "slung_load"),
            )
        )
    from testbed.harness.references.ellipses import DURATION, ELLIPSE_CASES

    # The thesis flies all 76 ellipses of Tables 4.3-4.4 and counts the constraint violations;
    # our own check finds 13 vertical ones infeasible (thrust ~0 at the top where a/n ≈ g), so
    # these scenarios skip the pre-flight refusal and the run records what happens. Their start
    # at the top needs 12-421 rad/s, so they start with the body rate scaled into Ω_max
    # (start="bounded", identical to the reference's state on the 63 others). The thesis
    # has no floor either (vertical ellipses reach z < 0 around its 5 m centre).
    for case in ELLIPSE_CASES:
        kind = "horizontal" if case.orientation == "h" else "vertical"
        register(
            QuadrotorScenario(
                case.name,
                f"{kind} ellipse n={case.n:g}, V={case.v_max:g} m/s, a={case.a_max:g} m/s² (Table VIII grid)",
                DURATION,
                _NamedReference(case.name, check=False),
                model=QuadrotorModelConfig(crash_height=None),
                start="bounded",  # chosen on the baseline controller: docs/FINDINGS.md F15
                tags=("ellipse", "table8"),
            )
        )
