"""Command-line interface: ``choiceset --help``."""

from ._app import app, main

__all__ = ["app", "main"]
