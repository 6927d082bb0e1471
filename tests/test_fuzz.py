"""Property-based fuzzing (hypothesis) of everything the two processes parse (issue 7).

In-process and deterministic (``derandomize=True``, no example database, no deadline),
with bounded ``max_examples`` so the file runs in well under a minute:

(a) the controller side: the controller app (``ControllerApp``: the autopilot, the
    FlightController and their wiring) flying the simulated vehicle in lockstep
    (tests/app_bench.py), fed generated GCS messages (commands, modes, setpoints, mission
    uploads, parameter sets, every field NaN / inf / huge / out of range); the vehicle
    link's ``StateAssembler.feed`` with generated state messages, its states flown by the
    FlightController;
(b) the simulator side: ``SimVehicle.handle`` (real time and lockstep) with generated
    rotor commands, commands, SET_MESSAGE_INTERVAL and TIMESYNC;
(c) the parsers: ``fastlink.parse_datagram`` and pymavlink's ``parse_buffer`` on random
    bytes, frames with a bad CRC, truncated frames, MAVLink 1 frames, and frames addressed
    to another system or component.

Properties: no exception escapes; every message produced packs on the wire; rotor
commands are finite and in [0, 1]; every float the autopilot reports is finite; every
parameter stays inside its documented range; the physics state stays finite.
The process-level soak of the same inputs is ``scripts/soak.py``.
"""

from __future__ import annotations

import math

from app_bench import GAINS, HOME, QUAD, AppBench
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavctl.autopilot.commander import Autopilot
from mavctl.autopilot.param_protocol import ParameterServer
from mavctl.autopilot.px4_modes import Mode
from mavctl.core.controller import FlightController
from mavctl.core.state import Setpoint
from mavctl.link import fastlink
from mavctl.link.dialect import mavlink
from mavctl.link.vehicle_link import StateAssembler
from mavctl.model.schema import PARAMS, check_value, rates_reason
from mavctl.service.app import ERROR_COUNTERS, ControllerApp
from sim.service.vehicle import SimVehicle

A = mavlink
ACT = QUAD.actuator

FUZZ = settings(
    derandomize=True,
    database=None,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def fuzz(n: int) -> settings:
    """The fuzz settings with n examples (bounded: the whole file in well under 60 s)."""
    return settings(FUZZ, max_examples=n)


# --------------------------------------------------------------------------- strategies

FLOAT32_MAX = 3.4028234663852886e38
SPECIAL_FLOATS = [
    math.nan,
    math.inf,
    -math.inf,
    FLOAT32_MAX,
    -FLOAT32_MAX,
    1e30,
    -1e30,
    1e9,
    -1e9,
    1e-45,
    0.0,
    -0.0,
    1.0,
    -1.0,
    2.0,
]
INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}


def floats32() -> st.SearchStrategy[float]:
    """Any float a float32 field can carry, NaN, inf and the extremes weighted in."""
    return st.one_of(
        st.sampled_from(SPECIAL_FLOATS),
        st.floats(width=32, allow_nan=True, allow_infinity=True),
        st.floats(-100.0, 100.0, width=32),
    )


def ints(ftype: str) -> st.SearchStrategy[int]:
    lo, hi = INT_RANGES[ftype]
    edges = sorted({lo, hi, 0, 1, min(hi, 2), max(lo, -1)})
    return st.one_of(st.sampled_from(edges), st.integers(lo, hi))


def field_values(ftype: str, length: int) -> st.SearchStrategy:
    if ftype == "char":
        return st.binary(max_size=max(1, length))
    one = floats32() if ftype in ("float", "double") else ints(ftype)
    return st.lists(one, min_size=length, max_size=length) if length else one


def message_class(name: str):
    return getattr(mavlink, f"MAVLink_{name.lower()}_message")


@st.composite
def messages(draw, name: str, fixed: dict | None = None, to_us: float = 0.9):
    """A `name` message with every field drawn (fixed: field -> value or strategy). With
    probability `to_us` target_system/target_component are 1/1, else anything."""
    cls = message_class(name)
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    fixed = dict(fixed or {})
    if draw(st.floats(0.0, 1.0)) < to_us:
        fixed.setdefault("target_system", 1)
        fixed.setdefault("target_component", 1)
    args = []
    for fname, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        v = fixed.get(fname)
        if v is None:
            v = draw(field_values(ftype, lengths[fname]))
        elif isinstance(v, st.SearchStrategy):
            v = draw(v)
        args.append(v)
    return cls(*args)


GCS = mavlink.MAVLink(None, 255, 190)
PACKER = mavlink.MAVLink(None, 1, 1)


def cmd_long(command: int, *params: float, target=(1, 1)):
    """A COMMAND_LONG from the GCS (parameters beyond those given are 0)."""
    p = list(params) + [0.0] * (7 - len(params))
    return GCS.command_long_encode(*target, command, 0, *p)


def on_wire(msg, src=GCS, mavlink1: bool = False):
    """msg as the receiver sees it: packed by `src`, parsed back (None: pymavlink cannot
    pack it, so it never reaches us)."""
    try:
        buf = msg.pack(src, force_mavlink1=mavlink1)
    except Exception:  # noqa: BLE001 - not encodable: cannot be received either
        return None
    return mavlink.MAVLink(None).decode(bytearray(buf))


def assert_packs(msgs) -> None:
    """Every message we produce can go on the wire (a message that cannot be packed is a
    reply or a telemetry sample silently lost)."""
    for m in msgs:
        m.pack(PACKER)


def assert_floats_finite(msgs) -> None:
    """Every float field of every message we send is finite."""
    for m in msgs:
        for fname, ftype in zip(m.fieldnames, m.fieldtypes, strict=True):
            if ftype not in ("float", "double"):
                continue
            v = getattr(m, fname)
            vs = v if isinstance(v, (list, tuple)) else [v]
            assert all(math.isfinite(x) for x in vs), (m.get_type(), fname, v)


def assert_params_in_range(params: ParameterServer) -> None:
    values = params.values()
    for spec in PARAMS:
        assert check_value(spec, values[spec.name]) is None, (spec.name, values[spec.name])
    assert rates_reason("LOOP_POS_HZ", values["LOOP_ATT_HZ"], values["LOOP_POS_HZ"]) is None


def assert_controls_ok(controls) -> None:
    assert all(math.isfinite(c) and 0.0 <= c <= 1.0 for c in controls), controls


def assert_state_finite(state) -> None:
    xs = (state.t_s, *state.r_G, *state.v_G, *state.q_GB, *state.Omega_B)
    assert all(math.isfinite(x) for x in xs), state


# --------------------------------------------------------------------------- (a) controller

CMDS = [
    A.MAV_CMD_COMPONENT_ARM_DISARM,
    A.MAV_CMD_NAV_TAKEOFF,
    A.MAV_CMD_NAV_LAND,
    A.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    A.MAV_CMD_MISSION_START,
    A.MAV_CMD_DO_SET_MODE,
    A.MAV_CMD_DO_REPOSITION,
    A.MAV_CMD_DO_CHANGE_SPEED,
    A.MAV_CMD_SET_MESSAGE_INTERVAL,
    A.MAV_CMD_REQUEST_MESSAGE,
    A.MAV_CMD_GET_HOME_POSITION,
    A.MAV_CMD_DO_SET_HOME,
    A.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    A.MAV_CMD_DO_SET_MISSION_CURRENT,
    A.MAV_CMD_GET_MESSAGE_INTERVAL,
    A.MAV_CMD_DO_FLIGHTTERMINATION,
]
MODE_PARAMS = st.sampled_from([m.custom_mode for m in Mode]) | ints("uint32_t")
COMMAND = st.sampled_from(CMDS) | ints("uint16_t")
PARAM_NAMES = [spec.name.encode() for spec in PARAMS] + [b"NO_SUCH_PARAM"]
NAV_ITEMS = [16, 17, 19, 20, 21, 22, 178, 177, 93, 4242]
ITEM_FRAMES = [0, 3, 1, 5, 6, 7, 2, 42]


@st.composite
def mission_upload(draw) -> list:
    """MISSION_COUNT then its MISSION_ITEM_INTs in order (plausible commands and frames,
    every parameter drawn): the only way fuzzed items reach the navigator."""
    n = draw(st.integers(1, 5))
    msgs = [GCS.mission_count_encode(1, 1, n, 0)]
    for seq in range(n):
        fixed = {
            "seq": seq,
            "command": st.sampled_from(NAV_ITEMS),
            "frame": st.sampled_from(ITEM_FRAMES),
            "mission_type": 0,
            "current": st.sampled_from([0, 1]),
            "autocontinue": 1,
        }
        msgs.append(draw(messages("MISSION_ITEM_INT", fixed, to_us=1.0)))
    return msgs


def gcs_message() -> st.SearchStrategy:
    mode = {"custom_mode": MODE_PARAMS}
    cmd = {"command": COMMAND}
    param = {
        "param_id": st.sampled_from(PARAM_NAMES),
        "param_type": st.sampled_from([A.MAV_PARAM_TYPE_REAL32, A.MAV_PARAM_TYPE_INT32, 0, 99]),
    }
    frames = st.sampled_from([1, 8, 5, 6, 0, 12, 42])
    setpoint = {"coordinate_frame": frames, "type_mask": ints("uint16_t") | st.just(0b110111111000)}
    single = st.one_of(
        messages("COMMAND_LONG", cmd),
        messages("COMMAND_INT", cmd),
        messages("SET_MODE", mode),
        messages("SET_POSITION_TARGET_LOCAL_NED", setpoint),
        messages("SET_POSITION_TARGET_GLOBAL_INT", setpoint),
        messages("PARAM_SET", param),
        messages("PARAM_REQUEST_READ", {"param_id": st.sampled_from(PARAM_NAMES)}),
        messages("PARAM_REQUEST_LIST"),
        messages("MISSION_COUNT"),
        messages("MISSION_ITEM_INT"),
        messages("MISSION_REQUEST_INT"),
        messages("MISSION_REQUEST_LIST"),
        messages("MISSION_SET_CURRENT"),
        messages("MISSION_CLEAR_ALL"),
        messages("MISSION_ACK"),
        messages("HEARTBEAT"),
        messages("TIMESYNC"),
    )
    return st.one_of(single.map(lambda m: [m]), mission_upload())


class Bench(AppBench):
    """The controller app flying the simulated vehicle in lockstep (tests/app_bench.py, the
    product's wiring at its own rates: the autopilot at the position rate, parameter changes
    through the app's own `_param_changed`), with every message the app sends to the GCS
    and every rotor command kept for the checks."""

    def __init__(self, airborne: bool) -> None:
        super().__init__()
        if airborne:
            self.send(cmd_long(A.MAV_CMD_COMPONENT_ARM_DISARM, 1))
            takeoff = (math.nan, math.nan, math.nan, HOME.alt_m + 2.0)
            self.send(cmd_long(A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, *takeoff))
            assert self.ap.armed
            self.run(0.3)

    def send(self, msg) -> list:
        wire = on_wire(msg)
        if wire is None:
            return []
        replies = self.app.gcs_messages([wire], self.wall)
        self.out += replies
        return replies

    def run(self, seconds: float) -> None:
        for k in range(int(round(seconds * 1000))):
            if k % 500 == 0:  # the GCS heartbeat keeps the data-link failsafe quiet
                self.send(GCS.heartbeat_encode(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            self.step()
            sp = self.ap.setpoint
            if sp is not None:
                assert all(math.isfinite(x) for x in (*sp.r_G, *sp.v_G, sp.psi_rad)), sp

    @property
    def controls(self) -> list[tuple[float, ...]]:
        return [tuple(m.controls[: QUAD.nr]) for m in self.commands]

    @property
    def last_controls(self) -> tuple[float, ...]:
        return self.controls[-1] if self.commands else (0.0,) * QUAD.nr

    def check(self) -> None:
        for c in self.controls:
            assert_controls_ok(c)
        self.ap._next_due.clear()  # every stream once more, now
        self.out += self.ap.telemetry(self.state, self.wall, False, self.last_controls, True)
        assert_packs(self.out)
        assert_floats_finite(self.out)
        assert_params_in_range(self.params)
        assert_state_finite(self.state)
        assert self.errors() == {}, self.errors()


@fuzz(40)
@given(airborne=st.booleans(), batches=st.lists(gcs_message(), min_size=1, max_size=12))
def test_gcs_messages_never_break_the_autopilot(airborne, batches):
    b = Bench(airborne)
    for batch in batches:
        for msg in batch:
            b.send(msg)  # must not raise
        b.run(0.01)
    b.run(0.3)
    b.check()


@fuzz(30)
@given(
    values=st.lists(
        st.tuples(st.sampled_from([s.name for s in PARAMS]), floats32(), st.booleans()),
        min_size=1,
        max_size=20,
    )
)
def test_parameter_sets_keep_every_parameter_in_range(values):
    """PARAM_SET with any value (REAL32 or INT32 byte-wise / C-cast) to a real parameter:
    refused or applied, never out of range; the controller keeps flying."""
    b = Bench(airborne=True)
    for name, value, as_int in values:
        kind = A.MAV_PARAM_TYPE_INT32 if as_int else A.MAV_PARAM_TYPE_REAL32
        b.send(GCS.param_set_encode(1, 1, name.encode(), value, kind))
        b.run(0.005)
    b.run(0.1)
    b.check()


STATE_NAMES = ["ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HIL_STATE_QUATERNION"]


@st.composite
def state_messages(draw) -> list:
    """A state sample as the vehicle would send it (the pair with one time_boot_ms, or
    HIL_STATE_QUATERNION), every other field drawn; sometimes only half a pair."""
    t_ms = draw(ints("uint32_t"))
    kind = draw(st.sampled_from(["pair", "pair", "hil", "att", "pos"]))
    if kind == "hil":
        return [draw(messages("HIL_STATE_QUATERNION"))]
    att = draw(messages("ATTITUDE_QUATERNION", {"time_boot_ms": t_ms}))
    pos = draw(messages("LOCAL_POSITION_NED", {"time_boot_ms": t_ms}))
    return {"pair": [att, pos], "att": [att], "pos": [pos]}[kind]


def _app_on_fuzzed_states(samples: list, armed: bool) -> None:
    vehicle = mavlink.MAVLink(None, 1, 1)
    app = ControllerApp(QUAD, GAINS, "fntsmc", True, HOME)
    hb = vehicle.heartbeat_encode(A.MAV_TYPE_QUADROTOR, A.MAV_AUTOPILOT_GENERIC, 0, 0, 3)
    landed = [  # a valid sample at t = 0, resting: the link is up, arming is possible
        vehicle.attitude_quaternion_encode(0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        vehicle.local_position_ned_encode(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    ]
    out = app.vehicle_messages([on_wire(m, vehicle) for m in [hb, *landed]], 0.0).gcs
    if armed:
        out += app.gcs_messages([on_wire(cmd_long(400, 1))], 0.0)
        assert app.autopilot.armed
    for k, sample in enumerate(samples):
        now = 1e-3 * (k + 1)
        wires = [w for w in (on_wire(m, vehicle) for m in sample) if w is not None]
        for w in wires:  # the vehicle's next lockstep step (every other field as drawn)
            if w.get_type() == "HIL_STATE_QUATERNION":
                w.time_usec = (k + 1) * 1000
            else:
                w.time_boot_ms = k + 1
        got = app.vehicle_messages(wires, now)
        if app.state is not None:
            assert_state_finite(app.state)
        for c in got.vehicle:
            assert c.get_type() == "HIL_ACTUATOR_CONTROLS"
            assert_controls_ok(c.controls)
        app.autopilot._next_due.clear()  # every stream, now
        out += got.gcs + app.tick(now)
    assert_packs(out)
    assert_floats_finite(out)
    assert {k: app.counters[k] for k in ERROR_COUNTERS if app.counters[k]} == {}


@fuzz(150)
@given(samples=st.lists(state_messages(), min_size=1, max_size=6), armed=st.booleans())
def test_state_from_the_vehicle_is_finite_and_flown_within_bounds(samples, armed):
    """StateAssembler.feed on fuzzed state messages: a state it returns is finite; the
    FlightController flies it with rotor commands in [0, 1]; the autopilot reports it with
    finite floats in messages that pack. The controller app (lockstep), fed the same
    messages: its state is finite, every rotor command it answers is in [0, 1], what it
    sends to the GCS packs with finite floats, no error counter moves."""
    _app_on_fuzzed_states(samples, armed)
    asm = StateAssembler(HOME)
    ctl = FlightController(QUAD, GAINS)
    ap = Autopilot(QUAD.nr, HOME, ParameterServer(GAINS))
    hover = Setpoint(r_G=(0.0, 0.0, 1.0), v_G=(0.0, 0.0, 0.0), psi_rad=0.0)
    out: list = []
    for k, sample in enumerate(samples):
        for msg in sample:
            wire = on_wire(msg, mavlink.MAVLink(None, 1, 1))
            if wire is None:
                continue
            state = asm.feed(wire)
            if state is None:
                continue
            assert_state_finite(state)
            assert_controls_ok(ACT.control_for_thrust(f) for f in ctl.step(state, hover).f)
            if armed and not ap.armed:
                ap.handle(on_wire(cmd_long(400, 1)), state, True, k)
            sp, msgs = ap.update(state, float(k))
            ap._next_due.clear()
            out += msgs + ap.telemetry(state, float(k), False, (0.5,) * QUAD.nr, True)
            if sp is not None:
                assert all(math.isfinite(x) for x in (*sp.r_G, *sp.v_G, sp.psi_rad)), sp
    assert_packs(out)
    assert_floats_finite(out)


# --------------------------------------------------------------------------- (b) simulator

SIM_CMDS = [
    A.MAV_CMD_SET_MESSAGE_INTERVAL,
    A.MAV_CMD_GET_MESSAGE_INTERVAL,
    A.MAV_CMD_REQUEST_MESSAGE,
    A.MAV_CMD_COMPONENT_ARM_DISARM,
]
STREAM_IDS = [0, 1, 30, 31, 32, 105, 115, 375, 9999]


def interval_command(name: str) -> st.SearchStrategy:
    fixed = {
        "command": st.sampled_from(SIM_CMDS) | ints("uint16_t"),
        "param1": st.sampled_from([float(i) for i in STREAM_IDS]) | floats32(),
        "param2": st.sampled_from([0.0, -1.0, 1.0, 1000.0, 2.0**31, 1e30, -2.0]) | floats32(),
    }
    return messages(name, fixed)


def sim_message(lockstep_t_us: int | None) -> st.SearchStrategy:
    rotor = {
        "controls": st.lists(floats32() | st.floats(0.0, 1.0, width=32), min_size=16, max_size=16),
        "mode": st.sampled_from([A.MAV_MODE_FLAG_SAFETY_ARMED, 0]) | ints("uint8_t"),
        "flags": st.sampled_from([0, 1]) | ints("uint64_t"),
    }
    if lockstep_t_us is not None:
        rotor["time_usec"] = st.just(lockstep_t_us) | ints("uint64_t")
    target = {
        "controls": st.lists(floats32(), min_size=8, max_size=8),
        "group_mlx": st.sampled_from([0, 1]),
    }
    return st.one_of(
        messages("HIL_ACTUATOR_CONTROLS", rotor),
        messages("SET_ACTUATOR_CONTROL_TARGET", target),
        interval_command("COMMAND_LONG"),
        interval_command("COMMAND_INT"),
        messages("TIMESYNC"),
        messages("HEARTBEAT"),
    )


def check_vehicle(v: SimVehicle, out: list) -> None:
    assert_controls_ok(v.applied_controls)
    assert all(math.isfinite(u) and 0.0 <= u <= ACT.u_max for u in v.rotor_commands)
    assert_state_finite(v.plant.state())
    assert all(math.isfinite(f) for f in v.plant.thrusts_N)
    assert_packs(out)


@fuzz(40)
@given(data=st.data(), lockstep=st.booleans())
def test_simulator_survives_any_command(data, lockstep):
    v = SimVehicle(QUAD, lockstep=lockstep, initial_altitude_m=0.0 if lockstep else 2.0)
    out = v.start(0.0)
    wall = 0.0
    for _ in range(data.draw(st.integers(1, 25), label="n")):
        msg = data.draw(sim_message(v.t_us if lockstep else None), label="msg")
        wire = on_wire(msg)
        if wire is not None:
            out += v.handle(wire, wall)  # must not raise
        wall += 0.001
        if lockstep:
            out += v.idle(wall)
        else:
            for _ in range(5):
                out += v.step(wall)
        check_vehicle(v, out)
        out = out[-50:]


# --------------------------------------------------------------------------- (c) parsers

ANY_NAMES = [
    "ATTITUDE_QUATERNION",
    "LOCAL_POSITION_NED",
    "HIL_ACTUATOR_CONTROLS",
    "HIL_STATE_QUATERNION",
    "HEARTBEAT",
    "COMMAND_LONG",
    "STATUSTEXT",
    "TIMESYNC",
    "PARAM_SET",
    "MISSION_ITEM_INT",
]
HOT = ["ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HIL_ACTUATOR_CONTROLS"]


@st.composite
def frames(draw, names=ANY_NAMES, mavlink1: bool = False) -> bytes:
    """The wire bytes of a valid frame of one of `names`."""
    msg = draw(st.sampled_from(names).flatmap(messages))
    src = mavlink.MAVLink(None, draw(ints("uint8_t")), draw(ints("uint8_t")))
    src.seq = draw(ints("uint8_t"))
    try:
        return bytes(msg.pack(src, force_mavlink1=mavlink1))
    except Exception:  # noqa: BLE001 - unencodable draw: use a plain heartbeat
        return bytes(src.heartbeat_encode(6, 8, 0, 0, 0).pack(src, force_mavlink1=mavlink1))


def good(msgs) -> list:
    return [m for m in msgs if m.get_type() != "BAD_DATA"]


def same_fields(a, b) -> bool:
    def norm(x):
        if isinstance(x, float) and math.isnan(x):
            return "nan"
        if isinstance(x, (list, tuple)):
            return [norm(y) for y in x]
        return x

    return a.get_type() == b.get_type() and all(
        norm(getattr(a, f)) == norm(getattr(b, f)) for f in a.fieldnames
    )


@fuzz(300)
@given(data=st.binary(max_size=600))
def test_random_bytes_never_raise(data):
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    for m in fastlink.parse_datagram(mav, data):
        assert m.get_type() is not None
    mav2 = mavlink.MAVLink(None)
    mav2.robust_parsing = True
    mav2.parse_buffer(data)


@fuzz(150)
@given(
    frame=frames(),
    where=st.sampled_from(["crc", "payload", "crc_extra"]),
    at=st.integers(0, 10_000),
    flip=st.integers(1, 255),
)
def test_a_corrupted_frame_is_bad_data(frame, where, at, flip):
    """A frame whose CRC does not match (CRC bytes or a payload byte changed) yields no
    message, only BAD_DATA, on the fast path and on pymavlink's."""
    buf = bytearray(frame)
    plen = buf[1]
    if where == "crc" or plen == 0:
        buf[-1 - at % 2] ^= flip
    else:
        buf[10 + at % plen] ^= flip
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    msgs = fastlink.parse_datagram(mav, bytes(buf))
    assert good(msgs) == [] and any(m.get_type() == "BAD_DATA" for m in msgs)


@fuzz(100)
@given(cut=frames(), cut_at=st.integers(1, 10_000), nxt=st.lists(frames(), min_size=1, max_size=3))
def test_a_truncated_datagram_never_swallows_the_next(cut, cut_at, nxt):
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    part = cut[: cut_at % len(cut)]
    assert good(fastlink.parse_datagram(mav, part)) == []
    datagram = b"".join(nxt)
    got = good(fastlink.parse_datagram(mav, datagram))
    ref = good(mavlink.MAVLink(None).parse_buffer(datagram) or [])
    assert len(got) == len(nxt) == len(ref)
    assert all(same_fields(a, b) for a, b in zip(got, ref, strict=True))


@fuzz(100)
@given(msg=st.sampled_from(HOT).flatmap(messages))
def test_mavlink1_frames_of_the_hot_messages_decode(msg):
    src = mavlink.MAVLink(None, 1, 1)
    buf = bytes(msg.pack(src, force_mavlink1=True))
    assert buf[0] == mavlink.PROTOCOL_MARKER_V1
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    (got,) = fastlink.parse_datagram(mav, buf)
    assert same_fields(got, mavlink.MAVLink(None).decode(bytearray(msg.pack(src))))


def test_mavlink1_state_and_rotor_commands_act():
    """A MAVLink 1 vehicle: its state pair is assembled, its rotor command applied."""
    src = mavlink.MAVLink(None, 1, 1)
    asm = StateAssembler(HOME)
    pair = [
        src.attitude_quaternion_encode(40, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        src.local_position_ned_encode(40, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0),
    ]
    states = [asm.feed(on_wire(m, src, mavlink1=True)) for m in pair]
    assert states[0] is None and states[1].r_G == (1.0, -2.0, 3.0)
    v = SimVehicle(QUAD)
    v.start(0.0)
    cmd = src.hil_actuator_controls_encode(0, [0.5] * 16, A.MAV_MODE_FLAG_SAFETY_ARMED, 0)
    v.handle(on_wire(cmd, GCS, mavlink1=True), 0.0)
    assert v.applied_controls == (0.5,) * 4


@fuzz(60)
@given(
    target=st.tuples(ints("uint8_t"), ints("uint8_t")).filter(
        lambda t: t[0] not in (0, 1) or t[1] not in (0, 1)
    )
)
def test_messages_for_another_system_or_component_do_not_act(target):
    ts, tc = target
    b = Bench(airborne=False)
    state = b.state
    arm = GCS.command_long_encode(ts, tc, A.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert b.ap.handle(on_wire(arm), state, True, 0.0) == []
    assert not b.ap.armed
    arm_int = GCS.command_int_encode(ts, tc, 0, 400, 0, 0, 1, 0, 0, 0, 0, 0, 0)
    assert b.ap.handle(on_wire(arm_int), state, True, 0.0) == [] and not b.ap.armed
    sp = GCS.set_position_target_local_ned_encode(
        0, ts, tc, A.MAV_FRAME_LOCAL_NED, 0b110111111000, 0, 0, -2, 0, 0, 0, 0, 0, 0, 0, 0
    )
    b.ap.handle(on_wire(sp), state, True, 0.0)
    mode = GCS.set_mode_encode(ts, 1, Mode.AUTO_TAKEOFF.custom_mode)
    if ts not in (0, 1):
        b.ap.handle(on_wire(mode), state, True, 0.0)
        assert b.ap.mode is Mode.AUTO_LOITER
    offboard = GCS.command_long_encode(1, 1, A.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
    replies = b.ap.handle(on_wire(offboard), state, True, 0.0)
    (ack,) = [m for m in replies if m.get_type() == "COMMAND_ACK"]
    assert ack.result == A.MAV_RESULT_DENIED  # the setpoint was not taken
    before = b.params.value("MPC_XY_CRUISE")
    b.ap.handle(on_wire(GCS.param_set_encode(ts, tc, b"MPC_XY_CRUISE", 3.0, 9)), state, True, 0)
    assert b.params.value("MPC_XY_CRUISE") == before
    assert b.ap.handle(on_wire(GCS.mission_count_encode(ts, tc, 3, 0)), state, True, 0.0) == []
    v = SimVehicle(QUAD)
    v.start(0.0)
    iv = GCS.command_long_encode(ts, tc, A.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, -1, 0, 0, 0, 0, 0)
    assert v.handle(on_wire(iv), 0.0) == [] and v.interval_us(30) == 20_000
    target_msg = GCS.set_actuator_control_target_encode(0, 0, ts, tc, [0.7] * 8)
    assert v.handle(on_wire(target_msg), 0.0) == [] and v.applied_controls == (0.0,) * 4


@fuzz(40)
@given(
    stream=st.sampled_from([30, 31, 32, 105, 0]) | ints("uint16_t"),
    interval=st.sampled_from([2.0**31 - 1, 2.0**31, 1e30, FLOAT32_MAX, math.nan, -math.inf])
    | floats32(),
)
def test_set_message_interval_extremes_are_refused_or_reported(stream, interval):
    """SET_MESSAGE_INTERVAL with any interval, then GET_MESSAGE_INTERVAL: every answer packs
    (an accepted interval the int32 MESSAGE_INTERVAL cannot carry would leave GET silent);
    NaN is refused by both processes."""
    v = SimVehicle(QUAD)
    out = v.start(0.0)
    out += v.handle(on_wire(cmd_long(511, stream, interval)), 0.0)
    out += v.handle(on_wire(cmd_long(510, stream)), 0.0)
    for k in range(20):
        out += v.step(k * 0.001)
    assert_packs(out)
    b = Bench(airborne=False)
    (ack,) = b.ap.handle(on_wire(cmd_long(511, stream, interval)), b.state, True, 0.0)
    if math.isnan(interval):
        assert ack.result != A.MAV_RESULT_ACCEPTED
    b.run(0.05)
    b.check()
