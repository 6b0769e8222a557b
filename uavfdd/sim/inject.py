"""Faults injected into a recorded flight: a real ``.tlog`` in, the same ``.tlog`` with its air data
made faulty out, and the truth beside it.

The simulator is not the world, so a detector's figures should also come from real sensors in real
turbulence. A recorded flight has real noise, smoothing, quantisation, lag and gusts; what it lacks
is a known fault. This module adds one, with the same fault kinds as ``uavfdd simulate`` (additive
kinds on the reading; the pitot-static failures of :mod:`uavfdd.sim.failures` on the pressures the
sensor measures), and leaves every other byte of the log as it was.

What is rewritten, per vehicle (system id), on the vehicle's own boot clock (``time_boot_ms`` of
the last timed message, as the ingest reads it):

* airspeed: ``AIRSPEED.airspeed`` (and ``raw_press``), ``SCALED_PRESSURE.press_diff`` and
  ``VFR_HUD.airspeed``, each from its own healthy value. The recorded equivalent airspeed stands
  for the true dynamic pressure ``q = ½ ρ₀ EAS²``; the pressure kinds act on it and on the static
  pressure (``SCALED_PRESSURE.press_abs``, else ISA at the reported altitude); an additive airspeed
  fault of ``Δ`` m/s is added to the *true* airspeed the monitor sees (``EAS + Δ √(ρ/ρ₀)``). A
  blocked static port also freezes ``SCALED_PRESSURE.press_abs``;
* angle of attack and sideslip: ``AOA_SSA`` and ``NAMED_VALUE_FLOAT`` named ``AOA`` / ``SSA``
  (degrees), additive kinds only.

Rewritten frames are re-packed with their own sequence number, system and component ids and
MAVLink version; a signed frame that is rewritten loses its signature (counted). Frames that do not
decode are not copied (counted). Times in the faults are vehicle boot seconds (the truth's
``boot_offset_s`` is 0).
"""

from __future__ import annotations

import math
import struct
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import atmosphere as atm
from ..channels import DEG_TO_RAD
from .failures import PRESSURE_KINDS, sensed_pressures, tas_from_sensed
from .faults import Fault, FaultSpecError, apply_channel, schedule_to_json

AIRSPEED_FIELDS = {"AIRSPEED": "airspeed", "SCALED_PRESSURE": "press_diff", "VFR_HUD": "airspeed"}
"""The airspeed-bearing message of each source and its field (EAS m/s, or Δp hPa for press_diff)."""
ANGLE_NAMES = {"aoa": "AOA", "sideslip": "SSA"}
"""The field of ``AOA_SSA`` and the ``NAMED_VALUE_FLOAT`` name of each vane (degrees)."""
_TS = struct.Struct(">Q")


class InjectError(ValueError):
    """The log or the faults cannot be injected (no such channel in the log, a window outside it…)."""


@dataclass
class InjectReport:
    """What :func:`inject_tlog` did: frames copied, rewritten per message type, dropped, unsigned."""

    frames: int = 0
    rewritten: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    undecodable: int = 0
    unsigned: int = 0
    span_s: tuple[float, float] = (math.nan, math.nan)


@dataclass
class _Series:
    """One source's healthy values on the boot clock, and where each sits in the frame list."""

    t: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)
    idx: list[int] = field(default_factory=list)


def _read(path: Path) -> tuple[list[Any], int]:
    from ..ingest.frames import BadData, Frame, FrameParser

    parser = FrameParser(prefix=8)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InjectError(f"{path}: {exc.strerror or exc}") from None
    events = parser.feed(data) + parser.finish()
    frames = [e for e in events if isinstance(e, Frame)]
    bad = sum(1 for e in events if isinstance(e, BadData))
    return frames, bad


REBOOT_S = 1.0
"""s: ``time_boot_ms`` going back by more than this on one component is a reboot (refused)."""


def _boot_times(frames: Sequence[Any]) -> list[float]:
    """Each frame's vehicle boot time (s): its own ``time_boot_ms``, else the last one of the same
    system and component (NaN before any; a ``time_boot_ms`` of 0 is no time). Raises
    :class:`InjectError` on a reboot: the fault times would be ambiguous."""
    last: dict[tuple[int, int], float] = {}
    out = []
    for fr in frames:
        msg = fr.msg
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        tb = getattr(msg, "time_boot_ms", None)
        if isinstance(tb, int) and tb > 0:
            t = tb * 1e-3
            if t < last.get(key, -math.inf) - REBOOT_S:
                raise InjectError(f"system {key[0]} component {key[1]} rebooted (its clock went from "
                                  f"{last[key]:.1f} s back to {t:.1f} s): split the log at the reboot")
            last[key] = t
        out.append(last.get(key, math.nan))
    return out


def _interp(t: np.ndarray, ts: list[float], vs: list[float]) -> np.ndarray | None:
    """``vs`` at times ``ts`` interpolated at ``t`` (None without any)."""
    if not ts:
        return None
    x, y = np.asarray(ts), np.asarray(vs)
    order = np.argsort(x, kind="stable")
    return np.interp(t, x[order], y[order])


def _faulty_eas(t: np.ndarray, eas: np.ndarray, p_s: np.ndarray, rho: np.ndarray, faults: Sequence[Fault],
                rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The faulty EAS (m/s) and reported static pressure (Pa) of one airspeed source at times ``t``."""
    pressure = [f for f in faults if f.kind in PRESSURE_KINDS]
    additive = [f for f in faults if f.kind not in PRESSURE_KINDS]
    rho0 = np.full_like(eas, atm.RHO0)
    dp, ps_out = sensed_pressures(t, np.abs(eas), p_s, rho0, pressure, rng)
    sensed = tas_from_sensed(dp, rho0) * np.where(eas < 0, -1.0, 1.0)  # the EAS the pressure stands for
    scale = np.sqrt(rho / atm.RHO0)  # EAS per TAS
    faulty = apply_channel(t, sensed / scale, "airspeed", additive, rng) * scale
    on = np.zeros(t.shape, dtype=bool)
    for f in faults:
        on |= f.active(t)
    out = np.array(eas, dtype=float, copy=True)  # outside the faults, the recorded values exactly
    out[on] = faulty[on]
    return out, ps_out


def inject_tlog(src: str | Path, out: str | Path, faults: Sequence[Fault], seed: int = 0,
                pitot_ratio: float = 2.0 / atm.RHO0, sysid: int | None = None,
                names: tuple[str, str] = ("AOA", "SSA"), named_value_degrees: bool = True) -> InjectReport:
    """Write ``out``: the tlog ``src`` with ``faults`` (SI, times in vehicle boot seconds) injected into
    the air data of vehicle ``sysid`` (None: every vehicle that sends air data).

    ``pitot_ratio`` maps ``SCALED_PRESSURE.press_diff`` to EAS (``EAS = √(ratio · Δp)``), and
    ``names`` / ``named_value_degrees`` are the ``NAMED_VALUE_FLOAT`` vanes, as the ingest's settings
    say. Raises :class:`InjectError` when a fault's sensor is not in the log, its window misses the
    flight or the log holds a reboot. Returns what was rewritten."""
    src, out = Path(src), Path(out)
    if src.resolve() == out.resolve():
        raise InjectError("the output must not overwrite the input log")
    frames, bad = _read(src)
    if not frames:
        raise InjectError(f"{src}: no MAVLink frame decoded")
    times = _boot_times(frames)
    rep = InjectReport(frames=len(frames), undecodable=bad)
    finite = [x for x in times if math.isfinite(x)]
    if not finite:
        raise InjectError(f"{src}: no message carries time_boot_ms, so there is no vehicle clock")
    rep.span_s = (min(finite), max(finite))
    for f in faults:
        if f.t_on >= rep.span_s[1] or f.t_off <= rep.span_s[0]:
            raise InjectError(f"fault {f.to_spec()} lies outside the log's boot clock "
                              f"{rep.span_s[0]:.1f}–{rep.span_s[1]:.1f} s")
    rng = np.random.default_rng(seed)
    vane_scale = DEG_TO_RAD if named_value_degrees else 1.0
    vane_names = dict(zip(("aoa", "sideslip"), names, strict=True))
    # per vehicle: airspeed sources (per component and instance), static pressure and temperature,
    # altitude, angle sources
    air: dict[tuple[int, int, str, int], _Series] = defaultdict(_Series)
    ang: dict[tuple[int, int, str, str], _Series] = defaultdict(_Series)
    ps: dict[int, _Series] = defaultdict(_Series)
    temp: dict[int, _Series] = defaultdict(_Series)
    alt: dict[int, _Series] = defaultdict(_Series)
    diff_seen: set[tuple[int, int]] = set()  # SCALED_PRESSURE with a non-zero press_diff (the ingest's rule)
    for i, (fr, t) in enumerate(zip(frames, times, strict=True)):
        msg = fr.msg
        sid, cid = msg.get_srcSystem(), msg.get_srcComponent()
        if not math.isfinite(t) or (sysid is not None and sid != sysid):
            continue
        name = msg.get_type()
        if name in AIRSPEED_FIELDS:
            v = float(getattr(msg, AIRSPEED_FIELDS[name]))
            if name == "SCALED_PRESSURE":
                p_abs, t_k = float(msg.press_abs) * 100.0, float(msg.temperature) * 0.01 + 273.15
                if math.isfinite(p_abs) and 1000.0 <= p_abs <= 120000.0:  # what the ingest takes
                    ps[sid].t.append(t), ps[sid].v.append(p_abs), ps[sid].idx.append(i)
                    temp[sid].t.append(t), temp[sid].v.append(t_k)
                if v != 0.0 and math.isfinite(v):
                    diff_seen.add((sid, cid))
                v = math.copysign(math.sqrt(pitot_ratio * abs(v) * 100.0), v)
            if name == "VFR_HUD":
                alt[sid].t.append(t), alt[sid].v.append(float(msg.alt))
            if math.isfinite(v):
                s = air[(sid, cid, name, int(getattr(msg, "id", 0) or 0))]
                s.t.append(t), s.v.append(v), s.idx.append(i)
        elif name == "GLOBAL_POSITION_INT" and sid not in alt:
            alt[sid].t.append(t), alt[sid].v.append(msg.alt * 1e-3)
        elif name == "AOA_SSA":
            for sensor, fld in ANGLE_NAMES.items():
                s = ang[(sid, cid, name, sensor)]
                s.t.append(t), s.v.append(float(getattr(msg, fld)) * DEG_TO_RAD), s.idx.append(i)
        elif name == "NAMED_VALUE_FLOAT":
            nm = msg.name if isinstance(msg.name, str) else bytes(msg.name).decode("ascii", "replace")
            for sensor, fld in vane_names.items():
                if nm.rstrip("\x00") == fld:
                    s = ang[(sid, cid, name, sensor)]
                    s.t.append(t), s.v.append(float(msg.value) * vane_scale), s.idx.append(i)
    for key in [k for k in air if k[2] == "SCALED_PRESSURE" and k[:2] not in diff_seen]:
        del air[key]  # a press_diff of 0 all along: no airspeed source (the ingest would not read it)
    for f in faults:
        have = air if f.sensor == "airspeed" else {k: s for k, s in ang.items() if k[3] == f.sensor}
        if not have:
            raise InjectError(f"fault {f.to_spec()}: the log has no {f.sensor} channel to inject it into")
    new: dict[int, dict[str, float]] = defaultdict(dict)
    air_faults = [f for f in faults if f.sensor == "airspeed"]
    if air_faults:
        for (sid, _cid, name, _inst), s in air.items():
            t = np.asarray(s.t)
            eas = np.asarray(s.v)
            p = _interp(t, ps[sid].t, ps[sid].v)
            if p is None:
                h = _interp(t, alt[sid].t, alt[sid].v)
                p = np.asarray(atm.isa_pressure(atm.geopotential_altitude(h if h is not None else np.zeros_like(t))))
            tk = _interp(t, temp[sid].t, temp[sid].v)
            isa_t = np.asarray(atm.isa_temperature(atm.pressure_altitude(p)), dtype=float)
            tk = isa_t if tk is None else np.where((tk > 150.0) & (tk < 350.0), tk, isa_t)
            bad_eas, ps_out = _faulty_eas(t, eas, p, np.asarray(atm.density(p, tk)), air_faults, rng)
            for k, i in enumerate(s.idx):
                if bad_eas[k] == eas[k]:
                    continue
                fld = AIRSPEED_FIELDS[name]
                if name == "SCALED_PRESSURE":
                    new[i][fld] = math.copysign(bad_eas[k] ** 2 / pitot_ratio, bad_eas[k]) / 100.0
                else:
                    new[i][fld] = float(bad_eas[k])
                    if name == "AIRSPEED":
                        new[i]["raw_press"] = math.copysign(bad_eas[k] ** 2 / pitot_ratio, bad_eas[k]) / 100.0
            if name == "SCALED_PRESSURE" and any(f.kind == "static" for f in air_faults):
                for k, i in enumerate(s.idx):
                    if ps_out[k] != p[k]:
                        new[i]["press_abs"] = float(ps_out[k]) / 100.0
    for (_sid, _cid, name, sensor), s in ang.items():
        mine = [f for f in faults if f.sensor == sensor]
        if not mine:
            continue
        t, v = np.asarray(s.t), np.asarray(s.v)
        bad_v = apply_channel(t, v, sensor, mine, rng)
        for k, i in enumerate(s.idx):
            if bad_v[k] != v[k]:
                new[i][ANGLE_NAMES[sensor] if name == "AOA_SSA" else "value"] = float(
                    bad_v[k] / (DEG_TO_RAD if name == "AOA_SSA" else vane_scale))
    _write(out, frames, new, rep)
    return rep


def _pack(msg: Any, changes: dict[str, float]) -> bytes:
    from ..ingest.frames import MAGIC_V1, mavlink

    old = bytes(msg.get_msgbuf())
    for k, v in changes.items():
        setattr(msg, k, v)
    mav = mavlink.MAVLink(None, srcSystem=msg.get_srcSystem(), srcComponent=msg.get_srcComponent())
    mav.seq = msg.get_seq()
    return bytes(msg.pack(mav, force_mavlink1=old[0] == MAGIC_V1))


def _write(out: Path, frames: Sequence[Any], new: dict[int, dict[str, float]], rep: InjectReport) -> None:
    from ..ingest.frames import MAGIC_V2

    chunks = []
    for i, fr in enumerate(frames):
        buf = bytes(fr.msg.get_msgbuf())
        if i in new:
            rep.rewritten[fr.msg.get_type()] += 1
            if buf[0] == MAGIC_V2 and buf[2] & 0x01:
                rep.unsigned += 1
            buf = _pack(fr.msg, new[i])
        chunks.append(_TS.pack(round(fr.host_time * 1e6)) + buf)
    tmp = out.with_name(out.name + ".part")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(b"".join(chunks))
        tmp.replace(out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise InjectError(f"{out}: {exc.strerror or exc}") from None


def truth_document(src: str | Path, faults: Sequence[Fault], seed: int) -> dict[str, Any]:
    """The truth file of an injected log: the faults (SI) on the vehicle boot clock (``boot_offset_s`` 0)."""
    doc = schedule_to_json(faults)
    return {"scenario": Path(src).stem + "+" + "+".join(f.to_spec() for f in faults),
            "source": f"{Path(src).name} with faults injected by uavfdd inject (seed {seed})",
            "boot_offset_s": 0.0,
            "note": "t_on/t_off are vehicle boot seconds; the air data outside the faults are the recording's.",
            **doc}


__all__ = ["InjectError", "InjectReport", "inject_tlog", "truth_document", "FaultSpecError"]
