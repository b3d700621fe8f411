"""``choiceset study new``: a commented study file to edit (private)."""

from __future__ import annotations

from pathlib import Path

from .._errors import ConfigError

__all__ = ["template", "write_template"]

_TEMPLATE = '''\
# A choiceset browser study. Every key is optional unless marked; docs/study.md explains each.
# Check it:  choiceset study check {name}     (validates, then 20 simulated participants)
# Run it:    choiceset study serve {name}

[study]
title = "Teaching a robot what you want"   # shown on every page
seed = 0                                   # contexts, learning and posterior-draw seeds
rationality = 1.0                          # beta of every learner's model of the participant
# minutes = 15                             # length shown on the consent page (default: estimated)
# consent = """Your institution's consent text."""
# plugins = ["my_task.py"]                 # imported first (may register tasks, learners, scenes)
# renderers = ["my_renderer.js"]           # browser renderers for those tasks

[[tasks]]                                  # one table per task, shown in this order
id = "{task}"                              # required: a registered task with continuous 2-D inputs
title = "{title}"
instructions = """Steer the robot with the left stick or the arrow keys (WASD). Press Start \\
(or the A button / Space) to record a run."""
params = {{}}                                # keyword arguments of choiceset.tasks.make
demonstrations = 3                         # recorded per participant, 1-20 (the paper: 3-5)
redos = 1                                  # times a participant may redo each demonstration, 0-10
practice = true                            # one practice run first, never recorded
# contexts = [[...], [...], [...]]         # one per demonstration (default: drawn from the seed)
replays = 2                                # contexts each learned behaviour is shown in
# replay_contexts = [[...], [...]]
step_ms = {step_ms}  # milliseconds per input step ({horizon} steps a run)
# view = "3d"                              # arm tasks: "3d" (three.js, default) or "2d"

[learners]
names = ["birl", "noise", "ours"]          # 2-5 registered learners (not "ideal")
labels = ["BIRL", "Noise", "Ours"]         # the experimenter's names (participants: Robot A/B/C)
# config = {{ birl_fallback_size = 256 }}    # a LearnerConfig table, as in experiment specs

[replay]
posterior = "mean"                         # plan each robot for its posterior "mean" or a "draw"
threshold = 0.02                           # indistinguishable: paths never further apart than
                                           # this share of the view (0.02: 7 px of 360)
on_indistinguishable = "show"              # "show" (flag), "redraw" (re-plan from posterior
                                           # draws, flag if still the same) or "exclude" (flag
                                           # and leave the participant out of the statistics)
redraws = 5                                # attempts of "redraw"

[questionnaire]
comments = true                            # an optional free comment per robot
# labels = ["Strongly disagree", "Disagree", "Somewhat disagree", "Neutral",
#           "Somewhat agree", "Agree", "Strongly agree"]
# scales = [{{ name = "Learned", prompt = "I am confident the robot learned what I wanted." }}]
'''


def template(task: str = "lavaworld-v0", name: str = "study.toml") -> str:
    """The commented study file for ``task`` (validated before it is returned)."""
    from ..tasks import make, registered
    from ._config import loads_study

    if task not in registered() and f"{task}-v0" in registered():
        task = f"{task}-v0"
    if task not in registered():
        raise ConfigError(f"unknown task {task!r} (registered: {', '.join(registered())})")
    model = make(task).model
    step_ms = 100 if task.startswith("arm-") else 250
    text = _TEMPLATE.format(
        name=name, task=task, title=task, step_ms=step_ms, horizon=int(model.horizon)
    )
    loads_study(text, source=name)
    return text


def write_template(path: str | Path, task: str = "lavaworld-v0") -> Path:
    """Write :func:`template` to ``path`` (never over an existing file)."""
    p = Path(path)
    if p.exists():
        raise ConfigError(f"{str(p)!r} exists; choose another path (nothing was written)")
    if p.suffix != ".toml":
        raise ConfigError(f"{str(p)!r}: a study file ends in .toml")
    text = template(task, p.name)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return p
