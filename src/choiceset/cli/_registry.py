"""``choiceset tasks`` and ``choiceset learners``: what is registered here."""

from __future__ import annotations

from collections.abc import Sequence

import typer

_PLUGIN = typer.Option(
    None,
    "--plugin",
    "-p",
    help="Import this module or .py file first (it may register tasks or learners).",
)


def _import(plugins: list[str] | None) -> None:
    from pathlib import Path

    from ..experiments._cells import import_plugins

    if plugins:
        import_plugins([str(Path(p).resolve()) if p.endswith(".py") else p for p in plugins])


def tasks(plugin: list[str] | None = _PLUGIN) -> None:
    """List the registered tasks, the extra each needs and whether it can run here."""
    from ..experiments._checks import task_unavailable
    from ..tasks import registered

    _import(plugin)
    rows = []
    for tid, s in sorted(registered().items()):
        why = task_unavailable(tid)
        extra = f"choiceset[{s.extra}]" if s.extra else "-"
        rows.append((tid, extra, "yes" if why is None else "no (extra missing)", s.description))
    _print_table(("task", "extra", "available", "description"), rows)


def learners(plugin: list[str] | None = _PLUGIN) -> None:
    """List the registered learners (usable in a spec's ``learners = [...]``)."""
    from ..learners import BUILTIN_LEARNERS, LEARNERS

    _import(plugin)
    rows = []
    for name, lr in LEARNERS.items():
        origin = "built-in" if name in BUILTIN_LEARNERS else "registered"
        extra = "-"  # learners need no extra: they run on any installed task
        told = "yes" if lr.needs_human else "no"
        rows.append((name, extra, origin, lr.scope, told, lr.description))
    _print_table(("learner", "extra", "origin", "scope", "told Xi_H", "description"), rows)


def _print_table(header: tuple[str, ...], rows: Sequence[tuple[str, ...]]) -> None:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    for r in [header, *rows]:
        cells = [str(c).ljust(w) for c, w in zip(r, widths, strict=True)]
        typer.echo("  ".join(cells).rstrip())
