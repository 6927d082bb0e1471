"""The one place where MAVLink's NED/FRD frames meet the paper's z-up frames.

The paper's ground frame G has z up and leaves x_G free (Sec. II-A); mavctl fixes
x_G = North, so G is North-West-Up (NWU), and B is FLU (x forward, y left, z up).
MAVLink uses local NED and body FRD. Both pairs differ by the same proper rotation,
T = diag(1, -1, -1) (180 deg about x):

    r_NED = T r_G,   v_NED = T v_G,   Omega_FRD = T Omega_FLU,
    R_NED<-FRD = T R_G<-B T   <=>   q_NED_FRD = (q0, q1, -q2, -q3) of q_GB.

So a level vehicle with its nose north has q_GB = identity, MAVLink yaw 0; nose east is
a paper heading psi = -90 deg and MAVLink yaw +90 deg; a positive MAVLink roll (right side
down) is a negative rotation about x_B (FLU). Euler angles here are MAVLink's (ZYX, FRD in
NED), as ATTITUDE reports them.
"""

from __future__ import annotations

import math

from mavctl.core.so3 import Quat, Vec3


def vec_ned_from_g(v: Vec3) -> Vec3:
    """A vector in G (NWU) written in NED (or FLU -> FRD for body vectors)."""
    return (v[0], -v[1], -v[2])


vec_g_from_ned = vec_ned_from_g  # T is its own inverse
vec_frd_from_flu = vec_ned_from_g
vec_flu_from_frd = vec_ned_from_g


def quat_ned_frd_from_gb(q_GB: Quat) -> Quat:
    """q_NED_FRD (MAVLink's attitude quaternion, w x y z) from q_GB."""
    return (q_GB[0], q_GB[1], -q_GB[2], -q_GB[3])


quat_gb_from_ned_frd = quat_ned_frd_from_gb


def euler_ned_from_quat(q_NED_FRD: Quat) -> tuple[float, float, float]:
    """MAVLink (roll, pitch, yaw) [rad], ZYX Euler angles of q_NED_FRD; yaw in (-pi, pi]."""
    w, x, y, z = q_NED_FRD
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def quat_ned_from_euler(roll: float, pitch: float, yaw: float) -> Quat:
    """q_NED_FRD from MAVLink ZYX Euler angles [rad]."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def heading_g_from_yaw_ned(yaw_ned: float) -> float:
    """Paper heading psibar [rad] (about z_G up, from x_G = North) for a MAVLink yaw."""
    return -yaw_ned


yaw_ned_from_heading_g = heading_g_from_yaw_ned
