"""Dotted overrides of a scenario, as sweeps and the CLI give them (``plant.mass=0.9``).

Parameters name whose they are: ``plant.<field>`` changes what the simulated vehicle *is*,
``controller.<field>`` what the controllers *believe* (their nominal model); the other stays as
it was. A nested field is dotted too (``plant.slung_load.mass``). An unprefixed parameter
(``mass``, ``params.mass``) is refused, with a message naming both prefixes.

Other roots: ``duration`` [s]; quadrotor: ``model.<field>`` (MuJoCo model configuration),
``sensors.noise`` (bool), ``sensors.<channel>.noise_std`` / ``sensors.<channel>.bias`` (one
channel's white-noise std and constant bias, a number or one per component, in the channel's SI
units: ``sensors.gyro.noise_std=0.0027`` [rad/s]), ``disturbance.force`` [N] / ``disturbance.torque`` [N m] (the
Table VIII 1 - cos pulses) and ``disturbance.reading`` ("per_axis" or "total": how the amplitude
is shared between the two axes, see :func:`~testbed.harness.scenarios.quadrotor.one_minus_cos_wrench`);
``reference.attitude`` ("flatness" or "euler": how an ellipse's reference attitude is built,
docs/MODEL.md#ellipses); ``start`` ("reference", "bounded" or "rest": the plant's initial state, see
:meth:`~testbed.harness.scenarios.quadrotor.QuadrotorScenario.initial_state`);
``aero.<term>`` (true/false: a rotor-aerodynamic term, ``aero.all`` every one,
docs/MODEL.md#rotor-aerodynamics; the coefficients: ``plant.rotor_aero.<field>``);
``divergence_distance`` [m] (farther from the reference ends the run, ``ExitStatus.OFF_REFERENCE``;
``None`` never ends it); wing: ``freestream`` [m/s] (known to plant and controllers alike).

A value of the wrong type (``plant.mass=abc``) or out of its range (``plant.mass=-1``, which the
parameter dataclass refuses) is a one-line :class:`TestbedError` naming the override.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import fields, is_dataclass, replace
from numbers import Real
from typing import Any

from testbed.core import TestbedError, VehicleKind
from testbed.core.rotor_aero import AERO_KEYS, set_aero

PARAMETER_PREFIXES = ("plant", "controller")
SENSOR_FIELDS = ("noise_std", "bias")  # the per-channel fields ``sensors.<channel>.<field>`` sets


def replace_nested(obj: Any, path: list[str], value: Any, name: str) -> Any:
    """``obj`` (a frozen dataclass) with the field at dotted ``path`` set to ``value``."""
    names = [f.name for f in fields(obj)]
    head = path[0]
    if head not in names:
        raise TestbedError(f"unknown parameter '{name}': {type(obj).__name__} has {', '.join(names)}")
    current = getattr(obj, head)
    if len(path) > 1:
        if not is_dataclass(current):
            raise TestbedError(f"unknown parameter '{name}': {type(obj).__name__}.{head} has no fields")
        return _replace(obj, head, replace_nested(current, path[1:], value, name), name)
    if is_dataclass(current):
        inner = ", ".join(f"{name}.{f.name}" for f in fields(current))
        raise TestbedError(f"'{name}' is a group of parameters; set one of them: {inner}")
    return _replace(obj, head, _checked_value(current, value, name), name)


def _checked_value(current: Any, value: Any, name: str) -> Any:
    """``value`` for a field that now holds ``current``, refused (one line, with an example)
    where its type cannot be that field's: a word for a number, a number for a flag..."""
    if value is None:  # the dataclass says whether its field may be None
        return value
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise TestbedError(f"bad value for '{name}': {value!r} is not True or False; write e.g. {name}=True")
    elif isinstance(current, Real):
        if isinstance(value, bool) or not isinstance(value, Real):
            raise TestbedError(f"bad value for '{name}': {value!r} is not a number; write e.g. {name}={current!r}")
    elif isinstance(current, tuple) and not isinstance(value, tuple):
        if isinstance(value, str) or not isinstance(value, Iterable):
            raise TestbedError(
                f"bad value for '{name}': {value!r} is not a tuple of {len(current)}; write e.g. {name}={current!r}"
            )
        value = tuple(value)
    return value


def _replace(obj: Any, field_name: str, value: Any, name: str) -> Any:
    """``replace(obj, field_name=value)``, the dataclass' own refusal turned into a one-line error."""
    try:
        return replace(obj, **{field_name: value})
    except (ValueError, TypeError) as exc:
        raise TestbedError(f"bad value for '{name}': {exc}; choose a value in its range") from None


def valid_override_names(scenario) -> list[str]:
    """Every name :func:`apply_overrides` accepts for ``scenario``."""

    def leaves(obj, prefix):
        for f in fields(obj):
            value = getattr(obj, f.name)
            if is_dataclass(value):
                yield from leaves(value, f"{prefix}.{f.name}")
            else:
                yield f"{prefix}.{f.name}"

    names = ["duration"]
    if scenario.kind is VehicleKind.QUADROTOR:
        names += ["divergence_distance", "sensors.noise", "disturbance.force", "disturbance.torque"]
        names += ["disturbance.reading"]
        names += [f"model.{f.name}" for f in fields(scenario.model)]
        names += ["faults", "start"]
        if getattr(scenario.reference, "check", True) is False:  # an ellipse
            names += ["reference.attitude"]
        names += list(leaves(scenario.wind, "wind"))
        names += [f"aero.{key}" for key in AERO_KEYS]
        names += [f"sensors.{c.name}.{f}" for c in scenario.sensors.channels for f in SENSOR_FIELDS]
    else:
        names += ["freestream"]
        names += list(leaves(scenario.wind, "wind"))
    for prefix in PARAMETER_PREFIXES:
        names += list(leaves(getattr(scenario, f"{prefix}_params"), prefix))
    return names


def apply_overrides(scenario, overrides: Iterable[tuple[str, Any]]):
    """A copy of ``scenario`` with dotted ``overrides`` (name, value) applied (see the module doc).

    Raises :class:`TestbedError` naming the problem and the valid names."""
    pulses: dict[str, float] = {}
    for name, value in overrides:
        root, _, leaf = name.partition(".")
        if root in PARAMETER_PREFIXES and leaf:
            attr = f"{root}_params"
            scenario = scenario.with_(**{attr: replace_nested(getattr(scenario, attr), leaf.split("."), value, name)})
        elif root == "duration" and not leaf:
            scenario = scenario.with_(duration=_positive(value, name, 2.0))
        elif scenario.kind is VehicleKind.WING and name == "freestream":
            scenario = scenario.with_(freestream=_positive(value, name, 12.0))
        elif scenario.kind is VehicleKind.QUADROTOR and name == "divergence_distance":
            distance = None if value is None else _positive(value, name, 10.0)
            scenario = scenario.with_(divergence_distance=distance)
        elif scenario.kind is VehicleKind.QUADROTOR and root == "model" and leaf:
            scenario = scenario.with_(model=replace_nested(scenario.model, leaf.split("."), value, name))
        elif scenario.kind is VehicleKind.QUADROTOR and root == "disturbance" and leaf in ("force", "torque"):
            pulses[leaf] = _number(value, name, 5.0)
        elif scenario.kind is VehicleKind.QUADROTOR and name == "start":
            scenario = scenario.with_(start=str(value))
        elif scenario.kind is VehicleKind.QUADROTOR and name == "reference.attitude":
            scenario = scenario.with_(reference=_ellipse_attitude(scenario, value))
        elif scenario.kind is VehicleKind.QUADROTOR and name == "disturbance.reading":
            pulses["reading"] = str(value)
        elif scenario.kind is VehicleKind.QUADROTOR and root == "aero":  # docs/MODEL.md#rotor-aerodynamics
            aero = set_aero(scenario.model.rotor_aero, leaf, value)
            scenario = scenario.with_(model=replace(scenario.model, rotor_aero=aero))
        elif root == "wind" and leaf:  # docs/MODEL.md#wind, both vehicles
            scenario = scenario.with_(wind=replace_nested(scenario.wind, leaf.split("."), value, name))
        elif scenario.kind is VehicleKind.QUADROTOR and name == "faults":
            from testbed.harness.faults import parse_faults

            scenario = scenario.with_(faults=scenario.faults + parse_faults(value))
        elif scenario.kind is VehicleKind.QUADROTOR and name == "sensors.noise":
            from testbed.harness.plants.quadrotor_sensors import quadrotor_sensors

            scenario = scenario.with_(sensors=quadrotor_sensors(noise=bool(value)))
        elif scenario.kind is VehicleKind.QUADROTOR and root == "sensors" and leaf.count(".") == 1:
            scenario = scenario.with_(sensors=_set_channel(scenario.sensors, *leaf.split("."), value, name))
        else:
            _refuse(scenario, name)
    if pulses:
        from testbed.harness.scenarios.quadrotor import one_minus_cos_wrench

        scenario = scenario.with_(disturbance=one_minus_cos_wrench(**pulses))
    return scenario


def _ellipse_attitude(scenario, value: Any):
    """The ellipse scenario's reference built by another attitude construction
    (:data:`~testbed.harness.references.ellipses.ATTITUDE_CONSTRUCTIONS`)."""
    from testbed.harness.references.ellipses import ATTITUDE_CONSTRUCTIONS

    reference = scenario.reference
    if not (is_dataclass(reference) and hasattr(reference, "attitude")) or getattr(reference, "check", True):
        raise TestbedError(
            f"'reference.attitude' applies to the Table VIII ellipses (ellipse_*), not to {scenario.name!r}"
        )
    if value not in ATTITUDE_CONSTRUCTIONS:
        raise TestbedError(
            f"bad value for 'reference.attitude': {value!r}; use one of {', '.join(ATTITUDE_CONSTRUCTIONS)}"
        )
    return replace(reference, attitude=str(value))


def _number(value: Any, name: str, example: float) -> float:
    """``value`` as a float, or a one-line error naming ``name`` with an example value."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise TestbedError(f"bad value for '{name}': {value!r} is not a number; write e.g. {name}={example:g}")
    return float(value)


def _positive(value: Any, name: str, example: float) -> float:
    number = _number(value, name, example)
    if not number > 0:
        raise TestbedError(f"bad value for '{name}': {value!r} must be > 0; write e.g. {name}={example:g}")
    return number


def _set_channel(sensors, channel: str, what: str, value: Any, name: str):
    """``sensors`` (a SensorSuiteConfig) with channel ``channel``'s ``what`` (noise_std or bias) set."""
    known = [c.name for c in sensors.channels]
    if channel not in known or what not in SENSOR_FIELDS:
        raise TestbedError(
            f"unknown sensor override '{name}': write sensors.<channel>.<field>, channel one of "
            f"{', '.join(known)}, field one of {', '.join(SENSOR_FIELDS)}"
        )
    if isinstance(value, (tuple, list)):
        value = tuple(_number(v, name, 0.01) for v in value)
    else:
        value = _number(value, name, 0.01)
    chans = tuple(replace(c, **{what: value}) if c.name == channel else c for c in sensors.channels)
    return replace(sensors, channels=chans)


def _refuse(scenario, name: str) -> None:
    bare = name.removeprefix("params.")
    params = scenario.plant_params
    top = bare.split(".")[0]
    if top in {f.name for f in fields(params)}:
        raise TestbedError(
            f"parameter override '{name}' does not say whose parameter it changes: write 'plant.{bare}' "
            f"(what the simulated vehicle is) or 'controller.{bare}' (what the controllers believe)"
        )
    valid = valid_override_names(scenario)
    raise TestbedError(f"unknown sweep parameter '{name}'; valid names: {', '.join(valid)}")


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"plant.mass=0.9"`` -> ``("plant.mass", 0.9)``; values are read as Python literals
    (numbers, booleans, tuples), anything else is kept as a string."""
    import ast

    name, sep, raw = text.partition("=")
    if not sep or not name.strip():
        raise TestbedError(f"override '{text}' must look like NAME=VALUE, e.g. plant.mass=0.9")
    try:
        value = ast.literal_eval(raw.strip())
    except (ValueError, SyntaxError):
        value = raw.strip()
    return name.strip(), value
