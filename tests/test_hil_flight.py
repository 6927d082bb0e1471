"""The paper's HIL experiment flown over MAVLink: `mavctl sim` emulating the Quanser rig and
`mavctl run` as two processes on 127.0.0.1 in lockstep, this test as the ground station
(mavctl.experiments.hil_flight). One run per law for the whole module (about a minute of wall time
each).

What must hold (issue 5, "Tests"): the mission closes for both laws with roll/pitch peaks
under 5 deg at every waypoint and the final position within FINAL_BOUND_M of w3; and the
MAVLink path (frames, normalised commands, the controller's rate estimator fed encoder
angles over UDP) flies like the in-process run of mavctl.experiments.hil on the same rig and seed.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mavctl.experiments.hil import (
    HIL_WAYPOINTS_G,
    LAWS,
    fly_hil_in_process,
    hil_metrics,
    paper_claims,
)
from mavctl.experiments.hil_flight import fly
from mavctl.model.loader import load_airframe, load_gains, resolve_params_path
from mavctl.service.app import ERROR_COUNTERS

FINAL_BOUND_M = 0.1  # |r - w3| at the end of the hold [m]; ~0.015 m is typical
AIRFRAME = load_airframe(resolve_params_path("quanser_hover", "airframes"))
GAINS = load_gains(resolve_params_path("hil", "gains"))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("hil")
    runs = {law: fly(law, out / law, seed=0, timeout_s=400.0) for law in LAWS}
    for law in LAWS:  # the controller's --stats-json (hil_flight writes it at the end)
        stats = out / law / f"controller_{law}.json"
        runs[law][1]["counters"] = json.loads(stats.read_text())["counters"]
    return runs


@pytest.mark.parametrize("law", LAWS)
def test_hil_mission_closes_over_mavlink(runs, law):
    rec, facts = runs[law]
    m = hil_metrics(rec)
    assert facts["sim_time_s"] >= 75.0
    errors = {k: facts["counters"][k] for k in ERROR_COUNTERS if facts["counters"][k]}
    assert errors == {}, errors  # no failed step, handler error, unsendable message, ...
    # the command reached w1, w2, w3 at 0.5 m/s: 10 m segments, 20 s apart
    assert np.diff(np.r_[0.0, rec.waypoint_times_s]) == pytest.approx([20.0] * 3, abs=0.2)
    for name, w in m["waypoints"].items():
        assert w["reached"], name
        assert w["peak_roll_deg"] < 5.0 and w["peak_pitch_deg"] < 5.0, (name, w)
        assert w["settling_time_s"] is not None and w["settling_time_s"] < 10.0, (name, w)
    assert m["final_distance_to_w3_m"] < FINAL_BOUND_M
    assert np.linalg.norm(rec.rbar_G[-1] - np.asarray(HIL_WAYPOINTS_G[-1])) < 1e-6
    # the rig really tilted to fly the legs (a frozen attitude would also pass the peaks)
    assert m["max_abs_roll_deg"] > 0.5 and m["max_abs_pitch_deg"] > 0.5
    # heading command 0: the yaw stays near North
    assert np.degrees(np.max(np.abs(rec.euler_rad[:, 2]))) < 5.0


@pytest.mark.parametrize("law", LAWS)
def test_mavlink_run_matches_the_in_process_run(runs, law):
    rec, _ = runs[law]
    ref = fly_hil_in_process(AIRFRAME, GAINS, law, seed=0)
    m, r = hil_metrics(rec), hil_metrics(ref)
    for name in ("w1", "w2", "w3"):
        a, b = m["waypoints"][name], r["waypoints"][name]
        assert a["peak_roll_deg"] == pytest.approx(b["peak_roll_deg"], abs=0.5), name
        assert a["peak_pitch_deg"] == pytest.approx(b["peak_pitch_deg"], abs=0.5), name
    assert m["rms_Tbar_xy_Nm"] == pytest.approx(r["rms_Tbar_xy_Nm"], rel=0.25)
    assert m["rms_Fbar_N"] == pytest.approx(r["rms_Fbar_N"], rel=0.01)  # ~ m g = 6.87 N
    assert m["rms_Fbar_N"] == pytest.approx(0.7 * 9.81, rel=0.02)


def test_paper_claims_over_mavlink(runs):
    claims = paper_claims({law: hil_metrics(runs[law][0]) for law in LAWS})
    assert claims["peaks_below_5_deg"]["ok"]
    # FNTSMC pays for its speed with larger torques (Sec. IV-B, Fig. 8)
    assert claims["fntsmc_larger_torques"]["ok"]
    amp = [claims["oscillation_about_1_deg"][law]["max_leg_half_p2p_deg"] for law in LAWS]
    assert all(math.isfinite(a) and 0.0 < a < 3.0 for a in amp)
