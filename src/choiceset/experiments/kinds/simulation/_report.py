"""The simulation's report section (private): the paper's simulation figure per task
setting (belief in the true reward and entropy against beta), the numbers, the "why"
diagnostics, the settings figure and ``tables/summary.csv``."""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ...._errors import ConfigError
from ...._figures import save_svg
from ..._claims import GROUP_COLUMNS, setting_label
from ..._kinds import ReportContext
from ..._report import html_table, slug
from ..._spec import METHODS
from ..._styles import learner_color, overlapping, plot_learner
from ._claims import TRUTH_COLUMN, pool_truths
from ._compare import compared_section

_METRICS = (("belief_true", "belief in true reward"), ("entropy", "entropy of belief"))

#: What the simulation's claims mean (shown above the claims table).
CLAIMS_NOTE = (
    "<p><b>Simulation claims.</b> Effect: mean over repetitions of the per-repetition"
    " difference averaged over the β grid excluding β = 0 (where all learners coincide);"
    " SE over repetitions; two-sided paired Wilcoxon signed-rank p (verdict: claimed sign,"
    " ranks pointing the same way, and p &lt; 0.05; <i>underpowered</i> below 6"
    " repetitions) with the paired t-test p beside it; claims on the log belief in the"
    " truth, a proper score, are about its mean and their verdict is the t-test's (the"
    " detail gives the Wilcoxon p, the median and in how many units Ours is better);"
    " <i>by_beta</i>: at how many β &gt; 0 the mean difference has the"
    " claimed sign by more than twice its SE and 0.005. Shape claims: <i>rises</i> is"
    " the per-repetition Spearman correlation of belief with β; <i>approaches</i> the"
    " closing of the belief gap to Ideal between the first and the top β;"
    " <i>not confidently wrong</i> checks every β. Where the truth is permuted (setting"
    " <i>truth permuted over H hypotheses</i>) the"
    " repetitions are (truth, repetition) units pooled over the truths, and five claims on"
    " proper scores are added: log belief in the truth against the prior, Noise and BIRL, the"
    " MAP hit rate at the top β, and the share of Ideal's belief (docs/experiments.md)."
    " There a claim about Ours that a fixed answer could pass (a comparison with another"
    " learner, approaching Ideal, the share of Ideal) also needs Ours' score to beat the best"
    " fixed answer's (a learner that answers one hypothesis whatever the data), by the same"
    " test; the detail says when it does not.</p>"
)


def simulation_section(ctx: ReportContext) -> str:
    """The report's simulation section: one figure, numbers and diagnostics per task setting,
    a settings figure per task with several settings, and the pictures of what the learners
    compared; writes ``tables/summary.csv`` and the figures."""
    sim_table, out = ctx.rows, ctx.out
    pooled = pool_truths(sim_table)
    figures_html = _setting_figures(pooled, out) if len(sim_table) else []
    if len(sim_table) and "truth_permuted" in pooled.columns:
        per_truth_table(pooled).to_csv(out / "tables" / "truths.csv", index=False)
    return (
        "<h2>Simulations</h2>"
        + ("".join(figures_html) or "<p>No results.</p>")
        + compared_section(pooled, ctx.manifest, out)  # one picture per setting, not per truth
    )


def _setting_figures(sim_table: Any, out: Path) -> list[str]:
    summary = summary_table(sim_table)
    summary.to_csv(out / "tables" / "summary.csv", index=False)
    cols = [c for c in GROUP_COLUMNS if c in summary.columns]
    used: set[str] = set()
    figures_html = []
    for gkey, group in summary.groupby(cols, sort=True):
        gkey = gkey if isinstance(gkey, tuple) else (gkey,)
        info = dict(zip(cols, gkey, strict=True))
        rows = sim_table
        for c in cols:
            rows = rows[rows[c] == info[c]]
        figures_html.append(_setting_figure(group, info, rows, used, out))
    for task, tgroup in summary.groupby("task", sort=True):
        labels = _setting_labels(tgroup, cols)
        if len(labels) < 2:
            continue
        stem = f"{slug(str(task))}-settings"
        png, svg = plot_settings(tgroup, labels, f"{task}: settings compared", stem, out)
        figures_html.append(
            f"<h3>{html.escape(str(task))}: settings compared</h3>"
            f'<p><img src="figures/{png.name}" alt="{html.escape(str(task))} settings"><br>'
            "<small>Each learner's belief in the true reward per setting (one colour per "
            f'setting, see the legend). <a href="figures/{svg.name}">SVG</a></small></p>'
        )
    return figures_html


def _setting_figure(group: Any, info: dict[str, Any], rows: Any, used: set[str], out: Path) -> str:
    label = setting_label(info.get("task_params", ""), info.get("generators", ""))
    stem = slug(info["task"])
    i = 1
    while stem in used:
        i += 1
        stem = f"{slug(info['task'])}-{i}"
    used.add(stem)
    permuted = "truth_permuted" in rows.columns and bool(rows["truth_permuted"].any())
    units = "repetitions"
    if permuted:
        n_t = int(rows[TRUTH_COLUMN].nunique())
        label = "; ".join(x for x in (label, f"truth permuted over {n_t} hypotheses") if x)
        units = "(truth, repetition) units"
    png, svg = plot_group(group, f"{info['task']} {label}".strip(), out / "figures" / stem)
    n_reps = int(group["n"].max())
    show = group[["method", "rationality", "n", *_mean_se_cols(group)]].copy()
    show["method"] = [METHODS.get(m, m) for m in show["method"]]
    return (
        f"<h3>{html.escape(info['task'])} <small>{html.escape(label)}</small></h3>"
        f"{_person_note(info['task'])}"
        f'<p><img src="figures/{png.name}" alt="{html.escape(info["task"])}"><br>'
        f"<small>{n_reps} {units}, averaged over truths where the truth is permuted; bands: ±1"
        f' standard error. <a href="figures/{svg.name}">SVG</a></small></p>'
        + (_per_truth_html(rows) if permuted else "")
        + f"<details><summary>numbers</summary>{html_table(show)}</details>"
        + diagnostics_html(rows)
    )


def per_truth_table(rows: Any) -> Any:
    """Per setting, truth and learner (rows pooled by :func:`pool_truths`): the mean belief in
    the truth and MAP hit rate at the top beta, the mean log belief over beta > 0 and the log
    belief of the flat prior, over the truth's repetitions."""
    import numpy as np
    import pandas as pd

    sub = rows[rows["truth_permuted"].astype(bool)] if "truth_permuted" in rows else rows
    if not len(sub):
        return pd.DataFrame()
    keys = [c for c in GROUP_COLUMNS if c in sub.columns]
    out = []
    for gkey, g in sub.groupby([*keys, TRUTH_COLUMN, "method"], sort=True):
        info = dict(zip([*keys, TRUTH_COLUMN, "method"], gkey, strict=True))
        top = g[g["rationality"] == g["rationality"].max()]
        pos = g[g["rationality"] > 0]
        row = {**info, "n": int(top["repetition"].nunique())}
        row["belief_top"] = float(top["belief_true"].mean())
        if "map_hit" in g:
            row["map_hit_top"] = float(top["map_hit"].mean())
        if "log_belief" in g and len(pos):
            row["log_belief_mean"] = float(pos["log_belief"].mean())
        if "n_hypotheses" in g:
            row["log_prior"] = float(-np.log(g["n_hypotheses"].max()))
        out.append(row)
    return pd.DataFrame(out)


def _per_truth_html(rows: Any) -> str:
    """The per-truth table of one setting: belief in the truth at the top beta per truth and
    learner (the table the claims average), and the proper scores per truth (collapsed)."""
    table = per_truth_table(rows)
    if not len(table):
        return ""
    table["learner"] = [METHODS.get(m, m) for m in table["method"]]
    order = [METHODS.get(m, m) for m in _method_order(table["method"])]
    wide = table.pivot(index=TRUTH_COLUMN, columns="learner", values="belief_top")[order]
    wide = wide.reset_index()
    wide.columns = ["truth", *order]
    long = table.drop(columns=[c for c in (*GROUP_COLUMNS, "method") if c in table.columns])
    cols = ["truth", "learner", *[c for c in long.columns if c not in ("truth", "learner")]]
    return (
        "<p><b>Per truth</b>: mean belief in the true reward at the top β, for each true"
        " hypothesis (index into the task's hypotheses); the claims and the figure average"
        ' over the truths. <a href="tables/truths.csv">CSV</a></p>'
        + html_table(wide)
        + "<details><summary>per truth: MAP hit rate, mean log belief (β &gt; 0) and the"
        " prior's log belief</summary>"
        + html_table(long[cols].rename(columns={TRUTH_COLUMN: "truth"}))
        + "</details>"
    )


def summary_table(table: Any) -> Any:
    """Mean, standard error (ddof=1) and n over repetitions per setting, learner and beta."""
    import numpy as np

    cols = [c for c in GROUP_COLUMNS if c in table.columns]
    keys = [*cols, "method", "rationality"]
    parts = []
    for metric, _ in _METRICS:
        if metric not in table.columns:
            continue
        g = table.groupby(keys, sort=True)[metric]
        agg = g.agg(["mean", "std", "count"])
        agg[f"{metric}_se"] = agg["std"] / np.sqrt(agg["count"])
        agg = agg.rename(columns={"mean": f"{metric}_mean", "count": "n"}).drop(columns="std")
        parts.append(agg)
    if not parts:
        raise ConfigError("results table has neither 'belief_true' nor 'entropy' columns")
    out = parts[0]
    for p in parts[1:]:
        out = out.join(p.drop(columns="n"))
    return out.reset_index()


def _method_order(methods: Any) -> list[str]:
    known = [m for m in METHODS if m in set(methods)]
    return known + sorted(set(methods) - set(known))


def plot_group(summary: Any, title: str, stem: Path) -> list[Path]:
    """The paper's simulation figure for one task setting; writes ``stem``.png and .svg."""
    fig = draw_group(summary, title)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    fig.savefig(paths[0], dpi=130)
    save_svg(fig, paths[1])
    return paths


def draw_group(summary: Any, title: str = "") -> Any:
    """The figure of :func:`plot_group`: belief in the true reward and entropy against beta,
    one style per learner; a curve on top of another is dashed with hollow markers."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 3.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    for ax, (metric, label) in zip(axes, _METRICS, strict=True):
        if f"{metric}_mean" not in summary.columns:
            ax.set_visible(False)
            continue
        values = summary[f"{metric}_mean"].to_numpy(float)
        span = float(np.nanmax(values) - np.nanmin(values)) if np.isfinite(values).any() else 1.0
        drawn: dict[str, np.ndarray] = {}
        for m in _method_order(summary["method"]):
            s = summary[summary["method"] == m].sort_values("rationality")
            x = s["rationality"].to_numpy(float)
            y = s[f"{metric}_mean"].to_numpy(float)
            se = s[f"{metric}_se"].fillna(0.0).to_numpy(float)
            name = METHODS.get(m, m)
            plot_learner(ax, m, name, x, y, overlapping(y, drawn, span or 1.0))
            drawn[name] = y
            ax.fill_between(x, y - se, y + se, color=learner_color(m), alpha=0.15, lw=0)
        ax.set_xlabel("rationality β")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if metric == "belief_true":  # the same axes in every figure, so settings compare
            ax.set_ylim(-0.02, 1.02)
        elif len(summary):  # up to the prior's entropy (beta = 0 is in every paper grid)
            ax.set_ylim(-0.03, 1.03 * max(1e-9, float(summary[f"{metric}_mean"].max())))
    for ax in axes:  # both panels: a curve may lie on another in one panel only
        if ax.get_visible():
            ax.legend(fontsize=7, frameon=False)
    fig.suptitle(title, fontsize=10)
    return fig


def _setting_labels(group: Any, cols: list[str]) -> dict[tuple[Any, ...], str]:
    """Short readable label per setting of one task (``default`` for the defaults)."""
    keys = [c for c in cols if c != "task"]
    out: dict[tuple[Any, ...], str] = {}
    for gkey, _ in group.groupby(keys, sort=True):
        gkey = gkey if isinstance(gkey, tuple) else (gkey,)
        info = dict(zip(keys, gkey, strict=True))
        label = setting_label(info.get("task_params", ""), info.get("generators", ""))
        out[gkey] = label or "default"
    return out


def plot_settings(
    summary: Any, labels: dict[tuple[Any, ...], str], title: str, stem: str, out: Path
) -> list[Path]:
    """One panel per learner: belief in the true reward vs beta, one line per setting."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    methods = [m for m in _method_order(summary["method"]) if m != "ideal"] or ["ideal"]
    keys = [c for c in GROUP_COLUMNS if c in summary.columns and c != "task"]
    fig = Figure(figsize=(4.2 * len(methods) + 2.5, 3.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(methods), squeeze=False)[0]
    cmap = [f"C{i}" for i in range(10)]
    for ax, m in zip(axes, methods, strict=True):
        sub = summary[summary["method"] == m]
        for i, (gkey, label) in enumerate(labels.items()):
            sel = sub
            for c, v in zip(keys, gkey, strict=True):
                sel = sel[sel[c] == v]
            sel = sel.sort_values("rationality")
            ax.plot(
                sel["rationality"].to_numpy(float),
                sel["belief_true_mean"].to_numpy(float),
                marker="o",
                ms=3,
                lw=1.4,
                color=cmap[i % 10],
                label=label if len(label) < 70 else label[:67] + "...",
            )
        ax.set_title(METHODS.get(m, m), fontsize=9)
        ax.set_xlabel("rationality β")
        ax.set_ylabel("belief in true reward")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    fig.legend(
        *axes[0].get_legend_handles_labels(), loc="outside right center", fontsize=6, frameon=False
    )
    fig.suptitle(title, fontsize=10)
    path = out / "figures" / stem
    path.parent.mkdir(parents=True, exist_ok=True)
    paths = [path.with_suffix(".png"), path.with_suffix(".svg")]
    fig.savefig(paths[0], dpi=130)
    save_svg(fig, paths[1])
    return paths


def _person_note(task: str) -> str:
    """Which simulated person a task id uses (the ``-intended`` variants are the paper's)."""
    if "-intended-" in task:
        note = (
            "Simulated person: <b>the paper's</b>: always aims at the true reward (a limited "
            "run of the true hypothesis' controller); the demonstrations do not change with "
            "β, which enters only the learners."
        )
    else:
        note = (
            "Simulated person: Boltzmann-rational picks from their limited choice set (their "
            "demonstrations improve with β)."
        )
    return f"<p><small>{note}</small></p>"


def _parse(text: Any) -> dict[str, Any]:
    if not isinstance(text, str) or not text:
        return {}
    try:
        out = json.loads(text)
    except ValueError:
        return {}
    return out if isinstance(out, dict) else {}


def alternative_diagnostics(rows: Any) -> Any:
    """Per learner, kind of alternative and beta: what the alternatives are, measured with the
    hidden person (``alt_stats`` of the rows): the fraction whose true reward beats the
    demonstration, and the person's best run, and the share of the partition mass under the
    true reward."""
    import pandas as pd

    if "alt_stats" not in rows.columns:
        return pd.DataFrame()
    acc: dict[tuple[str, float, str], list[float]] = {}
    for _, r in rows.iterrows():
        stats_ = _parse(r["alt_stats"])
        t = int(r["true_index"]) if "true_index" in rows.columns else 0
        for kind, d in stats_.items():
            a = acc.setdefault((r["method"], float(r["rationality"]), kind), [0, 0, 0, 0.0, 0])
            a[0] += d.get("n", 0)
            a[1] += d.get("beats_demo", 0)
            a[2] += d.get("beats_best", 0)
            mass = d.get("mass", [])
            a[3] += mass[t] if t < len(mass) else math.nan
            a[4] += 1
    out = []
    for (m, b, kind), (n, bd, bb, mass, k) in sorted(acc.items()):
        out.append(
            {
                "learner": METHODS.get(m, m),
                "beta": b,
                "kind": kind,
                "alternatives": n,
                "beats demo": bd / n if n and kind != "demo" else math.nan,
                "beats best run": bb / n if n and kind != "demo" else math.nan,
                "mass under true reward": mass / k if k else math.nan,
            }
        )
    return pd.DataFrame(out)


def map_by_beta(rows: Any) -> Any:
    """Per learner and beta: the MAP hypotheses over repetitions (``index: count``)."""
    import pandas as pd

    if "map_index" not in rows.columns:
        return pd.DataFrame()
    out = []
    by = ["method", "rationality"]
    if "truth_permuted" in rows.columns and bool(rows["truth_permuted"].any()):
        by = [TRUTH_COLUMN, *by]  # the truth permuted: the MAPs of each truth
    for gkey, g in rows.groupby(by, sort=True):
        m, b = gkey[-2:]
        counts = g["map_index"].value_counts().sort_index()
        out.append(
            {
                "learner": METHODS.get(m, m),
                "beta": float(b),
                "MAP hypotheses (index: repetitions)": ", ".join(
                    f"{int(i)}: {int(c)}" for i, c in counts.items()
                ),
                "true": int(g["true_index"].iloc[0]) if "true_index" in g else "",
            }
        )
    return pd.DataFrame(out)


def birl_size_table(rows: Any) -> Any:
    """BIRL's mean belief in the true reward per beta for random sets of several sizes."""
    import pandas as pd

    if "birl_size_belief" not in rows.columns:
        return pd.DataFrame()
    b = rows[rows["method"] == "birl"]
    acc: dict[tuple[float, int], list[float]] = {}
    for _, r in b.iterrows():
        for size, v in _parse(r["birl_size_belief"]).items():
            acc.setdefault((float(r["rationality"]), int(size)), []).append(float(v))
    if not acc:
        return pd.DataFrame()
    df = pd.DataFrame(
        [{"beta": k[0], "size": k[1], "belief": sum(v) / len(v)} for k, v in acc.items()]
    )
    wide = df.pivot(index="beta", columns="size", values="belief")
    wide.columns = [f"random set {c}" for c in wide.columns]
    return wide.reset_index()


def diagnostics_html(rows: Any) -> str:
    """The "why" tables of one task setting (collapsed)."""
    parts = []
    alt = alternative_diagnostics(rows)
    if len(alt):
        betas = sorted(alt["beta"].unique())
        keep = [b for b in betas if b > 0]
        pick = sorted({keep[0], keep[len(keep) // 2], keep[-1]}) if keep else betas
        alt = alt[alt["beta"].isin(pick)]
        parts.append(
            "<details><summary>why: the alternatives each learner compares with</summary><p>"
            "<small>Measured by the harness with the hidden person (no learner sees this): "
            "the fraction of each kind of alternative whose true reward beats the "
            "demonstration, and the best run in the person's choice set (an alternative that "
            "beats the person's best is one they could not have produced), and the share of "
            "the partition function under the true reward.</small></p>"
            + html_table(alt)
            + "</details>"
        )
    maps = map_by_beta(rows)
    if len(maps):
        parts.append(
            "<details><summary>why: MAP hypothesis per β</summary>"
            + html_table(maps)
            + "</details>"
        )
    bs = birl_size_table(rows)
    if len(bs):
        parts.append(
            "<details><summary>BIRL's normaliser: belief vs the size of its random set"
            "</summary><p><small>BIRL compares each demonstration with the planner's optimum"
            " for every hypothesis plus a random feasible set (<code>model.random_inputs</code>"
            ", by default |Xi_H| trajectories); the same demonstrations with nested random sets"
            " of other sizes:</small></p>" + html_table(bs) + "</details>"
        )
    return "".join(parts)


def _mean_se_cols(df: Any) -> list[str]:
    return [c for c in df.columns if c.endswith("_mean") or c.endswith("_se")]
