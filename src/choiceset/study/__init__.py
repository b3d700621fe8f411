"""The study kit: run the paper's user study with real participants in a browser.

``choiceset study serve STUDY.toml`` (or a shipped study's short name: ``lavaworld``, ``arm``)
starts a FastAPI server over one SQLite file per study: consent, instructions, a practice run,
teleoperated demonstrations with redos (gamepad or keyboard), the learners' learned behaviours
replayed in a counterbalanced order (the arm in 3-D) and checked for robots that look the
same, a jsPsych Likert questionnaire, and experimenter pages with progress, flags, exports and
statistics. ``choiceset study check`` runs simulated participants through a study's learning,
``study new`` writes a study file to edit, ``study analyse`` runs the statistics on any
ratings table. Needs the ``study`` extra
(``pip install 'choiceset[study]'``); see ``docs/study.md``.
"""

import os

from . import _arm  # noqa: F401  (registers the arm tasks' scene, "arm-")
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
    "resolve_study",
]


def example_study(name: str = "lavaworld") -> str:
    """Path of a shipped example study: ``"lavaworld"`` (Lavaworld, BIRL / Noise / Ours) or
    ``"arm"`` (the three Franka Panda arm tasks, the same learners; extra ``bullet``)."""
    from pathlib import Path

    from .._errors import ConfigError

    examples = Path(__file__).parent / "examples"
    known = sorted(p.stem for p in examples.glob("*.toml"))
    if name not in known:
        raise ConfigError(f"no example study {name!r} (shipped: {', '.join(known)})")
    return str(examples / f"{name}.toml")


def resolve_study(study: str | os.PathLike[str]) -> str:
    """A study file's path: ``study`` itself when it is a file, else the shipped study of that
    short name (``"lavaworld"``, ``"arm"``, or ``"examples/arm.toml"`` as the docs once
    wrote it); a :class:`ConfigError` names both when neither exists."""
    from pathlib import Path

    from .._errors import ConfigError

    p = Path(study)
    if p.is_file():
        return str(p)
    examples = Path(__file__).parent / "examples"
    known = sorted(q.stem for q in examples.glob("*.toml"))
    if (
        p.suffix in ("", ".toml")
        and p.stem in known
        and (len(p.parts) == 1 or p.parent.name == "examples")
    ):
        return str(examples / f"{p.stem}.toml")
    raise ConfigError(
        f"study {str(study)!r}: no such file and no shipped study of that name "
        f"(shipped: {', '.join(known)})"
    )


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
