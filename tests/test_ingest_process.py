"""``replay --fast`` ingest in a child process: the same results as the ingest thread, and clean ends.

Real parts: the real child interpreter, real pipes, real tlogs (the shipped sample and damaged copies
of it), the real estimator; MCAP files are read back with the mcap reader.
"""

from __future__ import annotations

import math
import os
import pickle
import signal
import time
from pathlib import Path
from typing import Any

import pytest
from helpers_sinks import Recorder
from mcap.reader import make_reader

from uavfdd import samples as S
from uavfdd.ingest import IngestError, IngestSettings
from uavfdd.ingest.process import ProcessFeed
from uavfdd.monitor.monitor import Monitor
from uavfdd.monitor.runner import run_replay
from uavfdd.settings import load_settings

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "logs" / "sample.tlog"


def settings(process: bool, **mcap: Any):
    return load_settings(None, {"zenoh": {"enabled": False}, "mcap": {"path": "none", **mcap},
                                "monitor": {"console": False, "fast": True, "progress": False,
                                            "ingest_process": process}}, {})


def replay(path: Path, process: bool) -> tuple[Any, Recorder, Monitor]:
    rec = Recorder()
    mon = Monitor(str(path), settings(process), sinks=[rec])
    with mon:
        assert mon.finished.wait(120)
    return mon.summary(), rec, mon


def same(a: Any, b: Any) -> bool:
    """Equal, with NaN equal to NaN (payloads carry NaN-free JSON values, summaries may not)."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def test_samples_survive_pickling_exactly() -> None:
    items = [
        S.Imu(1.5, 1, 0.1, -0.2, -9.8, 0.01, 0.02, -0.03, source="SCALED_IMU"),
        S.Attitude(1.5, 1, 0.1, 0.05, -3.1, source="ATTITUDE"),
        S.Airspeed(1.6, 1, tas=23.4, indicated=22.0, conversion="isa", source="VFR_HUD"),
        S.AngleOfAttack(1.6, 1, 0.07), S.Sideslip(1.6, 1, -0.01),
        S.GroundVelocity(1.7, 1, 20.0, 3.0, -0.5), S.Position(1.7, 1, -35.1, 149.2, 101.5, source="GPS"),
        S.Heartbeat(2.0, 1, 1, 3, True), S.Text(2.0, 1, 4, "Airspeed 1 fault"), S.Reboot(0.5, 1, 100.0),
        S.RawMessage(2.0, 1, "ATTITUDE", {"roll": 0.1, "q": [1, 2]}, host_time=1.7e9),
        S.RawMessage(2.0, 1, "ATTITUDE", host_time=1.7e9, compid=1, data=b'{"roll":0.1}'),
    ]
    back = pickle.loads(pickle.dumps(items, protocol=pickle.HIGHEST_PROTOCOL))
    assert [type(x) for x in back] == [type(x) for x in items]
    for x, y in zip(back, items, strict=True):  # field by field (GroundVelocity.alt is NaN: NaN != NaN)
        assert same([getattr(x, n) for n in x.__slots__], [getattr(y, n) for n in y.__slots__]), x


@pytest.mark.parametrize("damage", ["none", "corrupt"])
def test_process_ingest_gives_the_same_results_as_the_thread(tmp_path: Path, damage: str) -> None:
    path = SAMPLE
    if damage == "corrupt":
        data = bytearray(SAMPLE.read_bytes())
        for k in range(1000, len(data) - 1000, 9973):  # flip a byte every ~10 kB: CRC failures, resyncs
            data[k] ^= 0x5A
        path = tmp_path / "damaged.tlog"
        path.write_bytes(bytes(data[: len(data) - 7]))  # and end mid-frame
    s_thread, r_thread, _ = replay(path, process=False)
    s_proc, r_proc, mon = replay(path, process=True)
    assert mon.intake.process is not None and mon.intake.process._proc.returncode == 0  # it really ran in a child, which ended
    assert s_proc.reason == s_thread.reason == "end of log"
    assert s_proc.errors == s_thread.errors == []
    for key in ("samples", "imu_samples", "estimates", "statuses", "raw_messages", "estimator_errors", "dropped"):
        assert getattr(s_proc, key) == getattr(s_thread, key), key
    assert s_proc.imu_samples > 5000
    assert same(r_proc.estimates, r_thread.estimates)
    assert same(r_proc.alerts, r_thread.alerts) and len(r_proc.alerts) >= 2  # the sample's two faults
    assert same(s_proc.ingest, s_thread.ingest)  # every counter the ingester keeps, from the child
    if damage == "corrupt":
        c = s_proc.ingest["counters"]
        assert c["bad_crc"] + c["corrupt"] > 0 and c["truncated"] == 1
    # status payloads: the same estimator content (pipeline counters such as queue depth differ by design)
    assert len(r_proc.statuses) == len(r_thread.statuses)
    assert same(r_proc.statuses[-1]["ingest"], r_thread.statuses[-1]["ingest"])


def test_stop_mid_replay_ends_the_child_and_leaves_a_valid_mcap(tmp_path: Path) -> None:
    out = tmp_path / "stopped.mcap"
    s = settings(True, path=str(out))
    mon = Monitor(str(SAMPLE), s)
    mon.start()
    mon.stop()  # at once: the child is told to stop whatever it was doing
    summary = mon.summary()
    assert summary.reason == "stopped"
    assert mon.intake.process is not None and mon.intake.process._proc.returncode is not None  # no orphan left behind
    with out.open("rb") as fh:
        reader = make_reader(fh)
        summ = reader.get_summary()
        assert summ is not None  # finished: footer and summary written
        n = sum(1 for _ in reader.iter_messages())
    assert n == summ.statistics.message_count


def test_killed_child_is_reported_and_the_replay_still_ends(tmp_path: Path) -> None:
    rec = Recorder()
    mon = Monitor(str(SAMPLE), settings(True), sinks=[rec])
    mon.start()
    feed = mon.intake.process
    assert feed is not None
    # the sample yields ~1 MB of pickled samples, far more than a pipe holds: the child is still running
    os.kill(feed._proc.pid, signal.SIGKILL)
    assert mon.finished.wait(60)
    summary = mon.stop()
    assert any("ingest process ended unexpectedly" in e and "-9" in e for e in summary.errors), summary.errors
    assert summary.reason == "ingest failed"
    assert summary.imu_samples < 6001  # what arrived before the kill was still estimated


def test_an_unreadable_log_is_a_clear_error_before_anything_runs(tmp_path: Path) -> None:
    feed = ProcessFeed(str(tmp_path / "missing.tlog"), IngestSettings(), on_stats=lambda s: None)
    t0 = time.monotonic()
    with pytest.raises(IngestError, match="missing.tlog"):
        feed.start()
    assert time.monotonic() - t0 < 30
    assert feed._proc.wait(10) is not None


def test_cli_replay_fast_in_a_child_writes_the_same_mcap_alerts(tmp_path: Path) -> None:
    outs = {}
    for process in (True, False):
        out = tmp_path / f"p{int(process)}.mcap"
        summary = run_replay(SAMPLE, settings(process, path=str(out)), handle_signals=False)
        assert summary.errors == []
        with out.open("rb") as fh:
            outs[process] = [(m.log_time, m.data) for _, ch, m in make_reader(fh).iter_messages()
                             if ch.topic in ("/uavfdd/alert", "/uavfdd/estimate")]
    assert outs[True] == outs[False] and len(outs[True]) > 1000


def test_no_child_interpreter_falls_back_to_the_ingest_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    """If the child cannot be started (here: no interpreter at sys.executable), the replay still runs
    in full on the ingest thread and says why."""
    monkeypatch.setattr("sys.executable", "/nonexistent/python3")
    s_fallback, r_fallback, mon = replay(SAMPLE, process=True)
    assert mon.intake.process is None
    assert any("cannot start the ingest process" in e and "thread instead" in e for e in s_fallback.errors)
    assert s_fallback.reason == "end of log" and s_fallback.imu_samples == 6001
    assert len(r_fallback.alerts) >= 2


def test_a_read_error_in_the_child_is_reported_not_taken_for_a_gone_parent(monkeypatch) -> None:
    """An ``OSError`` while reading the log (a disk error) reaches the parent as an error after what
    was read; a broken pipe to the parent alone ends the child quietly. The child's own function on a
    real pipe; only the read is made to fail."""
    import multiprocessing

    from uavfdd.ingest import process as P

    def failing_events(src, *args, **kwargs):
        yield from []
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(P, "source_events", failing_events)
    r, w = multiprocessing.Pipe(duplex=False)
    P._child(str(SAMPLE), IngestSettings(), w, 2048, 16)
    kinds = []
    while r.poll(1.0):
        try:
            msg = r.recv()
        except EOFError:
            break
        kinds.append((msg[0], msg[4]))
    assert [k for k, _ in kinds] == [P._OPENED, P._ITEMS, P._ERROR]
    assert kinds[-1][1] == "ingest: OSError: [Errno 5] Input/output error"
    r2, w2 = multiprocessing.Pipe(duplex=False)
    r2.close()
    P._child(str(SAMPLE), IngestSettings(), w2, 2048, 16)  # parent gone: returns, raises nothing
