"""Reports rendered by a real headless Chromium (Debian's `chromium`, driven by Playwright),
served by a real HTTP server on 127.0.0.1.

Skipped, with the reason, only when Chromium or Playwright is absent.
"""
import functools
import http.server
import os
import shutil
import threading

import pandas as pd
import pytest

from fishtrack.io.tables import read_json, write_csv, write_json, write_text
from fishtrack.report import html as report

try:
    from tests.test_report import _write_trial_dir, circle_summary, circle_trial
except ImportError:  # tests/ is not a package
    from test_report import _write_trial_dir, circle_summary, circle_trial

pytestmark = pytest.mark.browser

CHROMIUM = os.environ.get("FISHTRACK_CHROMIUM") or shutil.which("chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]


@pytest.fixture(scope="module")
def browser():
    if not CHROMIUM:
        pytest.skip("Chromium not found (install Debian's 'chromium' or set FISHTRACK_CHROMIUM)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright for Python is not installed")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def serve():
    """serve(directory) -> base URL of a ThreadingHTTPServer on 127.0.0.1 (port 0)."""
    servers = []

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    def start(directory):
        handler = functools.partial(Quiet, directory=str(directory))
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=server.serve_forever, daemon=True).start()
        servers.append(server)
        return f"http://127.0.0.1:{server.server_address[1]}"

    yield start
    for server in servers:
        server.shutdown()
        server.server_close()


def open_page(browser, url):
    """Load `url`; return (page, problems) where problems are console errors, page errors
    and failed or >= 400 responses."""
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    problems = []
    page.on("console", lambda msg: problems.append(f"console {msg.type}: {msg.text}") if msg.type == "error" else None)
    page.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
    page.on("requestfailed", lambda req: problems.append(f"request failed: {req.url}"))
    page.on("response", lambda resp: problems.append(f"HTTP {resp.status}: {resp.url}") if resp.status >= 400 else None)
    page.goto(url, wait_until="load")
    return page, problems


def image_widths(page):
    return page.evaluate("Array.from(document.images, i => [i.getAttribute('src').slice(0, 40), i.complete,"
                         " i.naturalWidth])")


def _analysed_trial(root, *, self_contained=False):
    """A trial folder as `analyze` leaves it: data files, then the report built from them."""
    kin, pts = circle_trial(90)
    write_csv(pts, root / "points.csv")
    write_csv(kin, root / "kinematics.csv")
    write_json(circle_summary(90, model_rms_error_m=0.0240, model_rms_error_pct=3.5), root / "summary.json")
    summary = read_json(root / "summary.json")
    report.write_trial_report(root, points=pts, kinematics=kin, summary=summary,
                              config={"trial_name": "Clear Bass F"}, self_contained=self_contained, dpi=72)
    return summary


@pytest.fixture(scope="module")
def analysed(tmp_path_factory):
    """{self_contained: (folder, summary)} for both kinds of report."""
    out = {}
    for self_contained in (False, True):
        root = tmp_path_factory.mktemp("inline" if self_contained else "plain")
        out[self_contained] = root, _analysed_trial(root, self_contained=self_contained)
    return out


@pytest.mark.parametrize("self_contained", [False, True])
def test_trial_report_in_chromium(browser, serve, analysed, tmp_path, self_contained):
    root, summary = analysed[self_contained]
    page, problems = open_page(browser, serve(root) + "/report.html")
    widths = image_widths(page)
    assert len(widths) == 10
    assert all(complete and natural > 0 for _, complete, natural in widths), widths
    shown = page.evaluate("Object.fromEntries(Array.from(document.querySelectorAll('table.results tr[data-key]'),"
                          " r => [r.dataset.key, r.querySelector('td.value').innerText.trim()]))")
    for key, value in report.flatten_summary(summary):
        if isinstance(value, (int, float)):
            assert float(shown[key]) == pytest.approx(value, rel=1e-5), key
        else:
            assert shown[key] == str(value), key
    assert page.locator("h1").inner_text() == "Clear Bass F"
    links = page.evaluate("Array.from(document.querySelectorAll('ul.data a'), a => a.getAttribute('href'))")
    assert links == ["points.csv", "kinematics.csv", "summary.json"]
    response = page.request.get(page.url.rsplit("/", 1)[0] + "/" + links[2])
    assert response.ok and response.json()["tail_beat_hz"] == summary["tail_beat_hz"]
    shot = tmp_path / "shot.png"
    page.screenshot(path=str(shot), full_page=True)
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 10_000
    page.close()
    assert problems == []


def test_the_checks_catch_a_missing_figure(browser, serve, analysed, tmp_path):
    """The checker itself can fail: a deleted figure shows as naturalWidth 0 and an HTTP 404."""
    shutil.copytree(analysed[False][0], tmp_path, dirs_exist_ok=True)
    (tmp_path / "figures" / "fig04_speed.png").unlink()
    page, problems = open_page(browser, serve(tmp_path) + "/report.html")
    widths = image_widths(page)
    assert [w for _, _, w in widths].count(0) == 1
    page.close()
    assert any("404" in p and "fig04_speed.png" in p for p in problems)


def test_summary_report_in_chromium(browser, serve, tmp_path):
    dirs = [_write_trial_dir(tmp_path, f"B{b}", b, r)[0] for b, r in ((0.0, 0.3), (1.0, 0.4), (1.2, 0.5), (1.4, 0.6))]
    failed = tmp_path / "B9"
    write_text("ModelError: bias 9 outside [-1.4, 1.4]\n", failed / "error.txt")
    report.write_summary_report([*dirs, failed], tmp_path / "SUMMARY.html", dpi=100)
    page, problems = open_page(browser, serve(tmp_path) + "/SUMMARY.html")
    widths = image_widths(page)
    assert len(widths) == 2 and all(w > 0 for _, _, w in widths)
    rows = page.evaluate("Array.from(document.querySelectorAll('#trials tbody tr'), r => "
                         "[r.dataset.trial, r.querySelector('td[data-col=bias]').innerText, "
                         "r.querySelector('td[data-col=turn_radius_m]').innerText])")
    assert rows == [["B0.0", "0", "0.3"], ["B1.0", "1", "0.4"], ["B1.2", "1.2", "0.5"], ["B1.4", "1.4", "0.6"]]
    assert "bias 9 outside" in page.locator("table.failed").inner_text()
    csv = page.request.get(serve(tmp_path) + "/SUMMARY.csv")
    assert csv.ok and pd.read_csv(pd.io.common.StringIO(csv.text()))["trial"].tolist()[0] == "B0.0"
    page.locator("#trials a").first.click()
    page.wait_for_url("**/B0.0/report.html")
    page.go_back()
    page.screenshot(path=str(tmp_path / "summary.png"), full_page=True)
    assert (tmp_path / "summary.png").stat().st_size > 10_000
    page.close()
    assert problems == []
