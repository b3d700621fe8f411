"""Figure files (private): saved so that the same figure gives the same bytes in any process."""

from __future__ import annotations

from typing import Any

#: The salt of the ids in a saved SVG: fixed, so that the same figure gives the same file in
#: any process (matplotlib's default salt is random per process).
SVG_SALT = "choiceset"


def save_svg(fig: Any, path: Any) -> None:
    """``fig`` saved as an SVG file that depends only on the figure (no date, fixed ids)."""
    import matplotlib

    with matplotlib.rc_context({"svg.hashsalt": SVG_SALT}):
        fig.savefig(path, format="svg", metadata={"Date": None})
