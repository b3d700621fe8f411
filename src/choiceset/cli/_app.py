"""The ``choiceset`` command. Each sub-command lives in its own module; heavy imports are lazy."""

from __future__ import annotations

import sys

import typer

from .._errors import ChoiceSetError

app = typer.Typer(
    name="choiceset",
    help="Inclusive reward learning: learn what a person meant from imperfect demonstrations.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root() -> None:
    """Inclusive reward learning: learn what a person meant from imperfect demonstrations."""


def _register() -> None:
    from . import _experiments, _theory

    app.command("theory")(_theory.theory)
    app.command("run")(_experiments.run)
    app.command("report")(_experiments.report)
    app.command("reproduce")(_experiments.reproduce)
    app.add_typer(_experiments.spec_app, name="spec")


_register()


def main(argv: list[str] | None = None) -> None:
    """Entry point. Input errors print one line on stderr and exit with status 2."""
    try:
        app(args=argv, standalone_mode=True)
    except ChoiceSetError as exc:
        print(f"choiceset: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    except OSError as exc:
        print(f"choiceset: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
