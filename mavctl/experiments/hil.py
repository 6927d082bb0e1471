"""The paper's hardware-in-the-loop experiment (Sec. IV-B, Figs. 6-8): mission, record, metrics.

Mission (Sec. IV-B): the position command rbar_G is the sequence of line segments from
w0 = (0, 0, 0) through w1 = (0, 0, 10), w2 = (10, 0, 10) to w3 = (10, 10, 10) m, flown at
the constant speed vbar = 0.5 m/s with the constant heading psibar = 0, then held at w3
(the hold is ours: the paper does not say how long its run lasts after w3; HIL_HOLD_S).
The command reaches w1, w2, w3 at t = 20, 40, 60 s.

Frames and units (the paper's, mavctl.core.state): G = North-West-Up (z up), so w3 is 10 m
north and 10 m WEST of w2's start; B = FLU. Positions [m], time [s], torques [N m] in B,
forces [N], angles [rad] in a HilRecord and [deg] in the metrics. Roll, pitch and yaw are
the rig's ZYX angles (sim.plant.quanser_rig: q_GB = Rz(psi) Ry(theta) Rx(phi); positive pitch =
nose DOWN in FLU/NWU).

Producers: `fly_hil_in_process` runs the emulated rig (sim.QuanserRig) and the controller in
one process, with the body rate estimated from the encoder attitude (mavctl.service.rate_estimator),
as the real rig has no rate sensor. Another producer (a two-process MAVLink run) may build
a HilRecord from logged data: a HilRecord is a plain container.

Metrics (`hil_metrics`), all from the recorded time histories. t_1, t_2, t_3 =
waypoint_times_s, when the command reaches w1, w2, w3; t_0 = t_1 - 20 s, when it leaves w0.
The metrics of a waypoint the run does not reach (t_end < t_i) are None.
- peaks: max |roll|, |pitch| over the window [t_i - PEAK_WINDOW_S[0], t_i + PEAK_WINDOW_S[1]]
  (clipped to the run) around the command's arrival at w_i; Fig. 7's "peaks of less than
  5 degrees" at the waypoints.
- oscillation between waypoints: over the second half of the leg ending at w_i,
  [(t_{i-1} + t_i) / 2, t_i), after the corner transient has decayed: the half
  peak-to-peak (max - min) / 2 and the RMS about the window mean, of roll and pitch. For a
  sine of amplitude A these are A and A / sqrt(2). Fig. 7's "small amplitude (around 1
  degree)".
- settling after each waypoint: the time after t_i from which |r_G - rbar_G| stays inside
  SETTLING_BAND_M until the next waypoint's time (the end of the run for w3); 0 if it never
  leaves the band, None if it is outside at the window's last sample (never settles).
- RMS of Tbar_x, Tbar_y, of the horizontal torque |(Tbar_x, Tbar_y)| and of Fbar over the
  whole run (Fig. 8), max |roll|, |pitch| overall, and the final |r_G - w3|.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from mavctl.core.config import ActuatorModel, Airframe, Gains, RigParams
from mavctl.core.controller import FlightController, Law
from mavctl.core.trajectory import Trajectory
from mavctl.service.rate_estimator import RateEstimator, rate_estimator_for

Vec3 = tuple[float, float, float]

HIL_WAYPOINTS_G: tuple[Vec3, ...] = (  # w0..w3, G = North-West-Up [m] (Sec. IV-B)
    (0.0, 0.0, 0.0),
    (0.0, 0.0, 10.0),
    (10.0, 0.0, 10.0),
    (10.0, 10.0, 10.0),
)
HIL_SPEED_M_S = 0.5  # vbar (Sec. IV-B) [m/s]
HIL_HEADING_RAD = 0.0  # psibar (Sec. IV-B) [rad]
# Hold at w3 after the last segment [s]: not in the paper. 15 s shows the w3 transient
# (Fig. 7's peak decays within ~10 s) and a settled hover before the end.
HIL_HOLD_S = 15.0
PEAK_WINDOW_S = (1.0, 10.0)  # peak window [t_i - 1 s, t_i + 10 s] around each waypoint
SETTLING_BAND_M = 0.1  # |r - rbar| band of the settling times [m]
# "Around 1 degree" (Sec. IV-B) read as: the oscillation amplitude within [0.3, 3] deg,
# i.e. the same order of magnitude (a factor ~3 either way).
ABOUT_ONE_DEG = (0.3, 3.0)
PEAK_LIMIT_DEG = 5.0  # Fig. 7: "peaks of less than 5 degrees" at the waypoints
LAWS = ("fntsmc", "ntsmc")


def hil_trajectory(hold_s: float = HIL_HOLD_S) -> Trajectory:
    """rbar_G(t): w0 -> w1 -> w2 -> w3 at HIL_SPEED_M_S, then hold_s [s] at w3; psibar = 0."""
    return (
        Trajectory(HIL_WAYPOINTS_G[0], psi_rad=HIL_HEADING_RAD)
        .through(HIL_WAYPOINTS_G[1:], HIL_SPEED_M_S)
        .hold(hold_s)
    )


def waypoint_times_s(traj: Trajectory) -> np.ndarray:
    """The times [s] at which the command reaches w1, w2, w3: the ends of the moving legs."""
    return np.array([leg.t0_s + leg.duration_s for leg in traj.legs if leg.speed_m_s > 0.0])


@dataclass
class HilRecord:
    """Time histories of one HIL run (N samples at the attitude-loop period).

    law: "fntsmc" or "ntsmc". source: where it comes from ("in-process", "mavlink-lockstep").
    t_s (N,) [s]; r_G (N, 3) position and rbar_G (N, 3) its command [m], G (North-West-Up);
    euler_rad (N, 3): the true rig (roll, pitch, yaw) ZYX [rad]; Tbar_B (N, 3): torque
    command [N m], B (FLU); Fbar_N (N,): force magnitude command |Fbar_G| [N];
    waypoint_times_s (3,): when the command reaches w1, w2, w3 [s].
    """

    law: str
    source: str
    t_s: np.ndarray
    r_G: np.ndarray
    rbar_G: np.ndarray
    euler_rad: np.ndarray
    Tbar_B: np.ndarray
    Fbar_N: np.ndarray
    waypoint_times_s: np.ndarray


# ----------------------------------------------------------------------------- metrics


def _window(t: np.ndarray, t0: float, t1: float, *, closed: bool = True) -> np.ndarray:
    """Boolean mask of t0 <= t <= t1 (t < t1 if not closed)."""
    return (t >= t0) & ((t <= t1) if closed else (t < t1))


def _opt(x: float | None) -> float | None:
    return None if x is None else float(x)


def peak_abs_deg(t: np.ndarray, angle_rad: np.ndarray, t0: float, t1: float) -> float | None:
    """max |angle| [deg] over t0 <= t <= t1, None if the window holds no sample."""
    m = _window(t, t0, t1)
    return float(np.degrees(np.max(np.abs(angle_rad[m])))) if m.any() else None


def oscillation_deg(
    t: np.ndarray, angle_rad: np.ndarray, t0: float, t1: float
) -> tuple[float, float] | None:
    """(half peak-to-peak, RMS about the mean) [deg] over t0 <= t < t1; None if empty."""
    m = _window(t, t0, t1, closed=False)
    if m.sum() < 2:
        return None
    a = np.degrees(angle_rad[m])
    return float(0.5 * (a.max() - a.min())), float(np.sqrt(np.mean((a - a.mean()) ** 2)))


def settling_time_s(
    t: np.ndarray, err_m: np.ndarray, t0: float, t1: float, band: float = SETTLING_BAND_M
) -> float | None:
    """Time after t0 [s] from which err_m <= band for every sample with t0 <= t < t1.

    0 if it stays inside from t0 on; None if the window is empty or its last sample is
    outside the band (no settling seen before t1).
    """
    m = _window(t, t0, t1, closed=False)
    if not m.any():
        return None
    tw, ew = t[m], err_m[m]
    outside = np.nonzero(ew > band)[0]
    if len(outside) == 0:
        return 0.0
    last = outside[-1]
    return None if last + 1 >= len(tw) else float(tw[last + 1] - t0)


def rms(x: np.ndarray) -> float:
    """Root mean square of all entries of x."""
    return float(np.sqrt(np.mean(np.square(x))))


def hil_metrics(rec: HilRecord) -> dict:
    """The module docstring's metrics of one run, JSON-able (floats, None, degrees)."""
    t = np.asarray(rec.t_s, dtype=float)
    roll, pitch = rec.euler_rad[:, 0], rec.euler_rad[:, 1]
    err = np.linalg.norm(rec.r_G - rec.rbar_G, axis=1)
    tw = [float(x) for x in rec.waypoint_times_s]
    t_end = float(t[-1])
    # the command leaves w0 one climb (|w1 - w0| / vbar = 20 s) before reaching w1; t_s may
    # have another origin (e.g. a logged run), so this is not assumed to be t = 0
    t_w0 = tw[0] - math.dist(HIL_WAYPOINTS_G[0], HIL_WAYPOINTS_G[1]) / HIL_SPEED_M_S
    waypoints = {}
    for i, ti in enumerate(tw):
        name = f"w{i + 1}"
        prev = tw[i - 1] if i > 0 else t_w0
        nxt = tw[i + 1] if i + 1 < len(tw) else math.inf
        lo, hi = ti - PEAK_WINDOW_S[0], ti + PEAK_WINDOW_S[1]
        reached = t_end >= ti
        osc_r = oscillation_deg(t, roll, 0.5 * (prev + ti), ti) if reached else None
        osc_p = oscillation_deg(t, pitch, 0.5 * (prev + ti), ti) if reached else None
        waypoints[name] = {
            "t_s": ti,
            "reached": bool(reached),
            "peak_roll_deg": peak_abs_deg(t, roll, lo, hi) if reached else None,
            "peak_pitch_deg": peak_abs_deg(t, pitch, lo, hi) if reached else None,
            "peak_window_s": [max(lo, float(t[0])), min(hi, t_end)],
            "settling_time_s": _opt(settling_time_s(t, err, ti, nxt)) if reached else None,
            # the leg that ends at w_i (its second half)
            "leg_oscillation_window_s": [0.5 * (prev + ti), ti],
            "leg_roll_half_p2p_deg": None if osc_r is None else osc_r[0],
            "leg_roll_rms_deg": None if osc_r is None else osc_r[1],
            "leg_pitch_half_p2p_deg": None if osc_p is None else osc_p[0],
            "leg_pitch_rms_deg": None if osc_p is None else osc_p[1],
        }
    Tx, Ty = rec.Tbar_B[:, 0], rec.Tbar_B[:, 1]
    w_last = np.asarray(HIL_WAYPOINTS_G[-1])
    return {
        "law": rec.law,
        "source": rec.source,
        "duration_s": t_end,
        "samples": int(len(t)),
        "settling_band_m": SETTLING_BAND_M,
        "waypoints": waypoints,
        "rms_Tbar_x_Nm": rms(Tx),
        "rms_Tbar_y_Nm": rms(Ty),
        "rms_Tbar_xy_Nm": rms(np.hypot(Tx, Ty)),
        "rms_Fbar_N": rms(rec.Fbar_N),
        "std_Fbar_N": float(np.std(rec.Fbar_N)),
        "max_abs_roll_deg": float(np.degrees(np.max(np.abs(roll)))),
        "max_abs_pitch_deg": float(np.degrees(np.max(np.abs(pitch)))),
        "max_position_error_m": float(err.max()),
        "final_position_error_m": float(err[-1]),
        "final_distance_to_w3_m": float(np.linalg.norm(rec.r_G[-1] - w_last)),
    }


def _faster(a: float | None, b: float | None) -> bool:
    """a settles before b (None = never, slower than any time)."""
    if a is None:
        return False
    return b is None or a < b


def paper_claims(metrics_by_law: Mapping[str, dict]) -> dict:
    """Sec. IV-B's claims checked on {"fntsmc": hil_metrics, "ntsmc": hil_metrics}.

    - peaks_below_5_deg: for each law, every reached waypoint's roll and pitch peak < 5 deg;
    - oscillation_about_1_deg: for each law, the largest leg half peak-to-peak (roll or
      pitch, legs ending at w2 and w3, i.e. between waypoints) within ABOUT_ONE_DEG;
    - fntsmc_settles_faster: at every waypoint FNTSMC's settling time < NTSMC's (None =
      never settles);
    - fntsmc_larger_torques: FNTSMC's RMS horizontal torque command > NTSMC's.
    The numbers behind each boolean are reported next to it.
    """
    laws = [law for law in LAWS if law in metrics_by_law]
    peaks: dict = {}
    osc: dict = {}
    for law in laws:
        wps = metrics_by_law[law]["waypoints"]
        values = {
            name: max(w["peak_roll_deg"], w["peak_pitch_deg"])
            for name, w in wps.items()
            if w["peak_roll_deg"] is not None
        }
        peaks[law] = {"max_peak_deg_by_waypoint": values}
        peaks[law]["ok"] = bool(values) and all(v < PEAK_LIMIT_DEG for v in values.values())
        legs = [
            max(w["leg_roll_half_p2p_deg"], w["leg_pitch_half_p2p_deg"])
            for name, w in wps.items()
            if name != "w1" and w["leg_roll_half_p2p_deg"] is not None
        ]
        amp = max(legs) if legs else None
        osc[law] = {
            "max_leg_half_p2p_deg": amp,
            "ok": amp is not None and ABOUT_ONE_DEG[0] <= amp <= ABOUT_ONE_DEG[1],
        }
    claims: dict = {
        "peaks_below_5_deg": {
            "ok": bool(laws) and all(peaks[law]["ok"] for law in laws),
            "limit_deg": PEAK_LIMIT_DEG,
            **peaks,
        },
        "oscillation_about_1_deg": {
            "ok": bool(laws) and all(osc[law]["ok"] for law in laws),
            "about_range_deg": list(ABOUT_ONE_DEG),
            **osc,
        },
    }
    if "fntsmc" in metrics_by_law and "ntsmc" in metrics_by_law:
        f, n = metrics_by_law["fntsmc"], metrics_by_law["ntsmc"]
        settle = {
            name: {
                "fntsmc": f["waypoints"][name]["settling_time_s"],
                "ntsmc": n["waypoints"][name]["settling_time_s"],
            }
            for name in f["waypoints"]
            if f["waypoints"][name]["reached"]
        }
        claims["fntsmc_settles_faster"] = {
            "ok": bool(settle) and all(_faster(s["fntsmc"], s["ntsmc"]) for s in settle.values()),
            "band_m": f["settling_band_m"],
            "settling_time_s": settle,
        }
        claims["fntsmc_larger_torques"] = {
            "ok": f["rms_Tbar_xy_Nm"] > n["rms_Tbar_xy_Nm"],
            "rms_Tbar_xy_Nm": {"fntsmc": f["rms_Tbar_xy_Nm"], "ntsmc": n["rms_Tbar_xy_Nm"]},
        }
    return claims


def _fmt_opt(x: float | None, fmt: str, none: str = "n/a") -> str:
    return none if x is None else format(x, fmt)


def hil_summary_line(m: dict) -> str:
    """One line: peaks per waypoint [deg], settling times [s], RMS torque, final error."""
    wps = m["waypoints"].items()
    peaks = ", ".join(
        f"{n} {_fmt_opt(w['peak_roll_deg'], '.2f')}/{_fmt_opt(w['peak_pitch_deg'], '.2f')}"
        for n, w in wps
    )
    settle = ", ".join(
        f"{n} {_fmt_opt(w['settling_time_s'], '.2f', 'not settled' if w['reached'] else 'n/a')}"
        for n, w in wps
    )
    return (
        f"{m['law']}: peak roll/pitch [deg] {peaks}; "
        f"settling (band {m['settling_band_m']:g} m) [s] {settle}; "
        f"rms Tbar_xy {m['rms_Tbar_xy_Nm']:.4g} N m, rms |Fbar| {m['rms_Fbar_N']:.4g} N; "
        f"final |r - w3| {m['final_distance_to_w3_m']:.4g} m"
    )


# ----------------------------------------------------------------------------- the run


def require_rig_airframe(airframe: Airframe) -> None:
    """Raise ValueError unless the airframe can be the emulated rig (voltage actuators)."""
    if airframe.actuator.model is not ActuatorModel.VOLTAGE:
        raise ValueError(
            f"the HIL experiment needs a voltage-model airframe such as quanser_hover "
            f"(Table II); {airframe.name!r} has a {airframe.actuator.model.value!r} actuator"
        )


def _rate_estimator(airframe: Airframe, period_s: float) -> RateEstimator:
    """The body-rate estimator (the airframe's [sensors] table): the ONE place it is chosen.

    The rig never measures a rate, so the estimate is used on every sample.
    """
    return rate_estimator_for(airframe, period_s)


def fly_hil_in_process(
    airframe: Airframe,
    gains: Gains,
    law: Law | str,
    seed: int = 0,
    duration_s: float | None = None,
    rig_params: RigParams | None = None,
    hold_s: float = HIL_HOLD_S,
    plant_airframe: Airframe | None = None,
) -> HilRecord:
    """Fly the HIL mission on the emulated rig in one process; one sample per attitude period.

    The controller sees the rig's encoder measurement (quantised, glitched angles, exact
    simulated r_G, v_G) with the body rate estimated from the attitude; the record holds the
    true rig attitude and the controller's commands at each step. seed: the rig's rng
    (encoder glitches). duration_s: default the whole mission (hil_trajectory(hold_s)).
    rig_params: the emulated rig's properties (default: the airframe's [rig] table, else
    the RigParams defaults). plant_airframe: the emulated rig's airframe when it differs
    from the controller's nominal `airframe` (a campaign's parametric uncertainty).
    """
    from sim.plant.quanser_rig import QuanserRig  # sim depends on mavctl, not the reverse

    require_rig_airframe(airframe)
    traj = hil_trajectory(hold_s)
    duration = traj.end_time_s if duration_s is None else float(duration_s)
    ctl = FlightController(airframe, gains, law)
    dt = ctl.attitude_period_s
    plant = airframe if plant_airframe is None else plant_airframe
    rig = QuanserRig(plant, params=rig_params, rng=np.random.default_rng(seed))
    est = _rate_estimator(airframe, dt)
    act = airframe.actuator  # the controller's nominal command map
    n = int(round(duration / dt)) + 1
    t = np.empty(n)
    r, rbar, euler, torque = (np.empty((n, 3)) for _ in range(4))
    force = np.empty(n)
    for k in range(n):
        s = rig.measurement().as_vehicle_state()
        s = dataclasses.replace(s, Omega_B=est.update(s.t_s, s.q_GB))
        sp = traj.setpoint(s.t_s)
        out = ctl.step(s, sp)
        t[k] = rig.t_s
        r[k] = rig.state().r_G
        rbar[k] = sp.r_G
        euler[k] = rig.euler_rad
        torque[k] = out.attitude.Tbar_B
        force[k] = out.attitude_command.Fbar
        if k + 1 < n:
            rig.advance([act.command_for_thrust(f) for f in out.f], dt)
    return HilRecord(
        law=Law(law).value,
        source="in-process",
        t_s=t,
        r_G=r,
        rbar_G=rbar,
        euler_rad=euler,
        Tbar_B=torque,
        Fbar_N=force,
        waypoint_times_s=waypoint_times_s(traj),
    )
