"""The vehicle's BATTERY_STATUS, read into a checked record (pure: no I/O).

MAVLink's "unknown" values are kept as unknown, never as numbers: a voltage with every
cell UINT16_MAX is NaN, current_battery -1 is NaN, battery_remaining -1 is None. A value
outside its field's meaning (a remaining over 100 % or below -1, a negative current other
than -1, a voltage over MAX_VOLTAGE_V) is unknown too, and counted as `bad` so the caller can
say so: the failsafe never acts on a value the vehicle did not really report.

Voltage: the sum of the cells below UINT16_MAX (UINT16_MAX - 1 in cell 0 means "more than
65.534 V, the rest in cell 1", which the sum also gives), cells 1-10 and voltages_ext 11-14
(0 there: not sent).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["MAX_VOLTAGE_V", "BatteryReport", "read_battery_status"]

MAX_VOLTAGE_V = 200.0  # above this a pack voltage is taken as garbage [V] (a 48S pack: 202 V)
_U16_MAX = 65535


@dataclass(frozen=True)
class BatteryReport:
    """One BATTERY_STATUS, checked.

    voltage_V: pack voltage [V], NaN unknown; current_A: [A], NaN not measured;
    remaining: state of charge in [0, 1], None not estimated (e.g. a bench supply);
    consumed_mAh, energy_hJ: -1 not provided; battery_id, function, type: as sent
    (MAV_BATTERY_FUNCTION, MAV_BATTERY_TYPE); time_remaining_s: 0 not provided;
    bad: a field was out of range and is reported unknown.
    """

    battery_id: int
    function: int
    type: int
    voltage_V: float
    current_A: float
    remaining: float | None
    consumed_mAh: int
    energy_hJ: int
    time_remaining_s: int
    bad: bool = False


def _voltage(cells: list[int]) -> tuple[float, bool]:
    known = [c for c in cells if 0 < c < _U16_MAX]
    if not known:
        return math.nan, False
    v = sum(known) / 1000.0
    return (v, False) if v <= MAX_VOLTAGE_V else (math.nan, True)


def read_battery_status(msg) -> BatteryReport:
    """The checked record of a pymavlink BATTERY_STATUS message."""
    ext = [c for c in getattr(msg, "voltages_ext", ()) or () if c]
    voltage, bad_v = _voltage(list(msg.voltages) + ext)
    current = math.nan if msg.current_battery == -1 else msg.current_battery / 100.0
    bad_i = current < 0.0  # only -1 means "not measured"
    if bad_i:
        current = math.nan
    pct = msg.battery_remaining
    bad_r = not -1 <= pct <= 100
    remaining = None if pct == -1 or bad_r else pct / 100.0
    return BatteryReport(
        battery_id=msg.id,
        function=msg.battery_function,
        type=msg.type,
        voltage_V=voltage,
        current_A=current,
        remaining=remaining,
        consumed_mAh=msg.current_consumed if msg.current_consumed >= 0 else -1,
        energy_hJ=msg.energy_consumed if msg.energy_consumed >= 0 else -1,
        time_remaining_s=max(int(getattr(msg, "time_remaining", 0) or 0), 0),
        bad=bad_v or bad_i or bad_r,
    )
