"""Simulated vehicle: tlog read back with pymavlink, units, faults in the right windows, truth file,
real UDP and TCP streams on 127.0.0.1 answering MAV_CMD_SET_MESSAGE_INTERVAL."""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavfdd import atmosphere
from uavfdd.commands import simulate as simulate_cmd
from uavfdd.sim.faults import Fault, parse_fault
from uavfdd.sim.vehicle import SimSettings, build_flight, grid_rate, iter_messages, simulate, truth_file_path

FAULTS = (parse_fault("airspeed:bias:5:10:4"), parse_fault("aoa:bias:12:16:3"))
BASE = SimSettings(profile="uav", turbulence="moderate", duration=20.0, seed=4)


def _free_port(kind=socket.SOCK_DGRAM) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _read(path):
    conn = mavutil.mavlink_connection(str(path))
    by = collections.defaultdict(list)
    while True:
        m = conn.recv_match()
        if m is None:
            break
        by[m.get_type()].append(m)
    conn.close()
    return by


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    clean = simulate(dataclasses.replace(BASE, out=str(d / "clean.tlog")))
    faulty = simulate(dataclasses.replace(BASE, out=str(d / "faulty.tlog"), faults=FAULTS))
    return clean, faulty, _read(d / "clean.tlog"), _read(d / "faulty.tlog")


def _boot_t(m):
    return m.time_usec * 1e-6 if hasattr(m, "time_usec") else m.time_boot_ms * 1e-3


def test_rates_and_clock(logs):
    clean, _, by, _ = logs
    rates = BASE.message_rates()
    assert set(by) == set(rates)
    for name, r in rates.items():
        msgs = by[name]
        # exact counts on the common grid: rate × duration + 1 (the sample at t = 0)
        assert len(msgs) == int(r * BASE.duration) + 1, name
        assert clean.counts[name] == len(msgs)
        if name in ("HEARTBEAT", "VFR_HUD", "AIRSPEED"):
            continue  # no time field
        t = np.array([_boot_t(m) for m in msgs])
        assert t[0] == pytest.approx(BASE.boot_offset_s)
        np.testing.assert_allclose(np.diff(t), 1.0 / r, atol=1.5e-3)  # ms rounding
    # tlog host timestamps: unix_start + t, increasing
    ts = np.array([m._timestamp for m in by["ATTITUDE"]])
    assert ts[0] == pytest.approx(BASE.unix_start)
    assert np.all(np.diff(ts) > 0)
    hb = by["HEARTBEAT"][0]
    assert (hb.type, hb.autopilot) == (mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.get_srcSystem() == 1


def test_mavlink2_frames(logs):
    with open(logs[0].tlog, "rb") as fh:
        head = fh.read(9)
    assert head[8] == 0xFD  # MAVLink 2 magic after the 8-byte timestamp


def test_units_against_truth(logs):
    _, _, by, _ = logs
    flight = build_flight(BASE)
    tr = flight.truth
    grid = tr.rate_hz
    idx = lambda msgs: np.round((np.array([_boot_t(m) for m in msgs]) - BASE.boot_offset_s) * grid).astype(int)  # noqa: E731
    # IMU: mG and mrad/s; noise 0.08 m/s² and 0.005 rad/s. Tolerances: mean within 5 SE, sample std
    # within 4 SE of a std (1/√(2n): 1001 samples → 9 %, 401 AoA samples → 14 %)
    imu = by["SCALED_IMU"]
    k = idx(imu)
    acc = np.array([[m.xacc, m.yacc, m.zacc] for m in imu]) * 9.80665e-3
    gyr = np.array([[m.xgyro, m.ygyro, m.zgyro] for m in imu]) * 1e-3
    err_a = acc - tr.u[k, :3]
    err_g = gyr - tr.u[k, 3:]
    assert np.all(np.abs(err_a.mean(0)) < 5 * 0.08 / np.sqrt(len(k)))
    np.testing.assert_allclose(err_a.std(0), np.sqrt(0.08**2 + 9.80665e-3**2 / 12), rtol=0.09)
    np.testing.assert_allclose(err_g.std(0), np.sqrt(0.005**2 + 1e-6 / 12), rtol=0.09)
    # attitude in rad
    att = by["ATTITUDE"]
    k = idx(att)
    e = np.array([[m.roll, m.pitch, m.yaw] for m in att]) - tr.x[k, 3:]
    e[:, 2] = (e[:, 2] + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(e.std(0), np.radians([0.2, 0.2, 1.0]), rtol=0.09)
    # AOA_SSA in degrees
    aoa = by["AOA_SSA"]
    k = idx(aoa)
    ea = np.radians([m.AOA for m in aoa]) - tr.x[k, 1]
    np.testing.assert_allclose(ea.std(), np.radians(0.25), rtol=0.14)
    # pressure, temperature, position
    sp = by["SCALED_PRESSURE"]
    k = idx(sp)
    np.testing.assert_allclose([m.press_abs * 100 for m in sp], tr.pressure[k], rtol=1e-6)
    np.testing.assert_allclose([m.temperature / 100 + 273.15 for m in sp], tr.temperature[k], atol=0.006)
    gp = by["GLOBAL_POSITION_INT"]
    k = idx(gp)
    np.testing.assert_allclose([m.alt / 1000 for m in gp], tr.alt[k], atol=1e-3)
    np.testing.assert_allclose([m.vx / 100 for m in gp], tr.vel_ned[k, 0], atol=6e-3)
    assert gp[0].lat == round(BASE.home_lat * 1e7)


def test_airspeed_is_eas_and_press_diff_consistent(logs):
    _, _, by, _ = logs
    tr = build_flight(BASE).truth
    vfr, sp, asp = by["VFR_HUD"], by["SCALED_PRESSURE"], by["AIRSPEED"]
    eas = np.array([m.airspeed for m in vfr])
    # press_diff = ½ ρ₀ EAS²: the EAS recovered from it equals VFR_HUD and AIRSPEED (float32: 1e-5)
    eas_q = atmosphere.eas_from_dynamic_pressure(np.array([m.press_diff for m in sp]) * 100)
    np.testing.assert_allclose(eas_q, eas, rtol=1e-5)
    np.testing.assert_allclose([m.airspeed for m in asp], eas, rtol=1e-6)
    np.testing.assert_allclose([m.raw_press for m in asp], [m.press_diff for m in sp], rtol=1e-6)
    assert all(m.flags & mavlink2.AIRSPEED_SENSOR_USING for m in asp)
    # TAS from EAS with press_abs and temperature: truth + noise 0.35 m/s (200 samples: 15 %)
    k = np.round(np.array([m.time_boot_ms * 1e-3 for m in sp]) - BASE.boot_offset_s, 6) * tr.rate_hz
    k = np.round(k).astype(int)
    tas = atmosphere.eas_to_tas(eas, np.array([m.press_abs * 100 for m in sp]), np.array([m.temperature / 100 + 273.15 for m in sp]))
    assert np.std(tas - tr.x[k, 0]) == pytest.approx(0.35, rel=0.15)
    assert np.mean(eas / tas) == pytest.approx(np.sqrt(tr.density[0] / atmosphere.RHO0), abs=1e-3)  # EAS < TAS


def test_faults_visible_in_windows(logs):
    # Same seed with and without faults: identical noise, so the difference is the fault exactly.
    _, _, clean, faulty = logs
    t = np.array([m.time_boot_ms * 1e-3 - BASE.boot_offset_s for m in faulty["SCALED_PRESSURE"]])
    tr = build_flight(BASE).truth
    k = np.round(t * tr.rate_hz).astype(int)
    on = (t >= 5) & (t < 10)
    assert on.sum() == 50
    d_eas = np.array([a.airspeed - b.airspeed for a, b in zip(faulty["VFR_HUD"], clean["VFR_HUD"], strict=True)])
    np.testing.assert_allclose(d_eas[on], 4.0 * np.sqrt(tr.density[k[on]] / atmosphere.RHO0), rtol=1e-5)
    assert np.all(d_eas[~on] == 0)
    d_q = np.array([a.press_diff - b.press_diff for a, b in zip(faulty["SCALED_PRESSURE"], clean["SCALED_PRESSURE"], strict=True)])
    assert np.all(d_q[on] > 0) and np.all(d_q[~on] == 0)
    d_air = np.array([a.airspeed - b.airspeed for a, b in zip(faulty["AIRSPEED"], clean["AIRSPEED"], strict=True)])
    np.testing.assert_allclose(d_air, d_eas, atol=1e-5)
    ta = np.array([m.time_usec * 1e-6 - BASE.boot_offset_s for m in faulty["AOA_SSA"]])
    on_a = (ta >= 12) & (ta < 16)
    assert on_a.sum() == 80
    d_aoa = np.array([a.AOA - b.AOA for a, b in zip(faulty["AOA_SSA"], clean["AOA_SSA"], strict=True)])
    np.testing.assert_allclose(d_aoa[on_a], 3.0, atol=1e-5)
    assert np.all(d_aoa[~on_a] == 0)
    d_ssa = np.array([a.SSA - b.SSA for a, b in zip(faulty["AOA_SSA"], clean["AOA_SSA"], strict=True)])
    assert np.all(d_ssa == 0)
    # the IMU and attitude are untouched
    assert all(a.xacc == b.xacc for a, b in zip(faulty["SCALED_IMU"], clean["SCALED_IMU"], strict=True))


def test_truth_file(logs):
    _, faulty, _, _ = logs
    assert faulty.truth_file == str(truth_file_path(faulty.tlog))
    doc = json.loads(open(faulty.truth_file).read())
    assert doc["boot_offset_s"] == 30.0
    assert doc["profile"] == "uav" and doc["turbulence"] == "moderate" and doc["seed"] == 4
    assert doc["turbulence_params"] == {"L": 200.0, "sigma": 1.5}
    assert doc["faults"] == [
        {"sensor": "airspeed", "kind": "bias", "t_on": 5.0, "t_off": 10.0, "magnitude": 4.0},
        {"sensor": "aoa", "kind": "bias", "t_on": 12.0, "t_off": 16.0, "magnitude": math.radians(3.0)},
    ]
    assert [Fault(**f) for f in doc["faults"]] == list(FAULTS)


def test_paper_profile_and_generator():
    s = SimSettings(profile="paper", turbulence="2", duration=2.0)
    msgs = list(iter_messages(s))
    names = collections.Counter(m.get_type() for _, m in msgs)
    assert names["HIGHRES_IMU"] == 201 and names["AOA_SSA"] == 201 and names["HEARTBEAT"] == 3
    t = [tf for tf, _ in msgs]
    assert t == sorted(t)
    imu = next(m for _, m in msgs if m.get_type() == "HIGHRES_IMU")
    assert imu.zacc == pytest.approx(-9.81 * math.cos(math.radians(2.0)), abs=0.05)  # float SI
    assert grid_rate(50, [50, 20, 10, 5, 1]) == 100
    with pytest.raises(ValueError):
        grid_rate(50, [7.5])


def test_bad_settings():
    with pytest.raises(ValueError):
        SimSettings(profile="glider")
    with pytest.raises(ValueError):
        SimSettings(turbulence="hurricane")
    with pytest.raises(ValueError):
        SimSettings(duration=0)
    with pytest.raises(ValueError):
        SimSettings(rates=(("NOT_A_MESSAGE", 1.0),))
    with pytest.raises(ValueError):
        simulate(SimSettings(duration=1.0, connection="serial:/dev/null"))


def test_udp_stream_with_message_interval():
    port = _free_port()
    rx = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, dialect="ardupilotmega")
    settings = SimSettings(profile="uav", duration=3.0, seed=2, connection=f"udpout:127.0.0.1:{port}", speed=3.0)
    out = {}
    th = threading.Thread(target=lambda: out.setdefault("r", simulate(settings)))
    th.start()
    got = collections.Counter()
    acks = {}
    sent_cmds = False
    deadline = time.monotonic() + 30  # safety net only, not a timing assertion
    while (th.is_alive() or got.total() == 0) and time.monotonic() < deadline:
        m = rx.recv_match(blocking=True, timeout=0.2)
        if m is None:
            continue
        got[m.get_type()] += 1
        if m.get_type() == "COMMAND_ACK":
            acks[m.command] = m.result
        if not sent_cmds:
            sent_cmds = True
            rx.mav.command_long_send(1, 1, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mavlink2.MAVLINK_MSG_ID_AOA_SSA, 1e5, 0, 0, 0, 0, 0)
            rx.mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)  # unknown command
            rx.mav.request_data_stream_send(1, 1, 0, 10, 1)
            rx.write(b"\xfd\x09garbage\x00\x01")  # junk must be tolerated
    th.join(timeout=30)
    rx.close()
    r = out["r"]
    assert not r.interrupted
    assert got["ATTITUDE"] > 100 and got["HEARTBEAT"] >= 2
    assert acks[mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL] == mavlink2.MAV_RESULT_ACCEPTED
    assert acks[31999] == mavlink2.MAV_RESULT_UNSUPPORTED
    assert r.commands["COMMAND_LONG"] == 2 and r.commands["REQUEST_DATA_STREAM"] == 1
    assert r.counts["AOA_SSA"] < 0.75 * (20 * 3 + 1)  # decimated 20 → 10 Hz after the request


def test_tcp_server_like_sitl():
    port = _free_port(socket.SOCK_STREAM)
    settings = SimSettings(duration=2.0, connection=f"tcpin:127.0.0.1:{port}", fast=True, tcp_wait_s=20)
    out = {}
    th = threading.Thread(target=lambda: out.setdefault("r", simulate(settings)))
    th.start()
    for _ in range(400):
        try:
            c = socket.create_connection(("127.0.0.1", port), timeout=5)
            break
        except ConnectionRefusedError:
            time.sleep(0.02)
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    got = collections.Counter()
    c.settimeout(10)
    while True:
        data = c.recv(65536)
        if not data:
            break
        for m in parser.parse_buffer(data) or []:
            got[m.get_type()] += 1
    c.close()
    th.join(timeout=30)
    assert out["r"].counts == dict(got)
    assert got["SCALED_IMU"] == 101


def test_command_line(tmp_path, capsys):
    import argparse

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    simulate_cmd.add_parser(sub)
    out = tmp_path / "cli.tlog"
    args = parser.parse_args(["simulate", "--duration", "2", "--turbulence", "light", "--fault", "aoa:bias:1:2:3", "--out", str(out)])
    assert args.run(args) == 0
    assert out.exists() and truth_file_path(out).exists()
    doc = json.loads(truth_file_path(out).read_text())
    assert doc["faults"][0]["magnitude"] == pytest.approx(math.radians(3))
    args = parser.parse_args(["simulate", "--fault", "aoa:bias:1"])
    assert args.run(args) == 2
    assert "sensor:kind" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# long flights are streamed in segments


def test_truth_in_segments_is_the_same_flight():
    from uavfdd.sim.truth import TruthStream, generate_truth

    whole = generate_truth("uav", 40.0, None, seed=2, rate_hz=100.0)
    parts = list(TruthStream("uav", 40.0, None, seed=2, rate_hz=100.0, segment_s=7.0))
    assert [len(p) for p in parts] == [700] * 5 + [501]
    for name in ("t", "x", "u", "vel_ned"):
        assert np.array_equal(np.concatenate([getattr(p, name) for p in parts]), getattr(whole, name)), name
    # the position is integrated across the joints (trapezoid), to rounding; the altitude follows it
    for name in ("pos_ned", "alt"):
        np.testing.assert_allclose(np.concatenate([getattr(p, name) for p in parts]), getattr(whole, name),
                                   rtol=0, atol=1e-9)
    # turbulence continues across the joints: same random stream, the same filter state carried on
    turb = generate_truth("uav", 40.0, "moderate", seed=2, rate_hz=100.0)
    tparts = list(TruthStream("uav", 40.0, "moderate", seed=2, rate_hz=100.0, segment_s=7.0))
    np.testing.assert_allclose(np.concatenate([p.turbulence_body for p in tparts]), turb.turbulence_body,
                               rtol=0, atol=1e-9)


def test_a_long_flight_is_built_a_segment_at_a_time(monkeypatch):
    """Memory stays flat in the duration: a flight four times longer peaks at about the same memory,
    and a stuck fault that spans a joint keeps the reading it froze at."""
    import tracemalloc

    from uavfdd.sim import vehicle

    monkeypatch.setattr(vehicle, "SEGMENT_S", 20.0)

    def peak(duration: float) -> tuple[int, list[float]]:
        s = SimSettings(duration=duration, seed=3, turbulence="light", faults=(parse_fault("airspeed:stuck:15:55:0"),))
        tracemalloc.start()
        stuck = []
        n = 0
        for seg in vehicle.flight_segments(s):
            t = seg.truth.t
            stuck += list(seg.tas[(t >= 15.0) & (t < 55.0)])
            n += len(seg.truth)
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        assert n == round(duration * 100) + 1
        return top, stuck

    short, _ = peak(60.0)
    long, stuck = peak(240.0)
    assert long < 1.5 * short  # built whole, the longer flight would need four times the memory
    assert len(set(stuck)) == 1 and len(stuck) == 4000  # frozen at one reading across the joints at 20 s and 40 s
    # a flight no longer than a segment is built whole, exactly as before
    s = SimSettings(duration=15.0, seed=3)
    (only,) = vehicle.flight_segments(s)
    assert np.array_equal(only.imu, build_flight(s).imu)
