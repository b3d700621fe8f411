"""Study files: a TOML description of a browser study, validated like experiment specs (private).

A study names its tasks (registered task ids with parameters, demonstrations per task and the
contexts they are recorded in), the learners whose learned behaviour participants rate, and the
Likert questionnaire. Every key is checked; an error names the file and the key::

    study.toml: tasks[0].demonstrations: must be an integer in [1, 20], got 0
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import ChoiceSetError, ConfigError
from .._validation import MAX_RATIONALITY

__all__ = [
    "DEFAULT_LABELS",
    "DEFAULT_SCALES",
    "LearnerEntry",
    "ReplayPolicy",
    "Scale",
    "StudyConfig",
    "StudyTask",
    "load_study",
    "loads_study",
]

MAX_STUDY_BYTES = 1 << 20
#: The longest run a participant can record (the server takes at most this many input rows).
MAX_HORIZON = 5000

#: The paper's five scales (Sec. V-B); the item wording is ours (the paper gives only the names).
DEFAULT_SCALES: tuple[tuple[str, str], ...] = (
    ("Learned", "I am confident the robot learned what I wanted it to do."),
    ("Intuitive", "The robot's behaviour was intuitive."),
    ("Extrapolated", "The robot did what I really wanted, beyond what I managed to show it."),
    ("Deploy", "I would trust this robot to do the task on its own."),
    ("Prefer", "I would use this robot's learning method again."),
)

#: The 7 points of the Likert scale (stored as 1..7; jsPsych answers 0..6).
DEFAULT_LABELS: tuple[str, ...] = (
    "Strongly disagree",
    "Disagree",
    "Somewhat disagree",
    "Neutral",
    "Somewhat agree",
    "Agree",
    "Strongly agree",
)

DEFAULT_CONSENT = (
    "You are invited to take part in a research study on how robots learn from people. "
    "You will steer a simulated robot with a gamepad or the keyboard a few times, then watch "
    "what the robot learned and answer a short questionnaire. "
    "We record your inputs and your answers under a random identifier, never your name. "
    "You may stop at any time."
)


@dataclass(frozen=True)
class Scale:
    """One Likert item: its scale name (a column of the results) and the statement shown."""

    name: str
    prompt: str


@dataclass(frozen=True)
class LearnerEntry:
    """A learner participants rate: its registered name and the label experimenters see."""

    name: str
    label: str


@dataclass(frozen=True)
class StudyTask:
    """One task of the study.

    Attributes:
        id: registered task id (``"lavaworld-v0"``).
        title: shown to participants.
        instructions: shown above the canvas.
        params: keyword arguments of ``choiceset.tasks.make``.
        demonstrations: demonstrations each participant records (the paper: 3-5).
        contexts: ``(demonstrations, c)`` the contexts demonstrations are recorded in (the same
            for every participant), or ``None`` to draw them from the study seed.
        replays: number of contexts each learned behaviour is replayed in.
        replay_contexts: ``(replays, c)`` or ``None`` (drawn from the study seed).
        step_ms: duration of one input step when teleoperating, in milliseconds.
        redos: times a participant may redo each demonstration (every attempt is stored; the
            kept one is the demonstration).
        practice: one unrecorded practice run before the task's demonstrations.
        view: ``"3d"`` (the default) or ``"2d"`` for tasks with a 3-D view (the arm tasks),
            ``"2d"`` otherwise.
    """

    id: str
    title: str
    instructions: str
    params: dict[str, Any]
    demonstrations: int
    contexts: tuple[tuple[float, ...], ...] | None
    replays: int
    replay_contexts: tuple[tuple[float, ...], ...] | None
    step_ms: int
    redos: int = 0
    practice: bool = False
    view: str = "2d"


#: What a study does when two robots' replays are indistinguishable (see :class:`ReplayPolicy`).
ON_INDISTINGUISHABLE: tuple[str, ...] = ("show", "redraw", "exclude")
#: Which weights of a learner's posterior the replayed behaviour is planned for.
REPLAY_POSTERIORS: tuple[str, ...] = ("mean", "draw")


@dataclass(frozen=True)
class ReplayPolicy:
    """How learned behaviours are replayed and when two of them count as the same robot.

    Attributes:
        posterior: ``"mean"`` plans for the posterior-mean weights; ``"draw"`` for weights
            drawn from the posterior (a hypothesis with its posterior probability), seeded.
        threshold: two robots are indistinguishable when, in every replay context, their tool
            (or robot) positions are never further apart than ``threshold`` times the view's
            extent (the larger side of the scene's ``bounds``); default 0.02 (7 px on the
            360-px replay canvas).
        on_indistinguishable: ``"show"`` (replay as learned, flag the participant),
            ``"redraw"`` (re-plan the robots concerned from fresh posterior draws, up to
            ``redraws`` times; flagged if still indistinguishable) or ``"exclude"`` (replay as
            learned, flag the participant and leave them out of the statistics).
        redraws: attempts of ``"redraw"``.
    """

    posterior: str = "mean"
    threshold: float = 0.02
    on_indistinguishable: str = "show"
    redraws: int = 5


@dataclass(frozen=True)
class StudyConfig:
    """A validated study (see ``docs/study.md`` for every key)."""

    title: str
    consent: str
    seed: int
    rationality: float
    tasks: tuple[StudyTask, ...]
    learners: tuple[LearnerEntry, ...]
    learner_config: dict[str, Any]
    scales: tuple[Scale, ...]
    labels: tuple[str, ...]
    comments: bool
    replay: ReplayPolicy = field(default_factory=ReplayPolicy)
    minutes: float | None = None
    plugins: tuple[str, ...] = ()
    renderers: tuple[Path, ...] = ()
    source: str = "<study>"
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def fingerprint(self) -> str:
        """sha256 of the canonical JSON of the study's content (the database is tied to it)."""
        blob = json.dumps(self.raw, sort_keys=True, separators=(",", ":"), default=str)
        return hashlib.sha256(blob.encode()).hexdigest()

    @property
    def points(self) -> int:
        return len(self.labels)


def load_study(path: str | Path) -> StudyConfig:
    """Read and validate a study TOML file; errors name the file and the key."""
    from ..experiments._spec import _decode

    s = str(path)
    p = Path(s)
    if "\x00" in s:
        raise ConfigError(f"study {s!r}: a path cannot contain NUL bytes")
    if p.is_dir():
        raise ConfigError(f"study {s!r}: is a folder, not a study file (give a .toml file)")
    if not p.is_file():
        raise ConfigError(f"study {s!r}: no such file")
    try:
        data = p.read_bytes()[: MAX_STUDY_BYTES + 1]
    except OSError as exc:
        raise ConfigError(f"study {s!r}: cannot read it ({exc.strerror or exc})") from None
    return loads_study(_decode(data, s), source=s, base_dir=p.resolve().parent)


def loads_study(
    text: str, *, source: str = "<study>", base_dir: str | Path | None = None
) -> StudyConfig:
    """Validate a study from TOML text; relative plugin and renderer files are resolved
    against ``base_dir`` (default: the working directory)."""
    from ..experiments._spec import _parse_toml

    return _validate(_parse_toml(text, source), source, Path(base_dir or Path.cwd()))


# --------------------------------------------------------------------------------------------


def _err(src: str, key: str, msg: str) -> ConfigError:
    return ConfigError(f"{src}: {key}: {msg}")


def _keys(src: str, where: str, data: Any, known: set[str]) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise _err(src, where, f"must be a table, got {type(data).__name__}")
    unknown = sorted(set(data) - known)
    if unknown:
        prefix = f"{where}." if where else ""
        raise _err(
            src, f"{prefix}{unknown[0]}", f"unknown key; known keys: {', '.join(sorted(known))}"
        )
    return data


def _str(src: str, key: str, value: Any, *, max_len: int = 20000, empty: bool = False) -> str:
    if not isinstance(value, str):
        raise _err(src, key, f"must be a string, got {value!r}")
    if not empty and not value.strip():
        raise _err(src, key, "must not be empty")
    if len(value) > max_len:
        raise _err(src, key, f"at most {max_len} characters, got {len(value)}")
    return value


def _int(src: str, key: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise _err(src, key, f"must be an integer in [{lo}, {hi}], got {value!r}")
    return int(value)


def _real(src: str, key: str, value: Any, lo: float, hi: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _err(src, key, f"must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or not lo <= v <= hi:
        raise _err(src, key, f"must be a finite number in [{lo}, {hi}], got {value!r}")
    return v


def _contexts(src: str, key: str, value: Any, n: int, c: int) -> tuple[tuple[float, ...], ...]:
    if not isinstance(value, list) or len(value) != n:
        raise _err(src, key, f"must be a list of {n} contexts (one per recording), got {value!r}")
    out = []
    for i, row in enumerate(value):
        if not isinstance(row, list) or len(row) != c:
            raise _err(src, f"{key}[{i}]", f"must be a list of {c} numbers, got {row!r}")
        out.append(tuple(_real(src, f"{key}[{i}]", v, -math.inf) for v in row))
    return tuple(out)


def _bool(src: str, key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise _err(src, key, f"must be true or false, got {value!r}")
    return value


def _view(src: str, key: str, value: Any, task_id: str) -> str:
    has_3d = task_id.startswith("arm-")
    if value is None:
        return "3d" if has_3d else "2d"
    if value not in ("2d", "3d"):
        raise _err(src, key, f'must be "2d" or "3d", got {value!r}')
    if value == "3d" and not has_3d:
        raise _err(src, key, f"task {task_id!r} has no 3-D view (the arm tasks have one)")
    return str(value)


_TOP = {"study", "tasks", "learners", "questionnaire", "replay"}
_STUDY = {"title", "consent", "seed", "rationality", "plugins", "renderers", "minutes"}
_REPLAY = {"posterior", "threshold", "on_indistinguishable", "redraws"}
_TASK = {
    "id",
    "title",
    "instructions",
    "params",
    "demonstrations",
    "contexts",
    "replays",
    "replay_contexts",
    "step_ms",
    "redos",
    "practice",
    "view",
}
_LEARNERS = {"names", "labels", "config"}
_QUESTIONNAIRE = {"scales", "labels", "comments"}


def _files(src: str, key: str, value: Any, base: Path, suffix: str) -> list[str]:
    """Plugin modules / ``.py`` files (``suffix=".py"``) or ``.js`` files, resolved
    against ``base``; a ``.js`` entry must be a file, a ``.py`` entry a file or a module."""
    if not isinstance(value, list):
        raise _err(src, key, f"must be a list of strings, got {value!r}")
    out = []
    for i, v in enumerate(value):
        where = f"{key}[{i}]"
        v = _str(src, where, v, max_len=1000)
        if "\x00" in v:
            raise _err(src, where, "a path cannot contain NUL bytes")
        if suffix == ".js" and not v.endswith(".js"):
            raise _err(src, where, f"must be a .js file, got {v!r}")
        if v.endswith(suffix):
            path = Path(v) if Path(v).is_absolute() else base / v
            if not path.is_file():
                raise _err(src, where, f"no such file {str(path)!r}")
            v = str(path.resolve())
        out.append(v)
    return out


def _validate(data: dict[str, Any], src: str, base: Path) -> StudyConfig:
    from ..experiments._cells import import_plugins
    from ..learners import LEARNERS, LearnerConfig
    from ..tasks import make, registered

    _keys(src, "", data, _TOP)
    st = _keys(src, "study", data.get("study", {}), _STUDY)
    plugins = _files(src, "study.plugins", st.get("plugins", []), base, ".py")
    try:
        import_plugins(plugins)  # they may register tasks, learners and scene builders
    except ChoiceSetError as exc:
        raise _err(src, "study.plugins", str(exc)) from None
    renderers = _files(src, "study.renderers", st.get("renderers", []), base, ".js")
    title = _str(src, "study.title", st.get("title", "A robot-learning study"), max_len=200)
    consent = _str(src, "study.consent", st.get("consent", DEFAULT_CONSENT))
    seed = _int(src, "study.seed", st.get("seed", 0), 0, 2**63 - 1)
    rationality = _real(src, "study.rationality", st.get("rationality", 1.0), 0.0, MAX_RATIONALITY)

    tasks_raw = data.get("tasks")
    if not isinstance(tasks_raw, list) or not tasks_raw:
        raise _err(src, "tasks", "a study needs at least one [[tasks]] table")
    if len(tasks_raw) > 20:
        raise _err(src, "tasks", f"at most 20 tasks, got {len(tasks_raw)}")
    tasks = []
    for i, t in enumerate(tasks_raw):
        where = f"tasks[{i}]"
        t = _keys(src, where, t, _TASK)
        if "id" not in t:
            raise _err(src, f"{where}.id", "missing (a registered task id, e.g. lavaworld-v0)")
        tid = _str(src, f"{where}.id", t["id"], max_len=200)
        if tid not in registered():
            raise _err(
                src, f"{where}.id", f"unknown task {tid!r} (registered: {', '.join(registered())})"
            )
        params = t.get("params", {})
        if not isinstance(params, dict):
            raise _err(src, f"{where}.params", f"must be a table, got {params!r}")
        if "horizon" in params:  # bounded before the task allocates anything
            _int(src, f"{where}.params.horizon", params["horizon"], 1, MAX_HORIZON)
        try:
            task = make(tid, **params)
        except ChoiceSetError as exc:
            raise _err(src, f"{where}.params", str(exc)) from None
        except TypeError as exc:
            raise _err(src, f"{where}.params", f"invalid task parameter ({exc})") from None
        model = task.model
        if not 1 <= int(model.horizon) <= MAX_HORIZON:
            raise _err(
                src,
                f"{where}.params.horizon",
                f"must be in [1, {MAX_HORIZON}], got {model.horizon}",
            )
        if int(model.input_dim) != 2 or model.discrete_inputs is not None:
            raise _err(
                src,
                f"{where}.id",
                f"task {tid!r} has {model.input_dim}-D "
                f"{'discrete' if model.discrete_inputs is not None else 'continuous'} inputs; "
                "the study kit teleoperates continuous 2-D inputs (a 2-DoF stick)",
            )
        if not (np.all(np.isfinite(model.input_low)) and np.all(np.isfinite(model.input_high))):
            raise _err(src, f"{where}.id", f"task {tid!r} has unbounded inputs")
        n_demo = _int(src, f"{where}.demonstrations", t.get("demonstrations", 3), 1, 20)
        n_rep = _int(src, f"{where}.replays", t.get("replays", 2), 1, 10)
        c = int(model.context_dim)
        ctx = t.get("contexts")
        rctx = t.get("replay_contexts")
        tasks.append(
            StudyTask(
                id=tid,
                title=_str(src, f"{where}.title", t.get("title", tid), max_len=200),
                instructions=_str(
                    src,
                    f"{where}.instructions",
                    t.get("instructions", "Steer the robot to the goal."),
                    max_len=5000,
                ),
                params=dict(params),
                demonstrations=n_demo,
                contexts=None
                if ctx is None
                else _contexts(src, f"{where}.contexts", ctx, n_demo, c),
                replays=n_rep,
                replay_contexts=None
                if rctx is None
                else _contexts(src, f"{where}.replay_contexts", rctx, n_rep, c),
                step_ms=_int(src, f"{where}.step_ms", t.get("step_ms", 250), 5, 5000),
                redos=_int(src, f"{where}.redos", t.get("redos", 0), 0, 10),
                practice=_bool(src, f"{where}.practice", t.get("practice", False)),
                view=_view(src, f"{where}.view", t.get("view"), tid),
            )
        )

    lr = _keys(src, "learners", data.get("learners", {}), _LEARNERS)
    names = lr.get("names", ["birl", "noise", "ours"])
    if not isinstance(names, list) or not 2 <= len(names) <= 5:
        raise _err(src, "learners.names", f"must be a list of 2 to 5 learner names, got {names!r}")
    for j, n in enumerate(names):
        if not isinstance(n, str) or n not in LEARNERS:
            raise _err(
                src, f"learners.names[{j}]", f"unknown learner {n!r} (known: {', '.join(LEARNERS)})"
            )
        if LEARNERS[n].needs_human:
            raise _err(
                src,
                f"learners.names[{j}]",
                f"learner {n!r} needs a simulated person; real participants have no hidden reward",
            )
    if len(set(names)) != len(names):
        raise _err(src, "learners.names", f"names must be distinct, got {names!r}")
    default_labels = {"birl": "BIRL", "noise": "Noise", "ours": "Ours"}
    labels = lr.get("labels", [default_labels.get(n, n) for n in names])
    if not isinstance(labels, list) or len(labels) != len(names):
        raise _err(src, "learners.labels", f"must be a list of {len(names)} strings")
    labels = [_str(src, f"learners.labels[{j}]", v, max_len=40) for j, v in enumerate(labels)]
    lcfg = lr.get("config", {})
    try:
        LearnerConfig.from_dict(lcfg)
    except ChoiceSetError as exc:
        raise _err(src, "learners.config", str(exc)) from None

    q = _keys(src, "questionnaire", data.get("questionnaire", {}), _QUESTIONNAIRE)
    scales_raw = q.get("scales")
    if scales_raw is None:
        scales = tuple(Scale(n, p) for n, p in DEFAULT_SCALES)
    else:
        if not isinstance(scales_raw, list) or not 1 <= len(scales_raw) <= 20:
            raise _err(src, "questionnaire.scales", "must be a list of 1 to 20 {name, prompt}")
        out = []
        for j, s in enumerate(scales_raw):
            s = _keys(src, f"questionnaire.scales[{j}]", s, {"name", "prompt"})
            name = _str(src, f"questionnaire.scales[{j}].name", s.get("name"), max_len=40)
            if not name.isidentifier():
                raise _err(src, f"questionnaire.scales[{j}].name", f"{name!r} is not a word")
            out.append(Scale(name, _str(src, f"questionnaire.scales[{j}].prompt", s.get("prompt"))))
        if len({s.name for s in out}) != len(out):
            raise _err(src, "questionnaire.scales", "scale names must be distinct")
        scales = tuple(out)
    qlabels = q.get("labels", list(DEFAULT_LABELS))
    if not isinstance(qlabels, list) or not 2 <= len(qlabels) <= 11:
        raise _err(src, "questionnaire.labels", "must be a list of 2 to 11 point labels")
    qlabels = [
        _str(src, f"questionnaire.labels[{j}]", v, max_len=60) for j, v in enumerate(qlabels)
    ]
    comments = q.get("comments", True)
    if not isinstance(comments, bool):
        raise _err(src, "questionnaire.comments", f"must be true or false, got {comments!r}")

    rp = _keys(src, "replay", data.get("replay", {}), _REPLAY)
    posterior = rp.get("posterior", "mean")
    if posterior not in REPLAY_POSTERIORS:
        raise _err(
            src, "replay.posterior", f"must be one of {list(REPLAY_POSTERIORS)}, got {posterior!r}"
        )
    action = rp.get("on_indistinguishable", "show")
    if action not in ON_INDISTINGUISHABLE:
        raise _err(
            src,
            "replay.on_indistinguishable",
            f"must be one of {list(ON_INDISTINGUISHABLE)}, got {action!r}",
        )
    replay = ReplayPolicy(
        posterior=posterior,
        threshold=_real(src, "replay.threshold", rp.get("threshold", 0.02), 0.0, 1.0),
        on_indistinguishable=action,
        redraws=_int(src, "replay.redraws", rp.get("redraws", 5), 1, 50),
    )
    minutes = st.get("minutes")
    if minutes is not None:
        minutes = _real(src, "study.minutes", minutes, 1.0, 600.0)

    return StudyConfig(
        title=title,
        consent=consent,
        seed=seed,
        rationality=rationality,
        tasks=tuple(tasks),
        learners=tuple(LearnerEntry(n, lab) for n, lab in zip(names, labels, strict=True)),
        learner_config=dict(lcfg),
        scales=scales,
        labels=tuple(qlabels),
        comments=comments,
        replay=replay,
        minutes=minutes,
        plugins=tuple(plugins),
        renderers=tuple(Path(r) for r in renderers),
        source=src,
        raw=data,
    )
