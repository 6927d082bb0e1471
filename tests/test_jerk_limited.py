"""mavctl.autopilot.jerk_limited: every sample of a profile within its velocity,
acceleration and jerk bounds, continuous in position, velocity and acceleration, and at rest
at the end (sampled at 1 ms; jerk from the acceleration's differences)."""

import math

import pytest

from mavctl.autopilot.jerk_limited import JerkLimits, PathProfile, PointProfile

DT = 0.001
EPS = 1e-6
PX4 = dict(acc_hor_m_s2=3.0, acc_up_m_s2=4.0, acc_down_m_s2=3.0, jerk_m_s3=4.0)


def samples(profile, t0: float):
    n = int(math.ceil(profile.duration_s / DT)) + 20
    return [(t0 + k * DT, *profile.sample(t0 + k * DT)) for k in range(-5, n)]


def norm(v) -> float:
    return math.sqrt(sum(x * x for x in v))


def check_continuous_and_jerk(rows, jerk: float) -> None:
    """Steps of r, v, a between 1 ms samples as a jerk-bounded motion allows them."""
    for (_, r0, v0, a0), (_, r1, v1, a1) in zip(rows, rows[1:], strict=False):
        da = [y - x for x, y in zip(a0, a1, strict=True)]
        assert max(abs(x) for x in da) <= jerk * DT * (1 + EPS) + 1e-9  # |j| per axis
        assert norm([y - x for x, y in zip(v0, v1, strict=True)]) <= (norm(a0) + norm(a1)) * DT
        dr = norm([y - x for x, y in zip(r0, r1, strict=True)])
        assert dr <= (norm(v0) + norm(v1)) * DT + 1e-9


CASES = [  # start, end, speed: horizontal, diagonal, climb, descent, short (no cruise)
    ((0, 0, 2), (4, 0, 2), 1.0),
    ((1, -2, 3), (-3, 1, 3), 2.0),
    ((0, 0, 0), (0.5, 0, 2.5), 1.0),
    ((0, 0, 9), (1, 1, 1), 3.0),
    ((0, 0, 2), (0.2, 0.1, 2), 5.0),
]


@pytest.mark.parametrize("start,end,speed", CASES)
def test_path_profile_within_bounds_continuous_and_at_rest_at_the_end(start, end, speed):
    limits = JerkLimits(speed, **PX4)
    p = PathProfile(10.0, start, end, limits)
    rows = samples(p, 10.0)
    u = [(e - s) / math.dist(start, end) for s, e in zip(start, end, strict=True)]
    h = math.hypot(u[0], u[1])
    for _, r, v, a in rows:
        assert norm(v) <= speed * (1 + EPS)
        assert math.hypot(a[0], a[1]) <= 3.0 * (1 + EPS)  # MPC_ACC_HOR
        assert -3.0 * (1 + EPS) <= a[2] <= 4.0 * (1 + EPS)  # MPC_ACC_DOWN_MAX / _UP_MAX
        off = [x - s for x, s in zip(r, start, strict=True)]
        along = sum(o * ui for o, ui in zip(off, u, strict=True))
        cross = norm([o - along * ui for o, ui in zip(off, u, strict=True)])
        assert cross < 1e-9 and -1e-9 <= along <= math.dist(start, end) + 1e-9  # on the line
    check_continuous_and_jerk(rows, 4.0 * max(h, abs(u[2])) + 1e-9)
    assert rows[0][1:] == (tuple(map(float, start)), (0, 0, 0), (0, 0, 0))  # before t0
    assert p.sample(10.0 + p.duration_s + DT) == (end, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    r, v, a = p.sample(10.0 + p.duration_s)
    assert r == pytest.approx(end, abs=1e-9) and norm(v) + norm(a) < 1e-9
    before = p.sample(10.0 + p.duration_s - 1e-6)
    assert math.dist(before[0], end) < 1e-6 and norm(before[1]) < 1e-5


def test_path_profile_reaches_the_speed_on_a_long_segment_and_uses_the_jerk():
    p = PathProfile(0.0, (0, 0, 2), (10, 0, 2), JerkLimits(1.0, **PX4))
    rows = samples(p, 0.0)
    assert max(norm(v) for _, _, v, _ in rows) == pytest.approx(1.0)
    # jerk 4, speed 1: the acceleration peaks at sqrt(v j) = 2 m/s^2, below MPC_ACC_HOR
    assert max(norm(a) for _, _, _, a in rows) == pytest.approx(2.0, rel=1e-3)
    assert p.duration_s == pytest.approx(10.0 + 2 * math.sqrt(1.0 / 4.0))


def test_path_profile_from_a_moving_state_starts_there_and_brakes_to_a_lower_speed():
    """A re-timed segment: from 2 m/s (and 1 m/s^2) along the line, a new limit of 0.5 m/s."""
    limits = JerkLimits(0.5, **PX4)
    p = PathProfile(3.0, (1, 0, 2), (6, 0, 2), limits, v0_G=(2, 0, 0), a0_G=(1, 0, 0))
    rows = samples(p, 3.0)
    assert p.sample(3.0) == ((1.0, 0.0, 2.0), (2.0, 0.0, 0.0), (1.0, 0.0, 0.0))
    check_continuous_and_jerk(rows[5:], 4.0 + 1e-9)
    late = [v for t, _, v, _ in rows if t > 3.0 + 2.5]
    assert max(norm(v) for v in late) <= 0.5 * (1 + EPS)
    assert p.sample(3.0 + p.duration_s) == ((6, 0, 2), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_point_profile_from_any_state_per_axis_bounds_and_rest_at_the_target():
    limits = JerkLimits(2.0, **PX4, climb_m_s=1.5, descent_m_s=1.0)
    p = PointProfile(1.0, (0, 0, 2), (1.0, -0.5, 0.3), (0.5, 0, 0), (-3, 4, 1), limits)
    rows = samples(p, 1.0)
    for _, _, v, a in rows[5:]:
        assert abs(v[0]) <= 2.0 + EPS and abs(v[1]) <= 2.0 + EPS
        assert -1.0 - EPS <= v[2] <= 1.5 + EPS
        assert abs(a[0]) <= 3.0 + EPS and abs(a[1]) <= 3.0 + EPS and -3 - EPS <= a[2] <= 4 + EPS
    check_continuous_and_jerk(rows[5:], 4.0 + 1e-9)
    assert p.sample(1.0) == ((0, 0, 2), (1.0, -0.5, 0.3), (0.5, 0, 0))
    assert p.sample(1.0 + p.duration_s) == ((-3, 4, 1), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_limits_must_be_positive_and_finite():
    with pytest.raises(ValueError, match="jerk_m_s3"):
        JerkLimits(1.0, jerk_m_s3=0.0)
    with pytest.raises(ValueError, match="speed_m_s"):
        JerkLimits(math.nan)
