"""Zenoh sink: real sessions on 127.0.0.1 (explicit endpoints, multicast scouting off, a port per test)."""

from __future__ import annotations

import contextlib
import json
import os
import queue
import subprocess
import sys
import time

import pytest
import zenoh
from conftest import wait_for

from uavfdd import payloads
from uavfdd.sinks.subscriber import SubscribeOptions, format_message, subscription_keys
from uavfdd.sinks.zenoh_sink import (
    DEFAULT_ENDPOINT,
    ZenohSettings,
    ZenohSink,
    make_zenoh_config,
    open_session,
)


@pytest.fixture
def sink_and_client(zenoh_endpoint):
    sink = ZenohSink(ZenohSettings(listen=(zenoh_endpoint,), estimate_decimation=2))
    client = open_session(ZenohSettings(connect=(zenoh_endpoint,)), "subscriber")
    yield sink, client
    sink.close()
    client.close()


def test_config_defaults_stay_local(tmp_path):
    mon = make_zenoh_config(ZenohSettings(), "monitor")
    assert json.loads(mon.get_json("listen/endpoints")) == [DEFAULT_ENDPOINT]
    assert json.loads(mon.get_json("scouting/multicast/enabled")) is False
    assert json.loads(mon.get_json("mode")) == "peer"
    sub = make_zenoh_config(ZenohSettings(), "subscriber")
    assert json.loads(sub.get_json("connect/endpoints")) == [DEFAULT_ENDPOINT]
    assert json.loads(sub.get_json("listen/endpoints")) == []
    cli = make_zenoh_config(ZenohSettings(mode="client", connect=("tcp/127.0.0.1:1234",)))
    assert json.loads(cli.get_json("mode")) == "client"
    assert json.loads(cli.get_json("listen/endpoints")) == []
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "peer", listen: { endpoints: ["tcp/127.0.0.1:4242"] } }')
    from_file = make_zenoh_config(ZenohSettings(config_file=str(f), connect=("tcp/127.0.0.1:4243",)))
    assert json.loads(from_file.get_json("listen/endpoints")) == ["tcp/127.0.0.1:4242"]
    assert json.loads(from_file.get_json("connect/endpoints")) == ["tcp/127.0.0.1:4243"]
    with pytest.raises(ValueError):
        ZenohSettings(mode="bogus")
    with pytest.raises(ValueError):
        ZenohSettings(listen=("127.0.0.1:7447",))


def test_publish_alert_estimate_status(sink_and_client, payload_factory):
    sink, client = sink_and_client
    got: queue.SimpleQueue = queue.SimpleQueue()
    subs = [
        client.declare_subscriber(k, lambda s: got.put((str(s.key_expr), s.payload.to_bytes(), str(s.encoding))))
        for k in ("uavfdd/*/alert", "uavfdd/*/estimate", "uavfdd/*/status")
    ]
    status = payload_factory["status"]()
    sink.on_status(status)  # first payload declares sys1's publishers
    assert wait_for(lambda: all(sink.has_subscribers("sys1", k) for k in ("alert", "estimate", "status")))
    alert = payload_factory["alert"]()
    estimates = [payload_factory["estimate"](t_boot=1.0 + 0.1 * i) for i in range(5)]
    est_nan = payload_factory["estimate"](t_boot=2.0, p_af=float("nan"))
    sink.on_alert(alert)
    for e in estimates:
        sink.on_estimate(e)
    sink.on_estimate(est_nan)  # 6th estimate: dropped by decimation 2
    sink.on_status(status)
    # the first status went out before the route to the subscriber was confirmed, so it may or may not
    # arrive; everything published after has to (alert, 3 decimated estimates, the second status)
    received = []
    deadline = time.monotonic() + 15.0

    def have_all() -> bool:
        keys = [k for k, _, _ in received]
        return ("uavfdd/sys1/alert" in keys and keys.count("uavfdd/sys1/estimate") >= 3
                and keys.count("uavfdd/sys1/status") >= 1)

    while not have_all() and time.monotonic() < deadline:
        with contextlib.suppress(queue.Empty):
            received.append(got.get(timeout=0.5))
    with contextlib.suppress(queue.Empty):
        while True:
            received.append(got.get(timeout=0.3))
    for s in subs:
        s.undeclare()
    by_key: dict[str, list] = {}
    for key, data, enc in received:
        assert enc.startswith("application/json")
        by_key.setdefault(key, []).append(data)
    assert by_key["uavfdd/sys1/alert"] == [payloads.dumps(alert)]
    assert [json.loads(d) for d in by_key["uavfdd/sys1/estimate"]] == [estimates[0], estimates[2], estimates[4]]
    assert [json.loads(d) for d in by_key["uavfdd/sys1/status"]] in ([status], [status, status])
    assert sink.stats["publish_errors"] == 0


def test_state_query_and_liveliness(zenoh_endpoint, payload_factory):
    sink = ZenohSink(ZenohSettings(listen=(zenoh_endpoint,)))
    client = open_session(ZenohSettings(connect=(zenoh_endpoint,)), "subscriber")
    try:
        est = payload_factory["estimate"](t_boot=5.0, p_af=float("nan"))
        sink.on_estimate(payload_factory["estimate"](t_boot=4.9))
        sink.on_estimate(est)
        sink.on_alert(payload_factory["alert"](sensor="airspeed"))
        aoa = payload_factory["alert"](sensor="aoa", bias=0.035)
        sink.on_alert(aoa)
        sink.on_alert(payload_factory["alert"](sensor="airspeed", state="cleared", t_boot=30.0))
        sink.on_estimate(payload_factory["estimate"](vehicle="sys2"))

        def alive():
            return sorted(str(r.ok.key_expr) for r in client.liveliness().get("uavfdd/*/alive", timeout=5) if r.ok)

        assert wait_for(lambda: alive() == ["uavfdd/sys1/alive", "uavfdd/sys2/alive"])
        replies = [r for r in client.get("uavfdd/sys1/state", timeout=10)]
        assert len(replies) == 1 and replies[0].ok is not None
        assert str(replies[0].ok.key_expr) == "uavfdd/sys1/state"
        state = json.loads(replies[0].ok.payload.to_bytes())
        expected_est = dict(est, p_af=None)
        assert state == {"estimate": expected_est, "active_alerts": [aoa], "status": None}
        both = sorted(str(r.ok.key_expr) for r in client.get("uavfdd/*/state", timeout=10) if r.ok)
        assert both == ["uavfdd/sys1/state", "uavfdd/sys2/state"]

        # a liveliness subscriber sees the token go away on close
        events: queue.SimpleQueue = queue.SimpleQueue()
        lsub = client.liveliness().declare_subscriber("uavfdd/sys1/alive", lambda s: events.put(s.kind), history=True)
        assert events.get(timeout=10) == zenoh.SampleKind.PUT
        sink.close()
        sink.close()  # idempotent
        sink.on_alert(aoa)  # ignored after close
        assert events.get(timeout=10) == zenoh.SampleKind.DELETE
        assert wait_for(lambda: alive() == [])
        lsub.undeclare()
    finally:
        sink.close()
        client.close()


def test_subscribe_command_subprocess(zenoh_endpoint, payload_factory):
    sink = ZenohSink(ZenohSettings(listen=(zenoh_endpoint,)))
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "uavfdd", "subscribe", "--zenoh-connect", zenoh_endpoint]
    json_proc = subprocess.Popen([*cmd, "--json", "--count", "2", "--timeout", "30"], stdout=subprocess.PIPE, env=env)
    text_proc = subprocess.Popen([*cmd, "--count", "1", "--timeout", "30"], stdout=subprocess.PIPE, env=env, text=True)
    try:
        raised = payload_factory["alert"](bias=4.8, bias_sigma=0.3, p_fault=0.99)
        i = 0
        # publish until both subscribers have what they asked for (they connect in their own time)
        while (json_proc.poll() is None or text_proc.poll() is None) and i < 3000:
            sink.on_alert(dict(raised, t_boot=12.34 + i))
            i += 1
            time.sleep(0.01)
        json_out, _ = json_proc.communicate(timeout=30)
        text_out, _ = text_proc.communicate(timeout=30)
    finally:
        for p in (json_proc, text_proc):
            if p.poll() is None:
                p.kill()
                p.wait()
        sink.close()
    assert json_proc.returncode == 0 and text_proc.returncode == 0
    lines = json_out.decode().splitlines()
    assert len(lines) == 2
    first, second = (json.loads(line) for line in lines)
    assert first == dict(raised, t_boot=first["t_boot"]) and second["t_boot"] == first["t_boot"] + 1
    (line,) = text_out.splitlines()
    assert line.endswith("s sys1 RAISED airspeed bias +4.8 ± 0.3 m/s (p=0.99)")


def test_subscribe_timeout_exit_code(zenoh_endpoint):
    r = subprocess.run(
        [sys.executable, "-m", "uavfdd", "subscribe", "--zenoh-connect", zenoh_endpoint, "--count", "1", "--timeout", "0.5"],
        capture_output=True,
        timeout=60,
    )
    assert r.returncode == 1 and r.stdout == b""
    bad = subprocess.run([sys.executable, "-m", "uavfdd", "subscribe", "--count", "0"], capture_output=True, timeout=60)
    assert bad.returncode == 2 and b"count must be" in bad.stderr


def test_subscriber_helpers(payload_factory):
    assert subscription_keys() == ("uavfdd/*/alert",)
    assert subscription_keys("uavfdd/sys3/alert", estimates=True, status=True) == (
        "uavfdd/sys3/alert",
        "uavfdd/*/estimate",
        "uavfdd/*/status",
    )
    assert format_message("uavfdd/sys1/alert", payloads.dumps(payload_factory["alert"]())).startswith(
        "12.34 s sys1 RAISED airspeed"
    )
    assert format_message("uavfdd/sys1/alert", b"\xff") == "uavfdd/sys1/alert: <1 bytes, not JSON>"
    with pytest.raises(ValueError):
        SubscribeOptions(keys=())


def test_listen_conflict_is_a_clear_error(zenoh_endpoint):
    first = ZenohSink(ZenohSettings(listen=(zenoh_endpoint,)))
    try:
        with pytest.raises(RuntimeError, match="cannot open zenoh session"):
            ZenohSink(ZenohSettings(listen=(zenoh_endpoint,)))
    finally:
        first.close()
