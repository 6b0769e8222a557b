"""Who may speak for the monitor (README, "Security"): signed payloads checked by ``subscribe --trust``
directly and through a router, TLS without the CA, mutual TLS with access control, and key files.

Real Zenoh sessions on 127.0.0.1, a port of their own each, multicast scouting off; the example
configs under ``examples/zenoh`` are the ones tested, with certificates made by ``uavfdd keys certs``'s
own function in a temporary directory.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import stat
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh
from conftest import make_alert, make_status, wait_for

from uavfdd.cli import main
from uavfdd.sinks._common import encode
from uavfdd.sinks.subscriber import ALERT_KEY, SubscribeOptions, run_subscriber
from uavfdd.sinks.zenoh_sink import ZenohSettings, ZenohSink, ZenohSinkError, open_session
from uavfdd.trust import KeyFileError, Signer, Verifier, load_public_key, load_secret_key, new_key_pair
from uavfdd.trust.certs import make_certificates

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "zenoh"


def _close(*sessions: Any) -> None:
    for s in sessions:
        try:
            s.close()
        except zenoh.ZError:
            pass


# ------------------------------------------------------------------------------------------ keys
def test_keys_new_writes_an_owner_only_secret_and_refuses_to_overwrite(tmp_path: Path, capsys) -> None:
    assert main(["keys", "new", "monitor", "--dir", str(tmp_path / "keys")]) == 0
    secret, public = tmp_path / "keys" / "monitor.key", tmp_path / "keys" / "monitor.pub"
    assert stat.S_IMODE(secret.stat().st_mode) == 0o600
    kid = load_public_key(str(public)).kid_hex
    assert f"key id {kid}" in capsys.readouterr().out and load_secret_key(secret).public.kid_hex == kid
    assert main(["keys", "new", "monitor", "--dir", str(tmp_path / "keys")]) == 2
    assert "not overwriting" in capsys.readouterr().err
    os.chmod(secret, 0o640)
    with pytest.raises(KeyFileError, match="chmod 600"):
        load_secret_key(secret)
    with pytest.raises(ZenohSinkError, match="chmod 600"):
        ZenohSink(ZenohSettings(listen=("tcp/127.0.0.1:1",), signing_key=str(secret)))


# ------------------------------------------------------------------------------------------ signed payloads
def _topology(kind: str, ep: str, key: Path) -> tuple[ZenohSink, Any, Any, list[Any]]:
    """The monitor's sink, the subscriber's settings, the attacker's session, and what else to close."""
    extra: list[Any] = []
    if kind == "direct":  # the default: the monitor listens, everyone connects to it
        sink = ZenohSink(ZenohSettings(listen=(ep,), signing_key=str(key)))
        sub = ZenohSettings(connect=(ep,))
    else:  # a router in between; every other node a client of it
        extra.append(open_session(ZenohSettings(mode="router", listen=(ep,)), "monitor"))
        sink = ZenohSink(ZenohSettings(mode="client", connect=(ep,), signing_key=str(key)))
        sub = ZenohSettings(mode="client", connect=(ep,))
    attacker = open_session(ZenohSettings(mode="client", connect=(ep,)), "subscriber")
    return sink, sub, attacker, extra


@pytest.mark.parametrize("topology", ["direct", "router"])
def test_trust_shows_only_the_monitors_alerts_and_names_what_it_rejects(tmp_path: Path, zenoh_endpoint: str,
                                                                       topology: str) -> None:
    key, pub, _ = new_key_pair(tmp_path, "monitor")
    sink, sub_settings, attacker, extra = _topology(topology, zenoh_endpoint, key)
    verifier = Verifier([load_public_key(str(pub))])
    out, err = io.StringIO(), io.StringIO()
    opts = SubscribeOptions(keys=(ALERT_KEY,), count=2, timeout_s=60.0, trust=(str(pub),))
    th = threading.Thread(target=run_subscriber, args=(sub_settings, opts, out), kwargs={"verifier": verifier, "err": err})
    captured: list[tuple[bytes, bytes]] = []
    spy = None
    try:
        sink.on_status(make_status())  # declares the vehicle's publishers
        th.start()
        assert wait_for(lambda: sink.has_subscribers("sys1", "alert"))  # the subscriber has subscribed
        spy = attacker.declare_subscriber("uavfdd/sys1/alert", lambda s: captured.append(
            (s.payload.to_bytes(), s.attachment.to_bytes() if s.attachment is not None else b"")))
        time.sleep(0.5)  # for the spy's declaration to reach the monitor
        sink.on_alert(make_alert(t_boot=41.0))
        assert wait_for(lambda: captured and verifier.counts["verified"] == 1), verifier.counts
        real, att = captured[0]
        forged = encode(make_alert(t_boot=41.0, vehicle="sys9", bias=0.2, message="forged"))
        attacker.put("uavfdd/sys9/alert", forged)  # unsigned
        attacker.put("uavfdd/sys1/alert", real, attachment=att)  # replayed
        attacker.put("uavfdd/sys1/alert", real.replace(b'"raised"', b'"cleared"'), attachment=att)  # bad signature
        other, _, _ = new_key_pair(tmp_path, "attacker")
        attacker.put("uavfdd/sys1/alert", forged,
                     attachment=Signer(load_secret_key(other)).attachment("uavfdd/sys1/alert", forged))  # unknown key
        assert wait_for(lambda: sum(verifier.counts.values()) == 5), verifier.counts
        sink.on_alert(make_alert(t_boot=43.0, state="cleared"))
        th.join(30)
        assert not th.is_alive()
    finally:
        if spy is not None:
            spy.undeclare()
        sink.close()
        _close(attacker, *extra)
    assert verifier.counts == {"verified": 2, "unsigned": 1, "unknown_key": 1, "bad_signature": 1, "replayed": 1}
    lines = out.getvalue().splitlines()
    assert len(lines) == 2 and all("sys1" in x for x in lines) and "sys9" not in out.getvalue()
    rejected = err.getvalue()
    for name in ("unsigned", "unknown key", "bad signature", "replayed"):
        assert f": {name}" in rejected, rejected
    assert verifier.by_key == {load_public_key(str(pub)).kid_hex: 2}


def test_state_reply_is_signed(zenoh_endpoint: str, tmp_path: Path) -> None:
    key, pub, _ = new_key_pair(tmp_path, "monitor")
    sink = ZenohSink(ZenohSettings(listen=(zenoh_endpoint,), signing_key=str(key)))
    client = open_session(ZenohSettings(connect=(zenoh_endpoint,)), "subscriber")
    try:
        sink.on_status(make_status())
        time.sleep(0.3)
        replies = [r.ok for r in client.get("uavfdd/sys1/state", timeout=5.0) if r.ok is not None]
    finally:
        sink.close()
        client.close()
    assert len(replies) == 1
    r = replies[0]
    v = Verifier([load_public_key(str(pub))]).check(str(r.key_expr), r.payload.to_bytes(), r.attachment.to_bytes())
    assert v.ok and json.loads(r.payload.to_bytes())["status"]["vehicle"] == "sys1"


# ------------------------------------------------------------------------------------------ TLS, mTLS, ACL
@pytest.fixture
def certs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """``certs/`` as ``uavfdd keys certs certs --name monitor --name subscriber --name router --name intruder``
    makes it, in the working directory the example configs' relative paths start from."""
    make_certificates(tmp_path / "certs", ["monitor", "subscriber", "router", "intruder"])
    make_certificates(tmp_path / "other", ["monitor"])  # another CA
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _example(name: str, tmp: Path, **tls: str) -> str:
    """The example config ``name``, with TLS settings replaced (``root_ca_certificate=…``), as a file."""
    text = (EXAMPLES / name).read_text()
    for k, v in tls.items():
        start = text.index(f"{k}:")
        end = text.index(",", start)
        text = text[:start] + f"{k}: {json.dumps(v)}" + text[end:]
    path = tmp / f"test-{name}"
    path.write_text(text)
    return str(path)


def test_tls_session_without_the_ca_cannot_connect(certs: Path, free_tcp_port: int) -> None:
    ep = f"tls/127.0.0.1:{free_tcp_port}"
    sink = ZenohSink(ZenohSettings(config_file=str(EXAMPLES / "monitor-tls.json5"), listen=(ep,)))
    try:
        good = open_session(ZenohSettings(config_file=str(EXAMPLES / "subscriber-tls.json5"), connect=(ep,)),
                            "subscriber")
        got: list[bytes] = []
        sub = good.declare_subscriber("uavfdd/**", lambda s: got.append(s.payload.to_bytes()))
        sink.on_status(make_status())
        assert wait_for(lambda: sink.has_subscribers("sys1", "alert"))
        sink.on_alert(make_alert())
        assert wait_for(lambda: got)
        sub.undeclare()
        good.close()
        wrong_ca = _example("subscriber-tls.json5", certs, root_ca_certificate="other/ca.pem")
        with pytest.raises(ZenohSinkError):
            open_session(ZenohSettings(config_file=wrong_ca, connect=(ep,)), "subscriber")
        # a plain TCP session is refused too: the monitor speaks TLS only
        with pytest.raises(ZenohSinkError):
            open_session(ZenohSettings(mode="client", connect=(f"tcp/127.0.0.1:{free_tcp_port}",)), "subscriber")
    finally:
        sink.close()


@pytest.mark.parametrize("acl", [True, False], ids=["acl", "acl-off"])
@pytest.mark.parametrize("topology", ["router", "monitor"])
def test_acl_refuses_puts_from_anyone_but_the_monitor(certs: Path, free_tcp_port: int, topology: str,
                                                      acl: bool) -> None:
    ep = f"tls/127.0.0.1:{free_tcp_port}"
    extra = []
    server_config = "router-mtls-acl.json5" if topology == "router" else "monitor-mtls-acl.json5"
    server = str(EXAMPLES / server_config)
    if not acl:  # the control: the same set-up with access control off lets the forgeries through
        server = str(certs / "no-acl.json5")
        shutil.copy(EXAMPLES / server_config, server)
        text = Path(server).read_text().replace("enabled: true,\n    default_permission", "enabled: false,\n    default_permission")
        Path(server).write_text(text)
    if topology == "router":
        extra.append(open_session(ZenohSettings(config_file=server, listen=(ep,)), "monitor"))
        sink = ZenohSink(ZenohSettings(config_file=str(EXAMPLES / "monitor-to-router.json5"), connect=(ep,)))
    else:
        sink = ZenohSink(ZenohSettings(config_file=server, listen=(ep,)))
    sub_cfg = ZenohSettings(config_file=str(EXAMPLES / "subscriber-mtls.json5"), connect=(ep,))
    intruder_cfg = _example("subscriber-mtls.json5", certs, connect_certificate="certs/intruder.pem",
                            connect_private_key="certs/intruder.key")
    reader = open_session(sub_cfg, "subscriber")
    other_reader = open_session(sub_cfg, "subscriber")  # a read-only identity trying to write
    intruder = open_session(ZenohSettings(config_file=intruder_cfg, connect=(ep,)), "subscriber")
    got: list[bytes] = []
    sub = reader.declare_subscriber("uavfdd/**", lambda s: got.append(s.payload.to_bytes()))
    try:
        sink.on_status(make_status())
        assert wait_for(lambda: sink.has_subscribers("sys1", "alert"))
        time.sleep(0.3)
        other_reader.put("uavfdd/sys1/alert", b"forged by a subscriber")
        intruder.put("uavfdd/sys1/alert", b"forged by another identity")
        sink.on_alert(make_alert())
        assert wait_for(lambda: any(b'"raised"' in g for g in got))
        time.sleep(1.0)  # time for a forgery to arrive, had it been let through
        state = [r.ok for r in reader.get("uavfdd/sys1/state", timeout=5.0) if r.ok is not None]
        intruder_state = [r.ok for r in intruder.get("uavfdd/sys1/state", timeout=3.0) if r.ok is not None]
    finally:
        sub.undeclare()
        sink.close()
        _close(reader, other_reader, intruder, *extra)
    forged = [g for g in got if g.startswith(b"forged")]
    assert len(state) == 1, "a subscriber may read the state"
    if acl:
        assert forged == [] and intruder_state == []
    else:
        assert len(forged) == 2 and len(intruder_state) == 1


# ------------------------------------------------------------------------------------------ provenance
def test_mcap_and_review_record_the_signing_key_and_the_link_signing(tmp_path: Path, zenoh_endpoint: str) -> None:
    import dataclasses

    from uavfdd.monitor.runner import run_pipeline
    from uavfdd.review.run import ReviewSettings, review_flight
    from uavfdd.settings import load_settings
    from uavfdd.sim.vehicle import SimSettings, simulate

    link_key = tmp_path / "link.key"
    link_key.write_text(bytes(range(32)).hex())
    os.chmod(link_key, 0o600)
    simulate(SimSettings(turbulence="light", duration=30.0, seed=4, out=str(tmp_path / "s.tlog"),
                         signing_key=str(link_key)))
    secret, _, public = new_key_pair(tmp_path, "monitor")
    s = load_settings(None, {"zenoh": {"listen": [zenoh_endpoint], "signing_key": str(secret)},
                             "mcap": {"path": str(tmp_path / "s.mcap"), "raw_telemetry": False},
                             "monitor": {"console": False, "fast": True}}, {})
    s = dataclasses.replace(s, ingest=dataclasses.replace(s.ingest, signing_key=str(link_key)))
    run_pipeline(str(tmp_path / "s.tlog"), s, handle_signals=False)
    fr = review_flight(tmp_path / "s.mcap", ReviewSettings(out_dir=str(tmp_path / "review"), write_png=False,
                                                           write_mcap=False))
    assert fr.ok and fr.vehicles
    p = fr.vehicles[0].provenance
    assert p["payloads"]["key_id"] == public.kid_hex and p["payloads"]["public_key"] == public.line()
    assert p["link"]["state"] == "required" and p["link"]["signed"] > 1000 and p["link"]["rejected"] == 0
    line = fr.vehicles[0].summary[-1] if fr.vehicles[0].score is None else " ".join(fr.vehicles[0].summary)
    assert f"signed by ed25519 key {public.kid_hex}" in line and "MAVLink signing required" in line
