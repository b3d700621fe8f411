"""``choiceset theory``: the paper's Propositions 1-4 and the coffee example as checks."""

from __future__ import annotations

import typer

#: Upper bound of ``--worlds`` (each world is a small random problem; 10^6 takes hours).
MAX_WORLDS = 1_000_000


def theory(
    json: bool = typer.Option(False, "--json", help="Print JSON (a list of row dicts)."),
    worlds: int = typer.Option(
        500, "--worlds", min=1, max=MAX_WORLDS, help="Random worlds per setting."
    ),
    seed: int = typer.Option(
        0, "--seed", min=0, max=2**63 - 1, help="Integer seed (>= 0); same seed, same table."
    ),
) -> None:
    """Run the executable checks of Propositions 1-4 and print a table."""
    from .._theory import theory_command

    theory_command(as_json=json, num_worlds=worlds, seed=seed)
