"""Foxglove: the topics (closed forms of the derived records, log levels, the position from ingest),
the live view as a real WebSocket client sees it, in-process and from a real ``uavfdd replay``
process, against the MCAP that run wrote."""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from helpers_foxglove import FoxgloveClient, decode_sdk
from helpers_mavlink import Encoder, tlog_bytes
from mcap.reader import make_reader

from uavfdd.channels import RAD_TO_DEG
from uavfdd.ingest import BytesSource, Ingester, IngestSettings
from uavfdd.samples import Airspeed, AngleOfAttack, Position
from uavfdd.sinks.foxglove_live import FoxgloveLiveSink, FoxgloveSettings
from uavfdd.sinks.topics import alert_level, link_record, plot_record, status_level

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "logs" / "sample.tlog"


# ---------------------------------------------------------------------------------- the topics
def test_plot_record_is_the_estimate_in_display_units(payload_factory) -> None:
    est = payload_factory["estimate"](x={"V": 21.5, "alpha": 0.05, "beta": -0.01},
                                      f={"V": 4.0, "alpha": 0.02, "beta": None},
                                      f_sigma={"V": 0.5, "alpha": 0.001, "beta": None},
                                      f_weighted={"V": 3.6, "alpha": 0.0, "beta": None},
                                      mdf={"V": 2.1, "alpha": 0.045}, fault=True)
    rec = plot_record(est)
    assert rec["p_nf"] == 0.9 and rec["p_af"] == 0.1 and rec["fault"] == 1
    a = rec["airspeed"]
    assert (a["estimate"], a["f"], a["f_lo"], a["f_hi"], a["f_weighted"], a["mdf"]) == (21.5, 4.0, 3.5, 4.5, 3.6, 2.1)
    aoa = rec["aoa"]
    assert aoa["f"] == pytest.approx(0.02 * RAD_TO_DEG, rel=1e-12)
    assert aoa["f_lo"] == pytest.approx((0.02 - 0.001) * RAD_TO_DEG, rel=1e-12)
    assert aoa["f_hi"] == pytest.approx((0.02 + 0.001) * RAD_TO_DEG, rel=1e-12)
    assert aoa["mdf"] == pytest.approx(0.045 * RAD_TO_DEG, rel=1e-12)
    assert "sideslip" not in rec  # no vane: no sideslip numbers at all


def test_link_record_and_log_levels(payload_factory) -> None:
    st = payload_factory["status"](link={"state": "up", "telemetry_gap": True},
                                   ingest={"counters": {"lost_frames": 12, "bad_crc": 3, "corrupt": 1}})
    rec = link_record(st)
    assert rec["up"] == 0 and rec["lost_frames"] == 12.0 and rec["bad_frames"] == 4.0 and rec["rate_hz"] == 10.0
    assert link_record(payload_factory["status"]())["up"] == 1
    assert int(alert_level({"state": "raised", "kind": "bias"}).value) == 4  # ERROR: the sensor reads wrong
    assert int(alert_level({"state": "raised", "kind": "stuck"}).value) == 4
    assert int(alert_level({"state": "raised", "kind": "drift"}).value) == 3  # WARNING: a slow drift
    assert int(alert_level({"state": "cleared", "kind": "bias"}).value) == 2  # INFO
    assert int(status_level({"message": "link lost: no telemetry from sys1 for 3 s"}).value) == 3
    assert int(status_level({"message": "estimating (airspeed, aoa)"}).value) == 2


def test_position_comes_from_global_position_int_converted_at_the_boundary() -> None:
    enc = Encoder(sysid=3)
    frames = [
        (1.7e9, enc.msg("global_position_int", 10_000, -353632610, 1491652290, 584_120, 100_000, 2200, -150, 30, 9000)),
        (1.7e9, enc.msg("global_position_int", 10_100, 0, 0, 0, 0, 0, 0, 0, 65535)),  # no fix yet: (0, 0)
    ]
    ing = Ingester(IngestSettings())
    items = list(ing.samples(BytesSource(tlog_bytes(frames), prefix=8)))
    (pos,) = [s for s in items if isinstance(s, Position)]
    assert (pos.t, pos.sysid, pos.source) == (10.0, 3, "GLOBAL_POSITION_INT")
    assert pos.lat == pytest.approx(-35.363261, abs=1e-12) and pos.lon == pytest.approx(149.165229, abs=1e-12)
    assert pos.alt == pytest.approx(584.12, abs=1e-9)
    assert ing.stats.dropped["no_fix:GLOBAL_POSITION_INT"] == 1
    assert ing.stats.sources(3)["position"] == "GLOBAL_POSITION_INT"


def test_settings_parse_host_and_port() -> None:
    assert FoxgloveSettings(listen="8765").address() == ("127.0.0.1", 8765)
    assert FoxgloveSettings(listen="0.0.0.0:9000").address() == ("0.0.0.0", 9000)
    assert FoxgloveSettings(listen="[::1]:9000").address() == ("::1", 9000)
    for bad in ("x", "127.0.0.1:", "127.0.0.1:70000", "host:port"):
        with pytest.raises(ValueError, match="HOST"):
            FoxgloveSettings(listen=bad)


# ------------------------------------------------------------------------- the live view, in-process
def test_live_view_streams_each_topic_to_a_websocket_client(payload_factory) -> None:
    sink = FoxgloveLiveSink(FoxgloveSettings(listen="127.0.0.1:0"))
    client = FoxgloveClient(sink.url)
    alert = payload_factory["alert"](t_boot=12.34, kind="bias")

    async def scenario() -> None:
        task = asyncio.create_task(client.run(8.0, until_closed=True))
        for _ in range(100):  # wait until subscribed to the fixed topics
            await asyncio.sleep(0.05)
            if "/uavfdd/alert" in client.topics() and client._subs:
                break
        await asyncio.sleep(0.3)
        sink.on_estimate(payload_factory["estimate"](t_boot=12.5))
        sink.on_alert(alert)
        sink.on_sample(Position(13.0, 1, -35.36, 149.16, 584.0))
        sink.on_sample(AngleOfAttack(13.1, 1, 0.05, source="NAMED_VALUE_FLOAT"))
        sink.on_sample(Airspeed(13.2, 1, tas=23.0))
        for _ in range(100):
            await asyncio.sleep(0.05)
            if len(client.messages) >= 7:
                break
        sink.close()
        await task

    try:
        asyncio.run(scenario())
    finally:
        sink.close()
    assert client.server_info["name"].startswith("uavfdd")
    assert {"/uavfdd/alert", "/uavfdd/estimate", "/uavfdd/status", "/uavfdd/log", "/uavfdd/position",
            "/uavfdd/plot", "/uavfdd/link", "/uavfdd/reading/airspeed"} <= client.topics()
    schemas = {c["topic"]: (c["schemaName"], c["encoding"]) for c in client.channels.values()}
    assert schemas["/uavfdd/log"] == ("foxglove.Log", "protobuf")
    assert schemas["/uavfdd/position"] == ("foxglove.LocationFix", "protobuf")
    assert schemas["/uavfdd/alert"] == ("uavfdd.Alert", "json")
    (got,) = client.on("/uavfdd/alert")
    assert json.loads(got.data) == alert and got.log_time == 12_340_000_000
    (log,) = client.on("/uavfdd/log")
    line = decode_sdk("foxglove.Log", log.data)
    assert line.level == 4 and line.message == alert["message"] and line.name == "uavfdd/sys1"
    (fix,) = client.on("/uavfdd/position")
    loc = decode_sdk("foxglove.LocationFix", fix.data)
    assert (loc.latitude, loc.longitude, loc.altitude, loc.frame_id) == (-35.36, 149.16, 584.0, "sys1")
    assert fix.log_time == 13_000_000_000
    (aoa,) = client.on("/uavfdd/reading/aoa")
    assert json.loads(aoa.data)["value"] == pytest.approx(0.05 * RAD_TO_DEG, rel=1e-12)
    (plot,) = client.on("/uavfdd/plot")
    assert json.loads(plot.data)["airspeed"]["f_hi"] == pytest.approx(0.01 + 0.3, rel=1e-12)


# --------------------------------------------------------------- the live view of a real replay process
def test_replay_with_foxglove_streams_what_the_mcap_records(tmp_path: Path) -> None:
    """``uavfdd replay --speed 8 --foxglove 127.0.0.1:0``: a client that connects while it runs receives,
    on every topic, messages that are exactly (time and bytes) messages of the MCAP the run wrote,
    the alerts among them."""
    mcap = tmp_path / "live.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "uavfdd", "replay", str(SAMPLE), "--speed", "8", "--foxglove", "127.0.0.1:0",
         "--mcap", str(mcap), "--no-zenoh", "--no-console"],
        cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    try:
        url = None
        assert proc.stderr is not None
        for line in proc.stderr:
            if "Foxglove live view on " in line:
                url = line.split("Foxglove live view on ", 1)[1].split()[0]
                break
        assert url is not None and url.startswith("ws://127.0.0.1:")
        client = FoxgloveClient(url)
        asyncio.run(client.run(60.0, until_closed=True))
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    recorded: dict[str, set[tuple[int, bytes]]] = {}
    with mcap.open("rb") as fh:
        for _, channel, message in make_reader(fh).iter_messages():
            recorded.setdefault(channel.topic, set()).add((message.log_time, bytes(message.data)))
    got: dict[str, list[tuple[int, bytes]]] = {}
    for m in client.messages:
        got.setdefault(m.topic, []).append((m.log_time, m.data))
    for topic in ("/uavfdd/estimate", "/uavfdd/plot", "/uavfdd/status", "/uavfdd/alert", "/uavfdd/log",
                  "/uavfdd/position", "/uavfdd/reading/airspeed", "/mavlink/ATTITUDE"):
        assert got.get(topic), f"nothing received on {topic}"
        missing = [x for x in got[topic] if x not in recorded[topic]]
        assert not missing, (topic, missing[:2])
    # it connected within the first seconds of a 15 s run: most of the flight arrived live
    assert len(got["/uavfdd/estimate"]) >= 0.6 * len(recorded["/uavfdd/estimate"])
    assert sorted(got["/uavfdd/alert"]) == sorted(recorded["/uavfdd/alert"])  # every alert (the first at ~5 s)
    fixes = [decode_sdk("foxglove.LocationFix", d) for _, d in got["/uavfdd/position"]]
    assert all(math.isclose(f.latitude, -35.36, abs_tol=0.05) and f.frame_id == "sys1" for f in fixes)


# ------------------------------------------------------------------------------------------ the layout
def _field(doc, path: str):
    for part in path.split("."):
        if not isinstance(doc, dict) or part not in doc:
            return None
        doc = doc[part]
    return doc


def test_layout_paths_resolve_to_numbers_in_a_replays_mcap(tmp_path: Path) -> None:
    """Every topic and message path of the shipped layout (``uavfdd layout``) exists in the MCAP of a
    real replay, and every plotted path gives numbers there (the sample has all three air-data sensors)."""
    out = tmp_path / "layout.json"
    r = subprocess.run([sys.executable, "-m", "uavfdd", "layout", "--out", str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    layout = json.loads(out.read_text(encoding="utf-8"))
    assert out.read_text(encoding="utf-8") == (ROOT / "uavfdd" / "data" / "foxglove_layout.json").read_text(encoding="utf-8")
    mcap = tmp_path / "r.mcap"
    r = subprocess.run([sys.executable, "-m", "uavfdd", "replay", str(SAMPLE), "--fast", "--mcap", str(mcap),
                        "--no-zenoh", "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    docs: dict[str, list] = {}
    with mcap.open("rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages():
            docs.setdefault(channel.topic, []).append(
                json.loads(message.data) if schema.encoding == "jsonschema" else schema.name)
    cfg = layout["configById"]
    paths = [p["value"] for c in cfg.values() for p in c.get("paths", [])]
    paths += [c["path"] for c in cfg.values() if "path" in c]
    topics = [c[k] for c in cfg.values() for k in ("followTopic", "topicToRender", "topicPath") if k in c]
    assert len(paths) >= 14 and "/uavfdd/plot.p_af" in paths and "/uavfdd/position" in topics
    for topic in topics:
        assert docs.get(topic), f"layout shows {topic}, the MCAP has none"
    assert docs["/uavfdd/position"][0] == "foxglove.LocationFix" and docs["/uavfdd/log"][0] == "foxglove.Log"
    for path in paths:
        topic, _, field = path.partition(".")
        assert docs.get(topic), f"layout plots {path}: no {topic} in the MCAP"
        values = [_field(d, field) for d in docs[topic]]
        numbers = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
        assert numbers, f"layout plots {path}: no number there"
    # every panel of the arrangement has a configuration, and every configuration is placed
    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    assert sorted(leaves(layout["layout"])) == sorted(cfg)
