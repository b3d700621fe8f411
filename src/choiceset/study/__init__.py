"""The study kit: run the paper's user study with real participants in a browser.

``choiceset study serve STUDY.toml`` starts a FastAPI server over one SQLite file per study:
consent, teleoperated demonstrations (gamepad or keyboard), the learners' learned behaviours
replayed in a counterbalanced order, a jsPsych Likert questionnaire, and experimenter pages
with progress, exports and statistics. Needs the ``study`` extra
(``pip install 'choiceset[study]'``); see ``docs/study.md``.
"""

from ._assign import assigned_order, permutation_table
from ._config import (
    DEFAULT_LABELS,
    DEFAULT_SCALES,
    LearnerEntry,
    Scale,
    StudyConfig,
    StudyTask,
    load_study,
    loads_study,
)
from ._runtime import SCENES, StudyRuntime, register_scene

__all__ = [
    "DEFAULT_LABELS",
    "DEFAULT_SCALES",
    "SCENES",
    "LearnerEntry",
    "Scale",
    "StudyConfig",
    "StudyRuntime",
    "StudyTask",
    "analyse",
    "assigned_order",
    "create_app",
    "example_study",
    "export_study",
    "load_study",
    "loads_study",
    "permutation_table",
    "register_scene",
]


def example_study() -> str:
    """Path of the shipped example study (Lavaworld, BIRL / Noise / Ours)."""
    from pathlib import Path

    return str(Path(__file__).parent / "examples" / "lavaworld.toml")


def __getattr__(name: str):  # the server, statistics and exports import the study extra lazily
    if name == "create_app":
        from ._app import create_app

        return create_app
    if name == "analyse":
        from ._stats import analyse

        return analyse
    if name == "export_study":
        from ._export import export_study

        return export_study
    raise AttributeError(f"module 'choiceset.study' has no attribute {name!r}")
