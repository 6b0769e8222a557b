"""``uavfdd inject``: faults written into a recorded tlog, every other byte kept, read back through the
real ingest (closed forms against the recording's own values)."""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uavfdd import atmosphere as atm
from uavfdd.ingest import Ingester, IngestSettings, open_source
from uavfdd.ingest.frames import Frame, FrameParser
from uavfdd.samples import Airspeed, AngleOfAttack
from uavfdd.scoring import faults_on_boot_clock
from uavfdd.sim.failures import blocked
from uavfdd.sim.faults import parse_fault
from uavfdd.sim.inject import InjectError, inject_tlog
from uavfdd.sim.vehicle import SimSettings, simulate


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("inject") / "clean.tlog"
    simulate(SimSettings(turbulence="light", duration=40.0, seed=3, fast=True, out=str(out)))
    assert json.loads(out.with_name("clean.truth.json").read_text())["boot_offset_s"] == B
    return out


B = 30.0
"""s: the simulator's boot clock at the start of the flight (fault times below are boot seconds)."""


def _frames(path: Path) -> list[Frame]:
    p = FrameParser(prefix=8)
    return [e for e in p.feed(path.read_bytes()) + p.finish() if isinstance(e, Frame)]


def _series(path: Path, kind: type, field: str) -> tuple[np.ndarray, np.ndarray]:
    st = IngestSettings()
    with open_source(str(path), st) as src:
        s = [x for x in Ingester(st).samples(src) if isinstance(x, kind)]
    return np.array([x.t for x in s]), np.array([getattr(x, field) for x in s])


def test_bias_is_added_to_the_true_airspeed_inside_the_window_only(flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "bias.tlog"
    rep = inject_tlog(flight, out, [parse_fault(f"airspeed:bias:{B + 20:g}:{B + 30:g}:3")])
    assert rep.rewritten["AIRSPEED"] > 0 and rep.undecodable == 0
    t0, v0 = _series(flight, Airspeed, "tas")
    t1, v1 = _series(out, Airspeed, "tas")
    np.testing.assert_array_equal(t0, t1)
    on = (t0 >= B + 20.0) & (t0 < B + 30.0)
    assert on.sum() > 50
    # the ingest converts EAS to TAS: the injected +3 m/s is on the TAS (to the rounding of the fields)
    assert np.max(np.abs(v1[on] - v0[on] - 3.0)) < 0.02
    np.testing.assert_array_equal(v1[~on], v0[~on])


def test_other_frames_and_host_times_are_kept_byte_for_byte(flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "aoa.tlog"
    inject_tlog(flight, out, [parse_fault(f"aoa:bias:{B + 10:g}:{B + 20:g}:2")])
    a, b = _frames(flight), _frames(out)
    assert len(a) == len(b)
    changed = 0
    for fa, fb in zip(a, b, strict=True):
        assert fa.host_time == fb.host_time
        assert fa.msg.get_type() == fb.msg.get_type() and fa.msg.get_seq() == fb.msg.get_seq()
        if bytes(fa.msg.get_msgbuf()) != bytes(fb.msg.get_msgbuf()):
            changed += 1
            assert fa.msg.get_type() == "AOA_SSA"
            assert fb.msg.AOA - fa.msg.AOA == pytest.approx(2.0, abs=1e-4)
            assert fb.msg.SSA == fa.msg.SSA
    assert changed > 50


def test_aoa_bias_reads_back_in_radians(flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "aoa2.tlog"
    inject_tlog(flight, out, [parse_fault(f"aoa:bias:{B + 10:g}:{B + 20:g}:2")])
    t0, a0 = _series(flight, AngleOfAttack, "alpha")
    _, a1 = _series(out, AngleOfAttack, "alpha")
    on = (t0 >= B + 10.0) & (t0 < B + 20.0)
    np.testing.assert_allclose(a1[on] - a0[on], math.radians(2.0), atol=1e-6)
    np.testing.assert_array_equal(a1[~on], a0[~on])


def test_blocked_ram_port_follows_the_closed_form_of_the_pressures(flight: Path, tmp_path: Path) -> None:
    """The injected EAS is the blocked line's Δp (:func:`uavfdd.sim.failures.blocked`) applied to the
    recording's own dynamic pressure and static pressure."""
    out = tmp_path / "blocked.tlog"
    inject_tlog(flight, out, [parse_fault(f"airspeed:blocked:{B + 15:g}:{B + 35:g}:2:0.5")])
    a = [f.msg for f in _frames(flight) if f.msg.get_type() in ("AIRSPEED", "SCALED_PRESSURE", "ATTITUDE")]
    b = [f.msg for f in _frames(out) if f.msg.get_type() in ("AIRSPEED", "SCALED_PRESSURE", "ATTITUDE")]
    tb, t, eas0, eas1, ps = None, [], [], [], []
    last_ps = math.nan
    for ma, mb in zip(a, b, strict=True):
        if hasattr(ma, "time_boot_ms"):
            tb = ma.time_boot_ms * 1e-3
        if ma.get_type() == "SCALED_PRESSURE":
            last_ps = ma.press_abs * 100.0
        if ma.get_type() == "AIRSPEED" and tb is not None:
            t.append(tb), eas0.append(ma.airspeed), eas1.append(mb.airspeed), ps.append(last_ps)
    t, eas0, eas1, ps = map(np.array, (t, eas0, eas1, ps))
    ok = np.isfinite(ps)
    q = 0.5 * atm.RHO0 * eas0**2
    dp = blocked(t[ok], q[ok], ps[ok], q[ok], B + 15.0, B + 35.0, 2.0, 0.5)
    want = np.sqrt(2.0 * np.abs(dp) / atm.RHO0)
    on = (t[ok] >= B + 15.0) & (t[ok] < B + 35.0)
    # float32 fields: the pressures interpolated between SCALED_PRESSURE messages differ by < 1 Pa
    assert on.sum() > 50
    np.testing.assert_allclose(eas1[ok][on], want[on], atol=0.02)
    assert np.mean(eas1[ok][on] < eas0[ok][on]) > 0.95  # the blocked line reads low


def test_errors_name_the_problem(flight: Path, tmp_path: Path) -> None:
    with pytest.raises(InjectError, match="outside the log"):
        inject_tlog(flight, tmp_path / "x.tlog", [parse_fault("airspeed:bias:500:600:3")])
    with pytest.raises(InjectError, match="overwrite"):
        inject_tlog(flight, flight, [parse_fault(f"airspeed:bias:{B + 10:g}:{B + 20:g}:3")])
    with pytest.raises(InjectError, match="No such file"):
        inject_tlog(tmp_path / "none.tlog", tmp_path / "x.tlog", [parse_fault(f"airspeed:bias:{B + 10:g}:{B + 20:g}:3")])
    assert not (tmp_path / "x.tlog").exists()


def test_cli_writes_the_log_and_a_truth_the_scoring_reads(flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "cli.tlog"
    r = subprocess.run([sys.executable, "-m", "uavfdd", "inject", str(flight), "--fault", f"airspeed:ramp:{B + 12:g}:{B + 30:g}:-0.1",
                        "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    truth = json.loads(out.with_name("cli.truth.json").read_text())
    faults = faults_on_boot_clock(truth)
    assert len(faults) == 1 and faults[0]["kind"] == "ramp" and faults[0]["t_on"] == B + 12.0
    bad = subprocess.run([sys.executable, "-m", "uavfdd", "inject", str(flight), "--fault", "airspeed:nope:1:2:3",
                          "--out", str(tmp_path / "y.tlog")], capture_output=True, text=True)
    assert bad.returncode == 2 and "unknown fault kind" in bad.stderr


def _synthetic_tlog(path: Path, boots: tuple[float, ...] = (0.0,), diff_hpa: float = 0.0) -> None:
    """A small ArduPilot-like log: ATTITUDE, VFR_HUD (20 m/s), SCALED_PRESSURE (``diff_hpa``) and a
    radian NAMED_VALUE_FLOAT "AOA" at 10 Hz for 30 s per boot (``boots``: host start times)."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out = bytearray()
    for host0 in boots:
        for k in range(300):
            tb = 1000 + 100 * k
            for m in (mavlink.MAVLink_attitude_message(tb, 0.0, 0.05, 0.0, 0.0, 0.0, 0.0),
                      mavlink.MAVLink_vfr_hud_message(20.0, 20.0, 0, 50, 100.0, 0.0),
                      mavlink.MAVLink_scaled_pressure_message(tb, 1000.0, diff_hpa, 1500),
                      mavlink.MAVLink_named_value_float_message(tb, b"AOA", 0.05)):
                out += struct.pack(">Q", int((host0 + tb * 1e-3) * 1e6)) + m.pack(mav)
                mav.seq = (mav.seq + 1) % 256
    path.write_bytes(bytes(out))


def test_a_zero_press_diff_is_no_airspeed_source_and_radian_vanes_stay_radians(tmp_path: Path) -> None:
    src, out = tmp_path / "syn.tlog", tmp_path / "syn_bias.tlog"
    _synthetic_tlog(src)
    rep = inject_tlog(src, out, [parse_fault("airspeed:bias:10:20:3"), parse_fault("aoa:bias:10:20:2")],
                      named_value_degrees=False)
    assert rep.rewritten["VFR_HUD"] == 100 and "SCALED_PRESSURE" not in rep.rewritten  # the ingest reads VFR_HUD
    nv = [f.msg for f in _frames(out) if f.msg.get_type() == "NAMED_VALUE_FLOAT"]
    on = [m.value for m in nv if 10000 <= m.time_boot_ms < 20000]
    np.testing.assert_allclose(on, 0.05 + math.radians(2.0), atol=1e-6)  # radians in, radians out
    hud = [f.msg.airspeed for f in _frames(out) if f.msg.get_type() == "VFR_HUD"]
    assert max(hud) == pytest.approx(20.0 + 3.0 * math.sqrt(atm.density(100000.0, 288.15) / atm.RHO0), abs=1e-3)


def test_a_log_with_a_reboot_is_refused(tmp_path: Path) -> None:
    src = tmp_path / "two_boots.tlog"
    _synthetic_tlog(src, boots=(0.0, 100.0), diff_hpa=2.5)
    with pytest.raises(InjectError, match="rebooted"):
        inject_tlog(src, tmp_path / "x.tlog", [parse_fault("airspeed:bias:10:20:3")])
