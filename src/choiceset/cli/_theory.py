"""``choiceset theory``: the paper's Propositions 1-4 and the coffee example as checks."""

from __future__ import annotations

import typer


def theory(
    json: bool = typer.Option(False, "--json", help="Print JSON (a list of row dicts)."),
    worlds: int = typer.Option(500, "--worlds", help="Random worlds per setting."),
    seed: int = typer.Option(0, "--seed", help="Integer seed (>= 0); same seed, same table."),
) -> None:
    """Run the executable checks of Propositions 1-4 and print a table."""
    from .._theory import theory_command

    theory_command(as_json=json, num_worlds=worlds, seed=seed)
