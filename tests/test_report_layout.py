"""The report's layout: the claims matrix shows failures as plainly as successes, and every
learner stays visible in the figures where curves coincide."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from choiceset.experiments import _report
from choiceset.experiments._claims import CLAIM_COLUMNS
from choiceset.experiments._styles import LEARNER_STYLES, overlapping, plot_learner
from choiceset.experiments.kinds.simulation import SimulationKind, draw_group, task_column


def test_people_are_columns_of_their_task():
    assert task_column("lavaworld-intended-v0", "truth permuted over 6 hypotheses") == (
        "lavaworld",
        "paper's person",
    )
    assert task_column("lavaworld-v0", "") == ("lavaworld", "our person")
    assert task_column("swarm-v0", "n_demos=3; truth permuted over 4 hypotheses") == (
        "swarm",
        "our person; n_demos=3",
    )


def _row(task: str, claim: str, verdict: str, effect: float = 0.1) -> dict:
    row = dict.fromkeys(CLAIM_COLUMNS, "")
    row.update(task=task, setting="", claim=claim, effect=effect, n=8, verdict=verdict)
    row.update(se=math.nan, wilcoxon_p=math.nan, ttest_p=math.nan, detail="d")
    return row


def test_matrix_shows_a_failure_with_its_explanation():
    claim = "Ours > Noise on belief in the true reward"
    frame = pd.DataFrame(
        [
            _row("lava-v0", claim, "reproduced"),
            _row("lava-intended-v0", claim, "not reproduced", -0.2),
            _row("lava-v0", "Ours approaches Ideal as beta grows", "underpowered"),
        ]
    )
    docs = {"reproduction.md": "docs/reproduction.html"}
    text = _report._matrix_section([(SimulationKind(), frame)], docs)
    assert "1 of 3</b> claims hold" in text
    assert text.count('class="v-fail"') == 1 and text.count('class="v-ok"') == 1
    assert "✗ not reproduced" in text and "-0.200" in text
    fail = text[text.index('class="v-fail"') :].split("</td>")[0]
    assert 'href="#claim-2"' in fail
    assert 'href="docs/reproduction.html#not-reproduced-belief-in-the-true-reward"' in fail
    weak = text[text.index('class="v-weak"') :].split("</td>")[0]
    assert "#underpowered-and-not-tested" in weak
    assert "Belief in the true reward (Fig. 3, left)" in text
    assert "paper's person" in text and "our person" in text


def test_github_anchors():
    seen: dict[str, int] = {}
    assert _report.github_anchor("Not reproduced: entropy and risk", seen) == (
        "not-reproduced-entropy-and-risk"
    )
    assert _report.github_anchor("Lavaworld, quick (10 repetitions, beta = 0..1)", seen) == (
        "lavaworld-quick-10-repetitions-beta--01"
    )
    assert _report.github_anchor("Not reproduced: entropy and risk", seen).endswith("-1")


def test_coinciding_curves_both_show():
    fig = Figure()
    ax = fig.subplots()
    x = np.array([0.0, 0.5, 1.0])
    drawn: dict[str, np.ndarray] = {}
    for m, label in (("ours", "Ours"), ("ours-robust", "Ours-robust"), ("noise", "Noise")):
        y = np.array([0.2, 0.5, 0.8]) if m != "noise" else np.array([0.1, 0.1, 0.2])
        plot_learner(ax, m, label, x, y, overlapping(y, drawn, 1.0))
        drawn[label] = y
    ours, robust, noise = ax.get_lines()
    assert ours.get_linestyle() == "-" and noise.get_linestyle() == "-"
    assert robust.get_linestyle() != "-" and robust.get_markerfacecolor() == "none"
    assert robust.get_label() == "Ours-robust (on Ours)"
    colours = {c for c, _ in LEARNER_STYLES.values()}
    markers = {mk for _, mk in LEARNER_STYLES.values()}
    assert len(colours) == len(markers) == len(LEARNER_STYLES)  # one style per learner


def test_figure_draws_ours_robust_over_ours(tmp_path):
    rows = []
    for m in ("ours", "ours-robust", "ideal"):
        for b in (0.0, 0.5, 1.0):
            v = 0.3 + 0.4 * b if m != "ideal" else 0.9
            rows.append(
                {
                    "method": m,
                    "rationality": b,
                    "n": 6,
                    "belief_true_mean": v,
                    "belief_true_se": 0.01,
                    "entropy_mean": 1.0 - 0.5 * b if m != "ideal" else 0.2,
                    "entropy_se": 0.01,
                }
            )
    fig = draw_group(pd.DataFrame(rows), "overlap")
    fig.savefig(tmp_path / "overlap.png", dpi=80)
    for ax in fig.axes:
        labels = [ln.get_label() for ln in ax.get_lines()]
        assert "Ours" in labels and "Ours-robust (on Ours)" in labels
