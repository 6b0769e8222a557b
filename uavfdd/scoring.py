"""Scoring a run against its injected faults: one set of definitions, used by review, reproduce,
evaluate and demo alike.

All times given to one call must be on the same clock (for a ``uavfdd simulate`` log convert the truth
file's flight times with :func:`faults_on_boot_clock`). Fault magnitudes and estimates are SI (m/s, rad).

Definitions:

- a fault is **detected** when a ``raised`` alert for its sensor falls within ``[t_on, t_off]``;
  ``delay_s`` = time of the first such alert − ``t_on``;
- a **false alarm** is any ``raised`` alert for a sensor that has no fault at that moment (no fault of
  *that* sensor with ``t_on ≤ t ≤ t_off``), whatever another sensor is doing and however soon after a
  fault ended: a healthy sensor called faulty. ``false_alarms`` counts them all, split into
  ``false_alarms_at_end`` (``end_alerts``: raised in some ``(t_off, t_off + grace_s]``, typically a model
  that missed the onset, absorbed the bias and sees the end as a new fault of the opposite sign, or a
  vane called faulty as the airspeed fault ends), ``false_alarms_wrong_sensor`` (inside another sensor's
  ``[t_on, t_off]`` and not at an end) and ``false_alarms_fault_free`` (outside every
  ``[t_on, t_off + grace_s]``, ``grace_s = 2``);
- ``false_alarm_fraction`` is the fraction of fault-free estimator epochs with the raw ``p_af > p_nf``
  (the paper's own criterion); an epoch is fault-free when it lies outside every
  ``[t_on, t_off + grace_s]`` — the grace, so the filters' recovery after a fault ends is not
  counted;
- a detected fault's alert is **held** past its end when it is still raised ``grace_s`` after
  ``t_off`` (``held_after_s`` = its clearing time, or the end of the data, − ``t_off``): a monitor
  that keeps reporting a fault that has gone away; ``alerts_held`` counts them, and
  ``false_alert_s`` is the time alerts stayed up for a healthy sensor (past ``t_off + grace_s`` of a
  fault they detected, or from a false alarm until it cleared or the data ended);
- estimation error, for bias faults only: ``bias_error`` = estimated − true bias, where the estimate
  is the mean ``f̂`` the alert reported when it cleared (or, if it never cleared, the value at raising);
  and, when the probability-weighted estimates ``f̂_w = p_af f̂`` (eq. 27) are given,
  ``rmse_f_weighted`` per channel over every epoch against the true fault vector (0 outside faults;
  epochs where a non-bias fault acts on that channel are left out).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from .channels import FAULT_KEYS, SENSORS

GRACE_S = 2.0


def _num(value: Any, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} must be a number, got {value!r}") from exc
    return v


def normalise_faults(faults: Iterable[Mapping[str, Any] | Any]) -> list[dict[str, Any]]:
    """Faults as dicts ``{sensor, kind, t_on, t_off, bias}``.

    Accepts truth-file entries (``magnitude``), the ``injected`` entries of :func:`score`'s result (``bias``, kind implied),
    or objects with those attributes (e.g. :class:`uavfdd.sim.faults.Fault`). ``bias`` is the
    magnitude for ``kind == "bias"`` and ``None`` otherwise. Raises ``ValueError`` on a bad entry.
    """
    out = []
    for i, f in enumerate(faults):
        get = f.get if isinstance(f, Mapping) else (lambda k, d=None, _f=f: getattr(_f, k, d))
        sensor = get("sensor")
        if sensor not in SENSORS:
            raise ValueError(f"fault {i}: sensor must be one of {SENSORS}, got {sensor!r}")
        kind = str(get("kind", "bias") or "bias")
        t_on = _num(get("t_on"), f"fault {i} t_on")
        t_off = _num(get("t_off"), f"fault {i} t_off")
        if not (math.isfinite(t_on) and t_off >= t_on):
            raise ValueError(f"fault {i}: need finite t_on <= t_off, got {t_on!r}, {t_off!r}")
        mag = get("magnitude", None)
        if mag is None:
            mag = get("bias", None)
        bias = _num(mag, f"fault {i} magnitude") if (kind == "bias" and mag is not None) else None
        out.append({"sensor": sensor, "kind": kind, "t_on": t_on, "t_off": t_off, "bias": bias})
    return out


def faults_on_boot_clock(truth: Mapping[str, Any]) -> list[dict[str, Any]]:
    """A ``.truth.json`` document's faults with times moved to the vehicle clock
    (``t_boot = boot_offset_s + t``)."""
    offset = _num(truth.get("boot_offset_s", 0.0) or 0.0, "boot_offset_s")
    faults = normalise_faults(truth.get("faults") or [])
    for f in faults:
        f["t_on"] += offset
        f["t_off"] += offset
    return faults


def _raised(alerts: Iterable[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    return [a for a in alerts if a.get("state") == "raised" and math.isfinite(float(a.get("t_boot", math.nan)))]


def _clearing(alerts: Sequence[Mapping[str, Any]], raised: Mapping[str, Any]) -> Mapping[str, Any] | None:
    """The first ``cleared`` alert of the same sensor (and vehicle) after ``raised``."""
    t = float(raised["t_boot"])
    for a in alerts:
        if (a.get("state") == "cleared" and a.get("sensor") == raised.get("sensor")
                and a.get("vehicle") == raised.get("vehicle") and float(a.get("t_boot", -math.inf)) >= t):
            return a
    return None


def in_any_window(t: np.ndarray, faults: Sequence[Mapping[str, Any]], grace_s: float = GRACE_S) -> np.ndarray:
    """Boolean mask: ``t`` inside some ``[t_on, t_off + grace_s]``."""
    t = np.asarray(t, dtype=float)
    mask = np.zeros(t.shape, dtype=bool)
    for f in faults:
        mask |= (t >= f["t_on"]) & (t <= f["t_off"] + grace_s)
    return mask


def true_fault_vector(t: np.ndarray, faults: Sequence[Mapping[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """True fault vector at times ``t`` (N×3, SI) and a mask (N×3) of where it is known.

    Bias faults add their magnitude on ``[t_on, t_off)`` (as injected); epochs under a non-bias fault
    are marked unknown for that channel.
    """
    t = np.asarray(t, dtype=float)
    f = np.zeros((t.size, 3))
    known = np.ones((t.size, 3), dtype=bool)
    for flt in faults:
        j = SENSORS.index(flt["sensor"])
        on = (t >= flt["t_on"]) & (t < flt["t_off"])
        if flt["kind"] == "bias" and flt["bias"] is not None:
            f[on, j] += flt["bias"]
        else:
            known[on, j] = False
    return f, known


def score(
    injected_faults: Iterable[Mapping[str, Any] | Any],
    alerts: Sequence[Mapping[str, Any]],
    estimates_t: Sequence[float] | np.ndarray,
    estimates_fault_flag: Sequence[bool] | np.ndarray,
    *,
    estimates_f_weighted: np.ndarray | None = None,
    grace_s: float = GRACE_S,
) -> dict[str, Any]:
    """Score alerts and raw decisions against injected faults (the shape of a run in ``uavfdd reproduce``'s
    ``results.json``).

    ``alerts``: ``uavfdd.Alert`` payloads (``t_boot``, ``sensor``, ``state``, ``bias``, ``bias_sigma``).
    ``estimates_t`` / ``estimates_fault_flag``: each epoch's time and raw ``p_af > p_nf``.
    ``estimates_f_weighted``: optional N×3 array of ``f̂_w`` (m/s, rad, rad; NaN where absent).

    Returns ``{"injected", "detected", "false_alarms", "false_alarms_at_end", "end_alerts",
    "false_alarms_wrong_sensor", "false_alarms_fault_free", "alerts_held", "false_alert_s",
    "false_alarm_list", "false_alarm_fraction", "fault_free_epochs", "rmse_f_weighted"?}``; ``detected``
    has one entry per injected fault with ``sensor``, ``kind``, ``t_on``, ``t_off``, ``detected``,
    ``delay_s`` (None if missed), ``bias_true`` (None unless a bias), for detected faults
    ``alert_kind`` (the first alert's ``kind``), ``held_after_s`` and ``held``, and for detected biases
    ``bias_est``, ``bias_sigma``, ``bias_error``; ``false_alarm_list`` has ``{t_boot, sensor, bias,
    kind, why}`` per false alarm (``why``: ``at_end``, ``wrong_sensor`` or ``fault_free``).
    ``false_alarm_fraction`` is None without fault-free epochs.
    """
    faults = normalise_faults(injected_faults)
    alerts = list(alerts)
    raised = sorted(_raised(alerts), key=lambda a: float(a["t_boot"]))
    t = np.asarray(estimates_t, dtype=float).ravel()
    t_end = max([float(a["t_boot"]) for a in alerts if math.isfinite(float(a.get("t_boot", math.nan)))]
                + t[np.isfinite(t)].tolist(), default=-math.inf)  # the end of the data
    detected = []
    false_alert_s = 0.0
    for f in faults:
        hits = [a for a in raised if a.get("sensor") == f["sensor"] and f["t_on"] <= float(a["t_boot"]) <= f["t_off"]]
        entry: dict[str, Any] = {"sensor": f["sensor"], "kind": f["kind"], "t_on": f["t_on"], "t_off": f["t_off"],
                                 "detected": bool(hits), "delay_s": None, "bias_true": f["bias"]}
        if hits:
            first = hits[0]
            entry["delay_s"] = float(first["t_boot"]) - f["t_on"]
            entry["alert_kind"] = first.get("kind")
            cleared = _clearing(alerts, first)
            held = (float(cleared["t_boot"]) if cleared is not None else t_end) - f["t_off"]
            entry["held_after_s"] = held
            entry["held"] = held > grace_s and t_end - f["t_off"] > grace_s
            if entry["held"]:
                false_alert_s += held - grace_s
            if f["kind"] == "bias" and f["bias"] is not None:
                src = cleared if cleared is not None and math.isfinite(float(cleared.get("bias", math.nan))) else first
                est = float(src.get("bias", math.nan))
                entry.update(bias_est=est, bias_sigma=float(src.get("bias_sigma", math.nan)),
                             bias_error=est - f["bias"])
        detected.append(entry)
    false_list = []
    for a in raised:
        ta, sensor = float(a["t_boot"]), a.get("sensor")
        if any(f["sensor"] == sensor and f["t_on"] <= ta <= f["t_off"] for f in faults):
            continue  # the sensor is faulty at that moment
        if any(f["t_off"] < ta <= f["t_off"] + grace_s for f in faults):
            why = "at_end"
        elif any(f["t_on"] <= ta <= f["t_off"] for f in faults):
            why = "wrong_sensor"
        else:
            why = "fault_free"
        false_list.append({"t_boot": ta, "sensor": sensor, "bias": a.get("bias"), "kind": a.get("kind"), "why": why})
        cleared = _clearing(alerts, a)
        false_alert_s += max((float(cleared["t_boot"]) if cleared is not None else t_end) - ta, 0.0)
    n_why = {w: sum(1 for x in false_list if x["why"] == w) for w in ("at_end", "wrong_sensor", "fault_free")}

    flag = np.asarray(estimates_fault_flag, dtype=bool).ravel()
    if t.shape != flag.shape:
        raise ValueError(f"estimates_t ({t.size}) and estimates_fault_flag ({flag.size}) differ in length")
    free = ~in_any_window(t, faults, grace_s) & np.isfinite(t)
    n_free = int(np.count_nonzero(free))
    out: dict[str, Any] = {
        "injected": [{k: f[k] for k in ("sensor", "kind", "t_on", "t_off", "bias")} for f in faults],
        "detected": detected,
        "false_alarms": len(false_list),
        "false_alarms_at_end": n_why["at_end"],
        "end_alerts": n_why["at_end"],
        "false_alarms_wrong_sensor": n_why["wrong_sensor"],
        "false_alarms_fault_free": n_why["fault_free"],
        "alerts_held": sum(1 for d in detected if d.get("held")),
        "false_alert_s": false_alert_s,
        "false_alarm_list": false_list,
        "false_alarm_fraction": float(np.count_nonzero(flag & free)) / n_free if n_free else None,
        "fault_free_epochs": n_free,
    }
    if estimates_f_weighted is not None:
        fw = np.asarray(estimates_f_weighted, dtype=float).reshape(-1, 3)
        if fw.shape[0] != t.size:
            raise ValueError(f"estimates_f_weighted has {fw.shape[0]} rows, expected {t.size}")
        truth, known = true_fault_vector(t, faults)
        rmse = {}
        for j, key in enumerate(FAULT_KEYS):
            ok = known[:, j] & np.isfinite(fw[:, j])
            rmse[key] = float(np.sqrt(np.mean((fw[ok, j] - truth[ok, j]) ** 2))) if ok.any() else None
        out["rmse_f_weighted"] = rmse
    return out


def false_alarm_text(result: Mapping[str, Any]) -> str:
    """One line for people: the false alarms of a :func:`score` result, where they fell, and the alerts
    held past a fault's end, e.g. ``False alarms: 1 (1 at a fault's end); alerts held past a fault's end: 0``."""
    n = int(result.get("false_alarms", 0))
    parts = [f"{result.get(k, 0)} {what}" for k, what in (
        ("false_alarms_at_end", "at a fault's end"), ("false_alarms_wrong_sensor", "on a healthy sensor during another's fault"),
        ("false_alarms_fault_free", "in fault-free flight")) if result.get(k)]
    text = f"False alarms: {n}" + (f" ({', '.join(parts)})" if parts else "")
    return text + f"; alerts held past a fault's end: {int(result.get('alerts_held', 0))}"


def summary_counts(result: Mapping[str, Any]) -> dict[str, int]:
    """``{"detected", "missed", "false_alarms", "alerts_held"}`` counts from a :func:`score` result."""
    det = result.get("detected", [])
    n_det = sum(1 for d in det if d.get("detected"))
    return {"detected": n_det, "missed": len(det) - n_det, "false_alarms": int(result.get("false_alarms", 0)),
            "alerts_held": int(result.get("alerts_held", 0))}
