"""A live link read and decoded in a child process (``[monitor] link_process``, the default).

Real parts: a real child interpreter holding a real loopback UDP socket, frames from the simulator
encoded by pymavlink, and the real monitor pipeline behind it.
"""

from __future__ import annotations

import pickle
import socket
import threading
import time
from typing import Any

import pytest

from uavfdd.ingest import FrameParser, Ingester, IngestError, IngestSettings, LinkEvent
from uavfdd.monitor.link_process import END, HEARD, ITEMS, WAITING, LinkProcess
from uavfdd.monitor.monitor import Monitor
from uavfdd.samples import RawMessage
from uavfdd.settings import MonitorSettings
from uavfdd.sim.vehicle import SimSettings, iter_messages

SETTINGS = IngestSettings(request_rates=False)


def _frames(seconds: float, seed: int = 3) -> list[tuple[float, bytes]]:
    return [(t, bytes(m.get_msgbuf())) for t, m in iter_messages(SimSettings(duration=seconds, seed=seed))]


def _in_process(frames: list[tuple[float, bytes]], settings: IngestSettings) -> list[Any]:
    """The samples and raw records the ingest makes of ``frames`` in this process."""
    ing, parser, out = Ingester(settings), FrameParser(), []
    for _, data in frames:
        for ev in parser.feed(data):
            out += ing.process(ev)
    return out


def _opened(port: int, settings: IngestSettings, queue_size: int) -> LinkProcess:
    """A link process listening on loopback UDP ``port`` (waits up to 60 s for the heartbeat)."""
    lp = LinkProcess(f"udpin:127.0.0.1:{port}", settings, wait_timeout_s=60.0, queue_size=queue_size)
    lp.launch()
    lp.wait_opened()
    return lp


def _heard(messages: Any) -> bool:
    """Read the child's messages up to the heartbeat's, past its ``waiting`` notes and its statistics
    (no items come before the heartbeat)."""
    for msg in messages:
        if msg[0] == HEARD:
            return True
        assert msg[0] == WAITING or (msg[0] == ITEMS and not msg[1]), msg[0]
    return False


class _Tally:
    """What the parent has read of the child's messages so far."""

    def __init__(self, messages: Any) -> None:
        self.messages = messages
        self.items: list[Any] = []
        self.events: list[LinkEvent] = []
        self.stats: Any = None
        self.last: tuple = ()

    def read_until(self, done: Any, timeout: float = 60.0) -> bool:
        t_end = time.monotonic() + timeout
        for msg in self.messages:
            self.last = msg
            if msg[0] in (ITEMS, END):
                self.items += msg[1]
                self.events += msg[2]
                if msg[3] is not None:
                    self.stats = pickle.loads(msg[3])
            if done(self) or msg[0] == END or time.monotonic() > t_end:
                return done(self)
        return False

    def received(self) -> int:
        """Frames the child has read from its socket (by its statistics)."""
        senders = {} if self.stats is None else self.stats.link_stats.as_dict()["senders"]
        return senders.get("1/1", {}).get("received", 0)


def test_a_full_pipe_drops_the_oldest_in_the_child_and_counts_every_one(free_udp_port: int) -> None:
    """The parent reads nothing while 30 s of telemetry arrive: the pipe fills, the child's queue of 64
    drops its oldest items, and what arrives plus what was dropped is every item the ingest makes of
    the frames, exactly (the socket lost nothing: the sequence numbers say so)."""
    frames = _frames(30.0)
    settings = SETTINGS
    lp = _opened(free_udp_port, settings, 64)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tally = _Tally(lp.messages())
    try:
        tx.sendto(frames[0][1], ("127.0.0.1", free_udp_port))  # the heartbeat
        assert _heard(tally.messages)
        for k, (_, data) in enumerate(frames[1:], start=1):
            tx.sendto(data, ("127.0.0.1", free_udp_port))
            if k % 20 == 0:
                time.sleep(0.01)  # ~2,000 frames/s: the child's socket keeps up, its pipe does not
        assert tally.read_until(lambda t: t.received() == len(frames))  # the child has read every frame
        lp.stop()
        assert tally.read_until(lambda t: t.last[0] == END)
    finally:
        tx.close()
        lp.join(10.0)
    *_, depth, dropped, dropped_raw = tally.last
    assert tally.stats.link_stats.as_dict()["senders"]["1/1"]["lost"] == 0
    assert dropped > 1000 and dropped_raw == 0 and depth == 0  # no raw records kept: every drop was a sample
    assert len(tally.items) + dropped == len(_in_process(frames, settings))
    assert tally.events[0].kind == "connected"  # link events are never dropped (a "lost" may follow the end)


class _Recorder:
    def __init__(self) -> None:
        self.estimates: list[dict[str, Any]] = []
        self.statuses: list[dict[str, Any]] = []

    def open(self) -> None:
        pass

    def on_estimate(self, p: dict[str, Any]) -> None:
        self.estimates.append(p)

    def on_alert(self, p: dict[str, Any]) -> None:
        pass

    def on_status(self, p: dict[str, Any]) -> None:
        self.statuses.append(p)

    def close(self) -> None:
        pass


def _quiet(**monitor: Any) -> MonitorSettings:
    from uavfdd.settings import load_settings

    return load_settings(None, {"monitor": {"console": False, "quiet": True, **monitor},
                                "ingest": {"request_rates": False}, "mcap": {"path": "none"},
                                "zenoh": {"enabled": False}}, {})


def test_the_monitor_reads_a_live_link_in_a_child_and_counts_what_it_read(free_udp_port: int) -> None:
    """With default monitor settings a live link is read by a child process; the summary's ingest
    counters and link table are the child's, and the vehicle is estimated."""
    frames = _frames(12.0)
    rec = _Recorder()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mon = Monitor(f"udpin:127.0.0.1:{free_udp_port}", _quiet(drop_when_full=False), sinks=[rec])
    try:
        mon.start()
        assert mon.intake.link_process is not None
        tx.sendto(frames[0][1], ("127.0.0.1", free_udp_port))  # the port is bound once start() returns
        t_end = time.monotonic() + 300  # the kernels load (or compile, on a cold cache) meanwhile
        while not mon.intake.heard and time.monotonic() < t_end:
            time.sleep(0.05)
        t0, w0 = frames[1][0], time.monotonic()
        for t, data in frames[1:]:
            delay = w0 + (t - t0) / 8.0 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            tx.sendto(data, ("127.0.0.1", free_udp_port))
        t_end = time.monotonic() + 60  # until the child has read every frame and the worker has them all

        def read_all() -> bool:
            senders = mon.intake.stats().get("link_stats", {}).get("senders", {})
            return senders.get("1/1", {}).get("received") == len(frames) and mon.caught_up

        while not read_all() and time.monotonic() < t_end:
            time.sleep(0.05)
    finally:
        summary = mon.stop()
        tx.close()
    link = summary.ingest["link_stats"]["senders"]["1/1"]
    assert link["lost"] == 0 and link["received"] == len(frames)
    assert summary.samples == len(_in_process(frames, SETTINGS))  # every sample of every frame, no raw records
    assert len(rec.estimates) > 100 and rec.estimates[-1]["vehicle"] == "sys1"
    assert mon.intake.link_process._proc.poll() is not None  # the child has exited


def test_a_port_in_use_fails_at_start_and_leaves_no_child(free_udp_port: int) -> None:
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.bind(("127.0.0.1", free_udp_port))
    try:
        lp = LinkProcess(f"udpin:127.0.0.1:{free_udp_port}", SETTINGS, wait_timeout_s=None, queue_size=64)
        lp.launch()
        with pytest.raises(IngestError, match=rf"cannot open UDP listener on 127\.0\.0\.1:{free_udp_port}"):
            lp.wait_opened()
        lp.join(10.0)
        assert lp._proc.poll() is not None
    finally:
        holder.close()


def test_statustext_goes_out_through_the_child(free_udp_port: int) -> None:
    """STATUSTEXT handed to the parent's handle is sent on the link by the child, to the vehicle's address."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    frames = _frames(2.0)
    lp = _opened(free_udp_port, SETTINGS, 64)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(0.2)
    texts: list[str] = []
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    messages = lp.messages()
    drain = threading.Thread(target=lambda: [None for _ in messages], daemon=True)
    try:
        vehicle.sendto(frames[0][1], ("127.0.0.1", free_udp_port))
        assert _heard(messages)
        drain.start()
        lp.send_statustext(mavlink.MAV_SEVERITY_WARNING, "AIRSPEED FAULT +6.0 m/s")
        t_end = time.monotonic() + 10
        while not texts and time.monotonic() < t_end:
            try:
                data = vehicle.recv(65535)
            except TimeoutError:
                continue
            texts += [m.text for m in parser.parse_buffer(data) or [] if m.get_type() == "STATUSTEXT"]
    finally:
        lp.stop()
        lp.join(10.0)
        vehicle.close()
    assert texts == ["AIRSPEED FAULT +6.0 m/s"]


def test_raw_records_cross_the_pipe_as_they_are(free_udp_port: int) -> None:
    """With raw records kept (MCAP), each frame's record reaches the parent with its bytes unchanged."""
    frames = _frames(3.0)
    settings = IngestSettings(request_rates=False, keep_raw=True)
    lp = _opened(free_udp_port, settings, 100_000)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tally = _Tally(lp.messages())
    try:
        tx.sendto(frames[0][1], ("127.0.0.1", free_udp_port))
        assert _heard(tally.messages)
        for _, data in frames[1:]:
            tx.sendto(data, ("127.0.0.1", free_udp_port))
            time.sleep(0.0005)
        assert tally.read_until(lambda t: t.received() == len(frames))
        lp.stop()
        assert tally.read_until(lambda t: t.last[0] == END)
    finally:
        tx.close()
        lp.join(10.0)
    raws = [it for it in tally.items if type(it) is RawMessage]
    here = [r for r in _in_process(frames, settings) if type(r) is RawMessage]
    assert len(raws) == len(frames) == len(here) and tally.last[-2:] == (0, 0)  # nothing dropped

    def key(r: RawMessage) -> tuple:
        return r.name, r.sysid, repr(r.t), r.values()  # repr: a record before the clock is set has t = NaN

    assert [key(r) for r in raws] == [key(r) for r in here]


def test_put_many_drops_the_oldest_as_put_does_under_one_lock() -> None:
    from uavfdd.monitor.feed import DropOldestQueue

    items = [RawMessage(float(k), 1, "X") if k % 3 == 0 else ("sample", k) for k in range(20)]
    one, many = DropOldestQueue(7), DropOldestQueue(7)
    for it in items:
        one.put(it)
    assert many.put_many(items[:4]) == 4 and many.put_many(items[4:]) == 16
    for q in (one, many):
        assert (q.dropped, q.dropped_raw, q.max_depth, q.put_count) == (13, 5, 7, 20)  # raw: k = 0, 3, …, 12
    assert many.get_batch(100, 0.0) == one.get_batch(100, 0.0) == items[13:]
    many.abort()
    assert many.put_many(items) == 0


def test_a_udp_link_reads_a_burst_of_datagrams_in_one_call(free_udp_port: int) -> None:
    """Datagrams waiting are read together (up to ``UDP_BURST``), in order, as one byte string."""
    from uavfdd.ingest.links import UDP_BURST, UdpTransport

    rx = UdpTransport("127.0.0.1", free_udp_port, listen=True)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        frames = [data for _, data in _frames(1.0)][: UDP_BURST + 10]
        for data in frames:
            tx.sendto(data, ("127.0.0.1", free_udp_port))
        time.sleep(0.2)
        first, second = rx.read(1.0), rx.read(1.0)
        assert first == b"".join(frames[:UDP_BURST]) and second == b"".join(frames[UDP_BURST:])
        assert list(rx.peers) == [("127.0.0.1", tx.getsockname()[1])]
        assert rx.read(0.05) == b""
    finally:
        tx.close()
        rx.close()
