"""Tests of mavctl.model.loader: the shipped files load and match the paper; bad files are
refused."""

from __future__ import annotations

import copy
import json
import math
import re
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mavctl.core.config import ActuatorModel, Airframe, Gains
from mavctl.core.effectiveness import gamma_matrix
from mavctl.model.loader import (
    PARAMS_DIR,
    ParamsError,
    load_airframe,
    load_gains,
    resolve_params_path,
)

AIRFRAME_FILES = sorted((PARAMS_DIR / "airframes").glob("*.toml"))
GAINS_FILES = sorted((PARAMS_DIR / "gains").glob("*.toml"))

# Table I (Sec. IV-A)
M_KG, J_TABLE_I, KF, KTAU, KW, TW_S, L_M = 0.7, (0.02, 0.02, 0.03), 3.13e-5, 7.5e-7, 1.0, 0.01, 0.2


def airframe(name: str) -> Airframe:
    return load_airframe(resolve_params_path(name, "airframes"))


def gains(name: str) -> Gains:
    return load_gains(resolve_params_path(name, "gains"))


def azimuths_deg(a: Airframe) -> list[float]:
    return [math.degrees(math.atan2(r.position_B_m[1], r.position_B_m[0])) % 360 for r in a.rotors]


def radii_m(a: Airframe) -> list[float]:
    return [math.hypot(r.position_B_m[0], r.position_B_m[1]) for r in a.rotors]


# --------------------------------------------------------------------------- shipped files


def test_the_expected_files_are_shipped():
    assert {p.stem for p in AIRFRAME_FILES} >= {
        "quad_x",
        "quad_plus",
        "hexa_x",
        "octo_x",
        "x8",
        "quanser_hover",
    }
    assert {p.stem for p in GAINS_FILES} >= {"numerical", "hil"}


@pytest.mark.parametrize("path", AIRFRAME_FILES, ids=lambda p: p.stem)
def test_every_airframe_file_loads(path: Path):
    a = load_airframe(path)
    assert isinstance(a, Airframe)
    assert a.nr >= 4 and a.nr % 2 == 0
    assert np.linalg.matrix_rank(gamma_matrix(a)) == 4
    assert a.source == str(path)
    assert all(r.spin in (-1, 1) for r in a.rotors)
    assert all(isinstance(c, float) for r in a.rotors for c in r.position_B_m)
    act = a.actuator
    assert act.thrust_from_command(act.u_max * act.kw) >= 0.99 * act.f_max_N


@pytest.mark.parametrize("path", GAINS_FILES, ids=lambda p: p.stem)
def test_every_gains_file_loads(path: Path):
    g = load_gains(path)
    assert isinstance(g, Gains)
    assert g.source == str(path)
    ratio = g.attitude_rate_hz / g.position_rate_hz
    assert ratio == round(ratio) >= 1


@pytest.mark.parametrize("name", ["quad_x", "quad_plus", "hexa_x", "octo_x", "x8"])
def test_table_i_vehicles(name: str):
    a = airframe(name)
    assert a.mass_kg == M_KG
    assert a.inertia_kg_m2 == J_TABLE_I
    assert a.gravity_m_s2 == 9.81
    act = a.actuator
    assert act.model is ActuatorModel.SPEED
    assert (act.kf, act.ktau, act.kw, act.Tw_s) == (KF, KTAU, KW, TW_S)
    assert radii_m(a) == pytest.approx([L_M] * a.nr, abs=1e-8)
    # thrust-to-weight 2.5 and the documented derived bounds
    assert a.nr * act.f_max_N / (a.mass_kg * a.gravity_m_s2) == pytest.approx(2.5, rel=2e-3)
    assert act.df_max_N_per_s == pytest.approx(
        (act.f_max_N - act.f_min_N) / (2 * act.Tw_s), rel=1e-3
    )
    assert act.u_max == pytest.approx(math.sqrt(act.f_max_N / act.kf), rel=1e-3)


def test_quad_layouts_and_paper_spin_order():
    x, plus = airframe("quad_x"), airframe("quad_plus")
    assert azimuths_deg(x) == pytest.approx([45, 135, 225, 315])
    assert azimuths_deg(plus) == pytest.approx([0, 90, 180, 270], abs=1e-9)
    for a in (x, plus):
        # paper: rotor 1 clockwise, then alternating, spin_i = (-1)^i
        assert [r.spin for r in a.rotors] == [(-1) ** i for i in range(1, 5)]
        k = KTAU / KF
        assert gamma_matrix(a)[3] == pytest.approx([k, -k, k, -k])


@pytest.mark.parametrize(
    ("name", "first", "step"), [("hexa_x", 30.0, 60.0), ("octo_x", 22.5, 45.0)]
)
def test_hexa_and_octo_layouts(name: str, first: float, step: float):
    a = airframe(name)
    assert azimuths_deg(a) == pytest.approx([first + step * i for i in range(a.nr)])
    assert [r.spin for r in a.rotors] == [(-1) ** i for i in range(1, a.nr + 1)]
    assert all(r.position_B_m[2] == 0.0 for r in a.rotors)
    assert a.actuator.f_min_N == pytest.approx(0.05 * a.actuator.f_max_N)
    assert a.actuator.f_max_N == pytest.approx(2.5 * M_KG * 9.81 / a.nr)


def test_x8_coaxial_pairs():
    a = airframe("x8")
    assert a.nr == 8
    for j in range(4):
        upper, lower = a.rotors[2 * j], a.rotors[2 * j + 1]
        assert upper.position_B_m[:2] == lower.position_B_m[:2]
        assert (upper.position_B_m[2], lower.position_B_m[2]) == (0.03, -0.03)
        assert (upper.spin, lower.spin) == (-1, +1)
        assert azimuths_deg(a)[2 * j] == pytest.approx(45 + 90 * j)
    gamma = gamma_matrix(a)
    assert np.array_equal(gamma[:3, 0::2], gamma[:3, 1::2])  # pairs share thrust/roll/pitch
    assert np.linalg.matrix_rank(gamma) == 4  # ... but not the reaction torque


def test_quanser_hover_table_ii():
    a = airframe("quanser_hover")
    assert a.inertia_kg_m2 == (0.0552, 0.0552, 0.1104)
    assert a.mass_kg == 0.7
    act = a.actuator
    assert act.model is ActuatorModel.VOLTAGE
    assert (act.kf, act.ktau, act.kw, act.Jr_kg_m2) == (0.1188, 0.0036, 1.0, 0.0)
    assert act.u_max == 24.0 and act.f_min_N == 0.0
    assert act.f_max_N == pytest.approx(24 * 0.1188)
    assert act.thrust_from_command(act.u_max) == pytest.approx(act.f_max_N)
    assert act.df_max_N_per_s == pytest.approx(act.f_max_N / (2 * act.Tw_s))
    assert radii_m(a) == pytest.approx([0.1969] * 4)
    assert azimuths_deg(a) == pytest.approx([0, 90, 180, 270], abs=1e-9)  # front left back right
    # Quanser: yaw torque = Kt (Vr + Vl - Vf - Vb); with f = kf V, k f = ktau V.
    volts = np.array([1.0, 2.0, 3.0, 5.0])  # front, left, back, right
    torque_z = gamma_matrix(a)[3] @ (act.kf * volts)
    assert torque_z == pytest.approx(act.ktau * (5.0 + 2.0 - 1.0 - 3.0))


def test_numerical_gains_sec_iv_a():
    g = gains("numerical")
    att, pos = g.attitude, g.position
    for v in (att.L1, att.L2, pos.L3, pos.L4, att.C2, pos.C4):
        assert v == (1.0, 1.0, 1.0)
    assert att.G1 == pos.G3 == (1.01,) * 3
    assert att.G2 == pos.G4 == (1.5,) * 3
    assert att.C1 == pos.C3 == (2.0,) * 3
    assert att.rho_T_Nm == pytest.approx(0.05 * math.sqrt(3))
    assert pos.rho_F_N == pytest.approx(0.7 * math.sqrt(3))
    assert att.delta == pos.delta == 0.01


def test_hil_gains_sec_iv_b():
    g = gains("hil")
    att, pos = g.attitude, g.position
    assert att.L1 == (10.0,) * 3
    assert att.L2 == pos.L3 == pos.L4 == (1.0,) * 3
    assert att.G1 == (1.5,) * 3
    assert att.G2 == pos.G3 == pos.G4 == (1.1,) * 3
    assert att.C1 == (0.2, 0.2, 0.05)
    assert att.C2 == (0.8, 0.8, 0.05)
    assert pos.C3 == pos.C4 == (0.2, 0.2, 0.5)
    assert (att.rho_T_Nm, pos.rho_F_N, att.delta, pos.delta) == (0.001, 0.01, 0.01, 0.01)
    assert (g.attitude_rate_hz, g.position_rate_hz) == (500.0, 50.0)


@pytest.mark.parametrize("name", ["numerical", "hil"])
def test_as_ntsmc_zeroes_l1_and_l3_only(name: str):
    g = gains(name)
    n = g.as_ntsmc()
    assert n.attitude.L1 == n.position.L3 == (0.0, 0.0, 0.0)
    assert n.attitude == type(g.attitude)(**{**vars(g.attitude), "L1": (0.0, 0.0, 0.0)})
    assert n.position == type(g.position)(**{**vars(g.position), "L3": (0.0, 0.0, 0.0)})
    assert (n.attitude_rate_hz, n.position_rate_hz) == (g.attitude_rate_hz, g.position_rate_hz)
    assert g.attitude.L1 != (0.0, 0.0, 0.0)  # the original is untouched


# --------------------------------------------------------------------------- name lookup


def test_resolve_params_path():
    assert resolve_params_path("quad_x", "airframes") == PARAMS_DIR / "airframes" / "quad_x.toml"
    assert resolve_params_path("hil.toml", "gains") == PARAMS_DIR / "gains" / "hil.toml"
    path = PARAMS_DIR / "airframes" / "x8.toml"
    assert resolve_params_path(path, "airframes") == path
    assert resolve_params_path(str(path), "airframes") == path


def test_resolve_params_path_unknown_name_lists_available():
    with pytest.raises(ParamsError, match=r"quad_y: no such airframes file.*available: .*quad_x"):
        resolve_params_path("quad_y", "airframes")
    with pytest.raises(ParamsError, match=r"available: .*numerical"):
        resolve_params_path("quad_x", "gains")
    with pytest.raises(ParamsError, match=r"kind must be one of"):
        resolve_params_path("quad_x", "airframe")


# --------------------------------------------------------------------------- bad files


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)  # nan, inf are valid TOML
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def dump_toml(data: dict[str, Any]) -> str:
    """Enough TOML for these files: scalars, arrays, tables, arrays of tables."""
    lines: list[str] = []
    later: list[str] = []

    def is_table_array(v: Any) -> bool:
        return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)

    for k, v in data.items():
        if isinstance(v, dict):
            later.append(f"\n[{k}]")
            later += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
        elif is_table_array(v):
            for t in v:
                later.append(f"\n[[{k}]]")
                later += [f"{kk} = {_toml_value(vv)}" for kk, vv in t.items()]
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    return "\n".join(lines + later) + "\n"


AIRFRAME_BASE = tomllib.loads((PARAMS_DIR / "airframes" / "quad_x.toml").read_text())
GAINS_BASE = tomllib.loads((PARAMS_DIR / "gains" / "numerical.toml").read_text())


def write_variant(tmp_path: Path, base: dict[str, Any], mutate: Callable[[dict], Any]) -> Path:
    data = copy.deepcopy(base)
    mutate(data)
    path = tmp_path / "bad.toml"
    path.write_text(dump_toml(data))
    return path


def expect(key: str, rule: str) -> str:
    """Pattern: the file name, then the dotted key, then the rule (a regex)."""
    return re.escape(f"bad.toml: {key}: ") + rule


def test_unchanged_bases_round_trip(tmp_path: Path):
    load_airframe(write_variant(tmp_path, AIRFRAME_BASE, lambda d: None))
    load_gains(write_variant(tmp_path, GAINS_BASE, lambda d: None))


def _set(*keys_and_value: Any) -> Callable[[dict], None]:
    *keys, value = keys_and_value

    def mutate(d: dict) -> None:
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value

    return mutate


def _delete(*keys: Any) -> Callable[[dict], None]:
    def mutate(d: dict) -> None:
        for k in keys[:-1]:
            d = d[k]
        del d[keys[-1]]

    return mutate


def _rename(*keys_and_new: Any) -> Callable[[dict], None]:
    *keys, new = keys_and_new

    def mutate(d: dict) -> None:
        for k in keys[:-1]:
            d = d[k]
        d[new] = d.pop(keys[-1])

    return mutate


def _rotor_count(n: int) -> Callable[[dict], None]:
    def mutate(d: dict) -> None:
        rotors = d["rotors"]
        d["rotors"] = [copy.deepcopy(rotors[i % len(rotors)]) for i in range(n)]

    return mutate


def _collinear(d: dict) -> None:
    # all four rotors on the x axis: no roll authority, Gamma has rank 3
    for r, x in zip(d["rotors"], (0.2, -0.2, 0.1, -0.1), strict=True):
        r["position_m"] = [x, 0.0, 0.0]


BAD_AIRFRAMES = {
    "missing mass": (_delete("mass_kg"), "mass_kg", "missing key"),
    "missing actuator.kf": (_delete("actuator", "kf"), "actuator.kf", "missing key"),
    "missing rotor spin": (_delete("rotors", 2, "spin"), "rotors[2].spin", "missing key"),
    "missing actuator table": (_delete("actuator"), "actuator", "missing key"),
    "typo top level": (
        _rename("mass_kg", "mass_kgg"),
        "mass_kgg",
        r"unknown key .*did you mean 'mass_kg'",
    ),
    "typo in actuator": (
        _rename("actuator", "Tw_s", "Tw"),
        "actuator.Tw",
        r"unknown key .*did you mean 'Tw_s'",
    ),
    "typo in rotor": (_rename("rotors", 3, "spin", "spn"), "rotors[3].spn", "unknown key"),
    "string for mass": (_set("mass_kg", "0.7"), "mass_kg", r"must be a number \(got str '0.7'\)"),
    "bool for kf": (_set("actuator", "kf", True), "actuator.kf", "must be a number, not a bool"),
    "bool in vector": (
        _set("inertia_kg_m2", [0.02, True, 0.03]),
        "inertia_kg_m2[1]",
        "must be a number, not a bool",
    ),
    "number for name": (_set("name", 3), "name", "must be a string"),
    "int for spin": (_set("rotors", 0, "spin", 1), "rotors[0].spin", "must be a string"),
    "number for actuator": (_set("actuator", 1.0), "actuator", "must be a table"),
    "nan": (_set("actuator", "Tw_s", math.nan), "actuator.Tw_s", r"must be finite \(got nan\)"),
    "inf in vector": (
        _set("rotors", 1, "position_m", [0.1, math.inf, 0.0]),
        "rotors[1].position_m[1]",
        "must be finite",
    ),
    "vector of 2": (
        _set("inertia_kg_m2", [0.02, 0.02]),
        "inertia_kg_m2",
        "must be a list of exactly 3 numbers",
    ),
    "scalar for vector": (
        _set("rotors", 0, "position_m", 0.2),
        "rotors[0].position_m",
        "must be a list of exactly 3 numbers",
    ),
    "odd rotor count": (_rotor_count(5), "rotors", r"rotor count must be even \(got 5\)"),
    "two rotors": (_rotor_count(2), "rotors", r"rotor count must be >= 4 \(got 2\)"),
    "mass zero": (_set("mass_kg", 0), "mass_kg", r"must be > 0 \(got 0.0\)"),
    "mass negative": (_set("mass_kg", -0.7), "mass_kg", r"must be > 0 \(got -0.7\)"),
    "inertia zero": (
        _set("inertia_kg_m2", [0.02, 0.02, 0.0]),
        "inertia_kg_m2[2]",
        "must be > 0",
    ),
    "inertia negative": (
        _set("inertia_kg_m2", [-0.02, 0.02, 0.03]),
        "inertia_kg_m2[0]",
        "must be > 0",
    ),
    "gravity zero": (_set("gravity_m_s2", 0.0), "gravity_m_s2", "must be > 0"),
    "bad spin": (
        _set("rotors", 1, "spin", "clockwise"),
        "rotors[1].spin",
        r"must be \"cw\" or \"ccw\" \(got 'clockwise'",
    ),
    "spin upper case": (_set("rotors", 0, "spin", "CW"), "rotors[0].spin", 'must be "cw"'),
    "bad model": (_set("actuator", "model", "rpm"), "actuator.model", 'must be "speed" or'),
    "kf zero": (_set("actuator", "kf", 0.0), "actuator.kf", "must be > 0"),
    "ktau negative": (_set("actuator", "ktau", -7.5e-7), "actuator.ktau", "must be > 0"),
    "kw zero": (_set("actuator", "kw", 0), "actuator.kw", "must be > 0"),
    "Tw zero": (_set("actuator", "Tw_s", 0.0), "actuator.Tw_s", "must be > 0"),
    "Jr negative": (_set("actuator", "Jr_kg_m2", -1e-5), "actuator.Jr_kg_m2", "must be >= 0"),
    "df_max zero": (
        _set("actuator", "df_max_N_per_s", 0.0),
        "actuator.df_max_N_per_s",
        "must be > 0",
    ),
    "f_min negative": (_set("actuator", "f_min_N", -0.1), "actuator.f_min_N", "must be >= 0"),
    "f_min == f_max": (
        _set("actuator", "f_min_N", 4.3),
        "actuator.f_max_N",
        re.escape("must be > f_min_N (got 4.3 <= 4.3)"),
    ),
    "f_max < f_min": (
        _set("actuator", "f_max_N", 0.1),
        "actuator.f_max_N",
        re.escape("must be > f_min_N (got 0.1 <= 0.2)"),
    ),
    "u_max zero": (_set("actuator", "u_max", 0.0), "actuator.u_max", "must be > 0"),
    "u_max too small": (
        _set("actuator", "u_max", 300.0),
        "actuator.u_max",
        r"steady thrust at u_max.* must reach f_max_N = 4.3 N within 1 %",
    ),
    "collinear rotors": (
        _collinear,
        "rotors",
        r"Gamma \(18\) has rank 3, must be 4: .*not independently controllable",
    ),
    "same spin everywhere": (
        lambda d: [r.update(spin="cw") for r in d["rotors"]],
        "rotors",
        r"Gamma \(18\) has rank 3, must be 4",
    ),
}


@pytest.mark.parametrize(
    ("mutate", "key", "rule"), list(BAD_AIRFRAMES.values()), ids=list(BAD_AIRFRAMES)
)
def test_bad_airframe_is_rejected(tmp_path: Path, mutate, key: str, rule: str):
    path = write_variant(tmp_path, AIRFRAME_BASE, mutate)
    with pytest.raises(ParamsError, match=expect(key, rule)):
        load_airframe(path)


def test_u_max_within_one_percent_is_accepted(tmp_path: Path):
    u = math.sqrt(0.995 * 4.3 / KF)  # 0.5 % short of f_max
    load_airframe(write_variant(tmp_path, AIRFRAME_BASE, _set("actuator", "u_max", u)))


def test_ints_are_accepted_for_floats(tmp_path: Path):
    a = load_airframe(write_variant(tmp_path, AIRFRAME_BASE, _set("actuator", "f_max_N", 4)))
    assert a.actuator.f_max_N == 4.0 and isinstance(a.actuator.f_max_N, float)


BAD_GAINS = {
    "missing name": (_delete("name"), "name", "missing key"),
    "missing attitude.delta": (_delete("attitude", "delta"), "attitude.delta", "missing key"),
    "missing position.L3": (_delete("position", "L3"), "position.L3", "missing key"),
    "typo in position": (
        _rename("position", "rho_F_N", "rho_F"),
        "position.rho_F",
        r"unknown key .*did you mean 'rho_F_N'",
    ),
    "typo top level": (_rename("position_rate_hz", "position_hz"), "position_hz", "unknown key"),
    "G1 = 1.0": (_set("attitude", "G1", [1.0, 1.0, 1.0]), "attitude.G1[0]", r"must be > 1 \("),
    "G3 below 1": (_set("position", "G3", [1.1, 0.9, 1.1]), "position.G3[1]", "must be > 1"),
    "G2 = 2.0": (
        _set("attitude", "G2", [1.5, 2.0, 1.5]),
        "attitude.G2[1]",
        re.escape("must be in (1, 2) (got 2.0)"),
    ),
    "G4 = 1.0": (
        _set("position", "G4", [1.5, 1.5, 1.0]),
        "position.G4[2]",
        re.escape("must be in (1, 2) (got 1.0)"),
    ),
    "L1 = 0": (_set("attitude", "L1", [0.0, 0.0, 0.0]), "attitude.L1[0]", "must be > 0"),
    "L4 negative": (_set("position", "L4", [1.0, -1.0, 1.0]), "position.L4[1]", "must be > 0"),
    "C2 negative": (
        _set("attitude", "C2", [1.0, 1.0, -1.0]),
        "attitude.C2[2]",
        r"must be > 0 \(got -1.0\)",
    ),
    "C3 zero": (_set("position", "C3", [0, 2, 2]), "position.C3[0]", "must be > 0"),
    "rho_T zero": (_set("attitude", "rho_T_Nm", 0.0), "attitude.rho_T_Nm", "must be > 0"),
    "rho_F negative": (_set("position", "rho_F_N", -1.0), "position.rho_F_N", "must be > 0"),
    "delta zero": (_set("position", "delta", 0.0), "position.delta", "must be > 0"),
    "bool for delta": (
        _set("attitude", "delta", False),
        "attitude.delta",
        "must be a number, not a bool",
    ),
    "nan gain": (_set("attitude", "C1", [2.0, math.nan, 2.0]), "attitude.C1[1]", "must be finite"),
    "vector of 4": (
        _set("attitude", "L2", [1.0] * 4),
        "attitude.L2",
        "must be a list of exactly 3 numbers",
    ),
    "rate zero": (_set("attitude_rate_hz", 0.0), "attitude_rate_hz", "must be > 0"),
    "rates not an integer ratio": (
        _set("position_rate_hz", 300.0),
        "position_rate_hz",
        r"attitude_rate_hz / position_rate_hz must be an integer \(got 1000.0 / 300.0",
    ),
    "position faster than attitude": (
        _set("position_rate_hz", 2000.0),
        "position_rate_hz",
        "must be <= attitude_rate_hz",
    ),
    "string for a rate": (_set("position_rate_hz", "100"), "position_rate_hz", "must be a number"),
    # the caps (mavctl.model.schema): finite but absurd gains would overflow the laws
    "G1 = 1e30": (
        _set("attitude", "G1", [1.01, 1e30, 1.01]),
        "attitude.G1[1]",
        re.escape("must be <= 5 (got 1e+30)"),
    ),
    "G3 above its cap": (
        _set("position", "G3", [1.01, 1.01, 5.5]),
        "position.G3[2]",
        re.escape("must be <= 5 (got 5.5)"),
    ),
    "C4 above the gain cap": (
        _set("position", "C4", [1.0, 1e7, 1.0]),
        "position.C4[1]",
        re.escape("must be <= 1e+06 (got 10000000.0)"),
    ),
    "rho_T above the gain cap": (
        _set("attitude", "rho_T_Nm", 2e6),
        "attitude.rho_T_Nm",
        re.escape("must be <= 1e+06 (got 2000000.0)"),
    ),
    "rate above 10 kHz": (
        _set("attitude_rate_hz", 20000.0),
        "attitude_rate_hz",
        re.escape("must be <= 10000 (got 20000.0)"),
    ),
}


@pytest.mark.parametrize(("mutate", "key", "rule"), list(BAD_GAINS.values()), ids=list(BAD_GAINS))
def test_bad_gains_are_rejected(tmp_path: Path, mutate, key: str, rule: str):
    path = write_variant(tmp_path, GAINS_BASE, mutate)
    with pytest.raises(ParamsError, match=expect(key, rule)):
        load_gains(path)


def test_equal_rates_are_accepted(tmp_path: Path):
    g = load_gains(write_variant(tmp_path, GAINS_BASE, _set("position_rate_hz", 1000)))
    assert g.position_rate_hz == g.attitude_rate_hz


@pytest.mark.parametrize("loader", [load_airframe, load_gains])
def test_toml_syntax_error(tmp_path: Path, loader):
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\nmass_kg = = 0.7\n')
    with pytest.raises(ParamsError, match=r"bad\.toml: TOML syntax error: .*line 2") as info:
        loader(path)
    assert info.value.__cause__ is None and info.value.__suppress_context__


@pytest.mark.parametrize("loader", [load_airframe, load_gains])
def test_missing_file(tmp_path: Path, loader):
    with pytest.raises(ParamsError, match=r"nope\.toml: cannot read file: no such file"):
        loader(tmp_path / "nope.toml")


def test_directory_is_not_a_file(tmp_path: Path):
    with pytest.raises(ParamsError, match=r"cannot read file"):
        load_airframe(tmp_path)


def test_params_error_is_a_value_error():
    assert issubclass(ParamsError, ValueError)


# --------------------------------------------------------------------------- [sensors], [rig]

HOVER_BASE = tomllib.loads((PARAMS_DIR / "airframes" / "quanser_hover.toml").read_text())


def test_quanser_hover_declares_no_rate_sensor_and_the_rig():
    from mavctl.core.config import RateSource, RigParams

    a = airframe("quanser_hover")
    assert a.sensors.rate_source is RateSource.ATTITUDE
    assert (a.sensors.rate_filter_cutoff_hz, a.sensors.rate_filter_damping) == (20.0, 0.6)
    assert a.rig is not None
    assert a.rig.encoder_counts_per_rev == 8192 and a.rig.measurement_rate_hz == 500.0
    assert a.rig.roll_limit_rad == pytest.approx(math.radians(30.0))
    assert a.rig == RigParams()  # the file states the documented defaults


def test_sensors_and_rig_are_optional():
    from mavctl.core.config import RateSource

    a = airframe("quad_x")
    assert a.sensors.rate_source is RateSource.GYRO and a.rig is None


BAD_HOVERS = {
    "bad rate source": (
        _set("sensors", "rate_source", "imu"),
        "sensors.rate_source",
        'must be "gyro" or "attitude"',
    ),
    "zero cut-off": (
        _set("sensors", "rate_filter_cutoff_hz", 0.0),
        "sensors.rate_filter_cutoff_hz",
        r"must be > 0",
    ),
    "missing sensors key": (
        _delete("sensors", "rate_filter_damping"),
        "sensors.rate_filter_damping",
        "missing key",
    ),
    "rig typo": (
        _rename("rig", "glitch_rate_per_s", "glitch_rate"),
        "rig.glitch_rate",
        r"unknown key .*did you mean 'glitch_rate_per_s'",
    ),
    "stop at 90 deg": (
        _set("rig", "pitch_limit_deg", 90.0),
        "rig.pitch_limit_deg",
        r"must be in \(0, 90\) deg",
    ),
    "spring with three values": (
        _set("rig", "spring_stiffness_Nm_per_rad", [0.1, 0.1, 0.1]),
        "rig.spring_stiffness_Nm_per_rad",
        r"must be \[roll, pitch\]",
    ),
    "negative friction": (
        _set("rig", "friction_Nms_per_rad", [0.0, -1.0, 0.0]),
        "rig.friction_Nms_per_rad[1]",
        "must be >= 0",
    ),
    "fractional encoder": (
        _set("rig", "encoder_counts_per_rev", 8192.5),
        "rig.encoder_counts_per_rev",
        "must be an integer >= 1",
    ),
    "glitches faster than samples": (
        _set("rig", "glitch_rate_per_s", 600.0),
        "rig.glitch_rate_per_s",
        r"must be <= measurement_rate_hz",
    ),
    "rig on a speed-model airframe": (
        _set("actuator", "model", "speed"),
        "rig",
        'the emulated Quanser rig needs actuator.model = "voltage"',
    ),
}


@pytest.mark.parametrize(("mutate", "key", "rule"), list(BAD_HOVERS.values()), ids=list(BAD_HOVERS))
def test_bad_sensors_or_rig_is_rejected(tmp_path: Path, mutate, key: str, rule: str):
    path = write_variant(tmp_path, HOVER_BASE, mutate)
    with pytest.raises(ParamsError, match=expect(key, rule)):
        load_airframe(path)


def test_rate_estimator_for_follows_the_airframe(tmp_path: Path):
    from mavctl.service.rate_estimator import rate_estimator_for

    hover = airframe("quanser_hover")
    est = rate_estimator_for(hover, 1.0 / 500.0)
    assert (est.cutoff_hz, est.damping, est.sample_period_s) == (20.0, 0.6, 0.002)
    # no rate sensor: a cut-off above the control rate's Nyquist frequency is an error ...
    with pytest.raises(ParamsError, match=r"rate_filter_cutoff_hz = 20 Hz must be below half"):
        rate_estimator_for(hover, 1.0 / 30.0)
    # ... a gyro vehicle only fills in missing samples: the cut-off is capped instead
    quad = airframe("quad_x")
    assert rate_estimator_for(quad, 1.0 / 1000.0).cutoff_hz == 20.0
    assert rate_estimator_for(quad, 1.0 / 40.0).cutoff_hz == pytest.approx(10.0)
