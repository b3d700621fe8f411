"""Recorded trajectories: validation, the npz format, resampling and time normalisation."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import choiceset as cs
from choiceset.trajectories import (
    Trajectory,
    TrajectoryFileError,
    arc_length,
    is_trajectory_file,
    load_trajectories,
    normalise_time,
    resample_arc_length,
    resample_time,
    save_trajectories,
)


def _circle(rate: float, duration: float = 2.0, d: int = 2) -> Trajectory:
    """A quarter circle traced at an uneven speed, sampled at ``rate`` Hz."""
    t = np.arange(0.0, duration + 1e-12, 1.0 / rate)
    phase = 0.5 * np.pi * (t / duration) ** 2
    x = np.stack([np.cos(phase), np.sin(phase)], axis=1)[:, :d]
    v = np.gradient(x, t, axis=0)
    grip = (t > 1.0).astype(float)
    return Trajectory(
        t, x, v, {"gripper": grip}, ("a", "b")[:d], "task", "m", "world", 2.0, {"who": "P1"}
    )


def test_trajectory_validates_with_clear_errors():
    t = np.linspace(0, 1, 5)
    x = np.zeros((5, 3))
    tr = Trajectory(t, x)
    assert tr.state_names == ("x0", "x1", "x2") and tr.rate == pytest.approx(4.0)
    assert not tr.states.flags.writeable
    bad = [
        (dict(time=t[:4], states=x), "rows"),
        (dict(time=t[[0, 2, 1, 3, 4]], states=x), "strictly increasing"),
        (dict(time=t, states=x.copy() * np.nan), "NaN"),
        (dict(time=t[:1], states=x[:1]), "at least 2"),
        (dict(time=t, states=x, velocities=np.zeros((5, 2))), "velocities"),
        (dict(time=t, states=x, channels={"g": np.zeros(4)}), "channel 'g'"),
        (dict(time=t, states=x, channels={"a b": np.zeros(5)}), "plain identifier"),
        (dict(time=t, states=x, space="polar"), "space"),
        (dict(time=t, states=x, rationality=-1.0), "rationality"),
        (dict(time=t, states=x, state_names=("a", "a", "b")), "distinct"),
        (dict(time=t, states=np.array([["a"] * 3] * 5)), "numeric"),
    ]
    for kw, msg in bad:
        with pytest.raises(cs.ChoiceSetError, match=msg):
            Trajectory(**kw)


def test_file_round_trip_variable_lengths(tmp_path):
    trajs = [_circle(100.0), _circle(10.0, 3.0)]
    p = save_trajectories(tmp_path / "rec", trajs, info={"study": "s1"})
    assert p.name == "rec.npz" and is_trajectory_file(p)
    back = load_trajectories(p)
    assert [len(t) for t in back] == [len(t) for t in trajs]
    for a, b in zip(back, trajs, strict=True):
        np.testing.assert_array_equal(a.time, b.time)
        np.testing.assert_array_equal(a.states, b.states)
        np.testing.assert_array_equal(a.velocities, b.velocities)
        np.testing.assert_array_equal(a.channels["gripper"], b.channels["gripper"])
        assert (a.space, a.units, a.frame, a.rationality) == ("task", "m", "world", 2.0)
        assert a.state_names == ("a", "b") and dict(a.info) == {"who": "P1"}
    with np.load(p, allow_pickle=False) as z:  # plain NumPy reads it, no pickle
        assert json.loads(str(z["meta"][()]))["file_info"] == {"study": "s1"}
        assert z["offsets"].tolist() == [0, 201, 232]
    with pytest.raises(TrajectoryFileError, match="exists"):
        save_trajectories(p, trajs)
    save_trajectories(p, trajs[:1], overwrite=True)
    assert len(load_trajectories(p)) == 1


def test_saving_refuses_mixed_recordings(tmp_path):
    a = _circle(100.0)
    with pytest.raises(cs.EmptyError):
        save_trajectories(tmp_path / "x", [])
    with pytest.raises(cs.ShapeError, match="units"):
        save_trajectories(tmp_path / "x", [a, a.replace(units="rad")])
    with pytest.raises(cs.ShapeError, match="channels"):
        save_trajectories(tmp_path / "x", [a, a.replace(channels={})])
    with pytest.raises(cs.ConfigError, match="JSON"):
        save_trajectories(tmp_path / "x", [a], info={"bad": float("nan")})


def _rewrite(src, dst, **changes):
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            arrays.pop(k)
        else:
            arrays[k] = v
    np.savez(dst, **arrays)
    return dst


def test_malformed_files_get_one_clear_error_each(tmp_path):
    good = save_trajectories(tmp_path / "good", [_circle(100.0), _circle(10.0)])
    meta = json.loads(str(np.load(good)["meta"][()]))
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    cases = {
        "no such file": tmp_path / "missing.npz",
        "not a trajectory": junk,
        "missing key\\(s\\) offsets": _rewrite(good, tmp_path / "a.npz", offsets=None),
        "offsets must start": _rewrite(good, tmp_path / "b.npz", offsets=np.array([0, 5, 9])),
        "meta.format": _rewrite(good, tmp_path / "c.npz", meta=np.array('{"format": "x"}')),
        "not JSON": _rewrite(good, tmp_path / "d.npz", meta=np.array("{")),
        "format_version": _rewrite(
            good, tmp_path / "e.npz", meta=np.array(json.dumps({**meta, "format_version": 9}))
        ),
        "channel/gripper is missing": _rewrite(
            good, tmp_path / "f.npz", **{"channel/gripper": None}
        ),
        "NaN": _rewrite(
            good, tmp_path / "g.npz", states=np.full_like(np.load(good)["states"], np.nan)
        ),
        "meta.rationality": _rewrite(
            good, tmp_path / "h.npz", meta=np.array(json.dumps({**meta, "rationality": [1]}))
        ),
    }
    for msg, path in cases.items():
        with pytest.raises(TrajectoryFileError, match=msg) as err:
            load_trajectories(path)
        assert str(path) in str(err.value)


def test_resample_time_is_rate_invariant_and_exact_on_linear_motion():
    fast, slow = _circle(100.0), _circle(10.0)
    a, b = resample_time(fast, 11), resample_time(slow, 11)
    np.testing.assert_allclose(a.time, np.linspace(0, 2, 11))
    np.testing.assert_array_equal(a.time, b.time)
    np.testing.assert_allclose(a.states, b.states, atol=0.02)  # the 10 Hz interpolation error
    # a motion linear in time is reproduced exactly at any rate
    t = np.linspace(0.0, 3.0, 301)
    lin = Trajectory(t, np.stack([2 * t, -t + 1], axis=1))
    r = resample_time(lin, 7)
    np.testing.assert_allclose(r.states, np.stack([2 * r.time, -r.time + 1], axis=1), atol=1e-12)
    # endpoints kept, channels held (a flag stays a flag), provenance recorded
    assert np.array_equal(a.states[[0, -1]], fast.states[[0, -1]])
    assert set(np.unique(a.channels["gripper"])) <= {0.0, 1.0}
    assert a.info["resampled"] == {"method": "time", "waypoints": 11} and a.info["who"] == "P1"
    lin_ch = resample_time(fast, 11, channels="linear")
    assert lin_ch.channels["gripper"].shape == (11,)
    with pytest.raises(cs.ConfigError, match="waypoints"):
        resample_time(fast, 1)
    with pytest.raises(cs.ConfigError, match="channels"):
        resample_time(fast, 5, channels="cubic")


def test_resample_arc_length_ignores_timing():
    base = _circle(100.0)
    # the same path with a pause in the middle and played at another speed
    t = base.time
    x = base.states
    paused = Trajectory(
        np.concatenate([t[:100], t[100] + np.arange(50) * 0.01, t[100:] + 0.5 + 1e-3]) * 1.7,
        np.concatenate([x[:100], np.repeat(x[100:101], 50, axis=0), x[100:]]),
    )
    a, b = resample_arc_length(base, 9), resample_arc_length(paused, 9)
    np.testing.assert_allclose(a.states, b.states, atol=1e-6)
    s = arc_length(a.states)
    np.testing.assert_allclose(np.diff(s), np.diff(s)[0], rtol=1e-3)  # equal spacing
    assert np.all(np.diff(b.time) > 0)
    still = Trajectory([0.0, 1.0], [[1.0, 1.0], [1.0, 1.0]])
    with pytest.raises(cs.ConfigError, match="does not move"):
        resample_arc_length(still, 5)


def test_normalise_time():
    tr = _circle(100.0)
    n = normalise_time(tr)
    assert n.time[0] == 0.0 and n.time[-1] == 1.0
    np.testing.assert_allclose(n.velocities, tr.velocities * 2.0)
    np.testing.assert_array_equal(n.states, tr.states)
    assert n.info["time_normalised"] == {"duration_s": 2.0}


@pytest.mark.parametrize("module", ["choiceset.trajectories", "choiceset.robots.panda"])
def test_public_names_resolve(module):
    import importlib

    mod = importlib.import_module(module)
    assert [n for n in mod.__all__ if not hasattr(mod, n)] == []
    assert cs.Trajectory is Trajectory and cs.load_trajectories is load_trajectories


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(3, 60),
    waypoints=st.integers(2, 30),
    seed=st.integers(0, 2**31 - 1),
)
def test_resampling_properties(n, waypoints, seed):
    """Any timing: interpolation equals np.interp per column, motion linear in time is kept
    exactly, arc-length waypoints are evenly spaced along the path and timing-invariant."""
    from choiceset.trajectories import interpolate

    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.01, 0.2, n))
    x = np.cumsum(rng.normal(size=(n, 3)), axis=0)
    q = rng.uniform(t[0], t[-1], 17)
    ref = np.stack([np.interp(q, t, x[:, j]) for j in range(3)], axis=1)
    np.testing.assert_allclose(interpolate(t, x, q), ref, atol=1e-9)
    a, b = rng.normal(size=3), rng.normal(size=3)
    lin = resample_time(Trajectory(t, a + t[:, None] * b), waypoints)
    np.testing.assert_allclose(lin.states, a + lin.time[:, None] * b, atol=1e-9)
    tr = Trajectory(t, x)
    r = resample_arc_length(tr, waypoints)
    steps = np.diff(arc_length(r.states))
    total = arc_length(x)[-1]
    assert np.all(steps <= total / (waypoints - 1) + 1e-9)  # chords never exceed the arc
    np.testing.assert_allclose(r.states[[0, -1]], x[[0, -1]])
    retimed = Trajectory(np.cumsum(rng.uniform(0.01, 0.2, n)), x)  # same path, new clock
    np.testing.assert_allclose(resample_arc_length(retimed, waypoints).states, r.states, atol=1e-9)


def test_split_by_channel():
    from choiceset.trajectories import split_by_channel

    t = np.arange(12) * 0.1
    button = np.array([0, 1, 1, 1, 0, 0, 1, 0, 1, 1, 1, 1], dtype=float)
    tr = Trajectory(t, np.arange(24.0).reshape(12, 2), channels={"button": button},
                    info={"source": "session.csv"})  # fmt: skip
    a, b = split_by_channel(tr, "button")  # the single-sample run is dropped
    np.testing.assert_array_equal(a.time, t[1:4])
    np.testing.assert_array_equal(b.states, tr.states[8:12])
    assert b.info["segment"] == 1 and b.info["source"] == "session.csv [segment 1]"
    assert len(split_by_channel(tr, "button", min_samples=4)) == 1
    with pytest.raises(cs.ConfigError, match="no channel 'grip'"):
        split_by_channel(tr, "grip")
    with pytest.raises(cs.ConfigError, match=r"session\.csv: channel 'button' is never above"):
        split_by_channel(tr, "button", threshold=2.0)
