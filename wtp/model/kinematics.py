"""Kinematics: analytic OPW FK/IK, the fixed tool chain, and a pinocchio model.

Frames (see DESIGN.md): ``base`` is the robot base (OPW frame 0: z along
axis 1, x pointing forward at q1 = 0); ``flange`` is the OPW end-effector
frame (z along axis 6, out of the flange; with all OPW angles zero it
coincides in orientation with ``base`` and the arm points straight up);
``sensor``, ``handle`` and ``tcp`` follow through fixed transforms from the
robot and tool profiles.

Joint convention: ``q_opw = q · sign − offset`` (REFERENCE.md), so for the
KUKA group (offset −π/2 on joint 2) q = 0 holds the upper arm horizontal.

Compiled kernels (see :mod:`wtp._jit`)
--------------------------------------
:class:`OPWKinematics` runs inside the control cycle. The closed form
(Brandstötter, Angerer, Hofbaur 2014) is evaluated by numba kernels, also
callable from another ``@kernel`` (the controller's fused cycle)::

    opw_fk(params, q6, out44) -> 0
    opw_fk_frame(params, q6, flange_M_frame, out44) -> 0
    opw_ik_nearest(params, T44, q_ref6, out6) -> status
    opw_ik_nearest_frame(params, base_M_frame, frame_M_flange, q_ref6, work44, out6) -> status
    opw_ik_opw(params, T44, t1_hold, t4_hold, out86) -> n (or −1)
    opw_ik(params, T44, q_hold6, out86) -> n (or −1)
    matmul44(a, b, out) -> 0        (out = a @ b; out may be a, not b)

All arrays float64, C-contiguous and writeable (numba compiles read-only
arrays as another type: copy constant matrices once). ``T44``/``out44``
are (4, 4) homogeneous transforms ``base_M_flange`` [m]; ``q6``, ``q_ref6``,
``q_hold6``, ``out6`` (6,) joint angles [rad]; ``out86`` (8, 6), the first n
rows written. "flange" is exactly what :meth:`RobotModel.fk` gives for the
frame ``"flange"`` (no base transform is added); other frames are the flange
times the constant :meth:`RobotModel.flange_M` (``opw_fk_frame`` /
``opw_ik_nearest_frame``, or :func:`matmul44`).

- ``params``: (N_PARAMS,) = ``OPWKinematics.kernel_params`` (also
  ``RobotModel.opw.kernel_params``), built by the constructor:

  ==================  =====  ===============================================
  name                index  content
  ==================  =====  ===============================================
  P_A1 … P_C4         0..6   a1, a2, b, c1, c2, c3, c4 [m]
  P_OFFSETS           7..12  OPW offsets [rad]
  P_SIGNS             13..18 signs ±1
  P_LOWER             19..24 lower joint limits [rad] (−inf without limits)
  P_UPPER             25..30 upper joint limits [rad] (+inf without limits)
  P_SINGULAR_TOL      31     singular_tol
  P_C2SQ              32     c2²
  P_K2                33     κ² = a2² + c3²
  P_TWO_C2            34     2·c2
  P_TWO_C2K           35     2·c2·κ
  P_PSI3              36     ψ3 = atan2(a2, c3)
  ==================  =====  ===============================================

- status of ``opw_ik_nearest``: IK_OK (0); IK_NONFINITE_POSE (1),
  IK_NONFINITE_REF (2, checked first), IK_OUT_OF_REACH (3),
  IK_ARMS_OUTSIDE_LIMITS (4), IK_WRISTS_OUTSIDE_LIMITS (5); ``out6`` is
  written only on success. :meth:`OPWKinematics.ik_nearest` raises
  :class:`~wtp.errors.KinematicsError` for 2 and
  :class:`~wtp.errors.UnreachablePose` for the others.
- ``opw_ik_opw`` / ``opw_ik`` return the number of solutions or
  IK_ALL_NONFINITE_POSE (−1).

The kernels allocate nothing; the methods allocate only their result.
Every kernel runs once in the constructor (compiled or loaded from the
cache there, never in the cycle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wtp._jit import kernel
from wtp.errors import KinematicsError, UnreachablePose
from wtp.frames import inverse
from wtp.model._validate import vector6

__all__ = [
    "OPWKinematics",
    "RobotModel",
    "PinocchioRobot",
    "FRAMES",
    "wrap_angle",
    "opw_fk",
    "opw_fk_frame",
    "opw_ik_nearest",
    "opw_ik_nearest_frame",
    "opw_ik_opw",
    "opw_ik",
    "matmul44",
    "N_PARAMS",
    "MAX_SOLUTIONS",
]

#: Frame names the chain knows, base to tip.
FRAMES = ("flange", "sensor", "handle", "tcp")

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_NAN = math.nan
# acos arguments this far outside [−1, 1] are rounding, not unreachability.
_ACOS_SLACK = 1e-12

# kernel_params layout (OPWKinematics.kernel_params; see the module docstring)
P_A1, P_A2, P_B, P_C1, P_C2, P_C3, P_C4 = 0, 1, 2, 3, 4, 5, 6
P_OFFSETS = 7
P_SIGNS = 13
P_LOWER = 19
P_UPPER = 25
P_SINGULAR_TOL = 31
P_C2SQ = 32
P_K2 = 33
P_TWO_C2 = 34
P_TWO_C2K = 35
P_PSI3 = 36
N_PARAMS = 37

# Status codes of opw_ik_nearest (and opw_ik_nearest_frame).
IK_OK = 0
IK_NONFINITE_POSE = 1
IK_NONFINITE_REF = 2
IK_OUT_OF_REACH = 3
IK_ARMS_OUTSIDE_LIMITS = 4
IK_WRISTS_OUTSIDE_LIMITS = 5
# Returned by opw_ik_opw / opw_ik instead of a solution count.
IK_ALL_NONFINITE_POSE = -1
#: Most solutions of opw_ik_opw / opw_ik (rows of their output).
MAX_SOLUTIONS = 8


def wrap_angle(angle):
    """Angle(s) wrapped into [−π, π) [rad]; works on floats and arrays."""
    return (angle + _PI) % _TWO_PI - _PI


def _vector6(name: str, value) -> np.ndarray:
    return vector6(name, value, KinematicsError)


def _check_limits(lower, upper):
    if (lower is None) != (upper is None):
        raise KinematicsError("give both lower and upper joint limits, or neither")
    if lower is None:
        return None, None
    lo = _vector6("lower", lower)
    hi = _vector6("upper", upper)
    if np.any(lo > hi):
        raise KinematicsError(f"joint limits: lower > upper ({lo.tolist()} > {hi.tolist()})")
    return lo, hi


def _pose44(pose) -> np.ndarray:
    """A pose as a writeable C-contiguous float64 (4, 4) array (the kernels' argument type)."""
    if not (type(pose) is np.ndarray and pose.dtype == np.float64
            and pose.flags.c_contiguous and pose.flags.writeable):
        pose = np.array(pose, dtype=float)
    if pose.shape != (4, 4):
        raise KinematicsError(f"pose: expected a 4×4 matrix, got shape {pose.shape}")
    return pose


def _joints6(name: str, q) -> np.ndarray:
    """Six joint angles as a writeable C-contiguous float64 (6,) array."""
    if not (type(q) is np.ndarray and q.dtype == np.float64
            and q.flags.c_contiguous and q.flags.writeable):
        q = np.array(q, dtype=float)
    if q.shape != (6,):
        raise KinematicsError(f"{name}: expected 6 joint angles, got shape {q.shape}")
    return q


# ---------------------------------------------------------------- kernels
@kernel
def matmul44(a, b, out):
    """``out = a @ b`` for (4, 4) float64 arrays; ``out`` may be ``a``, not ``b``.

    Returns:
        0.
    """
    for i in range(4):
        x0, x1, x2, x3 = a[i, 0], a[i, 1], a[i, 2], a[i, 3]
        for j in range(4):
            out[i, j] = x0 * b[0, j] + x1 * b[1, j] + x2 * b[2, j] + x3 * b[3, j]
    return 0


@kernel
def opw_fk(params, q6, out44):
    """``base_M_flange`` (4, 4) of joint angles ``q6`` (6,) [rad] into ``out44``.

    Returns:
        0.
    """
    s1, s2, s3 = params[P_SIGNS], params[P_SIGNS + 1], params[P_SIGNS + 2]
    s4, s5, s6 = params[P_SIGNS + 3], params[P_SIGNS + 4], params[P_SIGNS + 5]
    o1, o2, o3 = params[P_OFFSETS], params[P_OFFSETS + 1], params[P_OFFSETS + 2]
    o4, o5, o6 = params[P_OFFSETS + 3], params[P_OFFSETS + 4], params[P_OFFSETS + 5]
    a1, a2, b, c1 = params[P_A1], params[P_A2], params[P_B], params[P_C1]
    c2, c3, c4 = params[P_C2], params[P_C3], params[P_C4]
    t1 = q6[0] * s1 - o1
    t2 = q6[1] * s2 - o2
    t23 = t2 + q6[2] * s3 - o3
    t4 = q6[3] * s4 - o4
    t5 = q6[4] * s5 - o5
    t6 = q6[5] * s6 - o6
    st1, ct1 = math.sin(t1), math.cos(t1)
    st2, ct2 = math.sin(t2), math.cos(t2)
    s23, c23 = math.sin(t23), math.cos(t23)
    st4, ct4 = math.sin(t4), math.cos(t4)
    st5, ct5 = math.sin(t5), math.cos(t5)
    st6, ct6 = math.sin(t6), math.cos(t6)
    # Wrist centre in the frame turned by θ1, then in the base.
    cx1 = c2 * st2 + c3 * s23 + a2 * c23 + a1
    cz1 = c2 * ct2 + c3 * c23 - a2 * s23
    cx0 = cx1 * ct1 - b * st1
    cy0 = cx1 * st1 + b * ct1
    cz0 = cz1 + c1
    # R_ce = Rz(θ4) Ry(θ5) Rz(θ6)
    e11 = ct4 * ct5 * ct6 - st4 * st6
    e12 = -ct4 * ct5 * st6 - st4 * ct6
    e13 = ct4 * st5
    e21 = st4 * ct5 * ct6 + ct4 * st6
    e22 = -st4 * ct5 * st6 + ct4 * ct6
    e23 = st4 * st5
    e31 = -st5 * ct6
    e32 = st5 * st6
    e33 = ct5
    # R_0c = Rz(θ1) Ry(θ2 + θ3) = [[ct1 c23, −st1, ct1 s23], [st1 c23, ct1, st1 s23], [−s23, 0, c23]]
    u11, u13 = ct1 * c23, ct1 * s23
    u21, u23 = st1 * c23, st1 * s23
    r13 = u11 * e13 - st1 * e23 + u13 * e33
    r23 = u21 * e13 + ct1 * e23 + u23 * e33
    r33 = -s23 * e13 + c23 * e33
    out44[0, 0] = u11 * e11 - st1 * e21 + u13 * e31
    out44[0, 1] = u11 * e12 - st1 * e22 + u13 * e32
    out44[0, 2] = r13
    out44[0, 3] = cx0 + c4 * r13
    out44[1, 0] = u21 * e11 + ct1 * e21 + u23 * e31
    out44[1, 1] = u21 * e12 + ct1 * e22 + u23 * e32
    out44[1, 2] = r23
    out44[1, 3] = cy0 + c4 * r23
    out44[2, 0] = -s23 * e11 + c23 * e31
    out44[2, 1] = -s23 * e12 + c23 * e32
    out44[2, 2] = r33
    out44[2, 3] = cz0 + c4 * r33
    out44[3, 0] = 0.0
    out44[3, 1] = 0.0
    out44[3, 2] = 0.0
    out44[3, 3] = 1.0
    return 0


@kernel
def opw_fk_frame(params, q6, flange_M_frame, out44):
    """``base_M_frame = base_M_flange(q6) @ flange_M_frame`` (4, 4) into ``out44``.

    Returns:
        0.
    """
    opw_fk(params, q6, out44)
    return matmul44(out44, flange_M_frame, out44)


@kernel
def _pose_finite(T):
    """Whether the top three rows of ``T`` are finite (their sum is finite
    only if each entry is, short of overflow: an absurd pose anyway)."""
    total = 0.0
    for i in range(3):
        for j in range(4):
            total += T[i, j]
    return math.isfinite(total)


@kernel
def _shoulder(params, t1, nx, dz, sgn):
    """Both elbow solutions (θ1, θ2, θ3, θ1, θ2', θ3') of one shoulder side; NaN if none."""
    s_sq = nx * nx + dz * dz
    s = math.sqrt(s_sq)
    if s == 0.0:
        return (_NAN, _NAN, _NAN, _NAN, _NAN, _NAN)
    arg2 = (s_sq + params[P_C2SQ] - params[P_K2]) / (params[P_TWO_C2] * s)
    arg3 = (s_sq - params[P_C2SQ] - params[P_K2]) / params[P_TWO_C2K]
    if arg2 > 1.0 or arg2 < -1.0 or arg3 > 1.0 or arg3 < -1.0:
        if abs(arg2) > 1.0 + _ACOS_SLACK or abs(arg3) > 1.0 + _ACOS_SLACK:
            return (_NAN, _NAN, _NAN, _NAN, _NAN, _NAN)
        arg2 = max(-1.0, min(1.0, arg2))
        arg3 = max(-1.0, min(1.0, arg3))
    g2 = math.acos(arg2)
    g3 = math.acos(arg3)
    phi = sgn * math.atan2(nx, dz)
    psi3 = params[P_PSI3]
    return (t1, phi - g2, g3 - psi3, t1, phi + g2, -g3 - psi3)


@kernel
def _arm(params, T, t1_hold):
    """The arm solutions (θ1, θ2, θ3) [OPW rad] of a finite pose ``T``.

    Returns:
        a tuple of 12 floats: solutions 0–3 (shoulder front/back × elbow)
        at ``3k .. 3k+2``, NaN for a solution that does not exist.
        ``t1_hold`` is the OPW θ1 kept at the shoulder singularity.
    """
    a1, b, c1, c4 = params[P_A1], params[P_B], params[P_C1], params[P_C4]
    cx = T[0, 3] - c4 * T[0, 2]
    cy = T[1, 3] - c4 * T[1, 2]
    cz = T[2, 3] - c4 * T[2, 2]
    rho2 = cx * cx + cy * cy - b * b
    if rho2 < 0.0:
        return (_NAN, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN)
    nx1 = math.sqrt(rho2) - a1
    tol = params[P_SINGULAR_TOL]
    if b == 0.0 and rho2 <= tol * tol:
        base = t1_hold  # wrist centre on axis 1: θ1 is free
    else:
        base = math.atan2(cy, cx)
    t1_front = base - math.atan2(b, nx1 + a1)
    t1_back = base + math.atan2(b, nx1 + a1) - _PI
    dz = cz - c1
    f = _shoulder(params, t1_front, nx1, dz, 1.0)
    g = _shoulder(params, t1_back, nx1 + 2.0 * a1, dz, -1.0)
    return (f[0], f[1], f[2], f[3], f[4], f[5], g[0], g[1], g[2], g[3], g[4], g[5])


@kernel
def _wrist(params, T, t1, t23, t4_hold):
    """Wrist solutions for one arm solution, OPW angles.

    Returns:
        a tuple of 7 floats ``(n, θ4, θ5, θ6, θ4', θ5', θ6')``: ``n`` (1.0
        or 2.0) solutions, NaN after them. At a singular wrist (``|sin θ5|``
        at most the tolerance) one solution keeping ``θ4 = t4_hold``.

    Notes:
        θ4 comes from the third column of ``R_ce = R_0cᵀ R``; θ5 and θ6 are
        then read from ``Rz(−θ4) R_ce = Ry(θ5) Rz(θ6)``, so they stay
        consistent with θ4 even when θ4 itself is ill-conditioned near the
        singularity (the pose error stays at rounding level).
    """
    st1, ct1 = math.sin(t1), math.cos(t1)
    s23, c23 = math.sin(t23), math.cos(t23)
    # Columns of R_0c: x = (ct1 c23, st1 c23, −s23), y = (−st1, ct1, 0), z = (ct1 s23, st1 s23, c23).
    xc, yc, zc = ct1 * c23, st1 * c23, -s23
    xs, ys, zs = ct1 * s23, st1 * s23, c23
    # The entries of R_ce = R_0cᵀ R that are needed.
    e11 = xc * T[0, 0] + yc * T[1, 0] + zc * T[2, 0]
    e12 = xc * T[0, 1] + yc * T[1, 1] + zc * T[2, 1]
    e13 = xc * T[0, 2] + yc * T[1, 2] + zc * T[2, 2]
    e21 = -st1 * T[0, 0] + ct1 * T[1, 0]
    e22 = -st1 * T[0, 1] + ct1 * T[1, 1]
    e23 = -st1 * T[0, 2] + ct1 * T[1, 2]
    e33 = xs * T[0, 2] + ys * T[1, 2] + zs * T[2, 2]
    st5 = math.hypot(e13, e23)
    if st5 > params[P_SINGULAR_TOL]:
        c4, s4 = e13 / st5, e23 / st5
        t4 = math.atan2(e23, e13)
        t5 = math.atan2(st5, e33)
        t6 = math.atan2(c4 * e21 - s4 * e11, c4 * e22 - s4 * e12)
        return (2.0, t4, t5, t6, t4 + _PI, -t5, t6 - _PI)
    # Singular wrist: only θ4 ± θ6 is defined; keep θ4.
    s4, c4 = math.sin(t4_hold), math.cos(t4_hold)
    t5 = math.atan2(c4 * e13 + s4 * e23, e33)
    t6 = math.atan2(c4 * e21 - s4 * e11, c4 * e22 - s4 * e12)
    return (1.0, t4_hold, t5, t6, _NAN, _NAN, _NAN)


@kernel
def _joint_near(params, j, t, ref):
    """Joint ``j`` [rad] of OPW angle ``t``: the 2π-equivalent nearest ``ref``,
    shifted by ±2π into the limits if that brings it in; NaN if it stays out."""
    x = ref + ((t + params[P_OFFSETS + j]) * params[P_SIGNS + j] - ref + _PI) % _TWO_PI - _PI
    lo, hi = params[P_LOWER + j], params[P_UPPER + j]
    if x < lo:
        x += _TWO_PI
    elif x > hi:
        x -= _TWO_PI
    if x < lo or x > hi:
        return _NAN
    return x


@kernel
def _arm_candidate(params, arm, k, r1, r2, r3):
    """Arm solution ``k`` as joints nearest (r1, r2, r3).

    Returns:
        ``(ok, cost3, x1, x2, x3, θ1, θ2 + θ3)`` floats, ``ok`` 1.0 when the
        solution exists and lies within the limits (0.0 and NaNs otherwise);
        ``cost3`` is the squared distance of joints 1–3 to the reference.
    """
    t1 = arm[3 * k]
    if math.isnan(t1):
        return (0.0, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN)
    t2, t3 = arm[3 * k + 1], arm[3 * k + 2]
    x1 = _joint_near(params, 0, t1, r1)
    x2 = _joint_near(params, 1, t2, r2)
    x3 = _joint_near(params, 2, t3, r3)
    if math.isnan(x1) or math.isnan(x2) or math.isnan(x3):
        return (0.0, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN)
    e1, e2, e3 = x1 - r1, x2 - r2, x3 - r3
    return (1.0, e1 * e1 + e2 * e2 + e3 * e3, x1, x2, x3, t1, t2 + t3)


@kernel
def _key_less(a, b):
    """Lexicographic ``a[1:] < b[1:]`` of two :func:`_arm_candidate` tuples."""
    for i in range(1, 7):
        if a[i] < b[i]:
            return True
        if a[i] > b[i]:
            return False
    return False


@kernel
def opw_ik_nearest(params, T44, q_ref6, out6):
    """The IK solution of ``base_M_flange = T44`` nearest ``q_ref6``, into ``out6``.

    Args:
        params: (N_PARAMS,) ``OPWKinematics.kernel_params``.
        T44: (4, 4) target ``base_M_flange`` [m].
        q_ref6: (6,) reference joint angles [rad].
        out6: (6,) joint angles [rad], written on success only.

    Returns:
        IK_OK (0); IK_NONFINITE_REF (2) ``q_ref6`` not finite (checked
        first); IK_NONFINITE_POSE (1); IK_OUT_OF_REACH (3) no arm solution;
        IK_ARMS_OUTSIDE_LIMITS (4) every arm solution has joint 1, 2 or 3
        outside the limits; IK_WRISTS_OUTSIDE_LIMITS (5) every remaining
        solution has a wrist joint outside.

    Notes:
        Arm candidates are visited by increasing (cost of joints 1–3, then
        the joint values) and the search stops at the first whose arm cost
        alone cannot beat the best full solution; the first strict minimum
        of the summed squared joint differences wins.
    """
    r1, r2, r3 = q_ref6[0], q_ref6[1], q_ref6[2]
    r4, r5, r6 = q_ref6[3], q_ref6[4], q_ref6[5]
    if not math.isfinite(r1 + r2 + r3 + r4 + r5 + r6):
        return IK_NONFINITE_REF
    if not _pose_finite(T44):
        return IK_NONFINITE_POSE
    arm = _arm(params, T44, r1 * params[P_SIGNS] - params[P_OFFSETS])
    if math.isnan(arm[0]) and math.isnan(arm[3]) and math.isnan(arm[6]) and math.isnan(arm[9]):
        return IK_OUT_OF_REACH
    cands = (_arm_candidate(params, arm, 0, r1, r2, r3),
             _arm_candidate(params, arm, 1, r1, r2, r3),
             _arm_candidate(params, arm, 2, r1, r2, r3),
             _arm_candidate(params, arm, 3, r1, r2, r3))
    if cands[0][0] + cands[1][0] + cands[2][0] + cands[3][0] == 0.0:
        return IK_ARMS_OUTSIDE_LIMITS
    t4_hold = r4 * params[P_SIGNS + 3] - params[P_OFFSETS + 3]
    best_cost = math.inf
    found = False
    done = 0  # bit mask of the visited candidates
    for _ in range(4):
        sel = -1
        for k in range(4):
            if cands[k][0] == 0.0 or (done >> k) & 1:
                continue
            if sel < 0 or _key_less(cands[k], cands[sel]):
                sel = k
        if sel < 0:
            break
        done |= 1 << sel
        c = cands[sel]
        cost3 = c[1]
        if cost3 >= best_cost:
            break  # in order: no later arm can beat the best
        w = _wrist(params, T44, c[5], c[6], t4_hold)
        for i in range(int(w[0])):
            x4 = _joint_near(params, 3, w[1 + 3 * i], r4)
            if math.isnan(x4):
                continue
            x5 = _joint_near(params, 4, w[2 + 3 * i], r5)
            if math.isnan(x5):
                continue
            x6 = _joint_near(params, 5, w[3 + 3 * i], r6)
            if math.isnan(x6):
                continue
            e4, e5, e6 = x4 - r4, x5 - r5, x6 - r6
            cost = cost3 + e4 * e4 + e5 * e5 + e6 * e6
            if cost < best_cost:
                best_cost = cost
                found = True
                out6[0], out6[1], out6[2] = c[2], c[3], c[4]
                out6[3], out6[4], out6[5] = x4, x5, x6
    if not found:
        return IK_WRISTS_OUTSIDE_LIMITS
    return IK_OK


@kernel
def opw_ik_nearest_frame(params, base_M_frame, frame_M_flange, q_ref6, work44, out6):
    """:func:`opw_ik_nearest` of a target given for another frame.

    ``work44`` (4, 4) receives ``base_M_flange = base_M_frame @ frame_M_flange``
    (the target actually solved); same returns as :func:`opw_ik_nearest`.
    """
    matmul44(base_M_frame, frame_M_flange, work44)
    return opw_ik_nearest(params, work44, q_ref6, out6)


@kernel
def opw_ik_opw(params, T44, t1_hold, t4_hold, out86):
    """All IK solutions of ``base_M_flange = T44`` in raw OPW angles.

    Args:
        t1_hold, t4_hold: OPW θ1 and θ4 kept at the shoulder and wrist
            singularities [rad].
        out86: (8, 6) rows ``(θ1, …, θ6)`` written, in the order shoulder
            front/back × elbow × wrist.

    Returns:
        the number of solutions (0–8), or IK_ALL_NONFINITE_POSE (−1).
    """
    if not _pose_finite(T44):
        return IK_ALL_NONFINITE_POSE
    arm = _arm(params, T44, t1_hold)
    n = 0
    for k in range(4):
        t1 = arm[3 * k]
        if math.isnan(t1):
            continue
        t2, t3 = arm[3 * k + 1], arm[3 * k + 2]
        w = _wrist(params, T44, t1, t2 + t3, t4_hold)
        for i in range(int(w[0])):
            out86[n, 0], out86[n, 1], out86[n, 2] = t1, t2, t3
            out86[n, 3], out86[n, 4], out86[n, 5] = w[1 + 3 * i], w[2 + 3 * i], w[3 + 3 * i]
            n += 1
    return n


@kernel
def opw_ik(params, T44, q_hold6, out86):
    """All IK solutions of ``base_M_flange = T44`` as joint angles within the limits.

    Args:
        q_hold6: (6,) joint angles [rad] whose q1 and q4 are kept at the
            shoulder and wrist singularities.
        out86: (8, 6): the first n rows written, each joint wrapped into
            [−π, π) and shifted by ±2π into the limits if that brings it in;
            solutions outside the limits are dropped.

    Returns:
        n (0–8), or IK_ALL_NONFINITE_POSE (−1).
    """
    t1_hold = q_hold6[0] * params[P_SIGNS] - params[P_OFFSETS]
    t4_hold = q_hold6[3] * params[P_SIGNS + 3] - params[P_OFFSETS + 3]
    n_all = opw_ik_opw(params, T44, t1_hold, t4_hold, out86)
    if n_all < 0:
        return n_all
    n = 0
    for i in range(n_all):
        ok = True
        for j in range(6):
            v = _joint_near(params, j, out86[i, j], 0.0)
            if math.isnan(v):
                ok = False
                break
            out86[n, j] = v  # row n <= i: row i's entry j was read already
        if ok:
            n += 1
    return n


class OPWKinematics:
    """Closed-form FK and IK of an ortho-parallel robot with a spherical wrist.

    Args:
        params: :class:`~wtp.profiles.OPWParameters` (lengths [m], offsets
            [rad], signs ±1); ``q_opw = q · sign − offset``.
        lower, upper: (6,) joint limits [rad], or ``None`` for none. With
            limits, IK solutions are shifted by ±2π into them where that
            helps, and dropped where it does not.
        singular_tol: below this ``|sin θ5|`` (θ5 the OPW wrist angle) the
            wrist counts as singular and IK keeps q4 at the reference value
            (``q_ref`` of :meth:`ik_nearest`, ``q_hold`` of :meth:`ik`),
            solving only q4 ± q6. Likewise, with ``b = 0`` and the wrist
            centre within ``singular_tol`` [m] of axis 1 (the shoulder
            singularity), q1 is kept.
            The pose error this adds is at most about ``singular_tol`` [rad];
            elsewhere IK is exact to rounding, even close to the singularity
            (where q4 and q6 swing fast, as the robot would have to).

    Raises:
        KinematicsError: non-finite parameters, signs other than ±1,
            ``c2 <= 0``, ``a2 = c3 = 0``, or bad limits.

    Attributes:
        kernel_params: (N_PARAMS,) float64 parameters of the kernels
            (layout in the module docstring); do not modify.
    """

    def __init__(self, params, lower=None, upper=None, singular_tol: float = 1e-10):
        lengths = [params.a1, params.a2, params.b, params.c1, params.c2, params.c3, params.c4]
        if not all(math.isfinite(float(x)) for x in lengths):
            raise KinematicsError(f"OPW parameters must be finite, got {lengths}")
        a1, a2, b, c1, c2, c3, c4 = (float(x) for x in lengths)
        if c2 <= 0.0:
            raise KinematicsError(f"OPW parameter c2 must be positive, got {c2}")
        if a2 == 0.0 and c3 == 0.0:
            raise KinematicsError("OPW parameters a2 and c3 cannot both be zero")
        offsets = _vector6("offsets", params.offsets)
        signs = _vector6("signs", params.signs)
        if not np.all(np.abs(signs) == 1.0):
            raise KinematicsError(f"signs must be ±1, got {signs.tolist()}")
        if not singular_tol >= 0.0:
            raise KinematicsError(f"singular_tol must be >= 0, got {singular_tol}")
        self._params = params
        self._offsets = offsets
        self._signs = signs
        self._lower, self._upper = _check_limits(lower, upper)
        self._singular_tol = float(singular_tol)
        self._geom = (a1, a2, b, c1, c2, c3, c4)
        k2 = a2 * a2 + c3 * c3
        p = np.empty(N_PARAMS)
        p[P_A1:P_C4 + 1] = self._geom
        p[P_OFFSETS:P_OFFSETS + 6] = offsets
        p[P_SIGNS:P_SIGNS + 6] = signs
        p[P_LOWER:P_LOWER + 6] = -math.inf if self._lower is None else self._lower
        p[P_UPPER:P_UPPER + 6] = math.inf if self._upper is None else self._upper
        p[P_SINGULAR_TOL] = self._singular_tol
        # Constants of the inverse: c2², κ², 2·c2, 2·c2·κ, ψ3.
        p[P_C2SQ], p[P_K2], p[P_TWO_C2] = c2 * c2, k2, 2.0 * c2
        p[P_TWO_C2K], p[P_PSI3] = 2.0 * c2 * math.sqrt(k2), math.atan2(a2, c3)
        self.kernel_params = p
        _warm_up(p)

    # ------------------------------------------------------------ properties
    @property
    def params(self):
        """The :class:`~wtp.profiles.OPWParameters` of this robot."""
        return self._params

    @property
    def lower(self) -> np.ndarray | None:
        """(6,) lower joint limits [rad], or ``None``."""
        return self._lower

    @property
    def upper(self) -> np.ndarray | None:
        """(6,) upper joint limits [rad], or ``None``."""
        return self._upper

    def opw_from_joints(self, q) -> np.ndarray:
        """(…, 6) OPW angles ``q · sign − offset`` from joint angles [rad]."""
        return np.asarray(q, dtype=float) * self._signs - self._offsets

    def joints_from_opw(self, q_opw) -> np.ndarray:
        """(…, 6) joint angles ``(q_opw + offset) · sign`` [rad] from OPW angles."""
        return (np.asarray(q_opw, dtype=float) + self._offsets) * self._signs

    # ------------------------------------------------------------ forward
    def fk(self, q) -> np.ndarray:
        """Placement of the flange in the base, ``base_M_flange``.

        Args:
            q: six joint angles [rad] (sequence or (6,) array).

        Returns:
            (4, 4) homogeneous transform [m] (kernel :func:`opw_fk`).
        """
        out = np.empty((4, 4))
        opw_fk(self.kernel_params, _joints6("q", q), out)
        return out

    # ------------------------------------------------------------ inverse
    def ik_opw(self, pose, q_hold=None) -> list[tuple]:
        """All IK solutions in raw OPW angles, unwrapped and unfiltered.

        Args:
            pose: (4, 4) ``base_M_flange``.
            q_hold: six joint angles [rad] whose q1 and q4 are kept at the
                shoulder and wrist singularities (zeros if ``None``).

        Returns:
            list of up to 8 tuples (θ1, …, θ6) of OPW angles [rad].

        Raises:
            UnreachablePose: the pose has NaN or infinite entries.
        """
        (s1, s4), (o1, o4) = self._signs[[0, 3]].tolist(), self._offsets[[0, 3]].tolist()
        if q_hold is None:
            t1_hold, t4_hold = -o1, -o4
        else:
            t1_hold, t4_hold = float(q_hold[0]) * s1 - o1, float(q_hold[3]) * s4 - o4
        out = np.empty((MAX_SOLUTIONS, 6))
        n = opw_ik_opw(self.kernel_params, _pose44(pose), t1_hold, t4_hold, out)
        if n < 0:
            raise UnreachablePose("pose has non-finite entries")
        return [tuple(row) for row in out[:n].tolist()]

    def ik(self, pose, q_hold=None) -> np.ndarray:
        """All finite IK solutions of the flange pose, in joint angles.

        Args:
            pose: (4, 4) ``base_M_flange`` [m].
            q_hold: six joint angles [rad] whose q1 and q4 are kept at the
                shoulder and wrist singularities (zeros if ``None``).

        Returns:
            (n, 6) joint angles [rad], 0 ≤ n ≤ 8: each joint wrapped into
            [−π, π), then shifted by ±2π into the limits if that brings it in;
            solutions that stay outside the limits are dropped (when the
            model has limits). Order: shoulder front/back × elbow × wrist.

        Raises:
            UnreachablePose: the pose has NaN or infinite entries (an
                unreachable but finite pose gives an empty array).

        Notes:
            The rotation part of ``pose`` is trusted to be orthonormal.
        """
        hold = np.zeros(6) if q_hold is None else _joints6("q_hold", q_hold)
        out = np.empty((MAX_SOLUTIONS, 6))
        n = opw_ik(self.kernel_params, _pose44(pose), hold, out)
        if n < 0:
            raise UnreachablePose("pose has non-finite entries")
        return out[:n].copy()

    def ik_nearest(self, pose, q_ref) -> np.ndarray:
        """The IK solution nearest ``q_ref``, within the joint limits.

        Args:
            pose: (4, 4) ``base_M_flange`` [m].
            q_ref: six joint angles [rad], usually the current configuration.

        Returns:
            (6,) joint angles [rad]. Each joint is taken as the 2π-equivalent
            angle closest to ``q_ref`` (so joints with more than one turn of
            travel stay continuous), shifted by ±2π into the limits if needed.
            "Nearest" minimises the sum of squared joint differences. At a
            singular wrist q4 stays at ``q_ref[3]``, at the shoulder
            singularity q1 at ``q_ref[0]``. (Kernel :func:`opw_ik_nearest`.)

        Raises:
            UnreachablePose: the pose is not finite, the wrist centre is out
                of reach, or every solution lies outside the joint limits.
            KinematicsError: ``q_ref`` is not finite.
        """
        T = _pose44(pose)
        ref = _joints6("q_ref", q_ref)
        out = np.empty(6)
        status = opw_ik_nearest(self.kernel_params, T, ref, out)
        if status:
            self._raise_ik(status, T, ref, q_ref)
        return out

    def _raise_ik(self, status: int, bMf: np.ndarray, q_ref: np.ndarray, given=None):
        """The exception of an :func:`opw_ik_nearest` status (``bMf`` the target
        solved, ``given`` the caller's ``q_ref`` for the message)."""
        if status == IK_NONFINITE_REF:
            shown = q_ref.tolist() if given is None or type(given) is np.ndarray else list(given)
            raise KinematicsError(f"q_ref must be finite, got {shown}")
        if status == IK_NONFINITE_POSE:
            raise UnreachablePose("pose has non-finite entries")
        if status == IK_OUT_OF_REACH:
            raise UnreachablePose("wrist centre out of reach")
        if status == IK_ARMS_OUTSIDE_LIMITS:
            p = self.kernel_params
            arm = _arm(p, bMf, float(q_ref[0]) * p[P_SIGNS] - p[P_OFFSETS])
            n = sum(1 for k in range(4) if not math.isnan(arm[3 * k]))
            raise UnreachablePose(f"all {n} arm solutions outside the joint limits")
        if status == IK_WRISTS_OUTSIDE_LIMITS:
            raise UnreachablePose("every solution has a wrist joint outside the joint limits")
        raise KinematicsError(f"opw_ik_nearest: unknown status {status}")  # pragma: no cover

    def __repr__(self) -> str:
        a1, a2, b, c1, c2, c3, c4 = self._geom
        return (f"OPWKinematics(a1={a1}, a2={a2}, b={b}, c1={c1}, c2={c2}, c3={c3}, "
                f"c4={c4}, offsets={self._offsets.tolist()}, signs={self._signs.tolist()})")


def _warm_up(params: np.ndarray) -> None:
    """Run every OPW kernel once (compiles, or loads the cache, outside the cycle)."""
    q = np.zeros(6)
    T = np.empty((4, 4))
    work = np.empty((4, 4))
    out6 = np.empty(6)
    out86 = np.empty((MAX_SOLUTIONS, 6))
    opw_fk(params, q, T)
    opw_fk_frame(params, q, np.eye(4), work)
    opw_ik_nearest(params, T, q, out6)
    opw_ik_nearest_frame(params, work, np.eye(4), q, T, out6)
    opw_ik_opw(params, T, 0.0, 0.0, out86)
    opw_ik(params, T, q, out86)
    _arm(params, T, 0.0)


def _check_transform(name: str, value) -> np.ndarray:
    """A clean read-only float64 copy of a rigid 4×4 transform, or KinematicsError."""
    from wtp.frames import check_rotation

    m = np.array(value, dtype=float)
    if m.shape != (4, 4):
        raise KinematicsError(f"{name}: expected a 4×4 transform, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise KinematicsError(f"{name}: entries must be finite")
    if np.max(np.abs(m[3] - (0.0, 0.0, 0.0, 1.0))) > 1e-12:
        raise KinematicsError(f"{name}: last row must be [0, 0, 0, 1], got {m[3].tolist()}")
    try:
        check_rotation(m[:3, :3], tol=1e-6)
    except ValueError as exc:
        raise KinematicsError(f"{name}: {exc}") from exc
    m.setflags(write=False)
    return m


@dataclass(frozen=True)
class _Chain:
    """Fixed transforms from the flange to each named frame (and back)."""

    flange_M: dict
    M_flange: dict


class RobotModel:
    """A robot with its fixed chain flange → sensor → handle / TCP.

    Args:
        kinematics: :class:`~wtp.profiles.OPWParameters` (analytic IK) or
            :class:`~wtp.profiles.UrdfKinematics` (pinocchio, damped least
            squares IK).
        lower, upper: (6,) joint limits [rad].
        flange_M_sensor: (4, 4) placement of the sensor frame in the flange.
        sensor_M_handle, sensor_M_tcp: (4, 4) tool frames in the sensor
            frame, or ``None`` when no tool is mounted (then the frames
            ``handle`` and ``tcp`` do not exist).
        name: robot name, for messages.
        singular_tol: wrist-singularity threshold of the OPW solver (see
            :class:`OPWKinematics`).

    Raises:
        KinematicsError: invalid parameters, limits or transforms.

    Notes:
        Frame names: ``"flange"``, ``"sensor"``, ``"handle"``, ``"tcp"``.
        The model is immutable; :attr:`pinocchio` is built on first use.
    """

    def __init__(self, kinematics, lower, upper, flange_M_sensor,
                 sensor_M_handle=None, sensor_M_tcp=None, name: str = "",
                 singular_tol: float = 1e-10):
        self._name = name
        self._lower, self._upper = _check_limits(lower, upper)
        if self._lower is None:
            raise KinematicsError("RobotModel needs joint limits")
        self._kinematics = kinematics
        fMs = _check_transform("flange_M_sensor", flange_M_sensor)
        flange_M = {"flange": np.eye(4), "sensor": fMs}
        if (sensor_M_handle is None) != (sensor_M_tcp is None):
            raise KinematicsError("give both sensor_M_handle and sensor_M_tcp, or neither")
        if sensor_M_handle is not None:
            sMh = _check_transform("sensor_M_handle", sensor_M_handle)
            sMt = _check_transform("sensor_M_tcp", sensor_M_tcp)
            flange_M["handle"] = fMs @ sMh
            flange_M["tcp"] = fMs @ sMt
            self._sensor_M_handle, self._sensor_M_tcp = sMh, sMt
        else:
            self._sensor_M_handle = self._sensor_M_tcp = None
        for m in flange_M.values():
            m.setflags(write=False)
        M_flange = {k: inverse(v) for k, v in flange_M.items()}
        for m in M_flange.values():
            m.setflags(write=False)
        self._chain = _Chain(flange_M, M_flange)
        # Writeable copies for the kernels (numba types read-only arrays apart).
        self._kernel_flange_M = {k: v.copy() for k, v in flange_M.items()}
        self._kernel_M_flange = {k: v.copy() for k, v in M_flange.items()}
        self._pin = None
        # Duck-typed (wtp.profiles is a layer below wtp.model and is not imported).
        if all(hasattr(kinematics, k) for k in ("a1", "a2", "b", "c1", "c2", "c3", "c4")):
            self._opw = OPWKinematics(kinematics, self._lower, self._upper, singular_tol)
        elif all(hasattr(kinematics, k) for k in ("urdf", "base_link", "tip_link")):
            self._opw = None
            self._pin = PinocchioRobot.from_urdf(
                kinematics.urdf, kinematics.base_link, kinematics.tip_link,
                lower=self._lower, upper=self._upper, **self._tool_frames())
        else:
            raise KinematicsError(
                f"kinematics must be OPWParameters or UrdfKinematics, got {type(kinematics).__name__}")

    @classmethod
    def from_profiles(cls, robot, tool=None) -> "RobotModel":
        """The model of a :class:`~wtp.profiles.RobotProfile` with an optional
        :class:`~wtp.profiles.ToolProfile` (whose ``flange_M_sensor``, when set,
        overrides the robot's)."""
        fMs = robot.flange_M_sensor
        sMh = sMt = None
        if tool is not None:
            if tool.flange_M_sensor is not None:
                fMs = tool.flange_M_sensor
            sMh, sMt = tool.sensor_M_handle, tool.sensor_M_tcp
        return cls(robot.kinematics, robot.joint_lower, robot.joint_upper, fMs,
                   sMh, sMt, name=robot.name)

    def _tool_frames(self) -> dict:
        c = self._chain.flange_M
        return {"flange_M_sensor": c["sensor"], "sensor_M_handle": self._sensor_M_handle,
                "sensor_M_tcp": self._sensor_M_tcp}

    # ------------------------------------------------------------ properties
    @property
    def name(self) -> str:
        """The robot's name."""
        return self._name

    @property
    def kinematics(self):
        """The kinematics parameters (OPWParameters or UrdfKinematics)."""
        return self._kinematics

    @property
    def opw(self) -> OPWKinematics | None:
        """The analytic solver (with the joint limits), or ``None`` for a URDF robot."""
        return self._opw

    @property
    def lower(self) -> np.ndarray:
        """(6,) lower joint limits [rad]."""
        return self._lower

    @property
    def upper(self) -> np.ndarray:
        """(6,) upper joint limits [rad]."""
        return self._upper

    @property
    def frames(self) -> tuple[str, ...]:
        """The frame names this model knows."""
        return tuple(self._chain.flange_M)

    @property
    def flange_M_sensor(self) -> np.ndarray:
        """(4, 4) sensor frame in the flange (the tool's override if it has one)."""
        return self._chain.flange_M["sensor"]

    @property
    def sensor_M_handle(self) -> np.ndarray | None:
        """(4, 4) handle frame in the sensor frame, or ``None`` without a tool."""
        return self._sensor_M_handle

    @property
    def sensor_M_tcp(self) -> np.ndarray | None:
        """(4, 4) TCP frame in the sensor frame, or ``None`` without a tool."""
        return self._sensor_M_tcp

    def flange_M(self, frame: str) -> np.ndarray:
        """(4, 4) placement of ``frame`` in the flange."""
        try:
            return self._chain.flange_M[frame]
        except KeyError:
            raise self._unknown(frame) from None

    def _unknown(self, frame) -> KinematicsError:
        return KinematicsError(
            f"unknown frame {frame!r}; this model has {', '.join(self._chain.flange_M)}"
            + ("" if "tcp" in self._chain.flange_M else " (no tool mounted)"))

    @property
    def pinocchio(self) -> "PinocchioRobot":
        """A :class:`PinocchioRobot` of this robot and its frames (built on first use)."""
        if self._pin is None:
            self._pin = PinocchioRobot.from_opw(
                self._kinematics, lower=self._lower, upper=self._upper, **self._tool_frames())
        return self._pin

    # ------------------------------------------------------------ kinematics
    def fk(self, q, frame: str = "flange") -> np.ndarray:
        """Placement of ``frame`` in the base, ``base_M_frame``.

        Args:
            q: six joint angles [rad].
            frame: ``"flange"``, ``"sensor"``, ``"handle"`` or ``"tcp"``.

        Returns:
            (4, 4) transform [m].
        """
        if frame not in self._chain.flange_M:
            raise self._unknown(frame)
        if self._opw is not None:
            if frame == "flange":
                return self._opw.fk(q)
            out = np.empty((4, 4))
            opw_fk_frame(self._opw.kernel_params, _joints6("q", q),
                         self._kernel_flange_M[frame], out)
            return out
        return self._pin.fk(q, frame)

    def ik_nearest(self, pose, q_ref, frame: str = "flange") -> np.ndarray:
        """Joint angles [rad] that put ``frame`` at ``pose``, nearest ``q_ref``.

        Args:
            pose: (4, 4) ``base_M_frame``.
            q_ref: six joint angles [rad] (usually the current ones).
            frame: which frame ``pose`` places.

        Returns:
            (6,) joint angles within the limits.

        Raises:
            UnreachablePose: no solution within the limits (OPW), or damped
                least squares did not converge (URDF).
        """
        try:
            Mf = self._kernel_M_flange[frame]
        except KeyError:
            raise self._unknown(frame) from None
        opw = self._opw
        if opw is not None:
            if frame == "flange":
                return opw.ik_nearest(pose, q_ref)
            ref = _joints6("q_ref", q_ref)
            bMf = np.empty((4, 4))
            out = np.empty(6)
            status = opw_ik_nearest_frame(opw.kernel_params, _pose44(pose), Mf, ref, bMf, out)
            if status:
                opw._raise_ik(status, bMf, ref, q_ref)
            return out
        return self._pin.ik_dls(pose, q_ref, frame)

    def ik(self, pose, frame: str = "flange") -> np.ndarray:
        """All IK solutions within the limits, (n, 6) [rad] (OPW robots only).

        Raises:
            KinematicsError: a URDF robot (no closed form; use :meth:`ik_nearest`).
        """
        try:
            Mf = self._chain.M_flange[frame]
        except KeyError:
            raise self._unknown(frame) from None
        if self._opw is None:
            raise KinematicsError(
                f"{self._name or 'this robot'}: all-solutions IK needs OPW kinematics")
        return self._opw.ik(np.asarray(pose) @ Mf)

    def jacobian(self, q, frame: str = "flange") -> np.ndarray:
        """(6, 6) Jacobian [v; ω] of ``frame``'s origin in base axes (see :class:`PinocchioRobot`)."""
        return self.pinocchio.jacobian(q, frame)

    def within_limits(self, q, margin: float = 0.0) -> bool:
        """Whether all six joints lie in ``[lower + margin, upper − margin]`` [rad]."""
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self._lower + margin) and np.all(q <= self._upper - margin))

    def __repr__(self) -> str:
        kind = "OPW" if self._opw is not None else "URDF"
        return f"RobotModel({self._name!r}, {kind}, frames={self.frames})"


class PinocchioRobot:
    """A pinocchio model of the robot with the frames flange, sensor, handle, tcp.

    Build it with :meth:`from_opw` (the same OPW parameters as
    :class:`OPWKinematics`, signs and offsets folded into the joints so that
    pinocchio's q equals wtp's q) or :meth:`from_urdf`.

    Args:
        model: a ``pinocchio.Model`` with ``nq = nv = 6`` that already holds
            the frames named in ``frame_ids``; it is not modified afterwards.
        frame_ids: mapping from wtp frame name to pinocchio frame index.
        base_M_world: (4, 4) placement of pinocchio's world in the robot
            base (identity when the base is the model's root).

    Notes:
        The model (immutable description) and the data (workspace) are kept
        apart: every method takes an optional ``data`` from
        :meth:`create_data`, and uses a private one otherwise. Jacobians are
        ``[v; ω]``: the linear velocity of the frame origin and the angular
        velocity, both in base axes (pinocchio's LOCAL_WORLD_ALIGNED, turned
        into the base).
    """

    def __init__(self, model, frame_ids: dict, base_M_world=None):
        import pinocchio as pin

        if model.nq != 6 or model.nv != 6:
            raise KinematicsError(
                f"pinocchio model must have 6 one-DoF joints, got nq={model.nq}, nv={model.nv}")
        self._pin = pin
        self._model = model
        self._frame_ids = dict(frame_ids)
        bMw = np.eye(4) if base_M_world is None else _check_transform("base_M_world", base_M_world)
        self._base_M_world = pin.SE3(bMw[:3, :3].copy(), bMw[:3, 3].copy())
        self._world_M_base = self._base_M_world.inverse()
        self._R6 = np.zeros((6, 6))
        self._R6[:3, :3] = bMw[:3, :3]
        self._R6[3:, 3:] = bMw[:3, :3]
        self._identity_base = bool(np.allclose(bMw, np.eye(4), atol=0.0, rtol=0.0))
        self._data = model.createData()

    # ------------------------------------------------------------ builders
    @staticmethod
    def _tool_frame_placements(flange_M_sensor, sensor_M_handle, sensor_M_tcp) -> dict:
        fMs = np.eye(4) if flange_M_sensor is None else _check_transform(
            "flange_M_sensor", flange_M_sensor)
        out = {"sensor": fMs}
        if (sensor_M_handle is None) != (sensor_M_tcp is None):
            raise KinematicsError("give both sensor_M_handle and sensor_M_tcp, or neither")
        if sensor_M_handle is not None:
            out["handle"] = fMs @ _check_transform("sensor_M_handle", sensor_M_handle)
            out["tcp"] = fMs @ _check_transform("sensor_M_tcp", sensor_M_tcp)
        return out

    @classmethod
    def _add_frames(cls, model, joint_id: int, joint_M_flange: np.ndarray, tool: dict) -> dict:
        import pinocchio as pin

        ids = {}
        for name, fM in (("flange", np.eye(4)), *tool.items()):
            jM = joint_M_flange @ fM
            frame = pin.Frame(f"wtp:{name}", joint_id, pin.SE3(jM[:3, :3].copy(), jM[:3, 3].copy()),
                              pin.FrameType.OP_FRAME)
            ids[name] = model.addFrame(frame)
        return ids

    @classmethod
    def from_opw(cls, params, lower=None, upper=None, flange_M_sensor=None,
                 sensor_M_handle=None, sensor_M_tcp=None) -> "PinocchioRobot":
        """The OPW robot as a chain of six revolute joints.

        Args:
            params: :class:`~wtp.profiles.OPWParameters`.
            lower, upper: (6,) joint limits [rad] stored in the model (±2π if None).
            flange_M_sensor, sensor_M_handle, sensor_M_tcp: (4, 4) tool chain;
                without them only ``flange`` and ``sensor`` (= flange) exist.

        Notes:
            Joint i turns about ``sign_i`` times its OPW axis (z, y, y, z, y,
            z) and its placement carries the fixed rotation ``−offset_i``
            about that axis, so that the joint rotation is ``q·sign − offset``.
            Joints 4–6 sit at the wrist centre, the flange c4 beyond it.
        """
        import pinocchio as pin

        OPWKinematics(params)  # validates the parameters
        lo, hi = _check_limits(lower, upper)
        if lo is None:
            lo, hi = np.full(6, -_TWO_PI), np.full(6, _TWO_PI)
        a1, a2, b, c1, c2, c3, c4 = (float(x) for x in (
            params.a1, params.a2, params.b, params.c1, params.c2, params.c3, params.c4))
        signs = np.asarray(params.signs, dtype=float)
        offsets = np.asarray(params.offsets, dtype=float)
        axes = "zyyzyz"
        positions = [(0.0, 0.0, 0.0), (a1, b, c1), (0.0, 0.0, c2), (a2, 0.0, c3),
                     (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)]
        model = pin.Model()
        model.name = "opw"
        parent = 0
        for i in range(6):
            axis = np.zeros(3)
            axis["xyz".index(axes[i])] = signs[i]
            R = pin.utils.rotate(axes[i], -offsets[i])
            placement = pin.SE3(R, np.array(positions[i]))
            parent = model.addJoint(
                parent, pin.JointModelRevoluteUnaligned(axis), placement, f"joint_{i + 1}",
                np.full(1, 1e3), np.full(1, 10.0), lo[i:i + 1].copy(), hi[i:i + 1].copy())
            # A small body so dynamics-based algorithms stay well posed.
            model.appendBodyToJoint(parent, pin.Inertia.FromSphere(1.0, 0.05), pin.SE3.Identity())
        joint_M_flange = np.eye(4)
        joint_M_flange[2, 3] = c4
        tool = cls._tool_frame_placements(flange_M_sensor, sensor_M_handle, sensor_M_tcp)
        ids = cls._add_frames(model, parent, joint_M_flange, tool)
        return cls(model, ids)

    @classmethod
    def from_urdf(cls, path, base_link: str, tip_link: str, lower=None, upper=None,
                  flange_M_sensor=None, sensor_M_handle=None, sensor_M_tcp=None) -> "PinocchioRobot":
        """A robot from a URDF file: the chain of joints from ``base_link`` to ``tip_link``.

        Args:
            path: URDF file.
            base_link: the robot base link (fixed to the URDF root, maybe
                through fixed joints); poses are expressed in it.
            tip_link: the flange link.
            lower, upper: (6,) joint limits [rad] overriding the URDF's.
            flange_M_sensor, sensor_M_handle, sensor_M_tcp: tool chain.

        Raises:
            KinematicsError: the file does not load, a link is missing, the
                chain does not have exactly six one-DoF joints (continuous
                joints, which pinocchio gives two coordinates, are refused),
                or ``base_link`` moves.
        """
        import pinocchio as pin

        try:
            full = pin.buildModelFromUrdf(str(path))
        except (ValueError, RuntimeError, OSError) as exc:
            raise KinematicsError(f"{path}: cannot load URDF: {exc}") from exc
        for link in (base_link, tip_link):
            if not full.existFrame(link):
                names = sorted({f.name for f in full.frames if f.type == pin.FrameType.BODY})
                raise KinematicsError(f"{path}: no link {link!r}; links: {', '.join(names)}")
        tip = full.frames[full.getFrameId(tip_link)]
        chain = set()
        j = tip.parentJoint
        while j != 0:
            chain.add(j)
            j = full.parents[j]
        lock = [j for j in range(1, full.njoints) if j not in chain]
        model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
        if model.nq != 6 or model.nv != 6:
            raise KinematicsError(
                f"{path}: chain {base_link} → {tip_link} must have 6 one-DoF joints, "
                f"got nq={model.nq}, nv={model.nv}")
        base = model.frames[model.getFrameId(base_link)]
        if base.parentJoint != 0:
            raise KinematicsError(f"{path}: base link {base_link!r} moves with joint "
                                  f"{model.names[base.parentJoint]!r}")
        if lower is not None or upper is not None:
            lo, hi = _check_limits(lower, upper)
            model.lowerPositionLimit = lo.copy()
            model.upperPositionLimit = hi.copy()
        tip = model.frames[model.getFrameId(tip_link)]
        tool = cls._tool_frame_placements(flange_M_sensor, sensor_M_handle, sensor_M_tcp)
        ids = cls._add_frames(model, tip.parentJoint, tip.placement.homogeneous, tool)
        world_M_base = base.placement.homogeneous
        return cls(model, ids, base_M_world=inverse(world_M_base))

    # ------------------------------------------------------------ accessors
    @property
    def model(self):
        """The ``pinocchio.Model`` (do not modify it)."""
        return self._model

    def create_data(self):
        """A fresh ``pinocchio.Data`` workspace for this model."""
        return self._model.createData()

    @property
    def frames(self) -> tuple[str, ...]:
        """The wtp frame names the model holds."""
        return tuple(self._frame_ids)

    @property
    def lower(self) -> np.ndarray:
        """(6,) lower joint limits [rad] of the model."""
        return np.array(self._model.lowerPositionLimit)

    @property
    def upper(self) -> np.ndarray:
        """(6,) upper joint limits [rad] of the model."""
        return np.array(self._model.upperPositionLimit)

    def frame_id(self, frame: str) -> int:
        """Pinocchio frame index of a wtp frame name."""
        try:
            return self._frame_ids[frame]
        except KeyError:
            raise KinematicsError(
                f"unknown frame {frame!r}; this model has {', '.join(self._frame_ids)}") from None

    def _q(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (6,):
            raise KinematicsError(f"q: expected 6 joint angles, got shape {q.shape}")
        return q

    # ------------------------------------------------------------ kinematics
    def _placement(self, q, fid, data):
        pin = self._pin
        pin.forwardKinematics(self._model, data, q)
        return pin.updateFramePlacement(self._model, data, fid)

    def fk(self, q, frame: str = "flange", data=None) -> np.ndarray:
        """(4, 4) ``base_M_frame`` at joint angles ``q`` (6,) [rad]."""
        fid = self.frame_id(frame)
        data = self._data if data is None else data
        oMf = self._placement(self._q(q), fid, data)
        if self._identity_base:
            return oMf.homogeneous
        return (self._base_M_world * oMf).homogeneous

    def jacobian(self, q, frame: str = "flange", data=None) -> np.ndarray:
        """(6, 6) Jacobian ``[v; ω] = J q̇`` of ``frame``'s origin, base axes.

        Args:
            q: (6,) joint angles [rad].
            frame: wtp frame name.

        Returns:
            (6, 6): rows 0–2 linear velocity [m/s per rad/s], rows 3–5
            angular velocity [rad/s per rad/s].
        """
        pin = self._pin
        fid = self.frame_id(frame)
        data = self._data if data is None else data
        J = pin.computeFrameJacobian(self._model, data, self._q(q), fid,
                                     pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return J if self._identity_base else self._R6 @ J

    def manipulability(self, q, frame: str = "flange", part: str = "full", data=None) -> float:
        """Yoshikawa's manipulability ``sqrt(det(J Jᵀ))``.

        Args:
            q: (6,) joint angles [rad].
            frame: wtp frame name.
            part: ``"full"`` (the 6×6 Jacobian, = |det J|) or
                ``"translation"`` (its 3×6 linear-velocity rows [m³/rad³]).

        Returns:
            The measure; 0 at a singularity.
        """
        J = self.jacobian(q, frame, data)
        if part == "translation":
            J = J[:3]
        elif part != "full":
            raise KinematicsError(f"part must be 'full' or 'translation', got {part!r}")
        return math.sqrt(max(0.0, float(np.linalg.det(J @ J.T))))

    def ik_dls(self, pose, q0, frame: str = "flange", tol: float = 1e-10,
               max_iter: int = 100, damping: float = 1e-10, max_step: float = 0.5,
               data=None) -> np.ndarray:
        """Damped least squares IK from ``q0``, within the model's joint limits.

        Args:
            pose: (4, 4) wanted ``base_M_frame``.
            q0: (6,) start configuration [rad] (the solution found is the one
                this start converges to, usually the nearest).
            frame: wtp frame name.
            tol: stop when the norm of the SE(3) error (log, frame axes;
                m and rad mixed) is below this.
            max_iter: iteration budget.
            damping: λ² of ``Δq = −Jᵀ (J Jᵀ + λ² I)⁻¹ e``, scaled by
                ``1 + |e|²`` so that far poses are approached cautiously.
            max_step: largest joint step per iteration [rad].

        Returns:
            (6,) joint angles [rad].

        Raises:
            UnreachablePose: no convergence within ``max_iter`` (the reason
                gives the final error), e.g. out of reach or blocked by limits.
        """
        pin = self._pin
        model = self._model
        fid = self.frame_id(frame)
        data = self._data if data is None else data
        target = _check_transform("pose", pose)
        bMdes = pin.SE3(target[:3, :3].copy(), target[:3, 3].copy())
        oMdes = bMdes if self._identity_base else self._world_M_base * bMdes
        q = self._q(q0).copy()
        lo, hi = model.lowerPositionLimit, model.upperPositionLimit
        q = np.clip(q, lo, hi)
        eye6 = np.eye(6)
        err_norm = math.inf
        for _ in range(max_iter):
            oMf = self._placement(q, fid, data)
            fMd = oMf.actInv(oMdes)
            err = pin.log6(fMd).vector
            err_norm = float(np.linalg.norm(err))
            if err_norm < tol:
                return q
            J = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL)
            J = -pin.Jlog6(fMd.inverse()) @ J
            lam = damping * (1.0 + err_norm * err_norm)
            dq = -J.T @ np.linalg.solve(J @ J.T + lam * eye6, err)
            step = float(np.max(np.abs(dq)))
            if step > max_step:
                dq *= max_step / step
            q = np.clip(q + dq, lo, hi)
        raise UnreachablePose(
            f"damped least squares did not converge in {max_iter} iterations "
            f"(error {err_norm:.3g}, tolerance {tol:.3g})")

    def __repr__(self) -> str:
        return f"PinocchioRobot({self._model.name!r}, frames={self.frames})"
