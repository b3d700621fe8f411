"""The report as a reader opens it, in a real headless browser: the claims matrix on the first
screen, the first figure within the first two. Playwright drives Debian's ``chromium``
(``/usr/bin/chromium``; Playwright's own browser download is never used). Screenshots of the
first two screens go to ``$CHOICESET_REPORT_SCREENSHOTS`` (``docs/figures``:
report-first-screen.png, report-second-screen.png) or a temp dir.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from choiceset.experiments import reproduce

PLUGIN = str(Path(__file__).with_name("_experiments_plugin.py"))
CHROMIUM = os.environ.get("CHOICESET_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run"]
VIEWPORT = {"width": 1280, "height": 800}

# a second simulated person of the synthetic task (the ``-intended`` variants are the paper's)
PERSON_PLUGIN = """
from choiceset.tasks import register, registered
if "synthetic-intended-v0" not in registered():
    register("synthetic-intended-v0", "tests._experiments_plugin:none", description="test only")
"""


def small_report(tmp_path: Path) -> Path:
    """A real report of a tiny run: the synthetic task with two people, 6 repetitions, and the
    theory checks on 5 random worlds."""
    person = tmp_path / "person_plugin.py"
    person.write_text(PERSON_PLUGIN)
    spec = tmp_path / "s.toml"
    spec.write_text(
        f"""learners = ["ours", "noise", "birl", "ideal"]
rationalities = [0.0, 0.5, 1.0, 2.0]
n_demos = 2
[experiment]
name = "small"
repetitions = 6
kind = "synthetic"
plugins = ["{PLUGIN}", "{person}"]
[[tasks]]
id = "synthetic-v0"
[[tasks]]
id = "synthetic-intended-v0"
[theory]
num_worlds = 5
"""
    )
    r = reproduce([], out=tmp_path / "report", jobs=1, progress=False, spec=spec)
    return r.index


def test_report_first_screens_in_chromium(tmp_path):
    if not Path(CHROMIUM).is_file():
        pytest.skip(f"no chromium at {CHROMIUM} (apt-get install -y chromium)")
    from playwright.sync_api import sync_playwright

    index = small_report(tmp_path)
    shots = Path(os.environ.get("CHOICESET_REPORT_SCREENSHOTS") or tmp_path / "shots")
    shots.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page(viewport=VIEWPORT)
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("requestfailed", lambda r: errors.append(f"failed: {r.url}"))
            page.goto(index.as_uri())
            page.wait_for_load_state("load")
            h = VIEWPORT["height"]
            matrix = page.locator("table.matrix").first
            box = matrix.bounding_box()
            assert box is not None and box["y"] < h, box  # the claims matrix is on screen one
            # the matrix shows verdicts, each linked to its row of the claims table
            cells = page.locator("table.matrix td a[href^='#claim-']")
            assert cells.count() >= 8
            text = matrix.inner_text()
            assert "paper's person" in text and "our person" in text
            first_figure = page.locator("img").first.bounding_box()
            assert first_figure is not None and first_figure["y"] < 2 * h, first_figure
            page.screenshot(path=shots / "report-first-screen.png")
            page.mouse.wheel(0, h)
            page.wait_for_function(f"window.scrollY >= {h - 1}")
            page.screenshot(path=shots / "report-second-screen.png")
            # a link into the collapsed claims table opens it at the row
            cells.first.click()
            page.wait_for_function("document.getElementById('claims').open")
            target = page.locator(":target")
            assert target.count() == 1 and target.is_visible()
            assert not errors, errors
        finally:
            browser.close()
