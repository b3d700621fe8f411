"""``choiceset theory`` (placeholder until the theory checks land)."""

from __future__ import annotations

import typer


def theory(json: bool = typer.Option(False, "--json", help="Print JSON instead of a table.")) -> None:
    """Run the executable checks of Propositions 1-4 and print a table."""
    from .._theory import theory_command

    theory_command(as_json=json)
