"""`mavctl campaign report`: synthetic result rows (real Parquet files in the row
contract's schema) whose claims, rates and statistics are known by construction."""

from __future__ import annotations

import json
import math

import pytest

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

from mavctl.experiments.campaign import report  # noqa: E402
from mavctl.experiments.campaign.report import ReportError  # noqa: E402

NAN = math.nan
LAWS = ("fntsmc", "ntsmc")
CAMPAIGN = "paper"

# the row contract's columns and types (ROWS.md)
SCHEMA = pa.schema(
    [
        ("campaign", pa.string()),
        ("run_index", pa.int64()),
        ("scenario", pa.string()),
        ("airframe", pa.string()),
        ("law", pa.string()),
        ("gains", pa.string()),
        ("seed", pa.int64()),
        ("mass_scale", pa.float64()),
        ("inertia_scale", pa.float64()),
        ("motor_tau_scale", pa.float64()),
        ("rho_F_N", pa.float64()),
        ("rho_T_Nm", pa.float64()),
        ("latency_ms", pa.float64()),
        ("outcome", pa.string()),
        ("error", pa.string()),
        ("settling_time_s", pa.float64()),
        ("band", pa.float64()),
        ("peak_error", pa.float64()),
        ("rms_error", pa.float64()),
        ("final_error", pa.float64()),
        ("peak_tilt_deg", pa.float64()),
        ("energy_N2s", pa.float64()),
        ("ca2_fallback_share", pa.float64()),
        ("ca2_counts", pa.string()),
        ("extra", pa.string()),
        ("duration_s", pa.float64()),
        ("wall_time_s", pa.float64()),
        ("worker", pa.string()),
        ("engine", pa.string()),
    ]
)


def make_row(index: int, scenario: str, airframe: str, law: str, seed: int, **kw) -> dict:
    row = dict(
        campaign=CAMPAIGN,
        run_index=index,
        scenario=scenario,
        airframe=airframe,
        law=law,
        gains="numerical",
        seed=seed,
        mass_scale=1.0 + 0.01 * seed,  # one uncertainty draw per seed, the same for each law
        inertia_scale=1.0,
        motor_tau_scale=1.0,
        rho_F_N=0.5,
        rho_T_Nm=0.05,
        latency_ms=0.0,
        outcome="ok",
        error="",
        settling_time_s=1.0,
        band=0.1,
        peak_error=0.1,
        rms_error=0.05,
        final_error=0.01,
        peak_tilt_deg=3.0,
        energy_N2s=100.0,
        ca2_fallback_share=0.0,
        ca2_counts=json.dumps({"INTERIOR_MIN_NORM": 1000}),
        extra="{}",
        duration_s=10.0,
        wall_time_s=0.5,
        worker="local",
        engine="scalar",
    )
    row.update(kw)
    return row


def campaign_rows() -> list[dict]:
    """Answers by construction:

    flight, quad_x: FNTSMC settles in 1 + 0.3 seed s; NTSMC 0.5 s later for seeds
    0-6, 0.5 s sooner for 7-8, and seed 9's NTSMC run raised -> "settles faster" 7/10;
    peak errors 0.10 + 0.01 seed (FNTSMC) vs 0.3 (NTSMC) -> "peak error below" 9/10 (seed 9
    errored). NTSMC's run indices run in reverse seed order, so pairing by anything but the
    run inputs pairs the wrong seeds; one more NTSMC run on seed 0 with another mass draw
    (and the lowest NTSMC run index, settling in 1 s as FNTSMC's seed 0) has no partner.
    flight, hexa_x, FNTSMC only: settling [1, NaN, 3, NaN] -> n=2/4, median 2, success 2/4.
    hil-waypoints, quanser_hover: FNTSMC extra.peaks_below_5_deg true except seed 2 -> 4/5;
    NTSMC without the flag, peak tilt 4.0, 4.9, 5.1 deg -> 2/3.
    attitude-step: no tilt and no energy (NaN).
    """
    rows = []
    for seed in range(10):
        t_f = 1.0 + 0.3 * seed
        rows.append(
            make_row(
                seed,
                "flight",
                "quad_x",
                "fntsmc",
                seed,
                settling_time_s=t_f,
                peak_error=0.10 + 0.01 * seed,
            )
        )
        late = 0.5 if seed < 7 else -0.5
        rows.append(
            make_row(
                20 - seed,
                "flight",
                "quad_x",
                "ntsmc",
                seed,
                settling_time_s=t_f + late,
                peak_error=0.3,
            )
        )
    err = next(r for r in rows if r["law"] == "ntsmc" and r["seed"] == 9)
    metrics = ("settling_time_s", "peak_error", "rms_error", "final_error", "peak_tilt_deg")
    err.update(outcome="error", error="RuntimeError: boom", **dict.fromkeys(metrics, NAN))
    rows.append(make_row(10, "flight", "quad_x", "ntsmc", 0, mass_scale=1.2))
    for i, t in enumerate([1.0, NAN, 3.0, NAN]):
        rows.append(make_row(30 + i, "flight", "hexa_x", "fntsmc", i, settling_time_s=t))
    for seed in range(5):
        extra = json.dumps({"peaks_deg": [4.0, 4.5, 3.0], "peaks_below_5_deg": seed != 2})
        rows.append(
            make_row(40 + seed, "hil-waypoints", "quanser_hover", "fntsmc", seed, extra=extra)
        )
    for seed, tilt in enumerate([4.0, 4.9, 5.1]):
        rows.append(
            make_row(50 + seed, "hil-waypoints", "quanser_hover", "ntsmc", seed, peak_tilt_deg=tilt)
        )
    for seed in range(3):
        rows.append(
            make_row(
                60 + seed,
                "attitude-step",
                "quad_x",
                "fntsmc",
                seed,
                peak_tilt_deg=NAN,
                energy_N2s=NAN,
                ca2_fallback_share=NAN,
            )
        )
    return rows


def write_dataset(dir, rows, parts: int = 2) -> None:
    runs = dir / "runs"
    runs.mkdir(parents=True)
    for k in range(parts):
        table = pa.Table.from_pylist(rows[k::parts], schema=SCHEMA)
        pq.write_table(table, runs / f"part-{k:05d}.parquet")


@pytest.fixture
def campaign_dir(tmp_path):
    write_dataset(tmp_path, campaign_rows())
    return tmp_path


def by_claim(results, claim: str, scenario: str):
    (hit,) = [c for c in results if c.claim == claim and c.scenario == scenario]
    return hit


def test_claims_are_pass_rates_over_paired_seeds(campaign_dir):
    results = report.claims(report.load(campaign_dir).rows)
    settle = by_claim(results, "FNTSMC settles faster than NTSMC", "flight")
    assert (settle.passed, settle.total, settle.unpaired) == (7, 10, 1)
    assert math.isclose(settle.rate, 0.7)
    assert any("RuntimeError: boom" in f for f in settle.failures)
    peak = by_claim(results, "FNTSMC's peak error below NTSMC's", "flight")
    assert (peak.passed, peak.total) == (9, 10)
    assert peak.failures == (settle.failures[-1],)  # only seed 9's errored pair
    hil_f = by_claim(results, "HIL roll/pitch peaks < 5 deg (FNTSMC)", "hil-waypoints")
    hil_n = by_claim(results, "HIL roll/pitch peaks < 5 deg (NTSMC)", "hil-waypoints")
    assert (hil_f.passed, hil_f.total, hil_n.passed, hil_n.total) == (4, 5, 2, 3)
    assert hil_n.failures == ("run 52 (ntsmc, quanser_hover, seed 2): peak_tilt_deg 5.1",)
    # no NTSMC on hexa_x, no px4 or se3 anywhere: no claim made of them
    assert not [c for c in results if c.airframe == "hexa_x" or "PX4" in c.claim]


def test_settling_never_is_slower_and_missing_peak_is_left_out():
    rows = report.rows_from(
        [
            make_row(0, "flight", "x8", "fntsmc", 0, settling_time_s=2.0, rho_T_Nm=float("nan")),
            make_row(
                1,
                "flight",
                "x8",
                "px4",
                0,
                settling_time_s=NAN,
                rho_T_Nm=float("nan"),
                campaign="baselines",
            ),
            make_row(2, "flight", "x8", "fntsmc", 1, settling_time_s=NAN, rho_T_Nm=float("nan")),
            make_row(
                3,
                "flight",
                "x8",
                "px4",
                1,
                peak_error=NAN,
                rho_T_Nm=float("nan"),
                campaign="baselines",
            ),
        ]
    ).rows
    results = report.pair_claims(rows)
    settle = by_claim(results, "FNTSMC settles faster than PX4", "flight")
    # NaN draws pair, and so do the baselines campaign's runs with the paper's
    assert (settle.passed, settle.total, settle.unpaired) == (1, 2, 0)
    assert settle.campaign == "paper + baselines"
    peak = by_claim(results, "FNTSMC's peak error below PX4's", "flight")
    assert (peak.passed, peak.total, peak.no_metric) == (0, 1, 1)


def test_no_peak_error_claim_on_the_steps():
    # a step's peak error is its initial step, equal for both laws: settling only
    steps = [make_row(i, "position-step", "quad_x", law, 0) for i, law in enumerate(LAWS)]
    assert [c.claim for c in report.pair_claims(report.rows_from(steps).rows)] == [
        "FNTSMC settles faster than NTSMC"
    ]


def test_summary_numbers_and_plots(campaign_dir, capsys):
    assert report.main(campaign_dir, None) == 0
    out = campaign_dir / "report"
    md = (out / "summary.md").read_text()
    assert (
        "| FNTSMC settles faster than NTSMC | flight (paper) | quad_x | 7 | 10 | 70 % "
        "| 1 unpaired |" in md
    )
    assert "| FNTSMC's peak error below NTSMC's | flight (paper) | quad_x | 9 | 10 | 90 %" in md
    assert (
        "| HIL roll/pitch peaks < 5 deg (NTSMC) | hil-waypoints (paper) | quanser_hover | 2 | 3"
        in md
    )
    # NaN settling: median of the 2 settled of 4, success 2/4
    assert "| flight (paper) | hexa_x | FNTSMC | 2/4 | 2 | 2.9 | 1 | 3 | [s] |" in md
    assert "| flight (paper) | hexa_x | FNTSMC | 4 | 4 | 2 | 2/4 (50 %) |" in md
    # comparison: FNTSMC's settling 1.0 + 0.3 seed s -> median 2.35, p95 3.565; its peak
    # errors 0.10..0.19 m -> median 0.145, p95 0.1855
    assert (
        "| flight (paper) | quad_x | FNTSMC | 2.35 / 3.565 | 0.05 / 0.05 [m] | 0.145 / 0.1855 "
        "[m] | 3 / 3 | 100 / 100 | 10/10 (100 %) |" in md
    )
    # NTSMC: 11 runs, one errored (its metrics left out: n=10/11... of the ok runs, 10/10)
    assert (
        "| flight (paper) | quad_x | NTSMC | 2.5 / 3.165 | 0.05 / 0.05 [m] | 0.3 / 0.3 [m] "
        "| 3 / 3 | 100 / 100 | 10/11 (91 %) |" in md
    )
    assert (
        "| attitude-step (paper) | quad_x | FNTSMC | 1 / 1 | 0.05 / 0.05 MRP norm [-] "
        "| 0.1 / 0.1 MRP norm [-] | – / – (n=0/3) "
        "| – / – (n=0/3) | 3/3 (100 %) |" in md
    )
    assert "| 11 | flight (paper) | quad_x | NTSMC | 9 | error | RuntimeError: boom |" in md
    assert "| flight (paper) | hexa_x | FNTSMC | INTERIOR_MIN_NORM 4000 |" in md
    for metric in report.DISTRIBUTIONS:
        png = out / report.plot_file(metric)
        data = png.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, png
        assert f"]({png.name})" in md


def test_table_only_prints_the_comparison(campaign_dir, tmp_path, capsys):
    robust = tmp_path / "robust"
    write_dataset(robust, [make_row(0, "flight", "quad_x", "se3", 0, campaign="robustness")], 1)
    assert report.main(campaign_dir, None, table_only=True, also=[robust]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith(
        "| scenario set | airframe | law | settling [s] median / p95 | RMS error median / p95 |"
    )
    assert "| flight (paper) | hexa_x | FNTSMC |" in printed
    assert (
        "| flight (robustness) | quad_x | SE(3) | 1 / 1 | 0.05 / 0.05 [m] | 0.1 / 0.1 [m] "
        "| 3 / 3 | 100 / 100 | 1/1 " in printed
    )
    assert not (campaign_dir / "report").exists()


def test_duplicate_run_index_keeps_the_ok_row():
    ok = make_row(3, "flight", "x8", "fntsmc", 0)
    lost = make_row(3, "flight", "x8", "fntsmc", 0, outcome="timeout", error="Timeout: 60 s")
    data = report.rows_from([lost, ok])
    assert [r.ok for r in data.rows] == [True] and data.duplicates == 1


def test_missing_or_empty_dataset_errors_clearly(tmp_path, capsys):
    missing = tmp_path / "nope"
    with pytest.raises(ReportError, match=f"{missing}: no such campaign directory"):
        report.load(missing)
    assert report.main(missing, None) == 2
    assert str(missing) in capsys.readouterr().err
    with pytest.raises(ReportError, match="no runs directory"):
        report.load(tmp_path)
    (tmp_path / "runs").mkdir()
    with pytest.raises(ReportError, match="no Parquet files"):
        report.load(tmp_path)
    pq.write_table(SCHEMA.empty_table(), tmp_path / "runs" / "part-0.parquet")
    with pytest.raises(ReportError, match="runs: no result rows"):
        report.load(tmp_path)
    bad = tmp_path / "bad"
    (bad / "runs").mkdir(parents=True)
    pq.write_table(pa.table({"campaign": ["x"]}), bad / "runs" / "part-0.parquet")
    with pytest.raises(ReportError, match="missing columns run_index, scenario"):
        report.load(bad)


def test_malformed_json_columns_are_refused_with_the_row():
    with pytest.raises(ReportError, match="rows: row 1: ca2_counts is not JSON"):
        report.rows_from(
            [
                make_row(0, "flight", "x8", "se3", 0),
                make_row(1, "flight", "x8", "se3", 1, ca2_counts="{OPTIMAL_QP: 3"),
            ]
        )
    with pytest.raises(ReportError, match="row 0: extra is not a JSON object: '\\[1\\]'"):
        report.rows_from([make_row(0, "flight", "x8", "se3", 0, extra="[1]")])
