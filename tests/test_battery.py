"""The battery: the simulated pack against hand calculations, BATTERY_STATUS read safely by
the controller, the low-battery failsafe's table, the rig's bench supply, and a lockstep
hover on a nearly empty pack through low and critical (real processes over loopback)."""

from __future__ import annotations

import math
import signal
from pathlib import Path

import pytest
from test_service import Gcs, assert_no_errors

from mavctl.autopilot.commander import Autopilot
from mavctl.autopilot.failsafes import FailsafeInputs, Failsafes
from mavctl.autopilot.param_protocol import ParameterServer
from mavctl.autopilot.px4_modes import Mode
from mavctl.autopilot.streams import STREAMS, encode_stream
from mavctl.core.config import BatteryPack
from mavctl.core.state import VehicleState
from mavctl.experiments.demo import free_udp_port
from mavctl.link.battery import read_battery_status
from mavctl.link.dialect import mavlink
from mavctl.link.geodesy import Home
from mavctl.model.loader import ParamsError, load_airframe, load_gains
from mavctl.model.settings import LowBatteryAction, ServiceSettings
from sim.plant.battery import Battery, electrical_power_W, ocv_V, terminal
from sim.service.vehicle import SimVehicle

ROOT = Path(__file__).resolve().parent.parent
QUAD = load_airframe(ROOT / "params/airframes/quad_x.toml")
RIG = load_airframe(ROOT / "params/airframes/quanser_hover.toml")
PACK = BatteryPack(3, 1500.0, 0.045, 4.2, 3.3, 0.7, 2.0)
ENC = mavlink.MAVLink(None, 1, 1)
U16 = 65535


def hover_power_W(airframe) -> float:
    """P = nr ktau w^3 / eta + P0 at the hover speed w = sqrt(m g / (nr kf)) (by hand)."""
    a, pack = airframe.actuator, airframe.battery
    w = math.sqrt(airframe.mass_kg * airframe.gravity_m_s2 / (airframe.nr * a.kf))
    return airframe.nr * a.ktau * w**3 / pack.efficiency + pack.avionics_W


# --------------------------------------------------------------------------- the pack


def test_ocv_curve_ends_and_shape():
    assert ocv_V(PACK, 1.0) == pytest.approx(3 * 4.2)
    assert ocv_V(PACK, 0.0) == pytest.approx(3 * 3.3)
    assert ocv_V(PACK, 0.5) == pytest.approx(3 * (3.3 + 0.9 * 0.58))  # midway 0.54 .. 0.62
    socs = [k / 100 for k in range(101)]
    assert all(ocv_V(PACK, a) < ocv_V(PACK, b) for a, b in zip(socs, socs[1:], strict=False))


def test_terminal_voltage_solves_v_equals_e_minus_ir_with_p_equals_vi():
    E, R, P = 11.4, 0.045, 57.0
    V, current = terminal(E, R, P)
    # by hand: I = (E - sqrt(E^2 - 4 R P)) / (2 R) = (11.4 - sqrt(129.96 - 10.26)) / 0.09
    assert current == pytest.approx((11.4 - math.sqrt(119.7)) / 0.09, rel=1e-12)
    assert V == pytest.approx(E - current * R) and V * current == pytest.approx(P)
    assert terminal(E, 0.0, P) == (E, P / E)  # R = 0: I = P / E
    V, current = terminal(E, R, 1e6)  # beyond the peak power E^2 / (4 R): the peak point
    assert current == pytest.approx(E / (2 * R)) and V == pytest.approx(E / 2)


def test_energy_drawn_is_the_integral_of_power_and_charge_of_current():
    """A load ramping 10 -> 70 W over 60 s: energy drawn = integral P dt = 2400 J by hand;
    the charge drawn lowers the state of charge by charge / C; V I = P every step."""
    b = Battery(PACK, soc=0.9)
    dt, n = 0.001, 60_000
    for k in range(n):
        b.step(10.0 + 60.0 * k / n, dt)
        assert b.voltage_V * b.current_A == pytest.approx(b.power_W)
    assert b.energy_drawn_J == pytest.approx(2400.0, rel=1e-4)
    assert b.soc == pytest.approx(0.9 - b.charge_drawn_As / (1500 * 3.6), rel=1e-12)
    # the charge by hand: I ~ P / V with V between the OCV at start and end (R I small)
    assert 2400 / ocv_V(PACK, 0.9) < b.charge_drawn_As < 2400 / (ocv_V(PACK, b.soc) - 0.3)


def test_hover_drain_of_the_airframes_packs_is_10_to_25_minutes():
    """Each airframe's pack hovers from full to PX4's 15 % low threshold in 10-25 min."""
    for name in ("quad_x", "quad_plus", "hexa_x", "octo_x", "x8"):
        af = load_airframe(ROOT / f"params/airframes/{name}.toml")
        b = Battery(af.battery)
        t, P = 0.0, hover_power_W(af)
        while b.soc > 0.15:
            b.step(P, 1.0)
            t += 1.0
        assert 10 * 60 < t < 25 * 60, (name, t / 60)


def test_rotor_power_is_drag_torque_times_speed_over_efficiency():
    w = (200.0, 210.0, 220.0, 230.0)
    shaft = sum(7.5e-7 * x**2 * x for x in w)  # tau_i w_i, tau = ktau w^2 (10)
    assert electrical_power_W(PACK, QUAD.actuator, w) == pytest.approx(shaft / 0.7 + 2.0)
    with pytest.raises(ValueError, match="rotor speeds"):
        electrical_power_W(PACK, RIG.actuator, (1.0,) * 4)


def test_battery_table_is_optional_and_checked(tmp_path):
    assert RIG.battery is None and QUAD.battery == PACK
    text = (ROOT / "params/airframes/quad_x.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("cell_empty_V = 3.3", "cell_empty_V = 4.5"))
    with pytest.raises(ParamsError, match=r"battery\.cell_empty_V: must be in \[0\.5, 5\]|"
                       r"battery\.cell_full_V: must be > cell_empty_V"):  # fmt: skip
        load_airframe(bad)
    bad.write_text(text.replace("cells = 3 ", "cells = 3.5 "))
    with pytest.raises(ParamsError, match=r"battery\.cells: must be an integer in \[1, 16\]"):
        load_airframe(bad)
    bad.write_text(text.replace("efficiency = 0.7", "efficiency = 0.0"))
    with pytest.raises(ParamsError, match=r"battery\.efficiency: must be in \(0, 1\]"):
        load_airframe(bad)


# --------------------------------------------------------------------------- the vehicle


def test_sim_reports_the_pack_and_the_rig_a_bench_supply():
    v = SimVehicle(QUAD, initial_altitude_m=2.0, battery_soc=0.5)
    v.battery.step(60.0, 0.001)
    (bs,) = v.emit("BATTERY_STATUS", 0.0)
    (ss,) = v.emit("SYS_STATUS", 0.0)
    assert bs.voltages[:3] == [round(v.battery.voltage_V / 3 * 1000)] * 3
    assert bs.voltages[3:] == [U16] * 7 and bs.battery_remaining == 50
    assert bs.current_battery == round(v.battery.current_A * 100) and bs.type == 1  # LIPO
    assert abs(ss.voltage_battery - sum(bs.voltages[:3])) <= 2
    assert ss.battery_remaining == 50 and ss.current_battery == bs.current_battery
    r = SimVehicle(RIG, dt_s=0.002)
    (bs,) = r.emit("BATTERY_STATUS", 0.0)
    assert bs.voltages == [24000] + [U16] * 9 and bs.type == mavlink.MAV_BATTERY_TYPE_UNKNOWN
    assert (bs.battery_remaining, bs.current_battery, bs.current_consumed) == (-1, -1, -1)
    (ss,) = r.emit("SYS_STATUS", 0.0)
    assert (ss.voltage_battery, ss.current_battery, ss.battery_remaining) == (24000, -1, -1)


# --------------------------------------------------------------------------- the controller


def _status(cells, current=500, remaining=50, **kw):
    args = dict(temperature=32767, current_consumed=100, energy_consumed=50, time_remaining=0)
    args.update(kw)
    return ENC.battery_status_encode(
        0, 1, 1, args["temperature"], list(cells) + [U16] * (10 - len(cells)), current,
        args["current_consumed"], args["energy_consumed"], remaining, args["time_remaining"],
    )  # fmt: skip


def test_battery_status_is_read_and_bad_values_are_unknown():
    r = read_battery_status(_status([3800, 3800, 3800]))
    assert (r.voltage_V, r.current_A, r.remaining, r.bad) == (11.4, 5.0, 0.5, False)
    r = read_battery_status(_status([U16] * 10, current=-1, remaining=-1))  # all unknown
    assert math.isnan(r.voltage_V) and math.isnan(r.current_A) and r.remaining is None
    assert not r.bad
    for bad in (_status([3800], remaining=101), _status([3800], remaining=-5),
                _status([3800], current=-300), _status([60000, 60000, 60000, 60000])):  # fmt: skip
        r = read_battery_status(bad)
        assert r.bad, bad
    assert read_battery_status(_status([3800], remaining=101)).remaining is None


def _run(levels, action=LowBatteryAction.RTL, mode=Mode.OFFBOARD, on_ground=False):
    f, s = Failsafes(), ServiceSettings(low_battery_action=action)
    out = []
    for remaining in levels:
        x = FailsafeInputs(mode, 0.0, (0.0, 0.0, 2.0), on_ground, 0.0, battery_remaining=remaining)
        a = f.battery(x, s)
        out.append(None if a is None else (a.mode, a.text))
    return out, f


def test_battery_failsafe_acts_once_per_level_with_px4s_texts():
    out, f = _run([0.5, 0.16, 0.14, 0.13, 0.16, 0.14, 0.06, 0.06, 0.04, 0.03, None])
    assert out == [
        None, None, (None, "Low battery level! Return advised"), None,
        None, None,  # back above 0.15 in the air (voltage recovery): no second warning
        (Mode.AUTO_RTL, "Critical battery level!, executing RTL"), None,
        (Mode.AUTO_LAND, "Dangerous battery level!, landing"), None, None,
    ]  # fmt: skip
    assert f.critical
    out, _ = _run([0.06], LowBatteryAction.LAND)
    assert out == [(Mode.AUTO_LAND, "Critical battery level!, landing")]
    out, _ = _run([0.06, 0.04], LowBatteryAction.WARNING)
    assert out == [(None, "Critical battery level!, landing advised"),
                   (None, "Dangerous battery level!, please land!")]  # fmt: skip
    out, _ = _run([0.06], mode=Mode.AUTO_LAND)  # already landing: no RTL
    assert out == [(None, "Critical battery level!, executing RTL")]
    out, f = _run([0.06], on_ground=True)
    assert out[0][0] is None  # warned, no mode change on the ground
    x = FailsafeInputs(Mode.AUTO_LOITER, 0.0, (0.0, 0.0, 0.0), True, 0.0, battery_remaining=0.9)
    assert f.battery(x, ServiceSettings()) is None and f.battery_level == 0  # a fresh pack


# --------------------------------------------------------------------------- lockstep


def test_lockstep_hover_drains_the_pack_through_low_and_critical_to_rtl(procs, tmp_path):
    """quad_x hovering at 1 m in lockstep on its pack scaled to 4.5 % (67.5 mAh) at 15.5 %:
    the controller forwards BATTERY_STATUS (voltage and remaining falling, current = hover
    power / voltage), warns at BAT_LOW_THR, returns (RTL, COM_LOW_BAT_ACT 3) at BAT_CRIT_THR
    (~4 s of sim time) and lands at BAT_EMERGEN_THR (0.03 here, so that the return lasts
    ~2 s of sim time: HEARTBEAT at 20 Hz wall time shows it)."""
    veh_port, gcs_port = free_udp_port(), free_udp_port()
    stats, service = tmp_path / "stats.json", tmp_path / "service.toml"
    text = (ROOT / "params/service.toml").read_text()
    service.write_text(text.replace("BAT_EMERGEN_THR = 0.05", "BAT_EMERGEN_THR = 0.03"))
    procs.start(
        "sim",
        ["sim", "--lockstep", "--endpoint", f"udpin:127.0.0.1:{veh_port}"]
        + ["--battery-soc", "0.155", "--battery-scale", "0.045"],
    )
    procs.start(
        "ctl",
        ["run", "--lockstep", "--vehicle", f"udpout:127.0.0.1:{veh_port}"]
        + ["--gcs", f"udpin:127.0.0.1:{gcs_port}", "--stats-json", str(stats)]
        + ["--service", str(service)],
    )
    gcs = Gcs(gcs_port)
    reports, modes = [], []

    def until(mode):
        def cond(m):
            if m.get_type() == "BATTERY_STATUS":
                reports.append(m)
                return False
            if m.get_srcSystem() != 1:
                return False
            modes.append(Mode.from_custom_mode(m.custom_mode))
            return modes[-1] is mode

        return cond

    try:
        assert gcs.recv(["LOCAL_POSITION_NED"], 20) is not None, procs.output("ctl")
        # HEARTBEAT (the mode) at 20 Hz of wall time: lockstep runs several times faster than
        # real time, and at 1 Hz the ~2 s of sim time in RTL could fall between two
        ack = gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 50_000)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED, gcs.texts
        first = gcs.recv(["BATTERY_STATUS"], 20)  # before arming: the pack as it starts
        assert first is not None and first.battery_remaining == 16, first  # 15.5 %
        reports.append(first)
        gcs.target(0.0, 0.0, -1.0)
        assert gcs.arm().result == mavlink.MAV_RESULT_ACCEPTED
        kinds = ["HEARTBEAT", "BATTERY_STATUS"]
        rtl = gcs.recv(kinds, 90, cond=until(Mode.AUTO_RTL))
        assert rtl is not None, (gcs.texts, [r.battery_remaining for r in reports])
        land = gcs.recv(kinds, 60, cond=until(Mode.AUTO_LAND))
        assert land is not None, (gcs.texts, modes, [r.battery_remaining for r in reports])
        # the 1 Hz report after the switch (the one before it may predate the step)
        last = gcs.recv(["BATTERY_STATUS"], 10)
        assert last is not None, gcs.texts
        reports.append(last)
    finally:
        gcs.conn.close()
        procs.kill("ctl", signal.SIGTERM)
        procs.kill("sim", signal.SIGTERM)
    assert_no_errors(stats)
    texts = gcs.texts
    low = texts.index("Low battery level! Return advised")
    crit = texts.index("Critical battery level!, executing RTL")
    emergency = texts.index("Dangerous battery level!, landing")
    assert low < crit < emergency and texts.count(texts[low]) == 1, texts
    assert modes.index(Mode.AUTO_RTL) < modes.index(Mode.AUTO_LAND)
    remaining = [r.battery_remaining for r in reports]
    volts = [r.voltages[0] / 1000 for r in reports]
    assert remaining[0] >= 15 and remaining[-1] <= 3, remaining
    assert all(b <= a for a, b in zip(remaining, remaining[1:], strict=False)), remaining
    assert volts[-1] < volts[0] and all(r.voltages[1:] == [U16] * 9 for r in reports)
    # hovering at 1 m (after the climb, before the return): I = P / V within 5 %
    P = hover_power_W(QUAD)
    steady = [r for r in reports if 12 >= r.battery_remaining >= 8]
    assert steady, remaining
    for r in steady:
        current = r.current_battery / 100
        assert current == pytest.approx(P / (r.voltages[0] / 1000), rel=0.05), (current, P)


def test_controller_forwards_the_report_with_unknowns_as_mavlinks_unknowns():
    """The controller's BATTERY_STATUS / SYS_STATUS from the vehicle's report: the pack's
    figures and the failsafe's charge_state; the bench supply and NaN fields as unknown."""
    gains = load_gains(ROOT / "params/gains/flight.toml")
    ap = Autopilot(4, Home(0.0, 0.0, 0.0), ParameterServer(gains))
    state = VehicleState(1.0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0, 0, 0))

    def sent():
        (bs,) = encode_stream(ap, STREAMS["BATTERY_STATUS"], state, (0.0,) * 4)
        (ss,) = encode_stream(ap, STREAMS["SYS_STATUS"], state, (0.0,) * 4)
        return bs, ss

    assert encode_stream(ap, STREAMS["BATTERY_STATUS"], state, (0.0,) * 4) == []  # none yet
    ap.battery = read_battery_status(_status([3800, 3800, 3800], current=512, remaining=6))
    ap.failsafes.battery_level = 2
    bs, ss = sent()
    assert bs.voltages == [11400] + [U16] * 9 and bs.current_battery == 512
    assert (
        bs.battery_remaining == 6 and bs.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
    )
    assert (ss.voltage_battery, ss.current_battery, ss.battery_remaining) == (11400, 512, 6)
    bench = ENC.battery_status_encode(
        0, 1, 0, 32767, [24000] + [U16] * 9, -1, -1, -1, -1, 0, 0, (0, 0, 0, 0), 0, 0
    )
    ap.battery = read_battery_status(bench)
    bs, ss = sent()
    assert bs.voltages[0] == 24000 and bs.type == mavlink.MAV_BATTERY_TYPE_UNKNOWN
    assert (bs.current_battery, bs.battery_remaining, bs.current_consumed) == (-1, -1, -1)
    assert bs.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_UNDEFINED
    assert (ss.voltage_battery, ss.current_battery, ss.battery_remaining) == (24000, -1, -1)
    ap.battery = read_battery_status(_status([U16] * 10, current=-1, remaining=-1))
    bs, ss = sent()
    assert bs.voltages[0] == U16 and ss.voltage_battery == U16
