"""The TOML writer: gains and service files that :mod:`mavctl.model.loader` reads again.

Every comment (parameter name, unit, range, description) is taken from the schema
(:mod:`mavctl.model.schema`), so a written file documents the same rules its loader applies.
Files are written atomically (a temporary file in the same folder, then a rename).
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable
from dataclasses import fields
from pathlib import Path

from mavctl.core.config import Gains
from mavctl.model.schema import (
    BASELINE_BY_KEY,
    GAINS_BY_KEY,
    SERVICE_SPECS,
    ParamSpec,
    Value,
    entry,
    range_text,
    service_values,
)
from mavctl.model.settings import ServiceSettings

__all__ = ["format_gains", "format_service_settings", "save_gains", "save_service_settings"]


def _toml_float(x: float) -> str:
    return repr(float(x))  # shortest round-trip repr: '1.0', '0.0866025404', '1e-05'


def _toml_value(spec: ParamSpec, x: Value) -> str:
    return str(int(x)) if spec.type is int else _toml_float(x)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _gain_comment(key: str) -> str:
    """ "# ATT_L1_{X,Y,Z} [-] (0, 1e6]: Lambda_1 (28); ..." for the gains-file key ``key``."""
    by_key = {**GAINS_BY_KEY, **BASELINE_BY_KEY}
    spec = by_key.get(key) or by_key[f"{key}[0]"]
    name, _, text = entry(spec)
    name = name or spec.px4 or key  # a baseline key: PX4's name where it has one
    return f"# {name} [{spec.unit}] {range_text(spec)}: {text.split(';')[0]}"


def format_gains(gains: Gains) -> str:
    """The TOML text of a gains file (schema of mavctl.model.loader) for ``gains``."""

    def line(key: str, value: str, file_key: str) -> str:
        return f"{f'{key} = {value}':<40} {_gain_comment(file_key)}"

    def vec(v: Iterable[float]) -> str:
        return "[" + ", ".join(_toml_float(x) for x in v) + "]"

    out = [
        "# Controller gains written by mavctl.model.writer (the MAVLink parameters ATT_*,",
        "# POS_*, LOOP_*); read by mavctl.model.loader.load_gains. Vectors are diagonals",
        "# [x, y, z]: attitude in body axes (FLU), position in ground axes (NWU).",
    ]
    if gains.source:
        out.append(f"# Started from: {_one_line(gains.source)}")
    out.append(f"name = {json.dumps(gains.name)}")
    for key in ("attitude_rate_hz", "position_rate_hz"):
        out.append(line(key, _toml_float(getattr(gains, key)), key))
    sections = (
        ("attitude", gains.attitude),
        ("position", gains.position),
        ("px4", gains.px4),
        ("se3", gains.se3),
    )
    for section, obj in sections:
        out += ["", f"[{section}]"]
        for f in fields(obj):
            v = getattr(obj, f.name)
            text = vec(v) if isinstance(v, tuple) else _toml_float(v)
            out.append(line(f.name, text, f"{section}.{f.name}"))
    return "\n".join(out) + "\n"


def format_service_settings(settings: ServiceSettings) -> str:
    """The TOML text of a service file for ``settings`` (every value with unit and rule)."""
    values = service_values(settings)
    out = [
        "# Service settings of the mavctl MAVLink autopilot (mavctl.model.writer).",
        "# Each key is the MAVLink parameter a ground station shows (PX4's name and PX4's enum",
        "# values where PX4 has one). Every key is required; a float may be written as an",
        "# integer; an enum is an integer. Heights are above home, distances from home.",
    ]
    for spec in SERVICE_SPECS:
        unit = "" if spec.unit == "enum" else f"[{spec.unit}] "
        rule = "" if spec.enum is not None else f"; {spec.rule.text}"
        value = f"{spec.name} = {_toml_value(spec, values[spec.name])}"
        out.append(f"{value:<24} # {unit}{spec.description}{rule}")
    return "\n".join(out) + "\n"


def _write_atomic(path: str | Path, text: str) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def save_gains(gains: Gains, path: str | Path) -> Path:
    """Write ``gains`` as a gains file at ``path`` (atomically); returns the path."""
    return _write_atomic(path, format_gains(gains))


def save_service_settings(settings: ServiceSettings, path: str | Path) -> Path:
    """Write ``settings`` as a service file at ``path`` (atomically); returns the path."""
    return _write_atomic(path, format_service_settings(settings))
