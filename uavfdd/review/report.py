"""Review reports: plain-language summary, alert table, self-contained HTML, index page and CSV.

The flight's page has no external resource at all: inline CSS, the interactive figures
(:mod:`~uavfdd.review.interactive`, Bokeh, its JavaScript inlined) and the data in the page, so it
opens offline and can be mailed as one file. The same figures are written as PNG beside it for
archives (linked from the page). The index page sorts and filters its table with a few lines of
inline JavaScript.
"""

from __future__ import annotations

import csv
import html
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..channels import CHANNELS, SENSORS, channel, format_value
from ..scoring import false_alarm_text, faults_on_boot_clock, summary_counts
from . import interactive
from .collect import Series
from .plots import FIGURES, alert_intervals
from .results import FlightReview, VehicleReview


def fmt_value(sensor: str, value: Any, sigma: Any = None, signed: bool = True) -> str:
    """``+4.80 ± 0.30 m/s`` / ``+2.10 ± 0.20°`` from SI values (``–`` if unknown, or for a sensor name
    outside :data:`~uavfdd.channels.SENSORS`)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "–"
    if sensor not in SENSORS or not math.isfinite(v):
        return "–"
    try:
        s = float(sigma)
    except (TypeError, ValueError):
        s = math.nan
    if math.isfinite(s):
        return (f"{format_value(sensor, v, signed=signed, unit=False)} ± "
                f"{format_value(sensor, s, signed=False, symbol=True)}")
    return format_value(sensor, v, signed=signed, symbol=True)


def alert_rows(alerts: Sequence[dict[str, Any]], t_end: float) -> list[dict[str, Any]]:
    """One row per alert: sensor, raised, cleared (None if still active), bias ± σ (SI).

    The bias is the mean the ``cleared`` event reports over the alert (the value at raising for an
    alert still active at the end of the log).
    """
    rows = []
    pending: dict[str, dict[str, Any]] = {}
    for a in sorted(alerts, key=lambda a: float(a.get("t_boot", math.nan))):
        s = a.get("sensor")
        if a.get("state") == "raised" and s not in pending:
            pending[s] = {"sensor": s, "raised": float(a["t_boot"]), "cleared": None, "bias": a.get("bias"),
                          "bias_sigma": a.get("bias_sigma"), "p_fault": a.get("p_fault"),
                          "message": a.get("message", ""), "note": "", "kind": a.get("kind", "bias")}
        elif a.get("state") == "cleared" and s in pending:
            row = pending.pop(s)
            row["cleared"] = float(a["t_boot"])
            b = a.get("bias")
            if b is not None and math.isfinite(float(b)):
                row["bias"], row["bias_sigma"] = b, a.get("bias_sigma")
            if "reset" in str(a.get("message", "")):
                row["note"] = "cleared by an estimator reset"
            rows.append(row)
    for row in pending.values():
        row["note"] = "still active at the end of the log"
        rows.append(row)
    return sorted(rows, key=lambda r: r["raised"])


def _sentence_for(row: dict[str, Any], t_end: float) -> str:
    s = row["sensor"]
    try:
        b = float(row["bias"])
    except (TypeError, ValueError):
        b = math.nan
    word = "high" if b >= 0 else "low"
    mag = fmt_value(s, abs(b), row.get("bias_sigma"), signed=False) if math.isfinite(b) else "by an unknown amount"
    end = f"to {row['cleared']:.1f} s" if row["cleared"] is not None else f"until the end of the log ({t_end:.1f} s)"
    label = channel(s).label if s in SENSORS else s
    if row.get("kind") == "stuck":
        text = f"{label} was stuck (reading frozen) from {row['raised']:.1f} s {end}"
    else:
        text = f"{label} read {mag} {word} from {row['raised']:.1f} s {end}"
    if row.get("note") and row["cleared"] is not None:
        text += f" ({row['note']})"
    return text + "."


def provenance_line(p: dict[str, Any]) -> str:
    """One sentence: which key signed the payloads, and whether (and how well) the MAVLink link was signed."""
    pay = p.get("payloads")
    if pay:
        who = f"alerts, estimates and status signed by {pay.get('algorithm', '?')} key {pay.get('key_id', '?')}"
    elif p.get("recorded"):
        who = "payloads not signed"
    else:
        who = "payload signatures not recorded (estimated by this review)"
    link = p.get("link")
    if not link:
        how = "MAVLink signing unknown"
    elif link.get("state", "off") == "off":
        n = link.get("unchecked", 0)
        how = f"MAVLink link not verified ({n} signed frames, no key)" if n else "MAVLink link not signed"
    else:
        how = (f"MAVLink signing {link['state']}: {link.get('signed', 0)} frames verified, "
               f"{link.get('rejected', 0)} rejected (unsigned {link.get('unsigned', 0)}, "
               f"bad signature {link.get('bad_signature', 0)}, replayed {link.get('replayed', 0)})")
    return f"Provenance: {who}; {how}."


def summary_lines(v: VehicleReview) -> list[str]:
    """Plain-language summary: what the estimator said, then (with truth) how that compares."""
    lines = []
    if not v.n_estimates:
        lines.append(f"{v.vehicle}: the estimator never ran (no airborne segment with airspeed and attitude "
                     "telemetry), so no sensor was assessed. If the ingest counted absurd airspeed samples, "
                     "raise [ingest] max_airspeed.")
    elif not v.alert_rows:
        frac = v.fault_epoch_fraction or 0.0
        lines.append(f"{v.vehicle}: no sensor fault was confirmed over {v.duration_s:.1f} s "
                     f"({v.n_estimates} air-data epochs; the raw fault hypothesis won in {100 * frac:.1f} % of them).")
    else:
        lines.append(f"{v.vehicle}: {len(v.alert_rows)} sensor fault alert(s) over {v.duration_s:.1f} s ({v.method}):")
        lines += [_sentence_for(r, v.t_end) for r in v.alert_rows]
    c = v.counters
    problems = []
    if c.get("resets"):
        problems.append(f"{c['resets']} estimator restart(s)")
    for key, what in (("skipped_nonfinite", "non-finite samples skipped"), ("skipped_late", "late samples skipped"),
                      ("numerical_failures", "numerical failures")):
        if c.get(key):
            problems.append(f"{c[key]} {what}")
    if problems:
        lines.append("Data quality: " + ", ".join(problems) + ".")
    lines.append(provenance_line(v.provenance))
    sc = v.score
    if sc is not None:
        for d in sc["detected"]:
            s = d["sensor"]
            what = f"{d['kind']} {fmt_value(s, d['bias_true'])}" if d.get("bias_true") is not None else d["kind"]
            head = f"Truth: {s} {what} from {d['t_on']:.1f} s to {d['t_off']:.1f} s"
            if d["detected"]:
                tail = f" was detected after {d['delay_s']:.2f} s"
                if d.get("bias_error") is not None:
                    tail += (f", estimated {fmt_value(s, d['bias_est'], d['bias_sigma'])} "
                             f"(error {fmt_value(s, d['bias_error'])})")
            else:
                tail = " was missed"
            lines.append(head + tail + ".")
        faf = sc.get("false_alarm_fraction")
        faf_text = f"{100 * faf:.1f} %" if faf is not None else "n/a"
        lines.append(f"{false_alarm_text(sc)}; raw p_af > p_nf in {faf_text} of fault-free epochs.")
    return lines


# ------------------------------------------------------------------------------------ HTML
CSS = """
body{font-family:-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:24px auto;max-width:1150px;
color:#222;line-height:1.45;padding:0 16px}
h1{font-size:1.5em;margin-bottom:0.2em}h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ddd}
h3{font-size:1.05em}
table{border-collapse:collapse;margin:0.6em 0;font-size:0.92em}
th,td{border:1px solid #ccc;padding:4px 9px;text-align:left}th{background:#f3f3f3}
td.num{text-align:right;font-variant-numeric:tabular-nums}
.meta{color:#555;font-size:0.9em}.summary{background:#f7f9fc;border-left:4px solid #1f77b4;padding:8px 14px}
.summary p{margin:0.3em 0}.bad{color:#b00}.ok{color:#070}
img{max-width:100%;height:auto;display:block;margin:0.4em 0 1.2em 0}
.figures{margin:0.6em 0 1.2em 0}
th.sort{cursor:pointer;user-select:none}th.sort:after{content:" \\2195";color:#aaa}
.filters{margin:0.6em 0}.filters input,.filters select{margin-right:1em;padding:2px 4px}
"""


def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _num(x: Any, spec: str = ".2f", empty: str = "–") -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return empty
    return format(v, spec) if math.isfinite(v) else empty


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]], num_cols: Sequence[int] = ()) -> str:
    out = ["<table><tr>" + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr>"]
    for r in rows:
        cells = []
        for i, c in enumerate(r):
            cls = ' class="num"' if i in num_cols else ""
            cells.append(f"<td{cls}>{c}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _vehicle_html(v: VehicleReview, figures_div: str) -> str:
    parts = [f"<h2>{_e(v.vehicle)}</h2>"]
    parts.append('<div class="summary">' + "".join(f"<p>{_e(s)}</p>" for s in v.summary) + "</div>")
    parts.append("<h3>Alerts</h3>")
    if v.alert_rows:
        rows = [[_e(r["sensor"]), _num(r["raised"], ".2f"),
                 _num(r["cleared"], ".2f", "active at end"),
                 _e(fmt_value(r["sensor"], r["bias"], r["bias_sigma"])), _e(r.get("note", ""))]
                for r in v.alert_rows]
        parts.append(_table(["sensor", "raised (s)", "cleared (s)", "estimated bias ± σ", "note"], rows, (1, 2, 3)))
    else:
        parts.append("<p>No alert was raised.</p>")
    if v.score is not None:
        parts.append("<h3>Against the truth file</h3>")
        rows = []
        for d in v.score["detected"]:
            s = d["sensor"]
            status = '<span class="ok">detected</span>' if d["detected"] else '<span class="bad">missed</span>'
            rows.append([_e(s), _e(d["kind"]), _num(d["t_on"]), _num(d["t_off"]),
                         _e(fmt_value(s, d["bias_true"])) if d.get("bias_true") is not None else "–", status,
                         _num(d["delay_s"]), _e(fmt_value(s, d.get("bias_est"), d.get("bias_sigma"))),
                         _e(fmt_value(s, d.get("bias_error")))])
        parts.append(_table(["sensor", "kind", "t_on (s)", "t_off (s)", "true bias", "result", "delay (s)",
                             "estimated", "error"], rows, (2, 3, 4, 6, 7, 8)))
        faf = v.score.get("false_alarm_fraction")
        rm = v.score.get("rmse_f_weighted") or {}
        rm_text = ", ".join(
            f"{ch.key} {fmt_value(ch.sensor, rm[ch.key], signed=False)}" for ch in CHANNELS if rm.get(ch.key) is not None)
        parts.append(f"<p>{_e(false_alarm_text(v.score))} (a false alarm: an alert raised for a sensor with no "
                     "fault at that moment). "
                     f"Raw p_af &gt; p_nf in {_num(100 * faf if faf is not None else None, '.1f')} % of "
                     f"{v.score['fault_free_epochs']} fault-free epochs. RMSE of f̂_w against the true fault: "
                     f"{_e(rm_text or '–')}.</p>")
    if figures_div:
        parts.append("<h3>Figures</h3><p class=\"meta\">One time axis for every plot: drag to pan, scroll to "
                     "zoom, box-zoom, reset; hover for values; click a legend entry to hide its trace.</p>")
        parts.append(f"<div class=\"figures\">{figures_div}</div>")
    pngs = [(title, v.figures[key]) for key, title, _fn in FIGURES if key in v.figures]
    if pngs:
        parts.append("<p class=\"meta\">The same figures as PNG (for archives): " + ", ".join(
            f"<a href=\"{_e(name)}\">{_e(title)}</a>" for title, name in pngs) + ".</p>")
    c = v.counters
    if c:
        keys = [k for k in ("epochs", "imu", "measurements", "resets", "reboots", "imu_gaps", "skipped_nonfinite",
                            "skipped_late", "skipped_backwards", "numerical_failures", "alerts") if k in c]
        parts.append("<h3>Estimator counters</h3>" + _table(keys, [[_e(c[k]) for k in keys]], range(len(keys))))
    return "\n".join(parts)


def flight_html(fr: FlightReview, figures: dict[str, str], script: str = "") -> str:
    """The whole report page for one flight: ``figures[vehicle]`` the ``<div>`` of its interactive
    figures, ``script`` the Bokeh ``<script>`` blocks that fill them (BokehJS itself is inlined)."""
    meta = [f"file {_e(fr.path)}", f"estimates: {'recorded in the MCAP' if fr.estimates_from == 'mcap' else 'estimator run over the log'}"]
    methods = sorted({v.method for v in fr.vehicles if v.method})
    if methods:
        meta.append("method " + ", ".join(_e(m) for m in methods))
    if fr.truth_file:
        meta.append(f"truth: {_e(os.path.basename(fr.truth_file))} (boot offset {_num(fr.boot_offset_s, '.1f')} s)")
    counters = (fr.ingest or {}).get("counters") or {}
    bad = {k: counters.get(k) for k in ("bad_crc", "corrupt", "junk", "truncated", "nan", "absurd", "duplicate",
                                        "out_of_order", "reboot", "invalid", "mcap_truncated",
                                        "mcap_undecodable", "mcap_unrebuildable") if counters.get(k)}
    sources = (fr.ingest or {}).get("sources") or {}
    body = [f"<h1>Flight review: {_e(fr.name)}</h1>", f"<p class=\"meta\">{' · '.join(meta)}</p>"]
    if sources:
        src_txt = "; ".join(f"{_e(k)}: " + ", ".join(f"{_e(c)} ← {_e(m)}" for c, m in v.items())
                            for k, v in sources.items() if isinstance(v, dict))
        body.append(f"<p class=\"meta\">telemetry sources: {src_txt}</p>")
    if bad:
        body.append("<p class=\"meta\">ingest: " + ", ".join(f"{_e(k)} {_e(n)}" for k, n in bad.items()) + "</p>")
    if (fr.ingest or {}).get("truth_warning"):
        body.append(f"<p class=\"bad\">{_e(fr.ingest['truth_warning'])}</p>")
    for v in fr.vehicles:
        body.append(_vehicle_html(v, figures.get(v.vehicle, "")))
    body.append("<p class=\"meta\">Times are the vehicle's clock (seconds since boot). Angles in degrees. "
                "Grey hatched: injected faults from the truth file; coloured bands: alerts (raised → cleared).</p>")
    head = interactive.resources().render_js() + script if figures else ""
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>uavfdd review: {_e(fr.name)}</title><style>{CSS}</style>{head}</head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")


def write_flight_report(fr: FlightReview, series: Sequence[Series], truth: dict[str, Any] | None, *,
                        dpi: int, write_png: bool) -> str:
    """Build the interactive figures, render the PNGs at ``dpi`` (if ``write_png``) and write them and
    ``report.html`` into ``fr.out_dir``; return the HTML path."""
    assert fr.out_dir is not None
    out = Path(fr.out_dir)
    faults = faults_on_boot_clock(truth) if truth is not None else []
    layouts = {}
    many = len(series) > 1
    for s, v in zip(series, fr.vehicles, strict=True):
        xlim = s.time_range()
        vfaults = faults if (truth is not None and truth.get("vehicle", s.vehicle) == s.vehicle) else []
        layouts[s.vehicle] = interactive.vehicle_layout(s, vfaults)
        if write_png:
            for key, _title, fn in FIGURES:
                fname = f"{s.vehicle}-{key}.png" if many else f"{key}.png"
                (out / fname).write_bytes(fn(s, vfaults, xlim, dpi))
                v.figures[key] = fname
    script, divs = interactive.embed(layouts)
    path = out / "report.html"
    path.write_text(flight_html(fr, divs, script), encoding="utf-8")
    return str(path)


# ------------------------------------------------------------------------------- batch outputs
CSV_FIELDS = ("file", "name", "kind", "ok", "error", "vehicle", "method", "estimates_from", "t_start", "t_end",
              "duration_s", "estimates", "fault_epoch_fraction", "alerts", "alerts_airspeed", "alerts_aoa",
              "alerts_sideslip", "resets", "skipped_nonfinite", "truth", "injected", "detected", "missed",
              "false_alarms", "alerts_held", "false_alarm_fraction", "mean_delay_s", "max_abs_airspeed_bias_error")


def csv_rows(flights: Sequence[FlightReview]) -> list[dict[str, Any]]:
    """One row per flight (per vehicle when a log holds several), the CSV's content."""
    rows = []
    for fr in flights:
        base = {"file": fr.path, "name": fr.name, "kind": fr.kind, "ok": fr.ok, "error": fr.error or "",
                "estimates_from": fr.estimates_from, "truth": bool(fr.truth_file)}
        if not fr.vehicles:
            rows.append(base)
            continue
        for v in fr.vehicles:
            per = v.alerts_per_sensor()
            row = dict(base)
            row.update(vehicle=v.vehicle, method=v.method, t_start=v.t_start, t_end=v.t_end, duration_s=v.duration_s,
                       estimates=v.n_estimates, fault_epoch_fraction=v.fault_epoch_fraction,
                       alerts=sum(per.values()),
                       **{f"alerts_{k}": c for k, c in per.items()},
                       resets=v.counters.get("resets"), skipped_nonfinite=v.counters.get("skipped_nonfinite"))
            if v.score is not None:
                c = summary_counts(v.score)
                delays = [d["delay_s"] for d in v.score["detected"] if d["detected"]]
                errs = [abs(d["bias_error"]) for d in v.score["detected"] if d.get("bias_error") is not None
                        and d["sensor"] == "airspeed"]
                row.update(injected=len(v.score["detected"]), detected=c["detected"], missed=c["missed"],
                           false_alarms=c["false_alarms"], alerts_held=c["alerts_held"], false_alarm_fraction=v.score["false_alarm_fraction"],
                           mean_delay_s=(sum(delays) / len(delays)) if delays else None,
                           max_abs_airspeed_bias_error=max(errs) if errs else None)
            rows.append(row)
    return rows


def _csv_value(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else ""
    return v


def write_csv(flights: Sequence[FlightReview], path: str | Path) -> str:
    """``flights.csv``: one row per flight (per vehicle in a multi-vehicle log)."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for row in csv_rows(flights):
            w.writerow({k: _csv_value(row.get(k)) for k in CSV_FIELDS})
    return str(path)


INDEX_JS = """
(function () {
  const table = document.getElementById("flights"), body = table.tBodies[0];
  const rows = Array.from(body.rows);
  const f = {flight: document.getElementById("f-flight"), vehicle: document.getElementById("f-vehicle"),
             alerts: document.getElementById("f-alerts"), fa: document.getElementById("f-fa")};
  function shown(r) {
    const d = r.dataset, a = Number(d.alerts || 0);
    if (f.flight.value && !d.flight.toLowerCase().includes(f.flight.value.toLowerCase())) return false;
    if (f.vehicle.value && d.vehicle !== f.vehicle.value) return false;
    if (f.alerts.value === "with" && !(a > 0)) return false;
    if (f.alerts.value === "none" && a > 0) return false;
    if (f.fa.value === "with" && !(Number(d.fa) > 0)) return false;
    if (f.fa.value === "none" && d.fa !== "0") return false;
    if (f.fa.value === "no-truth" && d.fa !== "") return false;
    return true;
  }
  function filter() {
    let n = 0;
    for (const r of rows) { const s = shown(r); r.style.display = s ? "" : "none"; n += s; }
    document.getElementById("n-shown").textContent = n;
  }
  for (const el of Object.values(f)) { el.addEventListener("input", filter); el.addEventListener("change", filter); }
  table.tHead.querySelectorAll("th.sort").forEach((th, col) => {
    th.addEventListener("click", () => {
      const key = th.dataset.key, dir = th.dataset.dir === "asc" ? "desc" : "asc";
      table.tHead.querySelectorAll("th.sort").forEach(h => delete h.dataset.dir);
      th.dataset.dir = dir;
      const num = th.dataset.type === "num", sign = dir === "asc" ? 1 : -1;
      const val = r => { const v = r.dataset[key] ?? ""; return num ? (v === "" ? -Infinity : Number(v)) : v.toLowerCase(); };
      rows.sort((a, b) => { const x = val(a), y = val(b); return sign * (x < y ? -1 : x > y ? 1 : 0); });
      for (const r of rows) body.appendChild(r);
    });
  });
  filter();
})();
"""
"""Sorting (click a column's head) and filtering (flight name, vehicle, alerts, false alarms) of
the index page's table, on the rows' ``data-*`` values."""

INDEX_COLUMNS = (  # (head, data key, numeric)
    ("flight", "flight", False), ("status", "status", False), ("vehicle", "vehicle", False),
    ("method", "method", False), ("duration (s)", "duration", True), ("alerts", "alerts", True),
    ("airspeed", "airspeed", True), ("AoA", "aoa", True), ("sideslip", "sideslip", True),
    ("vs truth", "detected", True), ("false alarms", "fa", True),
)


def _data_value(v: Any) -> str:
    if v is None or v == "":
        return ""
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else ""
    return str(v)


def write_index(flights: Sequence[FlightReview], path: str | Path, root: str | Path) -> str:
    """``index.html``: a table of the flights (one row per vehicle) linking each flight's report
    (relative links, no network), sortable by any column and filtered by flight name, vehicle,
    alerts and false-alarm status (:data:`INDEX_JS`)."""
    root = Path(root)
    rows = []
    by_name = {fr.name: fr for fr in flights}
    all_rows = csv_rows(flights)
    for r in all_rows:
        fr = by_name[r["name"]]
        if fr.html:
            rel = os.path.relpath(fr.html, root).replace(os.sep, "/")
            link = f"<a href=\"{_e(rel)}\">{_e(fr.name)}</a>"
        else:
            link = _e(fr.name)
        status = '<span class="ok">ok</span>' if fr.ok else f'<span class="bad">{_e(fr.error)}</span>'
        truth = (f"{r.get('detected', 0)}/{r.get('injected', 0)} detected"
                 if r.get("injected") is not None else "–")
        fa = r.get("false_alarms") if r.get("injected") is not None else None
        data = {"flight": fr.name, "status": "ok" if fr.ok else "failed", "vehicle": r.get("vehicle") or "",
                "method": r.get("method") or "", "duration": r.get("duration_s"), "alerts": r.get("alerts"),
                "airspeed": r.get("alerts_airspeed"), "aoa": r.get("alerts_aoa"), "sideslip": r.get("alerts_sideslip"),
                "detected": r.get("detected"), "fa": fa}
        attrs = " ".join(f"data-{k}=\"{_e(_data_value(v))}\"" for k, v in data.items())
        cells = [link, status, _e(r.get("vehicle", "–")), _e(r.get("method", "–")), _num(r.get("duration_s"), ".1f"),
                 _e(r.get("alerts", "–")), _e(r.get("alerts_airspeed", "–")), _e(r.get("alerts_aoa", "–")),
                 _e(r.get("alerts_sideslip", "–")), truth, _e(fa) if fa is not None else "–"]
        num_class = ' class="num"'
        rows.append(f"<tr {attrs}>" + "".join(
            f"<td{num_class if INDEX_COLUMNS[i][2] else ''}>{c}</td>" for i, c in enumerate(cells)) + "</tr>")
    head = "".join(f"<th class=\"sort\" data-key=\"{k}\" data-type=\"{'num' if num else 'text'}\">{_e(h)}</th>"
                   for h, k, num in INDEX_COLUMNS)
    vehicles = sorted({str(r.get("vehicle")) for r in all_rows if r.get("vehicle")})
    options = "".join(f"<option value=\"{_e(v)}\">{_e(v)}</option>" for v in vehicles)
    filters = (
        "<div class=\"filters\">"
        "<label>flight <input id=\"f-flight\" type=\"search\" placeholder=\"name contains\"></label>"
        f"<label>vehicle <select id=\"f-vehicle\"><option value=\"\">all</option>{options}</select></label>"
        "<label>alerts <select id=\"f-alerts\"><option value=\"\">all</option><option value=\"with\">with alerts"
        "</option><option value=\"none\">without</option></select></label>"
        "<label>false alarms <select id=\"f-fa\"><option value=\"\">all</option><option value=\"with\">with false "
        "alarms</option><option value=\"none\">none (scored)</option><option value=\"no-truth\">no truth file"
        "</option></select></label>"
        "<span class=\"meta\"><span id=\"n-shown\"></span> shown</span></div>")
    n_alerts = sum(int(r.get("alerts") or 0) for r in all_rows)
    n_ok = sum(1 for f in flights if f.ok)
    table = (f"<table id=\"flights\"><thead><tr>{head}</tr></thead><tbody>\n" + "\n".join(rows)
             + "\n</tbody></table>")
    page = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>uavfdd review index</title>"
            f"<style>{CSS}</style></head><body>\n<h1>Flight reviews</h1>"
            f"<p class=\"meta\">{len(flights)} flight(s), {n_ok} reviewed, {n_alerts} alert(s) in all. "
            "Click a column's head to sort. Per-flight numbers are also in <a href=\"flights.csv\">flights.csv</a>.</p>\n"
            f"{filters}\n{table}\n<script>{INDEX_JS}</script>\n</body></html>\n")
    Path(path).write_text(page, encoding="utf-8")
    return str(path)


__all__ = ["alert_intervals", "alert_rows", "csv_rows", "flight_html", "summary_lines", "write_csv", "write_flight_report",
           "write_index"]
