"""The report: figures, tables, claims and manifest as a self-contained HTML folder (private).

``build_report(results_folder, out)`` reads ``results.parquet``, ``manifest.json`` and (if
present) ``theory.json`` and never recomputes a cell. Layout of the report folder::

    index.html                 opens from disk, inline CSS, figures as relative files
    figures/<task>[-n].png|svg belief in the true reward (left), entropy (right) vs beta
    tables/summary.csv         mean and standard error per task setting, learner, beta
    tables/claims.csv          the claims table (see ``_claims``)
    tables/theory.csv          the theory checks
    manifest.json              the run's manifest (copied)
"""

from __future__ import annotations

import html
import json
import math
import re
from pathlib import Path
from typing import Any

from .._errors import ConfigError
from ._claims import GROUP_COLUMNS, compute_claims, setting_label, theory_claims
from ._compare import compared_section
from ._spec import METHODS
from ._store import ResultsStore, atomic_write_bytes

_COLORS = {
    "ours": "#d95f02",
    "noise": "#7570b3",
    "birl": "#1b9e77",
    "birl-optima": "#66a61e",
    "ideal": "#333333",
    "ours-robust": "#e7298a",
}
_METRICS = (("belief_true", "belief in true reward"), ("entropy", "entropy of belief"))

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;
max-width:1100px;padding:0 1em;color:#222}
h1{font-size:1.6em}h2{margin-top:1.8em;border-bottom:1px solid #ddd;padding-bottom:.2em}
table{border-collapse:collapse;font-size:.85em;margin:.6em 0}
th,td{border:1px solid #ccc;padding:.25em .5em;text-align:left;vertical-align:top}
th{background:#f4f4f4}td.num{text-align:right;font-variant-numeric:tabular-nums}
td.detail{font-size:.85em;color:#444;max-width:34em}
.reproduced,.holds{background:#e3f4e1}.not-reproduced,.violated{background:#fbe3e1}
.not-tested,.skipped,.counterexamples-found{background:#f5f0dc}
img{max-width:100%;border:1px solid #eee}
code{background:#f4f4f4;padding:0 .2em}small{color:#666}
"""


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


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-") or "task"


def _method_order(methods: Any) -> list[str]:
    known = [m for m in METHODS if m in set(methods)]
    return known + sorted(set(methods) - set(known))


def plot_group(summary: Any, title: str, stem: Path) -> list[Path]:
    """The paper's simulation figure for one task setting; writes ``stem``.png and .svg."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 3.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    for ax, (metric, label) in zip(axes, _METRICS, strict=True):
        if f"{metric}_mean" not in summary.columns:
            ax.set_visible(False)
            continue
        for m in _method_order(summary["method"]):
            s = summary[summary["method"] == m].sort_values("rationality")
            x = s["rationality"].to_numpy(float)
            y = s[f"{metric}_mean"].to_numpy(float)
            se = s[f"{metric}_se"].fillna(0.0).to_numpy(float)
            color = _COLORS.get(m)
            ax.plot(x, y, marker="o", ms=3, lw=1.6, color=color, label=METHODS.get(m, m))
            ax.fill_between(x, y - se, y + se, color=color, alpha=0.2, lw=0)
        ax.set_xlabel("rationality β")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if metric == "belief_true":  # the same axes in every figure, so settings compare
            ax.set_ylim(-0.02, 1.02)
        elif len(summary):  # up to the prior's entropy (beta = 0 is in every paper grid)
            ax.set_ylim(-0.03, 1.03 * max(1e-9, float(summary[f"{metric}_mean"].max())))
    axes[0].legend(fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=10)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    fig.savefig(paths[0], dpi=130)
    fig.savefig(paths[1], metadata={"Date": None})
    return paths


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
    fig.savefig(paths[1], metadata={"Date": None})
    return paths


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "–"
        return f"{v:.3g}" if (abs(v) < 1e-3 and v != 0) else f"{v:.4f}".rstrip("0").rstrip(".")
    return str(v)


def _html_table(df: Any, verdict_col: str | None = None) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns)
    body = []
    for _, row in df.iterrows():
        cls = ""
        if verdict_col and verdict_col in df.columns:
            cls = f' class="{_slug(str(row[verdict_col]).lower())}"'
        cells = []
        for c in df.columns:
            v = row[c]
            num = isinstance(v, int | float) and not isinstance(v, bool)
            if num:
                cells.append(f'<td class="num">{_fmt(v)}</td>')
            elif c == "detail":
                cells.append(f'<td class="detail">{html.escape(_fmt(v))}</td>')
            else:
                cells.append(f"<td>{html.escape(_fmt(v))}</td>")
        body.append(f"<tr{cls}>{''.join(cells)}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def load_theory(folder: Path) -> dict[str, Any] | None:
    """``theory.json`` of a results folder, or ``None``."""
    path = Path(folder) / "theory.json"
    if not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))


def resolve_results_folder(folder: str | Path) -> Path:
    """A results folder, or a report folder holding ``results/``."""
    p = Path(folder)
    # a report folder also holds a copy of the manifest: look for its results/ first
    if (p / "results" / "manifest.json").is_file():
        return p / "results"
    if (p / "manifest.json").is_file():
        return p
    raise ConfigError(f"{p}: not a results folder (no manifest.json) nor a report folder")


def build_report(results_folder: str | Path, out: str | Path | None = None) -> Path:
    """Write the report of a results folder into ``out``.

    ``results_folder`` is a results folder or a report folder holding ``results/``; ``out``
    defaults to that report folder (rebuilt in place), else to ``<results folder>/report``.

    Returns:
        the path of ``index.html``.
    """
    folder = resolve_results_folder(results_folder)
    if out is None:
        given = Path(results_folder)
        out = given if folder != given else folder / "report"
    out = Path(out)
    store = ResultsStore(folder)
    manifest = store.read_manifest()
    table = store.read_results()
    out.mkdir(parents=True, exist_ok=True)
    (out / "tables").mkdir(exist_ok=True)

    claims = compute_claims(table) if len(table) else None
    theory = load_theory(folder)
    theory_rows = theory.get("results", []) if theory else []
    theory_df = theory_claims(theory_rows) if theory_rows else None
    all_claims = claims
    if theory_df is not None and len(theory_df):
        import pandas as pd

        all_claims = theory_df if claims is None else pd.concat([claims, theory_df])
    if all_claims is not None:
        all_claims.to_csv(out / "tables" / "claims.csv", index=False)
    if theory_rows:
        import pandas as pd

        pd.DataFrame(theory_rows).to_csv(out / "tables" / "theory.csv", index=False)

    from ._study import split_study_rows, study_section

    sim_table, study_table = split_study_rows(table)
    sections = []
    figures_html = []
    if len(sim_table):
        summary = summary_table(sim_table)
        summary.to_csv(out / "tables" / "summary.csv", index=False)
        cols = [c for c in GROUP_COLUMNS if c in summary.columns]
        used: set[str] = set()
        for gkey, group in summary.groupby(cols, sort=True):
            gkey = gkey if isinstance(gkey, tuple) else (gkey,)
            info = dict(zip(cols, gkey, strict=True))
            label = setting_label(info.get("task_params", ""), info.get("generators", ""))
            stem = _slug(info["task"])
            i = 1
            while stem in used:
                i += 1
                stem = f"{_slug(info['task'])}-{i}"
            used.add(stem)
            png, svg = plot_group(group, f"{info['task']} {label}".strip(), out / "figures" / stem)
            n_reps = int(group["n"].max())
            show = group[["method", "rationality", "n", *_mean_se_cols(group)]].copy()
            show["method"] = [METHODS.get(m, m) for m in show["method"]]
            rows = sim_table
            for c in cols:
                rows = rows[rows[c] == info[c]]
            figures_html.append(
                f"<h3>{html.escape(info['task'])} <small>{html.escape(label)}</small></h3>"
                f"{_person_note(info['task'])}"
                f'<p><img src="figures/{png.name}" alt="{html.escape(info["task"])}"><br>'
                f"<small>{n_reps} repetitions; bands: ±1 standard error. "
                f'<a href="figures/{svg.name}">SVG</a></small></p>'
                f"<details><summary>numbers</summary>{_html_table(show)}</details>"
                + diagnostics_html(rows)
            )

        for task, tgroup in summary.groupby("task", sort=True):
            labels = _setting_labels(tgroup, cols)
            if len(labels) < 2:
                continue
            stem = f"{_slug(str(task))}-settings"
            png, svg = plot_settings(tgroup, labels, f"{task}: settings compared", stem, out)
            figures_html.append(
                f"<h3>{html.escape(str(task))}: settings compared</h3>"
                f'<p><img src="figures/{png.name}" alt="{html.escape(str(task))} settings"><br>'
                "<small>Each learner's belief in the true reward per setting (one colour per "
                f'setting, see the legend). <a href="figures/{svg.name}">SVG</a></small></p>'
            )

    sections.append(_header(manifest))
    sections.append(_verdict_summary(claims, theory_df))
    if claims is not None and len(claims):
        shown = claims.drop(columns=["detail"])
        sections.append(
            "<h2>Claims: simulations</h2><p>Effect: mean over repetitions of the per-repetition"
            " difference averaged over the β grid excluding β = 0 (where all learners coincide);"
            " SE over repetitions; two-sided paired Wilcoxon signed-rank p (verdict: claimed sign"
            " and p &lt; 0.05; <i>underpowered</i> below 6 repetitions) with the paired t-test p"
            " beside it; <i>by_beta</i>: at how many β &gt; 0 the mean difference has the"
            " claimed sign by more than twice its SE and 0.005. Shape claims: <i>rises</i> is"
            " the per-repetition Spearman correlation of belief with β; <i>approaches</i> the"
            " closing of the belief gap to Ideal between the first and the top β;"
            " <i>not confidently wrong</i> checks every β."
            ' <a href="tables/claims.csv">CSV</a> (with a detail column).</p>'
            + _html_table(shown, "verdict")
        )
    sections.append("<h2>Simulations</h2>" + ("".join(figures_html) or "<p>No results.</p>"))
    if len(study_table):
        sections.append(study_section(study_table, out))
    sections.append(compared_section(sim_table, manifest, out))
    sections.append(_theory_section(theory, theory_df))
    skipped = manifest.get("tasks_skipped", [])
    if skipped:
        import pandas as pd

        sections.append("<h2>Skipped tasks</h2>" + _html_table(pd.DataFrame(skipped)))
    sections.append(_manifest_section(manifest))
    if out.resolve() != folder.resolve():
        atomic_write_bytes(out / "manifest.json", store.manifest_path.read_bytes())
    doc = (
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        f"<title>choiceset report: {html.escape(str(manifest.get('name', '')))}</title>"
        f"<style>{_CSS}</style></head><body>{''.join(sections)}</body></html>\n"
    )
    index = out / "index.html"
    atomic_write_bytes(index, doc.encode("utf-8"))
    return index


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
    for (m, b), g in rows.groupby(["method", "rationality"], sort=True):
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
            + _html_table(alt)
            + "</details>"
        )
    maps = map_by_beta(rows)
    if len(maps):
        parts.append(
            "<details><summary>why: MAP hypothesis per β</summary>"
            + _html_table(maps)
            + "</details>"
        )
    bs = birl_size_table(rows)
    if len(bs):
        parts.append(
            "<details><summary>BIRL's normaliser: belief vs the size of its random set"
            "</summary><p><small>BIRL compares each demonstration with the planner's optimum"
            " for every hypothesis plus a random feasible set (<code>model.random_inputs</code>"
            ", by default |Xi_H| trajectories); the same demonstrations with nested random sets"
            " of other sizes:</small></p>" + _html_table(bs) + "</details>"
        )
    return "".join(parts)


def _mean_se_cols(df: Any) -> list[str]:
    return [c for c in df.columns if c.endswith("_mean") or c.endswith("_se")]


def _verdict_summary(claims: Any, theory_df: Any) -> str:
    """One paragraph: how many of all simulation claims reproduced, and the theory verdicts."""
    parts = []
    if claims is not None and len(claims):
        counts = claims["verdict"].value_counts()
        ok = int(counts.get("reproduced", 0))
        rest = ", ".join(
            f"{int(counts[v])} {html.escape(str(v))}" for v in counts.index if v != "reproduced"
        )
        parts.append(
            f"<b>Simulation claims:</b> {ok} of {len(claims)} reproduced"
            + (f" ({rest})" if rest else "")
            + "."
        )
        failed = claims[claims["verdict"] != "reproduced"]
        if len(failed):
            items = "".join(
                f"<li>{html.escape(str(r['task']))}"
                + (f" <small>{html.escape(str(r['setting']))}</small>" if r["setting"] else "")
                + f": {html.escape(str(r['claim']))}: <i>{html.escape(str(r['verdict']))}</i>"
                f" <small>{html.escape(str(r['detail']))}</small></li>"
                for _, r in failed.iterrows()
            )
            parts.append(f"<ul>{items}</ul>")
    if theory_df is not None and len(theory_df):
        counts = theory_df["verdict"].value_counts()
        text = ", ".join(f"{n} {html.escape(str(v))}" for v, n in counts.items())
        parts.append(f"<b>Theory checks:</b> {len(theory_df)} ({text}).")
    return f"<div><p>{' '.join(parts)}</p></div>" if parts else ""


def _header(m: dict[str, Any]) -> str:
    wall = m.get("wall_s")
    return (
        f"<h1>choiceset report: {html.escape(str(m.get('name', '')))}</h1>"
        f"<p>Spec <code>{html.escape(str(m.get('spec_source', '')))}</code>, "
        f"{m.get('cells_total', '?')} cells ({m.get('cells_computed', '?')} computed by the last"
        f" run, {m.get('cells_reused', '?')} reused), status {html.escape(str(m.get('status')))}"
        + (f", wall time {wall:.1f} s" if isinstance(wall, int | float) else "")
        + f", engine {html.escape(str(m.get('engine')))} with {m.get('jobs')} job(s)."
        ' <a href="manifest.json">manifest.json</a></p>'
    )


def _theory_section(theory: dict[str, Any] | None, theory_df: Any) -> str:
    if theory is None:
        return "<h2>Claims: theory</h2><p>Not run for this results folder.</p>"
    if theory.get("status") != "ok":
        reason = html.escape(str(theory.get("reason", "")))
        return f"<h2>Claims: theory</h2><p class='skipped'>Not available: {reason}</p>"
    if theory_df is None or not len(theory_df):
        return "<h2>Claims: theory</h2><p>The theory checks returned no results.</p>"
    cfg = theory.get("config", {})
    df = theory_df[["claim", "setting", "n", "verdict", "detail"]].rename(columns={"n": "worlds"})
    return (
        "<h2>Claims: theory (Propositions 1-4, coffee example)</h2><p><small>"
        f"run_theory_checks(num_worlds="
        f"{cfg.get('num_worlds')}, seed={cfg.get('seed')}); "
        '<a href="tables/theory.csv">CSV</a></small></p>' + _html_table(df, "verdict")
    )


def _manifest_section(m: dict[str, Any]) -> str:
    total = m.get("timings", {}).get("total", {})
    facts = {
        "hyperparameters (defaults resolved)": m.get("hyperparameters", {}),
        "versions": m.get("versions", {}),
        "machine": m.get("machine", {}),
        "seeds": m.get("seeds", {}),
        "summed cell timings (s)": {k: round(v, 3) for k, v in total.items()},
        "started": m.get("started"),
        "finished": m.get("finished"),
    }
    text = html.escape(json.dumps(facts, indent=2, default=str))
    return f"<h2>Run manifest</h2><pre>{text}</pre>"
