"""The command line as a user meets it: --help lists every subcommand, --version names the
distribution, `--json -` leaves stdout pure JSON, `mavctl run` says where it listens and
that it waits for the vehicle; the package's folders are all in the wheel's list."""

from __future__ import annotations

import json
import subprocess
import tomllib

import pytest
from test_service import ENV, PY, ROOT

from mavctl.experiments.demo import free_udp_port

SUBCOMMANDS = ("simulate", "run", "check", "mission", "sim", "demo", "hil", "campaign")


def _mavctl(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        PY + list(args), env=ENV, cwd=ROOT, capture_output=True, text=True, timeout=timeout_s
    )


def test_help_lists_every_subcommand_and_each_has_its_own_help():
    done = _mavctl("--help")
    assert done.returncode == 0
    listed = done.stdout.split("positional arguments:")[1]
    for name in SUBCOMMANDS:
        assert f"\n    {name} " in listed, (name, done.stdout)
        sub = _mavctl(name, "--help")
        assert sub.returncode == 0 and "usage:" in sub.stdout, (name, sub.stderr)


def test_version_names_the_distribution():
    from importlib.metadata import version

    done = _mavctl("--version")
    assert done.returncode == 0
    assert done.stdout.strip() == f"mavctl {version('mavctl-fntsmc')} (mavctl-fntsmc)"


@pytest.mark.parametrize("scenario", ["attitude-step", "position-step", "flight", "hil-waypoints"])
def test_json_to_stdout_is_only_json(scenario):
    done = _mavctl("simulate", "--scenario", scenario, "--law", "both", "--duration", "0.5",
                   "--json", "-")  # fmt: skip
    assert done.returncode == 0, done.stderr
    payload = json.loads(done.stdout)  # nothing else on stdout
    assert payload and scenario in done.stderr  # the summary lines went to stderr


def test_run_logs_its_links_and_waits_for_the_vehicle():
    vehicle = f"udpout:127.0.0.1:{free_udp_port()}"
    gcs = f"udpout:127.0.0.1:{free_udp_port()}"
    done = _mavctl("run", "--vehicle", vehicle, "--gcs", gcs, "--duration", "1.5")
    assert done.returncode == 0, done.stderr
    log = done.stderr
    assert f"vehicle link {vehicle} (rotors interface, real time), GCS link {gcs}" in log, log
    assert f"waiting for the vehicle on {vehicle}" in log, log


def test_every_package_is_in_the_wheel():
    """pyproject lists the packages explicitly (params/ is mapped in as mavctl.params): a
    new folder must be added there, or the installed wheel would lack it."""
    listed = set(
        tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    )
    found = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for top in ("mavctl", "sim")
        for p in (ROOT / top).rglob("__init__.py")
    }
    data = {"mavctl.params"} | {
        f"mavctl.params.{d.name}" for d in (ROOT / "params").iterdir() if d.is_dir()
    }
    assert listed == found | data
