"""The quadrotor's INDI laws, thesis (47)-(56), the residues (41)-(42) and the tightened rate bound
(45): their one source.

Each law is a small function on float64 arrays (shapes in the docstrings), compiled by numba
(:func:`testbed.core.jit.compile_module` at the end of this file; interpreted where numba is
missing). The flight runs them fused in :func:`indi_tick`, one compiled call per INDI sample;
the readable API around them
(:mod:`controllers.indi.estimation`, ``position``, ``attitude``, ``inner_loop``, the exact path
of :class:`controllers.allocation.RotorAllocator`, the residues of :mod:`controllers.tightening`)
calls the same functions and wraps their results in dataclasses. A test or a mutant of a law
therefore reaches what the flights run.

Conventions (docs/MODEL.md): inertial z up, g = [0, 0, -9.81] m/s², quaternions [w, x, y, z]
body -> inertial, rates and torques in the body frame, the inertia diagonal (principal axes,
``I`` (3,) [kg m²]). Sums are written out left to right, so compiled and interpreted runs round
alike (numba adds no fused multiply-adds).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.sliding_window import window_push
from testbed.core.compiled_steps import TICK_EXIT, TICK_HELD, TICK_NEW
from testbed.core.jit import compile_module, compiled_function
from testbed.core.quadrotor_params import GRAVITY

SINGULAR_TILT = 1e-9  # below this sqrt(q0² + q3²) the tilt is 180 deg and its axis is free
MIN_THRUST_NORM = 1e-9  # N: below this the thrust direction is undefined
MIN_QUAT_NORM = 1e-12  # a quaternion shorter than this is invalid

# tick return codes
TICK_OK = 0
TICK_SATURATED = 1  # INDI done and committed; the allocation's exact path has no solution
TICK_INVALID = -1  # a non-finite or invalid input: nothing committed (the API path raises or holds)


# --------------------------------------------------------------------------- small algebra
def dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def dot4(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]


def cross(a, b):
    """a × b, (3,)."""
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


def all_finite(v) -> bool:
    for x in v:
        if not math.isfinite(x):
            return False
    return True


def quat_multiply(p, q):
    """Hamilton product p ⊗ q, (4,)."""
    out = np.empty(4)
    out[0] = p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3]
    out[1] = p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2]
    out[2] = p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1]
    out[3] = p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0]
    return out


def rotation_matrix(q):
    """R(q) (3, 3), body -> inertial, of a unit quaternion."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    R[1, 0], R[1, 1], R[1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    R[2, 0], R[2, 1], R[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return R


def matvec4(G, u):
    """G u (4,) of a (4, 4) matrix, e.g. the mixer G1 on thrusts."""
    out = np.empty(4)
    for r in range(4):
        out[r] = dot4(G[r], u)
    return out


def matvec3(R, v):
    out = np.empty(3)
    for i in range(3):
        out[i] = R[i, 0] * v[0] + R[i, 1] * v[1] + R[i, 2] * v[2]
    return out


def unit_quaternion(q):
    """q / |q| (4,), all NaN where q is not finite or shorter than MIN_QUAT_NORM."""
    n = math.sqrt(dot4(q, q))
    out = np.empty(4)
    for i in range(4):
        out[i] = q[i] / n if math.isfinite(n) and n >= MIN_QUAT_NORM else math.nan
    return out


def plan_setpoint(x0, x1, s):
    """The NMPC plan's body rate (3,) [rad/s] and unit attitude (4,) at the fraction ``s`` in [0, 1]
    of its first stage: ``x = (1 - s) x_0 + s x_1`` of the plan's states x_0, x_1 (13,) (layout
    ``[ζ, v, q, Ω]``), its attitude made unit (:func:`unit_quaternion`)."""
    g = 1.0 - s
    x = np.empty(7)
    for i in range(7):
        x[i] = g * x0[6 + i] + s * x1[6 + i]
    return x[4:7].copy(), unit_quaternion(x[0:4])


def wrap_angle(a: float) -> float:
    """a wrapped to [-π, π) [rad]."""
    return (a + math.pi) % (2 * math.pi) - math.pi


# --------------------------------------------------------------------------- estimation (47)-(49)
def backward_difference(value, previous, dt):
    """(49)'s ``(x_k - x_{k-1}) / Δt`` (n,) [unit/s]."""
    return (value - previous) / dt


def specific_force_to_acceleration(R, specific_force):
    """``v̇ = R f_B + g`` (3,) [m/s²], inertial."""
    out = matvec3(R, specific_force)
    out[2] = out[2] - GRAVITY
    return out


def rotor_wrench(G1, G2z, thrust_coeff, rotor_speed, rotor_speed_dot, rotor_acceleration_term):
    """(49) ``[T_f; τ_f] = G1 c_t ω_f∘² + G2 ω̇_f`` (4,) [N, N m]; ``G2z`` the yaw row of G2 (the
    others are zero), ``rotor_speed_dot`` ω̇_f (4,) [rad/s²] by (49)'s finite difference."""
    u = np.empty(4)
    for i in range(4):
        u[i] = thrust_coeff * (rotor_speed[i] * rotor_speed[i])
    wrench = matvec4(G1, u)
    if rotor_acceleration_term:
        wrench[3] = wrench[3] + dot4(G2z, rotor_speed_dot)
    return wrench


def force_disturbance(mass, R, specific_force, rotor_thrust):
    """(47) ``T_ext = m (v̇_f - g) - T_f z_B = m R f_B - T_f z_B`` (3,) [N], inertial."""
    Rf = matvec3(R, specific_force)
    out = np.empty(3)
    for i in range(3):
        out[i] = mass * Rf[i] - rotor_thrust * R[i, 2]
    return out


def torque_disturbance(I, rate, rate_dot, rotor_torque):
    """(48) ``τ_ext = I Ω̇_f - τ_f + Ω_f × I Ω_f`` (3,) [N m], body frame."""
    gyroscopic = cross(rate, I * rate)
    out = np.empty(3)
    for i in range(3):
        out[i] = I[i] * rate_dot[i] - rotor_torque[i] + gyroscopic[i]
    return out


# --------------------------------------------------------------------------- position (50), (52), (54)
def desired_acceleration(mass, thrust_nmpc, R):
    """(50) ``v̇_d = T_NMPC z_B / m + g`` (3,) [m/s²], inertial."""
    out = np.empty(3)
    for i in range(3):
        out[i] = thrust_nmpc * R[i, 2] / mass
    out[2] = out[2] - GRAVITY
    return out


def thrust_vector(mass, thrust_nmpc, R, specific_force, rotor_thrust):
    """(52) ``T_c z_B(q_c) = m (v̇_d - v̇_f) + T_f z_B`` with v̇_d of (50) and v̇_f of the
    accelerometer, and (54) ``T_c = ||·||`` -> (vector (3,) [N], magnitude [N], direction (3,)
    unit; the current body z where the vector vanishes)."""
    v_dot_d = desired_acceleration(mass, thrust_nmpc, R)
    v_dot_f = specific_force_to_acceleration(R, specific_force)
    vector = np.empty(3)
    for i in range(3):
        vector[i] = mass * (v_dot_d[i] - v_dot_f[i]) + rotor_thrust * R[i, 2]
    magnitude = math.sqrt(dot3(vector, vector))
    direction = np.empty(3)
    for i in range(3):
        direction[i] = vector[i] / magnitude if magnitude > MIN_THRUST_NORM else R[i, 2]
    return vector, magnitude, direction


# --------------------------------------------------------------------------- attitude (51), (53), (55)
def shortest_rotation(a_in, b_in):
    """Unit quaternion (4,) of the smallest rotation taking the direction of ``a_in`` to that of
    ``b_in`` (3,). Antiparallel: about a × x, or a × y where a is along x."""
    na, nb = math.sqrt(dot3(a_in, a_in)), math.sqrt(dot3(b_in, b_in))
    a, b = a_in / na, b_in / nb
    cos = dot3(a, b)
    q = np.empty(4)
    if cos < -1.0 + 1e-12:  # antiparallel: any perpendicular axis
        perp = cross(a, np.array([1.0, 0.0, 0.0]))
        if math.sqrt(dot3(perp, perp)) < 1e-6:
            perp = cross(a, np.array([0.0, 1.0, 0.0]))
        n = math.sqrt(dot3(perp, perp))
        q[0], q[1], q[2], q[3] = 0.0, perp[0] / n, perp[1] / n, perp[2] / n
        return q
    c = cross(a, b)
    q[0], q[1], q[2], q[3] = 1.0 + cos, c[0], c[1], c[2]
    n = math.sqrt(dot4(q, q))
    return q / n


def commanded_attitude(direction, heading):
    """q_c of (52) (4,): body z along ``direction`` (3,), reached from ``heading`` (4,) by the
    smallest tilt, so q_c keeps its yaw. NaN where ``heading`` is invalid."""
    q_h = unit_quaternion(heading)
    R_h = rotation_matrix(q_h)
    z_h = np.array([R_h[0, 2], R_h[1, 2], R_h[2, 2]])
    return quat_multiply(shortest_rotation(z_h, direction), q_h)


def attitude_error(q_cmd, q_meas):
    """Body-frame error ``q_e = q_f⁻¹ ⊗ q_c`` (4,), so that R(q_c) = R(q_f) R(q_e)."""
    qf = unit_quaternion(q_meas)
    conj = np.array([qf[0], -qf[1], -qf[2], -qf[3]])
    return quat_multiply(conj, unit_quaternion(q_cmd))


def decompose_attitude_error(q_e):
    """(4.19)-(4.21) of an error quaternion (either sign, normalised here) -> (q_red (4,),
    q_yaw (4,), tilt angle ∈ [0, π], yaw angle ∈ [-π, π) [rad]) with q_e = q_red ⊗ q_yaw. At a
    180-degree tilt (q0 = q3 = 0) the tilt axis is the error's own (x, y) and the yaw is zero."""
    u = unit_quaternion(q_e)
    q0, q1, q2, q3 = u[0], u[1], u[2], u[3]
    n = math.hypot(q0, q3)
    if n < SINGULAR_TILT:
        h = math.hypot(q1, q2)
        reduced = np.array([0.0, q1 / h, q2 / h, 0.0])
        yaw = np.array([1.0, 0.0, 0.0, 0.0])
    else:
        reduced = np.array([(n * n) / n, (q0 * q1 - q2 * q3) / n, (q0 * q2 + q1 * q3) / n, 0.0])
        yaw = np.array([q0 / n, 0.0, 0.0, q3 / n])
    tilt_angle = 2.0 * math.atan2(math.hypot(reduced[1], reduced[2]), reduced[0])
    yaw_angle = wrap_angle(2.0 * math.atan2(yaw[3], yaw[0]))
    return reduced, yaw, tilt_angle, yaw_angle


def desired_rate_acceleration(I, torque_nmpc, rate):
    """(51) ``Ω̇_d = I⁻¹ (τ_NMPC - Ω_f × I Ω_f)`` (3,) [rad/s²]."""
    gyroscopic = cross(rate, I * rate)
    out = np.empty(3)
    for i in range(3):
        out[i] = (torque_nmpc[i] - gyroscopic[i]) / I[i]
    return out


def tilt_prioritized_acceleration(
    k_r, k_y, rho, k_omega, normalise, torque_floor, flip_angle, I, reduced, tilt_angle, yaw_angle, rate_error,
    rate_dot_ff, torque_ext,
):  # fmt: skip
    """(55) ``Ω̇_c = 2 k_r q̂_red + 2 k_y sin(ρ α_y / 2) n_z + K_Ω Ω_e + Ω̇_d`` with the §4.4.1
    safeguards: the tilt terms scaled by |τ_ext| / |τ_tilt| (never below ``torque_floor`` [N m])
    when ``normalise`` and |τ_tilt| ≥ that cap, and off above ``flip_angle`` [rad] of tilt.

    ``k_omega`` (3,) [1/s]; ``reduced`` q_red (4,) with its angles [rad]; ``rate_error`` Ω_e
    (3,) [rad/s]; ``rate_dot_ff`` Ω̇_d (3,) [rad/s²]; ``torque_ext`` τ_ext (3,) [N m] ->
    (Ω̇_c (3,), the scaled tilt terms (3,) [rad/s²], their torque I a (3,) [N m], the scale
    ∈ [0, 1], triggered)."""
    triggered = tilt_angle > flip_angle
    accel = np.zeros(3)
    if not triggered:
        yaw_term = 2.0 * k_y * math.sin(rho * yaw_angle / 2.0)
        for i in range(3):
            extra = yaw_term if i == 2 else 0.0
            accel[i] = 2.0 * k_r * reduced[1 + i] + extra + k_omega[i] * rate_error[i]
    tilt_torque = I * accel
    tilt_norm = math.sqrt(dot3(tilt_torque, tilt_torque))
    scale = 1.0
    if normalise and tilt_norm > 0.0:
        cap = max(math.sqrt(dot3(torque_ext, torque_ext)), torque_floor)
        if tilt_norm >= cap:
            scale = cap / tilt_norm
    return scale * accel + rate_dot_ff, scale * accel, scale * tilt_torque, scale, triggered


def torque_command(I, rate_dot_cmd, rate_dot, rotor_torque):
    """(53) ``τ_c = τ_f + I (Ω̇_c - Ω̇_f)`` (3,) [N m]."""
    out = np.empty(3)
    for i in range(3):
        out[i] = rotor_torque[i] + I[i] * (rate_dot_cmd[i] - rate_dot[i])
    return out


# --------------------------------------------------------------------------- allocation (56), exact path
def yaw_mismatch(lam, u_a, spin, G1_yaw, K_yaw, thrust_coeff, yaw, omega_prev):
    """Yaw-row residual (model minus demand) along ``u = u_a + λ s`` [N m]: increasing in λ.
    ``K_yaw``: the yaw row of G2 / Δt (zero with the G2 term off)."""
    u, d = np.empty(4), np.empty(4)
    for i in range(4):
        u[i] = max(u_a[i] + lam * spin[i], 0.0)
        d[i] = math.sqrt(u[i] / thrust_coeff) - omega_prev[i]
    return dot4(G1_yaw, u) + dot4(K_yaw, d) - yaw


def brent_root(lo, hi, f_lo, f_hi, u_a, spin, G1_yaw, K_yaw, thrust_coeff, yaw, omega_prev):
    """The root of :func:`yaw_mismatch` on [lo, hi] (f(lo) < 0 < f(hi)) by Brent's method
    (inverse quadratic interpolation, secant, bisection), to 1e-14 + 4 eps |λ| -> (λ, iterations)."""
    xtol, rtol = 1e-14, 4 * 2.220446049250313e-16
    xa, xb, fa, fb = lo, hi, f_lo, f_hi
    xc, fc, d, e = 0.0, 0.0, 0.0, 0.0
    it = 0
    for it in range(1, 101):  # noqa: B007 (returned)
        if fa != 0 and fb != 0 and (fa < 0) != (fb < 0):  # the bracket is [xa, xb]
            xc, fc = xa, fa
            d = e = xb - xa
        if abs(fc) < abs(fb):  # keep the best estimate in xb
            xa, xb, xc = xb, xc, xb
            fa, fb, fc = fb, fc, fb
        tol = (xtol + rtol * abs(xb)) / 2
        half = (xc - xb) / 2
        if fb == 0 or abs(half) < tol:
            break
        if abs(e) > tol and abs(fb) < abs(fa):
            if xa == xc:  # secant
                step = -fb * (xb - xa) / (fb - fa)
            else:  # inverse quadratic interpolation through the three points
                da, dc = (fa - fb) / (xa - xb), (fc - fb) / (xc - xb)
                step = -fb * (fc * dc - fa * da) / (dc * da * (fc - fa))
            if 2 * abs(step) < min(abs(e), 3 * abs(half) - tol):
                e, d = d, step
            else:
                e = d = half
        else:
            e = d = half
        xa, fa = xb, fb
        xb += d if abs(d) > tol else (tol if half > 0 else -tol)
        fb = yaw_mismatch(xb, u_a, spin, G1_yaw, K_yaw, thrust_coeff, yaw, omega_prev)
    return xb, it


def thrust_line(target, G1_inv3, spin, u_min, u_max):
    """The thrusts meeting T, τ_x, τ_y of ``target`` (4,): ``u = u_a + λ s`` with
    ``u_a = G1⁻¹[:, :3] target[:3]`` (4,) [N], and the λ interval [lo, hi] keeping u in the
    thrust box (empty where lo > hi) -> (u_a, lo, hi)."""
    u_a = np.empty(4)
    for i in range(4):
        u_a[i] = G1_inv3[i, 0] * target[0] + G1_inv3[i, 1] * target[1] + G1_inv3[i, 2] * target[2]
    lam_lo, lam_hi = -math.inf, math.inf
    for i in range(4):
        end_a, end_b = spin[i] * (u_min - u_a[i]), spin[i] * (u_max - u_a[i])
        lam_lo = max(lam_lo, min(end_a, end_b))
        lam_hi = min(lam_hi, max(end_a, end_b))
    return u_a, lam_lo, lam_hi


def allocate_exact(target, omega_prev, G1_inv3, G1_yaw, K_yaw, spin, thrust_coeff, u_min, u_max, w_min, w_max):
    """(56) where the wrench ``target`` [T, τ] (4,) is attainable in the thrust box: zero residual.

    The T, τ_x, τ_y rows of G1 have the yaw pattern ``spin`` as null vector, so every thrust
    vector meeting them is ``u = u_a + λ s``, ``u_a = G1⁻¹[:, :3] target[:3]`` (``G1_inv3``
    (4, 3)); on that line the yaw row is strictly increasing in λ and the box is an interval of
    λ: one monotone scalar root. -> (solved, ω (4,) [rad/s] in [w_min, w_max], iterations)."""
    u_a, lam_lo, lam_hi = thrust_line(target, G1_inv3, spin, u_min, u_max)
    omega = np.zeros(4)
    if lam_lo > lam_hi:
        return False, omega, 0
    f_lo = yaw_mismatch(lam_lo, u_a, spin, G1_yaw, K_yaw, thrust_coeff, target[3], omega_prev)
    f_hi = yaw_mismatch(lam_hi, u_a, spin, G1_yaw, K_yaw, thrust_coeff, target[3], omega_prev)
    if f_lo > 0.0 or f_hi < 0.0:
        return False, omega, 0
    iterations = 0
    if f_lo == 0.0 or f_hi == 0.0:
        lam = lam_lo if f_lo == 0.0 else lam_hi
    else:
        lam, iterations = brent_root(
            lam_lo, lam_hi, f_lo, f_hi, u_a, spin, G1_yaw, K_yaw, thrust_coeff, target[3], omega_prev
        )
    for i in range(4):
        u = min(max(u_a[i] + lam * spin[i], u_min), u_max)
        omega[i] = min(max(math.sqrt(u / thrust_coeff), w_min), w_max)
    return True, omega, iterations


def predicted_wrench(omega, omega_prev, G1, K_yaw, thrust_coeff):
    """The wrench the model predicts for ω (4,): ``G1 c_t ω∘² + G2 Δt⁻¹ (ω - ω_prev)`` (4,)."""
    u, d = np.empty(4), np.empty(4)
    for i in range(4):
        u[i] = thrust_coeff * omega[i] * omega[i]
        d[i] = omega[i] - omega_prev[i]
    wrench = matvec4(G1, u)
    wrench[3] = wrench[3] + dot4(K_yaw, d)
    return wrench


# --------------------------------------------------------------------------- residues (41)-(42)
def torque_residue(I, torque_ext, torque_alloc, torque_nmpc) -> float:
    """(41) ``||I⁻¹ (τ_ext + τ(ω_c) - τ_NMPC)||`` [rad/s²]."""
    r = np.empty(3)
    for i in range(3):
        r[i] = (torque_ext[i] + torque_alloc[i] - torque_nmpc[i]) / I[i]
    return math.sqrt(dot3(r, r))


def input_residue(thrusts_cmd, thrusts_nmpc) -> float:
    """(42) ``||u_c - u_0||`` [N]."""
    r = np.empty(4)
    for i in range(4):
        r[i] = thrusts_cmd[i] - thrusts_nmpc[i]
    return math.sqrt(dot4(r, r))


# --------------------------------------------------------------------------- tightened sets (45)
def tightened_rate_bounds(residue_sup, lipschitz, growth, rate_max, floor):
    """(45) at the stages k = 0..N of ``growth`` (N+1,) = ``e^{L k T/N} - 1``: the Grönwall radius
    ``(τ̄_res / L) growth`` [rad/s], the bound ``max(Ω_max - radius, floor)`` [rad/s] and where the
    floor engaged (bool): three (N+1,) arrays; and at how many stages it engaged."""
    n = growth.shape[0]
    radius, bound, floor_hit = np.empty(n), np.empty(n), np.empty(n, dtype=np.bool_)
    scale = residue_sup / lipschitz
    hits = 0
    for k in range(n):
        radius[k] = scale * growth[k]
        raw = rate_max - radius[k]
        floor_hit[k] = raw < floor
        hits += raw < floor
        bound[k] = raw if raw >= floor else floor  # np.maximum(raw, floor) for finite values
    return bound, radius, floor_hit, hits


# --------------------------------------------------------------------------- the fused tick
# P: the parameters of one controller, one record of PARAMETERS (:func:`controllers.indi.native.parameters`).
PARAMETERS = np.dtype(
    [
        ("mass", "f8"), ("thrust_coeff", "f8"), ("inertia", "f8", (3,)), ("dt", "f8"),  # kg, N s², kg m², s
        ("G1", "f8", (4, 4)), ("G2z", "f8", (4,)), ("rotor_acceleration_term", "?"),  # (49)
        ("K_yaw", "f8", (4,)), ("G1_inv3", "f8", (4, 3)), ("spin", "f8", (4,)),  # (56)
        ("u_min", "f8"), ("u_max", "f8"), ("w_min", "f8"), ("w_max", "f8"),  # N, rad/s
        ("tilt_law", "?"),  # True: tightly coupled (50)-(55); False: attitude-only INDI (51)
        ("k_r", "f8"), ("k_y", "f8"), ("rho", "f8"), ("k_omega", "f8", (3,)),  # (55)
        ("normalise", "?"), ("torque_floor", "f8"), ("flip_angle", "f8"),  # §4.4.1
    ],
    align=True,  # C-aligned fields, as numba reads them fastest
)  # fmt: skip

# S (13,): [have ω_prev, ω_prev (4), have Ω_prev, Ω_prev (3), ω_c,prev (4)], updated.
# X (25,): [f_B (3), Ω_f (3), ω_f (4), q_f (4), u_0 (4), Ω_ref (3), q_heading (4)].
# Y: the outputs, layout Y_* below.
S_HAVE_W, S_W, S_HAVE_G, S_G, S_CMD, S_SIZE = 0, 1, 5, 6, 9, 13
X_SF, X_RATE, X_ROTOR, X_QUAT, X_U0, X_SPRATE, X_SPQUAT, X_SIZE = 0, 3, 6, 10, 14, 18, 21, 25
Y_THRUST, Y_TORQUE, Y_THRUST_NMPC, Y_TORQUE_NMPC, Y_FORCE_EXT, Y_TORQUE_EXT = 0, 1, 4, 5, 8, 11
Y_TRIGGERED, Y_OMEGA, Y_THRUSTS, Y_WRENCH, Y_TAU_RES, Y_U_RES, Y_ITER = 14, 15, 19, 23, 27, 28, 29
Y_SATURATED, Y_SIZE = 30, 31  # Y_SATURATED: written by indi_sample only


def indi_tick(P, S, X, Y) -> int:
    """One INDI sample and its allocation: the (49) differences and rotor wrench, (47)-(48), the
    NMPC wrench G1 u_0, then the tightly coupled laws (50)-(55) (``P.tilt_law``) or the loosely
    coupled attitude-only INDI (51), then (53), (56) on its exact path and (41)-(42).

    -> TICK_OK; TICK_SATURATED (INDI committed, the allocation left to the saturated path);
    TICK_INVALID (a non-finite input; nothing committed)."""
    p = P[0]
    I = p["inertia"]
    sf, rate, w = X[X_SF : X_SF + 3], X[X_RATE : X_RATE + 3], X[X_ROTOR : X_ROTOR + 4]
    u0 = X[X_U0 : X_U0 + 4]
    q_raw = X[X_QUAT : X_QUAT + 4]
    q = q_raw / math.sqrt(dot4(q_raw, q_raw))
    if not (all_finite(sf) and all_finite(rate) and all_finite(w) and all_finite(q) and all_finite(u0)):
        return TICK_INVALID
    # (49): the finite differences (zero after a reset without a seed) and the rotor wrench
    rate_dot, rotor_speed_dot = np.zeros(3), np.zeros(4)
    if S[S_HAVE_G] != 0.0:
        rate_dot = backward_difference(rate, S[S_G : S_G + 3], p["dt"])
    if S[S_HAVE_W] != 0.0:
        rotor_speed_dot = backward_difference(w, S[S_W : S_W + 4], p["dt"])
    wrench_f = rotor_wrench(p["G1"], p["G2z"], p["thrust_coeff"], w, rotor_speed_dot, p["rotor_acceleration_term"])
    thrust_f, torque_f = wrench_f[0], wrench_f[1:4]
    R = rotation_matrix(q)
    force_ext = force_disturbance(p["mass"], R, sf, thrust_f)
    torque_ext = torque_disturbance(I, rate, rate_dot, torque_f)
    wrench_nmpc = matvec4(p["G1"], u0)  # the NMPC's wrench G1 u_0
    thrust_nmpc, torque_nmpc = wrench_nmpc[0], wrench_nmpc[1:4]
    rate_dot_ff = desired_rate_acceleration(I, torque_nmpc, rate)
    triggered = False
    if p["tilt_law"]:
        _, magnitude, direction = thrust_vector(p["mass"], thrust_nmpc, R, sf, thrust_f)
        q_cmd = commanded_attitude(direction, X[X_SPQUAT : X_SPQUAT + 4])
        reduced, _, tilt_angle, yaw_angle = decompose_attitude_error(attitude_error(q_cmd, q))  # NaN: caught below
        rate_error = X[X_SPRATE : X_SPRATE + 3] - rate
        rate_dot_cmd, _, _, _, triggered = tilt_prioritized_acceleration(
            p["k_r"], p["k_y"], p["rho"], p["k_omega"], p["normalise"], p["torque_floor"], p["flip_angle"], I,
            reduced, tilt_angle, yaw_angle, rate_error, rate_dot_ff, torque_ext,
        )  # fmt: skip
        thrust = thrust_nmpc if triggered else magnitude
    else:
        rate_dot_cmd, thrust = rate_dot_ff, thrust_nmpc
    torque = torque_command(I, rate_dot_cmd, rate_dot, torque_f)
    target = np.array([thrust, torque[0], torque[1], torque[2]])
    omega_prev = S[S_CMD : S_CMD + 4].copy()
    if not (all_finite(target) and all_finite(omega_prev)):
        return TICK_INVALID
    # commit the INDI state, write the INDI outputs
    S[S_HAVE_G] = 1.0
    S[S_HAVE_W] = 1.0
    S[S_G : S_G + 3] = rate
    S[S_W : S_W + 4] = w
    Y[Y_THRUST] = thrust
    Y[Y_THRUST_NMPC] = thrust_nmpc
    Y[Y_TRIGGERED] = 1.0 if triggered else 0.0
    Y[Y_TORQUE : Y_TORQUE + 3] = torque
    Y[Y_TORQUE_NMPC : Y_TORQUE_NMPC + 3] = torque_nmpc
    Y[Y_FORCE_EXT : Y_FORCE_EXT + 3] = force_ext
    Y[Y_TORQUE_EXT : Y_TORQUE_EXT + 3] = torque_ext
    # (56), exact path; the saturated one is the allocator's (controllers/allocation.py)
    solved, omega, iterations = allocate_exact(
        target,
        omega_prev,
        p["G1_inv3"],
        p["G1"][3],
        p["K_yaw"],
        p["spin"],
        p["thrust_coeff"],
        p["u_min"],
        p["u_max"],
        p["w_min"],
        p["w_max"],
    )
    if not solved:
        return TICK_SATURATED
    wrench = predicted_wrench(omega, omega_prev, p["G1"], p["K_yaw"], p["thrust_coeff"])
    S[S_CMD : S_CMD + 4] = omega
    Y[Y_OMEGA : Y_OMEGA + 4] = omega
    for i in range(4):
        Y[Y_THRUSTS + i] = p["thrust_coeff"] * (omega[i] * omega[i])
    Y[Y_WRENCH : Y_WRENCH + 4] = wrench
    Y[Y_TAU_RES] = torque_residue(I, torque_ext, wrench[1:4], torque_nmpc)
    Y[Y_U_RES] = input_residue(Y[Y_THRUSTS : Y_THRUSTS + 4], u0)
    Y[Y_ITER] = iterations
    return TICK_OK


def rotor_on_bounds(omega, w_min, w_max):
    """Which rotor commands ω (4,) [rad/s] sit on the speed bounds ``[w_min, w_max]``, within
    1e-9 w_max: (at the lower bound, at the upper bound), each (4,) bool."""
    tol = 1e-9 * w_max
    low, high = np.empty(4, dtype=np.bool_), np.empty(4, dtype=np.bool_)
    for i in range(4):
        low[i] = omega[i] <= w_min + tol
        high[i] = omega[i] >= w_max - tol
    return low, high


def rotor_saturated(omega, w_min, w_max) -> float:
    """1.0 where some rotor command ω (4,) sits on a speed bound (:func:`rotor_on_bounds`), else 0.0."""
    low, high = rotor_on_bounds(omega, w_min, w_max)
    for i in range(4):
        if low[i] or high[i]:
            return 1.0
    return 0.0


def indi_sample(P, S, X, Y, specific_force, rate, rotor_speed, quat, thrusts, plan0, plan1, s) -> int:
    """:func:`indi_tick` on the filtered signals f_B, Ω_f (3,), ω_f, q_f (4,) and the NMPC's plan:
    u_0 ``thrusts`` (4,) [N] and the setpoint :func:`plan_setpoint` of its states ``plan0``,
    ``plan1`` (13,) at the fraction ``s`` of its first stage, all written into X first (one
    compiled call for what the cascade's INDI sample needs). On the tick's exact path it also
    writes Y_SATURATED (:func:`rotor_saturated` of the command). -> the tick's return code."""
    for i in range(3):
        X[X_SF + i] = specific_force[i]
        X[X_RATE + i] = rate[i]
    for i in range(4):
        X[X_ROTOR + i] = rotor_speed[i]
        X[X_QUAT + i] = quat[i]
        X[X_U0 + i] = thrusts[i]
    setpoint_rate, setpoint_quat = plan_setpoint(plan0, plan1, s)
    X[X_SPRATE : X_SPRATE + 3] = setpoint_rate
    X[X_SPQUAT : X_SPQUAT + 4] = setpoint_quat
    code = indi_tick(P, S, X, Y)
    if code == TICK_OK:
        p = P[0]
        Y[Y_SATURATED] = rotor_saturated(Y[Y_OMEGA : Y_OMEGA + 4], p["w_min"], p["w_max"])
    return code


# --------------------------------------------------------------------------- between NMPC solves
# The cascade's calls between its NMPC solves, as the loop's compiled segment runs them
# (testbed/core/compiled_steps.py). W, the workspace: [NMPC every, INDI every (calls), t_solved [s],
# the plan's stage length [s], the offsets of f_B, Ω, ω, q in the measurement (4), u_0 (4) [N], the
# plan's states x_0, x_1 (13 each), what the samples report of the current tightened sets (3: the
# tightly coupled cascade's; unread by the other), the residues' window (the tightly coupled
# cascade's, where W_WINDOW_ON is 1: its length [s], a time slot, then the state, ends and ring of
# controllers.sliding_window.window_push over 2 channels, τ_res and u_res, of WINDOW_CAPACITY samples
# each), then S, X and Y of the tick]. A segment's row: Y, then the sets' 3.
W_NMPC_EVERY, W_INDI_EVERY, W_T_SOLVED, W_STAGE_DT, W_CHANNELS, W_U0, W_X0, W_X1 = 0, 1, 2, 3, 4, 8, 12, 25
W_SETS = 38
WINDOW_CAPACITY = 16  # samples a channel: 0.03 s at 250 Hz holds 8
W_WINDOW_ON, W_WINDOW_LENGTH, W_WINDOW_TIME, W_WINDOW_STATE, W_WINDOW_ENDS, W_WINDOW_RING = 41, 42, 43, 44, 48, 52
W_S = W_WINDOW_RING + 2 * 2 * WINDOW_CAPACITY
W_X = W_S + S_SIZE
W_Y = W_X + X_SIZE
W_SIZE = W_Y + Y_SIZE
ROW_SETS = Y_SIZE
ROW_SIZE = Y_SIZE + 3


def calls_due(tick, nmpc_every, indi_every):
    """What the cascade's call number ``tick`` runs, its one schedule: (an NMPC solve is due, an INDI
    sample is due), every ``nmpc_every`` and ``indi_every`` calls."""
    return tick % nmpc_every == 0, tick % indi_every == 0


def plan_fraction(t, t_solved, stage_dt) -> float:
    """The fraction in [0, 1] of the plan's first stage (``stage_dt`` [s], solved at ``t_solved``)
    elapsed at ``t`` [s]."""
    return min(max((t - t_solved) / stage_dt, 0.0), 1.0)


def cascade_tick(tick, t, measurement, command, row, W, B) -> int:
    """The cascade's call ``tick`` at ``t`` [s] on the filtered measurement (n,) (channels stacked),
    for the compiled segment (testbed/core/compiled_steps.py): TICK_HELD; TICK_NEW with the rotor
    command ω_c (4,) in ``command`` and the tick's outputs Y and the sets' report in ``row``
    (ROW_SIZE,) (an INDI sample on its exact path, :func:`indi_sample`); or TICK_EXIT (an NMPC
    solve, the saturated path, an invalid input: the Python call does it, with S as it was).
    ``B``: the parameter record's bytes."""
    nmpc_due, indi_due = calls_due(tick, int(W[W_NMPC_EVERY]), int(W[W_INDI_EVERY]))
    if nmpc_due:
        return TICK_EXIT
    if not indi_due:
        return TICK_HELD
    a, g, r, q = int(W[W_CHANNELS]), int(W[W_CHANNELS + 1]), int(W[W_CHANNELS + 2]), int(W[W_CHANNELS + 3])
    return cascade_sample(
        t, measurement[a : a + 3], measurement[g : g + 3], measurement[r : r + 4], measurement[q : q + 4],
        command, row, W, B,
    )  # fmt: skip


def cascade_sample(t, specific_force, rate, rotor_speed, quat, command, row, W, B) -> int:
    """The cascade's INDI sample at ``t`` [s] on the filtered f_B, Ω_f (3,), ω_f, q_f (4,) and the
    plan in W, as :func:`cascade_tick` runs it (and the cascade's Python calls):
    TICK_NEW with ω_c in ``command`` and the row, its residues (41)-(42) pushed into the window
    where W_WINDOW_ON; or TICK_EXIT (the saturated path, an invalid input, residues the window
    refuses: the Python call does it, with S as it was)."""
    P = B.view(PARAMETERS)
    S, X, Y = W[W_S:W_X], W[W_X:W_Y], W[W_Y:W_SIZE]
    before = S.copy()
    s = plan_fraction(t, W[W_T_SOLVED], W[W_STAGE_DT])
    code = indi_sample(
        P, S, X, Y, specific_force, rate, rotor_speed, quat, W[W_U0 : W_U0 + 4], W[W_X0 : W_X0 + 13],
        W[W_X1 : W_X1 + 13], s,
    )  # fmt: skip
    if code != TICK_OK:
        S[:] = before
        return TICK_EXIT
    if W[W_WINDOW_ON] != 0.0:
        W[W_WINDOW_TIME] = t
        pushed = window_push(
            W[W_WINDOW_RING:W_S].reshape((2, 2, WINDOW_CAPACITY)), W[W_WINDOW_ENDS:W_WINDOW_RING].reshape((2, 2)),
            W[W_WINDOW_STATE:W_WINDOW_ENDS], W[W_WINDOW_TIME : W_WINDOW_TIME + 1],
            Y[Y_TAU_RES : Y_U_RES + 1].reshape((1, 2)), W[W_WINDOW_LENGTH],
        )  # fmt: skip
        if pushed != 1:
            S[:] = before
            return TICK_EXIT
    for i in range(4):
        command[i] = Y[Y_OMEGA + i]
    for i in range(Y_SIZE):
        row[i] = Y[i]
    for i in range(3):
        row[ROW_SETS + i] = W[W_SETS + i]
    return TICK_NEW


# numba compiles every function above in place (lazily, at its first call): the names then hold
# the compiled laws, which call one another compiled; without numba they stay as written.
compile_module(globals())
# the residues' window law, written where the wing (which never imports numba) runs it interpreted:
# compiled here for cascade_sample (a name it reads when it is compiled, at its first call)
window_push = compiled_function(window_push)
