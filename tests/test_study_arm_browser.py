"""The arm tasks' pages in a real headless browser (Debian's ``chromium`` through Playwright,
as in tests/test_study_browser.py): per arm task one participant steers the arm with a mocked
gamepad at the task's 10 Hz, the page previews every step through the server and draws the
tool path; the stored inputs are the stick mapping and the stored states
``task.model.rollout``'s. For Coupling the first learned behaviour is then replayed (the
robot's own plans). Screenshots go to ``$CHOICESET_STUDY_SCREENSHOTS``
(``make study-screenshots``: docs/figures/study) or a temp dir."""

from __future__ import annotations

import os
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from _study_arm import TASKS, arm_study, consented_page
from _study_server import start_server
from choiceset.tasks import make, robot_model
from test_study_browser import ARGS

AXES = (0.5, -0.3)  # the stick: right and up (the Gamepad API's y grows downwards)


def _mapped() -> np.ndarray:
    """The input of the stick at AXES: y flipped, the radial dead zone 0.15 cut and the rest
    rescaled to the unit disc, times the interface's bound 1."""
    m = np.hypot(*AXES)
    return np.array([AXES[0], -AXES[1]]) * (m - 0.15) / 0.85 / m


# Coupling (the paper's motivating task) goes on to its learned behaviours; the other two stop
# after their first demonstration (of two, so that no learning starts).
@pytest.mark.parametrize(("task_id", "replay"), [(t, t == TASKS[2]) for t in TASKS])
def test_arm_demonstration_in_chromium(tmp_path, task_id, replay):
    shots = Path(os.environ.get("CHOICESET_STUDY_SCREENSHOTS") or tmp_path / "shots")
    shots.mkdir(parents=True, exist_ok=True)
    name = task_id.removesuffix("-v0")
    study = tmp_path / "arm.toml"
    study.write_text(arm_study(task_id, demonstrations=1 if replay else 2))
    server = start_server(study, tmp_path / "study.sqlite")
    try:
        with consented_page(server.url, ARGS, 20000) as (page, errors):
            page.click("#begin")
            page.wait_for_selector("body[data-page=demo]")
            scene = page.context.request.get(server.url + "/api/tasks/0/scene?demo=0").json()
            assert page.evaluate("(s) => Renderers.get(s) === Renderers.registry['arm-']", scene)
            page.evaluate(
                f"window.__pad.axes = [{AXES[0]}, {AXES[1]}, 0, 0];"
                "window.__pad.buttons[0].pressed = true"
            )
            page.wait_for_selector("#continue:not([hidden])")
            page.evaluate("window.__pad.buttons[0].pressed = false")
            page.screenshot(path=shots / f"{name}-demonstration.png")
            # the tool's last position is drawn (the agent's disc) where the scene's frame puts
            # the server's path: the canvas pixel there has the path's colour (#1f77b4)
            (x0, x1), (y0, y1) = scene["bounds"]
            w = page.evaluate("document.getElementById('scene').width")
            s = min(w / (x1 - x0), w / (y1 - y0))
            pid = page.evaluate("fetch('/api/state').then((r) => r.json())")["participant"]
            # a same-origin POST, as the page sends it: with the CSRF token of an answer
            last = page.evaluate(
                "fetch('/api/state').then((a) => fetch('/api/tasks/0/preview?demo=0', "
                "{ method: 'POST', headers: { 'Content-Type': 'application/json', "
                "'X-CSRF-Token': a.headers.get('X-CSRF-Token') }, body: JSON.stringify({ inputs: "
                f"Array(20).fill({_mapped().tolist()}) }}) }})).then((r) => r.json())"
            )["path"][-1]
            p = [last[k] for k in scene["plane"]]
            # 5 px right of the centre: on the hand's disc (7 px), beside the trash (4 px)
            u, v = int((p[0] - x0) * s) + 5, int(w - (p[1] - y0) * s)
            rgba = page.evaluate(
                f"Array.from(document.getElementById('scene').getContext('2d')"
                f".getImageData({u}, {v}, 1, 1).data)"
            )
            assert rgba[:3] == [31, 119, 180], (u, v, rgba)
            if replay:
                page.click("#continue")
                page.wait_for_selector("body[data-page=replay]")
                page.wait_for_selector("#rate:not([disabled])")
                page.screenshot(path=shots / f"{name}-replay.png")
                # the first robot is shown while the others learn: wait for all to be stored
                for _ in range(600):
                    done = page.evaluate("fetch('/api/tasks/0/learned').then((r) => r.json())")
                    if done["status"] != "running":
                        break
                    time.sleep(0.2)
                assert done["status"] == "done" and len(done["behaviours"]) == 3, done
            assert not errors, errors
        auth = {"Authorization": f"Bearer {server.token}"}
        data = httpx.get(f"{server.url}/api/experimenter/participants/{pid}", headers=auth).json()
    finally:
        server.stop()
    (demo,) = data["demonstrations"]
    assert demo["device"] == "gamepad"
    u = np.asarray(demo["inputs"])
    np.testing.assert_allclose(u, np.tile(_mapped(), (20, 1)), rtol=1e-12)
    model = make(task_id).model
    x = np.asarray(model.rollout(u[None], np.asarray(demo["context"])))[0]
    np.testing.assert_array_equal(np.asarray(demo["states"]), x)
    if not replay:
        assert data["learned"] == []
        return
    # the learned behaviours replay the robot's own plans for the posterior-mean weights
    # (three inputs: across, up and the roll rate), rolled out by the robot's model
    robot = robot_model(model)
    assert len(data["learned"]) == 3
    for row in data["learned"]:
        (rp,) = row["replays"]
        plan = np.asarray(robot.plan(np.asarray(row["weights"]), np.asarray(rp["context"])))
        assert plan.shape == (20, 3)
        np.testing.assert_array_equal(np.asarray(rp["inputs"]), plan)
        xr = np.asarray(robot.rollout(plan[None], np.asarray(rp["context"])))[0]
        np.testing.assert_array_equal(np.asarray(rp["states"]), xr)
