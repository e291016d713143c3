"""Screenshots of a picking session, for the README: ``python docs/picker/make_screenshots.py``.

Drives the real picker (server in a thread, Debian's Chromium through Playwright) on
``sample_videos/straight.avi`` (rendered with ``fishtrack synth`` when missing), clicking
the true points of the synthetic fish, and writes ``docs/picker/NN-*.png``.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from playwright.sync_api import sync_playwright

from fishtrack.app import pipeline
from fishtrack.picker.state import width_points_from

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]


def shrink(png: bytes, path: Path):
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(path.relative_to(ROOT), f"{path.stat().st_size // 1024} kB")


def main():
    tmp = Path(tempfile.mkdtemp(prefix="picker-shots-"))
    video = ROOT / "sample_videos" / "straight.avi"
    truth_csv = video.with_name("straight.truth.csv")
    if not (video.exists() and truth_csv.exists()):
        video = tmp / "straight.avi"
        pipeline.run_synth(video, preset="straight", seed=0)
        truth_csv = tmp / "straight.truth.csv"
    truth = pd.read_csv(truth_csv).set_index("frame")
    server = subprocess.Popen([sys.executable, "-m", "fishtrack", "pick", str(video),
                               "--points", str(tmp / "points.csv"),
                               "--start", "20", "--end", "60", "--step", "4", "--no-browser"],
                              stdout=subprocess.PIPE, text=True)
    url = [server.stdout.readline() for _ in range(2)][1].split("open ", 1)[1].strip()
    chromium = os.environ.get("FISHTRACK_CHROMIUM") or shutil.which("chromium")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox", "--disable-gpu"])
        page = browser.new_page(viewport={"width": 860, "height": 560})
        page.goto(url)
        page.wait_for_selector("body[data-ready='1']")
        page.wait_for_timeout(1500)  # auto proposals
        box = page.locator("#canvas").bounding_box()

        def screen(x, y):
            sx, sy = page.evaluate(f"window.fishtrackPicker.toScr({x}, {y})")
            return box["x"] + sx, box["y"] + sy

        def truth_clicks(f):
            t = truth.loc[f]
            head, tail = (t.head_x_px, t.head_y_px), (t.tail_x_px, t.tail_y_px)
            w1, w2 = width_points_from((t.mid_x_px, t.mid_y_px), t.width_px, head, tail)
            return [w1, w2, head, tail]

        def shot(name):
            page.wait_for_function("() => window.fishtrackPicker.imageLoaded()")
            page.wait_for_timeout(250)
            shrink(page.screenshot(), HERE / name)

        f0 = 20
        clicks = truth_clicks(f0)
        # zoom on the fish
        page.mouse.move(*screen(*clicks[0]))
        for _ in range(3):
            page.mouse.wheel(0, -150)
            page.wait_for_timeout(50)
        page.mouse.move(*screen(clicks[0][0] + 1.5, clicks[0][1] - 2))
        shot("01-first-click-with-magnifier.png")
        for xy in clicks[:2]:
            page.mouse.click(*screen(*xy))
        page.mouse.move(*screen(clicks[2][0] - 2, clicks[2][1] + 1))
        shot("02-width-placed-next-head.png")
        for xy in clicks[2:]:
            page.mouse.click(*screen(*xy))
        page.mouse.move(5, 5)
        shot("03-auto-advanced-proposal-shown.png")
        page.keyboard.press("Space")  # accept the proposal on frame 24
        page.keyboard.press("e")
        shot("04-log-edge-view.png")
        page.keyboard.press("e")
        shot("05-background-subtracted-view.png")
        page.keyboard.press("e")
        for _ in range(4):
            page.keyboard.press("Space")
        page.keyboard.press("?")
        shot("06-help.png")
        page.keyboard.press("Escape")
        server.kill()  # the server dies: the next click waits in the browser
        server.wait()
        f = page.evaluate("window.fishtrackPicker.frame()")
        page.mouse.click(*screen(*truth_clicks(f)[0]))
        page.wait_for_function("() => document.getElementById('save-status').textContent.includes('unsaved')")
        page.mouse.move(5, 5)
        shot("07-server-down-click-kept-unsaved.png")
        browser.close()
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
