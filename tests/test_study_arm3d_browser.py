"""The arm's 3-D view in Chromium: three.js and urdf-loader (from npm, bundled into the kit's
vendor folder) draw PyBullet's Panda URDF and meshes, served by the kit, posed by the states'
joint angles. One Coupling participant: instructions, a demonstration with the stick, learning
and the first replay, with screenshots (``$CHOICESET_STUDY_SCREENSHOTS``: docs/figures/study).
The URDF's forward kinematics in the browser must put the tool where the server's path says
(the task's own kinematics), so the view shows the joint path the task computes."""

from __future__ import annotations

import os
from pathlib import Path

import httpx
import numpy as np

from _study_arm import arm_study, consented_page
from _study_server import start_server

# software WebGL (SwiftShader) in headless Chromium; no GPU is needed
ARGS_3D = [
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _spread(page) -> float:
    """Standard deviation of the scene canvas' grey levels (a blank canvas gives 0)."""
    return page.evaluate(
        """() => { const c = document.getElementById('scene');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let s = 0, s2 = 0, n = 0;
        for (let i = 0; i < d.length; i += 16) { const g = (d[i] + d[i + 1] + d[i + 2]) / 3;
          s += g; s2 += g * g; n += 1; }
        return Math.sqrt(Math.max(0, s2 / n - (s / n) ** 2)); }"""
    )


def test_arm_3d_view_in_chromium(tmp_path):
    shots = Path(os.environ.get("CHOICESET_STUDY_SCREENSHOTS") or tmp_path / "shots")
    shots.mkdir(parents=True, exist_ok=True)
    study = tmp_path / "arm.toml"
    study.write_text(arm_study("arm-coupling-v0", view="3d"))
    server = start_server(study, tmp_path / "study.sqlite")
    try:
        robot = httpx.get(server.url + "/robot/franka_panda/panda.urdf")
        assert robot.status_code == 200 and "panda_joint7" in robot.text
        for bad in ("../../../etc/passwd", "LICENSE.txt", "nope.obj"):
            assert httpx.get(server.url + "/robot/franka_panda/" + bad).status_code == 404
        # software WebGL draws the 100k-triangle arm slowly on a loaded machine: the run's
        # 20 previewed steps may take a minute here (a GPU draws them at the 10 Hz pace)
        with consented_page(server.url, ARGS_3D, 180000) as (page, errors):
            # a function, not an expression string: Playwright polls an expression with eval,
            # which the study page's Content-Security-Policy forbids (a slow load polls)
            page.wait_for_function("() => !!(window.Arm3D && window.Arm3D.status.loaded)")
            status = page.evaluate("window.Arm3D.status")
            assert status["error"] is None and status["meshes"] >= 10, status
            page.wait_for_timeout(500)
            assert _spread(page) > 10.0  # a rendered scene, not a blank canvas
            page.screenshot(path=shots / "arm-coupling-3d-instructions.png")
            page.click("#begin")
            page.wait_for_selector("body[data-page=demo]")
            page.evaluate(
                "window.__pad.axes = [0.5, -0.3, 0, 0]; window.__pad.buttons[0].pressed = true"
            )
            page.wait_for_selector("#continue:not([hidden])")
            page.evaluate("window.__pad.buttons[0].pressed = false")
            page.screenshot(path=shots / "arm-coupling-3d-demonstration.png")
            print(f"3-D frame: {page.evaluate('window.Arm3D.status.draw_ms'):.0f} ms")
            pid = page.evaluate("fetch('/api/state').then((r) => r.json())")["participant"]
            page.click("#continue")
            page.wait_for_selector("body[data-page=replay]")
            page.wait_for_selector("#rate:not([disabled])")
            page.screenshot(path=shots / "arm-coupling-3d-replay.png")
            auth = {"Authorization": f"Bearer {server.token}"}
            data = httpx.get(
                f"{server.url}/api/experimenter/participants/{pid}", headers=auth
            ).json()
            # the browser's URDF puts the tool where the task's kinematics does, every step
            (demo,) = data["demonstrations"]
            states = np.asarray(demo["states"])
            got = np.asarray(
                page.evaluate(
                    "(qs) => qs.map((q) => window.Arm3D.toolPosition(q))",
                    states[:, :7].tolist(),
                )
            )
            np.testing.assert_allclose(got, states[:, 7:10], atol=1e-6)
            assert not errors, errors
    finally:
        server.stop()
