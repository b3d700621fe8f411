"""Learn from recorded robot trajectories: state-only, variable-length demonstrations.

- :class:`Trajectory`, :func:`save_trajectories`, :func:`load_trajectories`: recordings with
  timestamps, states, optional velocities and named channels, units, frame, beta and
  provenance, in an ``.npz`` format (no pickle);
- :func:`resample_time`, :func:`resample_arc_length`, :func:`normalise_time`: explicit time
  normalisation and resampling; :func:`split_by_channel`: one recording into demonstrations;
- :class:`TrajectoryModel`: a :class:`~choiceset.tasks.TaskModel` over waypoint paths, no
  simulator; :class:`Feature` and ready features (generic and the Panda's end effector);
- :class:`LearningTask`, :func:`load_task`: a task to learn from, with no simulated person;
- importers for CSV/Parquet tables, ROS 2 bags, robomimic HDF5 and LeRobot datasets.

See ``docs/recordings.md``.
"""

from ._contract import check_learning_task
from ._features import (
    REDUCTIONS,
    Feature,
    constant,
    distance_to,
    ee_distance,
    ee_height,
    ee_path_length,
    path_length,
    reducer,
    roughness,
    state_value,
    tool_tilt,
)
from ._file import (
    FORMAT,
    FORMAT_VERSION,
    TrajectoryFileError,
    is_trajectory_file,
    load_trajectories,
    save_trajectories,
)
from ._importers import (
    FORMATS,
    TIME_UNITS,
    RecordingImportError,
    read_lerobot,
    read_recordings,
    read_robomimic,
    read_rosbag,
    read_table,
)
from ._model import RESAMPLING, TrajectoryModel
from ._resample import (
    CHANNEL_METHODS,
    arc_length,
    interpolate,
    normalise_time,
    resample_arc_length,
    resample_time,
    split_by_channel,
)
from ._task import FEATURE_KINDS, LearningTask, as_learning_task, load_task, task_from_toml
from ._trajectory import SPACES, Trajectory

__all__ = [
    "CHANNEL_METHODS",
    "FEATURE_KINDS",
    "FORMAT",
    "FORMATS",
    "FORMAT_VERSION",
    "REDUCTIONS",
    "RESAMPLING",
    "SPACES",
    "TIME_UNITS",
    "Feature",
    "LearningTask",
    "RecordingImportError",
    "Trajectory",
    "TrajectoryFileError",
    "TrajectoryModel",
    "arc_length",
    "as_learning_task",
    "check_learning_task",
    "constant",
    "distance_to",
    "ee_distance",
    "ee_height",
    "ee_path_length",
    "interpolate",
    "is_trajectory_file",
    "load_task",
    "load_trajectories",
    "normalise_time",
    "path_length",
    "read_lerobot",
    "read_recordings",
    "read_robomimic",
    "read_rosbag",
    "read_table",
    "reducer",
    "resample_arc_length",
    "resample_time",
    "roughness",
    "save_trajectories",
    "split_by_channel",
    "state_value",
    "task_from_toml",
    "tool_tilt",
]
