"""End to end in a real headless browser: one participant with a mocked gamepad (and the
keyboard) through consent, instructions, an unrecorded practice run, demonstrations (one of
them redone), replays and questionnaires, then the experimenter's pages, export and the
statistics of the 3-participant study. Playwright drives Debian's ``chromium``
(``/usr/bin/chromium``; Playwright's own browser download is never used). Screenshots go to
``$CHOICESET_STUDY_SCREENSHOTS`` (``make study-screenshots``: docs/figures/study) or a temp dir.
"""

from __future__ import annotations

import io
import os
import shutil
import zipfile
from pathlib import Path

import httpx
import numpy as np
import pandas as pd
from playwright.sync_api import sync_playwright

from _study_server import start_server
from choiceset.study._simulate import run_participant

STUDY = Path(__file__).parent / "study_plugin" / "study.toml"
CHROMIUM = os.environ.get("CHOICESET_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
# navigator.getGamepads() returns one standard pad whose state the test sets in window.__pad.
MOCK_GAMEPAD = """
window.__pad = { axes: [0, 0, 0, 0],
  buttons: Array.from({ length: 17 }, () => ({ pressed: false, value: 0 })) };
Object.defineProperty(Navigator.prototype, "getGamepads", { configurable: true, value: () => [{
  id: "Mock gamepad (STANDARD GAMEPAD)", index: 0, connected: true, mapping: "standard",
  timestamp: performance.now(), axes: window.__pad.axes.slice(),
  buttons: window.__pad.buttons }] });
"""
LIKERT = [[5, 4, 6, 5, 6], [1, 2, 1, 0, 1], [3, 3, 2, 4, 3]]  # per shown robot, 0-based


def test_participant_and_experimenter_in_chromium(tmp_path):
    assert Path(CHROMIUM).is_file(), f"no chromium at {CHROMIUM} (apt-get install -y chromium)"
    shots = Path(os.environ.get("CHOICESET_STUDY_SCREENSHOTS") or tmp_path / "shots")
    shots.mkdir(parents=True, exist_ok=True)
    server = start_server(STUDY, tmp_path / "study.sqlite")
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            ctx = browser.new_context(viewport={"width": 1000, "height": 760})
            ctx.add_init_script(MOCK_GAMEPAD)
            ctx.set_default_timeout(15000)
            page = ctx.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.goto(server.url + "/")
            page.wait_for_selector("body[data-page=consent]")
            page.screenshot(path=shots / "consent.png")
            assert "minutes" in page.inner_text("#duration")
            page.check("#agree")
            page.click("#consent")
            # the task's instructions (an animation of the robot with the stick at rest)
            page.wait_for_selector("body[data-page=instructions]")
            page.wait_for_timeout(300)
            page.screenshot(path=shots / "instructions.png")
            page.click("#begin")
            # the practice run: the stick, never recorded
            page.wait_for_selector("body[data-page=practice]")
            page.evaluate(
                "window.__pad.axes = [0.3, 0.6, 0, 0]; window.__pad.buttons[0].pressed = true"
            )
            page.wait_for_selector("#go:not([hidden])")
            page.evaluate("window.__pad.buttons[0].pressed = false")
            page.screenshot(path=shots / "practice.png")
            page.click("#go")
            # demonstration 1, attempt 1: a run the participant redoes
            page.wait_for_selector("body[data-page=demo]")
            page.evaluate(
                "window.__pad.axes = [-0.5, 0.5, 0, 0]; window.__pad.buttons[0].pressed = true"
            )
            page.wait_for_selector("#redo:not([hidden])")
            page.evaluate("window.__pad.buttons[0].pressed = false")
            page.screenshot(path=shots / "demonstration-redo.png")
            page.click("#redo")
            # attempt 2 (the last one allowed, kept): the gamepad's stick, its A button
            page.evaluate(
                "window.__pad.axes = [0.8, -0.5, 0, 0]; window.__pad.buttons[0].pressed = true"
            )
            page.wait_for_selector("#continue:not([hidden])")
            page.evaluate("window.__pad.buttons[0].pressed = false")
            page.screenshot(path=shots / "demonstration.png")
            page.click("#continue")
            # demonstration 2: a dead-zone deflection (no input), started with the button, kept
            page.wait_for_selector("h2:has-text('run 2 of 3')")
            assert "step 2 of 10" in page.inner_text("#progress")
            page.evaluate("window.__pad.axes = [0.1, 0.05, 0, 0]")
            page.click("#start")
            page.wait_for_selector("#keep:not([hidden])")
            page.click("#keep")
            page.wait_for_selector("#continue:not([hidden])")
            page.click("#continue")
            # demonstration 3: the keyboard (stick at rest), started with Space; the held key
            # ramps the stick to full deflection in 0.6 s before the run starts
            page.wait_for_selector("h2:has-text('run 3 of 3')")
            page.evaluate("window.__pad.axes = [0, 0, 0, 0]")
            page.keyboard.down("ArrowUp")
            page.wait_for_timeout(150)
            ramp = float(page.inner_text("#stickval").split()[2].rstrip(","))
            assert 0.0 < ramp < 1.0, ramp  # part way: the stick ramps, it does not jump
            page.wait_for_timeout(900)
            page.keyboard.press("Space")
            page.wait_for_selector("#keep:not([hidden])")
            page.keyboard.up("ArrowUp")
            page.click("#keep")
            page.wait_for_selector("#continue:not([hidden])")
            page.click("#continue")
            for k, answers in enumerate(LIKERT + LIKERT):
                if k == 3:  # the toy task: one run with the stick, previewed by the server
                    page.wait_for_selector("body[data-page=instructions]")
                    page.click("#begin")
                    page.wait_for_selector("h2:has-text('Toy: run 1 of 1')")
                    page.evaluate("window.__pad.axes = [-0.9, 0, 0, 0]")
                    page.click("#start")
                    page.wait_for_selector("#continue:not([hidden])")
                    page.click("#continue")
                page.wait_for_selector("body[data-page=replay]")
                page.wait_for_selector(f"h2:has-text('({k % 3 + 1} of 3)')")
                if k == 0:
                    page.wait_for_timeout(400)  # let the replay draw
                    page.screenshot(path=shots / "replay.png")
                page.click("#rate")
                page.wait_for_selector("#jspsych-survey-likert-next")
                for q, v in enumerate(answers):
                    page.check(f'input[name="Q{q}"][value="{v}"]')
                if k == 0:
                    page.screenshot(path=shots / "questionnaire.png", full_page=True)
                page.click("#jspsych-survey-likert-next")
                if k == 0:  # real key events: Space and the arrows type here
                    page.locator("#input-0").press_sequentially("left, right (ok)")
                    page.keyboard.press("ArrowLeft")
                else:
                    page.fill("#input-0", f"comment on robot {k}")
                page.click("#jspsych-survey-text-next")
            page.wait_for_selector("body[data-page=done]")
            page.screenshot(path=shots / "done.png")
            # a reload resumes the finished session rather than starting a new one
            page.reload()
            page.wait_for_selector("body[data-page=done]")

            # two scripted participants more: the statistics of a 3-participant study
            for n in range(1, 3):
                with httpx.Client(base_url=server.url, timeout=60) as c:
                    assert run_participant(c, n).final_phase == "done"
            # the experimenter: one-time login link, progress, participant, stats, export
            exp = ctx.new_page()
            exp.goto(server.login_url)
            exp.wait_for_selector("body[data-stats=ready]")
            exp.wait_for_load_state("networkidle")
            exp.screenshot(path=shots / "experimenter.png", full_page=True)
            # the statistics that ran, per scale: both omnibus tests and the post-hoc table
            text = exp.inner_text("#stats")
            assert text.count("n = 3 complete participants") == 5
            assert text.count("RM-ANOVA F(2, 4)") == 5 and text.count("Friedman Q(2)") == 5
            assert text.count("Wilcoxon W") == 5
            assert "flagged: two robots' replays closer than" in exp.inner_text("#progress")
            exp.click("a[data-pid] >> nth=0")
            exp.wait_for_selector("#participant table")
            exp.screenshot(path=shots / "experimenter-participant.png", full_page=True)
            zipped = exp.request.get(server.url + "/api/experimenter/export/study.zip")
            assert zipped.ok
            body = zipped.body()
            assert not errors, errors
            browser.close()
        auth = {"Authorization": f"Bearer {server.token}"}
        pid = httpx.get(server.url + "/api/experimenter/progress", headers=auth).json()
        pid = next(p["participant"] for p in pid["participants"] if p["seq"] == 0)
        data = httpx.get(f"{server.url}/api/experimenter/participants/{pid}", headers=auth).json()
    finally:
        server.stop()
    with zipfile.ZipFile(io.BytesIO(body)) as zf:
        answers = pd.read_csv(zf.open("answers.csv"))
        answers = answers[(answers["seq"] == 0) & (answers["task"] == 0)]
        assert any(n.startswith("demonstrations/") and n.endswith(".npz") for n in zf.namelist())
    got = answers.sort_values(["position", "scale"])
    scales = ["Learned", "Intuitive", "Extrapolated", "Deploy", "Prefer"]
    for k, row in enumerate(LIKERT):
        mine = got[got["position"] == k].set_index("scale")["value"]
        assert [int(mine[s]) for s in scales] == [v + 1 for v in row]  # stored 1..7
    assert set(answers["participant"]) == {pid}
    # the stick (0.8, -0.5): y flipped, radial dead zone 0.15 rescaled, times the bound 0.2;
    # a deflection inside the dead zone sends nothing; the keyboard's up arrow sends (0, 0.2)
    comments = {(c["task"], c["text"]) for c in data["comments"]}
    assert (0, "left, right (ok)") in comments and len(comments) == 6
    d0, d1, d2, toy = data["demonstrations"]
    # demonstration 1 was redone: both attempts are stored, the second one is kept
    first = [a for a in data["attempts"] if a["task"] == 0 and a["idx"] == 0]
    assert [a["used"] for a in first] == [False, True] and d0["attempt"] == 1
    m0 = np.hypot(0.5, 0.5)  # axes (-0.5, 0.5): left and down (the Gamepad API's y grows downwards)
    want0 = np.array([-0.5, -0.5]) * (m0 - 0.15) / 0.85 / m0 * 0.2
    np.testing.assert_allclose(np.asarray(first[0]["inputs"]), np.tile(want0, (20, 1)))
    assert len(data["attempts"]) == 5  # 2 + 1 + 1 Lavaworld attempts, 1 toy; practice: none
    assert toy["task"] == 1 and toy["device"] == "gamepad"
    m1 = (0.9 - 0.15) / 0.85  # the toy's bound is 1: inputs (-m1, 0), states x + tanh(u)
    np.testing.assert_allclose(np.asarray(toy["inputs"]), np.tile([-m1, 0.0], (6, 1)))
    steps = np.diff(np.asarray(toy["states"]), axis=0)
    np.testing.assert_allclose(steps, np.tile([np.tanh(-m1), 0.0], (6, 1)), atol=1e-12)
    m = np.hypot(0.8, 0.5)
    want = np.array([0.8, 0.5]) * (m - 0.15) / 0.85 / m * 0.2
    np.testing.assert_allclose(np.asarray(d0["inputs"]), np.tile(want, (20, 1)), rtol=1e-12)
    np.testing.assert_array_equal(np.asarray(d1["inputs"]), 0.0)
    np.testing.assert_allclose(np.asarray(d2["inputs"]), np.tile([0.0, 0.2], (20, 1)))
    assert [d["device"] for d in (d0, d1, d2)] == ["gamepad", "gamepad", "keyboard"]
