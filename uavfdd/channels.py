"""The one table of air-data channels: indices, names, units, conversions and a value formatter.

Everything inside the package is SI (m/s, rad). Degrees exist only at the edges (messages, plots,
tables, MAVLink fields that carry degrees), and every conversion goes through this module, so a
name means one thing everywhere: :data:`RAD_TO_DEG` multiplies radians into degrees and
:data:`DEG_TO_RAD` degrees into radians.

Channel ``i`` is row ``i`` of the estimator's state ``x = [V, α, β, φ, θ, ψ]`` and slot ``i`` of the
fault vector ``f = [f_V, f_α, f_β]`` (the paper's eqs. 13–25).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

DEG_TO_RAD = math.pi / 180.0
"""Radians per degree."""
RAD_TO_DEG = 180.0 / math.pi
"""Degrees per radian."""

AIRSPEED, AOA, SIDESLIP = 0, 1, 2
"""Indices of the air-data channels in ``x`` and ``f``."""
ROLL, PITCH, YAW = 3, 4, 5
"""Indices of the attitude rows of ``x``."""


@dataclass(frozen=True)
class Channel:
    """One air-data channel: where it sits, what it is called, and how it is shown."""

    index: int
    sensor: str
    """Name in payloads, alerts and settings (``airspeed``, ``aoa``, ``sideslip``)."""
    key: str
    """Name of its state and fault entries (``V``, ``alpha``, ``beta``)."""
    label: str
    """Words for people (``angle of attack``)."""
    unit: str
    """Display unit (``m/s`` or ``deg``)."""
    scale: float
    """Display value per SI value (1 for m/s, :data:`RAD_TO_DEG` for rad)."""

    def to_display(self, value: float) -> float:
        """SI → display unit."""
        return value * self.scale

    def from_display(self, value: float) -> float:
        """Display unit → SI."""
        return value / self.scale

    @property
    def symbol(self) -> str:
        """The unit as written after a number in text for people: ``m/s``, or ``°`` for the angles."""
        return "°" if self.unit == "deg" else self.unit

    def with_symbol(self, number: str, sep: str = " ") -> str:
        """``number`` followed by :attr:`symbol`: ``4.8 m/s``, ``2.1°`` (the degree sign follows the
        number directly, so ``sep`` goes only before other symbols)."""
        return f"{number}{'' if self.symbol == '°' else sep}{self.symbol}"


CHANNELS: tuple[Channel, ...] = (
    Channel(AIRSPEED, "airspeed", "V", "airspeed", "m/s", 1.0),
    Channel(AOA, "aoa", "alpha", "angle of attack", "deg", RAD_TO_DEG),
    Channel(SIDESLIP, "sideslip", "beta", "sideslip", "deg", RAD_TO_DEG),
)
SENSORS: tuple[str, ...] = tuple(c.sensor for c in CHANNELS)
"""Sensor names by channel index."""
FAULT_KEYS: tuple[str, ...] = tuple(c.key for c in CHANNELS)
"""Fault-vector keys by channel index (``f``, ``f_sigma``, ``f_weighted`` in estimates)."""
STATE_KEYS: tuple[str, ...] = FAULT_KEYS + ("phi", "theta", "psi")
"""State-vector keys (``x`` in estimates)."""
_BY_NAME = {**{c.sensor: c for c in CHANNELS}, **{c.key: c for c in CHANNELS}}


def channel(which: int | str) -> Channel:
    """The channel by index, sensor name or fault key (``0``, ``"airspeed"``, ``"V"``)."""
    if isinstance(which, int) and 0 <= which < len(CHANNELS):
        return CHANNELS[which]
    try:
        return _BY_NAME[which]  # type: ignore[index]
    except KeyError:
        raise KeyError(f"unknown air-data channel {which!r}; known: {list(SENSORS)}") from None


def format_value(which: int | str, value: float | None, *, signed: bool = True, digits: int = 2,
                 unit: bool = True, sep: str = " ", symbol: bool = False, missing: str = "n/a") -> str:
    """An SI value of a channel in its display unit: ``+4.80 m/s``, ``-2.00 deg`` (``missing``, by
    default ``n/a``, if unknown). With ``symbol`` the unit is :attr:`Channel.symbol` as placed by
    :meth:`Channel.with_symbol`: ``+4.80 m/s``, ``-2.00°``."""
    ch = channel(which)
    if value is None or not math.isfinite(value):
        return missing
    text = f"{ch.to_display(value):{'+' if signed else ''}.{digits}f}"
    if not unit:
        return text
    return ch.with_symbol(text, sep) if symbol else f"{text}{sep}{ch.unit}"
