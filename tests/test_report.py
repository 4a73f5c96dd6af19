"""``swarmftc report`` (issue 16, item 4): the page's tables hold the run's numbers, and in a
real browser (Debian's Chromium driven by Playwright) it loads offline without console
errors, its plots render and toggle, and its video plays."""

from __future__ import annotations

import json
import os
import re
import shutil
from html import unescape
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import swarmftc
from conftest import shortened
from swarmftc.errors import ScenarioError
from swarmftc.report import write_report
from swarmftc.report.html import fmt
from swarmftc.report.run_page import envelope
from swarmftc.sweep.layout import axis_label, sweep_layout

ROOT = Path(__file__).resolve().parents[1]


@given(arrays(np.float64, st.integers(1, 30_000),
              elements=st.floats(-1e6, 1e6, allow_nan=False)), st.integers(4, 500))
@settings(max_examples=60, deadline=None)
def test_envelope_keeps_every_bins_extremes(y, max_points):
    idx = envelope(y, max_points)
    assert np.all(np.diff(idx) > 0) and idx[0] == 0 and idx[-1] == len(y) - 1
    if len(y) > max_points:
        assert len(idx) <= max_points + 2   # two per bin, plus the ends
    else:
        assert len(idx) == len(y)
    assert y[idx].max() == y.max() and y[idx].min() == y.min()


def test_sweep_layout_puts_the_numeric_key_on_x_and_the_effective_ones_first():
    def point(k, o, p=1.0, d=0.5):
        return {"point": k, "overrides": o, "detection_probability": p,
                "delay_max": {"median": d}}

    one = [point(0, {"links.loss": 0.0}), point(1, {"links.loss": 0.1})]
    assert sweep_layout(one).x == "links.loss" and sweep_layout(one).series is None
    two = [point(k, {"fdi.thresholds": m, "noise.std": s}) for k, (m, s) in
           enumerate([(m, s) for m in ("paper", "statistical") for s in (0.01, 0.02, 0.03)])]
    lay = sweep_layout(two)
    assert (lay.x, lay.series) == ("noise.std", "fdi.thresholds")
    three = [point(k, {"a": a, "b": b, "c": c}, p=0.5 + 0.4 * b, d=1.0 + 0.001 * a + c)
             for k, (a, b, c) in enumerate([(a, b, c) for a in (1, 2, 3) for b in (0, 1)
                                            for c in (0.0, 2.0)])]
    lay = sweep_layout(three)
    assert {lay.x, lay.series} == {"b", "c"} and lay.rest == ("a",)
    assert axis_label("noise.std") == "noise.std (m)"
    assert axis_label("faults[0].value") == "faults[0].value (m/s)"
    assert axis_label(None) == "sweep point"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """The paper scenario shortened to 12 s, robot 2 faulty from 3 s, with its animation."""
    sc = shortened(ROOT / "scenarios" / "paper.toml")
    out = tmp_path_factory.mktemp("run")
    swarmftc.write_outputs(swarmftc.simulate(sc), out, figures=False, animate=True)
    write_report(out)
    return out


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    from swarmftc.sweep.runner import run_sweep
    from swarmftc.sweep.spec import sweep_from_dict

    base = tmp_path_factory.mktemp("sweep")
    text = (ROOT / "scenarios" / "paper.toml").read_text()
    (base / "short.toml").write_text(text.replace("duration = 120.0", "duration = 8.0")
                                     .replace("start = 60.0", "start = 2.0"))
    spec = sweep_from_dict({"base": "short.toml", "trials": 3, "seed": 2,
                            "axes": [{"key": "links.loss", "values": [0.0, 0.05, 0.1]}]},
                           str(base / "s.toml"))
    run_sweep(spec, base / "out")
    write_report(base / "out")
    return base / "out"


def _table(page: str, table_id: str) -> list[list[str]]:
    body = re.search(rf'<table id="{table_id}">.*?<tbody>(.*?)</tbody>', page, re.S).group(1)
    return [[unescape(c) for c in re.findall(r"<td[^>]*>(.*?)</td>", row)]
            for row in re.findall(r"<tr[^>]*>(.*?)</tr>", body)]


def test_run_report_tables_hold_the_summary(run_dir):
    page = (run_dir / "report.html").read_text()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert "<script src=" not in page and "https://" not in page.split("<script>")[0]
    assert _table(page, "detections") == [
        [str(d["observer"]), str(d["robot"]), fmt(d["time"]), fmt(d["time"] - 3.0)]
        for d in summary["detections"]]
    assert _table(page, "exclusions") == [[str(e["robot"]), fmt(e["time"])]
                                          for e in summary["exclusions"]]
    f = summary["final"]
    assert _table(page, "final") == [[fmt(f["team"]), fmt(f["centroid_error"]),
                                      fmt(f["formation_error"]), fmt(f["estimation_error"])]]
    assert 'id="false-alarms">None' in page
    for note in summary["notes"]:
        assert f"<li>{note}</li>".replace("'", "&#x27;") in page
    assert 'src="data:video/mp4;base64,' in page


def test_sweep_report_tables_hold_the_points(sweep_dir):
    page = (sweep_dir / "report.html").read_text()
    summary = json.loads((sweep_dir / "summary.json").read_text())
    rows = _table(page, "points")
    assert [r[:4] for r in rows] == [[str(p["point"]), fmt(p["overrides"]["links.loss"]),
                                      str(p["trials"]), str(p["failed"])]
                                     for p in summary["points"]]
    assert [r[4] for r in rows] == [fmt(p["detection_probability"])
                                    for p in summary["points"]]
    assert "links.loss (probability per message)" in page


def test_report_of_a_directory_without_outputs_says_what_is_valid(tmp_path):
    with pytest.raises(ScenarioError, match=re.escape("no summary.json there; valid: a "
                                                      "directory written by swarmftc run")):
        write_report(tmp_path)
    (tmp_path / "summary.json").write_text("{not json")
    with pytest.raises(ScenarioError, match="not readable JSON"):
        write_report(tmp_path)
    (tmp_path / "summary.json").write_text('{"detections": []}')
    with pytest.raises(ScenarioError, match=re.escape("without its timeseries.nc")):
        write_report(tmp_path)
    # a damaged data file (not NetCDF, not Parquet) names itself, not xarray's or Arrow's
    # error alone
    for summary, data in [('{"detections": []}', "timeseries.nc"),
                          ('{"points": []}', "trials.parquet")]:
        (tmp_path / "summary.json").write_text(summary)
        (tmp_path / data).write_bytes(b"junk")
        with pytest.raises(ScenarioError) as exc:
            write_report(tmp_path)
        assert exc.value.source == str(tmp_path / data)
        assert "do not read as swarmftc writes them" in exc.value.problem


# ------------------------------------------------------------------ in a real browser
def _chromium() -> str | None:
    return os.environ.get("SWARMFTC_CHROMIUM") or shutil.which("chromium") \
        or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def browser():
    exe = _chromium()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
    if exe is None or sync_playwright is None:
        why = ("no Chromium (apt-get install chromium)" if exe is None
               else "no Playwright (pip install playwright)")
        if os.environ.get("CI") == "true":
            pytest.fail(f"browser tests need a browser under CI=true: {why}")
        pytest.skip(f"browser tests skipped: {why}")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=["--no-sandbox"])
        yield b
        b.close()


def _open(browser, path: Path):
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    requests: list[str] = []
    page.on("request", lambda r: requests.append(r.url))
    page.goto(path.as_uri())
    page.wait_for_function("document.querySelectorAll('.plot .main-svg').length > 0 && "
                           "[...document.querySelectorAll('.plot')].every("
                           "d => d.querySelector('.main-svg'))", timeout=30_000)
    return page, errors, requests


def _drawn(page, selector: str) -> float:
    """Fraction of an element's screenshot pixels in colour (data traces): the page, the
    plot area, the grid and the axis labels are white, pale blue or grey."""
    from io import BytesIO

    from PIL import Image

    shot = page.locator(selector).screenshot()
    img = np.asarray(Image.open(BytesIO(shot)).convert("RGB")).astype(int)
    return float((img.max(axis=-1) - img.min(axis=-1) > 80).mean())


def test_run_report_in_chromium(browser, run_dir):
    page, errors, requests = _open(browser, run_dir / "report.html")
    summary = json.loads((run_dir / "summary.json").read_text())
    assert errors == []
    assert all(u.startswith(("file:", "data:")) for u in requests), requests
    cells = page.locator("#detections tbody tr").all_inner_texts()
    assert [c.split("\t")[:3] for c in cells] == [
        [str(d["observer"]), str(d["robot"]), fmt(d["time"])] for d in summary["detections"]]
    for plot in ("#residuals-2", "#trajectories", "#errors"):
        assert _drawn(page, plot) > 0.002, plot
    # a legend click hides that observer's residual and threshold
    first = page.locator("#residuals-2 .legend .traces").first
    assert first.locator(".legendtext").text_content() == "observer 1"
    first.locator(".legendtoggle").click()   # plotly waits out its double-click delay
    page.wait_for_function("document.getElementById('residuals-2').data"
                           ".some(t => t.visible === 'legendonly')", timeout=10_000)
    hidden = page.evaluate("document.getElementById('residuals-2').data"
                           ".filter(t => t.visible === 'legendonly').map(t => t.legendgroup)")
    assert hidden == ["observer 1", "observer 1"]
    duration = page.evaluate("""() => new Promise(done => {
        const v = document.getElementById('animation-video');
        setTimeout(() => done(-2), 20000);
        if (v.readyState >= 1) done(v.duration);
        v.addEventListener('loadedmetadata', () => done(v.duration));
        v.addEventListener('error', () => done(-1)); })""")
    assert duration == pytest.approx(12.0 + 1 / 25, abs=0.1)
    page.close()


def test_sweep_report_in_chromium(browser, sweep_dir):
    page, errors, _ = _open(browser, sweep_dir / "report.html")
    assert errors == []
    summary = json.loads((sweep_dir / "summary.json").read_text())
    rows = page.locator("#points tbody tr").all_inner_texts()
    assert len(rows) == len(summary["points"])
    for plot in ("#sweep-detection", "#sweep-delay"):
        assert _drawn(page, plot) > 0.002, plot
    marks = page.evaluate("document.querySelectorAll('#sweep-false-alarms .scatterlayer "
                          ".point').length")   # a rate or an upper bound per point
    assert marks == len(summary["points"])
    assert _drawn(page, "#sweep-false-alarms") > 1e-4
    x = page.evaluate("document.getElementById('sweep-detection').data[0].x")
    assert x == [0.0, 0.05, 0.1]
    page.close()
