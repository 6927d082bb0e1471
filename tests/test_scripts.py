"""The scripts in scripts/ run end to end: paper_figures.py writes its figures and summary,
the bench (scripts/bench/, run as ``python scripts/bench``) prints the table it promises,
with figures that parse as numbers in plausible ranges and ratios and marks that agree with
them. Each script runs once, as a subprocess from the repo root; nothing here depends on how
fast the machine is (timeouts only guard against hangs, and no figure is held to a target)."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import struct
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = ROOT / "scripts"
BENCH = SCRIPTS / "bench"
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
    return run_script(str(BENCH), "--quick", "--airframe", "quad_x")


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
    assert 0.0 < times["fntsmc"] < times["ntsmc"] <= summary["duration_s"]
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


def parse_table(out: str) -> dict[tuple[str, str], dict[str, str]]:
    """The bench's table as {(airframe, metric): {column: cell}}, cut at the columns of
    its dashed rule (cells may be empty, so splitting on spaces would shift them)."""
    lines = out.splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("airframe  metric"))
    header, rule = lines[k], lines[k + 1]
    spans = [m.span() for m in re.finditer(r"-+", rule)]
    names = [header[a:b].strip() for a, b in spans[:-1]] + [header[spans[-1][0] :].strip()]
    table = {}
    for line in lines[k + 2 :]:
        if not line.strip():
            break
        cells = [line[a:b].strip() for a, b in spans[:-1]] + [line[spans[-1][0] :].strip()]
        row = dict(zip(names, cells, strict=True))
        table[(row["airframe"], row["metric"])] = row
    return table


def num(cell: str) -> float:
    """A figure of the table: '15.6', '7.7x', '0.160 %' -> float."""
    return float(cell.rstrip("x%").strip())


def ratios(cell: str) -> list[float]:
    """The ratios of a "vs target" cell: '0.56x / 0.70x' -> [0.56, 0.7]."""
    return [float(x) for x in re.findall(r"([\d.]+)x", cell)]


def status_counts(note: str) -> dict[str, int]:
    """'interior 1394, fallback 106' -> {'interior': 1394, 'fallback': 106}."""
    return {k: int(v) for k, v in re.findall(r"([a-z][a-z ]*?) (\d+)(?:,|$)", note)}


def test_bench_quick_exits_zero_and_names_the_machine(bench):
    assert bench.returncode == 0, bench.stderr
    out = bench.stdout
    assert re.search(r"^machine: .+\(\S+, \d+ CPUs", out, re.M), out
    assert re.search(r"^python \S+ [\d.]+ \| numpy [\d.]+ \| piqp [\d.]+", out, re.M), out
    wall = re.search(r"^bench wall time ([\d.]+) s", out, re.M)
    assert wall and 0.0 < float(wall.group(1)) < TIMEOUT_S


def test_bench_quick_controller_step_rows_are_plausible(bench):
    """quad_x only (--airframe): the full step, its blocks, FlightController.step and CA2,
    as numbers in microseconds, the ratio column = figure / target, the mark = the test."""
    t = parse_table(bench.stdout)
    assert {a for a, _ in t} == {"quad_x", "peer", "sitl"}, t.keys()
    full = t[("quad_x", "full step PC+CA1+AC+CA2 [us]")]
    med, p99, n = num(full["median"]), num(full["p99"]), int(full["n"])
    assert 0.0 < med <= p99 < 100_000.0 and n == 1500  # 1.5 s at 1 kHz, one pass
    assert full["target"] == "<= 40 / 100 us"
    # the ratios are of the unrounded figures: equal to the printed ones' within rounding
    assert re.fullmatch(r"[\d.]+x / [\d.]+x", full["vs target"]), full["vs target"]
    r_med, r_p99 = ratios(full["vs target"])
    assert r_med == pytest.approx(med / 40, abs=0.01)
    assert r_p99 == pytest.approx(p99 / 100, abs=0.01)
    assert full["mark"] == ("PASS" if med <= 40 and p99 <= 100 else "MISS")
    assert sum(status_counts(full["note"]).values()) == n
    blocks = t[("quad_x", "blocks alone, median [us]")]["note"]
    parts = dict(re.findall(r"(PC|CA1|AC|CA2) ([\d.]+)", blocks))
    assert set(parts) == {"PC", "CA1", "AC", "CA2"} and all(float(v) > 0 for v in parts.values())
    assert 0.25 * med < sum(map(float, parts.values())) < 4.0 * med  # they make the step
    step = t[("quad_x", "FlightController.step [us]")]
    assert 0.0 < num(step["median"]) <= num(step["p99"]) and int(step["n"]) == n
    ca2 = t[("quad_x", "CA2 allocate, recorded [us]")]
    assert 0.0 < num(ca2["median"]) <= num(ca2["p99"])
    recorded = t[("quad_x", "recorded flight")]["note"]
    assert recorded.startswith("1500 steps; ")
    assert status_counts(recorded.split("; ", 1)[1]) == status_counts(ca2["note"])
    assert "no QP" in t[("quad_x", "CA2 PIQP path [us]")]["note"]  # nr = 4


def test_bench_quick_real_time_factor_rows_are_plausible(bench):
    t = parse_table(bench.stdout)
    for dt, formal in (("1", True), ("0.5", False)):
        row = t[("quad_x", f"real-time factor, sim_dt {dt} ms")]
        rtf = num(row["median"])
        assert row["median"].endswith("x") and 0.05 < rtf < 1000.0, row
        assert row["n"] == "1" and row["target"] == ">= 10x"
        assert row["vs target"].endswith("x of target"), row["vs target"]
        assert ratios(row["vs target"]) == [pytest.approx(rtf / 10, abs=0.01)]
        word = "PASS" if rtf >= 10 else "MISS"
        assert row["mark"] == (word if formal else f"({word})")


def test_bench_quick_peer_rows(bench):
    """Ours on the circle, measured; RotorPy's rows are figures or say it is missing."""
    t = parse_table(bench.stdout)
    ours = t[("peer", "ours: full step on the circle [us]")]
    assert 0.0 < num(ours["median"]) <= num(ours["p99"]) and ours["n"] == "1000"
    rtf = t[("peer", "ours: closed loop on the circle, RTF")]
    assert 0.05 < num(rtf["median"]) < 1000.0
    speedup = t[("peer", "speed-up: SE3Control / ours full step")]
    if "rotorpy not installed" in speedup["note"]:
        assert "RotorPy: not installed" in bench.stdout
    else:
        se3 = num(t[("peer", "RotorPy: SE3Control.update [us]")]["median"])
        assert num(speedup["median"]) == pytest.approx(se3 / num(ours["median"]), rel=0.02)


def test_bench_quick_sitl_rows_fly_and_measure(bench):
    """The two processes ran each time: the lockstep flights reached w1 (the quick mission
    is the climb to it), the real-time hover flew at its rate within the RSS budget."""
    t = parse_table(bench.stdout)
    sitl = {m: r for (a, m), r in t.items() if a == "sitl"}
    assert len(sitl) == 7 and not any("error" in m for m in sitl), sitl.keys()
    for name, rate in (("quad_x", "1000"), ("quanser_hover", "500")):
        row = sitl[f"lockstep SITL {name} {rate} Hz, RTF"]
        assert 0.01 < num(row["median"]) < 1000.0
        flown = float(re.search(r"([\d.]+) s flown", row["note"]).group(1))
        assert 19.0 < flown < 22.0 and "reached w1" in row["note"], row
    head = "real time 1 kHz, 10 s"
    rate = sitl[f"{head}: achieved rate [Hz]"]
    assert 950.0 < num(rate["median"]) < 1050.0 and 9000 < int(rate["n"]) < 11000
    alt = float(re.search(r"max altitude ([\d.]+) m", rate["note"]).group(1))
    assert alt > 1.0  # it took off
    jitter = sitl[f"{head}: period jitter [us]"]
    assert 0.0 <= num(jitter["median"]) <= num(jitter["p99"])
    overruns = sitl[f"{head}: overruns"]
    assert 0.0 <= num(overruns["median"]) <= 100.0
    assert int(overruns["n"]) == round(num(overruns["median"]) / 100 * int(rate["n"]))
    rss = sitl[f"{head}: controller RSS [MB]"]
    assert 10.0 < num(rss["median"]) < 1000.0 and rss["mark"] in ("PASS", "MISS")


@pytest.fixture
def bench_modules(monkeypatch):
    """Import scripts/bench's modules as its entry does (the folder on sys.path); the
    modules it imported are forgotten afterwards."""
    monkeypatch.syspath_prepend(str(BENCH))
    before = set(sys.modules)
    yield lambda name: importlib.import_module(name)
    for name in set(sys.modules) - before:
        if name.startswith("bench_"):
            del sys.modules[name]


def test_bench_peer_rows_without_rotorpy(bench_modules, monkeypatch):
    """Without RotorPy the peer rows are still there and say so; ours are measured."""
    peer = bench_modules("bench_peer")
    common = bench_modules("bench_common")
    monkeypatch.setitem(sys.modules, "rotorpy", None)  # import rotorpy... -> ImportError
    assert peer.rotorpy_version() is None
    rows, line = peer.peer_rows(common.QUICK)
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
        assert by_metric[metric].median == ""  # no figure made up
    assert "not installed" in line


def test_bench_rejects_unknown_airframe():
    proc = run_script(str(BENCH), "--quick", "--airframe", "no_such_frame")
    assert proc.returncode == 2
    assert "no_such_frame" in proc.stderr


ENTRIES = ["bench/__main__.py", "bench/bench_service.py", "paper_figures.py"]
ENTRIES += ["bench/bench_batched.py"]
LIBRARIES = ["bench/bench_common.py", "bench/bench_step.py", "bench/bench_loop.py"]
LIBRARIES += ["bench/bench_peer.py", "bench/bench_campaign.py"]


@pytest.mark.parametrize("script", ENTRIES + LIBRARIES)
def test_scripts_import_without_side_effects(script, capsys, monkeypatch):
    """Importing prints nothing and starts nothing; an entry has main() and a Usage."""
    monkeypatch.syspath_prepend(str(BENCH))
    name = "_script_" + script.replace("/", "_")[:-3]
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / script)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, name, module)  # dataclasses look their module up
    spec.loader.exec_module(module)
    if script in ENTRIES:
        assert callable(module.main)
        assert module.__doc__ and "Usage" in module.__doc__
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""
