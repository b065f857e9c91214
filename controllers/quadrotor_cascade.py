"""The three quadrotor controllers of the thesis, built from one NMPC stage and the INDI,
allocation and tightening blocks (§VI, §4.2; docs/MODEL.md#controllers):

* ``nmpc``: the NMPC alone at 100 Hz, its optimal thrusts u_0 straight to the rotors;
* ``loosely-coupled`` (the SOTA baseline, Sun et al. 2022, Fig. 4.1): nominal NMPC with nominal
  constraints; T_NMPC used directly as the thrust; attitude-only INDI
  ``τ_c = τ_f + I_v (Ω̇_NMPC - Ω̇_f)`` at 250 Hz; the allocation (56);
* ``tightly-coupled`` (ours): position INDI and tilt-prioritised attitude INDI at 250 Hz, the
  residues (41)-(42) over a 0.03 s sliding window, and the tightened sets (45)-(46) fed to the
  next NMPC solve.

The NMPC sees the filtered state measurements (position, velocity, attitude, gyro: "All state
measurements are filtered by a second-order Butterworth low-pass filter with a 30 Hz cut-off
frequency", §VII-A; `nmpc_states="raw"` is the other option, docs/FINDINGS.md F12), it has no
terminal cost ((40)) and its warm start is the previous plan shifted by the time elapsed since it
was solved; the INDI stages see the filtered channels (accelerometer, gyro, rotor speeds,
attitude), all through the same Butterworth so the increments are synchronised. Both
controllers get exactly the same sensors, filters, NMPC and allocation.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping

import numpy as np

from controllers.allocation import RotorAllocator
from controllers.cascade_config import CascadeConfig
from controllers.indi import (
    AttitudeINDI,
    NmpcSetpoint,
    TiltPrioritizedINDI,
    laws,
    native,
)
from controllers.nmpc_stage import NmpcStage, _signals_from
from controllers.tightening import ConstraintTightener, input_residue, torque_residue
from testbed.core import Command, Measurement
from testbed.core.compiled_steps import TICK_NEW, CompiledTick
from testbed.core.quadrotor_params import QuadrotorParams

log = logging.getLogger(__name__)


# what an INDI sample reports (Command.info) and where it sits in the tick's outputs (native.Y): one
# spec for the info dicts of the Python calls and the info columns of the compiled segment's rows
_SAMPLE_INFO = tuple(
    (name, native.Y[out])
    for name, out in (
        ("thrust_cmd", "thrust"),
        ("thrust_nmpc", "thrust_nmpc"),
        ("force_ext", "force_ext"),
        ("torque_ext", "torque_ext"),
        ("alloc_saturated", "saturated"),
    )
)
_SETS_INFO = ("rate_bound_min", "rate_floor_hit", "u_hi_tightened")  # the tightened sets' report


def _info_of(spec, row: np.ndarray, values: list) -> dict:
    """The info dict of the keys ``spec`` ((name, where) pairs) from an outputs row and its values
    as floats: scalars as floats, vectors as copies."""
    return {name: values[where] if type(where) is int else row[where].copy() for name, where in spec}


class NMPCController:
    """``nmpc``: the NMPC alone, thrusts straight to the rotors (100 Hz, held)."""

    name = "nmpc"

    def __init__(self, params: QuadrotorParams = QuadrotorParams(), config: CascadeConfig = CascadeConfig()) -> None:
        self.params = params
        self.config = config
        self.period = config.nmpc_period
        self.nmpc = NmpcStage(params, config)

    def reset(self, *, t0: float, measurement: Measurement, reference) -> None:
        self.nmpc.reset()

    def compute(self, t: float, measurement: Measurement, reference) -> Command:
        sol = self.nmpc.solve(t, self.nmpc.state(measurement), reference)
        p = self.params
        u = np.clip(sol.u_plan[0], p.thrust_min, p.thrust_max)
        return Command(np.sqrt(u / p.thrust_coeff), self.nmpc.info(sol))


class _IndiCascade:
    """NMPC at ``nmpc_period`` over an INDI inner loop and the allocation at ``indi_period``.

    100 Hz and 250 Hz share no period, so the loop calls this controller at their greatest
    common period (2 ms) and each stage runs when its own period comes round; between INDI
    updates the same Command is returned (held)."""

    name = "cascade"

    def __init__(self, params: QuadrotorParams, config: CascadeConfig, inner) -> None:
        self.params = params
        self.config = config
        nmpc_us, indi_us = round(config.nmpc_period * 1e6), round(config.indi_period * 1e6)
        base_us = math.gcd(nmpc_us, indi_us)
        self.period = base_us * 1e-6
        self._nmpc_every, self._indi_every = nmpc_us // base_us, indi_us // base_us
        laws.calls_due(0, self._nmpc_every, self._indi_every)  # compiled (or loaded) now, not in the first call
        self.nmpc = NmpcStage(params, config)
        self.inner = inner
        self.allocator = RotorAllocator(params, config.allocation)
        self._tick = 0
        self._command: Command | None = None
        # the fused INDI tick (controllers/indi/native.py), None: the API path (the same laws one by one)
        self.native = (
            native.NativeTick.build(
                params,
                dt=config.indi_period,
                gains=inner.gains if isinstance(inner, TiltPrioritizedINDI) else None,
                allocation=config.allocation,
                rotor_acceleration_term=inner._rotor.rotor_acceleration_term,
            )
            if type(inner) in (TiltPrioritizedINDI, AttitudeINDI)
            else None
        )
        self._tilt_prioritised = isinstance(inner, TiltPrioritizedINDI)  # the tick reports its trigger
        # the compiled sample's outputs at a Python call (_compiled_sample)
        self._sample_command, self._sample_row = np.zeros(4), np.zeros(laws.ROW_SIZE)
        self._cascade_sample = laws.cascade_sample
        if self.native is not None:  # compiled, or loaded from numba's cache, now rather than in the loop
            self._warm_cascade_sample()

    def reset(self, *, t0: float, measurement: Measurement, reference) -> None:
        self.nmpc.reset()
        f = measurement.filtered
        self.inner.reset(rotor_speed=f["rotor_speed"], rate=f["gyro"])
        self.allocator.reset(omega_prev=measurement.filtered["rotor_speed"])
        self._python_to_native()
        self._tick = 0
        self._command = None

    def _nmpc_bounds(self) -> dict:
        return {}

    def _after_allocation(self, t: float, cmd, alloc, setpoint: NmpcSetpoint) -> dict:
        return {}

    def _residue_info(self, t: float, tau_res: float, u_res: float, triggered: bool | None) -> dict:
        return {}

    def compute(self, t: float, measurement: Measurement, reference) -> Command:
        info: dict = {}
        tick = self._tick
        self._tick += 1
        nmpc_due, indi_due = laws.calls_due(tick, self._nmpc_every, self._indi_every)
        if nmpc_due:
            sol = self.nmpc.solve(t, self.nmpc.state(measurement), reference, **self._nmpc_bounds())
            info.update(self.nmpc.info(sol))
        if not indi_due and self._command is not None:
            if info:  # an NMPC solve between INDI samples: report it, keep the held command
                self._command = Command(self._command.values, info)
            return self._command
        step = None if self.native is None else self._indi_sample(t, measurement)
        if step is None:
            setpoint = self.nmpc.setpoint(t)
            self._native_to_python()
            step = self._indi_python(t, measurement, setpoint)
            self._python_to_native()
        omega, indi_info = step
        info.update(indi_info)
        self._command = Command(omega, info)
        return self._command

    def _indi_python(self, t: float, measurement: Measurement, setpoint: NmpcSetpoint) -> tuple[np.ndarray, dict]:
        """One INDI sample on the API path: inner loop, allocation, residues -> (ω_c, info)."""
        cmd = self.inner.step(signals=_signals_from(measurement), setpoint=setpoint)
        alloc = self.allocator.allocate(thrust=cmd.thrust, torque=cmd.torque)
        info = {
            "thrust_cmd": cmd.thrust,
            "thrust_nmpc": cmd.thrust_nmpc,
            "force_ext": cmd.disturbance.force,
            "torque_ext": cmd.disturbance.torque,
            "alloc_saturated": float(alloc.info["n_saturated"] > 0),
        }
        info.update(self._after_allocation(t, cmd, alloc, setpoint))
        return alloc.omega, info

    def _indi_sample(self, t: float, measurement: Measurement) -> tuple[np.ndarray, dict] | None:
        """The INDI sample at time t with the NMPC plan's setpoint in one compiled call: the compiled
        segment's own (:meth:`_compiled_sample`), or where that hands it back (the saturated path,
        an invalid input) :meth:`controllers.indi.native.NativeTick.sample`; None where the API
        path must run it (an invalid input: it raises or holds as it always did). The flights'
        path; the same sample as :meth:`_indi_native` given ``self.nmpc.setpoint(t)``."""
        f = measurement.filtered
        sample = self._compiled_sample(t, f)
        if sample is not None:
            return sample
        thrusts, x0, x1, s = self.nmpc.plan_point(t)
        code = self.native.sample(f["accelerometer"], f["gyro"], f["rotor_speed"], f["attitude"], thrusts, x0, x1, s)
        return None if code == native.INVALID else self._native_outputs(t, code, thrusts)

    def _indi_native(
        self, t: float, measurement: Measurement, setpoint: NmpcSetpoint
    ) -> tuple[np.ndarray, dict] | None:
        """The same sample in one compiled call (:mod:`controllers.indi.native`) on a given
        setpoint; None where the API path must run it (an invalid input: it raises or holds as
        it always did)."""
        f = measurement.filtered
        code = self.native.step(
            specific_force=f["accelerometer"],
            rate=f["gyro"],
            rotor_speed=f["rotor_speed"],
            quat=f["attitude"],
            thrusts=setpoint.thrusts,
            setpoint_rate=setpoint.rate,
            setpoint_quat=setpoint.quat,
        )
        if code == native.INVALID:
            return None
        if code == native.OK:
            self.native.outputs[native.Y["saturated"]] = self._saturated(self.native.outputs[native.Y["omega"]])
        return self._native_outputs(t, code, setpoint.thrusts)

    def _compiled_sample(self, t: float, filtered: Mapping[str, np.ndarray]) -> tuple[np.ndarray, dict] | None:
        """The sample at t on the filtered channels as the compiled segment takes it
        (:func:`laws.cascade_sample` on the current plan: its residues pushed into the window where
        it is in the workspace) -> (ω_c, its row's info); None where the Python path must run it
        (the saturated path, an invalid input: the tick's state as it was)."""
        self.nmpc.write_plan(self.native.workspace)
        row = self._sample_row
        code = self._cascade_sample(
            t, filtered["accelerometer"], filtered["gyro"], filtered["rotor_speed"], filtered["attitude"],
            self._sample_command, row, self.native.workspace, self.native.parameters.view(np.uint8),
        )  # fmt: skip
        if code != TICK_NEW:
            return None
        if not self._residues_in_tick:
            self._record_residues(np.array((t,)), row[None])
        return self._sample_command.copy(), self._row_info(row)

    def _warm_cascade_sample(self) -> None:
        """:func:`laws.cascade_sample` called once on scratch arrays (nothing kept): a level vehicle
        on a level plan, so no 0/0 even where the laws run interpreted."""
        W = np.zeros(laws.W_SIZE)
        W[laws.W_STAGE_DT] = 1.0
        W[laws.W_X0 + 6] = W[laws.W_X1 + 6] = 1.0
        three, level = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
        parameters = self.native.parameters.view(np.uint8)
        self._cascade_sample(0.0, three, three, np.zeros(4), level, np.zeros(4), np.zeros(laws.ROW_SIZE), W, parameters)

    def _native_outputs(self, t: float, code: int, thrusts_nmpc: np.ndarray) -> tuple[np.ndarray, dict]:
        """(ω_c, info) of the compiled sample that returned ``code`` (OK or SATURATED, its outputs
        in the tick's arrays) on the NMPC thrusts u_0 (4,) [N]; on SATURATED the allocation's
        saturated path runs here."""
        nt = self.native
        y, Y = nt.outputs, native.Y
        if code != native.SATURATED:
            return self._exact_outputs(t, y)
        v = y.tolist()
        # the allocation's saturated path, in Python
        self.allocator.reset(omega_prev=nt.state[native.S_CMD])
        alloc = self.allocator.allocate(thrust=v[Y["thrust"]], torque=y[Y["torque"]].copy())
        nt.state[native.S_CMD] = alloc.omega
        torque_ext = y[Y["torque_ext"]].copy()
        tau_res = torque_residue(
            inertia=self.params.inertia_matrix,
            torque_ext=torque_ext,
            torque_alloc=alloc.wrench[1:4],
            torque_nmpc=y[Y["torque_nmpc"]].copy(),
        )
        u_res = input_residue(thrusts_cmd=alloc.thrusts, thrusts_nmpc=thrusts_nmpc)
        return alloc.omega, self._sample_info(t, y, v, torque_ext, tau_res, u_res, self._saturated(alloc.omega))

    def _exact_outputs(self, t: float, y: np.ndarray) -> tuple[np.ndarray, dict]:
        """(ω_c, info) of a sample on the allocation's exact path, from the tick's outputs ``y``
        (layout ``native.Y``): the fused sample's, or a row of the compiled segment's."""
        Y = native.Y
        v = y.tolist()  # the scalar outputs as Python floats in one call (the values float(y[i]) gives)
        info = self._sample_info(t, y, v, y[Y["torque_ext"]].copy(), v[Y["tau_res"]], v[Y["u_res"]], v[Y["saturated"]])
        return y[Y["omega"]].copy(), info

    def _sample_info(
        self, t: float, y: np.ndarray, v: list, torque_ext: np.ndarray, tau_res: float, u_res: float, saturated: float
    ) -> dict:
        """The info of an INDI sample from the tick's outputs ``y`` (``v``: the same as floats), its
        residues and saturation flag."""
        info = _info_of(_SAMPLE_INFO, y, v)
        info["torque_ext"], info["alloc_saturated"] = torque_ext, saturated
        triggered = bool(v[native.Y["triggered"]]) if self._tilt_prioritised else None
        info.update(self._residue_info(t, tau_res, u_res, triggered))
        return info

    def _info_columns(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """The info of the samples of the compiled segment's ``rows`` (k, laws.ROW_SIZE), as columns:
        what :meth:`_sample_info` gives each on the exact path (:meth:`_row_info`: one of them)."""
        return {name: rows[:, where] for name, where in self._info_spec}

    def _row_info(self, row: np.ndarray) -> dict:
        """The info of one row of the compiled segment (laws.ROW_SIZE,), from :attr:`_info_spec`."""
        return _info_of(self._info_spec, row, row.tolist())

    _info_spec = _SAMPLE_INFO  # where each info key of an exact-path sample sits in a segment row, in order

    # True where the compiled samples' residues need no Python call (none kept, or the tick keeps them)
    _residues_in_tick = True

    def _record_residues(self, times: np.ndarray, rows: np.ndarray) -> None:
        """The residues of the compiled samples at ``times`` (k,) [s], rows (k, laws.ROW_SIZE), handed to
        the Python objects that keep them (called where :attr:`_residues_in_tick` is False)."""

    # --- the compiled segment (testbed/core/compiled_steps.py) ------------------------------
    _SEGMENT_CHANNELS = ("accelerometer", "gyro", "rotor_speed", "attitude")  # the order of laws.W_CHANNELS

    def compiled_tick(self, channels: Mapping[str, slice]) -> CompiledTick | None:
        """The calls between NMPC solves as one compiled function (:func:`laws.cascade_tick`), on a
        measurement whose channels lie at ``channels`` (name -> slice of the stacked vector); None
        where the fused tick is off or a channel the tick reads is missing or of another size."""
        if self.native is None:
            return None
        sizes = {"accelerometer": 3, "gyro": 3, "rotor_speed": 4, "attitude": 4}
        if any(name not in channels or channels[name].stop - channels[name].start != n for name, n in sizes.items()):
            return None
        W = self.native.workspace
        W[laws.W_NMPC_EVERY], W[laws.W_INDI_EVERY] = self._nmpc_every, self._indi_every
        for i, name in enumerate(self._SEGMENT_CHANNELS):
            W[laws.W_CHANNELS + i] = channels[name].start
        return CompiledTick(
            fn=laws.cascade_tick,
            workspace=W,
            parameters=self.native.parameters.view(np.uint8),
            row_size=laws.ROW_SIZE,
            prepare=self._segment_prepare,
            finish=self._segment_finish,
            info_columns=self._info_columns,
        )

    def _segment_prepare(self) -> int:
        self.nmpc.write_plan(self.native.workspace)
        return self._tick

    def _segment_finish(self, calls: int, times: np.ndarray, rows: np.ndarray) -> tuple[Command, None]:
        """The segment's calls into the Python objects: the call count, the residues' record and the
        command held; -> (that command, None: the log takes the rows' :meth:`_info_columns`)."""
        self._tick += calls
        if rows.shape[0]:
            if not self._residues_in_tick:
                self._record_residues(times, rows)
            last = rows[-1]
            self._command = Command(last[native.Y["omega"]].copy(), self._row_info(last))
        return self._command, None

    def _saturated(self, omega: np.ndarray) -> float:
        """1.0 where a rotor command sits on a speed bound (the allocation's ``n_saturated > 0``)."""
        return self.allocator.saturated(omega)

    def _native_to_python(self) -> None:
        """Hand the fused tick's state to the API objects (before an API-path sample)."""
        if self.native is None:
            return
        s = self.native.state
        rotor_speed = s[native.S_W] if s[native.S_HAVE_W] else None
        self.inner.reset(rotor_speed=rotor_speed, rate=s[native.S_G] if s[native.S_HAVE_G] else None)
        self.allocator.reset(omega_prev=s[native.S_CMD])  # within the speed bounds: the clip keeps it

    def _python_to_native(self) -> None:
        """Seed the fused tick's state from the API objects (after reset or an API-path sample)."""
        if self.native is None:
            return
        rotor_speed, rate = self.inner.difference_state
        self.native.seed(rotor_speed=rotor_speed, rate=rate, omega_prev=self.allocator.omega_prev)


class LooselyCoupledController(_IndiCascade):
    """``loosely-coupled``: the SOTA baseline of Sun et al. 2022 (thesis Fig. 4.1)."""

    name = "loosely-coupled"

    def __init__(self, params: QuadrotorParams = QuadrotorParams(), config: CascadeConfig = CascadeConfig()) -> None:
        super().__init__(params, config, AttitudeINDI(params, dt=config.indi_period))


class TightlyCoupledController(_IndiCascade):
    """``tightly-coupled``: ours, with residue-driven constraint tightening."""

    name = "tightly-coupled"

    def __init__(self, params: QuadrotorParams = QuadrotorParams(), config: CascadeConfig = CascadeConfig()) -> None:
        super().__init__(params, config, TiltPrioritizedINDI(params, dt=config.indi_period, gains=config.gains))
        window = config.tightening.window
        # the residues' window in the fused tick's workspace, where the compiled sample pushes into it,
        # if it holds every sample the window can span (one an INDI period)
        self._residues_in_tick = (
            self.native is not None and math.ceil(window / config.indi_period) + 2 <= laws.WINDOW_CAPACITY
        )
        storage = self.native.window_storage(window) if self._residues_in_tick else None
        self.tightener = ConstraintTightener(params, config.tightening, storage=storage)
        self._sets_info: dict = {}  # the last sets' info (none before the first solve)

    def reset(self, *, t0: float, measurement: Measurement, reference) -> None:
        super().reset(t0=t0, measurement=measurement, reference=reference)
        self.tightener.reset()
        self._sets_info = {}

    def _nmpc_bounds(self) -> dict:
        sets = self.tightener.sets()
        bound = sets.rate.bound
        # what every INDI sample until the next solve reports of these sets (computed once here;
        # on Python floats and tuples: each numpy call on these short arrays costs more than the work)
        report = (
            min(bound.tolist()),  # = float(bound.min()) of the finite bounds
            float(sets.rate.floor_stages > 0),  # = .any() of floor_hit
            sets.inputs.hi,
        )
        self._sets_info = dict(zip(_SETS_INFO, report))
        if self.native is not None:  # what the compiled segment's samples report (laws.W_SETS)
            self.native.workspace[laws.W_SETS : laws.W_SETS + 3] = report
        if self.config.input_set == "nominal":
            return {"rate_bound": bound[1:]}
        lo, hi = sets.inputs.lo, sets.inputs.hi
        return {"rate_bound": bound[1:], "u_bounds": (np.array((lo, lo, lo, lo)), np.array((hi, hi, hi, hi)))}

    def _after_allocation(self, t: float, cmd, alloc, setpoint: NmpcSetpoint) -> dict:
        tau_res = torque_residue(
            inertia=self.params.inertia_matrix,
            torque_ext=cmd.disturbance.torque,
            torque_alloc=alloc.wrench[1:4],
            torque_nmpc=cmd.torque_nmpc,
        )
        u_res = input_residue(thrusts_cmd=alloc.thrusts, thrusts_nmpc=setpoint.thrusts)
        return self._residue_info(t, tau_res, u_res, None if cmd.tilt is None else cmd.tilt.triggered)

    # the sample's keys, then :meth:`_residue_info`'s: the residues, the sets' report, the trigger
    _info_spec = (
        *_SAMPLE_INFO,
        ("tau_res", laws.Y_TAU_RES),
        ("u_res", laws.Y_U_RES),
        *((name, laws.ROW_SETS + i) for i, name in enumerate(_SETS_INFO)),
        ("tilt_triggered", laws.Y_TRIGGERED),
    )

    def _record_residues(self, times: np.ndarray, rows: np.ndarray) -> None:
        self.tightener.update_many(times, rows[:, laws.Y_TAU_RES : laws.Y_U_RES + 1])  # (τ_res, u_res) adjacent

    def _residue_info(self, t: float, tau_res: float, u_res: float, triggered: bool | None) -> dict:
        """Record the residues (41)-(42) of the sample at t; -> their info and the current sets'."""
        self.tightener.update(t=t, torque_residue=tau_res, input_residue=u_res)
        info = {"tau_res": tau_res, "u_res": u_res}
        info.update(self._sets_info)
        if triggered is not None:
            info["tilt_triggered"] = float(triggered)
        return info
