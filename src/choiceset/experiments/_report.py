"""The report core (private): a self-contained HTML folder with the run's header, the claims
of every kind of work, each kind's own section, the skipped tasks and the manifest; and the
HTML helpers the kinds draw their sections with.

``build_report(results_folder, out)`` reads ``results.parquet`` and ``manifest.json`` (and
each kind whatever else it saved, e.g. ``theory.json``) and never recomputes a cell. Layout of
the report folder::

    index.html                 opens from disk, inline CSS, figures as relative files
    figures/                   the kinds' figures (e.g. <task>[-n].png|svg of the simulation)
    tables/claims.csv          the claims table (every kind's claims)
    tables/<kind tables>.csv   e.g. summary.csv (simulation), study.csv, theory.csv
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
from ._claims import folder_claims
from ._kinds import ReportContext, kinds, split_rows
from ._store import ResultsStore, atomic_write_bytes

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


def slug(text: str) -> str:
    """A file-name-safe form of ``text``."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-") or "task"


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "–"
        return f"{v:.3g}" if (abs(v) < 1e-3 and v != 0) else f"{v:.4f}".rstrip("0").rstrip(".")
    return str(v)


def html_table(df: Any, verdict_col: str | None = None) -> str:
    """An HTML table of a DataFrame (rows coloured by ``verdict_col``'s value)."""
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns)
    body = []
    for _, row in df.iterrows():
        cls = ""
        if verdict_col and verdict_col in df.columns:
            cls = f' class="{slug(str(row[verdict_col]).lower())}"'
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
    parts = split_rows(table)
    claims, extra = _claims(parts, folder)
    _write_claims(claims, extra, out)
    sections = [_header(manifest), _verdict_summary(claims, extra), _claims_table(claims)]
    for kind in kinds():
        rows = parts.get(kind.name, table.iloc[0:0])
        sections.append(kind.report(ReportContext(rows, folder, out, manifest)))
    skipped = manifest.get("tasks_skipped", [])
    if skipped:
        import pandas as pd

        sections.append("<h2>Skipped tasks</h2>" + html_table(pd.DataFrame(skipped)))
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


def _claims(parts: dict[str, Any], folder: Path) -> tuple[Any, Any]:
    """``(claims of the rows, claims read from the folder)``: every kind's, or ``None``."""
    import pandas as pd

    frames = []
    for kind in kinds():
        if kind.name in parts:
            got = kind.claims(parts[kind.name])
            if got is not None:
                frames.append(got)
    frames = [f for f in frames if len(f)] or frames[:1]
    claims = None
    if frames:
        claims = frames[0] if len(frames) == 1 else pd.concat(frames, ignore_index=True)
    return claims, folder_claims(folder)


def _write_claims(claims: Any, extra: Any, out: Path) -> None:
    """``tables/claims.csv``: the rows' claims, then the folder's."""
    import pandas as pd

    both = [c for c in (claims, extra) if c is not None and len(c)]
    if both:
        pd.concat(both).to_csv(out / "tables" / "claims.csv", index=False)
    elif claims is not None:
        claims.to_csv(out / "tables" / "claims.csv", index=False)


def _claims_table(claims: Any) -> str:
    """The claims of the rows with every kind's note on what its claims mean."""
    if claims is None or not len(claims):
        return ""
    notes = "".join(k.claims_note for k in kinds())
    return (
        "<h2>Claims</h2>"
        + notes
        + '<p><a href="tables/claims.csv">CSV</a> (with a detail column).</p>'
        + html_table(claims.drop(columns=["detail"]), "verdict")
    )


#: Verdicts that count as a claim holding.
PASSING = ("reproduced", "holds")


def _verdict_summary(claims: Any, extra: Any) -> str:
    """One paragraph per heading (the kinds' ``claims_label``): how many claims hold, and the
    list of those that do not."""
    import pandas as pd

    both = [c for c in (claims, extra) if c is not None and len(c)]
    if not both:
        return ""
    every = pd.concat(both, ignore_index=True)
    labels = _labels(every)
    parts = []
    for label in dict.fromkeys(labels):
        group = every[[lb == label for lb in labels]]
        counts = group["verdict"].value_counts()
        ok = int(sum(counts.get(v, 0) for v in PASSING))
        rest = ", ".join(
            f"{int(counts[v])} {html.escape(str(v))}" for v in counts.index if v not in PASSING
        )
        parts.append(
            f"<b>{html.escape(label)}:</b> {ok} of {len(group)} hold"
            + (f" ({rest})" if rest else "")
            + "."
        )
        failed = group[~group["verdict"].isin(PASSING)]
        if len(failed):
            parts.append(f"<ul>{''.join(_failed_item(r) for _, r in failed.iterrows())}</ul>")
    return f"<div><p>{' '.join(parts)}</p></div>"


def _labels(claims: Any) -> list[str]:
    """The heading of each claims row: the ``claims_label`` of the kind that made it (found by
    its ``task`` column: a kind whose claims are not about tasks sets ``claims_task``)."""
    by_task = {k.claims_task: k.claims_label for k in kinds() if k.claims_task}
    default = next((k.claims_label for k in kinds() if k.entry_label), "Claims")
    return [by_task.get(str(t), default) for t in claims["task"]]


def _failed_item(r: Any) -> str:
    return (
        f"<li>{html.escape(str(r['task']))}"
        + (f" <small>{html.escape(str(r['setting']))}</small>" if r["setting"] else "")
        + f": {html.escape(str(r['claim']))}: <i>{html.escape(str(r['verdict']))}</i>"
        f" <small>{html.escape(str(r['detail']))}</small></li>"
    )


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
