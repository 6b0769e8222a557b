"""STATUSTEXT sink: texts, rate limiting/coalescing, and a real pymavlink pair over loopback UDP."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil

from uavfdd.sinks.statustext import (
    MAV_SEVERITY_NOTICE,
    MAV_SEVERITY_WARNING,
    STATUSTEXT_MAX,
    StatustextSink,
    alert_text,
)


class StepClock:
    """Deterministic host clock for the rate limiter."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_texts(payload_factory):
    a = payload_factory["alert"]
    assert alert_text(a(sensor="airspeed", bias=4.8)) == "uavfdd: AIRSPEED FAULT +4.8m/s"
    assert alert_text(a(sensor="aoa", bias=math.radians(2.0))) == "uavfdd: AOA FAULT +2.0deg"
    assert alert_text(a(sensor="sideslip", bias=-math.radians(2.04))) == "uavfdd: SIDESLIP FAULT -2.0deg"
    assert alert_text(a(sensor="airspeed", state="cleared")) == "uavfdd: airspeed ok"
    assert alert_text(a(sensor="aoa", bias=None)) == "uavfdd: AOA FAULT"
    long = alert_text(a(vehicle="a-very-long-vehicle-name-indeed-xxxxxxxxxxxx"), include_vehicle=True)
    assert len(long) == STATUSTEXT_MAX


def test_rate_limit_coalesces_flapping(payload_factory):
    sent: list[tuple[int, str]] = []
    clock = StepClock()
    sink = StatustextSink(lambda s, t: sent.append((s, t)), max_per_s=1.0, burst=1, clock=clock)
    a = payload_factory["alert"]
    sink.on_alert(a(state="raised"))
    for _ in range(50):  # flapping within the same instant: nothing more goes out
        sink.on_alert(a(state="cleared"))
        sink.on_alert(a(state="raised"))
    assert sent == [(MAV_SEVERITY_WARNING, "uavfdd: AIRSPEED FAULT +4.8m/s")]
    sink.on_alert(a(state="cleared"))
    assert len(sent) == 1 and sink.pending == 1
    clock.t = 1.0  # a token is back: the latest state (cleared) goes out on the next call
    sink.on_estimate(payload_factory["estimate"]())
    assert sent[-1] == (MAV_SEVERITY_NOTICE, "uavfdd: airspeed ok") and sink.pending == 0
    # flap back and forth and end where the GCS already is: nothing is sent
    sink.on_alert(a(state="raised"))
    sink.on_alert(a(state="cleared"))
    clock.t = 5.0
    sink.flush()
    assert len(sent) == 2 and sink.pending == 0 and sink.stats["coalesced"] >= 1
    # at most 1/s + burst over any horizon
    clock.t = 100.0
    n0 = len(sent)
    for i in range(200):
        clock.t += 0.01
        sink.on_alert(a(state="raised" if i % 2 == 0 else "cleared", sensor="aoa"))
    assert len(sent) - n0 <= 1 + 2  # 2 s elapsed at 1/s, burst 1


def test_close_sends_final_state_and_survives_send_errors(payload_factory):
    sent = []
    clock = StepClock()
    sink = StatustextSink(lambda s, t: sent.append(t), burst=1, clock=clock)
    a = payload_factory["alert"]
    sink.on_alert(a(sensor="airspeed"))
    sink.on_alert(a(sensor="aoa", bias=0.05))
    assert sent == ["uavfdd: AIRSPEED FAULT +4.8m/s"]
    sink.close()
    sink.close()
    assert sent == ["uavfdd: AIRSPEED FAULT +4.8m/s", "uavfdd: AOA FAULT +2.9deg"]

    def broken(sev, text):
        raise OSError("link down")

    bad = StatustextSink(broken)
    bad.on_alert(a())
    assert bad.stats["send_errors"] == 1
    with pytest.raises(TypeError):
        StatustextSink("not callable")  # type: ignore[arg-type]


def test_statustext_over_real_udp(free_udp_port, payload_factory):
    rx = mavutil.mavlink_connection(f"udpin:127.0.0.1:{free_udp_port}", dialect="ardupilotmega")
    tx = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{free_udp_port}", source_system=255, source_component=191, dialect="ardupilotmega"
    )
    try:
        sink = StatustextSink(lambda sev, text: tx.mav.statustext_send(sev, text.encode()))
        sink.on_alert(payload_factory["alert"](state="raised", bias=4.8))
        sink.on_alert(payload_factory["alert"](state="cleared"))
        got = []
        for _ in range(2):
            msg = rx.recv_match(type="STATUSTEXT", blocking=True, timeout=10)
            assert msg is not None
            got.append((msg.severity, msg.text, msg.get_srcSystem()))
        assert got == [
            (MAV_SEVERITY_WARNING, "uavfdd: AIRSPEED FAULT +4.8m/s", 255),
            (MAV_SEVERITY_NOTICE, "uavfdd: airspeed ok", 255),
        ]
    finally:
        tx.close()
        rx.close()
