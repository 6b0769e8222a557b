"""The review pages in a real headless browser (Debian's chromium, driven by playwright; no browser is
downloaded): a flight's report loads offline with no console error and draws its plots, a mouse-wheel
zoom on one plot moves every linked time axis, a 1-hour 50 Hz flight is decimated keeping its
extremes and shown at full resolution when zoomed in, and the index page sorts and filters."""

from __future__ import annotations

import json
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

playwright_api = pytest.importorskip("playwright.sync_api")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (apt-get install chromium)")

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "logs" / "sample.tlog"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]

FIGURES_JS = """() => {
  const out = [];
  const walk = (v) => { if (!v) return;
    if (v.model && v.model.name && v.model.name.startsWith('fig')) {
      const r = v.el.getBoundingClientRect(), x = v.model.x_range;
      out.push({name: v.model.name, title: v.model.title.text, x: r.x, y: r.y, w: r.width, h: r.height,
                start: x.start, end: x.end, range_id: x.id}); }
    for (const c of (v.child_views || [])) walk(c); };
  Object.values(Bokeh.index).forEach(walk);
  return out; }"""
SOURCES_JS = """() => { const d = Bokeh.documents[0], ms = [...d.all_models];
  const full = ms.filter(m => m.name === 'full'), view = ms.filter(m => m.name === 'view');
  return {full: full.map(m => Array.from(m.data.t)), view: view.map(m => Array.from(m.data.t)),
          full_y: full.map(m => Array.from(m.data.y)), view_y: view.map(m => Array.from(m.data.y))}; }"""


class Page:
    """A page open in headless chromium, with every console error and every non-file request kept."""

    def __init__(self, page: Any) -> None:
        self.page = page
        self.errors: list[str] = []
        self.requests: list[str] = []
        page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: self.errors.append(str(e)))
        page.on("request", lambda r: None if r.url.startswith(("file:", "data:", "blob:")) else self.requests.append(r.url))

    def open_report(self, path: Path) -> None:
        self.page.goto(path.resolve().as_uri())
        self.page.wait_for_function(
            "() => window.Bokeh && Bokeh.documents.length > 0 && [...Bokeh.documents[0].all_models]"
            ".some(m => m.name === 'view' && m.data.t && m.data.t.length > 0)", timeout=120_000)
        self.page.wait_for_timeout(500)

    def figures(self) -> list[dict[str, Any]]:
        return self.page.evaluate(FIGURES_JS)

    def sources(self) -> dict[str, list]:
        return self.page.evaluate(SOURCES_JS)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with playwright_api.sync_playwright() as p:
        user_data = tempfile.mkdtemp(prefix="uavfdd-chromium-")
        ctx = p.chromium.launch_persistent_context(user_data, executable_path=CHROMIUM, args=CHROMIUM_ARGS,
                                                   headless=True, viewport={"width": 1200, "height": 1400})
        try:
            yield ctx
        finally:
            ctx.close()
            shutil.rmtree(user_data, ignore_errors=True)


@pytest.fixture
def page(browser) -> Iterator[Page]:
    pg = browser.new_page()
    try:
        yield Page(pg)
    finally:
        pg.close()


@pytest.fixture(scope="module")
def sample_review(tmp_path_factory) -> Any:
    from uavfdd.review.run import ReviewSettings, review_flight

    out = tmp_path_factory.mktemp("browser-review")
    rv = review_flight(SAMPLE, ReviewSettings(out_dir=str(out), write_mcap=False, dpi=40))
    assert rv.ok, rv.error
    return rv


def _blue_pixels(png: Path, box: tuple[float, float, float, float]) -> int:
    """Pixels of the airspeed colour (#1f77b4, as antialiased lines draw it) inside ``box`` (x, y, w, h)."""
    import matplotlib.image as mpimg

    img = mpimg.imread(str(png))[..., :3]
    x, y, w, h = (int(round(v)) for v in box)
    crop = img[y : y + h, x : x + w]
    target = np.array([0x1F, 0x77, 0xB4]) / 255.0
    return int((np.abs(crop - target).max(axis=2) < 0.12).sum())


def test_report_loads_offline_draws_and_a_zoom_moves_every_linked_axis(page: Page, sample_review, tmp_path) -> None:
    page.open_report(Path(sample_review.html))
    assert page.errors == [] and page.requests == []  # no console error, no network fetch
    figs = page.figures()
    titles = [f["title"] for f in figs]
    assert len(figs) >= 8 and "hypotheses" in titles and "airspeed: fault estimate f̂ ± σ" in titles
    assert len({f["range_id"] for f in figs}) == 1  # one time axis for every plot
    shot = tmp_path / "report.png"
    page.page.screenshot(path=str(shot), full_page=True)
    first = figs[0]  # the airspeed: its reading (grey) and estimate (blue) are drawn
    assert first["title"] == "airspeed: reading and estimate"
    assert _blue_pixels(shot, (first["x"], first["y"] + page.page.evaluate("window.scrollY"), first["w"],
                               first["h"])) > 800
    start0, end0 = first["start"], first["end"]
    # scroll to zoom over the middle of the first plot: every plot's time axis follows
    page.page.mouse.move(first["x"] + first["w"] * 0.5, first["y"] + first["h"] * 0.5)
    for _ in range(5):
        page.page.mouse.wheel(0, -400)
        page.page.wait_for_timeout(150)
    page.page.wait_for_timeout(600)
    after = page.figures()
    spans = {(round(f["start"], 6), round(f["end"], 6)) for f in after}
    assert len(spans) == 1
    (start1, end1), = spans
    assert start1 > start0 + 1.0 and end1 < end0 - 1.0, (start0, end0, start1, end1)
    # inside the zoomed window every series is at full resolution
    src = page.sources()
    checked = 0
    for full, view in zip(src["full"], src["view"], strict=True):
        inside = [t for t in full if start1 <= t <= end1]
        if 0 < len(inside) <= 4000:  # every sample in the window, and one either side at most
            assert set(inside) <= set(view) and len(view) <= len(inside) + 2
            checked += 1
    assert checked >= 8
    assert page.errors == []


def test_a_one_hour_50_hz_flight_is_decimated_keeping_its_extremes(page: Page, tmp_path: Path) -> None:
    """A 1-hour flight at 50 Hz (180,000 samples per series): at full extent every series draws at most
    4000 points, and a one-sample spike is among them; zoomed to 10 s, every sample is drawn."""
    from bokeh.embed import components  # noqa: F401 - the page is built like a report's

    from uavfdd.review import interactive
    from uavfdd.review.collect import Series

    n = 180_000
    t = 30.0 + np.arange(n) / 50.0
    rng = np.random.default_rng(7)
    tas = 22.0 + 0.3 * rng.standard_normal(n)
    tas[123_457] = 60.0  # one spike
    att = np.column_stack([t, 0.1 * np.sin(t / 30), 0.05 * np.cos(t / 20), np.zeros(n)])
    tel = {"airspeed": np.column_stack([t, tas]), "aoa": np.zeros((0, 2)), "sideslip": np.zeros((0, 2)),
           "attitude": att, "imu": np.zeros((0, 7))}
    s = Series("sys1", 1, tel, np.zeros((0, len(Series.COLUMNS))), [], None, "dmae-uav")
    script, divs = interactive.embed({"sys1": interactive.vehicle_layout(s, [])})
    html = (f"<!DOCTYPE html><html><head><meta charset='utf-8'>{interactive.resources().render_js()}{script}</head>"
            f"<body>{divs['sys1']}</body></html>")
    path = tmp_path / "long.html"
    path.write_text(html, encoding="utf-8")
    page.open_report(path)
    assert page.errors == [] and page.requests == []
    src = page.sources()
    assert max(len(v) for v in src["full"]) == n
    assert all(len(v) <= interactive.MAX_POINTS + 2 for v in src["view"])
    k = [len(v) for v in src["full"]].index(n)  # the airspeed reading comes first
    assert max(src["view_y"][k]) == pytest.approx(60.0)  # the spike survives decimation
    assert min(src["view_y"][k]) == pytest.approx(float(np.float32(tas.min())), rel=1e-6)
    page.page.evaluate("() => { const r = Bokeh.documents[0].get_model_by_name('t_range'); r.setv({start: 2500, end: 2510}); }")
    page.page.wait_for_timeout(500)
    src = page.sources()
    window = [x for x in src["full"][k] if 2500 <= x <= 2510]
    assert len(window) == 501 and set(window) <= set(src["view"][k])  # 10 s at 50 Hz, both ends
    assert len(src["view"][k]) <= len(window) + 2  # and nothing else
    assert page.errors == []


def test_index_page_sorts_and_filters(page: Page, tmp_path: Path) -> None:
    """Three flights: the sample with its truth file, a copy with no truth file, and a copy whose truth
    file says nothing was wrong (so its alerts are false alarms)."""
    from uavfdd.review.run import ReviewSettings, review_many

    logs = tmp_path / "logs"
    logs.mkdir()
    for name in ("alpha", "bravo", "charlie"):
        shutil.copy(SAMPLE, logs / f"{name}.tlog")
    truth = json.loads(SAMPLE.with_name("sample.truth.json").read_text())
    (logs / "alpha.truth.json").write_text(json.dumps(truth))
    (logs / "charlie.truth.json").write_text(json.dumps({**truth, "faults": []}))
    batch = review_many([str(p) for p in sorted(logs.glob("*.tlog"))],
                        ReviewSettings(out_dir=str(tmp_path / "out"), write_mcap=False, write_png=False), jobs=2)
    p = page.page
    p.goto(Path(batch.index_html).resolve().as_uri())
    p.wait_for_selector("#flights tbody tr")

    def visible() -> list[str]:
        return p.evaluate("() => [...document.querySelectorAll('#flights tbody tr')]"
                          ".filter(r => r.style.display !== 'none').map(r => r.dataset.flight)")

    assert visible() == ["alpha", "bravo", "charlie"]
    p.select_option("#f-fa", "with")
    assert visible() == ["charlie"]
    p.select_option("#f-fa", "no-truth")
    assert visible() == ["bravo"]
    p.select_option("#f-fa", "none")
    assert visible() == ["alpha"]
    p.select_option("#f-fa", "")
    p.fill("#f-flight", "rav")
    assert visible() == ["bravo"]
    p.fill("#f-flight", "")
    p.select_option("#f-vehicle", "sys1")
    p.select_option("#f-alerts", "none")
    assert visible() == []
    p.select_option("#f-alerts", "with")
    assert visible() == ["alpha", "bravo", "charlie"]
    p.click("#flights th[data-key=fa]")  # ascending: no truth (empty) first, then 0, then 2
    assert visible() == ["bravo", "alpha", "charlie"]
    p.click("#flights th[data-key=fa]")
    assert visible() == ["charlie", "alpha", "bravo"]
    p.click("#flights th[data-key=flight]")
    assert visible() == ["alpha", "bravo", "charlie"]
    assert p.text_content("#n-shown") == "3"
    assert page.errors == [] and page.requests == []
