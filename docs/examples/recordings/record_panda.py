"""Record joint-state CSV files of a Franka Panda at 100 Hz, as a teleoperation study would.

A scripted operator drives the tool with a Cartesian velocity stick through the damped
pseudo-inverse of the arm's Jacobian (the resolved-rate control of real teleoperation stacks),
from the home pose towards a cup's target, keeping the cup upright as well as they can. They are
imperfect: each recording has its own duration, the operator's hand wobbles (smooth noise on the
stick), stops a little short of the target, and the joint encoders add noise. Every recording is
one CSV file: ``time`` (s), ``panda_joint1`` .. ``panda_joint7`` (rad) and ``gripper`` (1 =
closed on the cup); with ``--bags`` also one ROS 2 bag per recording (``sensor_msgs/JointState``
on ``/joint_states``, written with the ``rosbags`` package, extra ``ros``).

    python docs/examples/recordings/record_panda.py recordings/ --demos 6 --rate 100 --bags bags/
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from choiceset.robots import panda

#: Where the operator carries the cup (base frame, m).
TARGET = np.array([0.45, 0.30, 0.25])


def simulate(
    n: int = 6, rate: float = 100.0, seed: int = 0, noise: float = 2e-4
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` recordings ``(time (T_i,), joints (T_i, 7))`` at ``rate`` Hz."""
    rng = np.random.default_rng(seed)
    lo, hi = panda.joint_limits()
    dt = 1.0 / rate
    durations = rng.uniform(2.0, 3.5, n)
    steps = np.round(durations * rate).astype(int)
    q = np.tile(panda.HOME, (n, 1))
    p0 = panda.forward_kinematics(q)[0]
    goal = (
        TARGET
        + rng.normal(0.0, 0.01, (n, 3))
        - np.array([0.0, 0.03, 0.0]) * rng.uniform(0.5, 1.5, (n, 1))
    )  # stops a little short
    wobble = np.zeros((n, 3))
    path = [q.copy()]
    for k in range(int(steps.max())):  # the controller runs in time; the demos are batched
        s = np.minimum((k + 1) * dt / durations, 1.0)[:, None]
        s_prev = np.minimum(k * dt / durations, 1.0)[:, None]
        ease = lambda v: v * v * (3 - 2 * v)  # noqa: E731 (smooth start and stop)
        ref, ref_prev = p0 + ease(s) * (goal - p0), p0 + ease(s_prev) * (goal - p0)
        pos, rot = panda.forward_kinematics(q)
        wobble = 0.97 * wobble + 0.03 * rng.normal(0.0, 0.25, (n, 3))
        v = (ref - ref_prev) / dt + 4.0 * (ref_prev - pos) + wobble * (s < 1.0)
        w = 3.0 * np.cross(rot[:, :, 2], [0.0, 0.0, -1.0])  # keep the cup upright
        qd = panda.damped_pinv_step(panda.jacobian(q), np.concatenate([v, w], axis=1), 0.05)
        q = np.clip(q + dt * qd, lo, hi)
        path.append(q.copy())
    joints = np.stack(path, axis=1)  # (n, T_max + 1, 7)
    out = []
    for i in range(n):
        x = joints[i, : steps[i] + 1] + rng.normal(0.0, noise, (steps[i] + 1, 7))
        out.append((np.arange(steps[i] + 1) * dt, np.clip(x, lo, hi)))
    return out


def write_csv(folder: str | Path, n: int = 6, rate: float = 100.0, seed: int = 0) -> list[Path]:
    """Write ``demo_01.csv`` .. into ``folder``; returns the paths."""
    import pandas as pd

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, (t, x) in enumerate(simulate(n, rate, seed), start=1):
        df = pd.DataFrame(x, columns=list(panda.JOINT_NAMES))
        df.insert(0, "time", t)
        df["gripper"] = 1.0
        paths.append(folder / f"demo_{i:02d}.csv")
        df.to_csv(paths[-1], index=False, float_format="%.6f")
    return paths


def write_bags(folder: str | Path, n: int = 6, rate: float = 100.0, seed: int = 0) -> list[Path]:
    """The same recordings as ROS 2 bags ``folder/demo_01`` ..; returns the bag folders."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    js = ts.types["sensor_msgs/msg/JointState"]
    header, stamp = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, (t, x) in enumerate(simulate(n, rate, seed), start=1):
        paths.append(folder / f"demo_{i:02d}")
        v = np.gradient(x, t, axis=0)
        with Writer(paths[-1], version=8) as w:
            conn = w.add_connection("/joint_states", js.__msgtype__, typestore=ts)
            for ti, qi, vi in zip(t, x, v, strict=True):
                ns = 1_700_000_000_000_000_000 + round(ti * 1e9)
                msg = js(
                    header=header(stamp=stamp(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=""),
                    name=list(panda.JOINT_NAMES),
                    position=np.ascontiguousarray(qi),
                    velocity=np.ascontiguousarray(vi),
                    effort=np.zeros(0),
                )
                w.write(conn, ns, ts.serialize_cdr(msg, js.__msgtype__))
    return paths


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder")
    ap.add_argument("--demos", type=int, default=6)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bags", help="also write ROS 2 bags into this folder")
    a = ap.parse_args()
    for p in write_csv(a.folder, a.demos, a.rate, a.seed):
        print(p)
    if a.bags:
        for p in write_bags(a.bags, a.demos, a.rate, a.seed):
            print(p)
