"""The study kit's arm tasks in-process: the example study, the scene of each arm task
(shapes, finite numbers, the tool path and cup tilt equal to ``task.model.rollout``'s states),
the server's preview and recorded demonstration with their trace. The learned replays (the
robot's own plans) are checked in tests/test_study_arm_browser.py."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from _study_arm import EXAMPLE, TASKS, arm_study
from choiceset import ConfigError
from choiceset.study import load_study, loads_study, register_scene
from choiceset.study._app import StudyServer, create_app
from choiceset.study._arm import arm_scene
from choiceset.study._simulate import act_as_page
from choiceset.tasks import make

with warnings.catch_warnings():  # starlette's note on its httpx-based test client
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient


def page(app, **kw):
    """A client as the study's pages are: same origin (a served host), the CSRF token sent."""
    return act_as_page(TestClient(app, base_url="http://127.0.0.1:8000", **kw))


P, Z = slice(7, 10), slice(10, 13)


@pytest.fixture
def server(request, tmp_path):
    task, demonstrations = request.param  # 2 demonstrations: recording one does not learn
    study = loads_study(arm_study(TASKS[task], demonstrations=demonstrations))
    s = StudyServer(study, tmp_path / "s.sqlite", "tok")
    yield s
    s.close()


def _numbers(obj):
    """Every number in a JSON value."""
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _numbers(v)
    elif isinstance(obj, int | float) and not isinstance(obj, bool):
        yield float(obj)


def test_example_arm_study_checks(capsys):
    from choiceset.cli import main
    from choiceset.study import example_study

    assert Path(example_study("arm")) == EXAMPLE
    with pytest.raises(ConfigError, match="no example study 'lava'"):
        example_study("lava")
    cfg = load_study(EXAMPLE)
    assert tuple(t.id for t in cfg.tasks) == TASKS
    assert [e.name for e in cfg.learners] == ["birl", "noise", "ours"]
    assert all(t.demonstrations == 3 and t.step_ms == 100 for t in cfg.tasks)  # 10 Hz
    with pytest.raises(SystemExit) as e:
        main(
            ["study", "check", str(EXAMPLE), "--participants", "0"]
        )  # validation only (simulating takes minutes)
    assert e.value.code in (0, None) and "ok: 3 task(s)" in capsys.readouterr().out


@pytest.mark.parametrize("server", [(k, 2) for k in range(3)], ids=TASKS, indirect=True)
def test_scene_preview_and_demonstration_follow_the_rollout(server):
    c = page(create_app(server))
    assert c.post("/api/consent", json={"agree": True}).status_code == 200
    task_id = server.config.tasks[0].id
    i, kind = 0, TASKS.index(task_id)
    model = make(task_id).model
    ctx = server.runtime.tasks[i].contexts[0]
    scene = c.get(f"/api/tasks/{i}/scene?demo=0").json()
    # JSON numbers are finite (json.dumps(allow_nan=False) would refuse NaN / inf)
    assert all(math.isfinite(v) for v in _numbers(scene))
    json.dumps(scene, allow_nan=False)
    assert scene["renderer"] == "arm-" and scene["dynamics"] == {"kind": "server"}
    assert scene["input_low"] == [-1.0, -1.0] and scene["input_high"] == [1.0, 1.0]
    assert scene["view"] == ("side" if kind == 2 else "top")
    assert scene["layout"] == {"position": [7, 10], "axis": [10, 13]}
    known = ctx.copy()
    if kind == 1:  # Precision: the participant cannot foresee the injected noise
        known[2:] = 0.0
    rest = np.asarray(model.rollout(np.zeros((1, 20, 2)), known))[0]
    np.testing.assert_array_equal(np.asarray(scene["start"]), rest[0])
    np.testing.assert_array_equal(np.asarray(scene["rest"]["states"]), rest)
    np.testing.assert_array_equal(np.asarray(scene["rest"]["path"]), rest[:, P])
    assert np.asarray(scene["bounds"]).shape == (2, 2)
    (x0, x1), (y0, y1) = scene["bounds"]
    path_xy = rest[:, P][:, scene["plane"]]
    assert np.all((path_xy > [x0, y0]) & (path_xy < [x1, y1]))  # the rest path is in view
    assert np.asarray(scene["goal"]).shape == (3,)
    for o in scene["objects"]:
        pts = np.asarray(o["at"] if "at" in o else o["points"], dtype=float)
        assert pts.shape[-1] == 2 and np.all(np.isfinite(pts))
    assert len(scene["joystick"]["directions"]) == 2
    assert scene["joystick"]["labels"] == (["+y", "+z"] if kind == 2 else ["+x", "+y"])
    # a previewed prefix: the path of the padded prefix's rollout
    rng = np.random.default_rng(kind)
    u = rng.uniform(-1, 1, (20, 2))
    pre = c.post(f"/api/tasks/{i}/preview?demo=0", json={"inputs": u[:7].tolist()}).json()
    full = np.zeros((20, 2))
    full[:7] = u[:7]
    want = np.asarray(model.rollout(full[None], ctx))[0, :8]
    np.testing.assert_array_equal(np.asarray(pre["states"]), want)
    np.testing.assert_array_equal(np.asarray(pre["path"]), want[:, P])
    # the recorded demonstration: states and trace of the full rollout
    res = c.post(
        f"/api/tasks/{i}/demonstrations",
        json={"index": 0, "inputs": u.tolist(), "device": "script"},
    ).json()
    x = np.asarray(model.rollout(u[None], ctx))[0]
    np.testing.assert_array_equal(np.asarray(res["states"]), x)
    np.testing.assert_array_equal(np.asarray(res["path"]), x[:, P])
    if kind == 0:  # the trash tip, 25 cm out along the tool's z axis
        np.testing.assert_allclose(np.asarray(res["tip"]), x[:, P] + 0.25 * x[:, Z], atol=1e-15)
    else:
        assert "tip" not in res
    if kind == 2:  # the cup's tilt: minus the tool's z axis against the world's up
        tilt = np.degrees(np.arccos(np.clip(-x[:, Z][:, 2], -1, 1)))
        np.testing.assert_allclose(np.asarray(res["tilt_deg"]), tilt, atol=1e-12)
        assert res["tilt_deg"][0] < 1e-3 and max(res["tilt_deg"]) > 1.0  # moving tilts it
    else:
        assert "tilt_deg" not in res
    # a retry is answered from the store, with the same trace
    again = c.post(
        f"/api/tasks/{i}/demonstrations",
        json={"index": 0, "inputs": u.tolist(), "device": "script"},
    ).json()
    assert again["path"] == res["path"]


def test_arm_scene_refuses_other_models():
    with pytest.raises(ConfigError, match="arm scene builder"):
        arm_scene(make("lavaworld-v0").model, np.array([0.5, 0.5]))
    with pytest.raises(ConfigError, match="trace must be callable"):
        register_scene("arm-", arm_scene, trace=3)  # type: ignore[arg-type]
