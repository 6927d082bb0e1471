"""The ground-station side of the MAVLink mission protocol: upload, download and clear one
mission type (mission, fence, rally) on a vehicle, as QGroundControl does it.

The protocol (mavlink.io "Mission Protocol"): upload MISSION_COUNT -> the vehicle asks
MISSION_REQUEST_INT seq -> MISSION_ITEM_INT seq ... -> MISSION_ACK; download
MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT seq -> MISSION_ITEM_INT seq ...
-> our MISSION_ACK; clear MISSION_CLEAR_ALL -> MISSION_ACK. A message not answered within
`timeout_s` is sent again, at most `retries` times (the spec's defaults 1.5 s and 5), then
:class:`MissionTransferError`. A MISSION_ACK other than ACCEPTED ends the transfer with its
MAV_MISSION_RESULT name (and any STATUSTEXT the vehicle sent meanwhile).

`conn` is a pymavlink connection; `clock` is a function returning seconds (time.monotonic
in the command line), passed in so that the module owns no clock of its own.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

from mavctl.link.dialect import mavlink
from mavctl.link.plan_files import TYPE_NAMES, PlanItem

DEFAULT_TIMEOUT_S = 1.5  # the mission protocol's default resend timeout
DEFAULT_RETRIES = 5


class MissionTransferError(RuntimeError):
    """The vehicle refused the transfer, or stopped answering."""


class Target(NamedTuple):
    system: int
    component: int


def result_name(result: int) -> str:
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT {result}"


def wait_vehicle(conn, timeout_s: float, clock: Callable[[], float]) -> Target:
    """The first HEARTBEAT of a vehicle (not a GCS): its ids. Our own GCS HEARTBEAT goes
    out every second meanwhile, as QGroundControl's does: a vehicle listening on a udpin
    port learns our address from it."""
    end = clock() + timeout_s
    while (now := clock()) < end:
        conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=min(1.0, end - now))
        if hb is not None and hb.type != mavlink.MAV_TYPE_GCS:
            return Target(hb.get_srcSystem(), hb.get_srcComponent())
    raise MissionTransferError(f"no vehicle HEARTBEAT within {timeout_s:g} s")


class _Exchange:
    """Send a message, and again on silence, until an answer `match`es."""

    def __init__(self, conn, target: Target, kind: int, timeout_s, retries, clock) -> None:
        self.conn, self.target, self.kind = conn, target, kind
        self.timeout_s, self.retries, self.clock = timeout_s, retries, clock
        self.texts: list[str] = []

    def ask(self, send: Callable[[], None], match: Callable, what: str):
        """send(); the first message m (of the vehicle, this mission type) with match(m)
        not None: that value. An ACK with an error ends the transfer."""
        for _ in range(self.retries + 1):
            send()
            end = self.clock() + self.timeout_s
            while (left := end - self.clock()) > 0:
                m = self.conn.recv_match(blocking=True, timeout=left)
                if m is None or m.get_srcSystem() != self.target.system:
                    continue
                kind = m.get_type()
                if kind == "STATUSTEXT":
                    self.texts.append(m.text)
                    continue
                if getattr(m, "mission_type", self.kind) != self.kind:
                    continue
                value = match(m)
                if value is not None:
                    return value
                if kind == "MISSION_ACK" and m.type != mavlink.MAV_MISSION_ACCEPTED:
                    self.fail(f"refused: {result_name(m.type)}")
        self.fail(f"no answer to {what} after {self.retries + 1} tries")

    def fail(self, reason: str):
        said = f" (vehicle: {'; '.join(self.texts)})" if self.texts else ""
        raise MissionTransferError(f"{TYPE_NAMES[self.kind]}: {reason}{said}")


class MissionClient:
    """One vehicle's plans over `conn`: upload, download and clear one type at a time."""

    def __init__(
        self,
        conn,
        target: Target,
        clock: Callable[[], float],
        timeout_s: float = DEFAULT_TIMEOUT_S,
        retries: int = DEFAULT_RETRIES,
    ) -> None:
        self.conn, self.target, self.clock = conn, target, clock
        self.timeout_s, self.retries = timeout_s, retries

    def _exchange(self, mission_type: int) -> _Exchange:
        return _Exchange(
            self.conn, self.target, mission_type, self.timeout_s, self.retries, self.clock
        )

    def upload(self, mission_type: int, items: Sequence[PlanItem]) -> None:
        """Write `items` as the vehicle's plan of `mission_type` (none: it is cleared)."""
        x, mav, (t, c) = self._exchange(mission_type), self.conn.mav, self.target

        def requested(m):
            if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                return m.seq
            if m.get_type() == "MISSION_ACK" and m.type == mavlink.MAV_MISSION_ACCEPTED:
                return -1  # done (an empty plan is acknowledged at once)
            return None

        def send_count():
            mav.mission_count_send(t, c, len(items), mission_type)

        seq = x.ask(send_count, requested, "MISSION_COUNT")
        while seq != -1:
            if not 0 <= seq < len(items):
                x.fail(f"the vehicle asked for item {seq} of {len(items)}")
            it = items[seq]

            def send_item(seq=seq, it=it):
                mav.mission_item_int_send(
                    t, c, seq, it.frame, it.command, 0, it.autocontinue, it.param1,
                    it.param2, it.param3, it.param4, it.x, it.y, it.z, mission_type,
                )  # fmt: skip

            seq = x.ask(send_item, requested, f"item {seq}")

    def download(self, mission_type: int) -> list[PlanItem]:
        """The vehicle's plan of `mission_type`."""
        x, mav, (t, c) = self._exchange(mission_type), self.conn.mav, self.target

        def count(m):
            return m.count if m.get_type() == "MISSION_COUNT" else None

        n = x.ask(lambda: mav.mission_request_list_send(t, c, mission_type), count, "LIST")
        items = []
        for seq in range(n):

            def item(m, seq=seq):
                if m.get_type() == "MISSION_ITEM_INT" and m.seq == seq:
                    return PlanItem(
                        m.frame, m.command, m.autocontinue, m.param1, m.param2, m.param3,
                        m.param4, m.x, m.y, m.z,
                    )  # fmt: skip
                return None

            def ask(seq=seq):
                mav.mission_request_int_send(t, c, seq, mission_type)

            items.append(x.ask(ask, item, f"REQUEST_INT {seq}"))
        mav.mission_ack_send(t, c, mavlink.MAV_MISSION_ACCEPTED, mission_type)
        return items

    def clear(self, mission_type: int) -> None:
        """Clear the vehicle's plan of `mission_type`."""
        x, mav, (t, c) = self._exchange(mission_type), self.conn.mav, self.target

        def acked(m):
            ok = m.get_type() == "MISSION_ACK" and m.type == mavlink.MAV_MISSION_ACCEPTED
            return True if ok else None

        x.ask(lambda: mav.mission_clear_all_send(t, c, mission_type), acked, "CLEAR_ALL")
