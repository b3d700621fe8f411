"""``choiceset import FORMAT PATH... --out DIR``: recordings -> trajectory files.

Formats: ``csv``, ``parquet``, ``table`` (CSV or Parquet by suffix), ``rosbag`` (ROS 2,
sensor_msgs/JointState, extra ``ros``), ``robomimic`` (HDF5, extra ``hdf5``), ``lerobot``
(a LeRobot-style dataset folder). Each input writes ``DIR/<name>.npz`` in the
``choiceset.trajectories`` format; a malformed input prints one line and exits 2.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from .._errors import ConfigError

_PATHS = typer.Argument(..., metavar="PATH...", help="Files (or dataset folders) to import.")


def _split(value: str | None) -> list[str] | None:
    if value is None:
        return None
    return [v.strip() for v in value.split(",") if v.strip()]


def import_recordings(
    fmt: str = typer.Argument(
        ..., metavar="FORMAT", help="csv, parquet, table, rosbag, robomimic or lerobot."
    ),
    paths: list[str] = _PATHS,
    out: str = typer.Option(..., "--out", "-o", help="Folder for the trajectory files."),
    time: str = typer.Option("time", "--time", help="Tables: the time column."),
    time_unit: str = typer.Option("s", "--time-unit", help="Tables: s, ms, us or ns."),
    states: str | None = typer.Option(
        None, "--states", help="Tables: state columns, comma-separated (default: the rest)."
    ),
    velocities: str | None = typer.Option(
        None, "--velocities", help="Tables: velocity columns, comma-separated."
    ),
    channels: str | None = typer.Option(
        None, "--channels", help="Tables, robomimic: extra channels, comma-separated."
    ),
    demo: str | None = typer.Option(
        None, "--demo", help="Tables: a demonstration-id column (one trajectory per id)."
    ),
    topic: str | None = typer.Option(None, "--topic", help="rosbag: the JointState topic."),
    joints: str | None = typer.Option(None, "--joints", help="rosbag: joints, in order."),
    key: str | None = typer.Option(
        None, "--key", help="robomimic, lerobot: the state observation key."
    ),
    rate: float = typer.Option(20.0, "--rate", help="robomimic: recording rate in Hz."),
    units: str = typer.Option("rad", "--units", help="Units of the states."),
    frame: str = typer.Option("", "--frame", help="Frame of the states (or the robot's name)."),
    rationality: float | None = typer.Option(
        None, "--rationality", "-b", help="The demonstrators' beta, when known."
    ),
    split_on: str | None = typer.Option(
        None,
        "--split-on",
        help="A channel (e.g. a button): one demonstration per run of samples where it is on.",
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing output files."),
) -> None:
    """Import recordings (CSV/Parquet, ROS 2 bags, robomimic HDF5, LeRobot) as trajectories."""
    from ..trajectories import FORMATS, read_recordings, save_trajectories, split_by_channel

    if fmt not in FORMATS:
        raise ConfigError(f"unknown format {fmt!r}; known: {', '.join(FORMATS)}")
    opts: dict[str, Any]
    if fmt in ("csv", "parquet", "table"):
        opts = {
            "time": time,
            "time_unit": time_unit,
            "states": _split(states),
            "velocities": _split(velocities),
            "channels": _split(channels) or (),
            "demo": demo,
            "units": units,
            "frame": frame,
        }
    elif fmt == "rosbag":
        opts = {"topic": topic, "joints": _split(joints), "frame": frame}
    elif fmt == "robomimic":
        opts = {"rate": rate, "channels": _split(channels) or ()}
        if key:
            opts["key"] = key
    else:
        opts = {"units": units, "frame": frame}
        if key:
            opts["key"] = key
    folder = Path(out)
    total = 0
    for src in paths:
        trajs = read_recordings(fmt, src, **opts, rationality=rationality)
        if split_on:
            trajs = [seg for t in trajs for seg in split_by_channel(t, split_on)]
        name = Path(src.rstrip("/")).name
        target = folder / (Path(name).stem if Path(name).suffix else name)
        written = save_trajectories(
            target, trajs, info={"imported_from": str(src), "format": fmt}, overwrite=overwrite
        )
        total += len(trajs)
        lengths = sorted({len(t) for t in trajs})
        span = f"{lengths[0]}" if len(lengths) == 1 else f"{lengths[0]}-{lengths[-1]}"
        typer.echo(
            f"{src}: {len(trajs)} trajectory(ies), {span} samples, {trajs[0].state_dim} states "
            f"-> {written}"
        )
    typer.echo(f"imported {total} trajectory(ies) into {folder}")


def check_task(
    spec: str = typer.Argument(..., metavar="TASK", help="A task file (.toml) or module:factory."),
) -> None:
    """Check a learning-only task (a model, no simulated person) against the contract."""
    from ..trajectories import check_learning_task, load_task

    task = load_task(spec)
    for line in check_learning_task(task.model):
        typer.echo(line)
    typer.echo(f"{task.id}: the learning-only contract holds")
