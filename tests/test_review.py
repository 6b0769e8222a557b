"""Post-flight review: reports from .tlog / .bin / MCAP, truth scoring, self-contained HTML,
the review MCAP read back with the mcap reader, batch review with one CSV row per flight."""

from __future__ import annotations

import csv
import json
import math
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from helpers_foxglove import decode_sdk
from helpers_mavlink import DataFlashWriter
from mcap.reader import make_reader

from uavfdd import atmosphere as atm
from uavfdd.cli import main
from uavfdd.review.report import csv_rows
from uavfdd.review.run import ReviewSettings, expand_inputs, review_flight, review_many
from uavfdd.scoring import faults_on_boot_clock, score
from uavfdd.sim.faults import parse_fault
from uavfdd.sim.vehicle import SimSettings, simulate

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "logs" / "sample.tlog"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _settings(out: Path, **kw) -> ReviewSettings:
    return ReviewSettings(out_dir=str(out), dpi=60, **kw)


@pytest.fixture(scope="module")
def flights(tmp_path_factory) -> Path:
    """A folder with two short simulated flights: +6 m/s airspeed bias in light turbulence, and a clean one."""
    d = tmp_path_factory.mktemp("flights")
    simulate(SimSettings(turbulence="light", duration=45.0, seed=11, out=str(d / "bias.tlog"),
                         faults=(parse_fault("airspeed:bias:15:28:6"),)))
    simulate(SimSettings(turbulence="light", duration=30.0, seed=12, out=str(d / "clean.tlog")))
    return d


@pytest.fixture(scope="module")
def bias_review(flights, tmp_path_factory):
    out = tmp_path_factory.mktemp("review")
    fr = review_flight(flights / "bias.tlog", _settings(out))
    assert fr.ok, fr.error
    return fr


class _Refs(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.refs: list[tuple[str, str, str]] = []

    def handle_starttag(self, tag, attrs):
        for k, v in attrs:
            if k in ("src", "href", "srcset", "data", "poster", "action") and v is not None:
                self.refs.append((tag, k, v))
        if tag in ("script", "link", "iframe"):
            self.refs.append((tag, "tag", dict(attrs).get("src") or dict(attrs).get("href") or ""))


def _assert_offline(html_text: str) -> list[tuple[str, str, str]]:
    p = _Refs()
    p.feed(html_text)
    for tag, k, v in p.refs:
        low = v.strip().lower()
        assert not low.startswith(("http:", "https:", "//", "ftp:")), (tag, k, v[:80])
        if tag == "img":
            assert low.startswith("data:image/png;base64,"), v[:80]
        if tag in ("script", "link", "iframe"):
            assert tag == "script" and v == "", (tag, v[:80])  # scripts inline, nothing loaded
    assert "@import" not in html_text.lower()
    return p.refs


def test_generated_bias_is_in_the_alert_table(bias_review, flights):
    truth = json.loads((flights / "bias.truth.json").read_text())
    (v,) = bias_review.vehicles
    rows = [r for r in v.alert_rows if r["sensor"] == "airspeed"]
    assert rows, v.summary
    t_on, t_off = truth["boot_offset_s"] + 15.0, truth["boot_offset_s"] + 28.0
    first = rows[0]
    assert t_on <= first["raised"] <= t_off
    # the bias reported in the table (mean over the alert) within 1 m/s of the injected +6 m/s
    assert first["bias"] == pytest.approx(6.0, abs=1.0)
    assert first["bias_sigma"] > 0
    # the report's score is the scoring module's, and agrees with the table
    sc = v.score
    assert sc is not None and sc["detected"][0]["detected"]
    assert sc["detected"][0]["delay_s"] == pytest.approx(first["raised"] - t_on, abs=1e-9)
    assert sc["detected"][0]["bias_error"] == pytest.approx(first["bias"] - 6.0, abs=1e-9)
    # a false alarm: any alert raised for a sensor without a fault at that moment
    assert sc["false_alarms"] == sum(1 for r in v.alert_rows if not (r["sensor"] == "airspeed" and t_on <= r["raised"] <= t_off))
    text = " ".join(v.summary)
    assert "airspeed read" in text and "m/s high from" in text and "detected after" in text


def test_sample_log_alert_table_matches_its_truth(tmp_path):
    fr = review_flight(SAMPLE, _settings(tmp_path))
    assert fr.ok, fr.error
    truth = json.loads(SAMPLE.with_name("sample.truth.json").read_text())
    faults = faults_on_boot_clock(truth)
    (v,) = fr.vehicles
    assert v.score is not None and len(v.score["detected"]) == len(truth["faults"])
    # whatever the estimator said: every table row is either raised while its own sensor has a truth
    # fault, or counted as a false alarm — nothing unaccounted
    n_false = 0
    for r in v.alert_rows:
        inside = [f for f in faults if f["sensor"] == r["sensor"] and f["t_on"] <= r["raised"] <= f["t_off"]]
        if not inside:
            n_false += 1
    assert v.score["false_alarms"] == n_false
    for d, f in zip(v.score["detected"], faults, strict=True):
        hits = [r for r in v.alert_rows if r["sensor"] == f["sensor"] and f["t_on"] <= r["raised"] <= f["t_off"]]
        assert d["detected"] == bool(hits)
        if hits:
            assert d["delay_s"] == pytest.approx(hits[0]["raised"] - f["t_on"])
    # the scores equal an independent call on the recorded alerts
    assert score(faults, v.alerts, [], [])["detected"] == v.score["detected"]
    # each truth fault is reported in plain language, detected or missed
    lines = [s for s in v.summary if s.startswith("Truth:")]
    assert len(lines) == len(faults)


def test_html_is_self_contained_and_pngs_match(bias_review):
    out = Path(bias_review.out_dir)
    html_text = Path(bias_review.html).read_text(encoding="utf-8")
    refs = _assert_offline(html_text)
    links = [v for t, k, v in refs if t == "a"]
    figures = bias_review.vehicles[0].figures
    assert set(figures) == {"telemetry", "probabilities", "faults", "qd0"}
    for name in figures.values():  # the PNGs for archives, beside the page and linked from it
        assert (out / name).read_bytes().startswith(PNG_MAGIC) and name in links
    # the interactive figures: BokehJS inlined and the figures' document in the page
    assert "Bokeh" in html_text and "data-root-id" in html_text and "fault estimate" in html_text
    # the alert table is in the page: sensor, times and the bias in m/s
    row = bias_review.vehicles[0].alert_rows[0]
    assert f"{row['raised']:.2f}" in html_text and "m/s" in html_text and "Against the truth file" in html_text


def test_review_mcap_reads_back_and_reviews_the_same(bias_review, tmp_path):
    with open(bias_review.mcap, "rb") as fh:
        reader = make_reader(fh)
        topics: dict[str, int] = {}
        alerts = []
        log_lines = []
        for _s, ch, msg in reader.iter_messages():
            topics[ch.topic] = topics.get(ch.topic, 0) + 1
            if ch.topic == "/uavfdd/alert":
                alerts.append(json.loads(msg.data))
            elif ch.topic == "/uavfdd/log":
                log_lines.append(decode_sdk("foxglove.Log", msg.data).message)
    v = bias_review.vehicles[0]
    assert topics["/uavfdd/estimate"] == v.n_estimates
    assert alerts == v.alerts
    assert [m for m in log_lines if m in {a["message"] for a in alerts}] == [a["message"] for a in alerts]
    assert {"/mavlink/ATTITUDE", "/mavlink/SCALED_IMU", "/mavlink/AIRSPEED", "/uavfdd/status"} <= set(topics)
    # review the MCAP: from its recorded estimates, and by running the estimator over its raw telemetry
    mcap_in = tmp_path / "bias.mcap"
    mcap_in.write_bytes(Path(bias_review.mcap).read_bytes())
    rec = review_flight(mcap_in, _settings(tmp_path / "rec", use_truth=False))
    assert rec.ok and rec.estimates_from == "mcap"
    assert rec.vehicles[0].alert_rows == v.alert_rows
    assert rec.vehicles[0].n_estimates == v.n_estimates
    rerun = review_flight(mcap_in, _settings(tmp_path / "rerun", estimates="rerun", use_truth=False))
    assert rerun.ok and rerun.estimates_from == "rerun"
    a, b = rerun.vehicles[0].alert_rows, v.alert_rows
    assert [(r["sensor"], r["raised"], r["cleared"]) for r in a] == [(r["sensor"], r["raised"], r["cleared"]) for r in b]
    assert [r["bias"] for r in a] == pytest.approx([r["bias"] for r in b], abs=1e-6)
    # telemetry came through the rebuilt MAVLink messages too
    assert rerun.ingest["counters"]["samples"] > 1000


def test_batch_csv_has_one_row_per_flight_with_single_review_numbers(flights, bias_review, tmp_path):
    paths = expand_inputs([flights])
    assert [Path(p).name for p in paths] == ["bias.tlog", "clean.tlog"]
    batch = review_many(paths, _settings(tmp_path / "batch"), jobs=2)
    assert all(f.ok for f in batch.flights)
    with open(batch.csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["name"] for r in rows] == ["bias", "clean"]
    singles = [bias_review, review_flight(paths[1], _settings(tmp_path / "single"))]
    for row, single in zip(rows, csv_rows(singles), strict=True):
        for key in ("alerts", "alerts_airspeed", "alerts_aoa", "alerts_sideslip", "estimates", "detected", "missed",
                    "false_alarms", "duration_s", "vehicle", "method"):
            want = single.get(key)
            got = row[key]
            if isinstance(want, float):
                assert float(got) == pytest.approx(want, rel=1e-5), key
            else:
                assert got == ("" if want is None else str(want)), key
    assert rows[0]["detected"] == "1" and rows[0]["false_alarms"] == "0"
    index = Path(batch.index_html).read_text()
    refs = _assert_offline(index)
    links = [v for t, k, v in refs if t == "a"]
    assert "bias/report.html" in links and "clean/report.html" in links and "flights.csv" in links
    for link in links:
        assert (Path(batch.index_html).parent / link).is_file()


def test_cli_review_single_and_errors(flights, tmp_path, capsys):
    assert main(["review", str(flights / "clean.tlog"), "--out", str(tmp_path), "--method", "dmae"]) == 0
    out = capsys.readouterr().out
    assert "report:" in out and (tmp_path / "clean" / "report.html").is_file()
    assert (tmp_path / "clean" / "probabilities.png").read_bytes().startswith(PNG_MAGIC)
    assert main(["review", str(tmp_path / "missing.tlog"), "--out", str(tmp_path)]) == 2
    assert "no such file" in capsys.readouterr().err
    bogus = tmp_path / "notes.txt"
    bogus.write_text("hello")
    assert main(["review", str(bogus), "--out", str(tmp_path)]) == 1
    assert "unknown flight file type" in capsys.readouterr().out
    assert main(["review", str(flights), "--out", str(tmp_path), "--jobs", "0"]) == 2


def test_damaged_log_is_reviewed_not_crashed(flights, tmp_path):
    data = bytearray((flights / "bias.tlog").read_bytes())
    rng = np.random.default_rng(5)
    for k in rng.integers(0, len(data), 300):
        data[k] ^= 0xFF
    broken = tmp_path / "broken.tlog"
    broken.write_bytes(bytes(data[: len(data) * 2 // 3]))
    fr = review_flight(broken, _settings(tmp_path / "out"))
    assert fr.ok, fr.error
    c = fr.ingest["counters"]
    assert c["bad_crc"] + c["junk"] + c["corrupt"] > 0  # counted and reported
    assert "ingest:" in Path(fr.html).read_text()
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    fr = review_flight(empty, _settings(tmp_path / "out"))
    assert not fr.ok and "no telemetry" in fr.error


def test_dataflash_bin_review(tmp_path):
    """A straight-and-level DataFlash flight, kinematically consistent (θ = α, A = −g·[−sθ, 0, cθ])."""
    rng = np.random.default_rng(2)
    w = DataFlashWriter().standard_formats()
    p, temp = atm.isa(500.0)[:2]
    g, theta, v_tas = 9.81, math.radians(4.0), 22.0
    eas = v_tas * math.sqrt(atm.isa(500.0)[2] / atm.RHO0)
    for k in range(40 * 50):
        t_us = 10_000_000 + 20_000 * k
        w.record("IMU", TimeUS=t_us, I=0, GyrX=rng.normal(0, 0.003), GyrY=rng.normal(0, 0.003),
                 GyrZ=rng.normal(0, 0.003), AccX=g * math.sin(theta) + rng.normal(0, 0.05),
                 AccY=rng.normal(0, 0.05), AccZ=-g * math.cos(theta) + rng.normal(0, 0.05))
        w.record("ATT", TimeUS=t_us + 1, DesRoll=0, Roll=rng.normal(0, 0.1), DesPitch=0,
                 Pitch=4.0 + rng.normal(0, 0.1), DesYaw=0, Yaw=90.0 + rng.normal(0, 0.3))
        if k % 5 == 0:
            t = k / 50
            bias = 6.0 if 20.0 <= t < 30.0 else 0.0
            w.record("BARO", TimeUS=t_us + 2, I=0, Alt=500.0, Press=p, Temp=temp - 273.15)
            w.record("ARSP", TimeUS=t_us + 3, I=0, Airspeed=eas + bias + rng.normal(0, 0.3), DiffPress=300.0,
                     Temp=20.0)
            w.record("AOA", TimeUS=t_us + 4, AOA=4.0 + rng.normal(0, 0.2), SSA=rng.normal(0, 0.2))
    path = w.save(tmp_path / "level.bin")
    (tmp_path / "level.truth.json").write_text(json.dumps(
        {"boot_offset_s": 10.0, "faults": [{"sensor": "airspeed", "kind": "bias", "t_on": 20.0, "t_off": 30.0,
                                            "magnitude": 6.0}]}))
    fr = review_flight(path, _settings(tmp_path / "out"))
    assert fr.ok, fr.error
    assert fr.kind == "bin" and fr.estimates_from == "rerun"
    (v,) = fr.vehicles
    assert v.n_estimates > 200 and v.duration_s == pytest.approx(40.0, abs=0.1)
    assert v.score is not None and v.score["detected"][0]["detected"], v.summary
    assert v.score["detected"][0]["bias_est"] == pytest.approx(6.0, abs=1.0)
    _assert_offline(Path(fr.html).read_text())


def test_settings_paper_limits_config_and_bad_values(tmp_path, flights, capsys):
    from dataclasses import replace

    from uavfdd.estimator.settings import EstimatorSettings
    from uavfdd.ingest import IngestSettings
    from uavfdd.review.run import PAPER_SPEED_LIMIT, with_profile_limits

    paper = with_profile_limits(ReviewSettings(estimator=EstimatorSettings(profile="paper")))
    assert paper.ingest.max_airspeed == PAPER_SPEED_LIMIT and paper.ingest.max_ground_speed == PAPER_SPEED_LIMIT
    own = ReviewSettings(estimator=EstimatorSettings(profile="paper"), ingest=IngestSettings(max_airspeed=300.0))
    assert with_profile_limits(own).ingest.max_airspeed == 300.0  # a chosen limit is kept
    uav = ReviewSettings()
    assert with_profile_limits(uav) is uav
    with pytest.raises(ValueError, match="estimates"):
        replace(uav, estimates="maybe")
    with pytest.raises(ValueError, match="profile"):
        ReviewSettings(estimator=EstimatorSettings(profile="jet"))
    cfg = tmp_path / "review.toml"
    cfg.write_text('[review]\ndpi = 50\nwrite_mcap = false\n[estimator]\nmethod = "dmae"\n')
    assert main(["review", str(flights / "clean.tlog"), "--out", str(tmp_path / "o"), "--config", str(cfg)]) == 0
    assert "method dmae ·" in (tmp_path / "o" / "clean" / "report.html").read_text()
    assert not (tmp_path / "o" / "clean" / "clean.review.mcap").exists()
    cfg.write_text("[review]\ndpyi = 50\n")
    assert main(["review", str(flights / "clean.tlog"), "--out", str(tmp_path / "o"), "--config", str(cfg)]) == 2
    assert "unknown setting" in capsys.readouterr().err
    # recorded estimates only exist in an MCAP
    assert main(["review", str(flights / "clean.tlog"), "--out", str(tmp_path / "o"), "--from-mcap-estimates"]) == 1
    assert "only in an MCAP" in capsys.readouterr().out


def test_review_of_an_mcap_recorded_by_replay(flights, bias_review, tmp_path, capsys):
    """The monitor's own MCAP (``uavfdd replay --fast --mcap``: payloads and raw telemetry) reviews like the log."""
    mcap_path = tmp_path / "bias.mcap"
    assert main(["replay", str(flights / "bias.tlog"), "--fast", "--no-zenoh", "--mcap", str(mcap_path)]) == 0
    capsys.readouterr()
    (tmp_path / "bias.truth.json").write_bytes((flights / "bias.truth.json").read_bytes())
    fr = review_flight(mcap_path, _settings(tmp_path / "out"))
    assert fr.ok, fr.error
    assert fr.kind == "mcap" and fr.estimates_from == "mcap" and fr.truth_file
    (v,) = fr.vehicles
    want = bias_review.vehicles[0]
    assert [(r["sensor"], r["raised"], r["cleared"]) for r in v.alert_rows] == \
        [(r["sensor"], r["raised"], r["cleared"]) for r in want.alert_rows]
    assert v.score["detected"] == want.score["detected"]
    # the telemetry overview comes from the recorded /mavlink/* messages, re-ingested
    assert v.sysid == 1 and fr.ingest["counters"]["samples"] > 1000
    _assert_offline(Path(fr.html).read_text())


def test_unfinished_mcap_is_reviewed_up_to_the_damage(bias_review, tmp_path):
    data = Path(bias_review.mcap).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 3 // 5])  # no summary, no footer, a torn chunk at the end
    fr = review_flight(cut, _settings(tmp_path / "out", use_truth=False))
    assert fr.ok, fr.error
    assert fr.ingest["counters"]["mcap_truncated"] == 1
    (v,) = fr.vehicles
    full = bias_review.vehicles[0]
    assert 0 < v.n_estimates < full.n_estimates
    # what was read is a prefix of the full record
    assert v.alerts == full.alerts[: len(v.alerts)]
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap at all")
    fr = review_flight(tmp_path / "junk.mcap", _settings(tmp_path / "out"))
    assert not fr.ok and "not an MCAP file" in fr.error


def test_dataflash_mcap_rerun(tmp_path):
    """The review MCAP of a .bin holds DataFlash records on /mavlink/<NAME>; re-running over it agrees."""
    w = DataFlashWriter().standard_formats()
    p, temp = atm.isa(300.0)[:2]
    rng = np.random.default_rng(4)
    for k in range(30 * 50):
        t_us = 5_000_000 + 20_000 * k
        w.record("IMU", TimeUS=t_us, I=0, GyrX=0.0, GyrY=0.0, GyrZ=0.0, AccX=9.81 * math.sin(math.radians(3)),
                 AccY=0.0, AccZ=-9.81 * math.cos(math.radians(3)))
        w.record("ATT", TimeUS=t_us + 1, DesRoll=0, Roll=0.0, DesPitch=0, Pitch=3.0, DesYaw=0, Yaw=45.0)
        if k % 5 == 0:
            w.record("BARO", TimeUS=t_us + 2, I=0, Alt=300.0, Press=p, Temp=temp - 273.15)
            w.record("ARSP", TimeUS=t_us + 3, I=0, Airspeed=20.0 + rng.normal(0, 0.3) + (6.0 if 12 <= k / 50 < 20 else 0.0),
                     DiffPress=250.0, Temp=20.0)
            w.record("AOA", TimeUS=t_us + 4, AOA=3.0 + rng.normal(0, 0.2), SSA=rng.normal(0, 0.2))
    path = w.save(tmp_path / "df.bin")
    first = review_flight(path, _settings(tmp_path / "a"))
    assert first.ok, first.error
    again = review_flight(first.mcap, _settings(tmp_path / "b", estimates="rerun"))
    assert again.ok, again.error
    assert "mcap_unrebuildable" not in again.ingest["counters"]
    a, b = first.vehicles[0], again.vehicles[0]
    assert b.n_estimates == a.n_estimates > 100
    assert [(r["sensor"], r["raised"], r["cleared"]) for r in b.alert_rows] == \
        [(r["sensor"], r["raised"], r["cleared"]) for r in a.alert_rows]


def test_mcap_raw_records_are_rebuilt_with_their_component() -> None:
    """A gimbal's ATTITUDE in an MCAP comes back from component 154 (and is then ignored as data, as on
    the live link); a record written before ``_compid`` existed comes back from the autopilot."""
    from uavfdd.review.collect import rebuild_mavlink

    fields = {"time_boot_ms": 1000, "roll": 0.9, "pitch": 0.0, "yaw": 0.0, "rollspeed": 0.0,
              "pitchspeed": 0.0, "yawspeed": 0.0, "_sysid": 1, "_host_time": None}
    msg = rebuild_mavlink("ATTITUDE", {**fields, "_compid": 154})
    assert msg.get_srcSystem() == 1 and msg.get_srcComponent() == 154 and msg.roll == 0.9
    assert rebuild_mavlink("ATTITUDE", fields).get_srcComponent() == 1
