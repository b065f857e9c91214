"""Wing INDI (article §IV-C): disturbance estimate (27), optimal deflection (30),
desired accelerations (29) and the incremental target of (31).

All from filtered measurements (``_f``: the suite's 30 Hz Butterworth on every channel), the
nominal parameters and the model's freestream U (the gust is unknown to the controller)::

    d̂     = M q̈_f + C q̇_f + K(q_f) q_f - [-L(x_f, β_f), M_a(x_f, β_f)]        (27)
    β_0    = c_1 β_f + c_2 u_0,   c_1 = e^{-Δt/τ_β},  c_2 = 1 - c_1                (30)
    q̈_d   = M⁻¹ (-C q̇_f - K(q_f) q_f + [-L(x_f, β_0), M_a(x_f, β_0)])          (29)
    B β_d  = M (q̈_d - q̈_f) + B β_f,   B = [-ρU²b c_Lβ, ρU²b² c_mβ]ᵀ            (31')

(31) as printed, ``B β_d = q̈_d - q̈_f + B β_f``, adds accelerations [m/s², rad/s²] to
forces [N, N m]; (31') is the dimensionally consistent form (docs/MODEL.md#departures): multiplying the
acceleration increment by M makes both sides generalised forces. With the same filtered
state in (27) and (29) the right-hand side equals ``B β_0 - d̂`` identically, so β_d asks the
flap to deliver the NMPC's deflection minus the disturbance. q = [h, α]; units N, N m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from controllers.wing.problem import check_speed
from testbed.core import Measurement, TestbedError, wing_model
from testbed.core.sos_filter import ButterworthFilter
from testbed.core.wing_params import WingParams


@dataclass(frozen=True)
class WingFiltered:
    """Filtered signals INDI uses (SI): [h, α, ḣ, α̇, β] and the accelerations ḧ, α̈."""

    h: float  # m
    alpha: float  # rad
    h_dot: float  # m/s
    alpha_dot: float  # rad/s
    beta: float  # rad, flap angle
    h_ddot: float  # m/s², from the carriage accelerometer
    alpha_ddot: float  # rad/s², differentiated filtered pitch rate

    @classmethod
    def from_measurement(cls, measurement: Measurement, *, alpha_ddot: float) -> WingFiltered:
        f = measurement.filtered

        def get(name: str) -> float:
            return float(np.asarray(f[name]).reshape(-1)[0])

        return cls(
            get("plunge"),
            get("pitch"),
            get("plunge_rate"),
            get("pitch_rate"),
            get("flap"),
            get("plunge_acc"),
            float(alpha_ddot),
        )

    @property
    def state(self) -> np.ndarray:
        """[h, α, ḣ, α̇, β] (5,)."""
        return np.array([self.h, self.alpha, self.h_dot, self.alpha_dot, self.beta])

    @property
    def q_ddot(self) -> np.ndarray:
        return np.array([self.h_ddot, self.alpha_ddot])


class RateDifferentiator:
    """α̈_f from the backward difference of the filtered pitch rate [rad/s²].

    The rig has no angular accelerometer, so this is the controllers' own estimate. It adds half
    a sample (5 ms at 100 Hz) of delay; the first call returns ``None`` (no derivative yet).
    """

    def __init__(self, *, channel: str = "pitch_rate") -> None:
        self.channel = channel
        self._last: tuple[float, float] | None = None

    def reset(self) -> None:
        self._last = None

    def __call__(self, measurement: Measurement) -> float | None:
        rate = float(np.asarray(measurement.filtered[self.channel]).reshape(-1)[0])
        last, self._last = self._last, (measurement.time, rate)
        if last is None or measurement.time <= last[0]:
            return None
        return (rate - last[1]) / (measurement.time - last[0])


@dataclass(frozen=True)
class IndiTerms:
    """One INDI evaluation: everything the allocation (32) needs, SI units."""

    disturbance: np.ndarray  # (2,) d̂ [N, N m], (27)
    beta0: float  # rad, β_0 (30)
    q_ddot_d: np.ndarray  # (2,) [m/s², rad/s²], (29)
    effectiveness: np.ndarray  # (2,) B [N/rad, N m/rad]
    target: np.ndarray  # (2,) M (q̈_d - q̈_f) + B β_f [N, N m], right side of (31')
    beta_f: float  # rad, filtered flap angle


class WingINDI:
    """(27), (29), (30), (31') for the nominal ``params`` at freestream ``freestream`` [m/s]."""

    def __init__(self, params: WingParams, *, freestream: float, dt: float) -> None:
        self.params = params
        self.U = check_speed(freestream)
        if not dt > 0:
            raise TestbedError(f"INDI period must be > 0 s, got {dt!r}")
        self.dt = float(dt)
        self.c1 = math.exp(-dt / params.servo_time_constant)
        self.c2 = 1.0 - self.c1
        self.mass = params.mass_matrix
        self._mass_inv = np.linalg.inv(self.mass)
        q = params.air_density * self.U**2 * params.semichord
        self.effectiveness = np.array([-q * params.lift_flap, q * params.semichord * params.moment_flap])

    def _generalised(self, x: np.ndarray, beta: float) -> np.ndarray:
        """-C q̇ - K(q) q + [-L, M_a] at state x with flap angle β (2,) [N, N m]."""
        p = self.params
        h, alpha, h_dot, alpha_dot = x[:4]
        lift, moment = wing_model.aero_loads(p, h_dot, alpha, alpha_dot, beta, self.U)
        return np.array(
            [
                -p.plunge_damping * h_dot - p.plunge_stiffness * h - lift,
                -p.pitch_damping * alpha_dot - wing_model.pitch_stiffness(p, alpha) * alpha + moment,
            ]
        )

    def disturbance(self, f: WingFiltered) -> np.ndarray:
        """(27): d̂ = M q̈_f - (-C q̇_f - K q_f + [-L, M_a](x_f, β_f)), (2,) [N, N m]."""
        return self.mass @ f.q_ddot - self._generalised(f.state, f.beta)

    def optimal_deflection(self, *, beta_f: float, u0: float) -> float:
        """(30): the flap angle one INDI period ahead under the NMPC's u_0 [rad]."""
        return self.c1 * beta_f + self.c2 * u0

    def desired_acceleration(self, f: WingFiltered, beta0: float) -> np.ndarray:
        """(29): q̈_d (2,) [m/s², rad/s²]: the nominal model at x_f with the flap at β_0."""
        return self._mass_inv @ self._generalised(f.state, beta0)

    def step(self, f: WingFiltered, *, u0: float) -> IndiTerms:
        d_hat = self.disturbance(f)
        beta0 = self.optimal_deflection(beta_f=f.beta, u0=u0)
        qdd_d = self.desired_acceleration(f, beta0)
        target = self.mass @ (qdd_d - f.q_ddot) + self.effectiveness * f.beta
        return IndiTerms(d_hat, beta0, qdd_d, self.effectiveness.copy(), target, f.beta)


def flap_coupling(params: WingParams) -> np.ndarray:
    """The flap column of the section's mass matrix at q = 0, [M_hβ, M_αβ] (2,) [kg m, kg m²].

    For the flap body of the MuJoCo plant's flap-inertia feature (mass m_f, centre of mass e_f
    aft of the hinge, inertia I_f about it, hinge x_β aft of the elastic axis; ``WingParams``):
    ``M_hβ = m_f e_f`` and ``M_αβ = I_f + m_f e_f (x_β + e_f)``. The article's model (22) has no
    flap inertia, so this is zero there.
    """
    p = params
    m_e = p.flap_mass * p.flap_cg_offset
    return np.array([m_e, p.flap_inertia_cg + m_e * (p.flap_hinge_offset + p.flap_cg_offset)])


class FlapReactionCorrection:
    """Removes the flap's inertial reaction from the accelerations INDI reads (not in the article;
    the test of the 12 m/s result, docs/results/wing_protocol.md).

    With a flap that has inertia the section obeys ``M q̈ + m_qβ β̈ = Q`` (``m_qβ``:
    :func:`flap_coupling`), so the measured q̈ carries ``-M⁻¹ m_qβ β̈`` and (27) reads the flap's
    own reaction as a disturbance. The correction adds it back, ``q̈' = q̈ + M⁻¹ m_qβ β̈``, from
    the servo model (25) and the controller's own last command: just before a sample the flap
    rate is ``β̇⁻ = (β_c,prev - β)/τ_β`` and ``β̈⁻ = -β̇⁻/τ_β``. The pitch channel (α̈ from the
    difference of the filtered rate) gets the filtered ``β̇⁻``'s difference; the plunge channel (the
    accelerometer) gets the filtered ``β̈⁻``. ``β̇⁻`` goes through the same Butterworth as the
    sensors (``cutoff_hz`` at the INDI rate), so the correction stays synchronised with q̈_f.
    It assumes the flap has the ``WingParams`` inertia: on a plant whose flap is massless
    (``WingFeatures.analytic()``) it adds a reaction that is not there.
    """

    def __init__(self, params: WingParams, *, cutoff_hz: float | None, sample_rate_hz: float) -> None:
        self.tau = params.servo_time_constant
        self.gain = np.linalg.solve(params.mass_matrix, flap_coupling(params))  # (2,) M⁻¹ m_qβ
        self._filter = (
            None
            if cutoff_hz is None
            else ButterworthFilter(
                cutoff_hz=cutoff_hz, sample_rate_hz=sample_rate_hz, dim=1, what="flap-reaction filter (the sensors')"
            )
        )
        self.reset()

    def reset(self) -> None:
        if self._filter is not None:
            self._filter.reset()
        self._last: tuple[float, float] | None = None  # (time [s], filtered β̇⁻ [rad/s])

    def __call__(self, *, time: float, beta_raw: float, beta_c_prev: float) -> np.ndarray | None:
        """The increment [Δḧ, Δα̈] (2,) [m/s², rad/s²] to add to q̈_f at this sample (``time`` [s],
        raw flap angle and the last command [rad]); ``None`` on the first sample (no difference yet,
        as :class:`RateDifferentiator`). Call it every INDI tick."""
        rate = (beta_c_prev - beta_raw) / self.tau
        rate_f = rate if self._filter is None else float(self._filter(np.array([rate]))[0])
        last, self._last = self._last, (time, rate_f)
        if last is None or time <= last[0]:
            return None
        beta_ddot = (rate_f - last[1]) / (time - last[0])  # filtered β̈ over the sample (kicks included)
        return np.array([self.gain[0] * (-rate_f / self.tau), self.gain[1] * beta_ddot])

    @staticmethod
    def apply(f: WingFiltered, delta: np.ndarray) -> WingFiltered:
        """``f`` with its accelerations moved by ``delta`` = [Δḧ, Δα̈]."""
        return replace(f, h_ddot=f.h_ddot + float(delta[0]), alpha_ddot=f.alpha_ddot + float(delta[1]))
