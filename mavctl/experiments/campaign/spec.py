"""A campaign spec (TOML, with units) -> a validated CampaignSpec -> RunSpecs by index.

A campaign is the product scenarios x airframes x laws x gains x durations x seeds, in that
order; run i of the expansion is :func:`expand`'s i-th RunSpec, the same for the same spec
whatever the machine or the order in which runs are flown (the resume key). The parametric
uncertainty of a run is drawn from its seed alone (a stream of its own, UNCERTAINTY_STREAM),
so two laws flown with one seed meet the same plant, the same disturbance sequence and the
same encoder glitches: a paired comparison.

File (every key but ``name``, ``scenarios`` and ``seeds`` optional)::

    name = "paper"
    scenarios = ["attitude-step", "position-step", "flight", "hil-waypoints", "sitl-mission"]
    airframes = ["quad_x"]            # default: the scenario's (SCENARIO_DEFAULTS)
    laws = ["fntsmc", "ntsmc"]        # mavctl.core.controller.Law values
    gains = ["flight"]                # default: the scenario's
    durations_s = [10.0]              # default: the scenario's whole run
    seeds = {start = 0, count = 100}
    timeout_s = 600.0                 # per run, wall time
    task_size = 4                     # runs per Dask task (same scenario and airframe)

    [uncertainty]                     # each [lo, hi], drawn uniform per run
    mass_scale = [0.8, 1.2]           # m of the plant / nominal m [-]
    inertia_scale = [0.7, 1.3]        # J of the plant / nominal J (all axes) [-]
    motor_tau_scale = [0.5, 2.0]      # Tw of the plant / nominal Tw [-]
    rho_F_N = [0.7, 0.7]              # |Fd|_inf bound [N]
    rho_T_Nm = [0.05, 0.05]           # |Td|_inf bound [N m]
    latency_ms = [0.0, 20.0]          # one-way vehicle-link latency, sitl-mission only [ms]

The controller always keeps the nominal airframe: the uncertainty is the plant's. The
keys' table (CAMPAIGN_SPECS, the schema's ParamSpec shape) is rendered in the README by
``python -m mavctl.experiments.campaign.spec``. Any problem raises CampaignSpecError
(a ParamsError: ``mavctl campaign`` exits 2) naming the file, the key and the reason,
before anything runs.
"""

from __future__ import annotations

import itertools
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mavctl.core.controller import Law
from mavctl.experiments import hil
from mavctl.model.loader import load_airframe, load_gains, resolve_params_path
from mavctl.model.schema import ParamSpec, Rule, check_value
from mavctl.model.tomlfile import ParamsError, TomlFile

UNCERTAINTY_STREAM = 0x5EED_CA4  # the uncertainty draws' rng stream: default_rng([it, seed])
SITL_SCENARIO = "sitl-mission"


@dataclass(frozen=True)
class ScenarioDefaults:
    """A scenario's airframe, gains file, duration [s] (None: the whole path) and
    disturbance bounds rho_F [N], rho_T [N m] when the spec does not say, and the
    uncertainty keys its plant has a use for (the others stay nominal in its rows: 1.0
    for a scale, 0 for a bound or a latency)."""

    airframe: str
    gains: str
    duration_s: float | None
    rho_F_N: float
    rho_T_Nm: float
    uses: frozenset[str]


_RIGID = frozenset({"mass_scale", "inertia_scale", "motor_tau_scale"})
_RHO = frozenset({"rho_F_N", "rho_T_Nm"})
# the paper's bounds (mavctl.experiments.scenarios.PAPER_RHO_*); the HIL rig has no
# injected disturbance (its encoder glitches are its noise), the SITL square none by
# default (mavctl demo's); mavctl sim flies the airframe file as it is: a SITL run's
# uncertainty is its disturbance and its link
SCENARIO_DEFAULTS: dict[str, ScenarioDefaults] = {
    "attitude-step": ScenarioDefaults(
        "quad_x", "numerical", 10.0, 0.0, 0.05, frozenset({"inertia_scale", "rho_T_Nm"})
    ),
    "position-step": ScenarioDefaults(
        "quad_x", "numerical", 10.0, 0.7, 0.0, frozenset({"mass_scale", "rho_F_N"})
    ),
    "flight": ScenarioDefaults("quad_x", "flight", None, 0.7, 0.05, _RIGID | _RHO),
    "hil-waypoints": ScenarioDefaults("quanser_hover", "hil", None, 0.0, 0.0, _RIGID),
    SITL_SCENARIO: ScenarioDefaults(
        "quad_x", "flight", None, 0.0, 0.0, _RHO | frozenset({"latency_ms"})
    ),
}
SCENARIOS = tuple(SCENARIO_DEFAULTS)
NOMINAL = {"rho_F_N": 0.0, "rho_T_Nm": 0.0, "latency_ms": 0.0}  # unused: no disturbance


class CampaignSpecError(ParamsError):
    """A campaign spec breaks a rule; the message is "file: key: reason"."""


def _spec(key: str, type_: type, unit: str, rule: Rule, text: str, default: Any = None):
    return ParamSpec("", unit, text, type_, default, rule, "campaign", key, key)


_POS = Rule(lo=0.0, lo_open=True)
_GE0 = Rule(lo=0.0)
_ANY = Rule()
# the spec's keys, in the schema's shape (name, type, unit, range, description); list and
# range keys carry the rule of each element
CAMPAIGN_SPECS: tuple[ParamSpec, ...] = (
    _spec("name", str, "-", _ANY, "the campaign's name (the rows' campaign column)"),
    _spec("scenarios", list, "-", _ANY, "scenarios: " + ", ".join(SCENARIOS)),
    _spec("airframes", list, "-", _ANY, "airframe names or files (default: the scenario's)"),
    _spec("laws", list, "-", _ANY, "control laws (mavctl.core.controller.Law)", ["fntsmc"]),
    _spec("gains", list, "-", _ANY, "gains names or files (default: the scenario's)"),
    _spec(
        "durations_s",
        list,
        "s",
        _POS,
        "vehicle time per run (default: 10 s for the steps, the whole path for "
        "flight and HIL; sitl-mission always flies its whole square)",
    ),
    _spec("seeds.start", int, "-", _GE0, "first seed"),
    _spec("seeds.count", int, "-", Rule(lo=1), "number of seeds"),
    _spec("timeout_s", float, "s", _POS, "per-run wall-time limit", 600.0),
    _spec("task_size", int, "-", Rule(lo=1), "runs per Dask task", 1),
    _spec(
        "batch_size",
        int,
        "-",
        Rule(lo=1),
        "runs per Dask task of the batched engine's scenarios (flight: FNTSMC and NTSMC "
        "runs flown as one numpy batch; it pays off from about 64 runs)",
        64,
    ),
    _spec("uncertainty.mass_scale", list, "-", _POS, "plant m / nominal m, [lo, hi]", [1, 1]),
    _spec("uncertainty.inertia_scale", list, "-", _POS, "plant J / nominal J, [lo, hi]", [1, 1]),
    _spec("uncertainty.motor_tau_scale", list, "-", _POS, "plant Tw / nominal, [lo, hi]", [1, 1]),
    _spec(
        "uncertainty.rho_F_N",
        list,
        "N",
        _GE0,
        "|Fd|_inf bound (8), [lo, hi] (default: 0.7 N for position-step and "
        "flight, 0 for HIL and SITL)",
    ),
    _spec(
        "uncertainty.rho_T_Nm",
        list,
        "N m",
        _GE0,
        "|Td|_inf bound (3), [lo, hi] (default: 0.05 N m for attitude-step "
        "and flight, 0 for HIL and SITL)",
    ),
    _spec(
        "uncertainty.latency_ms",
        list,
        "ms",
        _GE0,
        "one-way vehicle-link latency, sitl-mission only (> 0: flown in "
        "real time through a delaying relay), [lo, hi]",
        [0, 0],
    ),
)
SPEC_BY_KEY: dict[str, ParamSpec] = {s.where: s for s in CAMPAIGN_SPECS}
_TOP_KEYS = ("name", "scenarios", "seeds")
_TOP_OPTIONAL = (
    "airframes", "laws", "gains", "durations_s", "timeout_s", "task_size", "batch_size"
)  # fmt: skip
_UNCERTAINTY = tuple(k.removeprefix("uncertainty.") for k in SPEC_BY_KEY if "uncertainty." in k)


@dataclass(frozen=True)
class CampaignSpec:
    """A validated spec. Lists hold None where the scenario's default applies; ranges are
    (lo, hi) in the key's unit, or None (the scenario's default value)."""

    name: str
    source: str
    scenarios: tuple[str, ...]
    airframes: tuple[str | None, ...]
    laws: tuple[str, ...]
    gains: tuple[str | None, ...]
    durations_s: tuple[float | None, ...]
    seeds: range
    timeout_s: float
    task_size: int
    uncertainty: dict[str, tuple[float, float] | None]
    batch_size: int = 64

    @property
    def n_runs(self) -> int:
        return (
            len(self.scenarios)
            * len(self.airframes)
            * len(self.laws)
            * len(self.gains)
            * len(self.durations_s)
            * len(self.seeds)
        )


@dataclass(frozen=True)
class RunSpec:
    """One run: everything it needs, drawn values included (plain data, picklable).

    airframe, gains: names or paths (resolve_params_path); duration_s None: the scenario's
    whole path; scales [-]; rho_F_N [N], rho_T_Nm [N m]; latency_ms [ms]; timeout_s [s].
    """

    campaign: str
    run_index: int
    scenario: str
    airframe: str
    law: str
    gains: str
    seed: int
    duration_s: float | None
    mass_scale: float
    inertia_scale: float
    motor_tau_scale: float
    rho_F_N: float
    rho_T_Nm: float
    latency_ms: float
    timeout_s: float


# --------------------------------------------------------------------------- loading


def load_campaign(path: str | Path) -> CampaignSpec:
    """Read and check a campaign file (a bare name: params/campaigns/<name>.toml)."""
    path = _resolve(path)
    f = _SpecFile(path)
    try:
        t = f.read()
    except ParamsError as exc:
        raise CampaignSpecError(str(exc)) from None
    f.keys(t, "", _TOP_KEYS, _TOP_OPTIONAL + ("uncertainty",))
    name = f.string("name", t["name"])
    scenarios = _names(f, t, "scenarios", _known_scenario)
    laws = _names(f, t, "laws", _known_law) if "laws" in t else ("fntsmc",)
    airframes = (
        _names(f, t, "airframes", _params_file("airframes")) if "airframes" in t else (None,)
    )
    gains = _names(f, t, "gains", _params_file("gains")) if "gains" in t else (None,)
    durations: tuple[float | None, ...] = (None,)
    if "durations_s" in t:
        durations = tuple(_numbers(f, "durations_s", t["durations_s"]))
    seeds = f.table("seeds", t["seeds"])
    f.keys(seeds, "seeds", ("start", "count"))
    start = _integer(f, "seeds.start", seeds["start"])
    count = _integer(f, "seeds.count", seeds["count"])
    timeout = _number(f, "timeout_s", t.get("timeout_s", SPEC_BY_KEY["timeout_s"].default))
    task_size = _integer(f, "task_size", t.get("task_size", 1))
    batch_size = _integer(f, "batch_size", t.get("batch_size", SPEC_BY_KEY["batch_size"].default))
    unc = f.table("uncertainty", t.get("uncertainty", {}))
    f.keys(unc, "uncertainty", (), _UNCERTAINTY)
    ranges = {k: _range(f, f"uncertainty.{k}", unc[k]) if k in unc else None for k in _UNCERTAINTY}
    spec = CampaignSpec(
        name, str(path), scenarios, airframes, laws, gains, durations,
        range(start, start + count), timeout, task_size, ranges, batch_size,
    )  # fmt: skip
    _check_combinations(f, spec)
    return spec


class _SpecFile(TomlFile):
    """A TomlFile whose errors are CampaignSpecError."""

    def error(self, key: str, rule: str) -> CampaignSpecError:
        return CampaignSpecError(f"{self.path}: {key}: {rule}")


def _resolve(path: str | Path) -> Path:
    given = Path(path)
    if given.is_file() or given.parent != Path("."):
        return given
    from mavctl.model.loader import PARAMS_DIR

    candidate = PARAMS_DIR / "campaigns" / f"{given.name.removesuffix('.toml')}.toml"
    return candidate if candidate.is_file() else given


def _numbers(f: TomlFile, key: str, value: Any) -> list[float]:
    if not isinstance(value, list) or not value:
        raise f.error(key, f"must be a non-empty list of numbers (got {value!r})")
    return [_number(f, key, value, i) for i in range(len(value))]


def _names(f: TomlFile, t: dict[str, Any], key: str, check) -> tuple[str, ...]:
    value = t[key]
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value:
        raise f.error(key, f"must be a non-empty list of names (got {value!r})")
    out = []
    for i, item in enumerate(value):
        name = f.string(f"{key}[{i}]", item)
        reason = check(name)
        if reason:
            raise f.error(f"{key}[{i}]", reason)
        out.append(name)
    if len(set(out)) != len(out):
        raise f.error(key, f"names repeat (got {out})")
    return tuple(out)


def _known_scenario(name: str) -> str | None:
    return (
        None if name in SCENARIOS else f"unknown scenario {name!r} (known: {', '.join(SCENARIOS)})"
    )


def _known_law(name: str) -> str | None:
    known = [law.value for law in Law]  # new laws in Law are accepted as they land
    return None if name in known else f"unknown law {name!r} (known: {', '.join(known)})"


def _params_file(kind: str):
    def check(name: str) -> str | None:
        try:
            resolve_params_path(name, kind)
        except ParamsError as exc:
            return str(exc)
        return None

    return check


def _number(f: TomlFile, key: str, value: Any, i: int | None = None) -> float:
    spec = SPEC_BY_KEY[key]
    if i is not None:
        key, value = f"{key}[{i}]", value[i]
    reason = check_value(spec, value)
    if reason:
        raise f.error(key, reason)
    return float(value)


def _integer(f: TomlFile, key: str, value: Any) -> int:
    x = f.integer(key, value)
    reason = SPEC_BY_KEY[key].rule.check(x)
    if reason:
        raise f.error(key, reason)
    return x


def _range(f: TomlFile, key: str, value: Any) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise f.error(key, f"must be a range [lo, hi] of 2 numbers (got {value!r})")
    lo, hi = (_number(f, key, value, i) for i in range(2))
    if lo > hi:
        raise f.error(key, f"bad range: lo must be <= hi (got [{lo:g}, {hi:g}])")
    return (lo, hi)


def _check_combinations(f: TomlFile, spec: CampaignSpec) -> None:
    """Every (scenario, airframe, gains) loads, and a HIL airframe is a rig (voltage)."""
    for scenario in spec.scenarios:
        d = SCENARIO_DEFAULTS[scenario]
        for i, name in enumerate(spec.airframes):
            key = "airframes" if name is None else f"airframes[{i}]"
            try:
                airframe = load_airframe(resolve_params_path(name or d.airframe, "airframes"))
            except ParamsError as exc:
                raise f.error(key, str(exc)) from None
            if scenario == "hil-waypoints":
                try:
                    hil.require_rig_airframe(airframe)
                except ValueError as exc:
                    raise f.error(key, f"scenario hil-waypoints: {exc}") from None
        for i, name in enumerate(spec.gains):
            try:
                load_gains(resolve_params_path(name or d.gains, "gains"))
            except ParamsError as exc:
                raise f.error("gains" if name is None else f"gains[{i}]", str(exc)) from None


# --------------------------------------------------------------------------- expansion


def draw(rng: np.random.Generator, r: tuple[float, float] | None, default: float) -> float:
    """A uniform draw in [lo, hi] (one rng draw even when lo == hi, so adding a range to
    a spec does not shift the others' draws); the default without a range."""
    x = rng.uniform(0.0, 1.0)
    return default if r is None else r[0] + x * (r[1] - r[0])


def expand(spec: CampaignSpec) -> list[RunSpec]:
    """Every run of the campaign, run_index = position in the product (module doc)."""
    out = []
    product = itertools.product(
        spec.scenarios, spec.airframes, spec.laws, spec.gains, spec.durations_s, spec.seeds
    )
    u = spec.uncertainty
    for i, (scenario, airframe, law, gains, duration, seed) in enumerate(product):
        d = SCENARIO_DEFAULTS[scenario]
        rng = np.random.default_rng([UNCERTAINTY_STREAM, seed])
        defaults = {k: NOMINAL.get(k, 1.0) for k in _UNCERTAINTY}
        defaults.update(rho_F_N=d.rho_F_N, rho_T_Nm=d.rho_T_Nm)
        drawn = {}
        for key in _UNCERTAINTY:  # one draw per key, in a fixed order, used or not
            x = draw(rng, u[key], defaults[key])
            drawn[key] = x if key in d.uses else NOMINAL.get(key, 1.0)
        out.append(
            RunSpec(
                campaign=spec.name,
                run_index=i,
                scenario=scenario,
                airframe=airframe or d.airframe,
                law=law,
                gains=gains or d.gains,
                seed=seed,
                duration_s=duration if duration is not None else d.duration_s,
                timeout_s=spec.timeout_s,
                **drawn,
            )
        )
    return out


# --------------------------------------------------------------------------- README table


def _range_text(spec: ParamSpec) -> str:
    return "" if spec.rule == _ANY else spec.rule.text


def markdown_table() -> str:
    """The README's table of the spec keys."""
    lines = ["| key | type | unit | range | default | description |", "|---|---|---|---|---|---|"]
    for s in CAMPAIGN_SPECS:
        kind = s.type.__name__
        if s.where.startswith("uncertainty."):
            kind = "[lo, hi]"
        elif s.type is list:
            kind = "list"
        default = "" if s.default is None else f"`{s.default}`"
        cells = (f"`{s.where}`", kind, s.unit, _range_text(s), default, s.description)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(markdown_table())
