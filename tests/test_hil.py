"""The paper's HIL experiment (Sec. IV-B, Figs. 6-8): mission, metrics, in-process run, CLI.

(a) the metrics of mavctl.experiments.hil on synthetic records with known answers;
(b) the in-process mission on the emulated Quanser rig for both laws (each flown once per
    session): Fig. 7's peaks < 5 deg at every waypoint, the ~1 deg oscillation between
    waypoints, the final position within FINAL_BOUND_M of w3 (observed ~0.02 m FNTSMC,
    ~0.04 m NTSMC, seed 0), FNTSMC settling faster and commanding larger torques;
(c) `mavctl simulate --scenario hil-waypoints`.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from mavctl.cli import main
from mavctl.experiments import hil
from mavctl.model.loader import load_airframe, load_gains, resolve_params_path

FINAL_BOUND_M = 0.1  # |r - w3| at the end of the 15 s hold [m]
DT = 0.01  # synthetic records' sample period [s]


@pytest.fixture(scope="module")
def hover():
    return load_airframe(resolve_params_path("quanser_hover", "airframes"))


@pytest.fixture(scope="module")
def hil_gains():
    return load_gains(resolve_params_path("hil", "gains"))


# ----------------------------------------------------------------------------- mission


def test_mission_is_the_papers_waypoints_at_half_a_metre_per_second():
    traj = hil.hil_trajectory()
    np.testing.assert_allclose(hil.waypoint_times_s(traj), [20.0, 40.0, 60.0])
    assert traj.end_time_s == pytest.approx(60.0 + hil.HIL_HOLD_S)
    sp = traj.setpoint(30.0)  # half-way w1 -> w2: northwards
    assert sp.r_G == pytest.approx((5.0, 0.0, 10.0))
    assert sp.v_G == pytest.approx((0.5, 0.0, 0.0))
    assert sp.psi_rad == 0.0
    sp = traj.setpoint(50.0)  # half-way w2 -> w3: westwards (+y in North-West-Up)
    assert sp.r_G == pytest.approx((10.0, 5.0, 10.0))
    assert traj.setpoint(70.0).r_G == pytest.approx(hil.HIL_WAYPOINTS_G[3])
    assert hil.waypoint_times_s(hil.hil_trajectory(hold_s=3.0))[-1] == pytest.approx(60.0)


# ----------------------------------------------------------------------------- (a) metrics


def synthetic(**over) -> hil.HilRecord:
    """75 s at DT along the real command; attitude, error and inputs set per test."""
    traj = hil.hil_trajectory()
    t = np.arange(0.0, 75.0 + DT / 2, DT)
    rbar = np.array([traj.setpoint(ti).r_G for ti in t])
    n = len(t)
    rec = hil.HilRecord(
        law="fntsmc",
        source="synthetic",
        t_s=t,
        r_G=rbar.copy(),
        rbar_G=rbar,
        euler_rad=np.zeros((n, 3)),
        Tbar_B=np.zeros((n, 3)),
        Fbar_N=np.full(n, 6.867),
        waypoint_times_s=hil.waypoint_times_s(traj),
    )
    return dataclasses.replace(rec, **over)


def test_peaks_are_taken_in_the_window_around_each_waypoint():
    rec = synthetic()
    t = rec.t_s
    roll = np.radians(3.0) * np.exp(-(((t - 41.0) / 0.3) ** 2))  # 3 deg just after w2
    roll -= np.radians(7.0) * np.exp(-(((t - 55.0) / 0.3) ** 2))  # -7 deg mid-leg: no window
    pitch = np.radians(-2.0) * np.exp(-(((t - 69.0) / 0.3) ** 2))  # near the end of w3's
    rec.euler_rad[:, 0] = roll
    rec.euler_rad[:, 1] = pitch
    m = hil.hil_metrics(rec)
    wp = m["waypoints"]
    assert wp["w1"]["peak_roll_deg"] == pytest.approx(0.0, abs=1e-9)
    assert wp["w2"]["peak_roll_deg"] == pytest.approx(3.0, rel=1e-6)
    assert wp["w3"]["peak_roll_deg"] == pytest.approx(0.0, abs=1e-6)
    assert wp["w3"]["peak_pitch_deg"] == pytest.approx(2.0, rel=1e-6)
    assert wp["w2"]["peak_pitch_deg"] == pytest.approx(0.0, abs=1e-9)
    assert wp["w2"]["peak_window_s"] == [39.0, 50.0]
    assert m["max_abs_roll_deg"] == pytest.approx(7.0, rel=1e-6)
    assert m["max_abs_pitch_deg"] == pytest.approx(2.0, rel=1e-6)
    claims = hil.paper_claims({"fntsmc": m})
    assert claims["peaks_below_5_deg"]["ok"]  # the 7 deg is between waypoints
    rec.euler_rad[:, 0] += np.radians(6.0) * np.exp(-(((t - 20.5) / 0.3) ** 2))
    claims = hil.paper_claims({"fntsmc": hil.hil_metrics(rec)})
    assert not claims["peaks_below_5_deg"]["ok"]
    assert claims["peaks_below_5_deg"]["fntsmc"]["max_peak_deg_by_waypoint"]["w1"] == (
        pytest.approx(6.0, rel=1e-3)
    )


def test_oscillation_is_the_half_peak_to_peak_and_rms_of_the_second_half_of_each_leg():
    rec = synthetic()
    t = rec.t_s
    # 0.8 deg at 0.5 Hz about 2 deg (roll 1.5 deg at 0.3 Hz): whole cycles in each 10 s
    # window; plus a big transient in each leg's first half, outside the windows
    pitch = np.radians(2.0 + 0.8 * np.sin(2 * math.pi * 0.5 * t))
    for t0 in (0.0, 20.0, 40.0):
        pitch += np.radians(4.0) * np.exp(-(((t - t0 - 3.0) / 0.5) ** 2))
    rec.euler_rad[:, 1] = pitch
    rec.euler_rad[:, 0] = np.radians(1.5) * np.sin(2 * math.pi * 0.3 * t)
    m = hil.hil_metrics(rec)
    for name in ("w1", "w2", "w3"):
        w = m["waypoints"][name]
        assert w["leg_pitch_half_p2p_deg"] == pytest.approx(0.8, rel=1e-3)
        assert w["leg_pitch_rms_deg"] == pytest.approx(0.8 / math.sqrt(2), rel=1e-3)
        assert w["leg_roll_half_p2p_deg"] == pytest.approx(1.5, rel=1e-3)
        assert w["leg_roll_rms_deg"] == pytest.approx(1.5 / math.sqrt(2), rel=1e-3)
    assert m["waypoints"]["w2"]["leg_oscillation_window_s"] == [30.0, 40.0]
    claims = hil.paper_claims({"fntsmc": m})["oscillation_about_1_deg"]
    assert claims["fntsmc"]["max_leg_half_p2p_deg"] == pytest.approx(1.5, rel=1e-3)
    assert claims["ok"]
    rec.euler_rad[:, 0] *= 4.0  # 6 deg: not "about 1 deg"
    assert not hil.paper_claims({"fntsmc": hil.hil_metrics(rec)})["oscillation_about_1_deg"]["ok"]


def test_settling_time_after_each_waypoint_until_the_next():
    rec = synthetic()
    t = rec.t_s
    e = np.zeros(len(t))
    e[(t >= 40.0) & (t < 43.5)] = 0.5  # leaves the band at w2 for 3.5 s
    e[(t >= 21.0) & (t < 21.5)] = 0.05  # inside the 0.1 m band: w1 never leaves
    e[t >= 74.0] = 0.3  # out of the band at the end: w3 never settles
    rec.r_G[:, 0] += e
    m = hil.hil_metrics(rec)
    wp = m["waypoints"]
    assert wp["w1"]["settling_time_s"] == 0.0
    assert wp["w2"]["settling_time_s"] == pytest.approx(3.5, abs=DT / 2)
    assert wp["w3"]["settling_time_s"] is None
    assert m["final_distance_to_w3_m"] == pytest.approx(0.3)
    assert m["max_position_error_m"] == pytest.approx(0.5)
    assert hil.settling_time_s(t, e, 40.0, 60.0, band=0.6) == 0.0


def test_rms_of_the_commands():
    rec = synthetic()
    t = rec.t_s
    rec.Tbar_B[:, 0] = 0.02 * np.sin(2 * math.pi * 2.0 * t)
    rec.Tbar_B[:, 1] = -0.01
    rec.Fbar_N[:] = 6.867 + 0.1 * np.sin(2 * math.pi * 0.4 * t)
    m = hil.hil_metrics(rec)
    assert m["rms_Tbar_x_Nm"] == pytest.approx(0.02 / math.sqrt(2), rel=1e-3)
    assert m["rms_Tbar_y_Nm"] == pytest.approx(0.01, rel=1e-9)
    assert m["rms_Tbar_xy_Nm"] == pytest.approx(math.sqrt(0.0002 + 0.0001), rel=1e-3)
    assert m["rms_Fbar_N"] == pytest.approx(math.sqrt(6.867**2 + 0.005), rel=1e-4)
    assert m["std_Fbar_N"] == pytest.approx(0.1 / math.sqrt(2), rel=1e-3)
    json.dumps(m)  # JSON-able


def test_claims_compare_the_laws_both_ways():
    slow = synthetic(law="ntsmc")
    fast = synthetic()
    t = fast.t_s
    for rec, hold in ((fast, 1.0), (slow, 2.0)):
        for ti in (20.0, 40.0, 60.0):
            rec.r_G[(t >= ti) & (t < ti + hold), 2] += 0.5
    fast.Tbar_B[:, 0] = 0.02
    slow.Tbar_B[:, 0] = 0.01
    m = {"fntsmc": hil.hil_metrics(fast), "ntsmc": hil.hil_metrics(slow)}
    claims = hil.paper_claims(m)
    assert claims["fntsmc_settles_faster"]["ok"]
    assert claims["fntsmc_settles_faster"]["settling_time_s"]["w2"] == {
        "fntsmc": pytest.approx(1.0, abs=DT / 2),
        "ntsmc": pytest.approx(2.0, abs=DT / 2),
    }
    assert claims["fntsmc_larger_torques"]["ok"]
    swapped = hil.paper_claims({"fntsmc": m["ntsmc"], "ntsmc": m["fntsmc"]})
    assert not swapped["fntsmc_settles_faster"]["ok"]
    assert not swapped["fntsmc_larger_torques"]["ok"]
    json.dumps(claims)


def test_unreached_waypoints_have_no_metrics():
    rec = synthetic()
    keep = rec.t_s <= 30.0
    short = dataclasses.replace(
        rec,
        **{
            f: getattr(rec, f)[keep]
            for f in ("t_s", "r_G", "rbar_G", "euler_rad", "Tbar_B", "Fbar_N")
        },
    )
    wp = hil.hil_metrics(short)["waypoints"]
    assert wp["w1"]["reached"] and wp["w1"]["settling_time_s"] == 0.0
    assert wp["w1"]["peak_window_s"] == [19.0, 30.0]
    for name in ("w2", "w3"):
        assert not wp[name]["reached"]
        assert wp[name]["peak_roll_deg"] is None and wp[name]["settling_time_s"] is None
        assert wp[name]["leg_pitch_half_p2p_deg"] is None


# ----------------------------------------------------------------------------- (b) the rig


@pytest.fixture(scope="module")
def flown(hover, hil_gains):
    """Both laws, the whole mission, seed 0: {law: (record, metrics)}."""
    out = {}
    for law in hil.LAWS:
        rec = hil.fly_hil_in_process(hover, hil_gains, law, seed=0)
        out[law] = (rec, hil.hil_metrics(rec))
    return out


@pytest.mark.parametrize("law", hil.LAWS)
def test_in_process_record_follows_the_command(flown, law):
    rec, m = flown[law]
    n = len(rec.t_s)
    assert n == 37501  # 75 s at the 500 Hz attitude rate, both ends included
    np.testing.assert_allclose(np.diff(rec.t_s), 0.002, atol=1e-9)
    for arr in (rec.r_G, rec.rbar_G, rec.euler_rad, rec.Tbar_B):
        assert arr.shape == (n, 3) and np.isfinite(arr).all()
    assert rec.Fbar_N.shape == (n,) and np.isfinite(rec.Fbar_N).all()
    np.testing.assert_allclose(rec.rbar_G[rec.t_s == 50.0][0], (10.0, 5.0, 10.0))
    # hovering: the force command is about m g = 6.87 N
    assert m["rms_Fbar_N"] == pytest.approx(0.7 * 9.81, rel=0.01)
    # tracking the 0.5 m/s segments: the error never exceeds a metre
    assert m["max_position_error_m"] < 1.0
    assert rec.source == "in-process" and rec.law == law


@pytest.mark.parametrize("law", hil.LAWS)
def test_in_process_mission_peaks_below_5_deg_and_ends_at_w3(flown, law):
    _, m = flown[law]
    for name, w in m["waypoints"].items():
        assert w["reached"], name
        assert 0.5 < max(w["peak_roll_deg"], w["peak_pitch_deg"]) < 5.0, name
        assert w["settling_time_s"] is not None and w["settling_time_s"] < 10.0, name
    assert m["final_distance_to_w3_m"] < FINAL_BOUND_M
    # between waypoints the rig oscillates by about a degree (the pivot's spring-damper)
    for name in ("w2", "w3"):
        w = m["waypoints"][name]
        for key in ("leg_roll_half_p2p_deg", "leg_pitch_half_p2p_deg"):
            assert 0.3 < w[key] < 3.0, (name, key)


def test_in_process_fntsmc_settles_faster_with_larger_torques(flown):
    metrics = {law: m for law, (_, m) in flown.items()}
    claims = hil.paper_claims(metrics)
    assert claims["fntsmc_settles_faster"]["ok"], claims["fntsmc_settles_faster"]
    assert claims["fntsmc_larger_torques"]["ok"], claims["fntsmc_larger_torques"]
    assert claims["peaks_below_5_deg"]["ok"]
    assert claims["oscillation_about_1_deg"]["ok"]


def test_in_process_seed_drives_the_encoder_glitches(hover, hil_gains, flown):
    rec0, _ = flown["fntsmc"]
    a = hil.fly_hil_in_process(hover, hil_gains, "fntsmc", seed=0, duration_s=2.0)
    b = hil.fly_hil_in_process(hover, hil_gains, "fntsmc", seed=1, duration_s=2.0)
    n = len(a.t_s)
    np.testing.assert_array_equal(a.Tbar_B, rec0.Tbar_B[:n])  # reproducible
    assert not np.array_equal(a.Tbar_B, b.Tbar_B)


def test_in_process_rejects_a_speed_model_airframe(hil_gains):
    quad = load_airframe(resolve_params_path("quad_x", "airframes"))
    with pytest.raises(ValueError, match="voltage"):
        hil.fly_hil_in_process(quad, hil_gains, "fntsmc")


# ----------------------------------------------------------------------------- (c) CLI


def test_cli_hil_waypoints_json_to_stdout(capsys):
    rc = main(
        [
            "simulate",
            "--scenario",
            "hil-waypoints",
            "--law",
            "fntsmc",
            "--duration",
            "5",
            "--json",
            "-",
        ]
    )
    out = capsys.readouterr()
    assert rc == 0, out.err
    payload = json.loads(out.out)
    assert set(payload) == {"fntsmc", "claims"} and payload["claims"] is None
    m = payload["fntsmc"]
    assert m["duration_s"] == pytest.approx(5.0)
    # climbing at 0.5 m/s from the ground: 2.5 m up at 5 s, the rig nearly level
    assert m["final_distance_to_w3_m"] == pytest.approx(
        math.dist((0, 0, 2.5), (10, 10, 10)), abs=0.3
    )
    assert m["final_position_error_m"] < 0.3
    assert m["max_abs_roll_deg"] < 5.0 and m["max_abs_pitch_deg"] < 5.0
    assert m["rms_Fbar_N"] == pytest.approx(0.7 * 9.81, rel=0.05)
    assert not m["waypoints"]["w1"]["reached"]
    assert "hil-waypoints fntsmc: peak roll/pitch" in out.err


def test_cli_hil_waypoints_both_laws_files(tmp_path, capsys):
    rc = main(
        [
            "simulate",
            "--scenario",
            "hil-waypoints",
            "--law",
            "both",
            "--duration",
            "3",
            "--json",
            str(tmp_path / "m.json"),
            "--plot",
            str(tmp_path / "figs" / "run.png"),
            "--csv",
            str(tmp_path / "run.csv"),
        ]
    )
    out = capsys.readouterr().out
    assert rc == 0
    assert "hil-waypoints fntsmc" in out and "hil-waypoints ntsmc" in out
    payload = json.loads((tmp_path / "m.json").read_text())
    assert set(payload) == {"fntsmc", "ntsmc", "claims"}
    assert isinstance(payload["claims"]["fntsmc_larger_torques"]["ok"], bool)
    for name in ("fig6_hil_position", "fig7_hil_attitude", "fig8_hil_inputs"):
        png = tmp_path / "figs" / f"run_{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lines = (tmp_path / "run.csv").read_text().splitlines()
    assert lines[0].startswith("law,t_s,r_x_m")
    assert len(lines) == 1 + 2 * 1501
    last = lines[-1].split(",")
    assert last[0] == "ntsmc" and float(last[1]) == pytest.approx(3.0)
    assert float(last[7]) == pytest.approx(1.5)  # rbar_z after 3 s at 0.5 m/s


def test_cli_hil_waypoints_needs_a_voltage_airframe(capsys):
    rc = main(["simulate", "--scenario", "hil-waypoints", "--airframe", "quad_x"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "voltage" in err and "quad_x" in err
