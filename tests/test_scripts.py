"""The scripts in scripts/ run end to end: paper_figures.py writes its figures and summary,
bench.py prints the rows it promises. Each script runs once, as a subprocess from the repo
root; nothing here depends on how fast the machine is (timeouts only guard against hangs)."""

from __future__ import annotations

import importlib.util
import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = ROOT / "scripts"
TIMEOUT_S = 600
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
FIGURES = ("fig3_attitude_step", "fig4_position_step")
HIL_FIGURES = ("fig6_hil_position", "fig7_hil_attitude", "fig8_hil_inputs")


def run_script(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    return subprocess.run(
        [sys.executable, *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    outdir = tmp_path_factory.mktemp("figures")
    proc = run_script(str(SCRIPTS / "paper_figures.py"), str(outdir), "--duration", "4")
    return proc, outdir


@pytest.fixture(scope="module")
def bench():
    return run_script(str(SCRIPTS / "bench.py"), "--quick", "--airframe", "quad_x")


def test_paper_figures_exits_zero(figures):
    proc, _ = figures
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize("name", FIGURES + HIL_FIGURES)
def test_paper_figures_writes_valid_pngs(figures, name):
    _, outdir = figures
    png = outdir / f"{name}.png"
    assert png.is_file()
    data = png.read_bytes()
    assert len(data) > 20_000  # six panels with curves, not an empty canvas
    assert data[:8] == PNG_SIGNATURE
    assert data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    assert width > 400 and height > 300
    assert data[-8:-4] == b"IEND"


@pytest.mark.parametrize("name", FIGURES)
def test_paper_figures_summary_fntsmc_settles_first(figures, name):
    proc, outdir = figures
    summary = json.loads((outdir / "summary.json").read_text())
    assert summary["duration_s"] == 4.0
    entry = summary[name]
    times = {}
    for law in ("fntsmc", "ntsmc"):
        assert entry[law]["law"] == law
        t = entry[law]["settling_time_s"]
        assert isinstance(t, (int, float)) and not isinstance(t, bool)
        times[law] = t
    assert 0.0 < times["fntsmc"] < times["ntsmc"]
    assert entry["settling_ratio_fntsmc_over_ntsmc"] == pytest.approx(
        times["fntsmc"] / times["ntsmc"]
    )
    # the settling times are also printed
    assert f"FNTSMC {times['fntsmc']:.3f} s" in proc.stdout
    assert f"NTSMC {times['ntsmc']:.3f} s" in proc.stdout


def test_paper_figures_summary_hil_metrics_and_claims(figures):
    """Figs. 6-8: the whole 75 s HIL mission for both laws (--duration only sets Figs. 3-4)."""
    proc, outdir = figures
    hil = json.loads((outdir / "summary.json").read_text())["hil"]
    assert hil["figures"] == [f"{name}.png" for name in HIL_FIGURES]
    for law in ("fntsmc", "ntsmc"):
        m = hil[law]
        assert m["law"] == law and m["duration_s"] == pytest.approx(75.0)
        assert set(m["waypoints"]) == {"w1", "w2", "w3"}
        for w in m["waypoints"].values():
            assert max(w["peak_roll_deg"], w["peak_pitch_deg"]) < 5.0
        assert m["final_distance_to_w3_m"] < 0.1
        assert f"HIL {law.upper()} (75 s)" in proc.stdout
    claims = hil["claims"]
    assert set(claims) == {
        "peaks_below_5_deg",
        "oscillation_about_1_deg",
        "fntsmc_settles_faster",
        "fntsmc_larger_torques",
    }
    assert all(isinstance(c["ok"], bool) for c in claims.values())
    assert claims["peaks_below_5_deg"]["ok"]
    assert "Figs. 6-8 paper claims:" in proc.stdout


def test_bench_quick_prints_its_rows(bench):
    assert bench.returncode == 0, bench.stderr
    out = bench.stdout
    for text in (
        "machine:",
        "python",
        "numpy",
        "full step",
        "FlightController.step",
        "CA2 allocate",
        "PIQP path",
        "real-time factor, sim_dt 1 ms",
        "real-time factor, sim_dt 0.5 ms",
        "<= 40 / 100 us",
        ">= 10x",
        # the peer (RotorPy figures, or "rotorpy not installed" in the same rows)
        "ours: full step on the circle",
        "ours: closed loop on the circle, RTF",
        "RotorPy: SE3Control.update",
        "speed-up: SE3Control / ours full step",
        "RotorPy: Environment.run on the circle, RTF",
        "closed loop: ours / RotorPy Environment",
        "RotorPy",
        # the two processes over UDP
        "lockstep SITL quad_x 1000 Hz, RTF",
        "lockstep SITL quanser_hover 500 Hz, RTF",
        "real time 1 kHz, 10 s: achieved rate",
        "real time 1 kHz, 10 s: period jitter",
        "real time 1 kHz, 10 s: overruns",
        "real time 1 kHz, 10 s: controller RSS",
    ):
        assert text in out, f"{text!r} missing from bench output:\n{out}"
    rows = [line for line in out.splitlines() if line.startswith("quad_x")]
    assert rows, out
    assert not any(line.startswith(("hexa_x", "octo_x", "x8")) for line in out.splitlines())
    marked = [line for line in rows if "full step" in line or "real-time factor" in line]
    assert len(marked) == 3
    assert all(("PASS" in line) or ("MISS" in line) for line in marked)
    sitl = [line for line in out.splitlines() if line.startswith("sitl")]
    assert len(sitl) == 7, out
    assert not any("error" in line for line in sitl), out  # both processes ran each time


def _load_script(name: str, monkeypatch):
    spec = importlib.util.spec_from_file_location(f"_script_{name}", SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, module)  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_bench_peer_rows_without_rotorpy(monkeypatch):
    """Without RotorPy the peer rows are still there and say so; ours are measured."""
    bench = _load_script("bench", monkeypatch)
    monkeypatch.setitem(sys.modules, "rotorpy", None)  # import rotorpy... -> ImportError
    assert bench.rotorpy_version() is None
    rows, line = bench.peer_rows(bench.QUICK)
    by_metric = {r.metric: r for r in rows}
    assert float(by_metric["ours: full step on the circle [us]"].median) > 0
    assert by_metric["ours: closed loop on the circle, RTF"].median.endswith("x")
    for metric in (
        "RotorPy: SE3Control.update [us]",
        "speed-up: SE3Control / ours full step",
        "RotorPy: Environment.run on the circle, RTF",
        "closed loop: ours / RotorPy Environment",
    ):
        assert "rotorpy not installed" in by_metric[metric].note
    assert "not installed" in line


def test_bench_rejects_unknown_airframe():
    proc = run_script(str(SCRIPTS / "bench.py"), "--quick", "--airframe", "no_such_frame")
    assert proc.returncode == 2
    assert "no_such_frame" in proc.stderr


@pytest.mark.parametrize("script", ["bench.py", "bench_service.py", "paper_figures.py"])
def test_scripts_import_without_side_effects(script, capsys, monkeypatch):
    name = f"_script_{script[:-3]}"
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / script)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, name, module)  # dataclasses look their module up
    spec.loader.exec_module(module)
    assert callable(module.main)
    assert module.__doc__ and "Usage" in module.__doc__
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""
