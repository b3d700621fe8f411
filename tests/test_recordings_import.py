"""Importers: each round-trips fixtures written with the format's own library, and each kind
of malformed file gets one clear error naming the file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from choiceset.trajectories import (
    RecordingImportError,
    read_lerobot,
    read_recordings,
    read_robomimic,
    read_rosbag,
    read_table,
)

JOINTS = [f"panda_joint{i}" for i in range(1, 8)]


def _motion(n: int, rate: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    q = 0.3 * np.sin(t[:, None] * (1 + np.arange(7))) + rng.normal(0, 1e-3, (n, 7))
    return t, q, np.gradient(q, t, axis=0)


# -- CSV / Parquet -----------------------------------------------------------------------------


def test_tables_round_trip_one_file_per_demo_and_a_demo_column(tmp_path):
    import pandas as pd

    t, q, v = _motion(150, 100.0)
    df = pd.DataFrame(q, columns=JOINTS)
    df.insert(0, "time", t)
    df["gripper"] = (t > 0.5).astype(float)
    df.to_csv(tmp_path / "d.csv", index=False)
    (tr,) = read_table(tmp_path / "d.csv", channels=["gripper"])
    assert tr.state_names == tuple(JOINTS) and len(tr) == 150
    np.testing.assert_allclose(tr.states, q)
    np.testing.assert_array_equal(tr.channels["gripper"], df["gripper"].to_numpy())
    assert tr.info["source"] == str(tmp_path / "d.csv")
    # two demonstrations in one Parquet file, time in ms, velocity columns
    t2, q2, _ = _motion(80, 10.0, seed=1)
    rows = pd.concat(
        [
            pd.DataFrame({"demo": "a", "t_ms": t * 1e3, **dict(zip(JOINTS, q.T, strict=True))}),
            pd.DataFrame({"demo": "b", "t_ms": t2 * 1e3, **dict(zip(JOINTS, q2.T, strict=True))}),
        ]
    )
    for j in range(7):
        rows[f"v{j}"] = np.concatenate([v[:, j], np.zeros(80)])
    rows.to_parquet(tmp_path / "d.parquet")
    vel = [f"v{j}" for j in range(7)]
    a, b = read_table(
        tmp_path / "d.parquet", time="t_ms", time_unit="ms", demo="demo", states=JOINTS,
        velocities=vel,
    )  # fmt: skip
    np.testing.assert_allclose(a.time, t)
    np.testing.assert_allclose(b.states, q2)
    np.testing.assert_allclose(a.velocities, v)
    assert (a.info["demo"], b.info["demo"]) == ("a", "b") and len(b) == 80
    assert read_recordings("table", tmp_path / "d.csv")[0].state_dim == 8  # gripper as a state


def test_malformed_tables(tmp_path):
    import pandas as pd

    t, q, _ = _motion(10, 100.0)
    good = pd.DataFrame(q, columns=JOINTS)
    good.insert(0, "time", t)
    (tmp_path / "empty.csv").write_text("time,a\n")
    (tmp_path / "junk.parquet").write_bytes(b"PAR1 not really")
    back = good.copy()
    back.loc[5, "time"] = 0.0
    back.to_csv(tmp_path / "back.csv", index=False)
    nan = good.copy()
    nan.loc[3, "panda_joint2"] = np.nan
    nan.to_csv(tmp_path / "nan.csv", index=False)
    text = good.copy()
    text["panda_joint3"] = "x"
    text.to_csv(tmp_path / "text.csv", index=False)
    good.to_csv(tmp_path / "good.csv", index=False)
    cases = [
        (tmp_path / "missing.csv", {}, "no such file"),
        (tmp_path / "empty.csv", {}, "no rows"),
        (tmp_path / "junk.parquet", {}, "not a readable table"),
        (tmp_path / "back.csv", {}, "strictly increasing"),
        (tmp_path / "nan.csv", {}, "NaN"),
        (tmp_path / "text.csv", {}, "'panda_joint3' is not numeric"),
        (tmp_path / "good.csv", {"time": "t"}, "missing column"),
        (tmp_path / "good.csv", {"velocities": ["panda_joint1"]}, "velocity columns"),
        (tmp_path / "good.csv", {"time_unit": "h"}, "time_unit"),
    ]
    for path, kw, msg in cases:
        with pytest.raises(RecordingImportError, match=msg) as err:
            read_table(path, **kw)
        assert str(path) in str(err.value) or msg == "time_unit"


# -- ROS 2 bags --------------------------------------------------------------------------------


def _write_bag(path, t, q, v, names=JOINTS, topic="/joint_states", extra_topic=None):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    js = ts.types["sensor_msgs/msg/JointState"]
    header = ts.types["std_msgs/msg/Header"]
    stamp = ts.types["builtin_interfaces/msg/Time"]
    with Writer(path, version=8) as w:
        conns = [w.add_connection(topic, js.__msgtype__, typestore=ts)]
        if extra_topic:
            conns.append(w.add_connection(extra_topic, js.__msgtype__, typestore=ts))
        for ti, qi, vi in zip(t, q, v, strict=True):
            ns = 1_700_000_000_000_000_000 + round(ti * 1e9)
            msg = js(
                header=header(stamp=stamp(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=""),
                name=list(names),
                position=np.ascontiguousarray(qi, dtype=np.float64),
                velocity=np.ascontiguousarray(vi, dtype=np.float64),
                effort=np.zeros(0),
            )
            for c in conns:
                w.write(c, ns, ts.serialize_cdr(msg, js.__msgtype__))


def test_rosbag_round_trip(tmp_path):
    pytest.importorskip("rosbags", reason="the ROS 2 importer needs the ros extra")
    t, q, v = _motion(120, 100.0)
    # the bag lists the joints in another order than the robot's
    perm = [6, 0, 5, 1, 4, 2, 3]
    _write_bag(tmp_path / "bag", t, q[:, perm], v[:, perm], names=[JOINTS[i] for i in perm])
    (tr,) = read_rosbag(tmp_path / "bag", joints=JOINTS)
    assert tr.state_names == tuple(JOINTS) and len(tr) == 120
    np.testing.assert_allclose(tr.time, t, atol=1e-9)
    np.testing.assert_allclose(tr.states, q)
    np.testing.assert_allclose(tr.velocities, v)
    assert tr.info["topic"] == "/joint_states"
    (own,) = read_rosbag(tmp_path / "bag")  # the messages' own order
    assert own.state_names == tuple(JOINTS[i] for i in perm)


def test_malformed_rosbags(tmp_path):
    pytest.importorskip("rosbags", reason="the ROS 2 importer needs the ros extra")
    t, q, v = _motion(5, 100.0)
    _write_bag(tmp_path / "two", t, q, v, extra_topic="/other")
    _write_bag(tmp_path / "one", t[:1], q[:1], v[:1])
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "metadata.yaml").write_text("not: [a bag")
    cases = [
        (tmp_path / "missing", {}, "no such bag"),
        (tmp_path / "junk", {}, "not a readable ROS 2 bag"),
        (tmp_path / "two", {}, "several JointState topics"),
        (tmp_path / "two", {"topic": "/nope"}, "no topic '/nope'"),
        (tmp_path / "two", {"topic": "/other", "joints": ["elbow"]}, "elbow"),
        (tmp_path / "one", {}, "need at least 2"),
    ]
    for path, kw, msg in cases:
        with pytest.raises(RecordingImportError, match=msg) as err:
            read_rosbag(path, **kw)
        assert str(path) in str(err.value)


# -- robomimic HDF5 ----------------------------------------------------------------------------


def test_robomimic_round_trip(tmp_path):
    h5py = pytest.importorskip("h5py", reason="the robomimic importer needs the hdf5 extra")
    motions = [_motion(n, 20.0, seed=n) for n in (40, 25, 31)]
    with h5py.File(tmp_path / "demo.hdf5", "w") as f:
        data = f.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": "Lift"})
        for i in (10, 2, 0):  # numeric order, not lexical
            t, q, v = motions[[10, 2, 0].index(i)]
            g = data.create_group(f"demo_{i}")
            g.create_dataset("obs/robot0_joint_pos", data=q)
            g.create_dataset("obs/robot0_joint_vel", data=v)
            g.create_dataset("obs/robot0_gripper_qpos", data=np.zeros((len(t), 2)))
            g.create_dataset("actions", data=np.zeros((len(t), 7)))
    trajs = read_robomimic(tmp_path / "demo.hdf5", channels=["robot0_gripper_qpos"])
    assert [t.info["demo"] for t in trajs] == ["demo_0", "demo_2", "demo_10"]
    np.testing.assert_allclose(trajs[2].states, motions[0][1])
    np.testing.assert_allclose(trajs[2].velocities, motions[0][2])
    np.testing.assert_allclose(trajs[0].time, np.arange(31) / 20.0)
    assert set(trajs[0].channels) == {"robot0_gripper_qpos.0", "robot0_gripper_qpos.1"}


def test_malformed_robomimic(tmp_path):
    h5py = pytest.importorskip("h5py", reason="the robomimic importer needs the hdf5 extra")
    (tmp_path / "junk.hdf5").write_bytes(b"nope")
    with h5py.File(tmp_path / "nodata.hdf5", "w") as f:
        f.create_group("other")
    with h5py.File(tmp_path / "nodemos.hdf5", "w") as f:
        f.create_group("data/mask")
    with h5py.File(tmp_path / "nokey.hdf5", "w") as f:
        f.create_dataset("data/demo_0/obs/eef_pos", data=np.zeros((4, 3)))
    cases = [
        ("missing.hdf5", {}, "no such file"),
        ("junk.hdf5", {}, "not an HDF5 file"),
        ("nodata.hdf5", {}, "no group 'data'"),
        ("nodemos.hdf5", {}, "no demo_N groups"),
        ("nokey.hdf5", {}, "no obs/robot0_joint_pos"),
        ("nokey.hdf5", {"key": "eef_pos", "rate": 0.0}, "rate"),
    ]
    for name, kw, msg in cases:
        with pytest.raises(RecordingImportError, match=msg):
            read_robomimic(tmp_path / name, **kw)


# -- LeRobot-style datasets --------------------------------------------------------------------


def _write_lerobot(root, episodes, fps=30, names=JOINTS):
    import pyarrow as pa
    import pyarrow.parquet as pq

    (root / "meta").mkdir(parents=True)
    info = {
        "codebase_version": "v2.1",
        "fps": fps,
        "robot_type": "panda",
        "features": {"observation.state": {"dtype": "float32", "shape": [7], "names": names}},
    }
    (root / "meta" / "info.json").write_text(json.dumps(info))
    (root / "data" / "chunk-000").mkdir(parents=True)
    index = 0
    for e, q in enumerate(episodes):
        n = len(q)
        table = pa.table(
            {
                "observation.state": pa.array(q.tolist(), type=pa.list_(pa.float32())),
                "action": pa.array(np.zeros((n, 7)).tolist(), type=pa.list_(pa.float32())),
                "timestamp": pa.array(np.arange(n) / fps, type=pa.float32()),
                "frame_index": pa.array(np.arange(n)),
                "episode_index": pa.array(np.full(n, e)),
                "index": pa.array(index + np.arange(n)),
                "task_index": pa.array(np.zeros(n, dtype=np.int64)),
            }
        )
        index += n
        pq.write_table(table, root / "data" / "chunk-000" / f"episode_{e:06d}.parquet")


def test_lerobot_round_trip(tmp_path):
    eps = [_motion(n, 30.0, seed=n)[1] for n in (45, 60)]
    _write_lerobot(tmp_path / "ds", eps)
    trajs = read_lerobot(tmp_path / "ds")
    assert [len(t) for t in trajs] == [45, 60] and trajs[0].state_names == tuple(JOINTS)
    np.testing.assert_allclose(trajs[1].states, eps[1], atol=1e-6)  # float32 on disk
    np.testing.assert_allclose(trajs[0].time, np.arange(45) / 30.0, atol=1e-6)
    assert trajs[0].frame == "panda" and trajs[1].info["episode"] == 1
    (only,) = read_lerobot(tmp_path / "ds", episodes=[1])
    assert len(only) == 60


def test_malformed_lerobot(tmp_path):
    (tmp_path / "empty").mkdir()
    _write_lerobot(tmp_path / "ds", [np.zeros((5, 7))])
    (tmp_path / "bad" / "meta").mkdir(parents=True)
    (tmp_path / "bad" / "meta" / "info.json").write_text("{")
    cases = [
        (tmp_path / "empty", {}, "no meta/info.json"),
        (tmp_path / "bad", {}, "not JSON"),
        (tmp_path / "ds", {"episodes": [4]}, "no episode 4"),
        (tmp_path / "ds", {"key": "observation.joints"}, "missing column"),
        (tmp_path / "ds", {}, "strictly increasing|at least"),
    ]
    # a dataset whose episode is a single repeated timestamp: the Trajectory check names it
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = tmp_path / "ds" / "data" / "chunk-000" / "episode_000000.parquet"
    tab = pq.read_table(p)
    pq.write_table(tab.set_column(2, "timestamp", [np.zeros(5, dtype=np.float32)]), p)
    ragged = tmp_path / "ragged"
    _write_lerobot(ragged, [np.zeros((4, 7))])
    f = ragged / "data" / "chunk-000" / "episode_000000.parquet"
    tab = pq.read_table(f)
    lists = pa.array([[0.0] * 7, [0.0] * 6, [0.0] * 7, [0.0] * 7], type=pa.list_(pa.float32()))
    pq.write_table(tab.set_column(0, "observation.state", lists), f)
    cases.append((ragged, {}, "equal-length lists"))
    for path, kw, msg in cases:
        with pytest.raises(RecordingImportError, match=msg) as err:
            read_lerobot(path, **kw)
        assert str(path) in str(err.value)
    with pytest.raises(RecordingImportError, match="unknown format"):
        read_recordings("bvh", tmp_path)
