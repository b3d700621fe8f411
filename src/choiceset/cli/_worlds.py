"""``choiceset worlds``: the benchmark of generated worlds (docs/worlds.md)."""

from __future__ import annotations

from pathlib import Path

import typer

_BETA = typer.Option(None, "--beta", help="Rationalities (repeat the option; default 1, 4, 16).")
_LEARNER = typer.Option(
    None, "--learner", help="Learners (repeat the option; default ours noise birl ideal)."
)
_PERSON = typer.Option(None, "--person", help="boltzmann and/or intended (default both).")


def worlds(
    out: str = typer.Option(..., "--out", help="Folder for table.parquet, summary, figure."),
    n: int = typer.Option(50, "--n", min=1, max=100_000, help="Number of worlds."),
    first: int = typer.Option(0, "--first", min=0, help="Index of the first world."),
    seed: int = typer.Option(0, "--seed", min=0, max=2**32 - 1, help="Benchmark seed."),
    jobs: int = typer.Option(1, "--jobs", min=1, max=256, help="Worker processes."),
    demos: int = typer.Option(4, "--demos", min=1, help="Demonstrations per world."),
    beta: list[float] | None = _BETA,
    learner: list[str] | None = _LEARNER,
    person: list[str] | None = _PERSON,
    progress: bool = typer.Option(
        True,
        "--progress/--no-progress",
        help="Show progress: a bar on a terminal, else a plain line at least every 30 s.",
    ),
) -> None:
    """Run the learners on generated worlds and print the world-by-world comparison."""
    import pandas as pd

    from .. import worlds as w

    res = w.benchmark(
        n,
        learner or ["ours", "noise", "birl", "ideal"],
        beta or [1.0, 4.0, 16.0],
        demos,
        seed,
        jobs,
        person or ["boltzmann", "intended"],
        first_world=first,
        progress=progress,
    )
    w.save_benchmark(res, Path(out))
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        typer.echo(res.summary.round(3).to_string(index=False))
    typer.echo(f"{res.table['world'].nunique()} worlds -> {out}")
