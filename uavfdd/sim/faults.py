"""Air-data sensor faults: additive on the measurements (``y = x + F f + ν``, eq. 22 of Lu et al. 2021),
switched on ``[t_on, t_off)``.

Units: inside the library everything is SI — airspeed in m/s, angles in **rad**, times in seconds
since the start of the flight. Kinds and the meaning of ``magnitude``:

* ``bias``:  ``y + magnitude`` (m/s or rad);
* ``ramp``:  ``y + magnitude · (t − t_on)`` (m/s per s or rad per s), e.g. icing;
* ``stuck``: the channel holds its (noisy) value of the first sample at or after ``t_on``;
  ``magnitude`` is ignored;
* ``noise``: ``y + N(0, magnitude²)`` (extra std, m/s or rad);
* the physical pitot-static failures of the airspeed, in the pressures the sensor measures
  (:mod:`uavfdd.sim.failures`): ``blocked`` (``magnitude`` the decay time constant, s; ``param`` the
  fraction of the dynamic pressure left, default 0), ``trapped`` (``magnitude`` Pa added to the
  trapped total pressure, default 0), ``static`` (no magnitude), ``icing`` (``magnitude`` the airspeed
  scale-factor loss per s, 1/s), ``water`` (``magnitude`` the offset, Pa; ``param`` the noise std, Pa).

Text specs (``--fault`` on the command line) are ``sensor:kind:t_on:t_off:magnitude[:param]`` with angle
magnitudes in **degrees** (deg, deg/s), e.g. ``aoa:bias:80:95:3`` is +3°; ``airspeed:blocked:60:120:2``
a ram port blocked with the drain open, decaying with a 2 s time constant. JSON schedules
(:func:`load_schedule`, the ``faults`` of a ``.truth.json``) are SI (rad), like everything written.
Faults on the same sensor apply in list order.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..channels import DEG_TO_RAD, SENSORS
from .failures import PRESSURE_KINDS

ADDITIVE_KINDS = ("bias", "ramp", "stuck", "noise")
"""Kinds applied to the reading itself (:func:`apply_channel`)."""
KINDS = ADDITIVE_KINDS + PRESSURE_KINDS
OPTIONAL_MAGNITUDE = ("stuck", "trapped", "static")
"""Kinds whose text spec may leave the magnitude out (it is 0)."""


class FaultSpecError(ValueError):
    """A fault specification could not be parsed or is inconsistent."""


@dataclass(frozen=True)
class Fault:
    """One fault: ``sensor`` in :data:`~uavfdd.channels.SENSORS`, ``kind`` in :data:`KINDS`, active ``t_on ≤ t < t_off``.

    ``magnitude`` is SI (m/s, rad; per second for ramps; std for noise; ignored for stuck; for the
    pressure kinds see the module docstring), ``param`` the second number of the pressure kinds that
    have one (None: its default).
    """

    sensor: str
    kind: str
    t_on: float
    t_off: float
    magnitude: float = 0.0
    param: float | None = None

    def __post_init__(self) -> None:
        if self.sensor not in SENSORS:
            raise FaultSpecError(f"unknown sensor {self.sensor!r}; use one of {SENSORS}")
        if self.kind not in KINDS:
            raise FaultSpecError(f"unknown fault kind {self.kind!r}; use one of {KINDS}")
        for name in ("t_on", "t_off", "magnitude"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise FaultSpecError(f"fault {name} must be a number, got {v!r}")
        if not (np.isfinite(self.t_on) and np.isfinite(self.magnitude)):
            raise FaultSpecError(f"fault t_on and magnitude must be finite: {self}")
        if np.isnan(self.t_off) or self.t_off <= self.t_on:
            raise FaultSpecError(f"fault needs t_off > t_on, got t_on={self.t_on}, t_off={self.t_off}")
        if self.kind == "noise" and self.magnitude < 0:
            raise FaultSpecError(f"noise fault needs a non-negative std, got {self.magnitude}")
        if self.param is not None and (isinstance(self.param, bool) or not isinstance(
                self.param, (int, float, np.floating, np.integer)) or not math.isfinite(self.param)):
            raise FaultSpecError(f"fault param must be a finite number, got {self.param!r}")
        if self.kind in PRESSURE_KINDS:
            self._check_pressure_kind()
        elif self.param is not None:
            raise FaultSpecError(f"a {self.kind} fault takes no second number, got {self.param}")

    def _check_pressure_kind(self) -> None:
        if self.sensor != "airspeed":
            raise FaultSpecError(f"a {self.kind} failure is a pitot-static failure: the sensor must be airspeed")
        if self.kind == "blocked" and not self.magnitude > 0:
            raise FaultSpecError(f"a blocked pitot needs a decay time constant > 0 s, got {self.magnitude}")
        if self.kind == "blocked" and not (self.param is None or 0.0 <= self.param <= 1.0):
            raise FaultSpecError(f"a blocked pitot's remaining fraction must be in [0, 1], got {self.param}")
        if self.kind == "icing" and self.magnitude < 0:
            raise FaultSpecError(f"icing needs a scale-factor loss rate >= 0 per s, got {self.magnitude}")
        if self.kind == "water" and not (self.param is None or self.param >= 0):
            raise FaultSpecError(f"water needs a noise std >= 0 Pa, got {self.param}")
        if self.kind in ("trapped", "static", "icing") and self.param is not None:
            raise FaultSpecError(f"a {self.kind} failure takes no second number, got {self.param}")

    @property
    def channel(self) -> int:
        """Column in ``[V, α, β]``."""
        return SENSORS.index(self.sensor)

    def active(self, t: np.ndarray | float) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return (t >= self.t_on) & (t < self.t_off)

    def to_json(self) -> dict[str, Any]:
        """SI dict ``{"sensor", "kind", "t_on", "t_off", "magnitude"}`` (an open end ``t_off = ∞`` → null),
        with ``"param"`` where one is set."""
        d = asdict(self)
        out = {k: (float(v) if k in ("t_on", "t_off", "magnitude") else v) for k, v in d.items()}
        if not np.isfinite(out["t_off"]):
            out["t_off"] = None
        if self.param is None:
            del out["param"]
        else:
            out["param"] = float(self.param)
        return out

    def to_spec(self) -> str:
        """Inverse of :func:`parse_fault` (angle magnitudes back to degrees)."""
        mag = self.magnitude / DEG_TO_RAD if self.sensor != "airspeed" else self.magnitude
        tail = "" if self.param is None else f":{self.param:.12g}"
        return f"{self.sensor}:{self.kind}:{self.t_on:g}:{self.t_off:g}:{mag:.12g}{tail}"


def apply_channel(
    t: np.ndarray, values: np.ndarray, sensor: str, faults: Iterable[Fault], rng: np.random.Generator
) -> np.ndarray:
    """Apply the faults on ``sensor`` to one channel sampled at times ``t`` (s); returns a new array.

    For the vehicle, whose channels are sampled at different rates. Noise faults draw from ``rng``
    (only for the active samples, in time order).
    """
    t = np.asarray(t, dtype=float)
    out = np.array(values, dtype=float, copy=True)
    if out.shape != t.shape:
        raise ValueError(f"times {t.shape} and values {out.shape} differ in shape")
    for f in faults:
        if f.sensor != sensor:
            continue
        m = f.active(t)
        if not m.any():
            continue
        if f.kind == "bias":
            out[m] += f.magnitude
        elif f.kind == "ramp":
            out[m] += f.magnitude * (t[m] - f.t_on)
        elif f.kind == "stuck":
            out[m] = out[np.argmax(m)]
        elif f.kind == "noise":
            out[m] += rng.standard_normal(int(m.sum())) * f.magnitude
        # the pressure kinds act on the pressures, before the reading (:mod:`uavfdd.sim.failures`)
    return out


def apply_faults(
    t: np.ndarray, y_air: np.ndarray, faults: Iterable[Fault], rng: np.random.Generator
) -> np.ndarray:
    """Faulty ``(n, 3)`` air-data measurements ``[V, α, β] + F f`` (eq. 22) at times ``t`` (s)."""
    y = np.asarray(y_air, dtype=float)
    if y.ndim != 2 or y.shape[1] != 3:
        raise ValueError(f"y_air must have shape (n, 3), got {y.shape}")
    faults = list(faults)
    out = y.copy()
    for j, s in enumerate(SENSORS):
        out[:, j] = apply_channel(t, y[:, j], s, faults, rng)
    return out


def fault_vector(t: np.ndarray, faults: Iterable[Fault]) -> np.ndarray:
    """The deterministic additive fault ``f(t)`` ``(n, 3)`` of bias and ramp faults (0 elsewhere)."""
    t = np.asarray(t, dtype=float)
    out = np.zeros(t.shape + (3,))
    for f in faults:
        m = f.active(t)
        if f.kind == "bias":
            out[m, f.channel] += f.magnitude
        elif f.kind == "ramp":
            out[m, f.channel] += f.magnitude * (t[m] - f.t_on)
    return out


def parse_fault(spec: str) -> Fault:
    """``"sensor:kind:t_on:t_off:magnitude[:param]"`` → :class:`Fault`; angle magnitudes in degrees.

    ``magnitude`` may be omitted for ``stuck``, ``trapped`` and ``static``; ``param`` is the second
    number of the pressure kinds that have one. Raises :class:`FaultSpecError` with the reason.
    """
    parts = [p.strip() for p in str(spec).split(":")]
    if len(parts) == 4 and parts[1].lower() in OPTIONAL_MAGNITUDE:
        parts.append("0")
    if len(parts) not in (5, 6):
        raise FaultSpecError(f"fault spec {spec!r} must be sensor:kind:t_on:t_off:magnitude[:param]")
    sensor, kind = parts[0].lower(), parts[1].lower()
    try:
        t_on, t_off, mag = (float(p) for p in parts[2:5])
        param = float(parts[5]) if len(parts) == 6 else None
    except ValueError:
        raise FaultSpecError(f"fault spec {spec!r}: t_on, t_off, magnitude and param must be numbers") from None
    if sensor in ("aoa", "sideslip"):
        mag *= DEG_TO_RAD
    return Fault(sensor, kind, t_on, t_off, mag, param)


def fault_from_json(d: Any) -> Fault:
    """One SI fault dict (rad for angles) → :class:`Fault`."""
    if not isinstance(d, dict):
        raise FaultSpecError(f"a fault must be an object, got {d!r}")
    missing = {"sensor", "kind", "t_on", "t_off"} - set(d)
    if missing:
        raise FaultSpecError(f"fault {d!r} lacks {sorted(missing)}")
    extra = set(d) - {"sensor", "kind", "t_on", "t_off", "magnitude", "param"}
    if extra:
        raise FaultSpecError(f"fault {d!r} has unknown keys {sorted(extra)}")
    t_off = d["t_off"]
    return Fault(
        sensor=d["sensor"],
        kind=d["kind"],
        t_on=d["t_on"],
        t_off=float("inf") if t_off is None else t_off,
        magnitude=d.get("magnitude", 0.0),
        param=d.get("param"),
    )


def faults_from_json(data: Any) -> list[Fault]:
    """``{"faults": [...]}`` or a bare list → faults (SI)."""
    items = data.get("faults") if isinstance(data, dict) else data
    if not isinstance(items, list):
        raise FaultSpecError('a fault schedule must be {"faults": [...]} or a list')
    return [fault_from_json(d) for d in items]


def load_schedule(path: str | Path) -> list[Fault]:
    """Read a JSON schedule ``{"faults": [{"sensor", "kind", "t_on", "t_off", "magnitude"}]}`` (SI, rad)."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise FaultSpecError(f"fault schedule not found: {p}") from None
    except json.JSONDecodeError as exc:
        raise FaultSpecError(f"fault schedule {p} is not valid JSON: {exc}") from None
    return faults_from_json(data)


def schedule_to_json(faults: Sequence[Fault]) -> dict[str, Any]:
    """Inverse of :func:`faults_from_json`."""
    return {"faults": [f.to_json() for f in faults]}


def paper_schedule(name: str) -> list[Fault]:
    """The paper's fault scenarios (Section IV): ``"consecutive"`` (+5 m/s, +2°, +2°, one after the other)
    or ``"simultaneous"`` (±(3 m/s, 2°, 2°) on all three at once, twice)."""
    if name == "consecutive":
        return [
            Fault("airspeed", "bias", 10.0, 20.0, 5.0),
            Fault("aoa", "bias", 30.0, 40.0, 2.0 * DEG_TO_RAD),
            Fault("sideslip", "bias", 50.0, 60.0, 2.0 * DEG_TO_RAD),
        ]
    if name == "simultaneous":
        out = []
        for (t0, t1), sgn in (((10.0, 20.0), 1.0), ((30.0, 40.0), -1.0)):
            out += [
                Fault("airspeed", "bias", t0, t1, sgn * 3.0),
                Fault("aoa", "bias", t0, t1, sgn * 2.0 * DEG_TO_RAD),
                Fault("sideslip", "bias", t0, t1, sgn * 2.0 * DEG_TO_RAD),
            ]
        return out
    raise FaultSpecError(f"unknown paper schedule {name!r}; use 'consecutive' or 'simultaneous'")
