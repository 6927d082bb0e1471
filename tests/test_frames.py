"""NED/FRD <-> paper frames, with known attitudes."""

import math

import numpy as np
import pytest

from mavctl.core.so3 import attitude_matrix, euler123_attitude_matrix, quat_from_attitude_matrix
from mavctl.link.frames import (
    euler_ned_from_quat,
    heading_g_from_yaw_ned,
    quat_gb_from_ned_frd,
    quat_ned_frd_from_gb,
    quat_ned_from_euler,
    vec_flu_from_frd,
    vec_ned_from_g,
)


def body_axes_in_g(q_GB):
    """Rows: body x, y, z axes written in G (rows of D)."""
    return np.array(attitude_matrix(q_GB))


def test_level_nose_north_is_yaw_zero():
    roll, pitch, yaw = euler_ned_from_quat(quat_ned_frd_from_gb((1.0, 0.0, 0.0, 0.0)))
    assert (roll, pitch, yaw) == pytest.approx((0.0, 0.0, 0.0))


def test_nose_east_is_yaw_plus_90():
    # nose east: body x along East. G is NWU, so East is -y_G: heading psi = -90 deg
    q_GB = quat_from_attitude_matrix(euler123_attitude_matrix(0.0, 0.0, -math.pi / 2))
    np.testing.assert_allclose(body_axes_in_g(q_GB)[0], [0, -1, 0], atol=1e-12)
    roll, pitch, yaw = euler_ned_from_quat(quat_ned_frd_from_gb(q_GB))
    assert (
        yaw == pytest.approx(math.pi / 2)
        and roll == pytest.approx(0)
        and pitch == (pytest.approx(0))
    )
    assert heading_g_from_yaw_ned(yaw) == pytest.approx(-math.pi / 2)


def test_positive_roll_lowers_the_right_side():
    q_GB = quat_gb_from_ned_frd(quat_ned_from_euler(math.radians(20), 0.0, 0.0))
    right_G = -body_axes_in_g(q_GB)[1]  # body -y (FLU) is the right side
    assert right_G[2] < 0  # z_G up: the right side is lower
    assert right_G[2] == pytest.approx(-math.sin(math.radians(20)))


def test_positive_pitch_raises_the_nose():
    q_GB = quat_gb_from_ned_frd(quat_ned_from_euler(0.0, math.radians(10), 0.0))
    assert body_axes_in_g(q_GB)[0][2] == pytest.approx(math.sin(math.radians(10)))


@pytest.mark.parametrize("seed", range(10))
def test_round_trips_and_vector_consistency(seed):
    rng = np.random.default_rng(seed)
    roll, pitch, yaw = rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)
    q_ned = quat_ned_from_euler(roll, pitch, yaw)
    assert euler_ned_from_quat(q_ned) == pytest.approx((roll, pitch, yaw))
    q_GB = quat_gb_from_ned_frd(q_ned)
    assert quat_ned_frd_from_gb(q_GB) == pytest.approx(q_ned)
    # a body vector mapped to ground must agree whichever frame pair does it
    a_flu = rng.normal(size=3)
    a_g = np.array(attitude_matrix(q_GB)).T @ a_flu
    D_ned = np.array(attitude_matrix(q_ned))  # same algebra, NED <- FRD
    a_ned = D_ned.T @ np.array(vec_ned_from_g(tuple(a_flu)))
    np.testing.assert_allclose(vec_ned_from_g(tuple(a_g)), a_ned, atol=1e-12)
    assert vec_flu_from_frd(vec_ned_from_g(tuple(a_flu))) == pytest.approx(tuple(a_flu))


def test_altitude_is_minus_z_ned():
    assert vec_ned_from_g((1.0, 2.0, 3.0)) == (1.0, -2.0, -3.0)
