"""Telemetry sources: live MAVLink links (UDP, TCP, serial), tlogs and DataFlash logs.

``open_source(connection, settings)`` takes a connection string as pymavlink / MAVProxy users
write it and returns a source whose ``events()`` yields :class:`~uavfdd.ingest.frames.Frame`,
:class:`~uavfdd.ingest.frames.BadData` and :class:`~uavfdd.ingest.frames.LinkEvent` records:

    udpin:HOST:PORT  udp:HOST:PORT  HOST:PORT   listen for UDP (replies go to every sender seen)
    udpout:HOST:PORT                             send to HOST:PORT, receive the replies
    tcp:HOST:PORT                                connect (ArduPilot SITL: tcp:127.0.0.1:5760); reconnects
    tcpin:HOST:PORT                              listen for one TCP client at a time
    /dev/ttyUSB0:57600  /dev/ttyACM0,115200      serial device with baud (POSIX termios)
    flight.tlog                                  MAVLink telemetry log
    flight.bin                                   ArduPilot DataFlash log

Live links wait for an autopilot HEARTBEAT (``IngestTimeout`` if none within
``heartbeat_timeout_s``), then ask for message rates with MAV_CMD_SET_MESSAGE_INTERVAL, falling
back to REQUEST_DATA_STREAM when no request is accepted. A lost link (TCP drop, serial unplug, no
traffic for ``heartbeat_timeout_s``) does not end the iteration: it is reported as ``LinkEvent``
``lost`` / ``regained`` and the transport keeps reconnecting / listening. ``close()`` from any
thread ends ``events()`` within about 0.1 s.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import io
import math
import os
import re
import select
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .frames import BadData, Event, Frame, FrameParser, LinkEvent
from .ingester import NON_VEHICLE_TYPES
from .settings import IngestSettings
from .signing import LinkSigning, signing_for

STATUSTEXT_LEN = 50
"""Bytes of text in one STATUSTEXT."""
POLL_S = 0.1
"""s: longest wait for bytes before the periodic duties (heartbeat, link-loss check) run."""
UDP_BURST = 64
"""Datagrams a UDP link reads at most per call once one has arrived."""
UDP_RCVBUF = 4 << 20
"""Bytes of receive buffer asked for on UDP links (the kernel caps it at net.core.rmem_max): a few
seconds of telemetry, so that a moment when the ingest thread is held up loses no datagram."""
# REQUEST_DATA_STREAM stream ids and the messages ArduPilot sends in them
_STREAMS = {
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: ("RAW_IMU", "SCALED_IMU2", "SCALED_PRESSURE"),
    mavlink.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT",),
    mavlink.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    mavlink.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    mavlink.MAV_DATA_STREAM_EXTRA3: ("AOA_SSA", "AIRSPEED"),
}


class IngestError(Exception):
    """A source cannot be opened or read; the message says what to check."""


class IngestTimeout(IngestError):
    """No vehicle heartbeat within the timeout."""


# ---------------------------------------------------------------------------- transports
class _Transport:
    """Byte transport. ``read`` returns bytes (``b""`` on timeout) or None when the link dropped."""

    connected = True
    description = ""

    def read(self, timeout: float) -> bytes | None:  # pragma: no cover - interface
        raise NotImplementedError

    def write(self, data: bytes) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self) -> None:  # pragma: no cover - interface
        raise NotImplementedError


def _split_host_port(spec: str, conn: str) -> tuple[str, int]:
    host, sep, port = spec.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise IngestError(f"{conn!r}: expected HOST:PORT")
    return host or "0.0.0.0", int(port)


class UdpTransport(_Transport):
    def __init__(self, host: str, port: int, listen: bool) -> None:
        self.listen = listen
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.peers: dict[tuple[str, int], float] = {}
        with contextlib.suppress(OSError):
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF)
        try:
            if listen:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.sock.bind((host, port))
                self.dest = None
            else:
                self.dest = (socket.gethostbyname(host), port)
        except OSError as exc:
            self.sock.close()
            raise IngestError(f"cannot open UDP {'listener on' if listen else 'link to'} {host}:{port}: {exc}") from exc
        self.sock.setblocking(False)
        self.description = f"udp{'in' if listen else 'out'}:{host}:{port}"

    def read(self, timeout: float) -> bytes | None:
        """The datagrams waiting (up to :data:`UDP_BURST`, as one byte string: MAVLink frames carry
        their own boundaries), or b"" after ``timeout`` s without one."""
        try:
            r, _, _ = select.select([self.sock], [], [], timeout)
            if not r:
                return b""
            data, addr = self.sock.recvfrom(65535)
        except (BlockingIOError, ConnectionRefusedError, InterruptedError):
            return b""
        except OSError as exc:
            if exc.errno in (errno.EBADF, errno.ENOTSOCK):
                return b""
            raise
        now = time.monotonic()
        if self.listen:
            self.peers[addr] = now
        chunks = [data]
        recv = self.sock.recvfrom
        for _ in range(UDP_BURST - 1):  # one select and one parse per burst, not per datagram
            try:
                more, addr = recv(65535)
            except OSError:
                break
            chunks.append(more)
            if self.listen:
                self.peers[addr] = now
        return data if len(chunks) == 1 else b"".join(chunks)

    def write(self, data: bytes) -> None:
        try:
            if self.dest is not None:
                self.sock.sendto(data, self.dest)
            else:
                for addr in list(self.peers):
                    self.sock.sendto(data, addr)
        except OSError:
            pass

    def close(self) -> None:
        self.sock.close()


class TcpClientTransport(_Transport):
    """TCP client that reconnects every ``interval`` seconds while the peer is away."""

    def __init__(self, host: str, port: int, interval: float, stop: threading.Event) -> None:
        self.addr = (host, port)
        self.interval = interval
        self.stop = stop
        self.sock: socket.socket | None = None
        self.connected = False
        self.next_try = 0.0
        self.last_error = ""
        self.description = f"tcp:{host}:{port}"
        self._connect()

    def _connect(self) -> bool:
        self.next_try = time.monotonic() + self.interval
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.settimeout(min(2.0, max(self.interval, 0.2)))
        try:
            s.connect(self.addr)
        except OSError as exc:
            s.close()
            self.last_error = str(exc)
            return False
        s.setblocking(False)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock, self.connected = s, True
        return True

    def _drop(self) -> None:
        if self.sock is not None:
            self.sock.close()
        self.sock, self.connected = None, False
        self.next_try = time.monotonic() + self.interval

    def read(self, timeout: float) -> bytes | None:
        if self.sock is None:
            wait = self.next_try - time.monotonic()
            if wait > 0:
                self.stop.wait(min(wait, timeout))
                return b""
            self._connect()
            return b""
        try:
            r, _, _ = select.select([self.sock], [], [], timeout)
            if not r:
                return b""
            data = self.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as exc:
            self.last_error = str(exc)
            self._drop()
            return None
        if not data:
            self.last_error = "connection closed by peer"
            self._drop()
            return None
        return data

    def write(self, data: bytes) -> None:
        if self.sock is None:
            return
        try:
            self.sock.sendall(data)
        except OSError as exc:
            self.last_error = str(exc)

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
        self.sock = None


class TcpServerTransport(_Transport):
    """TCP listener serving one client at a time (a new client replaces the old one)."""

    def __init__(self, host: str, port: int) -> None:
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.listener.bind((host, port))
            self.listener.listen(1)
        except OSError as exc:
            self.listener.close()
            raise IngestError(f"cannot listen on TCP {host}:{port}: {exc}") from exc
        self.listener.setblocking(False)
        self.client: socket.socket | None = None
        self.connected = False
        self.description = f"tcpin:{host}:{port}"

    def read(self, timeout: float) -> bytes | None:
        socks = [self.listener] + ([self.client] if self.client else [])
        try:
            r, _, _ = select.select(socks, [], [], timeout)
        except (OSError, ValueError):
            return b""
        if self.listener in r:
            try:
                c, _ = self.listener.accept()
                c.setblocking(False)
                if self.client is not None:
                    self.client.close()
                self.client, self.connected = c, True
            except OSError:
                pass
        if self.client is not None and self.client in r:
            try:
                data = self.client.recv(65536)
            except (BlockingIOError, InterruptedError):
                return b""
            except OSError:
                data = b""
            if not data:
                self.client.close()
                self.client, self.connected = None, False
                return None
            return data
        return b""

    def write(self, data: bytes) -> None:
        if self.client is not None:
            try:
                self.client.sendall(data)
            except OSError:
                pass

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
        self.listener.close()


class SerialTransport(_Transport):
    """Raw serial port via POSIX termios (8N1, no flow control); reopens after unplug."""

    def __init__(self, device: str, baud: int, interval: float, stop: threading.Event) -> None:
        import termios

        speed = getattr(termios, f"B{baud}", None)
        if speed is None:
            raise IngestError(f"serial {device}: unsupported baud rate {baud}")
        self.device, self.baud, self.speed = device, baud, speed
        self.interval, self.stop = interval, stop
        self.fd: int | None = None
        self.connected = False
        self.next_try = 0.0
        self.description = f"{device}:{baud}"
        try:
            self._open()
        except OSError as exc:
            raise IngestError(f"cannot open serial port {device}: {exc}") from exc

    def _open(self) -> None:
        import termios
        import tty

        fd = os.open(self.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            tty.setraw(fd)
            attrs = termios.tcgetattr(fd)
            attrs[2] = (attrs[2] & ~(termios.CRTSCTS | termios.CSTOPB | termios.PARENB)) | termios.CLOCAL | termios.CREAD
            attrs[4] = attrs[5] = self.speed
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
        except termios.error:
            pass  # pseudo-terminals and some adapters refuse parts of this; raw reads still work
        self.fd, self.connected = fd, True

    def _drop(self) -> None:
        if self.fd is not None:
            try:
                os.close(self.fd)
            except OSError:
                pass
        self.fd, self.connected = None, False
        self.next_try = time.monotonic() + self.interval

    def read(self, timeout: float) -> bytes | None:
        if self.fd is None:
            wait = self.next_try - time.monotonic()
            if wait > 0:
                self.stop.wait(min(wait, timeout))
                return b""
            try:
                self._open()
            except OSError:
                self.next_try = time.monotonic() + self.interval
            return b""
        try:
            r, _, _ = select.select([self.fd], [], [], timeout)
            if not r:
                return b""
            data = os.read(self.fd, 4096)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            self._drop()
            return None
        if not data:
            self._drop()
            return None
        return data

    def write(self, data: bytes) -> None:
        if self.fd is not None:
            try:
                os.write(self.fd, data)
            except OSError:
                pass

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
        self.fd = None


# ---------------------------------------------------------------------------- sources
class _Sender:
    """``file`` object for pymavlink's encoder."""

    def __init__(self, transport: _Transport) -> None:
        self.transport = transport

    def write(self, buf: bytes) -> None:
        self.transport.write(bytes(buf))


class Source:
    """Common interface: ``events()``, ``close()``, ``send_statustext()``, ``info`` (JSON-ready)."""

    connection: str = ""
    live: bool = False

    def __init__(self) -> None:
        self._stop = threading.Event()
        self.info: dict[str, Any] = {"connection": self.connection}

    def events(self) -> Iterator[Event]:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self) -> None:
        self._stop.set()

    def send_statustext(self, severity: int, text: str) -> bool:
        """Send STATUSTEXT on the link; offline sources return False."""
        return False

    def __enter__(self) -> Source:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class BytesSource(Source):
    """A byte string (raw MAVLink stream, or tlog with ``prefix=8``) parsed in-process."""

    def __init__(self, data: bytes | bytearray, prefix: int = 0, chunk: int = 4096, connection: str = "<bytes>",
                 signing: LinkSigning | None = None) -> None:
        self.connection = connection
        super().__init__()
        self.data, self.prefix, self.chunk = data, prefix, chunk
        self.signing = signing or LinkSigning(None)
        """Checks the recorded frames' MAVLink 2 signatures (a log replayed: order and signature)."""

    def events(self) -> Iterator[Event]:
        p = FrameParser(self.prefix)
        screen = self.signing.screen
        for k in range(0, len(self.data), self.chunk):
            if self._stop.is_set():
                return
            for ev in p.feed(self.data[k : k + self.chunk]):
                yield screen(ev)
            self.info["signing"] = self.signing.as_dict()
        for ev in p.finish():
            yield screen(ev)
        self.info["signing"] = self.signing.as_dict()


class TlogSource(BytesSource):
    """A ``.tlog`` file: 8-byte big-endian µs timestamp before each frame (kept as ``host_time``)."""

    def __init__(self, path: str | Path, signing: LinkSigning | None = None) -> None:
        p = Path(path)
        try:
            data = p.read_bytes()
        except OSError as exc:
            raise IngestError(f"cannot read tlog {p}: {exc}") from exc
        super().__init__(data, prefix=8, chunk=65536, connection=str(p), signing=signing)


@contextlib.contextmanager
def _captured_output(into: list[str]) -> Iterator[None]:
    """Capture what is printed while inside, from Python (sys.stdout/stderr) and from C (fds 1 and 2:
    DFReader's compiled indexer writes there), and append it to ``into``. Used only while a log file
    is opened, before any pipeline thread runs."""
    py = io.StringIO()
    saved: list[tuple[int, int]] = []
    with tempfile.TemporaryFile() as tmp:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
                os.dup2(tmp.fileno(), fd)
            except OSError:
                continue
        try:
            with contextlib.redirect_stdout(py), contextlib.redirect_stderr(py):
                yield
        finally:
            for fd, old in saved:
                os.dup2(old, fd)
                os.close(old)
            tmp.seek(0)
            into.append(tmp.read().decode("utf-8", errors="replace"))
            into.append(py.getvalue())


class DataFlashSource(Source):
    """An ArduPilot DataFlash ``.bin`` log read with pymavlink's DFReader."""

    def __init__(self, path: str | Path) -> None:
        self.connection = str(path)
        super().__init__()
        from pymavlink import DFReader

        # DFReader's indexer prints a line per bad byte ("bad header ... at N"): on a damaged log that
        # is a flood of thousands of lines. Keep them, and report them once as junk in events().
        noise: list[str] = []
        try:
            with _captured_output(noise):
                self._reader = DFReader.DFReader_binary(str(path), zero_time_base=False)
        except Exception as exc:
            raise IngestError(f"cannot read DataFlash log {path}: {type(exc).__name__}: {exc}") from exc
        lines = "".join(noise).splitlines()
        self._bad_bytes = sum(1 for x in lines if x.startswith("bad header"))
        more = f" (+{len(lines) - 1} more)" if len(lines) > 1 else ""
        self._index_note = f"DFReader: {lines[0]}{more}" if lines else ""

    def events(self) -> Iterator[Event]:
        if self._bad_bytes:
            yield BadData("junk", self._bad_bytes, self._index_note)
        r = self._reader
        noise = _Noise(count_skipped=not self._bad_bytes)  # the index counted the bad bytes already
        while not self._stop.is_set():
            # DFReader prints what it skips ("Skipped N bad bytes …") on standard error/output: take it
            # as damage counts instead of letting it through to the console
            saved = sys.stdout, sys.stderr
            sys.stdout = sys.stderr = noise
            try:
                rec = r.recv_msg()
            except Exception as exc:
                rec = exc
            finally:
                sys.stdout, sys.stderr = saved
            if noise.text:
                yield from noise.take()
            if isinstance(rec, Exception):
                yield BadData("corrupt", 0, f"DFReader: {type(rec).__name__}: {rec}")
                return
            if rec is None:
                return
            yield Frame(rec, float("nan"), "dataflash")


class _Noise(io.StringIO):
    """What DFReader prints while reading, turned into :class:`BadData`: skipped bytes are junk, failed
    parses and bad messages corrupt records; other lines (the exception text before a failed parse)
    are dropped."""

    _SKIPPED = re.compile(r"Skipped (\d+) bad bytes")
    _CORRUPT = ("Failed to parse", "bad msg", "Failed to transform")

    def __init__(self, count_skipped: bool = True) -> None:
        super().__init__()
        self.count_skipped = count_skipped

    @property
    def text(self) -> str:
        return self.getvalue()

    def take(self) -> Iterator[BadData]:
        lines = self.getvalue().splitlines()
        self.seek(0)
        self.truncate()
        for line in lines:
            m = self._SKIPPED.search(line)
            if m:
                if self.count_skipped:
                    yield BadData("junk", int(m.group(1)), f"DFReader: {line.strip()}")
            elif line.startswith(self._CORRUPT):
                yield BadData("corrupt", 0, f"DFReader: {line.strip()}")


class LiveSource(Source):
    """A live MAVLink link; see the module docstring for behaviour."""

    live = True

    def __init__(self, connection: str, transport: _Transport, settings: IngestSettings,
                 stop: threading.Event | None = None, signing: LinkSigning | None = None) -> None:
        self.connection = connection
        super().__init__()
        if stop is not None:
            self._stop = stop
        self.transport = transport
        self.settings = settings
        self.parser = FrameParser()
        self._lock = threading.Lock()
        self._mav = mavlink.MAVLink(_Sender(transport), srcSystem=settings.own_sysid, srcComponent=settings.own_compid)
        self.signing = signing or LinkSigning(None)
        """MAVLink 2 signing: checks incoming frames, signs outgoing ones (see :mod:`.signing`)."""
        self.signing.setup_sender(self._mav)
        self._force_v1 = False
        self._pending: collections.deque[Event] = collections.deque()
        self._last_gcs_hb = 0.0
        self._last_rx = time.monotonic()
        self._link_up = True
        self.target: tuple[int, int] | None = None
        self._rate_deadline: float | None = None
        self._rate_acks = {"accepted": 0, "rejected": 0}
        self._text_id = 0
        self._iterating = False
        self._closed = False
        self.info.update({"transport": transport.description, "rate_request": {}, "heartbeat": None,
                          "signing": self.signing.as_dict()})

    # -------------------------------------------------------------- sending
    def send_message(self, msg: Any) -> bool:
        """Encode and send one pymavlink message object on the link (thread-safe)."""
        with self._lock:
            if self._closed:
                return False
            try:
                self.signing.stamp(self._mav)
                self._mav.send(msg, force_mavlink1=self._force_v1)
            except Exception:
                return False
        return True

    def send_statustext(self, severity: int, text: str) -> bool:
        """STATUSTEXT to the vehicle/GCS; texts over 50 bytes are sent as chunks (MAVLink 2 id/chunk_seq)."""
        data = text.encode("utf-8", errors="replace")
        chunks = [data[k : k + STATUSTEXT_LEN] for k in range(0, max(len(data), 1), STATUSTEXT_LEN)]
        text_id = 0
        if len(chunks) > 1:
            self._text_id = self._text_id % 65535 + 1
            text_id = self._text_id
        ok = True
        for i, c in enumerate(chunks):
            ok &= self.send_message(self._mav.statustext_encode(int(severity), c, text_id, i))
        return ok

    def _send_gcs_heartbeat(self, now: float) -> None:
        if self.settings.send_heartbeat and now - self._last_gcs_hb >= 1.0:
            self._last_gcs_hb = now
            self.send_message(self._mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                         mavlink.MAV_STATE_ACTIVE))

    def request_rates(self) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL for every ``rates_hz`` entry (fallback decided on the ACKs)."""
        if self.target is None:
            return
        ts, tc = self.target
        sent = []
        for name, hz in self.settings.rates().items():
            msgid = getattr(mavlink, f"MAVLINK_MSG_ID_{name}", None)
            if msgid is None:
                continue
            self.send_message(self._mav.command_long_encode(
                ts, tc, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, float(msgid), 1e6 / hz, 0, 0, 0, 0, 0))
            sent.append(name)
        self._rate_acks = {"accepted": 0, "rejected": 0}
        self._rate_deadline = time.monotonic() + self.settings.rate_ack_timeout_s
        self.info["rate_request"] = {"method": "SET_MESSAGE_INTERVAL", "messages": sent, **self._rate_acks}

    def _fallback_streams(self) -> None:
        assert self.target is not None
        ts, tc = self.target
        rates = self.settings.rates()
        for stream, names in _STREAMS.items():
            hz = max((rates[n] for n in names if n in rates), default=0.0)
            if hz > 0:
                self.send_message(self._mav.request_data_stream_encode(ts, tc, stream, max(1, round(hz)), 1))
        self.info["rate_request"] = {"method": "REQUEST_DATA_STREAM", "messages": sorted(rates), **self._rate_acks}

    # -------------------------------------------------------------- receiving
    def _is_vehicle_heartbeat(self, msg: Any) -> bool:
        if msg.get_type() != "HEARTBEAT":
            return False
        if msg.type in NON_VEHICLE_TYPES or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return False
        return self.settings.sysid is None or msg.get_srcSystem() == self.settings.sysid

    def _on_frame(self, msg: Any) -> None:
        name = msg.get_type()
        if self.target is None and self._is_vehicle_heartbeat(msg):
            self.target = (msg.get_srcSystem(), msg.get_srcComponent())
            self._force_v1 = bool(getattr(msg, "_msgbuf", b"\xfd")[0] == 0xFE)
            self.info["heartbeat"] = {"sysid": self.target[0], "compid": self.target[1],
                                      "mavlink": 1 if self._force_v1 else 2}
        elif name == "COMMAND_ACK" and msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and self._rate_deadline:
            self._rate_acks["accepted" if msg.result == mavlink.MAV_RESULT_ACCEPTED else "rejected"] += 1
            self.info["rate_request"].update(self._rate_acks)

    def _pump(self, timeout: float) -> list[Event]:
        """Read once, parse, and run the periodic duties; returns the new events."""
        now = time.monotonic()
        self._send_gcs_heartbeat(now)
        data = self.transport.read(timeout)
        out: list[Event] = []
        if data is None:
            self.parser.reset()
            if self._link_up:
                self._link_up = False
                detail = getattr(self.transport, "last_error", "") or "link dropped"
                out.append(LinkEvent("lost", detail))
            return out
        if data:
            arrival = time.time()
            for ev in map(self.signing.screen, self.parser.feed(data)):
                if isinstance(ev, Frame):
                    ev = Frame(ev.msg, arrival)
                    self._last_rx = time.monotonic()
                    self._on_frame(ev.msg)
                    if not self._link_up:
                        self._link_up = True
                        out.append(LinkEvent("regained"))
                        if self.settings.request_rates and self.target is not None:
                            self.request_rates()
                out.append(ev)
            self.info["signing"] = self.signing.as_dict()
        now = time.monotonic()
        if self._link_up and now - self._last_rx > self.settings.heartbeat_timeout_s:
            self._link_up = False
            out.append(LinkEvent("lost", f"no data for {self.settings.heartbeat_timeout_s:g} s"))
        if self._rate_deadline is not None and now >= self._rate_deadline:
            self._rate_deadline = None
            if self._rate_acks["accepted"] == 0 and self.target is not None:
                self._fallback_streams()
        return out

    def wait_heartbeat(self, timeout: float | None, on_wait: Callable[[float], None] | None = None) -> None:
        """Block until an autopilot heartbeat arrives; frames seen meanwhile are kept for ``events()``.

        ``timeout`` (s): raise :class:`IngestTimeout` after this long (None: wait until closed).
        ``on_wait(elapsed_s)`` is called about once a second while waiting. Closing the source meanwhile
        raises :class:`IngestError`."""
        t0 = time.monotonic()
        deadline = math.inf if timeout is None else t0 + timeout
        next_note = t0
        while self.target is None:
            if self._stop.is_set():
                raise IngestError(f"{self.connection}: closed while waiting for a heartbeat")
            now = time.monotonic()
            left = deadline - now
            if left <= 0:
                assert timeout is not None
                raise IngestTimeout(self._timeout_message(timeout))
            if on_wait is not None and now >= next_note:
                on_wait(now - t0)
                next_note += 1.0
            self._pending.extend(self._pump(min(POLL_S, left)))
        self._last_rx = time.monotonic()
        self._last_gcs_hb = 0.0
        self._send_gcs_heartbeat(self._last_rx)  # a udpin peer is known only now
        self._pending.appendleft(LinkEvent("connected", self.transport.description))
        if self.settings.request_rates:
            self.request_rates()

    def _timeout_message(self, timeout: float) -> str:
        c = self.connection
        who = f" from sysid {self.settings.sysid}" if self.settings.sysid is not None else ""
        if isinstance(self.transport, TcpClientTransport) and not self.transport.connected:
            return (f"no heartbeat on {c} within {timeout:g} s: could not connect ({self.transport.last_error}) "
                    "— is SITL / the vehicle listening on that port?")
        if isinstance(self.transport, UdpTransport) and self.transport.listen:
            hint = "is the vehicle sending to this port? (check its output address, firewall, and that no other program holds the port)"
        elif isinstance(self.transport, TcpServerTransport):
            hint = "has the vehicle connected to this port?"
        elif isinstance(self.transport, SerialTransport):
            hint = "check the baud rate, wiring and that the port's SERIALn_PROTOCOL is MAVLink"
        else:
            hint = "is the vehicle listening at that address and replying?"
        frames = "bytes arrived but no autopilot heartbeat" if self.parser._buf or self._pending else "nothing received"
        if self.signing.counts.rejected:
            return (f"no heartbeat{who} on {c} within {timeout:g} s that MAVLink signing lets through "
                    f"({self.signing.describe()}) — is the signing key the vehicle's, and does the vehicle sign?")
        return f"no heartbeat{who} on {c} within {timeout:g} s ({frames}) — {hint}"

    def events(self) -> Iterator[Event]:
        self._iterating = True
        try:
            while self._pending:
                yield self._pending.popleft()
            while not self._stop.is_set():
                yield from self._pump(POLL_S)
        finally:
            self._shutdown()

    def _shutdown(self) -> None:
        with self._lock:
            if not self._closed:
                self._closed = True
                self.transport.close()

    def close(self) -> None:
        self._stop.set()
        if not self._iterating:
            self._shutdown()


# ---------------------------------------------------------------------------- open_source
def _serial_spec(conn: str, default_baud: int) -> tuple[str, int] | None:
    if not (conn.startswith("/dev/") or conn.upper().startswith("COM") or conn.startswith("serial:")):
        return None
    spec = conn[len("serial:"):] if conn.startswith("serial:") else conn
    for sep in (",", ":"):
        dev, s, baud = spec.rpartition(sep)
        if s and baud.isdigit() and dev:
            return dev, int(baud)
    return spec, default_baud


def _signing(settings: IngestSettings, *, live: bool) -> LinkSigning:
    try:
        return signing_for(settings, live=live)
    except ValueError as exc:  # the key file: missing, unreadable, or readable by others
        raise IngestError(str(exc)) from exc


def open_link(connection: str, settings: IngestSettings | None = None,
              stop: threading.Event | None = None) -> Source:
    """Open any supported connection string (see module docstring) without waiting: a live link is
    bound (or connecting) and receiving when this returns; :meth:`LiveSource.wait_heartbeat` waits
    for the vehicle. Raises :class:`IngestError` if the link cannot be opened (a port in use) or its
    signing key cannot be read."""
    s = settings or IngestSettings()
    conn = connection.strip()
    low = conn.lower()
    if low.endswith((".tlog", ".mavlink")) and ":" not in conn.split("/")[-1]:
        return TlogSource(conn, _signing(s, live=False))
    if low.endswith(".bin"):
        if not Path(conn).is_file():
            raise IngestError(f"no such DataFlash log: {conn}")
        return DataFlashSource(conn)
    if low.endswith(".ulg"):
        if not Path(conn).is_file():
            raise IngestError(f"no such ULog: {conn}")
        from .ulog import ULogSource

        return ULogSource(conn)
    stop = stop or threading.Event()
    serial = _serial_spec(conn, s.baud)
    transport: _Transport
    if serial is not None:
        transport = SerialTransport(serial[0], serial[1], s.reconnect_interval_s, stop)
    elif low.startswith(("udpin:", "udp:")):
        transport = UdpTransport(*_split_host_port(conn.split(":", 1)[1], conn), listen=True)
    elif low.startswith("udpout:"):
        transport = UdpTransport(*_split_host_port(conn.split(":", 1)[1], conn), listen=False)
    elif low.startswith("tcpin:"):
        transport = TcpServerTransport(*_split_host_port(conn.split(":", 1)[1], conn))
    elif low.startswith("tcp:"):
        host, port = _split_host_port(conn.split(":", 1)[1], conn)
        transport = TcpClientTransport(host, port, s.reconnect_interval_s, stop)
    elif conn.count(":") == 1 and conn.rpartition(":")[2].isdigit():
        transport = UdpTransport(*_split_host_port(conn, conn), listen=True)
    elif Path(conn).is_file():
        raise IngestError(f"{conn}: unknown log type (expected .tlog, .bin or .ulg)")
    else:
        raise IngestError(
            f"unrecognised connection {conn!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
            "tcpin:HOST:PORT, /dev/ttyXXX[:BAUD], a .tlog, .bin or .ulg file"
        )
    try:
        signing = _signing(s, live=True)
    except IngestError:
        transport.close()
        raise
    return LiveSource(conn, transport, s, stop, signing)


def open_source(connection: str, settings: IngestSettings | None = None,
                stop: threading.Event | None = None) -> Source:
    """Open any supported connection string (see module docstring).

    Live links block until a vehicle heartbeat arrives (``IngestTimeout`` after
    ``settings.heartbeat_timeout_s``) and then request message rates (unless ``request_rates`` is off).
    """
    s = settings or IngestSettings()
    src = open_link(connection, s, stop)
    if isinstance(src, LiveSource):
        try:
            src.wait_heartbeat(s.heartbeat_timeout_s)
        except BaseException:
            src.close()
            raise
    return src
