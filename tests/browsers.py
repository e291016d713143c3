"""Headless Chromium for the browser tests: Debian's build, driven by Playwright."""
from __future__ import annotations

import os
import shutil

CHROMIUM = os.environ.get("FISHTRACK_CHROMIUM") or shutil.which("chromium")
try:
    from playwright.sync_api import sync_playwright
except ImportError:  # pragma: no cover
    sync_playwright = None
HAVE_BROWSER = bool(CHROMIUM) and sync_playwright is not None
SKIP_REASON = "needs Debian's chromium and playwright"


def launched_chromium():
    """Yield a launched headless Chromium (for a module-scoped fixture), closed afterwards."""
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--no-first-run"])
        yield browser
        browser.close()
