"""``choiceset teleop``: teleoperate an arm task and record demonstrations (lazy imports)."""

from __future__ import annotations

from pathlib import Path

import typer

_TASK = typer.Argument(..., help="An arm task id, e.g. arm-coupling-v0 (choiceset tasks).")
_OUT = typer.Option(..., "--out", "-o", help="Demonstration file to write (.npz).")
_PARTICIPANT = typer.Option(
    None, "--participant", min=0, help="Participant number, recorded in the file."
)
_DEMOS = typer.Option(3, "--demos", "-n", min=1, help="How many demonstrations to record.")
_INPUT = typer.Option(
    "keyboard", "--input", help="keyboard (arrow keys, GUI), gamepad (pygame-ce) or script:PATH."
)
_HEADLESS = typer.Option(False, "--headless", help="PyBullet DIRECT instead of the GUI window.")
_SEED = typer.Option(0, "--seed", help="Seed of the episodes' contexts.")
_OVERWRITE = typer.Option(False, "--overwrite", help="Replace an existing file.")


def teleop(
    task_id: str = _TASK,
    out: Path = _OUT,
    participant: int | None = _PARTICIPANT,
    demos: int = _DEMOS,
    input: str = _INPUT,
    headless: bool = _HEADLESS,
    seed: int = _SEED,
    overwrite: bool = _OVERWRITE,
) -> None:
    """Teleoperate an arm task with a gamepad or the keyboard and record demonstrations."""
    import numpy as np

    from ..tasks.arm._teleop import record

    res = record(
        task_id,
        out,
        participant=participant,
        demos=demos,
        source=input,
        headless=headless,
        seed=seed,
        overwrite=overwrite,
    )
    model_rewards = [
        ", ".join(f"{v:.2f}" for v in np.asarray(d.states[-1, 7:10])) for d in res.demos
    ]
    typer.echo(f"wrote {len(res.demos)} demonstration(s) of {task_id} to {res.path}")
    for i, end in enumerate(model_rewards):
        typer.echo(f"  demo {i}: tool ends at ({end}) m")
