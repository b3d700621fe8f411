"""Importers of the formats robot labs record in (private).

Each returns a list of :class:`~choiceset.trajectories.Trajectory` with ``info["source"]``
naming the file (and the demonstration inside it); every problem with a file is one
:class:`RecordingImportError` naming the file and what is wrong.

- :func:`read_table`: CSV or Parquet tables (pandas/pyarrow, always installed), one file per
  demonstration or a demo-id column;
- :func:`read_rosbag`: ROS 2 bags, ``sensor_msgs/msg/JointState`` topics, through the
  pure-Python ``rosbags`` package (extra ``ros``);
- :func:`read_robomimic`: robomimic-style HDF5 (``data/demo_N/obs/KEY``) through ``h5py``
  (extra ``hdf5``);
- :func:`read_lerobot`: LeRobot-style datasets (``meta/info.json`` and Parquet episodes).
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import ChoiceSetError
from ._trajectory import Trajectory

#: Units ``read_table`` accepts for its time column, in seconds.
TIME_UNITS: dict[str, float] = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}


class RecordingImportError(ChoiceSetError):
    """A recording cannot be imported; the message names the file and the problem."""


def _need(module: str, extra: str) -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise RecordingImportError(
            f"this importer needs {module!r}: install it with  pip install 'choiceset[{extra}]'"
        ) from None


def _traj(src: str, **kw: Any) -> Trajectory:
    try:
        return Trajectory(**kw)
    except ChoiceSetError as exc:
        raise RecordingImportError(f"{src}: {exc}") from None


def _names(value: str | Sequence[str] | None) -> list[str] | None:
    if value is None:
        return None
    if isinstance(value, str):
        return [v for v in (s.strip() for s in value.split(",")) if v]
    return [str(v) for v in value]


# -- CSV / Parquet tables ----------------------------------------------------------------------


def _read_frame(p: Path) -> Any:
    import pandas as pd

    from .._safeio import regular_file

    regular_file(p, "table file", RecordingImportError)  # a FIFO or device would block
    try:
        if p.suffix.lower() in (".parquet", ".pq"):
            return pd.read_parquet(p)
        _unique_header(p)
        return pd.read_csv(p)
    except RecordingImportError:
        raise
    except Exception as exc:  # pandas/pyarrow raise many types for a malformed file
        raise RecordingImportError(
            f"{p}: not a readable table ({type(exc).__name__}: {exc})"
        ) from None


#: Most columns a CSV table may have (a recording has a few dozen channels at most).
MAX_COLUMNS = 10_000


def _unique_header(p: Path) -> None:
    """Refuse a CSV whose header repeats a column name (pandas would rename the copies) or
    has more than :data:`MAX_COLUMNS` columns."""
    import csv
    from collections import Counter

    with p.open(newline="", encoding="utf-8", errors="replace") as fh:
        header = next(csv.reader(fh), [])
    if len(header) > MAX_COLUMNS:
        raise RecordingImportError(
            f"{p}: {len(header)} columns, more than the {MAX_COLUMNS} a table may have"
        )
    dups = sorted(c for c, n in Counter(header).items() if n > 1)
    if dups:
        raise RecordingImportError(f"{p}: repeated column name(s) {', '.join(dups[:5])}")


def read_table(
    path: str | os.PathLike[str],
    *,
    time: str = "time",
    states: str | Sequence[str] | None = None,
    velocities: str | Sequence[str] | None = None,
    channels: str | Sequence[str] = (),
    demo: str | None = None,
    time_unit: str = "s",
    units: str = "rad",
    frame: str = "",
    space: str = "joint",
    rationality: float | None = None,
) -> list[Trajectory]:
    """Trajectories from a CSV (``.csv``) or Parquet (``.parquet``) table.

    Args:
        time: the time column (``time_unit``: ``s``, ``ms``, ``us`` or ``ns``).
        states: the state columns, in order (default: every column that is not time, demo,
            a velocity or a channel).
        velocities: velocity columns, one per state (optional).
        channels: extra columns kept as named channels (gripper, buttons).
        demo: a column with a demonstration id: one trajectory per id, in order of first
            appearance; without it the file is one demonstration.
    """
    p = Path(path)
    df = _read_frame(p)
    if len(df) == 0:
        raise RecordingImportError(f"{p}: the table has no rows")
    if time_unit not in TIME_UNITS:
        raise RecordingImportError(f"time_unit must be one of {', '.join(TIME_UNITS)}")
    chans = _names(channels) or []
    vel = _names(velocities)
    used = {time, *(chans), *(vel or []), *([demo] if demo else [])}
    cols = [str(c) for c in df.columns]
    st = _names(states)
    if st is None:
        st = [c for c in cols if c not in used]  # every other column (non-numeric: an error)
    need = [time, *st, *(vel or []), *chans, *([demo] if demo else [])]
    have = set(cols)
    missing = [c for c in need if c not in have]
    if missing:
        raise RecordingImportError(
            f"{p}: missing column(s) {', '.join(missing)} (columns: {', '.join(cols)})"
        )
    if not st:
        raise RecordingImportError(f"{p}: no state columns")
    if vel is not None and len(vel) != len(st):
        raise RecordingImportError(f"{p}: {len(vel)} velocity columns for {len(st)} states")
    for c in [time, *st, *(vel or []), *chans]:
        if df[c].dtype.kind not in "fiub":
            raise RecordingImportError(f"{p}: column {c!r} is not numeric ({df[c].dtype})")
    groups: list[tuple[Any, Any]]
    if demo:
        ids = df[demo].to_numpy()
        _, first = np.unique(ids, return_index=True)
        order = ids[np.sort(first)]
        groups = [(i, df[ids == i]) for i in order]
    else:
        groups = [(None, df)]
    out = []
    for gid, g in groups:
        src = f"{p}" if gid is None else f"{p} [{demo}={gid}]"
        info: dict[str, Any] = {"source": src, "format": "table", "file": str(p)}
        if gid is not None:
            info["demo"] = gid.item() if hasattr(gid, "item") else gid
        out.append(
            _traj(
                src,
                time=g[time].to_numpy(np.float64) * TIME_UNITS[time_unit],
                states=g[st].to_numpy(np.float64),
                velocities=None if vel is None else g[vel].to_numpy(np.float64),
                channels={c: g[c].to_numpy(np.float64) for c in chans},
                state_names=tuple(st),
                space=space,
                units=units,
                frame=frame,
                rationality=rationality,
                info=info,
            )
        )
    return out


# -- ROS 2 bags --------------------------------------------------------------------------------

_JOINT_STATE = "sensor_msgs/msg/JointState"


def read_rosbag(
    path: str | os.PathLike[str],
    *,
    topic: str | None = None,
    joints: str | Sequence[str] | None = None,
    frame: str = "",
    rationality: float | None = None,
) -> list[Trajectory]:
    """One trajectory from the ``sensor_msgs/msg/JointState`` messages of a ROS 2 bag (a bag
    folder or its ``.db3`` / ``.mcap`` file), through ``rosbags`` (extra ``ros``).

    ``topic`` picks the topic (default: the only JointState topic); ``joints`` the joints and
    their order (default: the names of the first message). Time is the header stamp (the
    bag's receive time when stamps are zero); velocities are kept when every message has them.
    """
    _need("rosbags", "ros")
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    p = Path(path)
    if not p.exists():
        raise RecordingImportError(f"{p}: no such bag")
    bag = p.parent if p.is_file() and p.suffix in (".db3", ".mcap") else p
    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # rosbags raises its own error types for malformed bags
        raise RecordingImportError(f"{p}: not a readable ROS 2 bag ({exc})") from None
    try:
        conns = [c for c in reader.connections if c.msgtype == _JOINT_STATE]
        if topic is not None:
            conns = [c for c in conns if c.topic == topic]
        topics = sorted({c.topic for c in conns})
        if not topics:
            have = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections}))
            what = f"topic {topic!r} of type {_JOINT_STATE}" if topic else _JOINT_STATE
            raise RecordingImportError(f"{p}: no {what} messages (topics: {have or 'none'})")
        if len(topics) > 1:
            raise RecordingImportError(
                f"{p}: several JointState topics ({', '.join(topics)}); choose one with topic="
            )
        stamps: list[int] = []
        pos: list[np.ndarray] = []
        vel: list[np.ndarray | None] = []
        names_seen: list[str] | None = None
        order: list[str] = _names(joints) or []
        for conn, t_bag, raw in reader.messages(connections=conns):
            try:
                msg: Any = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:
                raise RecordingImportError(f"{p}: a message cannot be decoded ({exc})") from None
            names = [str(n) for n in msg.name]
            if names_seen is None:
                names_seen = names
                order = order or names
                missing = [j for j in order if j not in names]
                if missing:
                    raise RecordingImportError(
                        f"{p}: joint(s) {', '.join(missing)} not in the messages "
                        f"({', '.join(names)})"
                    )
            idx = {n: i for i, n in enumerate(names)}
            if any(j not in idx for j in order):
                raise RecordingImportError(f"{p}: a message at {t_bag} ns lacks some joints")
            sel = [idx[j] for j in order]
            q = np.asarray(msg.position, dtype=np.float64)
            if q.shape[0] != len(names):
                raise RecordingImportError(
                    f"{p}: a message has {q.shape[0]} positions for {len(names)} joint names"
                )
            pos.append(q[sel])
            v = np.asarray(msg.velocity, dtype=np.float64)
            vel.append(v[sel] if v.shape[0] == len(names) else None)
            st = msg.header.stamp
            ns = int(st.sec) * 1_000_000_000 + int(st.nanosec)
            stamps.append(ns if ns > 0 else int(t_bag))
    finally:
        reader.close()
    if len(pos) < 2:
        raise RecordingImportError(f"{p}: {len(pos)} JointState message(s); need at least 2")
    t = (np.asarray(stamps, dtype=np.int64) - stamps[0]) * 1e-9
    v_ok = [v for v in vel if v is not None]
    v_all = np.stack(v_ok) if len(v_ok) == len(vel) else None
    return [
        _traj(
            str(p),
            time=t,
            states=np.stack(pos),
            velocities=v_all,
            state_names=tuple(order),
            space="joint",
            units="rad",
            frame=frame,
            rationality=rationality,
            info={
                "source": str(p),
                "format": "rosbag",
                "topic": topics[0],
                "start_ns": int(stamps[0]),
            },
        )
    ]


# -- robomimic HDF5 ----------------------------------------------------------------------------

_DEMO = re.compile(r"^demo_(\d+)$")


def read_robomimic(
    path: str | os.PathLike[str],
    *,
    key: str = "robot0_joint_pos",
    velocity_key: str | None = "robot0_joint_vel",
    channels: str | Sequence[str] = (),
    rate: float = 20.0,
    rationality: float | None = None,
) -> list[Trajectory]:
    """Trajectories from a robomimic-style HDF5 file (``data/demo_N/obs/KEY``, one group per
    demonstration, in numeric order), through ``h5py`` (extra ``hdf5``).

    ``key`` is the state observation (joint positions by default); ``velocity_key`` is used
    when present; ``channels`` names further observations (a 2-D one becomes ``NAME.0``,
    ``NAME.1``, ...). robomimic stores no timestamps: ``rate`` (Hz, 20 by default) gives them.
    """
    h5py = _need("h5py", "hdf5")
    p = Path(path)
    if not p.is_file():
        raise RecordingImportError(f"{p}: no such file")
    if not (np.isfinite(rate) and rate > 0):
        raise RecordingImportError(f"rate must be a positive number of Hz, got {rate!r}")
    chans = _names(channels) or []
    try:
        fh = h5py.File(p, "r")
    except OSError as exc:
        raise RecordingImportError(f"{p}: not an HDF5 file ({exc})") from None
    out = []
    with fh:
        if "data" not in fh or not isinstance(fh["data"], h5py.Group):
            raise RecordingImportError(f"{p}: no group 'data' (not a robomimic-style file)")
        demos = sorted((int(m.group(1)), name) for name in fh["data"] if (m := _DEMO.match(name)))
        if not demos:
            raise RecordingImportError(f"{p}: 'data' holds no demo_N groups")
        for _, name in demos:
            g = fh["data"][name]
            src = f"{p} [{name}]"
            obs = g.get("obs")
            if obs is None or key not in obs:
                raise RecordingImportError(f"{src}: no obs/{key}")
            x = np.asarray(obs[key], dtype=np.float64)
            if x.ndim != 2:
                raise RecordingImportError(f"{src}: obs/{key} must be (T, d), got {x.shape}")
            v = None
            if velocity_key and velocity_key in obs:
                v = np.asarray(obs[velocity_key], dtype=np.float64)
            ch: dict[str, np.ndarray] = {}
            for c in chans:
                if c not in obs:
                    raise RecordingImportError(f"{src}: no obs/{c}")
                a = np.asarray(obs[c], dtype=np.float64)
                if a.ndim == 1:
                    ch[c] = a
                elif a.ndim == 2:
                    ch.update({f"{c}.{j}": a[:, j] for j in range(a.shape[1])})
                else:
                    raise RecordingImportError(f"{src}: obs/{c} must be 1-D or 2-D")
            out.append(
                _traj(
                    src,
                    time=np.arange(x.shape[0]) / float(rate),
                    states=x,
                    velocities=v,
                    channels=ch,
                    state_names=tuple(f"{key}.{j}" for j in range(x.shape[1])),
                    rationality=rationality,
                    info={"source": src, "format": "robomimic", "demo": name, "rate_hz": rate},
                )
            )
    return out


# -- LeRobot-style datasets --------------------------------------------------------------------


def _lerobot_names(info: Mapping[str, Any], key: str, d: int) -> tuple[str, ...]:
    feat = info.get("features", {}).get(key, {})
    names = feat.get("names") if isinstance(feat, Mapping) else None
    if isinstance(names, Mapping):  # {"motors": [...]} in some versions
        names = next(iter(names.values()), None)
    if isinstance(names, list) and len(names) == d and all(isinstance(n, str) for n in names):
        return tuple(names)
    return tuple(f"{key}.{j}" for j in range(d))


def _column(f: Path, tab: Any, name: str, ndim: int) -> np.ndarray:
    """Column ``name`` of a pyarrow table as float64: ``(n,)`` numbers, or ``(n, d)`` from a
    column of equal-length lists (without a Python loop over rows)."""
    import pyarrow as pa

    col = tab.column(name).combine_chunks()
    try:
        if ndim == 1:
            return np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64)
        if pa.types.is_fixed_size_list(col.type):
            d = int(col.type.list_size)
        elif pa.types.is_list(col.type) or pa.types.is_large_list(col.type):
            lens = np.diff(col.offsets.to_numpy())
            if lens.size and np.any(lens != lens[0]):
                raise ValueError("lists of different lengths")
            d = int(lens[0]) if lens.size else 0
        else:
            raise ValueError(f"type {col.type}")
        if col.null_count:
            raise ValueError("missing rows")
        values = np.asarray(col.flatten().to_numpy(zero_copy_only=False), dtype=np.float64)
        return values.reshape(len(col), d)
    except (ValueError, TypeError, pa.ArrowException) as exc:
        kind = "numbers" if ndim == 1 else "equal-length lists of numbers"
        raise RecordingImportError(f"{f}: column {name!r} must hold {kind} ({exc})") from None


def read_lerobot(
    root: str | os.PathLike[str],
    *,
    key: str = "observation.state",
    velocity_key: str | None = None,
    episodes: Sequence[int] | None = None,
    units: str = "rad",
    frame: str = "",
    rationality: float | None = None,
) -> list[Trajectory]:
    """Trajectories from a LeRobot-style dataset folder: ``meta/info.json`` (``fps``,
    ``features``) and Parquet files under ``data/`` with ``episode_index``, ``timestamp`` and
    the state column ``key`` (a list of floats per row). One trajectory per episode, in
    episode order (``episodes`` picks some)."""
    import pyarrow.parquet as pq

    r = Path(root)
    meta = r / "meta" / "info.json"
    if not meta.is_file():
        raise RecordingImportError(f"{r}: no meta/info.json (not a LeRobot-style dataset)")
    try:
        info = json.loads(meta.read_text(encoding="utf-8"))
    except (OSError, UnicodeError, ValueError) as exc:
        raise RecordingImportError(f"{meta}: not JSON ({exc})") from None
    if not isinstance(info, dict):
        raise RecordingImportError(f"{meta}: must hold a JSON object")
    files = sorted((r / "data").rglob("*.parquet"))
    if not files:
        raise RecordingImportError(f"{r}: no Parquet files under data/")
    cols = ["episode_index", "timestamp", key, *([velocity_key] if velocity_key else [])]
    parts = []
    for f in files:
        try:
            tab = pq.read_table(f)
        except Exception as exc:  # pyarrow raises several types for malformed files
            raise RecordingImportError(f"{f}: not a Parquet file ({exc})") from None
        missing = [c for c in cols if c not in tab.column_names]
        if missing:
            raise RecordingImportError(
                f"{f}: missing column(s) {', '.join(missing)} (columns: "
                f"{', '.join(tab.column_names)})"
            )
        parts.append(
            (
                f,
                {
                    "episode_index": _column(f, tab, "episode_index", 1).astype(np.int64),
                    "timestamp": _column(f, tab, "timestamp", 1),
                    key: _column(f, tab, key, 2),
                    **({velocity_key: _column(f, tab, velocity_key, 2)} if velocity_key else {}),
                },
            )
        )
    out = []
    by_ep: dict[int, list[tuple[dict[str, np.ndarray], np.ndarray]]] = {}
    for _, d in parts:
        ep = d["episode_index"]
        for e in np.unique(ep):
            by_ep.setdefault(int(e), []).append((d, ep == e))
    wanted = sorted(by_ep) if episodes is None else [int(e) for e in episodes]
    for e in wanted:
        if e not in by_ep:
            raise RecordingImportError(f"{r}: no episode {e} (episodes: {sorted(by_ep)})")
        src = f"{r} [episode {e}]"
        t_parts = [d["timestamp"][rows] for d, rows in by_ep[e]]
        x_parts = [d[key][rows] for d, rows in by_ep[e]]
        v_parts = [d[velocity_key][rows] for d, rows in by_ep[e]] if velocity_key else []
        if len({x.shape[1] for x in x_parts}) != 1:
            raise RecordingImportError(f"{src}: {key} has different widths in different files")
        t = np.concatenate(t_parts)
        x = np.concatenate(x_parts)
        order = np.argsort(t, kind="stable")
        out.append(
            _traj(
                src,
                time=t[order],
                states=x[order],
                velocities=np.concatenate(v_parts)[order] if velocity_key else None,
                state_names=_lerobot_names(info, key, x.shape[1]),
                units=units,
                frame=frame or str(info.get("robot_type", "")),
                rationality=rationality,
                info={"source": src, "format": "lerobot", "episode": e, "fps": info.get("fps")},
            )
        )
    return out


#: The formats of ``choiceset import`` and :func:`read_recordings`.
FORMATS: tuple[str, ...] = ("csv", "parquet", "table", "rosbag", "robomimic", "lerobot")


def read_recordings(fmt: str, path: str | os.PathLike[str], **options: Any) -> list[Trajectory]:
    """:func:`read_table` (``csv``, ``parquet``, ``table``), :func:`read_rosbag`,
    :func:`read_robomimic` or :func:`read_lerobot` by format name."""
    readers = {
        "csv": read_table,
        "parquet": read_table,
        "table": read_table,
        "rosbag": read_rosbag,
        "robomimic": read_robomimic,
        "lerobot": read_lerobot,
    }
    if fmt not in readers:
        raise RecordingImportError(f"unknown format {fmt!r}; known: {', '.join(FORMATS)}")
    try:
        return readers[fmt](path, **options)  # type: ignore[operator]
    except TypeError as exc:
        raise RecordingImportError(f"format {fmt}: bad option ({exc})") from None
