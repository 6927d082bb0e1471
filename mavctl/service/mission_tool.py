"""`mavctl mission upload|download|clear`: plan files to and from a vehicle, as a GCS.

The runner of mavctl.link.mission_client with mavctl.link.plan_files: it owns the file I/O,
the clock and the connection. It listens where a ground station would (`--gcs`, default
udpin:127.0.0.1:14550, where `mavctl run` sends its GCS link by default), waits for the
vehicle's HEARTBEAT, then transfers each plan type in turn.

upload FILE     FILE, or a name in params/missions (demo_square, hil_path, fenced_square).
                .plan: the mission, the geofence and the rally points, all three (an empty
                one clears the vehicle's, as QGroundControl's upload does). QGC WPL 110:
                only the types the file has items of. A bad file is refused before anything
                is sent (exit 2, the file, item and reason).
download FILE   .plan (by its suffix; anything else is QGC WPL 110): every type for a
                .plan, the mission for WPL unless --type says another one. The planned
                home is the vehicle's HOME_POSITION.
clear           every type, or --type.
Exit 0 done; 1 the vehicle refused or did not answer (its MAV_MISSION_RESULT and texts);
2 a bad file or option.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from mavctl.link.dialect import mavlink, open_link
from mavctl.link.mission_client import MissionClient, MissionTransferError, Target, wait_vehicle
from mavctl.link.plan_files import (
    FENCE,
    MISSION,
    RALLY,
    TYPE_NAMES,
    Plan,
    PlanFileError,
    format_plan,
    format_wpl,
    parse_plan_file,
)
from mavctl.model.loader import ParamsError, resolve_params_path

DEFAULT_GCS_URL = "udpin:127.0.0.1:14550"
GCS_SYSID = 255  # QGroundControl's and MAVProxy's
HEARTBEAT_WAIT_S = 10.0
HOME_WAIT_S = 1.5
TYPES = {
    "mission": (MISSION,),
    "fence": (FENCE,),
    "rally": (RALLY,),
    "all": (MISSION, FENCE, RALLY),
}


def _say(text: str) -> None:
    print(f"mavctl mission: {text}", file=sys.stderr, flush=True)


def _types(action: str, path: str | None, plan: Plan | None, option: str | None) -> tuple:
    """Which plan types an action moves (the --type option, else by the file)."""
    if option is not None:
        return TYPES[option]
    is_plan = path is not None and Path(path).suffix == ".plan"
    if action == "upload" and plan is not None and not is_plan:
        return tuple(t for t in TYPES["all"] if plan.items(t)) or (MISSION,)
    if action == "download" and not is_plan:
        return (MISSION,)
    return TYPES["all"]


def _home(conn, target: Target) -> tuple[float, float, float] | None:
    """The vehicle's HOME_POSITION (REQUEST_MESSAGE), or None."""
    conn.mav.command_long_send(
        target.system, target.component, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
        mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip
    m = conn.recv_match(type="HOME_POSITION", blocking=True, timeout=HOME_WAIT_S)
    return None if m is None else (m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)


# the AUTOPILOT_VERSION capability a plan type needs (QGroundControl sends a fence or
# rally plan only to a vehicle that has it)
CAPABILITY = {
    FENCE: mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
    RALLY: mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
}


def _capabilities(conn, target: Target) -> int | None:
    """The vehicle's AUTOPILOT_VERSION capabilities (REQUEST_MESSAGE), or None."""
    conn.mav.command_long_send(
        target.system, target.component, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
        mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip
    m = conn.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=HOME_WAIT_S)
    return None if m is None else m.capabilities


def _supported(types: tuple, capabilities: int | None, plan: Plan | None) -> tuple:
    """The types the vehicle takes; a non-empty plan of one it lacks is an error."""
    if capabilities is None:
        return types  # not told: try them all
    kept = []
    for t in types:
        if t in CAPABILITY and not capabilities & CAPABILITY[t]:
            if plan is not None and plan.items(t):
                raise MissionTransferError(
                    f"{TYPE_NAMES[t]}: the vehicle does not support it (AUTOPILOT_VERSION "
                    f"has no MISSION_{TYPE_NAMES[t].upper()} capability)"
                )
            _say(f"skipped the {TYPE_NAMES[t]}: the vehicle does not support it")
            continue
        kept.append(t)
    return tuple(kept)


def run(action: str, path: str | None, gcs_url: str, type_option: str | None) -> int:
    plan = None
    if action == "upload":
        if path is None:
            _say("upload: a FILE is needed")
            return 2
        if not Path(path).is_file():  # a bare name: a plan of params/missions
            try:
                path = str(resolve_params_path(path, "missions"))
            except ParamsError as exc:
                _say(str(exc))
                return 2
        try:
            text = Path(path).read_text()
        except (OSError, UnicodeDecodeError) as exc:
            _say(f"{path}: cannot read: {exc}")
            return 2
        try:
            plan = parse_plan_file(text, path)
        except PlanFileError as exc:
            _say(f"refused, nothing sent: {exc}")
            return 2
    if action == "download" and path is None:
        _say("download: a FILE is needed")
        return 2
    types = _types(action, path, plan, type_option)
    conn = open_link(gcs_url, GCS_SYSID, mavlink.MAV_COMP_ID_MISSIONPLANNER)
    try:
        return _transfer(conn, action, path, plan, types, gcs_url)
    except MissionTransferError as exc:
        _say(str(exc))
        return 1
    finally:
        conn.close()


def _transfer(conn, action, path, plan, types, gcs_url) -> int:
    clock = time.monotonic
    _say(f"waiting for the vehicle on {gcs_url}")
    target = wait_vehicle(conn, HEARTBEAT_WAIT_S, clock)
    types = _supported(types, _capabilities(conn, target), plan)
    client = MissionClient(conn, target, clock)
    if action == "upload":
        for t in types:
            client.upload(t, plan.items(t))
            _say(f"uploaded {len(plan.items(t))} {TYPE_NAMES[t]} items")
        return 0
    if action == "clear":
        for t in types:
            client.clear(t)
            _say(f"cleared the {TYPE_NAMES[t]}")
        return 0
    got = {t: tuple(client.download(t)) for t in types}
    home = _home(conn, target)
    dest = Path(path)
    if dest.suffix == ".plan":
        text = format_plan(Plan(got.get(MISSION, ()), got.get(FENCE, ()), got.get(RALLY, ()), home))
    else:
        (kind,) = types if len(types) == 1 else (MISSION,)
        text = format_wpl(got[kind], home)
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(text)
    counts = ", ".join(f"{len(v)} {TYPE_NAMES[t]}" for t, v in got.items())
    _say(f"downloaded {counts} items to {dest}")
    return 0
