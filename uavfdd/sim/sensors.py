"""Air-data sensor models of the simulated vehicle: what turns the true ``V, α, β`` into readings.

- ``mems`` (the default): ``y = x + ν + f``, white noise of the profile's ``meas_noise_std`` on every
  sample, no lag, float readings at the profile's rates (10 Hz airspeed, 20 Hz AOA_SSA);
- ``adc``: an air-data computer: the sensed value (faults included: a biased pitot is smoothed like
  a good one) passes a first-order lag ``τ``, gets a little white noise, and is quantised to its
  resolution; every air-data message at 10 Hz;
- ``adc-novane``: the same without a sideslip vane: AOA_SSA carries a sideslip of exactly 0 all
  flight (as a vehicle without the vane reports it).

The values are the models' truth: ``uavfdd calibrate`` and the monitor's learner should find them
(README, "Real sensors").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from ..channels import DEG_TO_RAD


@dataclass(frozen=True)
class SensorModel:
    """How the air-data readings are made (SI: m/s, rad, s, Hz)."""

    name: str
    lag_s: float = 0.0
    """First-order lag time constant of every air-data channel (0: none)."""
    noise: tuple[float, float, float] | None = None
    """White noise σ per channel (V, α, β) after the lag; None: the profile's."""
    resolution: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Quantisation step per channel of the reported value (airspeed: of the EAS it reports; 0: none)."""
    rate_hz: float | None = None
    """Every air-data message's rate (None: the profile's)."""
    sideslip_vane: bool = True
    """False: AOA_SSA reports a sideslip of exactly 0."""

    def rates(self) -> tuple[tuple[str, float], ...]:
        """Message rate overrides of this model."""
        if self.rate_hz is None:
            return ()
        return tuple((m, self.rate_hz) for m in ("VFR_HUD", "SCALED_PRESSURE", "AIRSPEED", "AOA_SSA"))

    def sense(self, t: np.ndarray, x: np.ndarray, rng: np.random.Generator, noise: np.ndarray) -> np.ndarray:
        """The sensed channels ``x`` (n, 3; faults already in) lagged, with noise, before quantisation."""
        out = np.array(x, dtype=float, copy=True)
        if self.lag_s > 0 and len(t) > 1:
            a = math.exp(-float(t[1] - t[0]) / self.lag_s)
            for c in range(3):
                out[:, c] = lfilter([1.0 - a], [1.0, -a], out[:, c] - out[0, c]) + out[0, c]
        sig = np.asarray(self.noise if self.noise is not None else noise, dtype=float)
        out += rng.standard_normal(out.shape) * sig
        if not self.sideslip_vane:
            out[:, 2] = 0.0
        return out


def quantise(v: np.ndarray, step: float) -> np.ndarray:
    """``v`` rounded to multiples of ``step`` (unchanged for ``step = 0``)."""
    return v if step <= 0 else np.round(v / step) * step


SENSOR_MODELS: dict[str, SensorModel] = {
    "mems": SensorModel("mems"),
    "adc": SensorModel("adc", lag_s=0.3, noise=(0.05, 0.05 * DEG_TO_RAD, 0.05 * DEG_TO_RAD),
                       resolution=(0.01, 0.01 * DEG_TO_RAD, 0.01 * DEG_TO_RAD), rate_hz=10.0),
    "adc-novane": SensorModel("adc-novane", lag_s=0.3, noise=(0.05, 0.05 * DEG_TO_RAD, 0.05 * DEG_TO_RAD),
                              resolution=(0.01, 0.01 * DEG_TO_RAD, 0.01 * DEG_TO_RAD), rate_hz=10.0,
                              sideslip_vane=False),
}
"""The sensor models by name."""


def get_sensor_model(name: str) -> SensorModel:
    """The model called ``name`` (``ValueError`` naming the known ones otherwise)."""
    try:
        return SENSOR_MODELS[name]
    except KeyError:
        raise ValueError(f"unknown sensor model {name!r}; choose one of {list(SENSOR_MODELS)}") from None
