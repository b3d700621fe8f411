"""A fast one-task study of an arm task for the tests (one demonstration, one replay, a smaller
random set for BIRL; the example study, examples/arm.toml, uses the defaults)."""

from __future__ import annotations

TASKS = ("arm-constraint-v0", "arm-precision-v0", "arm-coupling-v0")


def arm_study(task_id: str, *, step_ms: int = 100, demonstrations: int = 1) -> str:
    return f"""
[study]
title = "Arm test study"
seed = 1

[[tasks]]
id = "{task_id}"
title = "{task_id.split("-")[1].capitalize()}"
instructions = "Steer the arm with the stick."
demonstrations = {demonstrations}
replays = 1
step_ms = {step_ms}

[learners]
names = ["birl", "noise", "ours"]
labels = ["BIRL", "Noise", "Ours"]
config = {{ birl_fallback_size = 32 }}
"""
