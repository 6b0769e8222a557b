"""Live links on loopback: UDP, TCP (with a dropped connection), tcpin, a pseudo-terminal serial port."""

from __future__ import annotations

import os
import socket
import threading

import pytest
from helpers_mavlink import Encoder, FakeVehicle, free_port, wait_for

from uavfdd.ingest import Ingester, IngestSettings, IngestTimeout, open_source
from uavfdd.samples import Airspeed, Attitude, Heartbeat, Imu

FAST = dict(heartbeat_timeout_s=5.0, reconnect_interval_s=0.1, rate_ack_timeout_s=0.3)


class Consumer:
    """Iterates a source in its own thread, like the monitor's worker."""

    def __init__(self, src, settings):
        self.src, self.ing, self.items = src, Ingester(settings), []
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.error: BaseException | None = None
        self.thread.start()

    def _run(self):
        try:
            for x in self.ing.samples(self.src):
                self.items.append(x)
        except BaseException as exc:  # pragma: no cover - reported by the test
            self.error = exc

    def count(self, cls):
        return sum(isinstance(x, cls) for x in list(self.items))

    def stop(self):
        self.src.close()  # from another thread
        self.thread.join(timeout=5)
        assert not self.thread.is_alive(), "iterator did not stop on close()"
        assert self.error is None, self.error


def test_udp_stream_rates_and_statustext():
    port = free_port()
    veh = FakeVehicle("udpout", port).start()
    try:
        settings = IngestSettings(**FAST)
        src = open_source(f"udpin:127.0.0.1:{port}", settings)
        c = Consumer(src, settings)
        assert wait_for(lambda: c.count(Attitude) >= 20 and c.count(Airspeed) >= 10 and c.count(Imu) >= 20)
        # the rate request reached the vehicle, addressed to it, one per configured message
        assert wait_for(lambda: len(veh.received.of_type("COMMAND_LONG")) >= 1)
        cmds = veh.received.of_type("COMMAND_LONG")
        assert {m.command for m in cmds} == {511}
        intervals = {int(m.param1): m.param2 for m in cmds}
        assert intervals[30] == pytest.approx(1e6 / 25)  # ATTITUDE (id 30) at 25 Hz
        assert intervals[295] == pytest.approx(1e6 / 10)  # AIRSPEED at 10 Hz
        assert all(m.target_system == 1 and m.target_component == 1 for m in cmds)
        assert wait_for(lambda: c.ing.stats.link.get("rate_request", {}).get("accepted", 0) == len(cmds))
        # talking back on the same link
        assert src.send_statustext(4, "uavfdd: airspeed fault suspected, bias +5.1 m/s (p=0.97), check pitot")
        assert wait_for(lambda: len(veh.received.of_type("STATUSTEXT")) == 2)
        texts = veh.received.of_type("STATUSTEXT")
        assert "".join(t.text for t in texts).startswith("uavfdd: airspeed fault suspected")
        assert texts[0].id == texts[1].id != 0 and [t.chunk_seq for t in texts] == [0, 1]
        assert veh.received.of_type("HEARTBEAT")[0].type == 6  # our GCS heartbeat
        atts = [x for x in c.items if isinstance(x, Attitude)]
        assert atts[0].roll == pytest.approx(0.1, abs=1e-7) and atts[0].sysid == 1
        assert all(b.t > a.t for a, b in zip(atts, atts[1:], strict=False))
        c.stop()
        st = c.ing.stats.as_dict(sysid=1)
        assert st["sources"]["airspeed"] == "AIRSPEED" and st["link_up"] is True
    finally:
        veh.stop()


def test_rate_request_falls_back_to_request_data_stream():
    port = free_port()
    veh = FakeVehicle("udpout", port, ack=False).start()
    try:
        settings = IngestSettings(**FAST)
        src = open_source(f"udp:127.0.0.1:{port}", settings)
        c = Consumer(src, settings)
        assert wait_for(lambda: len(veh.received.of_type("REQUEST_DATA_STREAM")) >= 3)
        streams = {m.req_stream_id: m.req_message_rate for m in veh.received.of_type("REQUEST_DATA_STREAM")}
        assert streams[10] == 25 and streams[1] == 25 and all(m.start_stop == 1
                                                              for m in veh.received.of_type("REQUEST_DATA_STREAM"))
        assert c.ing.stats.link["rate_request"]["method"] == "REQUEST_DATA_STREAM"
        c.stop()
    finally:
        veh.stop()


def test_tcp_reconnects_after_drop():
    port = free_port(socket.SOCK_STREAM)
    veh = FakeVehicle("tcpserver", port).start()
    try:
        settings = IngestSettings(**FAST)
        src = open_source(f"tcp:127.0.0.1:{port}", settings)
        c = Consumer(src, settings)
        assert wait_for(lambda: c.count(Attitude) >= 10)
        assert wait_for(lambda: len(veh.received.of_type("COMMAND_LONG")) >= 1)
        veh.drop_client()
        assert wait_for(lambda: c.ing.stats.counters["link_lost"] == 1)
        n = c.count(Attitude)
        assert wait_for(lambda: c.ing.stats.counters["link_regained"] == 1 and c.count(Attitude) >= n + 10)
        assert veh.accepts == 2 and c.thread.is_alive()
        c.stop()
        assert c.ing.stats.link_up is True
    finally:
        veh.stop()


def test_tcpin_and_heartbeat_timeouts():
    port = free_port(socket.SOCK_STREAM)
    enc = Encoder(sysid=3)
    settings = IngestSettings(**FAST)
    result = {}

    def open_it():
        result["src"] = open_source(f"tcpin:127.0.0.1:{port}", settings)

    th = threading.Thread(target=open_it)
    th.start()
    cli = socket.socket()
    assert wait_for(lambda: cli.connect_ex(("127.0.0.1", port)) == 0, timeout=5)
    cli.sendall(enc.heartbeat(armed=True) + enc.msg("attitude", 1234, 0.5, 0, 0, 0, 0, 0))
    th.join(5)
    src = result["src"]
    c = Consumer(src, settings)
    assert wait_for(lambda: c.count(Attitude) == 1 and c.count(Heartbeat) == 1)
    c.stop()
    cli.close()

    with pytest.raises(IngestTimeout, match=r"no heartbeat on udpin:127\.0\.0\.1:\d+ within 0\.3 s .*is the vehicle sending"):
        open_source(f"udpin:127.0.0.1:{free_port()}", IngestSettings(heartbeat_timeout_s=0.3))
    with pytest.raises(IngestTimeout, match="could not connect"):
        open_source(f"tcp:127.0.0.1:{free_port(socket.SOCK_STREAM)}",
                    IngestSettings(heartbeat_timeout_s=0.3, reconnect_interval_s=0.1))


def test_serial_pseudo_terminal():
    master, slave = os.openpty()
    path = os.ttyname(slave)
    enc = Encoder(sysid=9)
    done = threading.Event()

    def beat():  # bytes written before the port is raw may be mangled by the line discipline
        while not done.wait(0.05):
            os.write(master, enc.heartbeat())

    th = threading.Thread(target=beat, daemon=True)
    th.start()
    settings = IngestSettings(request_rates=False, send_heartbeat=False, **FAST)
    src = open_source(f"{path}:57600", settings)
    done.set()
    th.join()
    c = Consumer(src, settings)
    os.write(master, b"\x00garbage" + enc.msg("attitude", 777, 0.25, 0, 0, 0, 0, 0))
    assert wait_for(lambda: c.count(Attitude) == 1)
    assert [x.sysid for x in c.items if isinstance(x, Attitude)] == [9]
    assert c.ing.stats.counters["junk"] >= 1
    c.stop()
    os.close(master)
    os.close(slave)


def test_udp_silence_is_link_lost_then_regained():
    port = free_port()
    veh = FakeVehicle("udpout", port).start()
    try:
        settings = IngestSettings(heartbeat_timeout_s=0.3, rate_ack_timeout_s=0.3)
        src = open_source(f"udpin:127.0.0.1:{port}", settings)
        c = Consumer(src, settings)
        assert wait_for(lambda: c.count(Attitude) >= 5)
        veh.paused.set()
        assert wait_for(lambda: c.ing.stats.counters["link_lost"] == 1)
        assert c.ing.stats.link_up is False and c.thread.is_alive()
        veh.paused.clear()
        assert wait_for(lambda: c.ing.stats.counters["link_regained"] == 1)
        c.stop()
    finally:
        veh.stop()


def test_udpout_sends_first_and_receives_replies():
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(0.05)
    port = vehicle.getsockname()[1]
    enc = Encoder(sysid=4)
    stop = threading.Event()
    seen: list[tuple[str, int]] = []

    def serve():  # reply to whoever talks to us, like a vehicle with a udpclient output
        while not stop.is_set():
            try:
                _, addr = vehicle.recvfrom(2048)
            except (TimeoutError, OSError):
                continue
            seen.append(addr)
            vehicle.sendto(enc.heartbeat() + enc.msg("attitude", 4242, 0.1, 0, 0, 0, 0, 0), addr)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        settings = IngestSettings(request_rates=False, **FAST)
        src = open_source(f"udpout:127.0.0.1:{port}", settings)
        c = Consumer(src, settings)
        assert wait_for(lambda: c.count(Attitude) >= 1)
        c.stop()
        assert seen
        raw_hosts = [x for x in c.items if isinstance(x, Attitude)]
        assert raw_hosts[0].sysid == 4
    finally:
        stop.set()
        th.join(2)
        vehicle.close()
