"""The ``choiceset`` command. Each sub-command lives in its own module; heavy imports are lazy.

Every bad input ends the same way: one line ``choiceset: error: ...`` on stderr and exit
status 2 (usage errors of the option parser included). Ctrl-C and SIGTERM print one line and
exit with 130 and 143; an unexpected internal error prints one line and exits with 1 (set
``CHOICESET_DEBUG=1`` for its traceback). Python warnings raised while a command runs are
collected and printed after a successful command's output, once each, one line each; a failed
command prints only its error line.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import warnings
from collections.abc import Iterator
from typing import Any

import typer
from typer import exceptions as typer_exc
from typer._click import exceptions as click_exc  # the parser typer uses (vendored click)

from .._errors import ChoiceSetError

app = typer.Typer(
    name="choiceset",
    help="Inclusive reward learning: learn what a person meant from imperfect demonstrations.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

#: Exit statuses of the command.
EXIT_INPUT_ERROR = 2
EXIT_INTERNAL_ERROR = 1
EXIT_SIGINT = 130
EXIT_SIGTERM = 143


def _version(value: bool) -> None:
    if value:
        from .. import __version__

        typer.echo(f"choiceset {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", is_eager=True, callback=_version, help="Print the version and exit."
    ),
) -> None:
    """Inclusive reward learning: learn what a person meant from imperfect demonstrations."""


def _register() -> None:
    from . import _experiments, _learn, _registry, _theory

    app.command("theory")(_theory.theory)
    app.command("run")(_experiments.run)
    app.command("report")(_experiments.report)
    app.command("reproduce")(_experiments.reproduce)
    app.command("tasks")(_registry.tasks)
    app.command("learners")(_registry.learners)
    app.command("learn")(_learn.learn)
    from . import _worlds

    app.command("worlds")(_worlds.worlds)
    app.add_typer(_experiments.spec_app, name="spec")
    from . import _study

    app.add_typer(_study.study_app, name="study")

    from . import _teleop

    app.command("teleop")(_teleop.teleop)

    from . import _import  # recordings: import and the learning-only task check

    app.command("import")(_import.import_recordings)
    app.command("check-task")(_import.check_task)


_register()


def one_line(text: str) -> str:
    """``text`` on a single line, printable on any terminal (undecodable bytes escaped)."""
    line = " ".join(str(text).split())
    enc = getattr(sys.stderr, "encoding", None) or "utf-8"
    try:
        return line.encode(enc, "backslashreplace").decode(enc, "replace")
    except LookupError:  # pragma: no cover - exotic stream encodings
        return line.encode("ascii", "backslashreplace").decode("ascii")


def _message(exc: BaseException) -> str:
    notes = [n for n in getattr(exc, "__notes__", []) if isinstance(n, str)]
    return "; ".join([str(exc) or type(exc).__name__, *notes])


def _fail(prefix: str, text: str, code: int) -> SystemExit:
    print(f"choiceset: {prefix}{one_line(text)}", file=sys.stderr, flush=True)
    return SystemExit(code)


_ENGINE = __name__.rsplit(".", 2)[0] + ".experiments._engine"


class _Signal(BaseException):
    """Ctrl-C or SIGTERM before the experiment engine was imported (no run is going on)."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.signum = signum


def _interrupts() -> tuple[type[BaseException], ...]:
    """What a signal raises (the first) and what ``main`` reports as an interruption: the
    engine's ``RunInterrupt`` once a command imported the engine (the CLI's start-up does not:
    its import costs a tenth of a second), :class:`_Signal` and ``KeyboardInterrupt``."""
    run: type[BaseException] | None = getattr(sys.modules.get(_ENGINE), "RunInterrupt", None)
    caught = (_Signal, KeyboardInterrupt)
    return caught if run is None else (run, *caught)


@contextlib.contextmanager
def _signals_as_exceptions() -> Iterator[None]:
    """Ctrl-C and SIGTERM raise the engine's ``RunInterrupt`` (which the option parser leaves
    alone) so a run saves what finished, records "interrupted" and says so in one line."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise _interrupts()[0](signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def main(argv: list[str] | None = None) -> None:
    """Entry point. Input errors print one line on stderr and exit with status 2."""
    args = sys.argv[1:] if argv is None else list(argv)
    caught: list[warnings.WarningMessage] = []
    try:
        with _signals_as_exceptions(), warnings.catch_warnings(record=True) as caught:
            code = app(args=args, standalone_mode=False, prog_name="choiceset")
    except click_exc.NoArgsIsHelpError as exc:
        if not args:  # plain `choiceset`: the overview, not an error
            typer.echo(exc.ctx.get_help() if exc.ctx else "")
            raise SystemExit(0) from None
        ctx = exc.ctx
        where = ctx.command_path if ctx else "choiceset"
        names = (
            ctx.command.list_commands(ctx) if ctx and hasattr(ctx.command, "list_commands") else []
        )
        choose = f" (one of: {', '.join(names)})" if names else ""
        raise _fail(
            "error: ", f"{where}: missing command{choose}; see {where} --help", EXIT_INPUT_ERROR
        ) from None
    except click_exc.UsageError as exc:
        where = exc.ctx.command_path if exc.ctx else "choiceset"
        raise _fail(
            "error: ", f"{exc.format_message()} (see {where} --help)", EXIT_INPUT_ERROR
        ) from None
    except click_exc.ClickException as exc:
        raise _fail("error: ", exc.format_message(), EXIT_INPUT_ERROR) from None
    except typer_exc.Abort:
        raise _fail("", "aborted", EXIT_SIGINT) from None
    except _interrupts() as exc:
        sig = getattr(exc, "signum", signal.SIGINT)
        what = "interrupted (Ctrl-C)" if sig == signal.SIGINT else "interrupted (SIGTERM)"
        notes = "; ".join(getattr(exc, "__notes__", []))
        code = EXIT_SIGINT if sig == signal.SIGINT else EXIT_SIGTERM
        raise _fail("", f"{what}; {notes}" if notes else what, code) from None
    except ChoiceSetError as exc:
        raise _fail("error: ", _message(exc), EXIT_INPUT_ERROR) from None
    except (OSError, UnicodeError) as exc:
        raise _fail("error: ", _message(exc), EXIT_INPUT_ERROR) from None
    except RecursionError:
        raise _fail(
            "error: ", "the input is nested too deeply to read (JSON or TOML)", EXIT_INPUT_ERROR
        ) from None
    except MemoryError:
        raise _fail(
            "error: ", "out of memory (the input asks for more than this machine has)", 1
        ) from None
    except Exception as exc:
        if os.environ.get("CHOICESET_DEBUG"):
            raise
        raise _fail(
            "internal error: ",
            f"{type(exc).__name__}: {_message(exc)} (set CHOICESET_DEBUG=1 for the traceback)",
            EXIT_INTERNAL_ERROR,
        ) from None
    _print_warnings(caught)
    raise SystemExit(code if isinstance(code, int) else 0)


#: Warnings meant for developers of the code that raises them (shown only under a test runner
#: or ``-W``): never printed to the command's user.
_DEVELOPER_WARNINGS = (DeprecationWarning, PendingDeprecationWarning, ImportWarning)


def _print_warnings(caught: list[warnings.WarningMessage]) -> None:
    """Warnings of a successful command, once each, one line each, after its output (a failed
    command prints its one error line only)."""
    seen: set[tuple[str, str]] = set()
    for w in caught:
        if issubclass(w.category, _DEVELOPER_WARNINGS):
            continue
        key = (w.category.__name__, one_line(str(w.message)))
        if key in seen:
            continue
        seen.add(key)
        print(f"choiceset: warning: {key[0]}: {key[1]}", file=sys.stderr, flush=True)
