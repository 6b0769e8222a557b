"""Flights of an independent 6-DoF airframe: JSBSim's Cessna 172 in MIL-F-8785C turbulence (README,
"No sideslip vane: the triangle takes β = 0, give or take").

    pip install -e ".[jsbsim]"
    python tools/jsbsim_flights.py --out /tmp/jsb --severity 3 4 6 --seeds 1 2 --duration 900
    python tools/jsbsim_flights.py --out /tmp/jsbf --severity 3 --seeds 7 --duration 600 \\
        --fault airspeed:bias:200:260:3 --fault aoa:bias:400:460:2
    python tools/real_sensors_table.py /tmp/jsb

Our simulators are our own physics; JSBSim (the flight-dynamics engine of FlightGear and of the
autopilots' own simulators) is not. Each flight is flown by JSBSim at 100 Hz with a small autopilot
(bank to a heading, pitch to an altitude, throttle to a speed) through a random plan of turns,
altitude and speed changes, in a steady wind plus JSBSim's own turbulence (``turb-type`` 3,
``severity`` 3 / 4 / 6 for light / moderate / severe, POE 10⁻², 10⁻³, 10⁻⁵ at its altitude). The
truth it flew (TAS, α, β, attitude, specific force from its total forces, rates, ground velocity,
position, ISA air) then goes through uavfdd's own sensor models (``mems``, ``adc``, ``adc-novane``),
faults and MAVLink encoder, so the tlogs read as the simulator's do; ``NAME.truth.json`` lies beside
each. The IMU feels the gusts: the airframe responds to them.
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import sys
from pathlib import Path

import numpy as np

from uavfdd.sim.faults import parse_fault
from uavfdd.sim.truth import Truth, _rot_bn, get_profile
from uavfdd.sim.vehicle import (
    SimSettings,
    _Segment,
    build_flight,
    grid_rate,
    iter_messages,
    truth_document,
    truth_file_path,
)

FT = 0.3048
RATE_HZ = 100
EARTH_RADIUS = 6378137.0
SEVERITIES = {"light": 3, "moderate": 4, "severe": 6}


def _fdm(model: str, alt_ft: float, kts: float, severity: int, wind_ne: tuple[float, float], wind20_kt: float):
    import jsbsim

    fdm = jsbsim.FGFDMExec(None)
    fdm.set_debug_level(0)
    fdm.load_model(model)
    fdm.set_dt(1.0 / RATE_HZ)
    for k, v in {"ic/h-sl-ft": alt_ft, "ic/vc-kts": kts, "ic/psi-true-deg": 30.0,
                 "ic/lat-geod-deg": -35.363261, "ic/long-gc-deg": 149.165230}.items():
        fdm[k] = v
    fdm.run_ic()
    fdm["propulsion/set-running"] = -1
    fdm["fcs/mixture-cmd-norm"] = 1.0
    fdm["fcs/throttle-cmd-norm"] = 0.8
    fdm["simulation/do_simple_trim"] = 1
    fdm["atmosphere/wind-north-fps"], fdm["atmosphere/wind-east-fps"] = wind_ne[0] / FT, wind_ne[1] / FT
    if severity > 0:
        fdm["atmosphere/turb-type"] = 3
        fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_fps"] = wind20_kt * 1.68781
        fdm["atmosphere/turbulence/milspec/severity"] = severity
    return fdm


def _plan(rng: np.random.Generator, duration: float, h0: float, V0: float) -> list[tuple[float, float, float, float]]:
    """``(t, heading °, altitude m, airspeed m/s)`` commands: a turn, a climb or descent, a speed change or a
    long turn every 40–110 s."""
    plan, t, hdg, alt, spd = [], 20.0, 30.0, h0, V0
    while t < duration:
        dur, kind = rng.uniform(40, 110), int(rng.integers(0, 4))
        if kind == 0:
            hdg = (hdg + rng.choice([-1, 1]) * rng.uniform(60, 180)) % 360
        elif kind == 1:
            alt = h0 + rng.uniform(-100, 150)
        elif kind == 2:
            spd = V0 * rng.uniform(0.85, 1.1)
        else:
            hdg = (hdg + rng.choice([-1, 1]) * 360 * rng.uniform(0.9, 1.6)) % 360
        plan.append((t, hdg, alt, spd))
        t += dur
    return plan


def fly(duration: float, severity: int, seed: int, model: str = "c172p", alt_ft: float = 3000.0,
        kts: float = 100.0, wind_ne: tuple[float, float] = (4.0, -3.0), wind20_kt: float = 15.0) -> dict[str, np.ndarray]:
    """The truth JSBSim flew, SI, at ``RATE_HZ``: a dict of arrays (see the module docstring)."""
    rng = np.random.default_rng(seed)
    fdm = _fdm(model, alt_ft, kts, severity, wind_ne, wind20_kt)
    thr0, V0, h0 = fdm["fcs/throttle-cmd-norm"], fdm["velocities/vt-fps"] * FT, fdm["position/h-sl-ft"] * FT
    plan = _plan(rng, duration, h0, V0)
    keys = ("t V alpha beta phi theta psi ax ay az p q r vn ve vd lat lon h P T rho wn we wd").split()
    rows, ei_v, ei_h, cmd = [], 0.0, 0.0, (30.0, h0, V0)
    for k in range(int(duration * RATE_HZ)):
        t = k / RATE_HZ
        while plan and t >= plan[0][0]:
            cmd = plan.pop(0)[1:]
        hc, ac, vc = cmd
        V, h = fdm["velocities/vt-fps"] * FT, fdm["position/h-sl-ft"] * FT
        phi, th, psi = fdm["attitude/phi-rad"], fdm["attitude/theta-rad"], fdm["attitude/psi-rad"]
        p, q, r = fdm["velocities/p-rad_sec"], fdm["velocities/q-rad_sec"], fdm["velocities/r-rad_sec"]
        hdot = -fdm["velocities/v-down-fps"] * FT
        e = ((hc - math.degrees(psi) + 180.0) % 360.0) - 180.0
        phic = math.radians(float(np.clip(1.2 * e, -25.0, 25.0)))
        fdm["fcs/aileron-cmd-norm"] = float(np.clip(2.0 * (phic - phi) - 0.3 * p, -1, 1))  # + aileron: + p
        fdm["fcs/rudder-cmd-norm"] = float(np.clip(-1.5 * fdm["aero/beta-rad"] + 0.5 * r, -1, 1))  # + rudder: − r
        ei_h = float(np.clip(ei_h + (ac - h) / RATE_HZ, -200, 200))
        thc = math.radians(float(np.clip(0.02 * (ac - h) - 0.05 * hdot + 0.002 * ei_h, -0.1, 0.15)) * 57.3 / 6.0)
        thc += 0.02 + math.radians(3.0) * (1.0 - math.cos(phi))
        fdm["fcs/elevator-cmd-norm"] = float(np.clip(-(3.0 * (thc - th) - 1.0 * q), -1, 1))  # + elevator: − q
        ei_v = float(np.clip(ei_v + (vc - V) / RATE_HZ, -20, 20))
        fdm["fcs/throttle-cmd-norm"] = float(np.clip(thr0 + 0.08 * (vc - V) + 0.02 * ei_v, 0.05, 1.0))
        m = fdm["inertia/mass-slugs"]
        rows.append((t, V, fdm["aero/alpha-rad"], fdm["aero/beta-rad"], phi, th, psi,
                     *(fdm[f"forces/fb{a}-total-lbs"] / m * FT for a in "xyz"), p, q, r,
                     *(fdm[f"velocities/v-{a}-fps"] * FT for a in ("north", "east", "down")),
                     fdm["position/lat-geod-rad"], fdm["position/long-gc-rad"], h,
                     fdm["atmosphere/P-psf"] * 47.880259, fdm["atmosphere/T-R"] / 1.8,
                     fdm["atmosphere/rho-slugs_ft3"] * 515.378818,
                     *(fdm[f"atmosphere/total-wind-{a}-fps"] * FT for a in ("north", "east", "down"))))
        fdm.run()
    arr = np.array(rows)
    return {k: arr[:, i] for i, k in enumerate(keys)}


def truth(c: dict[str, np.ndarray], rate_hz: int, seed: int) -> Truth:
    """The JSBSim truth on a ``rate_hz`` grid as a :class:`~uavfdd.sim.truth.Truth`."""
    sl = slice(0, None, RATE_HZ // rate_hz)
    x = np.column_stack([c[k][sl] for k in ("V", "alpha", "beta", "phi", "theta", "psi")])
    x[:, 5] = (x[:, 5] + np.pi) % (2 * np.pi) - np.pi
    t, lat, lon, h = c["t"][sl], c["lat"][sl], c["lon"][sl], c["h"][sl]
    pos = np.column_stack([(lat - lat[0]) * EARTH_RADIUS, (lon - lon[0]) * EARTH_RADIUS * np.cos(lat[0]), -(h - h[0])])
    wind = np.column_stack([c[k][sl] for k in ("wn", "we", "wd")])
    Rb = _rot_bn(x[:, 3], x[:, 4], x[:, 5])
    turb = np.einsum("nij,nj->ni", Rb, wind - np.array([np.median(wind[:, 0]), np.median(wind[:, 1]), 0.0]))
    rho = c["rho"][sl]
    return Truth(t=t - t[0], x=x, u=np.column_stack([c[k][sl] for k in ("ax", "ay", "az", "p", "q", "r")]),
                 wind_body=np.einsum("nij,nj->ni", Rb, wind), turbulence_body=turb,
                 turbulence_rate=np.gradient(turb, 1.0 / rate_hz, axis=0), d=np.zeros((len(t), 3)),
                 vel_ned=np.column_stack([c[k][sl] for k in ("vn", "ve", "vd")]), pos_ned=pos, alt=h,
                 pressure=c["P"][sl], temperature=c["T"][sl], density=rho, eas=x[:, 0] * np.sqrt(rho / 1.225),
                 profile="uav", turbulence=None, seed=seed, rate_hz=float(rate_hz), airframe="jsbsim")


def write(c: dict[str, np.ndarray], out: Path, sensors: str, seed: int, faults: list[str], airspeed_only: bool) -> None:
    """One tlog (and its truth file) of the flight ``c`` through uavfdd's sensor model ``sensors``."""
    settings = SimSettings(duration=float(c["t"][-1]) + 1.0 / RATE_HZ, seed=seed, sensors=sensors,
                           faults=tuple(parse_fault(f) for f in faults),
                           rates=(("AOA_SSA", 0.0),) if airspeed_only else ())
    rate = grid_rate(get_profile(settings.profile).base_rate_hz, list(settings.message_rates().values()))
    if RATE_HZ % rate:
        raise SystemExit(f"message grid {rate} Hz does not divide {RATE_HZ} Hz")
    seg = _Segment(truth(c, rate, seed), np.random.default_rng([seed, 1]), np.random.default_rng([seed, 2]))
    flight = build_flight(settings, seg)
    with out.open("wb") as fh:
        for t, msg in iter_messages(flight):
            fh.write(struct.pack(">Q", int(round((settings.unix_start + t) * 1e6))) + msg.get_msgbuf())
    truth_file_path(out).write_text(json.dumps(truth_document(settings), indent=2) + "\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--duration", type=float, default=900.0, help="s of flight (default 900)")
    ap.add_argument("--severity", nargs="+", default=["light"], help="light, moderate, severe or 0-7")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--sensors", nargs="+", default=["mems", "adc", "adc-novane"])
    ap.add_argument("--fault", action="append", default=[], help="as for uavfdd simulate (flight seconds)")
    ap.add_argument("--airspeed-only", action="store_true", help="no AOA_SSA message (no vanes)")
    a = ap.parse_args(argv)
    try:
        import jsbsim  # noqa: F401
    except ImportError:
        print("jsbsim is not installed: pip install -e '.[jsbsim]'", file=sys.stderr)
        return 2
    a.out.mkdir(parents=True, exist_ok=True)
    for sev in a.severity:
        level = SEVERITIES.get(sev, None)
        level = int(sev) if level is None else level
        for seed in a.seeds:
            c = fly(a.duration, level, seed)
            for sensors in a.sensors:
                name = f"c172_sev{level}_seed{seed}_{sensors}{'_asonly' if a.airspeed_only else ''}.tlog"
                write(c, a.out / name, sensors, seed, a.fault, a.airspeed_only)
                print(a.out / name)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
