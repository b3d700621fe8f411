"""Demonstration files: round trip, atomic writes, and clear errors for malformed files."""

from __future__ import annotations

import json

import numpy as np
import pytest

import choiceset as cs
from choiceset.tasks import Demonstration, make


def _demos(n=3):
    task = make("lavaworld-v0")
    rng = np.random.default_rng(0)
    out = []
    for ctx in task.sample_contexts(n, rng):
        u = task.human.demonstrate(ctx, 1.0, rng)
        out.append(Demonstration(ctx, u, task.model.rollout(u[None], ctx)[0]))
    return task, out


def test_round_trip(tmp_path):
    task, demos = _demos()
    p = cs.save_demonstrations(
        tmp_path / "d", demos, task_id=task.id, task_params=task.params, info={"participant": 3}
    )
    assert p.name == "d.npz"
    f = cs.load_demonstrations(p)
    assert f.task_id == task.id and len(f) == 3 and f.info == {"participant": 3}
    assert f.task_params == json.loads(json.dumps(task.params))
    for a, b in zip(f.demos, demos, strict=True):
        for name in ("context", "inputs", "states"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    # plain numpy reads it without pickle
    with np.load(p, allow_pickle=False) as z:
        assert z["inputs"].shape == (3, *demos[0].inputs.shape)


def test_never_overwrites_and_errors(tmp_path):
    task, demos = _demos(1)
    p = cs.save_demonstrations(tmp_path / "d.npz", demos, task_id=task.id)
    with pytest.raises(cs.DemonstrationFileError, match="exists"):
        cs.save_demonstrations(p, demos, task_id=task.id)
    cs.save_demonstrations(p, demos * 2, task_id=task.id, overwrite=True)
    assert len(cs.load_demonstrations(p)) == 2
    with pytest.raises(cs.EmptyError):
        cs.save_demonstrations(tmp_path / "e.npz", [], task_id=task.id)
    with pytest.raises(cs.ConfigError, match="JSON"):
        cs.save_demonstrations(tmp_path / "e.npz", demos, task_id=task.id, info={"x": np.nan})
    assert not (tmp_path / "e.npz").exists()


def test_malformed_files(tmp_path):
    with pytest.raises(cs.DemonstrationFileError, match="no such file"):
        cs.load_demonstrations(tmp_path / "none.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(cs.DemonstrationFileError, match="not a demonstration"):
        cs.load_demonstrations(bad)
    np.savez(tmp_path / "k.npz", contexts=np.zeros((1, 2)))
    with pytest.raises(cs.DemonstrationFileError, match="missing key"):
        cs.load_demonstrations(tmp_path / "k.npz")
    meta = json.dumps({"format": "choiceset.demonstrations", "format_version": 1, "task_id": "t"})
    np.savez(
        tmp_path / "s.npz",
        contexts=np.zeros((2, 2)),
        inputs=np.zeros((2, 3, 1)),
        states=np.zeros((2, 3, 1)),
        meta=np.array(meta),
    )
    with pytest.raises(cs.DemonstrationFileError, match="T\\+1"):
        cs.load_demonstrations(tmp_path / "s.npz")
    x = np.zeros((2, 4, 1))
    x[0, 1] = np.nan
    np.savez(
        tmp_path / "n.npz",
        contexts=np.zeros((2, 2)),
        inputs=np.zeros((2, 3, 1)),
        states=x,
        meta=np.array(meta),
    )
    with pytest.raises(cs.DemonstrationFileError, match="NaN"):
        cs.load_demonstrations(tmp_path / "n.npz")
