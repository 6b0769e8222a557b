"""What goes wrong in the field is an error, said while it happens and in the exit code: a full disk,
input that is not MAVLink, damaged input, a truth file that cannot be read.

Real files and processes: ``/dev/full``, a small tmpfs (where root can mount one), random bytes and
text named as logs, a damaged tlog and DataFlash log, ``uavfdd replay`` / ``monitor`` / ``review``.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers_mavlink import DataFlashWriter
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "logs" / "sample.tlog"
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def _replay(log: Path | str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uavfdd", "replay", str(log), "--fast", "--no-zenoh", *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=600, env=ENV)


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 256 KiB tmpfs (skipped where it cannot be mounted: not root, no mount)."""
    where = tmp_path / "small"
    where.mkdir()
    if shutil.which("mount") is None:
        pytest.skip("no mount command")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(where)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode(errors='replace').strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", str(where)], capture_output=True)


def _messages(path: Path) -> int:
    with path.open("rb") as fh:
        return sum(1 for _ in make_reader(fh).iter_messages())


# ------------------------------------------------------------------------------------------ full disk
def test_an_mcap_on_dev_full_is_an_error_at_once() -> None:
    r = _replay(SAMPLE, "--mcap", "/dev/full")
    assert r.returncode == 2
    assert "cannot write the MCAP file /dev/full" in r.stderr and "No space left" in r.stderr


def test_a_disk_that_fills_during_a_replay_fails_it_and_keeps_a_readable_mcap(small_disk: Path) -> None:
    mcap = small_disk / "replay.mcap"
    r = _replay(SAMPLE, "--mcap", str(mcap))
    assert r.returncode == 1, r.stderr
    assert "No space left on device" in r.stderr and "recording stopped" in r.stderr
    assert "end of log" in r.stdout  # the replay itself ran to the end: alerts and summary as usual
    assert "raised" in r.stdout
    n = _messages(mcap)  # a finished file up to the last chunk written whole
    assert n > 100


def test_a_live_monitor_warns_as_soon_as_the_disk_is_full(small_disk: Path, free_udp_port: int) -> None:
    mcap = small_disk / "live.mcap"
    mon = subprocess.Popen([sys.executable, "-m", "uavfdd", "monitor", f"udpin:127.0.0.1:{free_udp_port}",
                            "--no-zenoh", "--mcap", str(mcap), "--no-request-rates"],
                           cwd=ROOT, env=ENV, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(mon.stderr.readline, "")), daemon=True)
    sim = None
    try:
        assert "waiting for a heartbeat" in mon.stderr.readline()
        reader.start()
        sim = subprocess.Popen([sys.executable, "-m", "uavfdd", "simulate", "--udp", f"127.0.0.1:{free_udp_port}",
                                "--duration", "300", "--speed", "10"], cwd=ROOT, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 300
        while not any("No space left" in x for x in lines) and time.monotonic() < deadline:
            time.sleep(0.2)
        warned_while_running = any("No space left" in x for x in lines) and mon.poll() is None
    finally:
        if sim is not None:
            sim.kill()
            sim.wait()
        mon.send_signal(signal.SIGTERM)
        out = mon.stdout.read()
        mon.wait(120)
        reader.join(10)
    assert warned_while_running, "".join(lines)
    assert mon.returncode == 1
    assert any(x.startswith("error: sink mcap") for x in lines)
    assert _messages(mcap) > 0 and "FAILED" in out


def test_a_disk_that_fills_at_any_point_leaves_an_mcap_that_reads(small_disk: Path, payload_factory) -> None:
    """The disk fills at 24 different points of an MCAP being written (a filler file takes the rest
    of the tmpfs first), chunks flushed every few messages: each time the write fails once, the sink
    says so on close, and the file it leaves reads to its end with the standard reader (CRCs
    checked), holding a prefix of what was written. (Cut at the offset of its last flush, a file
    once ended inside a chunk whose header the writer had not patched yet, and did not read.)"""
    from uavfdd.sinks.mcap_sink import McapSettings, McapSink, McapWriteError

    ticks = iter(range(10**9))
    for k in range(24):
        filler = small_disk / "filler"
        filler.write_bytes(b"\0" * (150_000 + 3_000 * k))
        path = small_disk / f"fill{k}.mcap"
        sink = McapSink(McapSettings(path=str(path), flush_interval_s=3.0, chunk_size=4096),
                        clock=lambda: float(next(ticks)))
        failed = 0
        for i in range(20_000):
            try:
                sink.on_estimate(payload_factory["estimate"](t_boot=i * 0.1))
            except McapWriteError:
                failed += 1
                break
        with pytest.raises(McapWriteError, match="ended early"):
            sink.close()
        assert failed == 1
        with path.open("rb") as fh:
            times = [m.log_time for _, _, m in make_reader(fh, validate_crcs=True).iter_messages(log_time_order=False)]
        assert times and times == sorted(times) and times[0] == 0
        path.unlink()
        filler.unlink()


# ------------------------------------------------------------------------------------------ not MAVLink
@pytest.mark.parametrize("name, content, says", [
    ("empty.tlog", b"", "is empty"),
    ("random.tlog", bytes(range(256)) * 40 + os.urandom(20000), "is not a MAVLink log"),
    ("text.bin", b"this is a text file, not a DataFlash log\n" * 500, "is not a MAVLink log"),
])
def test_input_that_is_not_mavlink_says_so_and_fails(tmp_path: Path, name: str, content: bytes, says: str) -> None:
    log = tmp_path / name
    log.write_bytes(content)
    r = _replay(log, "--mcap", "none")
    assert r.returncode == 2, r.stdout + r.stderr
    assert f"{log} {says}" in r.stderr and "Traceback" not in r.stderr
    assert "Skipped" not in r.stdout + r.stderr


def test_damaged_input_is_replayed_and_its_damage_counted_in_the_summary(tmp_path: Path) -> None:
    data = bytearray(SAMPLE.read_bytes())
    for k in range(10_000, len(data), 50_000):  # flip a byte every 50 kB: bad CRCs and lost frames
        data[k] ^= 0xFF
    log = tmp_path / "damaged.tlog"
    log.write_bytes(bytes(data) + bytes(8) + b"\xfd\x1c\x00")  # and a truncated record (timestamp, 3 of 40 bytes)
    r = _replay(log, "--mcap", "none")
    assert r.returncode == 0, r.stderr
    m = re.search(r"damaged input: (.*)", r.stdout)
    assert m and "bad CRC" in m.group(1) and "truncated" in m.group(1), r.stdout
    assert "raised" in r.stdout  # the flight is still monitored


def test_a_damaged_dataflash_log_keeps_pymavlink_quiet_and_counts_the_skipped_bytes(tmp_path: Path) -> None:
    w = DataFlashWriter().standard_formats()
    for k in range(600):
        w.record("IMU", TimeUS=k * 20_000, I=0, AccX=0.0, AccY=0.0, AccZ=-9.81, GyrX=0.0, GyrY=0.0, GyrZ=0.0)
        if k == 300:
            w.data += b"\x00\x01\x02garbage between records" * 40
    log = w.save(tmp_path / "damaged.bin")
    r = _replay(log, "--mcap", "none")
    assert r.returncode == 0, r.stderr
    assert "Skipped" not in r.stdout + r.stderr and "bad header" not in r.stdout + r.stderr
    m = re.search(r"damaged input: ([\d,]+) junk bytes", r.stdout)
    assert m and int(m.group(1).replace(",", "")) >= 40 * 26, r.stdout


# ------------------------------------------------------------------------------------------ truth files
def test_review_says_when_it_ignores_a_malformed_truth_file(tmp_path: Path) -> None:
    log = tmp_path / "flight.tlog"
    shutil.copy(SAMPLE, log)
    (tmp_path / "flight.truth.json").write_text('{"faults": [')
    r = subprocess.run([sys.executable, "-m", "uavfdd", "review", str(log), "--out", str(tmp_path / "out"), "--no-mcap"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert re.search(r"warning: truth file .*flight\.truth\.json ignored", r.stderr), r.stderr
