"""A fast one-task study of an arm task for the tests: the example study's title, task title
and instructions (src/choiceset/study/examples/arm.toml), one demonstration (or two) and one
replay, and a smaller random set for BIRL (the example uses the defaults)."""

from __future__ import annotations

import contextlib
import json
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

EXAMPLE = Path(__file__).parents[1] / "src" / "choiceset" / "study" / "examples" / "arm.toml"
TASKS = ("arm-constraint-v0", "arm-precision-v0", "arm-coupling-v0")


def arm_study(
    task_id: str, *, step_ms: int = 100, demonstrations: int = 1, view: str = "2d"
) -> str:
    example = tomllib.loads(EXAMPLE.read_text())
    (task,) = [t for t in example["tasks"] if t["id"] == task_id]
    return f"""
[study]
title = {json.dumps(example["study"]["title"])}
seed = 1

[[tasks]]
id = "{task_id}"
title = {json.dumps(task["title"])}
instructions = {json.dumps(task["instructions"])}
demonstrations = {demonstrations}
replays = 1
step_ms = {step_ms}
view = "{view}"

[learners]
names = ["birl", "noise", "ours"]
labels = ["BIRL", "Noise", "Ours"]
config = {{ birl_fallback_size = 32 }}
"""


@contextlib.contextmanager
def consented_page(url: str, args: list[str], timeout_ms: int) -> Iterator[tuple[Any, list[str]]]:
    """A headless Chromium page (the mocked gamepad installed) that has consented and shows the
    task's instructions; yields ``(page, errors)``, ``errors`` collecting the page's uncaught
    errors and console errors. The browser is closed on the way out."""
    from playwright.sync_api import sync_playwright

    from test_study_browser import CHROMIUM, MOCK_GAMEPAD

    assert Path(CHROMIUM).is_file(), f"no chromium at {CHROMIUM} (apt-get install -y chromium)"
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=args)
        try:
            ctx = browser.new_context(viewport={"width": 1000, "height": 760})
            ctx.add_init_script(MOCK_GAMEPAD)
            ctx.set_default_timeout(timeout_ms)
            page = ctx.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.goto(url + "/")
            page.check("#agree")
            page.click("#consent")
            page.wait_for_selector("body[data-page=instructions]")
            yield page, errors
        finally:
            browser.close()
