"""One colour, marker and line style per learner, shared by every figure of the report
(private), and the drawing of curves that lie on top of each other."""

from __future__ import annotations

from typing import Any

import numpy as np

#: ``learner: (colour, marker)``; learners not listed get :data:`OTHER`.
LEARNER_STYLES: dict[str, tuple[str, str]] = {
    "ours": ("#d95f02", "o"),
    "ours-robust": ("#e7298a", "P"),
    "noise": ("#7570b3", "s"),
    "birl": ("#1b9e77", "^"),
    "birl-optima": ("#66a61e", "v"),
    "ideal": ("#333333", "D"),
}
OTHER = ("#a6761d", "X")

#: Two curves closer than this share of the axis' span count as drawn on top of each other.
OVERLAP_TOL = 0.005


def learner_color(m: str) -> str:
    return LEARNER_STYLES.get(m, OTHER)[0]


def learner_marker(m: str) -> str:
    return LEARNER_STYLES.get(m, OTHER)[1]


def overlapping(y: np.ndarray, drawn: dict[str, np.ndarray], span: float) -> list[str]:
    """The already drawn curves (names) that ``y`` lies on, within ``OVERLAP_TOL * span``."""
    tol = OVERLAP_TOL * max(span, 1e-12)
    return [
        name
        for name, other in drawn.items()
        if other.shape == y.shape and bool(np.all(np.abs(other - y) <= tol))
    ]


def plot_learner(
    ax: Any, m: str, label: str, x: np.ndarray, y: np.ndarray, under: list[str]
) -> None:
    """Draw learner ``m``'s curve; where it lies on curves already drawn (``under``, their
    labels) it is dashed with hollow, larger markers so both show, and its label says so."""
    color, marker = learner_color(m), learner_marker(m)
    if under:
        ax.plot(
            x,
            y,
            marker=marker,
            ms=8,
            mfc="none",
            mew=1.2,
            lw=1.0,
            ls=(0, (3, 3)),
            color=color,
            label=f"{label} (on {', '.join(under)})",
            zorder=3,
        )
    else:
        ax.plot(x, y, marker=marker, ms=4, lw=2.2, color=color, label=label, zorder=2)
