"""The vehicle side of the MAVLink mission protocol (mission microservice), as PX4 behaves.

:class:`MissionServer` stores one flight-plan mission (MAV_MISSION_TYPE_MISSION) and talks
the protocol of https://mavlink.io/en/services/mission.html with any number of ground
stations (QGroundControl, MAVProxy, MAVSDK). It is pure logic: messages in
(:meth:`MissionServer.handle`), pymavlink message objects out (built by its own encoder,
``mavlink.MAVLink(None, sysid, compid)``); the caller sends them with ``conn.mav.send(msg)``.
There is no socket and no clock: every call takes ``now_s``, a monotonic time [s], and
:meth:`MissionServer.tick` must be called regularly (10 Hz or faster) to run the timeouts.

Addressing
    A request is handled only if target_system is this sysid and target_component is this
    compid, MAV_COMP_ID_ALL (0) or MAV_COMP_ID_MISSIONPLANNER (190), as PX4 does; anything
    else, target_system 0 (broadcast) included, is ignored silently (MAVProxy addresses
    system 0 until it has seen the vehicle's HEARTBEAT). A client is identified by (source
    system, source component). Every answer is addressed to the requesting client
    (target_system/target_component = its source) and echoes the request's mission_type.
    MISSION_CURRENT and MISSION_ITEM_REACHED have no target (broadcast).

Upload (client -> vehicle)
    MISSION_COUNT  count 0: the mission is cleared, MISSION_ACK ACCEPTED.
                   count > capacity (default 500; 65535 included): MISSION_ACK NO_SPACE, the
                   old mission kept; nothing is allocated from the count.
                   Otherwise the upload starts: MISSION_REQUEST_INT seq 0 (the legacy
                   MISSION_REQUEST is never sent). A new MISSION_COUNT from the uploading
                   client restarts its upload from seq 0 (this is also how a lost first
                   request is recovered); from another client it is refused with
                   MISSION_ACK DENIED (busy) while the upload is in progress.
    MISSION_ITEM_INT (or the legacy MISSION_ITEM) with the expected seq: checked at once
                   (below), stored, and the next item requested; after the last one the
                   new mission replaces the old one: MISSION_ACK ACCEPTED + MISSION_CURRENT
                   (the current item changed), then ``on_mission_changed(items)``.
                   A seq below the expected one (a duplicate) or above it (out of order) is
                   dropped and the expected item requested again at once, unless it was
                   requested less than REREQUEST_HOLDOFF_S (0.25 s) ago (so a burst of
                   duplicates does not double the traffic for the rest of the upload; the
                   timeout re-requests anyway). Duplicates and out-of-order items are not
                   errors (spec) and do not use up retries. A seq >= count is an error:
                   MISSION_ACK INVALID_SEQUENCE.
                   An item from another client during the upload: MISSION_ACK DENIED.
                   An item when no upload is in progress: MISSION_ACK ERROR, except that a
                   re-sent copy of the item that ended the last upload (the client lost our
                   final ACK) gets that final ACK again (PX4 does the same), without a
                   second callback.
    Checks: every item when it arrives, as mavctl.autopilot.mission_checks describes (an
      invalid mission is refused without uploading the rest, as PX4 does). Any error
      ends the upload and the old mission stays in place: a mission is replaced only
      by a complete and valid one (spec: "Mission update must be robust").
    Timeout: the expected item is requested again each ``timeout_s`` (default 1.5 s, the
    spec's default timeout) without an answer, up to ``retries`` times (default 5, the
    spec's maximum); the counter restarts with every item received. When the last retry
    also goes unanswered the upload is abandoned, the old mission kept, and the client is
    sent MISSION_ACK OPERATION_CANCELLED: the spec's way of cancelling an operation (PX4
    itself only sends a STATUSTEXT "Operation timeout"; a MISSION_ACK is what a client's
    mission state machine listens to, and a client that already gave up ignores it). With
    the defaults the upload is abandoned 9 s after the last item was requested the first
    time; another client is refused (DENIED) until then.
    The uploading client may cancel: a MISSION_ACK from it with a type other than
    ACCEPTED (e.g. OPERATION_CANCELLED, MAVSDK's cancel) ends the upload, old mission
    kept, nothing answered (spec: both ends return to idle).
    Legacy MISSION_ITEM: converted to MISSION_ITEM_INT (mavctl.autopilot.mission_checks);
    MISSION_ITEM_INT is stored as received.
    The current flag of the uploaded items selects the current item of the new mission
    (the last flagged one; item 0 if none is flagged).
    Every accepted upload calls ``on_mission_changed`` once, even if the new mission equals
    the old one (compare ``items`` if that matters): current_seq has been reset.

Download (vehicle -> client)
    MISSION_REQUEST_LIST -> MISSION_COUNT (the number of items). The mission at that moment
    is kept for that client until its MISSION_ACK (any type), an INVALID_SEQUENCE answer,
    a new MISSION_REQUEST_LIST, or (retries + 1) * timeout_s without a request from it: a
    mission accepted meanwhile (another client's upload) does not mix into a download.
    MISSION_REQUEST_INT and the legacy MISSION_REQUEST, for any seq in range, in any order
    and as often as asked -> MISSION_ITEM_INT (the spec: MISSION_REQUEST is answered with
    MISSION_ITEM_INT), ``current`` = 1 for current_seq. A request without a
    MISSION_REQUEST_LIST is answered from the current mission. A seq out of range ->
    MISSION_ACK INVALID_SEQUENCE. Downloads work during an upload (the stored mission is
    not touched by an upload until it completes).

Fence and rally plans (MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY)
    are stored next to the mission, each in its own store (:attr:`MissionServer.fence`,
    :attr:`MissionServer.rally`), and uploaded, downloaded and cleared with the same
    exchanges as the mission (every message carries the plan's mission_type; answers echo
    it). One upload at a time, of whatever type (PX4 does the same; QGC uploads mission,
    fence and rally one after the other). The items are checked by
    mavctl.autopilot.mission_checks.validate_plan_item (fence: polygon vertices 5001/5002
    with param1 = vertex count, circles 5003/5004 with param1 = radius; rally: 5100; global
    frames); a refused item ends the upload with the MISSION_ACK of the rule and a
    STATUSTEXT "Fence item 3: circle radius 0 m (must be > 0)", and the old plan stays.
    An accepted fence or rally plan calls ``on_plan_changed(mission_type, items)``; it does
    not touch the mission, its current item or MISSION_CURRENT. MISSION_CURRENT's opaque
    plan ids (mission_id, fence_id, rally_points_id) and MISSION_ACK.opaque_id are not in
    this pymavlink's common dialect, so they are not sent (clients then download the plans
    again rather than trusting a cached copy). Any other mission_type: MISSION_COUNT,
    MISSION_ITEM(_INT) and MISSION_CLEAR_ALL -> MISSION_ACK UNSUPPORTED; MISSION_REQUEST_LIST
    -> MISSION_COUNT 0; MISSION_REQUEST(_INT) -> MISSION_ACK INVALID_SEQUENCE.

Other requests
    MISSION_CLEAR_ALL (mission_type MISSION or ALL) -> the mission is cleared, MISSION_ACK
    ACCEPTED + MISSION_CURRENT, ``on_mission_changed(())``; FENCE / RALLY clear that plan
    only, ALL clears the three. During an upload: from the
    uploading client it also ends that upload; from another client MISSION_ACK DENIED.
    MISSION_SET_CURRENT with seq in range -> current_seq = seq, MISSION_CURRENT (broadcast,
    as the spec asks) and ``on_current_changed(seq)``. Out of range (or no mission): the
    spec's failure notice is a STATUSTEXT, which this class does not send; the request is
    ignored (no MISSION_ACK: MISSION_SET_CURRENT is not acknowledged by one) and the
    streamed MISSION_CURRENT keeps showing the unchanged item.
    MAV_CMD_DO_SET_MISSION_CURRENT is a command (COMMAND_LONG/INT; MAVProxy's "wp set"
    sends it, not MISSION_SET_CURRENT): the command handler calls
    :meth:`MissionServer.set_current_command`, which gives the COMMAND_ACK result and the
    MISSION_CURRENT to send (and calls ``on_current_changed``). :meth:`set_current` is for
    the mission executor itself (advancing through the mission) and calls no callback.

Streams (built here, scheduled by the service)
    :meth:`MissionServer.mission_current_msg`: MISSION_CURRENT seq = current_seq, total =
    the item count or UINT16_MAX when there is no mission (spec), mission_state (MISSION_STATE;
    NO_MISSION whenever the mission is empty), mission_mode (0 unknown, 1 in mission mode,
    2 suspended). PX4 streams it at about 1 Hz. :meth:`MissionServer.item_reached_msg`:
    MISSION_ITEM_REACHED, to send when an item is reached.
    The opaque mission ids (MISSION_ACK/MISSION_COUNT.opaque_id, MISSION_CURRENT.mission_id)
    are not in pymavlink 2.4.50's common dialect: clients see them absent (= "not
    supported") and download the mission to compare.

Callbacks run after the state is updated and the answer built; an exception from one
propagates out of :meth:`MissionServer.handle` (the service loop counts it) and the
answer is lost, but the state is consistent and a client's retry gets the answer again.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from mavctl.autopilot.mission_checks import (
    ACCEPTED,
    is_whole,
    item_from_legacy,
    plan_name,
    validate_item,
    validate_mission,
    validate_plan_item,
)
from mavctl.autopilot.mission_types import MissionItem
from mavctl.link.dialect import mavlink

__all__ = [
    "DEFAULT_CAPACITY",
    "DEFAULT_RETRIES",
    "DEFAULT_TIMEOUT_S",
    "REREQUEST_HOLDOFF_S",
    "MissionServer",
    "item_from_legacy",
    "validate_item",
    "validate_mission",
]

Message = Any  # a pymavlink MAVLink_message

DEFAULT_TIMEOUT_S = 1.5  # spec: default timeout before resending
DEFAULT_RETRIES = 5  # spec: maximum retries
DEFAULT_CAPACITY = 500  # mission items stored at most
REREQUEST_HOLDOFF_S = 0.25  # no second re-request for a stray item within this [s]

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
RALLY = mavlink.MAV_MISSION_TYPE_RALLY
PLAN_TYPES = (MISSION, FENCE, RALLY)  # the stored plans
UINT16_MAX = 65535
ADDRESSED_COMPONENTS_EXTRA = (mavlink.MAV_COMP_ID_ALL, mavlink.MAV_COMP_ID_MISSIONPLANNER)

Client = tuple[int, int]  # (source system, source component)


# --------------------------------------------------------------------------- the server


@dataclass
class _Upload:
    client: Client
    count: int
    mission_type: int = MISSION
    items: list[MissionItem] = field(default_factory=list)
    current: int = 0  # seq flagged current in the upload
    last_request_s: float = 0.0
    retries_used: int = 0


@dataclass
class _Download:
    items: tuple[MissionItem, ...]
    last_s: float


class MissionServer:
    """The vehicle's mission store and mission protocol (see the module docstring).

    sysid/compid: this vehicle's address (its encoder's source and the target it answers
    to); timeout_s/retries: the upload re-request timer; capacity: items at most.
    on_mission_changed(items) is called once per accepted mission (upload or clear);
    on_current_changed(seq) when a client sets the current item (MISSION_SET_CURRENT or
    set_current_command), not when set_current() is called.
    """

    def __init__(
        self,
        sysid: int = 1,
        compid: int = 1,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        retries: int = DEFAULT_RETRIES,
        capacity: int = DEFAULT_CAPACITY,
        on_mission_changed: Callable[[tuple[MissionItem, ...]], None] | None = None,
        on_current_changed: Callable[[int], None] | None = None,
        on_plan_changed: Callable[[int, tuple[MissionItem, ...]], None] | None = None,
    ) -> None:
        if not timeout_s > 0.0:
            raise ValueError(f"timeout_s must be > 0, not {timeout_s}")
        if retries < 0:
            raise ValueError(f"retries must be >= 0, not {retries}")
        if not 0 <= capacity < UINT16_MAX:
            raise ValueError(f"capacity must be in [0, {UINT16_MAX - 1}], not {capacity}")
        self.sysid = sysid
        self.compid = compid
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.capacity = int(capacity)
        self.on_mission_changed = on_mission_changed
        self.on_current_changed = on_current_changed
        self.on_plan_changed = on_plan_changed
        self._plans: dict[int, tuple[MissionItem, ...]] = {FENCE: (), RALLY: ()}
        self._enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._items: tuple[MissionItem, ...] = ()
        self._current_seq = 0
        self._mission_state = mavlink.MISSION_STATE_NO_MISSION
        self._mission_mode = 0
        self._upload: _Upload | None = None
        self._downloads: dict[tuple[Client, int], _Download] = {}  # (client, mission_type)
        # (client, seq, ACK type, mission_type) of the item that ended the last upload
        self._last_final: tuple[Client, int, int, int] | None = None

    # ------------------------------------------------------------------ public state

    @property
    def items(self) -> tuple[MissionItem, ...]:
        """The accepted mission (empty at start and after a clear)."""
        return self._items

    @property
    def fence(self) -> tuple[MissionItem, ...]:
        """The accepted fence plan (MAV_MISSION_TYPE_FENCE items; empty: no fence)."""
        return self._plans[FENCE]

    @property
    def rally(self) -> tuple[MissionItem, ...]:
        """The accepted rally points (MAV_MISSION_TYPE_RALLY items)."""
        return self._plans[RALLY]

    def plan(self, mission_type: int) -> tuple[MissionItem, ...]:
        """The stored items of one plan type (MISSION, FENCE or RALLY)."""
        return self._items if mission_type == MISSION else self._plans[mission_type]

    @property
    def current_seq(self) -> int:
        """The current item (0 when there is no mission)."""
        return self._current_seq

    @property
    def uploading(self) -> bool:
        """True while an upload is in progress (other clients' uploads are DENIED)."""
        return self._upload is not None

    def set_current(self, seq: int) -> bool:
        """Make item seq current (True), or leave it unchanged if seq is out of range."""
        if not 0 <= seq < len(self._items):
            return False
        self._current_seq = int(seq)
        return True

    def set_current_command(self, param1: float, param2: float = 0.0) -> tuple[int, list[Message]]:
        """MAV_CMD_DO_SET_MISSION_CURRENT (COMMAND_LONG/INT), for the command handler.

        Returns (MAV_RESULT for the COMMAND_ACK, messages to send after it). param1 is the
        seq, or -1 for the current one; param2 (reset: 0 or 1) is only checked: resetting
        jump counters / a completed mission is the mission executor's job. Out of range (or
        no mission): MAV_RESULT_FAILED, as the spec says; param1 not a whole number or
        param2 not 0/1: MAV_RESULT_DENIED. On success: MAV_RESULT_ACCEPTED, MISSION_CURRENT
        (sent "whether or not the mission number changed") and on_current_changed(seq).
        """
        if not (is_whole(param1) and param1 >= -1.0) or param2 not in (0.0, 1.0):
            return mavlink.MAV_RESULT_DENIED, []
        seq = self._current_seq if param1 == -1.0 else int(param1)
        if not self.set_current(seq):
            return mavlink.MAV_RESULT_FAILED, []
        out = [self.mission_current_msg()]
        if self.on_current_changed is not None:
            self.on_current_changed(self._current_seq)
        return mavlink.MAV_RESULT_ACCEPTED, out

    # ------------------------------------------------------------------ streams

    def mission_current_msg(
        self, mission_state: int | None = None, mission_mode: int | None = None
    ) -> Message:
        """MISSION_CURRENT for the stream (and the answer to MISSION_SET_CURRENT).

        mission_state (MISSION_STATE) and mission_mode (0 unknown, 1 mission mode,
        2 suspended) are remembered when given, and default to the last given values
        (after a new mission: MISSION_STATE_NOT_STARTED). With no mission, total is
        UINT16_MAX and mission_state NO_MISSION whatever is given.
        """
        if mission_state is not None:
            self._mission_state = int(mission_state)
        if mission_mode is not None:
            self._mission_mode = int(mission_mode)
        if self._items:
            total, state = len(self._items), self._mission_state
        else:
            total, state = UINT16_MAX, mavlink.MISSION_STATE_NO_MISSION
        return self._enc.mission_current_encode(self._current_seq, total, state, self._mission_mode)

    def item_reached_msg(self, seq: int) -> Message:
        """MISSION_ITEM_REACHED for item seq."""
        return self._enc.mission_item_reached_encode(seq)

    # ------------------------------------------------------------------ protocol

    def handle(self, msg: Message, now_s: float) -> list[Message]:
        """Handle one received message; returns the messages to send (maybe none)."""
        handler = self._HANDLERS.get(msg.get_type())
        if handler is None or not self._addressed(msg):
            return []
        client = (msg.get_srcSystem(), msg.get_srcComponent())
        return handler(self, msg, client, now_s)

    def tick(self, now_s: float) -> list[Message]:
        """Run the timers: upload re-requests / abandon, download expiry."""
        out: list[Message] = []
        up = self._upload
        if up is not None and now_s - up.last_request_s >= self.timeout_s:
            if up.retries_used < self.retries:
                up.retries_used += 1
                out.append(self._request(up, now_s))
            else:
                self._upload = None
                out.append(
                    self._ack(up.client, mavlink.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
                )
        expiry_s = (self.retries + 1) * self.timeout_s
        for client in [c for c, d in self._downloads.items() if now_s - d.last_s > expiry_s]:
            del self._downloads[client]
        return out

    # ------------------------------------------------------------------ helpers

    def _addressed(self, msg: Message) -> bool:
        return msg.target_system == self.sysid and (
            msg.target_component == self.compid
            or msg.target_component in ADDRESSED_COMPONENTS_EXTRA
        )

    def _ack(self, client: Client, result: int, mission_type: int = MISSION) -> Message:
        return self._enc.mission_ack_encode(client[0], client[1], result, mission_type)

    def _request(self, up: _Upload, now_s: float) -> Message:
        up.last_request_s = now_s
        return self._enc.mission_request_int_encode(
            up.client[0], up.client[1], len(up.items), up.mission_type
        )

    def _replace(self, items: tuple[MissionItem, ...], current: int) -> list[Message]:
        """Install a new mission; returns MISSION_CURRENT (the current item changed)."""
        self._items = items
        self._current_seq = current if 0 <= current < len(items) else 0
        self._mission_state = (
            mavlink.MISSION_STATE_NOT_STARTED if items else mavlink.MISSION_STATE_NO_MISSION
        )
        return [self.mission_current_msg()]

    def _notify_mission(self) -> None:
        if self.on_mission_changed is not None:
            self.on_mission_changed(self._items)

    def _install(self, mission_type: int, items: tuple[MissionItem, ...], current: int):
        """Replace the plan of mission_type; returns the messages that follow the ACK."""
        if mission_type == MISSION:
            out = self._replace(items, current)
            self._notify_mission()
            return out
        self._plans[mission_type] = items
        if self.on_plan_changed is not None:
            self.on_plan_changed(mission_type, items)
        return []

    # ------------------------------------------------------------------ upload

    def _on_count(self, msg: Message, client: Client, now_s: float) -> list[Message]:
        mt = msg.mission_type
        if mt not in PLAN_TYPES:
            return [self._ack(client, mavlink.MAV_MISSION_UNSUPPORTED, mt)]
        if self._upload is not None and self._upload.client != client:
            return [self._ack(client, mavlink.MAV_MISSION_DENIED, mt)]
        self._upload = None  # a new count from the uploading client restarts its upload
        self._last_final = None
        if msg.count > self.capacity:
            return [self._ack(client, mavlink.MAV_MISSION_NO_SPACE, mt)]
        if msg.count == 0:
            return [self._ack(client, ACCEPTED, mt)] + self._install(mt, (), 0)
        self._upload = _Upload(client, msg.count, mt)
        return [self._request(self._upload, now_s)]

    def _on_item(self, msg: Message, client: Client, now_s: float) -> list[Message]:
        mt = msg.mission_type
        if mt not in PLAN_TYPES:
            return [self._ack(client, mavlink.MAV_MISSION_UNSUPPORTED, mt)]
        up = self._upload
        if up is None or up.mission_type != mt:
            last = self._last_final
            if last is not None and (last[0], last[1], last[3]) == (client, msg.seq, mt):
                return [self._ack(client, last[2], mt)]  # our final ACK was lost: again
            if up is None or up.client == client:  # no upload of this type
                return [self._ack(client, mavlink.MAV_MISSION_ERROR, mt)]
        if up.client != client:
            return [self._ack(client, mavlink.MAV_MISSION_DENIED, mt)]
        expected = len(up.items)
        if msg.seq >= up.count:
            return self._end_upload(up, msg.seq, mavlink.MAV_MISSION_INVALID_SEQUENCE)
        if msg.seq != expected:  # duplicate or out of order: drop, ask for the expected one
            if now_s - up.last_request_s >= REREQUEST_HOLDOFF_S:
                return [self._request(up, now_s)]
            return []
        if msg.get_type() == "MISSION_ITEM":
            item, result = item_from_legacy(msg)
        else:
            item, result = MissionItem.from_msg(msg), ACCEPTED
        why = ""
        if item is not None:
            result, why = validate_plan_item(mt, item, up.items, up.count)
        if result != ACCEPTED or item is None:
            out = self._end_upload(up, msg.seq, result)
            if why:
                text = f"{plan_name(mt).capitalize()} item {msg.seq}: {why}"
                out.append(
                    self._enc.statustext_encode(mavlink.MAV_SEVERITY_ERROR, text[:50].encode())
                )
            return out
        up.items.append(item)
        up.retries_used = 0
        if msg.current:
            up.current = msg.seq
        if len(up.items) < up.count:
            return [self._request(up, now_s)]
        out = self._end_upload(up, msg.seq, ACCEPTED)
        return out + self._install(mt, tuple(up.items), up.current)

    def _end_upload(self, up: _Upload, seq: int, result: int) -> list[Message]:
        self._upload = None
        self._last_final = (up.client, seq, result, up.mission_type)
        return [self._ack(up.client, result, up.mission_type)]

    # ------------------------------------------------------------------ download

    def _on_request_list(self, msg: Message, client: Client, now_s: float) -> list[Message]:
        mt = msg.mission_type
        if mt not in PLAN_TYPES:
            return [self._enc.mission_count_encode(client[0], client[1], 0, mt)]
        items = self.plan(mt)
        self._downloads[(client, mt)] = _Download(items, now_s)
        return [self._enc.mission_count_encode(client[0], client[1], len(items), mt)]

    def _on_request(self, msg: Message, client: Client, now_s: float) -> list[Message]:
        mt = msg.mission_type
        if mt not in PLAN_TYPES:
            return [self._ack(client, mavlink.MAV_MISSION_INVALID_SEQUENCE, mt)]
        dl = self._downloads.get((client, mt))
        if dl is not None:
            dl.last_s = now_s
            items = dl.items
        else:
            items = self.plan(mt)
        if not 0 <= msg.seq < len(items):
            self._downloads.pop((client, mt), None)
            return [self._ack(client, mavlink.MAV_MISSION_INVALID_SEQUENCE, mt)]
        it = items[msg.seq]
        current = int(mt == MISSION and items is self._items and it.seq == self._current_seq)
        return [
            self._enc.mission_item_int_encode(
                client[0],
                client[1],
                it.seq,
                it.frame,
                it.command,
                current,
                it.autocontinue,
                it.param1,
                it.param2,
                it.param3,
                it.param4,
                it.x,
                it.y,
                it.z,
                mt,
            )
        ]

    # ------------------------------------------------------------------ other requests

    def _on_ack(self, msg: Message, client: Client, now_s: float) -> list[Message]:
        mt = msg.mission_type
        if mt not in PLAN_TYPES:
            return []
        self._downloads.pop((client, mt), None)  # a downloader's final ACK
        up = self._upload
        if (
            up is not None
            and up.client == client
            and up.mission_type == mt
            and msg.type != ACCEPTED
        ):
            self._upload = None  # the uploader cancelled: old mission kept, no answer
        return []

    def _on_clear_all(self, msg: Message, client: Client, now_s: float) -> list[Message]:
        mission_type = msg.mission_type
        if mission_type == mavlink.MAV_MISSION_TYPE_ALL:
            cleared = PLAN_TYPES
        elif mission_type in PLAN_TYPES:
            cleared = (mission_type,)
        else:
            return [self._ack(client, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)]
        if self._upload is not None and self._upload.client != client:
            return [self._ack(client, mavlink.MAV_MISSION_DENIED, mission_type)]
        self._upload = None
        self._last_final = None
        out = [self._ack(client, ACCEPTED, mission_type)]
        for mt in cleared:
            out += self._install(mt, (), 0)
        return out

    def _on_set_current(self, msg: Message, client: Client, now_s: float) -> list[Message]:
        if not self.set_current(msg.seq):
            return []
        out = [self.mission_current_msg()]
        if self.on_current_changed is not None:
            self.on_current_changed(self._current_seq)
        return out

    _HANDLERS: dict[str, Callable[[MissionServer, Message, Client, float], list[Message]]] = {
        "MISSION_COUNT": _on_count,
        "MISSION_ITEM_INT": _on_item,
        "MISSION_ITEM": _on_item,
        "MISSION_REQUEST_LIST": _on_request_list,
        "MISSION_REQUEST_INT": _on_request,
        "MISSION_REQUEST": _on_request,
        "MISSION_ACK": _on_ack,
        "MISSION_CLEAR_ALL": _on_clear_all,
        "MISSION_SET_CURRENT": _on_set_current,
    }
