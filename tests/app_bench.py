"""The controller app and the simulated vehicle wired in-process, in lockstep, over the wire.

`AppBench` runs the product's two I/O-free halves, mavctl.service.app.ControllerApp and
sim.service.vehicle.SimVehicle, with no sockets: every message between them is packed and
parsed as on a UDP link (mavctl.link.fastlink, one datagram per batch), the GCS side is the
test, and time is a bench clock of 1 ms ticks (the vehicle steps 1 ms per command in
lockstep, the controller runs at its own attitude and position rates). Used by the
autopilot, fuzz and failure tests instead of re-wiring the controller by hand.
"""

from __future__ import annotations

from pathlib import Path

from mavctl.core.config import Airframe, Gains
from mavctl.link import fastlink
from mavctl.link.dialect import mavlink
from mavctl.link.geodesy import Home
from mavctl.model.loader import load_airframe, load_gains
from mavctl.service.app import ControllerApp
from sim.service.vehicle import SimVehicle

ROOT = Path(__file__).resolve().parent.parent
QUAD = load_airframe(ROOT / "params/airframes/quad_x.toml")
GAINS = load_gains(ROOT / "params/gains/flight.toml")
HOME = Home(-23.2123, -45.8739, 610.0)
TICK_S = 0.001  # the bench clock's tick [s] (one lockstep step of the vehicle)


def _wire(msgs: list, tx: mavlink.MAVLink, rx: mavlink.MAVLink) -> list:
    """msgs as the receiver parses them: packed by `tx` into one datagram, parsed by `rx`."""
    if not msgs:
        return []
    frames = []
    for m in msgs:
        frames.append(fastlink.pack(m, tx))
        tx.seq = (tx.seq + 1) % 256
    return fastlink.parse_datagram(rx, b"".join(frames))


class AppBench:
    """ControllerApp + SimVehicle (lockstep) + a GCS encoder; `out` keeps every message the
    app sent to the GCS, `commands` every rotor command (HIL_ACTUATOR_CONTROLS) it sent."""

    def __init__(
        self,
        airframe: Airframe = QUAD,
        gains: Gains = GAINS,
        *,
        law: str = "fntsmc",
        home: Home = HOME,
        **vehicle_kw,
    ) -> None:
        self.airframe = airframe
        self.app = ControllerApp(airframe, gains, law, True, home)
        self.vehicle = SimVehicle(airframe, lockstep=True, home=home, **vehicle_kw)
        self.gcs = mavlink.MAVLink(None, 255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
        self._veh_tx = mavlink.MAVLink(None, 1, mavlink.MAV_COMP_ID_AUTOPILOT1)
        self._veh_rx = mavlink.MAVLink(None)  # the controller's vehicle link
        self._ctl_tx = mavlink.MAVLink(None, 1, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)
        self._ctl_rx = mavlink.MAVLink(None)  # the vehicle's link
        self.ticks = 0
        self.out: list = []
        self.commands: list = []
        self._from_vehicle = self.vehicle.start(0.0) + self.vehicle.publish_rest(0.0)
        self.step()  # the first state and HEARTBEAT reach the controller

    @property
    def wall(self) -> float:
        """The bench clock [s] (the app's `now`, the vehicle's wall time)."""
        return self.ticks * TICK_S

    @property
    def params(self):
        return self.app.params

    @property
    def ap(self):
        return self.app.autopilot

    @property
    def state(self):
        """The vehicle's true state (the simulator's, not the controller's estimate)."""
        return self.vehicle.plant.state()

    @property
    def counters(self) -> dict[str, int]:
        return self.app.counters

    def send(self, msg) -> list:
        """A GCS message over the wire to the app; its replies (also kept in `out`)."""
        wire = self.gcs.decode(bytearray(msg.pack(self.gcs)))
        replies = self.app.gcs_messages([wire], self.wall)
        self.out += replies
        return replies

    def step(self) -> None:
        """One tick: the vehicle's messages to the app, the app's answers to the vehicle."""
        now = self.wall
        to_vehicle = self.app.vehicle_heartbeat(now)
        got = self.app.vehicle_messages(_wire(self._from_vehicle, self._veh_tx, self._veh_rx), now)
        self.out += got.gcs
        to_vehicle += got.vehicle
        self.out += self.app.tick(now)
        replies: list = []
        for m in _wire(to_vehicle, self._ctl_tx, self._ctl_rx):
            if m.get_type() == "HIL_ACTUATOR_CONTROLS":
                self.commands.append(m)
            replies += self.vehicle.handle(m, now)
        replies += self.vehicle.publish_rest(now)
        replies += self.vehicle.idle(now)
        self._from_vehicle = replies
        self.ticks += 1

    def run(self, seconds: float, heartbeat_s: float | None = 1.0) -> None:
        """Tick for `seconds` of bench time; a GCS HEARTBEAT every heartbeat_s of it (on
        the whole seconds of the bench clock; None: none, the GCS is silent)."""
        every = None if heartbeat_s is None else round(heartbeat_s / TICK_S)
        for _ in range(int(round(seconds / TICK_S))):
            if every is not None and self.ticks % every == 0:
                self.send(
                    self.gcs.heartbeat_encode(
                        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                    )
                )
            self.step()

    def texts(self) -> list[str]:
        return [m.text for m in self.out if m.get_type() == "STATUSTEXT"]

    def of_type(self, name: str) -> list:
        return [m for m in self.out if m.get_type() == name]

    def errors(self) -> dict[str, int]:
        """The app's error counters that are not 0 (mavctl.service.app.ERROR_COUNTERS)."""
        from mavctl.service.app import ERROR_COUNTERS

        return {k: self.counters[k] for k in ERROR_COUNTERS if self.counters[k]}
