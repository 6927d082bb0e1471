"""Closed-loop behaviour: the paper's Figs. 3-4 claims and the whole hierarchy in 6-DOF flight.

Bounds used for the 6-DOF flights (mavctl.experiments.scenarios.flight_trajectory, disturbances
uniform
over |Fd|_inf <= 0.7 N and |Td|_inf <= 0.05 N m, the paper's numerical bounds), documented
in the README:
- hover after take-off (t in [4, 8] s) and the end of the final hold (last 1 s): |rtilde|
  <= 0.05 m (0.15 m for the Quanser Hover parameters with the paper's slow HIL gains);
- after the 1.41 m position step (t in [13, 16] s): <= 0.05 m (0.5 m Quanser);
- while flying the 0.5 m/s line segments (t in [16, 30] s): <= 0.5 m (1.0 m Quanser).
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mavctl.cli import main
from mavctl.core.allocator2 import AllocationStatus
from mavctl.experiments import scenarios
from mavctl.model.loader import load_airframe, load_gains

ROOT = Path(__file__).resolve().parent.parent
QUAD = load_airframe(ROOT / "params/airframes/quad_x.toml")
NUMERICAL = load_gains(ROOT / "params/gains/numerical.toml")
FLIGHT = load_gains(ROOT / "params/gains/flight.toml")
HIL = load_gains(ROOT / "params/gains/hil.toml")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fig3_attitude_step_both_laws_settle_in_finite_time_fntsmc_faster(seed):
    runs = {
        law: scenarios.attitude_step(NUMERICAL, QUAD.inertia_kg_m2, law, seed, 6.0)
        for law in ("fntsmc", "ntsmc")
    }
    for res in runs.values():
        assert res.settling_time_s() is not None and res.settling_time_s() < 3.0
        assert res.error_norm[-1] < res.band / 10  # inside the band, near zero, to the end
        # start: the (pi/6, pi/6, pi/6) Euler step is a 0.99 rad rotation, |p| = tan(theta/4)
        assert res.error_norm[0] == pytest.approx(0.2483, abs=1e-3)
    assert runs["fntsmc"].settling_time_s() < runs["ntsmc"].settling_time_s()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fig4_position_step_both_laws_settle_in_finite_time_fntsmc_faster(seed):
    runs = {
        law: scenarios.position_step(NUMERICAL, QUAD.mass_kg, QUAD.gravity_m_s2, law, seed, 6.0)
        for law in ("fntsmc", "ntsmc")
    }
    for res in runs.values():
        assert res.settling_time_s() is not None and res.settling_time_s() < 4.0
        assert res.error_norm[-1] < res.band / 10
        assert res.error_norm[0] == pytest.approx(math.sqrt(3))
    assert runs["fntsmc"].settling_time_s() < runs["ntsmc"].settling_time_s()


def test_phase_plane_shows_reaching_then_sliding():
    """After reaching, the state stays near Sa = 0 while p still decays (Fig. 3, bottom)."""
    res = scenarios.attitude_step(NUMERICAL, QUAD.inertia_kg_m2, "fntsmc", 0, 3.0)
    s_norm = np.linalg.norm(res.sliding, axis=1)
    reached = np.argmax(s_norm < 0.02)
    assert 0 < reached and res.error_norm[reached] > 0.05  # on the surface before p is small
    assert np.all(s_norm[reached:] < 0.03)


def _window(res, t0, t1):
    m = (res.t >= t0) & (res.t <= t1)
    return res.error_norm[m].max()


CASES = [
    ("quad_x", FLIGHT, 1.0),
    ("quad_plus", FLIGHT, 1.0),
    ("hexa_x", FLIGHT, 1.0),
    ("octo_x", FLIGHT, 1.0),
    ("x8", FLIGHT, 1.0),
    ("quanser_hover", HIL, 3.0),
]


@pytest.mark.parametrize(("name", "gains", "loose"), CASES, ids=[c[0] for c in CASES])
def test_full_hierarchy_flies_every_airframe_under_paper_disturbances(name, gains, loose):
    af = load_airframe(ROOT / f"params/airframes/{name}.toml")
    res = scenarios.flight(af, gains, "fntsmc", seed=3)
    assert np.all(np.isfinite(res.extra["thrust"]))
    assert _window(res, 4, 7.99) <= 0.05 * loose
    assert _window(res, 13, 15.99) <= 0.05 * (10 if loose > 1 else 1)
    assert _window(res, 16, 30) <= 0.5 * loose
    assert _window(res, res.t[-1] - 1, res.t[-1]) <= 0.05 * loose
    thrust = res.extra["thrust"]
    act = af.actuator
    assert thrust.min() >= act.f_min_N - 1e-12 and thrust.max() <= act.f_max_N + 1e-12
    rate = np.abs(np.diff(thrust, axis=0)).max()
    assert rate <= act.df_max_N_per_s / gains.attitude_rate_hz + 1e-9  # (65) every update


def test_ntsmc_baseline_also_flies_the_quad():
    res = scenarios.flight(QUAD, FLIGHT, "ntsmc", seed=3)
    assert _window(res, 4, 7.99) <= 0.05 and _window(res, 16, 30) <= 0.5


def test_flight_integration_step_is_converged():
    a = scenarios.flight(QUAD, FLIGHT, "fntsmc", 0, duration_s=5.0, sim_dt_s=0.001)
    b = scenarios.flight(QUAD, FLIGHT, "fntsmc", 0, duration_s=5.0, sim_dt_s=0.0005)
    assert np.abs(a.error - b.error).max() < 1e-6


def test_vehicle_starts_on_the_ground_and_never_goes_below_it():
    res = scenarios.flight(QUAD, FLIGHT, "fntsmc", 0, duration_s=4.0)
    z = res.error[:, 2] + np.array(
        [scenarios.flight_trajectory().setpoint(t).r_G[2] for t in res.t]
    )
    assert z[0] == 0.0 and z.min() >= 0.0 and z[-1] > 1.0


# ---------------------------------------------------------------- command line
def test_cli_json_to_stdout_has_the_promised_keys(capsys):
    assert (
        main(
            [
                "simulate",
                "--scenario",
                "position-step",
                "--duration",
                "3",
                "--json",
                "-",
                "--seed",
                "4",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    for key in (
        "scenario",
        "law",
        "seed",
        "settling_time_s",
        "band",
        "final_error",
        "peak_error",
        "rms_error",
    ):
        assert key in out
    assert out["scenario"] == "position-step" and out["seed"] == 4 and out["band"] == 0.05
    assert out["settling_time_s"] < 3.0


def test_cli_flight_writes_plot_csv_and_allocation_counts(tmp_path):
    js, png, csv_path = tmp_path / "f.json", tmp_path / "f.png", tmp_path / "f.csv"
    assert (
        main(
            [
                "simulate",
                "--scenario",
                "flight",
                "--airframe",
                "hexa_x",
                "--duration",
                "2",
                "--law",
                "both",
                "--json",
                str(js),
                "--plot",
                str(png),
                "--csv",
                str(csv_path),
            ]
        )
        == 0
    )
    runs = json.loads(js.read_text())
    assert [r["law"] for r in runs] == ["fntsmc", "ntsmc"]
    for run in runs:
        counts = run["allocation_status_counts"]
        assert sum(counts.values()) == 2001
        assert set(counts) <= {s.value for s in AllocationStatus}
        # a nominal flight: PIQP never fails, no demand is non-finite
        assert counts.get(AllocationStatus.SOLVER_FAILED.value, 0) == 0
        assert counts.get(AllocationStatus.INVALID_DEMAND.value, 0) == 0
        assert counts[AllocationStatus.INTERIOR_MIN_NORM.value] > 1000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    lines = csv_path.read_text().splitlines()
    assert lines[0].startswith("law,t_s,error_x") and len(lines) == 1 + 2 * 2001


def test_cli_rejects_a_bad_params_file_with_file_key_and_rule(tmp_path):
    bad = tmp_path / "bad.toml"
    text = (
        (ROOT / "params/airframes/quad_x.toml")
        .read_text()
        .replace("mass_kg = 0.7", "mass_kg = -1.0")
    )
    bad.write_text(text)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mavctl.cli",
            "simulate",
            "--scenario",
            "flight",
            "--airframe",
            str(bad),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "bad.toml" in proc.stderr and "mass_kg" in proc.stderr and "> 0" in proc.stderr
    assert "Traceback" not in proc.stderr
