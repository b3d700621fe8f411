"""A fast one-task study of an arm task for the tests: the example study's title, task title
and instructions (src/choiceset/study/examples/arm.toml), one demonstration (or two) and one
replay, and a smaller random set for BIRL (the example uses the defaults)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

EXAMPLE = Path(__file__).parents[1] / "src" / "choiceset" / "study" / "examples" / "arm.toml"
TASKS = ("arm-constraint-v0", "arm-precision-v0", "arm-coupling-v0")


def arm_study(
    task_id: str, *, step_ms: int = 100, demonstrations: int = 1, view: str = "2d"
) -> str:
    example = tomllib.loads(EXAMPLE.read_text())
    (task,) = [t for t in example["tasks"] if t["id"] == task_id]
    return f"""
[study]
title = {json.dumps(example["study"]["title"])}
seed = 1

[[tasks]]
id = "{task_id}"
title = {json.dumps(task["title"])}
instructions = {json.dumps(task["instructions"])}
demonstrations = {demonstrations}
replays = 1
step_ms = {step_ms}
view = "{view}"

[learners]
names = ["birl", "noise", "ours"]
labels = ["BIRL", "Noise", "Ours"]
config = {{ birl_fallback_size = 32 }}
"""
