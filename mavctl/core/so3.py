"""Small 3-vector, rotation and MRP helpers on plain float tuples.

The controller's hot path runs at 1 kHz in CPython, where a numpy call on a 3-vector costs
about a microsecond; these helpers on tuples cost tens of nanoseconds. Everything here is
a pure function.

Conventions (see mavctl.core.state): quaternions scalar first; q_GB rotates B vectors into G;
the paper's attitude matrix D = D^{B/G} = R(q_GB)^T, stored as a tuple of three rows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

E3: Vec3 = (0.0, 0.0, 1.0)
IDENTITY: Mat3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a: Vec3, b: Vec3) -> Vec3:
    """a x b = [a x] b."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def norm(a: Vec3) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def matvec(M: Mat3, v: Vec3) -> Vec3:
    return (dot(M[0], v), dot(M[1], v), dot(M[2], v))


def mat_mul_transpose(A: Mat3, B: Mat3) -> Mat3:
    """A B^T: element ij is row_i(A) . row_j(B)."""
    (a0, a1, a2), (a3, a4, a5), (a6, a7, a8) = A
    (b0, b1, b2), (b3, b4, b5), (b6, b7, b8) = B
    return (
        (a0 * b0 + a1 * b1 + a2 * b2, a0 * b3 + a1 * b4 + a2 * b5, a0 * b6 + a1 * b7 + a2 * b8),
        (a3 * b0 + a4 * b1 + a5 * b2, a3 * b3 + a4 * b4 + a5 * b5, a3 * b6 + a4 * b7 + a5 * b8),
        (a6 * b0 + a7 * b1 + a8 * b2, a6 * b3 + a7 * b4 + a8 * b5, a6 * b6 + a7 * b7 + a8 * b8),
    )


def quat_multiply(a: Quat, b: Quat) -> Quat:
    """The Hamilton product a (x) b of two quaternions (scalar first)."""
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return (
        a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
    )


def attitude_matrix(q_GB: Quat) -> Mat3:
    """D^{B/G} = R(q_GB)^T: a_B = D a_G. Its rows are the body axes written in G."""
    q0, q1, q2, q3 = q_GB
    return (
        (1.0 - 2.0 * (q2 * q2 + q3 * q3), 2.0 * (q1 * q2 + q0 * q3), 2.0 * (q1 * q3 - q0 * q2)),
        (2.0 * (q1 * q2 - q0 * q3), 1.0 - 2.0 * (q1 * q1 + q3 * q3), 2.0 * (q2 * q3 + q0 * q1)),
        (2.0 * (q1 * q3 + q0 * q2), 2.0 * (q2 * q3 - q0 * q1), 1.0 - 2.0 * (q1 * q1 + q2 * q2)),
    )


def quat_from_attitude_matrix(D: Mat3) -> Quat:
    """Unit q with D = R(q)^T and q0 >= 0 (Shepperd's method: divides by the largest term)."""
    (d11, d12, d13), (d21, d22, d23), (d31, d32, d33) = D
    tr = d11 + d22 + d33
    if tr >= d11 and tr >= d22 and tr >= d33:
        q0 = 0.5 * math.sqrt(max(1.0 + tr, 0.0))
        s = 0.25 / q0
        q = (q0, (d23 - d32) * s, (d31 - d13) * s, (d12 - d21) * s)
    elif d11 >= d22 and d11 >= d33:
        q1 = 0.5 * math.sqrt(max(1.0 + 2.0 * d11 - tr, 0.0))
        s = 0.25 / q1
        q = ((d23 - d32) * s, q1, (d12 + d21) * s, (d13 + d31) * s)
    elif d22 >= d33:
        q2 = 0.5 * math.sqrt(max(1.0 + 2.0 * d22 - tr, 0.0))
        s = 0.25 / q2
        q = ((d31 - d13) * s, (d12 + d21) * s, q2, (d23 + d32) * s)
    else:
        q3 = 0.5 * math.sqrt(max(1.0 + 2.0 * d33 - tr, 0.0))
        s = 0.25 / q3
        q = ((d12 - d21) * s, (d13 + d31) * s, (d23 + d32) * s, q3)
    if q[0] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    return q


def mrp_from_attitude_matrix(D: Mat3) -> Vec3:
    """MRP p = a tan(theta/4) of an attitude matrix, equal to (21) wherever (21) is defined.

    (21) divides by z (z + 2), z = sqrt(1 + trace D), which is 0/0 at theta = 180 deg. The
    same value is p = q_vec / (1 + q0) with the quaternion of D taken with q0 >= 0 (the short
    way round), which is finite for every rotation: |p| <= 1, |p| = 1 exactly at 180 deg.
    """
    q0, q1, q2, q3 = quat_from_attitude_matrix(D)
    s = 1.0 / (1.0 + q0)
    return (q1 * s, q2 * s, q3 * s)


def euler123_attitude_matrix(phi: float, theta: float, psi: float) -> Mat3:
    """(58): the attitude matrix of the Euler 1-2-3 sequence (phi about x, theta, psi)."""
    sph, cph = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    sps, cps = math.sin(psi), math.cos(psi)
    return (
        (cps * cth, cps * sth * sph + sps * cph, -cps * sth * cph + sps * sph),
        (-sps * cth, -sps * sth * sph + cps * cph, sps * sth * cph + cps * sph),
        (sth, -cth * sph, cth * cph),
    )


def quat_from_euler123(phi: float, theta: float, psi: float) -> Quat:
    """q_GB whose attitude matrix is (58)."""
    return quat_from_attitude_matrix(euler123_attitude_matrix(phi, theta, psi))


def heading_of(q_GB: Quat) -> float:
    """Heading psi [rad] of the attitude q_GB in CA1's convention: the last angle of the
    Euler 1-2-3 sequence (58), psi = atan2(-D21, D11), about the body z axis.

    This is the psibar that CA1 would need to command the vehicle's own attitude with the
    vehicle's own thrust direction (its roll and pitch are irrelevant to it). For a level
    attitude it is the azimuth of the body x axis from x_G towards y_G; tilted, it differs
    from the ZYX yaw (euler_zyx_from_quat) by a term of second order in the tilt. Every
    heading the controller, the autopilot and the experiments take from a state is this one.
    """
    q0, q1, q2, q3 = q_GB
    # (58): D21 = 2 (q1 q2 - q0 q3) = -sps cth, D11 = 1 - 2 (q2^2 + q3^2) = cps cth
    return math.atan2(2.0 * (q0 * q3 - q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))


def euler_zyx_from_quat(q_GB: Sequence[float]) -> Vec3:
    """ZYX Euler angles (phi, theta, psi) [rad] of q_GB = Rz(psi) Ry(theta) Rx(phi);
    theta in [-pi/2, pi/2]. (The rig's gimbal angles; not CA1's 1-2-3 sequence.)"""
    q0, q1, q2, q3 = q_GB
    phi = math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    s = 2.0 * (q0 * q2 - q3 * q1)
    theta = math.asin(1.0 if s > 1.0 else -1.0 if s < -1.0 else s)
    psi = math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    return (phi, theta, psi)


def quat_from_euler_zyx(phi: float, theta: float, psi: float) -> Quat:
    """q_GB = Rz(psi) Ry(theta) Rx(phi), scalar first, with q0 >= 0 for |angles| < pi/2."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )
