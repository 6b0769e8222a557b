"""Reproduction of the paper's Section IV study (``uavfdd reproduce``).

Table I turbulence cases 1–4 × {consecutive, simultaneous} bias faults × {dmae, dmae-ca}, on the
paper's reference simulation (≈256 m/s at 5000 m, 100 Hz, reference Q and R, every channel at
every step, one decision per step) with fixed seeds. Each run is scored with :mod:`uavfdd.scoring`
and drawn like the paper's Figs. 5–8.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .channels import FAULT_KEYS, RAD_TO_DEG, channel
from .estimator.alerts import AlertSettings, AlertTracker
from .estimator.core import Dmae
from .estimator.findings import isolate
from .estimator.methods import get_method
from .payloads import json_safe
from .scoring import score
from .sim.faults import apply_faults, paper_schedule
from .sim.truth import PROFILES, generate_truth, measure
from .sim.turbulence import TURBULENCE_CASES

CASES = (1, 2, 3, 4)
SCENARIOS = ("consecutive", "simultaneous")
METHODS = ("dmae", "dmae-ca")


@dataclass(frozen=True)
class ReproduceSettings:
    out: str = "reproduce"
    cases: tuple[int, ...] = CASES
    scenarios: tuple[str, ...] = SCENARIOS
    methods: tuple[str, ...] = METHODS
    duration_s: float = 60.0
    seed: int = 2021
    figures: bool = True
    alerts: AlertSettings = field(default_factory=AlertSettings)


@dataclass
class Run:
    case: int
    scenario: str
    method: str
    t: np.ndarray
    out: np.ndarray  # kernel rows: t, p_nf, p_af, i_max, x(6), f(3), f_sigma(3), qd0(3)
    faults: list
    alerts: list[dict]
    result: dict[str, Any]


def run_one(case: int, scenario: str, method: str, duration_s: float = 60.0, seed: int = 2021,
            alert_settings: AlertSettings | None = None) -> Run:
    """One row of the study. The flight and its noise depend on ``(case, seed)`` only, so both
    methods and both fault scenarios see the same turbulence and the same sensor noise."""
    prof = PROFILES["paper"]
    rs = seed * 10 + case
    tr = generate_truth(prof, duration_s, turbulence=TURBULENCE_CASES[case], seed=rs)
    um, y = measure(tr, prof, np.random.default_rng(rs + 1))
    faults = paper_schedule(scenario)
    y = y.copy()
    y[:, :3] = apply_faults(tr.t, y[:, :3], faults, np.random.default_rng(rs + 2))
    dt = np.diff(tr.t, prepend=tr.t[0])
    est = Dmae(get_method(method).dmae_params())
    est.reset(y[0], float(tr.t[0]))
    out = est.run(dt, um, y)
    als = alert_settings or AlertSettings()
    tracker = AlertTracker(als, vehicle="paper", method=method)
    floors = als.floors()
    alerts: list[dict] = []
    fault_flag = out[:, 2] > out[:, 1]
    for k in range(len(out)):
        found = isolate(bool(fault_flag[k]), out[k, 10:13], out[k, 13:16], als.z, floors)
        alerts.extend(tracker.update(float(tr.t[k]), found, [float(out[k, 2])] * 3))
    fw = out[:, 2:3] * out[:, 10:13]
    res = score(faults, alerts, tr.t, fault_flag, estimates_f_weighted=fw)
    res = {"case": case, "faults": scenario, "method": method, **res}
    return Run(case, scenario, method, tr.t, out, faults, alerts, res)


def _plot_run(run: Run, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, o = run.t, run.out
    fig, ax = plt.subplots(4, 1, figsize=(9, 9), sharex=True, constrained_layout=True)
    for f in run.faults:
        for a in ax:
            a.axvspan(f.t_on, min(f.t_off, t[-1]), color="tab:red", alpha=0.07, lw=0)
    ax[0].plot(t, o[:, 1], label="$p_{nf}$", color="tab:blue")
    ax[0].plot(t, o[:, 2], label="$p_{af}$", color="tab:red")
    ax[0].set_ylabel("probability")
    ax[0].set_ylim(-0.03, 1.03)
    ax[0].legend(loc="right")
    truth = np.zeros((len(t), 3))
    for f in run.faults:
        on = (t >= f.t_on) & (t < f.t_off)
        truth[on, f.channel] += f.magnitude
    fw = o[:, 2:3] * o[:, 10:13]
    ax[1].plot(t, fw[:, 0], color="tab:green", label=r"$\hat f_{w,V}$")
    ax[1].plot(t, truth[:, 0], "k--", lw=1, label="injected")
    ax[1].set_ylabel("airspeed fault (m/s)")
    ax[1].legend(loc="upper right")
    ax[2].plot(t, fw[:, 1] * RAD_TO_DEG, color="tab:purple", label=r"$\hat f_{w,\alpha}$")
    ax[2].plot(t, fw[:, 2] * RAD_TO_DEG, color="tab:orange", label=r"$\hat f_{w,\beta}$")
    ax[2].plot(t, truth[:, 1] * RAD_TO_DEG, "k--", lw=1, label="injected α")
    ax[2].plot(t, truth[:, 2] * RAD_TO_DEG, "k:", lw=1, label="injected β")
    ax[2].set_ylabel("angle faults (deg)")
    ax[2].legend(loc="upper right", ncol=2)
    q = o[:, 16:19]
    for j, (name, c) in enumerate(((r"$Q^0_{d,V}$ (m²/s²)", "tab:green"), (r"$Q^0_{d,\alpha}$ (rad²)", "tab:purple"),
                                   (r"$Q^0_{d,\beta}$ (rad²)", "tab:orange"))):
        ax[3].semilogy(t, np.maximum(q[:, j], 1e-12), color=c, label=name)
    ax[3].set_ylabel(r"$Q_d^0$ (clipped at 1e-12)")
    ax[3].set_xlabel("time (s)")
    ax[3].legend(loc="upper right", ncol=3, fontsize=8)
    L, sigma = TURBULENCE_CASES[run.case]
    r = run.result
    n_det = sum(d["detected"] for d in r["detected"])
    fig.suptitle(f"case {run.case} (L = {L:g} m, σ = {sigma:g} m/s), {run.scenario} faults, {run.method}\n"
                 f"{n_det}/{len(r['detected'])} detected, {r['false_alarms']} false alarms, "
                 f"p_af>p_nf on {100 * (r['false_alarm_fraction'] or 0):.1f} % of fault-free steps")
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_summary(runs: list[Run], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    for i, scen in enumerate(SCENARIOS):
        for m, c in zip(METHODS, ("tab:gray", "tab:blue"), strict=True):
            rr = [r for r in runs if r.scenario == scen and r.method == m]
            if not rr:
                continue
            cases = [r.case for r in rr]
            ax[i].plot(cases, [100 * (r.result["false_alarm_fraction"] or 0) for r in rr], "o-", color=c, label=m)
        ax[i].set_xticks(list(CASES))
        ax[i].set_xlabel("Table I case (turbulence intensity →)")
        ax[i].set_ylabel("fault-free steps with p_af > p_nf (%)")
        ax[i].set_title(f"{scen} faults")
        if ax[i].lines:
            ax[i].legend()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def format_table(results: list[dict[str, Any]]) -> str:
    head = f"{'case':>4} {'faults':<12} {'method':<8} {'detected':>8} {'delays (s)':<22} {'false alarms':>12} {'p_af>p_nf':>9}  rmse f_w (V m/s, α°, β°)"
    lines = [head, "-" * len(head)]
    for r in results:
        det = r["detected"]
        n = sum(d["detected"] for d in det)
        delays = ",".join(f"{d['delay_s']:.2f}" if d["detected"] else "miss" for d in det)
        rm = r.get("rmse_f_weighted", {})
        rms = ", ".join(f"{channel(k).to_display(rm.get(k) or 0):.3f}" for k in FAULT_KEYS)
        lines.append(f"{r['case']:>4} {r['faults']:<12} {r['method']:<8} {n:>3}/{len(det):<4} {delays:<22} "
                     f"{r['false_alarms']:>12} {100 * (r['false_alarm_fraction'] or 0):>8.1f}%  {rms}")
    return "\n".join(lines)


def reproduce(settings: ReproduceSettings) -> dict[str, Any]:
    """Run the study, write ``results.json`` and figures under ``settings.out``; return the results."""
    out = Path(settings.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = []
    for case in settings.cases:
        for scen in settings.scenarios:
            for method in settings.methods:
                run = run_one(case, scen, method, settings.duration_s, settings.seed, settings.alerts)
                runs.append(run)
                if settings.figures:
                    _plot_run(run, out / f"case{case}_{scen}_{method}.png")
    if settings.figures:
        _plot_summary(runs, out / "false_alarms.png")
    doc = {
        "settings": {"duration_s": settings.duration_s, "seed": settings.seed, "rate_hz": 100.0,
                     "profile": "paper", "turbulence_cases": {c: TURBULENCE_CASES[c] for c in settings.cases}},
        "runs": [json_safe(r.result) for r in runs],
    }
    (out / "results.json").write_text(json.dumps(doc, indent=1))
    return doc


