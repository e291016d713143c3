"""Make the report screenshots in docs/: four synthetic trials at B = 0, 1, 1.2, 1.4.

Each trial is rendered by `fishtrack synth --preset from-model --bias B` (the model's
trajectory for that bias), analysed with automatic tracking and a model comparison at
the same bias (`fishtrack analyze VIDEO --out DIR --bias B`), then summarised
(`fishtrack report DIR... --out SUMMARY.html`). Both pages are opened in headless
Chromium from a local HTTP server and captured; the PNGs are reduced to 256 colours to
stay small.

    nice python docs/make_screenshots.py [--work /tmp/fishtrack_docs]
"""
import argparse
import functools
import http.server
import shutil
import threading
import warnings
from pathlib import Path

BIASES = (0.0, 1.0, 1.2, 1.4)
DOCS = Path(__file__).resolve().parent
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]


def _quiet_handler(directory):
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    return functools.partial(Quiet, directory=str(directory))


def _small_png(src: Path, dst: Path, *, width: int | None = None):
    from PIL import Image

    image = Image.open(src).convert("RGB")
    if width and image.width > width:
        image = image.resize((width, round(image.height * width / image.width)), Image.LANCZOS)
    image.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(dst, optimize=True)
    return dst.stat().st_size


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", default="/tmp/fishtrack_docs")
    parser.add_argument("--chromium", default=shutil.which("chromium"))
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    from fishtrack.app import pipeline

    work = Path(args.work)
    trials = []
    for bias in BIASES:
        name = f"B{bias:g}"
        video = work / f"{name}.avi"
        if not video.exists():
            pipeline.run_synth(video, preset="from-model", seed=int(bias * 10), bias=bias)
        out = work / name
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pipeline.run_analyze(video, out_dir=out, bias=bias, trial_name=f"Synthetic tuna B = {bias:g}")
        trials.append(out)
    summary = pipeline.run_report(trials, out=work / "SUMMARY.html")

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _quiet_handler(work))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    base = f"http://127.0.0.1:{server.server_address[1]}"
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=args.chromium, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1280, "height": 2000})
            errors = []
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.goto(f"{base}/{trials[-1].name}/report.html", wait_until="load")
            page.screenshot(path=str(work / "trial.png"), full_page=False)
            page.set_viewport_size({"width": 1280, "height": 800})
            page.goto(f"{base}/{summary.name}", wait_until="load")
            page.screenshot(path=str(work / "summary.png"), full_page=True)
            browser.close()
    finally:
        server.shutdown()
    if errors:
        raise SystemExit(f"console errors: {errors}")
    for name in ("trial", "summary"):
        size = _small_png(work / f"{name}.png", DOCS / f"report_{name}.png", width=1100)
        print(f"docs/report_{name}.png: {size / 1e3:.0f} kB")


if __name__ == "__main__":
    main()
