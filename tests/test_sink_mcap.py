"""MCAP sink: real files read back with the mcap reader; SIGKILL + recovery in a real subprocess."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap

import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from uavfdd import payloads
from uavfdd.samples import RawMessage
from uavfdd.sinks.mcap_sink import McapSettings, McapSink, recover


def read_all(path, log_time_order=True):
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        msgs = [(s, c, m) for s, c, m in reader.iter_messages(log_time_order=log_time_order)]
    return summary, msgs


def test_channels_schemas_times_and_payloads(tmp_path, payload_factory):
    path = tmp_path / "f.mcap"
    sink = McapSink(McapSettings(path=str(path)))
    est = payload_factory["estimate"](t_boot=12.5)
    est_nan = payload_factory["estimate"](t_boot=12.6, p_af=float("nan"))
    alert = payload_factory["alert"](t_boot=12.34)
    cleared = payload_factory["alert"](t_boot=20.0, state="cleared")
    status = payload_factory["status"](t_boot=10.0)
    raw = RawMessage(
        t=11.0,
        sysid=1,
        name="VFR_HUD",
        fields={"mavpackettype": "VFR_HUD", "airspeed": 54.5, "groundspeed": float("nan"), "heading": 90},
        host_time=1700000000.25,
        compid=1,
    )
    for fn, p in ((sink.on_status, status), (sink.on_estimate, est), (sink.on_estimate, est_nan)):
        fn(p)
    sink.on_alert(alert)
    sink.on_alert(cleared)
    sink.on_raw(raw)
    sink.close()
    sink.close()  # idempotent
    sink.on_estimate(est)  # after close: ignored, no exception

    summary, msgs = read_all(path)
    # status + its link record + its log line, 2 estimates + 2 plot records, 2 alerts + 2 log lines, 1 raw
    assert summary is not None and summary.statistics.message_count == 12
    topics = {c.topic: (s.name, s.encoding, c.message_encoding) for s, c, _ in msgs}
    assert topics == {
        "/uavfdd/status": ("uavfdd.Status", "jsonschema", "json"),
        "/uavfdd/link": ("uavfdd.Link", "jsonschema", "json"),
        "/uavfdd/estimate": ("uavfdd.Estimate", "jsonschema", "json"),
        "/uavfdd/plot": ("uavfdd.Plot", "jsonschema", "json"),
        "/uavfdd/alert": ("uavfdd.Alert", "jsonschema", "json"),
        "/uavfdd/log": ("foxglove.Log", "protobuf", "protobuf"),  # the SDK's own schema
        "/mavlink/VFR_HUD": ("mavlink.VFR_HUD", "jsonschema", "json"),
    }
    # schema bodies are the contract schemas
    for s, c, _ in msgs:
        if c.topic.rsplit("/", 1)[1] in payloads.SCHEMAS:
            assert json.loads(s.data) == payloads.SCHEMAS[c.topic.rsplit("/", 1)[1]]
    # every chunk zstd-compressed
    assert summary.chunk_indexes and all(ci.compression == "zstd" for ci in summary.chunk_indexes)
    # log time = publish time = t_boot in ns
    assert all(m.log_time == m.publish_time for _, _, m in msgs)
    by_topic: dict[str, list] = {}
    for _, c, m in msgs:
        by_topic.setdefault(c.topic, []).append(m)
    assert [m.log_time for m in by_topic["/uavfdd/estimate"]] == [12_500_000_000, 12_600_000_000]
    assert by_topic["/uavfdd/alert"][0].log_time == 12_340_000_000
    # JSON identical to what was passed, NaN -> null
    assert json.loads(by_topic["/uavfdd/estimate"][0].data) == est
    assert by_topic["/uavfdd/estimate"][0].data == payloads.dumps(est)
    decoded_nan = json.loads(by_topic["/uavfdd/estimate"][1].data)
    assert decoded_nan["p_af"] is None and decoded_nan["p_nf"] == 0.9
    assert [json.loads(m.data) for m in by_topic["/uavfdd/alert"]] == [alert, cleared]
    assert json.loads(by_topic["/uavfdd/status"][0].data) == status
    logs = [decode_log(m) for m in by_topic["/uavfdd/log"]]
    # the status line first (t 10 s), then the alert raised (ERROR: a biased sensor) and cleared (INFO)
    assert [lg.level for lg in logs] == [2, 4, 2]
    assert (logs[1].timestamp.seconds, logs[1].timestamp.nanos) == (12, 340_000_000)
    assert logs[1].message == alert["message"] and logs[1].name == "uavfdd/sys1"
    hud = json.loads(by_topic["/mavlink/VFR_HUD"][0].data)
    assert hud["airspeed"] == 54.5 and hud["groundspeed"] is None and hud["_sysid"] == 1 and hud["_compid"] == 1
    assert hud["_host_time"] == 1700000000.25
    assert by_topic["/mavlink/VFR_HUD"][0].log_time == 11_000_000_000


def decode_log(message):
    """A ``foxglove.Log`` message (protobuf, the SDK's schema) decoded from its MCAP record."""
    from foxglove.messages import Log
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    schema = Log.get_schema()
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    return cls.FromString(message.data)


def test_bad_times_counted_and_reboot_kept(tmp_path, payload_factory):
    path = tmp_path / "r.mcap"
    sink = McapSink(McapSettings(path=str(path), raw_telemetry=False))
    for t in (100.0, 101.0, 2.0, 3.0):  # reboot between 101 and 2
        sink.on_estimate(payload_factory["estimate"](t_boot=t))
    sink.on_estimate(payload_factory["estimate"](t_boot=float("nan")))
    sink.on_estimate({"vehicle": "sys1"})  # no t_boot at all
    sink.on_raw(RawMessage(t=1.0, sysid=1, name="HEARTBEAT"))  # raw disabled
    assert sink.stats["time_regressions"] == 1 and sink.stats["bad_time"] == 2
    sink.close()
    _, msgs = read_all(path, log_time_order=False)
    assert [m.log_time / 1e9 for _, c, m in msgs if c.topic == "/uavfdd/estimate"] == [100.0, 101.0, 2.0, 3.0]


def test_settings_validation():
    with pytest.raises(ValueError, match="compression"):
        McapSettings(path="x", compression="gzip")
    with pytest.raises(ValueError, match="path"):
        McapSink(McapSettings())


def test_periodic_flush_makes_chunks_readable_before_close(tmp_path, payload_factory):
    """With a fake host clock stepping 1 s per call, data reaches the file without close()."""
    ticks = iter(range(10**6))
    path = tmp_path / "p.mcap"
    sink = McapSink(McapSettings(path=str(path), flush_interval_s=5.0), clock=lambda: float(next(ticks)))
    for i in range(20):
        sink.on_estimate(payload_factory["estimate"](t_boot=i * 0.1))
    n = _stream_messages(path)  # unfinished file: read it as a stream
    assert n >= 15  # everything up to the last periodic flush
    sink.close()


def _stream_messages(path, topic="/uavfdd/estimate") -> int:
    """Messages on ``topic`` readable from an unfinished MCAP, read as a stream up to where it ends."""
    n = 0
    ids = set()
    with open(path, "rb") as fh:
        try:
            for rec in StreamReader(fh).records:
                if type(rec).__name__ == "Channel" and rec.topic == topic:
                    ids.add(rec.id)
                n += type(rec).__name__ == "Message" and rec.channel_id in ids
        except Exception:
            pass
    return n


def _on(msgs, topic="/uavfdd/estimate"):
    return [(s, c, m) for s, c, m in msgs if c.topic == topic]


def test_threaded_sink_flushes_when_the_link_goes_quiet(tmp_path, payload_factory):
    """Live MCAP on its own thread: after ``idle_flush_s`` without calls, what came last is in the file
    (no periodic flush can fire here: a one-hour interval); without the idle flush it is not."""
    import time

    from uavfdd.monitor.threaded_sink import ThreadedSink

    counts = {}
    for name, idle in (("idle", 0.2), ("off", 3600.0)):
        path = tmp_path / f"{name}.mcap"
        sink = ThreadedSink(McapSink(McapSettings(path=str(path), flush_interval_s=3600.0)), idle_flush_s=idle)
        for i in range(20):
            sink.on_estimate(payload_factory["estimate"](t_boot=i * 0.1))
        deadline = time.monotonic() + 5.0
        while name == "idle" and sink.idle_flushes == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)
        counts[name] = (_stream_messages(path), sink.idle_flushes)
        sink.close()
        assert len(_on(read_all(path)[1])) == 20  # close still finishes the file
    assert counts["idle"] == (20, 1)  # one flush per quiet spell, not one every timeout
    assert counts["off"] == (0, 0)


def test_close_from_signal_handler_while_writing(tmp_path, payload_factory):
    """A real SIGALRM handler calls close() at an arbitrary point of a write loop; the file is finished."""
    path = tmp_path / "s.mcap"
    sink = McapSink(McapSettings(path=str(path), chunk_size=2048))
    old = signal.signal(signal.SIGALRM, lambda signum, frame: sink.close())
    written = 0
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.05)
        est = payload_factory["estimate"](t_boot=1.0)
        while not sink.closed and written < 5_000_000:
            sink.on_estimate(est)
            written += 1
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert sink.closed
    summary, msgs = read_all(path)
    assert summary is not None and summary.statistics.message_count == len(msgs)
    msgs = _on(msgs)
    assert 0 < len(msgs) <= written
    assert all(m.data == payloads.dumps(est) for _, _, m in msgs)


WRITER = textwrap.dedent(
    """
    import sys
    from uavfdd.sinks.mcap_sink import McapSettings, McapSink
    sink = McapSink(McapSettings(path=sys.argv[1], chunk_size=4096, flush_interval_s=0.01))
    i = 0
    while True:
        sink.on_estimate({"vehicle": "sys1", "t_boot": i * 0.01, "i": i, "pad": "x" * 50})
        i += 1
        if i == 3000:
            sink.flush()
            print("ready", flush=True)
    """
)


def test_sigkill_then_recover_gives_prefix(tmp_path):
    path = tmp_path / "killed.mcap"
    out = tmp_path / "recovered.mcap"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        # it keeps writing; kill it without warning
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    with open(path, "rb") as fh:  # the killed file has no footer: a seeking reader cannot use it
        assert fh.read(8)[1:4] == b"MCA"
    n = recover(path, out)
    summary, msgs = read_all(out, log_time_order=False)
    assert summary is not None and summary.statistics.message_count == n
    assert {c.topic for _, c, _ in msgs} == {"/uavfdd/estimate", "/uavfdd/plot"}
    msgs = _on(msgs)
    assert n >= 2 * 3000 and len(msgs) >= 3000
    idx = [json.loads(m.data)["i"] for _, _, m in msgs]
    assert idx == list(range(len(msgs)))  # a prefix of what was written, in order
    assert all(m.log_time == round(i * 0.01 * 1e9) for i, (_, _, m) in zip(idx, msgs, strict=True))
    assert math.isclose(msgs[-1][2].log_time / 1e9, (len(msgs) - 1) * 0.01, abs_tol=1e-9)


def test_recover_rejects_non_mcap(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"hello world, not mcap at all")
    with pytest.raises(ValueError, match="not an MCAP"):
        recover(bad, tmp_path / "o.mcap")
