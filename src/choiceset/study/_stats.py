"""Statistics of the Likert answers: the within-subjects comparison of the learners (private).

Per scale, on each participant's rating of each learner (averaged over the study's tasks when
there are several; only participants who rated every learner enter, so the design is
complete):

* descriptives: mean, standard error (SD / sqrt(n)) and n per learner;
* omnibus: repeated-measures ANOVA (``pingouin.rm_anova``, with Mauchly's test of sphericity
  and the Greenhouse-Geisser corrected p value and epsilon; generalised eta squared) and the
  Friedman test (``pingouin.friedman``; Kendall's W);
* post hoc: every pair of learners, paired **by participant id** (the ratings are pivoted to a
  participant x learner table first, so row order never matters): paired t-test and Wilcoxon
  signed-rank test, each family Holm-corrected per scale; effect sizes: Cohen's d_z (mean
  paired difference over its SD) and the matched-pairs rank-biserial correlation.

No value leaves as NaN: an undefined statistic (e.g. identical ratings) is ``None``.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .._errors import ConfigError, EmptyError

__all__ = [
    "analyse",
    "analyse_file",
    "figure",
    "format_statistics",
    "ratings_table",
    "read_ratings",
]


def _f(v: Any) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def ratings_table(answers: pd.DataFrame, scale: str, learners: Sequence[str]) -> pd.DataFrame:
    """``participant x learner`` mean rating on ``scale`` (complete participants only)."""
    need = {"participant", "learner", "scale", "value"}
    if not need <= set(answers.columns):
        raise ConfigError(f"answers need the columns {sorted(need)}, got {list(answers.columns)}")
    sub = answers[answers["scale"] == scale]
    table = sub.pivot_table(index="participant", columns="learner", values="value", aggfunc="mean")
    table = table.reindex(columns=list(learners))
    return table.dropna(axis=0, how="any").astype(np.float64)


def analyse(
    answers: pd.DataFrame, learners: Sequence[str], scales: Sequence[str]
) -> dict[str, Any]:
    """The statistics of every scale (see the module doc) as a JSON-ready dict."""
    if len(learners) < 2:
        raise ConfigError("the comparison needs at least two learners")
    return {
        "learners": list(learners),
        "scales": {s: _scale(ratings_table(answers, s, learners), list(learners)) for s in scales},
        "method": {
            "omnibus": "repeated-measures ANOVA (Greenhouse-Geisser, Mauchly) and Friedman",
            "post_hoc": "paired t and Wilcoxon signed-rank, paired by participant id, Holm",
            "effect_sizes": "generalised eta^2, Kendall's W, Cohen's d_z, rank-biserial r",
        },
    }


def _scale(table: pd.DataFrame, learners: list[str]) -> dict[str, Any]:
    import pingouin as pg

    n = int(table.shape[0])
    out: dict[str, Any] = {
        "n": n,
        "descriptives": {
            lab: {
                "mean": _f(table[lab].mean()) if n else None,
                "se": _f(table[lab].std(ddof=1) / math.sqrt(n)) if n > 1 else None,
                "n": n,
            }
            for lab in learners
        },
    }
    if n < 2:
        out["note"] = f"{n} complete participant(s); the tests need at least 2"
        return out
    long = table.reset_index().melt(id_vars="participant", var_name="learner", value_name="value")
    kw = {"data": long, "dv": "value", "within": "learner", "subject": "participant"}
    notes = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            aov = pg.rm_anova(**kw, correction=True, detailed=True)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            # pingouin fails on degenerate data (e.g. 2 participants, 3 learners)
            notes.append(f"pingouin's rm_anova failed ({type(exc).__name__}): uncorrected F")
            aov = None
        fr = pg.friedman(**kw)
    if notes:
        out["note"] = "; ".join(notes)
    out["omnibus"] = "rm_anova" if aov is not None else "rm_anova_uncorrected"
    if aov is not None:
        a = aov.iloc[0]
        out["rm_anova"] = {
            "F": _f(a.get("F")),
            "ddof1": _f(a.get("DF")),
            "ddof2": _f(aov.iloc[1].get("DF")),
            "p_unc": _f(a.get("p_unc")),
            "p_gg_corr": _f(a.get("p_GG_corr", a.get("p_unc"))),
            "eps_gg": _f(a.get("eps")),
            "sphericity": None if "sphericity" not in a else bool(a["sphericity"]),
            "mauchly_w": _f(a.get("W_spher")),
            "mauchly_p": _f(a.get("p_spher")),
            "ng2": _f(a.get("ng2")),
        }
    else:
        out["rm_anova"] = _rm_anova_uncorrected(table.to_numpy())
    f0 = fr.iloc[0]
    out["friedman"] = {
        "Q": _f(f0.get("Q")),
        "ddof": _f(f0.get("ddof1")),
        "p_unc": _f(f0.get("p_unc")),
        "kendall_w": _f(f0.get("W")),
    }
    out["pairwise"] = _pairwise(table, learners)
    out["summary"] = omnibus_lines(out)
    return out


def _rm_anova_uncorrected(y: np.ndarray) -> dict[str, Any]:
    """One-way repeated-measures ANOVA of an ``(n, L)`` table from its sums of squares."""
    from scipy import stats

    n, k = y.shape
    grand = y.mean()
    ss_cond = n * float(np.sum((y.mean(0) - grand) ** 2))
    ss_subj = k * float(np.sum((y.mean(1) - grand) ** 2))
    ss_err = float(np.sum((y - grand) ** 2)) - ss_cond - ss_subj
    d1, d2 = k - 1, (k - 1) * (n - 1)
    f = (ss_cond / d1) / (ss_err / d2) if ss_err > 0 else None
    total = ss_cond + ss_subj + ss_err
    return {
        "F": _f(f),
        "ddof1": float(d1),
        "ddof2": float(d2),
        "p_unc": None if f is None else _f(stats.f.sf(f, d1, d2)),
        "p_gg_corr": None,
        "eps_gg": None,
        "sphericity": None,
        "mauchly_w": None,
        "mauchly_p": None,
        "ng2": _f(ss_cond / total) if total > 0 else None,
    }


def _pairwise(table: pd.DataFrame, learners: list[str]) -> list[dict[str, Any]]:
    import pingouin as pg
    from scipy import stats

    rows: list[dict[str, Any]] = []
    for a, b in itertools.combinations(learners, 2):
        x, y = table[a].to_numpy(), table[b].to_numpy()
        d = x - y
        sd = float(np.std(d, ddof=1))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t = stats.ttest_rel(x, y)
            if np.any(d != 0):
                w = pg.wilcoxon(x, y).iloc[0]
                w_stat, w_p, rbc = _f(w["W_val"]), _f(w["p_val"]), _f(w["RBC"])
            else:
                w_stat, w_p, rbc = None, None, None
        rows.append(
            {
                "A": a,
                "B": b,
                "n": len(d),
                "mean_diff": float(np.mean(d)),
                "t": _f(t.statistic),
                "dof": len(d) - 1,
                "p_t": _f(t.pvalue),
                "d_z": _f(np.mean(d) / sd) if sd > 0 else None,
                "wilcoxon_w": w_stat,
                "p_wilcoxon": w_p,
                "rank_biserial": rbc,
            }
        )
    for key in ("p_t", "p_wilcoxon"):
        adj = _holm([None if r[key] is None else float(r[key]) for r in rows])
        for r, p in zip(rows, adj, strict=True):
            r[key + "_holm"] = p
    return rows


def _holm(pvals: list[float | None]) -> list[float | None]:
    """Holm's step-down adjustment of the defined p values (``None`` stays ``None``)."""
    idx = [i for i, p in enumerate(pvals) if p is not None]
    m = len(idx)
    out: list[float | None] = [None] * len(pvals)
    running = 0.0
    for rank, i in enumerate(sorted(idx, key=lambda i: pvals[i])):  # type: ignore[arg-type,return-value]
        p = pvals[i]
        assert p is not None
        running = max(running, min(1.0, (m - rank) * p))
        out[i] = running
    return out


def figure(answers: pd.DataFrame, learners: Sequence[str], scales: Sequence[str], points: int):
    """A Fig.-5-like bar chart: per scale, each learner's mean rating with standard-error bars."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    if not len(scales):
        raise EmptyError("no scales to plot")
    fig = Figure(figsize=(1.6 * len(scales) + 1.5, 3.2), dpi=120)
    ax = fig.add_subplot(1, 1, 1)
    width = 0.8 / len(learners)
    colors = ["#7f7f7f", "#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd"]
    for j, lab in enumerate(learners):
        means, ses = [], []
        for s in scales:
            col = ratings_table(answers, s, learners).get(lab)
            vals = col.to_numpy() if col is not None else np.zeros(0)
            means.append(float(np.mean(vals)) if vals.size else np.nan)
            ses.append(float(np.std(vals, ddof=1) / np.sqrt(vals.size)) if vals.size > 1 else 0.0)
        xs = np.arange(len(scales)) + (j - (len(learners) - 1) / 2) * width
        ax.bar(xs, means, width, yerr=ses, capsize=3, label=lab, color=colors[j % len(colors)])
    ax.set_xticks(np.arange(len(scales)), list(scales))
    ax.set_ylim(1, points)
    ax.set_ylabel(f"rating (1-{points})")
    ax.legend(frameon=False, ncols=len(learners), loc="upper center", bbox_to_anchor=(0.5, 1.15))
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------ any ratings table

#: The columns of a ratings table (:func:`read_ratings`), and the kit's own names for them.
RATINGS_COLUMNS = ("participant", "condition", "scale", "score")
_ALIASES = {"condition": ("label", "learner"), "score": ("value",)}


def read_ratings(
    path: str | Path, conditions: Sequence[str] | None = None
) -> tuple[pd.DataFrame, list[str], list[str]]:
    """A ratings table (CSV or Parquet; one row per participant, condition, scale and score;
    the kit's ``answers.csv`` works too) as the answers :func:`analyse` takes, with its
    conditions (in ``conditions``' order, else first appearance) and scales."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"ratings {str(p)!r}: no such file")
    try:
        df = pd.read_parquet(p) if p.suffix == ".parquet" else pd.read_csv(p)
    except (ValueError, OSError, pd.errors.ParserError) as exc:
        raise ConfigError(f"ratings {str(p)!r}: cannot read it ({exc})") from None
    cols = {}
    for c in RATINGS_COLUMNS:
        names = (c, *_ALIASES.get(c, ()))
        found = next((n for n in names if n in df.columns), None)
        if found is None:
            raise ConfigError(
                f"ratings {str(p)!r}: no column {c!r} (need {', '.join(RATINGS_COLUMNS)}; "
                f"got {', '.join(map(str, df.columns))})"
            )
        cols[c] = found
    out = pd.DataFrame(
        {
            "participant": df[cols["participant"]].astype(str),
            "learner": df[cols["condition"]].astype(str),
            "scale": df[cols["scale"]].astype(str),
            "value": pd.to_numeric(df[cols["score"]], errors="coerce"),
        }
    )
    bad = out["value"].isna() | ~np.isfinite(out["value"].to_numpy(dtype=np.float64))
    if bad.any():
        row = int(np.flatnonzero(bad.to_numpy())[0])
        raise ConfigError(
            f"ratings {str(p)!r}: row {row + 2}: score {df[cols['score']].iloc[row]!r} is not "
            "a finite number"
        )
    seen = list(dict.fromkeys(out["learner"]))
    if conditions is not None:
        conditions = [c.strip() for c in conditions]
        missing = [c for c in conditions if c not in seen]
        if missing:
            raise ConfigError(
                f"ratings {str(p)!r}: no condition {missing[0]!r} (the table has {', '.join(seen)})"
            )
        seen = conditions
    if len(seen) < 2:
        raise ConfigError(f"ratings {str(p)!r}: the comparison needs at least two conditions")
    return out, seen, list(dict.fromkeys(out["scale"]))


def analyse_file(
    path: str | Path,
    *,
    conditions: Sequence[str] | None = None,
    figure_out: str | Path | None = None,
    points: int | None = None,
) -> tuple[dict[str, Any], str, Path | None]:
    """:func:`analyse` of a ratings file: the statistics, their text and the figure written."""
    answers, conds, scales = read_ratings(path, conditions)
    stats = analyse(answers, conds, scales)
    stats["source"] = str(path)
    fig_path = None
    if figure_out is not None:
        fig_path = Path(figure_out)
        if fig_path.suffix not in (".png", ".svg", ".pdf"):
            raise ConfigError(f"figure {str(fig_path)!r}: give a .png, .svg or .pdf file")
        top = points or int(max(7, np.ceil(float(answers["value"].max()))))
        figure(answers, conds, scales, top).savefig(fig_path)
    return stats, format_statistics(stats), fig_path


def _p(v: float | None) -> str:
    if v is None:
        return "undefined"
    return "< .001" if v < 0.001 else f"{v:.3f}"


def _n(v: float | None, fmt: str = ".2f") -> str:
    return "undefined" if v is None else format(v, fmt)


def omnibus_lines(sc: dict[str, Any]) -> list[str]:
    """What the omnibus tests of one scale found, in words (the experimenter page's too)."""
    lines = []
    a = sc.get("rm_anova")
    if a is not None:
        head = f"RM-ANOVA F({_n(a['ddof1'], 'g')}, {_n(a['ddof2'], 'g')}) = {_n(a['F'])}, "
        head += f"p = {_p(a['p_unc'])}, generalised eta^2 = {_n(a['ng2'])}"
        if sc.get("omnibus") == "rm_anova_uncorrected":
            head += (
                " (uncorrected: Mauchly's test and the Greenhouse-Geisser correction are "
                "undefined on these data; read the Friedman test)"
            )
        else:
            sph = a.get("sphericity")
            head += (
                f"; Mauchly W = {_n(a['mauchly_w'])}, p = {_p(a['mauchly_p'])} (sphericity "
                f"{'holds' if sph else 'violated' if sph is not None else 'untested'}); "
                f"Greenhouse-Geisser eps = {_n(a['eps_gg'])}, corrected p = {_p(a['p_gg_corr'])}"
            )
        lines.append(head)
    f = sc.get("friedman")
    if f is not None:
        lines.append(
            f"Friedman Q({_n(f['ddof'], 'g')}) = {_n(f['Q'])}, p = {_p(f['p_unc'])}, "
            f"Kendall's W = {_n(f['kendall_w'])}"
        )
    return lines


def format_statistics(stats: dict[str, Any]) -> str:
    """The statistics as text: per scale the descriptives, both omnibus tests and the post-hoc
    table (paired t with Holm, Wilcoxon with Holm, d_z, rank-biserial r)."""
    out = [f"conditions: {', '.join(stats['learners'])}"]
    for name, sc in stats["scales"].items():
        out.append("")
        out.append(f"{name} (n = {sc['n']} complete participants)")
        out.append(
            "  "
            + "; ".join(
                f"{lab} {_n(d['mean'])} +- {_n(d['se'])}" for lab, d in sc["descriptives"].items()
            )
            + " (mean +- SE)"
        )
        if "pairwise" not in sc:
            out.append(f"  no tests: {sc.get('note', 'too few participants')}")
            continue
        out += [f"  {line}" for line in omnibus_lines(sc)]
        out.append("  pair          diff      t     p(Holm)   d_z    W      p(Holm)   r_rb")
        for r in sc["pairwise"]:
            out.append(
                f"  {r['A'] + '-' + r['B']:<12} {r['mean_diff']:>6.2f} {_n(r['t']):>7} "
                f"{_p(r['p_t_holm']):>9} {_n(r['d_z']):>6} {_n(r['wilcoxon_w'], 'g'):>6} "
                f"{_p(r['p_wilcoxon_holm']):>9} {_n(r['rank_biserial']):>6}"
            )
    return "\n".join(out)
