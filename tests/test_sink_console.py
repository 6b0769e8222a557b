"""Console sink and progress bar: readable alert lines, no status spam when not on a terminal."""

from __future__ import annotations

import io
import math

import pytest

from uavfdd.sinks.console import ConsoleSink, ProgressBar, format_alert, format_estimate, format_status


class TtyBuffer(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_format_alert_units(payload_factory):
    a = payload_factory["alert"]
    assert format_alert(a()) == "12.34 s sys1 RAISED airspeed bias +4.8 ± 0.3 m/s (p=0.99)"
    line = format_alert(a(sensor="aoa", bias=math.radians(2.0), bias_sigma=math.radians(0.1), state="cleared"))
    assert line == "12.34 s sys1 CLEARED aoa bias +2.0 ± 0.1 deg (p=0.99)"
    assert "bias ? ± ?" in format_alert({"sensor": "sideslip"})


def test_format_estimate_and_status(payload_factory):
    e = format_estimate(payload_factory["estimate"]())
    assert e.startswith("12.50 s sys1 estimate active V=55.0 m/s") and "p_af=0.10" in e
    s = format_status(payload_factory["status"]())
    assert s == "10.00 s sys1 status monitoring 10.0 Hz queue 2"
    assert format_status({"vehicle": "sys2", "t_boot": 1.0, "state": "waiting"}) == "1.00 s sys2 status waiting"


def test_non_tty_prints_only_alert_lines(payload_factory):
    out = io.StringIO()
    sink = ConsoleSink(out, interval_s=0.0)
    for i in range(50):
        sink.on_estimate(payload_factory["estimate"](t_boot=i * 0.1))
        sink.on_status(payload_factory["status"](t_boot=i * 0.1))
    sink.on_alert(payload_factory["alert"](state="raised"))
    sink.on_status({"vehicle": "sys1"})  # missing keys are fine
    sink.on_alert(payload_factory["alert"](state="cleared", t_boot=20.0))
    sink.close()
    text = out.getvalue()
    assert "\r" not in text
    assert text.splitlines() == [
        "12.34 s sys1 RAISED airspeed bias +4.8 ± 0.3 m/s (p=0.99)",
        "20.00 s sys1 CLEARED airspeed bias +4.8 ± 0.3 m/s (p=0.99)",
    ]


def test_tty_status_line_is_rate_limited(payload_factory):
    out = TtyBuffer()
    clock = iter(i * 0.1 for i in range(10**6))
    sink = ConsoleSink(out, interval_s=0.5, clock=lambda: next(clock))
    for i in range(20):
        sink.on_estimate(payload_factory["estimate"](t_boot=i * 0.1, p_af=0.2))
    sink.on_status(payload_factory["status"]())
    redraws = out.getvalue().count("\r")
    assert 1 <= redraws <= 6  # about one redraw per 0.5 s of (fake) host time, not one per estimate
    sink.on_alert(payload_factory["alert"]())
    sink.close()
    text = out.getvalue()
    assert "\n12.34 s sys1 RAISED airspeed" in text.replace("\r", "\n")
    assert "sys1 t=" in sink.status_line() and "ALERT airspeed" in sink.status_line()
    assert "q=2" in sink.status_line() and "10.0Hz" in sink.status_line()


def test_progress_bar():
    silent = io.StringIO()
    with ProgressBar(100, silent) as pb:
        pb.update(50, 1000)
    assert silent.getvalue() == ""
    out = TtyBuffer()
    t = iter([0.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0])
    pb = ProgressBar(100, out, interval_s=0.0, clock=lambda: next(t))
    pb.update(25, 1000)  # 1 s elapsed, 25 % done → 1000 samples/s, ETA 3 s
    assert out.getvalue().startswith("\rreplay [") and "25.0% 1,000 samples/s ETA 3s" in out.getvalue()
    pb.close()
    assert out.getvalue().endswith("\n")
    with pytest.raises(ValueError):
        ProgressBar(0)


def test_stuck_and_drift_alerts_show_their_kind_not_a_zero_bias(payload_factory):
    from uavfdd.payloads import dumps
    from uavfdd.sinks.subscriber import format_message

    stuck = payload_factory["alert"](sensor="aoa", kind="stuck", bias=0.0, p_fault=0.0,
                                     message="aoa stuck: reading frozen, +0.04 deg off the estimate")
    line = format_alert(stuck)
    assert line == "12.34 s sys1 RAISED aoa stuck: reading frozen, +0.04 deg off the estimate"
    assert "p=" not in line and "bias +0.0" not in line
    drift = payload_factory["alert"](kind="drift", message="airspeed drift against the GNSS wind triangle: "
                                     "reads -3.1 m/s ± 0.40")
    assert "airspeed drift against the GNSS wind triangle" in format_alert(drift)
    # uavfdd subscribe prints what the console prints
    assert format_message("uavfdd/sys1/alert", dumps(stuck)) == line


def test_notices_and_link_health_on_a_pipe(payload_factory):
    from uavfdd.monitor.notices import ERROR, WARNING, Notice

    out = io.StringIO()
    now = [0.0]
    sink = ConsoleSink(out, clock=lambda: now[0])
    for k in range(25):  # waiting, posted once a second: a line every 10 s on a pipe
        now[0] = float(k)
        sink.on_notice(Notice("waiting", f"waiting for a heartbeat on udpin:0.0.0.0:14550, {k} s", ongoing=True))
    sink.on_notice(Notice("waiting", "heartbeat from sys1 on udpin:0.0.0.0:14550 after 24.0 s"))
    sink.on_notice(Notice("link sys1", "link lost: no telemetry from sys1 for 3 s", WARNING))
    sink.on_notice(Notice("sink", "sink mcap raw failed: No space left on device", ERROR))
    lines = out.getvalue().splitlines()
    assert lines == [
        "waiting for a heartbeat on udpin:0.0.0.0:14550, 0 s",
        "waiting for a heartbeat on udpin:0.0.0.0:14550, 10 s",
        "waiting for a heartbeat on udpin:0.0.0.0:14550, 20 s",
        "heartbeat from sys1 on udpin:0.0.0.0:14550 after 24.0 s",
        "warning: link lost: no telemetry from sys1 for 3 s",
        "error: sink mcap raw failed: No space left on device",
    ]
    quiet = io.StringIO()
    errors_only = ConsoleSink(quiet, errors_only=True)
    errors_only.on_notice(Notice("waiting", "waiting for a heartbeat", ongoing=True))
    errors_only.on_alert(payload_factory["alert"]())
    errors_only.on_notice(Notice("sink", "disk full", ERROR))
    assert quiet.getvalue() == "error: disk full\n"


def test_tty_status_line_says_link_lost_and_shows_link_health(payload_factory):
    from uavfdd.monitor.notices import WARNING, Notice

    out = TtyBuffer()
    sink = ConsoleSink(out, interval_s=0.0, clock=lambda: 0.0)
    link = {"state": "up", "telemetry_gap": False,
            "stats": {"received": 1650, "lost": 13, "loss_pct": 0.78, "rate_hz": 157.0}}
    sink.on_estimate(payload_factory["estimate"]())
    sink.on_status(payload_factory["status"](link=link))
    assert "link 1,650 pkts, 13 lost (0.8 %), 157/s" in sink.status_line() and sink.status_line().endswith(" ok")
    sink.on_status(payload_factory["status"](link={**link, "telemetry_gap": True},
                                             message="link lost: no telemetry from sys1 for 3 s"))
    sink.on_notice(Notice("link sys1", "LINK LOST: no telemetry from sys1 for 8 s", WARNING, ongoing=True))
    line = sink.status_line()
    assert " LINK LOST" in line and "no telemetry from sys1 for 8 s" in line and not line.endswith(" ok")
    assert "LINK LOST: no telemetry from sys1 for 8 s" in out.getvalue().rsplit("\r", 1)[-1]
    sink.on_notice(Notice("link sys1", "link regained: telemetry from sys1 again after 8.4 s"))
    assert "no telemetry from sys1 for 8 s" not in sink.status_line()
