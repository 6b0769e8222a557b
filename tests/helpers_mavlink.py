"""Test fixtures built with pymavlink's own encoder: frames, tlogs, DataFlash logs, loopback senders."""

from __future__ import annotations

import socket
import struct
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink


class _Buf:
    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, b: bytes) -> None:
        self.data += b


class Encoder:
    """A vehicle-side encoder: ``enc.frame("attitude", *args)`` → bytes of one MAVLink 2 frame."""

    def __init__(self, sysid: int = 1, compid: int = 1, v1: bool = False) -> None:
        self.mav = mavlink.MAVLink(_Buf(), srcSystem=sysid, srcComponent=compid)
        self.v1 = v1

    def frame(self, name: str, *args: Any) -> bytes:
        msg = getattr(self.mav, f"{name}_encode")(*args)
        return bytes(msg.pack(self.mav, force_mavlink1=self.v1))

    def msg(self, name: str, *args: Any) -> bytes:
        """Pack and advance the sequence number like a real sender."""
        b = self.frame(name, *args)
        self.mav.seq = (self.mav.seq + 1) % 256
        return b

    def heartbeat(self, armed: bool = False, mav_type: int = 1, autopilot: int = 3) -> bytes:
        return self.msg("heartbeat", mav_type, autopilot, 128 if armed else 0, 0, 4)


def tlog_bytes(records: Iterable[tuple[float, bytes]]) -> bytes:
    """Standard tlog: each frame preceded by its host time as 8-byte big-endian µs."""
    out = bytearray()
    for host_t, frame in records:
        out += struct.pack(">Q", int(round(host_t * 1e6))) + frame
    return bytes(out)


def write_tlog(path: Path, records: Iterable[tuple[float, bytes]]) -> Path:
    path.write_bytes(tlog_bytes(records))
    return path


# ---------------------------------------------------------------------------- DataFlash
_DF_STRUCT = {"Q": "Q", "B": "B", "f": "f", "c": "h", "C": "H", "I": "I", "h": "h", "Z": "64s", "N": "16s"}
_DF_SCALE = {"c": 100.0, "C": 100.0}
HEAD = b"\xa3\x95"


class DataFlashWriter:
    """Writes binary DataFlash records (FMT type 128 first, then data) as ArduPilot does."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.formats: dict[str, tuple[int, str, list[str]]] = {}
        self._next = 129

    def fmt(self, name: str, fmt: str, columns: str) -> None:
        type_id = self._next
        self._next += 1
        length = 3 + struct.calcsize("<" + "".join(_DF_STRUCT[c] for c in fmt))
        body = struct.pack("<BB4s16s64s", type_id, length, name.encode(), fmt.encode(), columns.encode())
        self.data += HEAD + bytes([128]) + body
        self.formats[name] = (type_id, fmt, columns.split(","))

    def record(self, name: str, **values: float) -> bytes:
        type_id, fmt, cols = self.formats[name]
        vals = []
        for c, col in zip(fmt, cols, strict=True):
            v = values.get(col, 0)
            if c in _DF_SCALE:
                v = int(round(v * _DF_SCALE[c]))
            elif c in "QBIHh":
                v = int(v)
            elif c in "ZN":
                v = str(v).encode()
            vals.append(v)
        rec = HEAD + bytes([type_id]) + struct.pack("<" + "".join(_DF_STRUCT[c] for c in fmt), *vals)
        self.data += rec
        return rec

    def standard_formats(self) -> DataFlashWriter:
        self.fmt("IMU", "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ")
        self.fmt("ATT", "QccccCC", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw")
        self.fmt("ARSP", "QBfff", "TimeUS,I,Airspeed,DiffPress,Temp")
        self.fmt("AOA", "Qff", "TimeUS,AOA,SSA")
        self.fmt("BARO", "QBfff", "TimeUS,I,Alt,Press,Temp")
        return self

    def save(self, path: Path) -> Path:
        path.write_bytes(bytes(self.data))
        return path


# ---------------------------------------------------------------------------- loopback peers
def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Received:
    """Messages a fake vehicle received from the monitor, parsed with pymavlink."""

    def __init__(self) -> None:
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.msgs: list[Any] = []
        self.lock = threading.Lock()

    def feed(self, data: bytes) -> None:
        got = self.parser.parse_buffer(data) or []
        with self.lock:
            self.msgs.extend(m for m in got if m.get_type() != "BAD_DATA")

    def of_type(self, name: str) -> list[Any]:
        with self.lock:
            return [m for m in self.msgs if m.get_type() == name]


def vehicle_stream(enc: Encoder, t: float) -> list[bytes]:
    """One 'tick' of a fake ArduPilot plane at boot time t (s)."""
    ms = int(t * 1000)
    return [
        enc.msg("attitude", ms, 0.1, 0.05, 0.5, 0.0, 0.0, 0.0),
        enc.msg("raw_imu", int(t * 1e6), 10, -20, -1000, 1, 2, 3, 0, 0, 0, 0, 0),
        enc.msg("airspeed", 0, 25.0, 2000, 3.9, 2),
    ]


class FakeVehicle:
    """A thread that plays a vehicle on a loopback link until ``stop()``.

    ``mode``: ``"udpout"`` (sends to the monitor's udpin port), ``"tcpserver"`` (listens like SITL).
    ``ack`` answers SET_MESSAGE_INTERVAL with COMMAND_ACK (False: never acks, to test the fallback).
    """

    def __init__(self, mode: str, port: int, sysid: int = 1, ack: bool = True,
                 tick: Callable[[Encoder, float], list[bytes]] = vehicle_stream, period: float = 0.02) -> None:
        self.mode, self.port, self.ack, self.tick, self.period = mode, port, ack, tick, period
        self.enc = Encoder(sysid=sysid)
        self.received = Received()
        self._stop = threading.Event()
        self.paused = threading.Event()
        self.t_boot = 1.0
        self.conn: socket.socket | None = None
        self.accepts = 0
        if mode == "udpout":
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind(("127.0.0.1", 0))
            self.sock.settimeout(0.01)
        elif mode == "tcpserver":
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind(("127.0.0.1", port))
            self.sock.listen(1)
            self.sock.settimeout(0.01)
        else:
            raise ValueError(mode)
        self.thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> FakeVehicle:
        self.thread.start()
        return self

    def drop_client(self) -> None:
        """Close the current TCP connection (the monitor must reconnect)."""
        c, self.conn = self.conn, None
        if c is not None:
            c.close()

    def _send(self, data: bytes) -> None:
        try:
            if self.mode == "udpout":
                self.sock.sendto(data, ("127.0.0.1", self.port))
            elif self.conn is not None:
                self.conn.sendall(data)
        except OSError:
            self.conn = None

    def _recv(self) -> None:
        try:
            if self.mode == "udpout":
                data, _ = self.sock.recvfrom(65535)
            else:
                if self.conn is None:
                    try:
                        self.conn, _ = self.sock.accept()
                        self.conn.settimeout(0.01)
                        self.accepts += 1
                    except (TimeoutError, OSError):
                        return
                data = self.conn.recv(65535)
                if not data:
                    self.conn.close()
                    self.conn = None
                    return
        except (TimeoutError, OSError):
            return
        n_before = len(self.received.of_type("COMMAND_LONG"))
        self.received.feed(data)
        if self.ack:
            for m in self.received.of_type("COMMAND_LONG")[n_before:]:
                self._send(self.enc.msg("command_ack", m.command, 0, 0, 0, 255, 0))

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            if self.paused.is_set():  # radio silence
                self._recv()
                time.sleep(self.period / 2)
                continue
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.25
                self._send(self.enc.heartbeat())
            for f in self.tick(self.enc, self.t_boot):
                self._send(f)
            self.t_boot += self.period
            self._recv()
            time.sleep(self.period / 2)

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(timeout=5)
        self.drop_client()
        self.sock.close()


def wait_for(cond: Callable[[], bool], timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def send_paced(sock: socket.socket, port: int, frames: list[tuple[float, bytes]], rate: float) -> None:
    """Send ``(t, frame)`` pairs to 127.0.0.1:``port`` paced at ``rate`` × vehicle time."""
    t0, w0 = frames[0][0], time.monotonic()
    for t, b in frames:
        delay = w0 + (t - t0) / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        sock.sendto(b, ("127.0.0.1", port))
