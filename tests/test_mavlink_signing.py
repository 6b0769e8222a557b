"""MAVLink 2 signing on the link (README, "Security"): a signed simulator and a signed monitor over real
loopback UDP, a wrong key, an unsigned injector, signed and corrupted logs, and the signing state's own
rules (replay, a forged far-future timestamp, MAVProxy's passphrase hash)."""

from __future__ import annotations

import dataclasses
import hashlib
import os
import socket
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from helpers_sinks import Recorder
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uavfdd.ingest import BytesSource, IngestError, IngestSettings, IngestTimeout, open_source
from uavfdd.ingest.frames import BadData, Frame
from uavfdd.ingest.signing import LinkSigning, load_signing_key, passphrase_key, signing_timestamp
from uavfdd.monitor.runner import run_pipeline
from uavfdd.settings import load_settings
from uavfdd.sim.vehicle import SimSettings, simulate
from uavfdd.trust import KeyFileError

KEY_A = bytes(range(32))
KEY_B = bytes(range(1, 33))


def _key_file(path: Path, key: bytes | str) -> str:
    path.write_text(key.hex() if isinstance(key, bytes) else key)
    os.chmod(path, 0o600)
    return str(path)


def _monitor_settings(key_file: str, **ingest: Any):
    s = load_settings(None, {"zenoh": {"enabled": False}, "mcap": {"path": ""},
                             "monitor": {"console": False, "link_gap_s": 30.0}}, {})
    return dataclasses.replace(s, ingest=dataclasses.replace(s.ingest, signing_key=key_file, heartbeat_timeout_s=10.0,
                                                             **ingest))


def _signed_frames(key: bytes, n: int = 20, sysid: int = 1) -> bytes:
    """``n`` signed HEARTBEAT + ATTITUDE frames as a raw stream."""
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    LinkSigning(key).setup_sender(mav)
    out = bytearray()
    for k in range(n):
        out += mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav)
        out += mav.attitude_encode(1000 * (k + 1), 0.1, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav)
    return bytes(out)


# ------------------------------------------------------------------------------------------ end to end
@pytest.fixture(scope="module")
def signed_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A signed simulator streaming to a signed monitor over loopback UDP for 30 s of flight at 6x, while
    an injector sends unsigned frames of a vehicle sys9 to the monitor's port."""
    d = tmp_path_factory.mktemp("signed")
    key = _key_file(d / "link.key", KEY_A)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    rec = Recorder()
    stop = threading.Event()
    settings = _monitor_settings(key)
    out: dict[str, Any] = {"recorder": rec}

    def monitor() -> None:
        out["summary"] = run_pipeline(f"udpin:127.0.0.1:{port}", settings, stop_event=stop, extra_sinks=[rec],
                                      handle_signals=False)

    injector = mavlink.MAVLink(None, srcSystem=9, srcComponent=1)
    injected = 0
    done = threading.Event()

    def inject() -> None:
        nonlocal injected
        deadline = time.monotonic() + 30
        while not rec.statuses and time.monotonic() < deadline:  # the monitor has opened the link
            time.sleep(0.05)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            k = 0
            while not done.wait(0.05):
                k += 1
                for m in (injector.heartbeat_encode(1, 3, 0, 0, 4),
                          injector.attitude_encode(1000 * k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                          injector.vfr_hud_encode(40.0, 40.0, 0, 50, 100.0, 0.0)):
                    tx.sendto(m.pack(injector), ("127.0.0.1", port))
                    injected += 1

    th = threading.Thread(target=monitor)
    th.start()
    inj = threading.Thread(target=inject)
    inj.start()
    sim = SimSettings(profile="uav", turbulence="light", duration=30.0, seed=3, connection=f"udpout:127.0.0.1:{port}",
                      speed=6.0, signing_key=key)
    try:
        out["sim"] = simulate(sim)
    finally:
        done.set()
        inj.join(5)
        time.sleep(0.5)
        stop.set()
        th.join(60)
    out["injected"] = injected
    return out


def test_signed_simulator_and_signed_monitor_work_together(signed_run: dict[str, Any]) -> None:
    rec, sim = signed_run["recorder"], signed_run["sim"]
    assert any(e.get("active") for e in rec.estimates), "no estimate from the signed link"
    link = rec.statuses[-1]["provenance"]["link"]
    assert link["state"] == "required" and link["signed"] > 1000 and link["bad_signature"] == 0
    # the vehicle used the monitor's signed heartbeats and rate requests, and rejected nothing
    assert sim.signing["state"] == "required" and sim.signing["rejected"] == 0 and sim.signing["signed"] > 5
    assert sim.commands.get("COMMAND_LONG", 0) > 0 and sim.commands.get("HEARTBEAT", 0) > 0
    assert link["sent_signed"] >= sim.signing["signed"]


def test_unsigned_injector_is_ignored_and_counted(signed_run: dict[str, Any]) -> None:
    rec = signed_run["recorder"]
    assert {p["vehicle"] for p in rec.statuses + rec.estimates} == {"sys1"}
    last = rec.statuses[-1]
    link = last["provenance"]["link"]
    assert link["unsigned"] > 0 and link["rejected"] == link["unsigned"]
    assert last["ingest"]["counters"]["unsigned"] == link["unsigned"]
    # the injected frames were refused: as many as the last status had seen (the injector ran on after it)
    assert 30 <= link["unsigned"] <= signed_run["injected"]


def test_wrong_key_gives_no_estimates_and_says_why(tmp_path: Path, free_udp_port: int) -> None:
    key_a = _key_file(tmp_path / "a.key", KEY_A)
    key_b = _key_file(tmp_path / "b.key", KEY_B)
    result: dict[str, Any] = {}

    def vehicle() -> None:
        result["sim"] = simulate(SimSettings(duration=8.0, seed=1, connection=f"udpout:127.0.0.1:{free_udp_port}",
                                             speed=2.0, signing_key=key_a))

    th = threading.Thread(target=vehicle)
    th.start()
    settings = IngestSettings(signing_key=key_b, heartbeat_timeout_s=3.0)
    try:
        with pytest.raises(IngestTimeout) as exc:
            open_source(f"udpin:127.0.0.1:{free_udp_port}", settings)
    finally:
        th.join(30)
    text = str(exc.value)
    assert "signing" in text and "bad signature" in text and "key" in text
    # the vehicle, in turn, refused the monitor's heartbeats signed with the other key
    assert result["sim"].signing["bad_signature"] > 0 and "HEARTBEAT" not in result["sim"].commands


# ------------------------------------------------------------------------------------------ logs
def test_signed_log_is_used_and_corrupted_signatures_are_not(tmp_path: Path) -> None:
    data = _signed_frames(KEY_A)
    ok = list(BytesSource(data, signing=LinkSigning(KEY_A, live=False)).events())
    assert sum(isinstance(e, Frame) for e in ok) == 40
    # flip one byte of every 6-byte signature: the frames still pass the CRC, but not the signature
    bad = bytearray(data)
    pos = 0
    while pos < len(bad):
        n = 12 + bad[pos + 1] + 13
        bad[pos + n - 1] ^= 0xFF
        pos += n
    src = BytesSource(bytes(bad), signing=LinkSigning(KEY_A, live=False))
    events = list(src.events())
    assert not any(isinstance(e, Frame) for e in events)
    assert [e.kind for e in events if isinstance(e, BadData)] == ["bad_signature"] * 40
    assert src.info["signing"]["bad_signature"] == 40 and src.info["signing"]["signed"] == 0
    # without a key nothing is checked, but the signed frames are counted (MAVProxy: no-signing-secret)
    plain = BytesSource(bytes(bad))
    assert sum(isinstance(e, Frame) for e in plain.events()) == 40
    assert plain.info["signing"] == dict(plain.info["signing"], state="off", unchecked=40)


def test_tlog_replay_with_the_wrong_key_uses_nothing(tmp_path: Path) -> None:
    key = _key_file(tmp_path / "a.key", KEY_A)
    other = _key_file(tmp_path / "b.key", KEY_B)
    simulate(SimSettings(duration=5.0, seed=2, out=str(tmp_path / "s.tlog"), signing_key=key))
    right = open_source(str(tmp_path / "s.tlog"), IngestSettings(signing_key=key))
    wrong = open_source(str(tmp_path / "s.tlog"), IngestSettings(signing_key=other))
    n_right = sum(isinstance(e, Frame) for e in right.events())
    assert n_right > 500 and right.info["signing"]["rejected"] == 0
    assert sum(isinstance(e, Frame) for e in wrong.events()) == 0
    assert wrong.info["signing"]["bad_signature"] == n_right


# ------------------------------------------------------------------------------------------ the rules
def test_replayed_frame_is_rejected_and_a_forged_future_timestamp_does_not_lock_out_the_stream() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    LinkSigning(KEY_A).setup_sender(mav)
    parser = mavlink.MAVLink(None)
    first = parser.decode(bytearray(mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav)))
    second = parser.decode(bytearray(mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav)))
    check = LinkSigning(KEY_A)
    assert check.accept(first) is None
    assert check.accept(first) == "replayed"
    # a forger (wrong key) announces a timestamp a year ahead on the same stream
    forger = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    LinkSigning(KEY_B).setup_sender(forger)
    forger.signing.timestamp = signing_timestamp() + 100_000 * 86400 * 365
    forged = parser.decode(bytearray(forger.heartbeat_encode(1, 3, 0, 0, 4).pack(forger)))
    assert check.accept(forged) == "bad_signature"
    assert check.accept(second) is None, "the real stream must survive a forged timestamp"
    assert check.as_dict()["signed"] == 2 and check.as_dict()["rejected"] == 2
    assert "unsigned 0 reject 2" in check.describe()


def test_old_recording_is_refused_on_a_live_link_but_not_in_a_replay() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    LinkSigning(KEY_A).setup_sender(mav)
    mav.signing.timestamp = signing_timestamp(time.time() - 3600)  # recorded an hour ago
    frame = mavlink.MAVLink(None).decode(bytearray(mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav)))
    assert LinkSigning(KEY_A, live=True).accept(frame) == "replayed"
    assert LinkSigning(KEY_A, live=False).accept(frame) is None


def test_unsigned_frames_allowed_only_when_asked_and_radio_status_always() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    dec = mavlink.MAVLink(None)
    hb = dec.decode(bytearray(mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav)))
    radio = dec.decode(bytearray(mav.radio_status_encode(200, 180, 90, 10, 5, 0, 0).pack(mav)))
    assert LinkSigning(KEY_A).accept(hb) == "unsigned"
    assert LinkSigning(KEY_A).accept(radio) is None
    optional = LinkSigning(KEY_A, allow_unsigned=True)
    assert optional.accept(hb) is None and optional.as_dict()["unsigned"] == 1 and optional.state == "optional"


def test_key_file_hex_or_passphrase_hashed_as_mavproxy(tmp_path: Path) -> None:
    assert passphrase_key("correct horse") == hashlib.sha256(b"correct horse").digest()
    assert load_signing_key(_key_file(tmp_path / "p.key", "correct horse\n")) == passphrase_key("correct horse")
    assert load_signing_key(_key_file(tmp_path / "h.key", KEY_A)) == KEY_A
    loose = tmp_path / "loose.key"
    loose.write_text(KEY_A.hex())
    os.chmod(loose, 0o644)
    with pytest.raises(KeyFileError, match="chmod 600"):
        load_signing_key(str(loose))
    with pytest.raises(IngestError, match="chmod 600"):
        open_source("udpin:127.0.0.1:0", IngestSettings(signing_key=str(loose)))
