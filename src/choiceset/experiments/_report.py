"""The report core (private): a self-contained HTML folder with the run's header, the claims
of every kind of work, each kind's own section, the skipped tasks and the manifest; and the
HTML helpers the kinds draw their sections with.

``build_report(results_folder, out)`` reads ``results.parquet`` and ``manifest.json`` (and
each kind whatever else it saved, e.g. ``theory.json``) and never recomputes a cell. The page
opens with the verdict by the paper's claims as a matrix (claims x tasks x people; each cell
links to its row of the claims table and, where the claim does not hold, to its explanation in
the docs), then each kind's section (the figures first), then the long tables and the manifest
collapsed. Layout of the report folder::

    index.html                 opens from disk, inline CSS, figures as relative files
    figures/                   the kinds' figures (e.g. <task>[-n].png|svg of the simulation)
    tables/claims.csv          the claims table (every kind's claims)
    tables/guard.csv           the fixed-answer guard (``_guard``): per setting and fixed
                               answer, the claims about Ours it passes (none, for a sound set)
    tables/<kind tables>.csv   e.g. summary.csv (simulation), study.csv, theory.csv
    manifest.json              the run's manifest (copied)
    docs/<name>.html           docs/reproduction.md and docs/theory.md rendered, where the
                               source tree's docs/ is found (the matrix links to them)
"""

from __future__ import annotations

import functools
import html
import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .._errors import ConfigError
from .._parallel import run_parts
from ._guard import guard_frame
from ._kinds import Kind, ReportContext, kinds, split_rows
from ._store import ResultsStore, atomic_write_bytes

#: The docs the report links to (rendered into ``docs/`` of the report folder).
LINKED_DOCS = ("reproduction.md", "theory.md")

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:1em auto;
max-width:1200px;padding:0 1em;color:#222}
h1{font-size:1.6em}h2{margin-top:1.8em;border-bottom:1px solid #ddd;padding-bottom:.2em}
table{border-collapse:collapse;font-size:.85em;margin:.6em 0}
th,td{border:1px solid #ccc;padding:.25em .5em;text-align:left;vertical-align:top}
th{background:#f4f4f4}td.num{text-align:right;font-variant-numeric:tabular-nums}
td.detail{font-size:.85em;color:#444;max-width:34em}
.reproduced,.holds{background:#e3f4e1}.not-reproduced,.violated{background:#fbe3e1}
.not-tested,.skipped,.counterexamples-found{background:#f5f0dc}
img{max-width:100%;border:1px solid #eee}
code{background:#f4f4f4;padding:0 .2em}small{color:#666}
table.matrix{font-size:.74em;margin-bottom:.6em}caption{text-align:left;padding:.2em 0}
table.matrix td{line-height:1.2;white-space:nowrap;padding:.15em .35em}
table.matrix th.group{background:#e8e8e8;text-align:left}
table.matrix td.claim{max-width:24em;white-space:normal}
td.v-ok{background:#d7efd3}td.v-fail{background:#f6c9c4;font-weight:600}
td.v-weak{background:#fbe8c0}td.v-none{background:#eee;color:#555}td.v-cex{background:#fbe3b0}
td.v-ok a,td.v-fail a,td.v-weak a,td.v-cex a,td.v-none a{color:inherit}
tr:target{outline:3px solid #1f6feb}details{margin:.5em 0}summary{cursor:pointer}
.counts span{margin-right:1em;white-space:nowrap}
p.guard.ok{background:#e3f4e1;padding:.3em .5em}p.guard.bad{background:#f6c9c4;padding:.3em .5em}
"""

#: Opens the ``<details>`` around the target of a link (a claims row in the collapsed table).
_JS = """
function openTarget(){var id=decodeURIComponent(location.hash.slice(1));if(!id)return;
var e=document.getElementById(id);if(!e)return;
for(var p=e.parentElement;p;p=p.parentElement){if(p.tagName==='DETAILS')p.open=true;}
e.scrollIntoView();}
window.addEventListener('hashchange',openTarget);window.addEventListener('load',openTarget);
"""

#: verdict -> (cell class, what the cell says); a verdict not listed is shown as it is.
_VERDICT_CELLS = {
    "reproduced": ("v-ok", "✓ reproduced"),
    "holds": ("v-ok", "✓ holds"),
    "not reproduced": ("v-fail", "✗ not reproduced"),
    "violated": ("v-fail", "✗ violated"),
    "underpowered": ("v-weak", "~ underpowered"),
    "counterexamples found": ("v-cex", "! counterexamples found"),
    "not tested": ("v-none", "– not tested"),
    "skipped": ("v-none", "– skipped"),
    "value": ("v-none", "= value"),
}

#: Verdicts that neither hold nor fail (no explanation link).
NEUTRAL = ("not tested", "skipped", "value")

#: The cell classes from the worst down: a cell of several rows takes its worst row's.
_SEVERITY = ("v-fail", "v-cex", "v-weak", "v-none", "v-ok")


def slug(text: str) -> str:
    """A file-name-safe form of ``text``."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-") or "task"


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "–"
        return f"{v:.3g}" if (abs(v) < 1e-3 and v != 0) else f"{v:.4f}".rstrip("0").rstrip(".")
    return str(v)


def html_table(df: Any, verdict_col: str | None = None, row_ids: list[str] | None = None) -> str:
    """An HTML table of a DataFrame (rows coloured by ``verdict_col``'s value; ``row_ids``: an
    ``id`` per row, the targets of links)."""
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns)
    body = []
    for i, (_, row) in enumerate(df.iterrows()):
        cls = f' id="{html.escape(row_ids[i])}"' if row_ids else ""
        if verdict_col and verdict_col in df.columns:
            cls += f' class="{slug(str(row[verdict_col]).lower())}"'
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


def build_report(
    results_folder: str | Path, out: str | Path | None = None, *, jobs: int | None = None
) -> Path:
    """Write the report of a results folder into ``out``.

    ``results_folder`` is a results folder or a report folder holding ``results/``; ``out``
    defaults to that report folder (rebuilt in place), else to ``<results folder>/report``.
    ``jobs``: processes that build its parts side by side (default: every core; 1 builds it
    in this process). The report is the same file for any ``jobs``.

    Returns:
        the path of ``index.html``.
    """
    return report_and_claims(results_folder, out, jobs=jobs)[0]


def report_and_claims(
    results_folder: str | Path, out: str | Path | None = None, *, jobs: int | None = None
) -> tuple[Path, Any, Any]:
    """:func:`build_report`, returning also the claims it computed: ``(index.html, the rows'
    claims, the folder's claims)`` as :func:`compute_claims` and :func:`folder_claims` give
    them (``reproduce`` prints them instead of computing them again)."""
    import pandas as pd

    from ._claims import CLAIM_COLUMNS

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
    every = kinds()
    with_rows = [k for k in every if k.name in parts]
    # the parts of the report, independent of one another: every kind's claims once (its
    # rows', then those read from the folder: the claims CSV, the matrix and the claims table
    # are all made of them), the fixed-answer guard of each kind, and each kind's section
    # (its figures and tables); built side by side by ``jobs`` processes, longest first
    sections_of = [
        functools.partial(_section, k, parts.get(k.name, table.iloc[0:0]), folder, out, manifest)
        for k in every
    ]
    claims_of = [functools.partial(_kind_claims, k, parts[k.name]) for k in with_rows]
    guards_of = [functools.partial(_kind_guard, k, parts[k.name]) for k in with_rows]
    done = run_parts([*sections_of, *guards_of, *claims_of], jobs, _part_costs(every, parts))
    kind_sections = done[: len(every)]
    guard_frames = done[len(every) : len(every) + len(with_rows)]
    row_claims = list(zip(with_rows, done[len(every) + len(with_rows) :], strict=True))
    file_claims = [(k, k.folder_claims(folder)) for k in every]
    claims, extra = _claims(row_claims, file_claims)
    _write_claims(claims, extra, out)
    by_kind = _claims_by_kind(row_claims, file_claims)
    guard = _guard_table(guard_frames)
    guard.to_csv(out / "tables" / "guard.csv", index=False)
    docs = render_docs(out)
    sections = [_header(manifest, docs), _matrix_section(by_kind, docs, guard)]
    sections.extend(kind_sections)
    sections.append("<h2>Tables and run details</h2>")
    sections.append(_claims_table(by_kind))
    skipped = manifest.get("tasks_skipped", [])
    if skipped:
        import pandas as pd

        sections.append(
            f"<details><summary>Skipped tasks ({len(skipped)})</summary>"
            + html_table(pd.DataFrame(skipped))
            + "</details>"
        )
    sections.append(_manifest_section(manifest))
    if out.resolve() != folder.resolve():
        atomic_write_bytes(out / "manifest.json", store.manifest_path.read_bytes())
    doc = (
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        f"<title>choiceset report: {html.escape(str(manifest.get('name', '')))}</title>"
        f"<style>{_CSS}</style><script>{_JS}</script></head>"
        f"<body>{''.join(sections)}</body></html>\n"
    )
    index = out / "index.html"
    atomic_write_bytes(index, doc.encode("utf-8"))
    got = [c for _, c in row_claims if c is not None and len(c)]
    if not got:
        rows_claims = pd.DataFrame([], columns=list(CLAIM_COLUMNS))
    else:
        rows_claims = got[0] if len(got) == 1 else pd.concat(got, ignore_index=True)
    return index, rows_claims, extra


def _section(kind: Kind, rows: Any, folder: Path, out: Path, manifest: dict[str, Any]) -> str:
    return kind.report(ReportContext(rows, folder, out, manifest))


def _kind_claims(kind: Kind, rows: Any) -> Any:
    return kind.claims(rows)


def _kind_guard(kind: Kind, rows: Any) -> Any:
    return kind.guard(rows)


def _guard_table(frames: list[Any]) -> Any:
    """The guard table of every kind's guard frame (an empty one when no kind has one)."""
    import pandas as pd

    frames = [f for f in frames if f is not None and len(f)]
    if not frames:
        return guard_frame([])
    return frames[0] if len(frames) == 1 else pd.concat(frames, ignore_index=True)


def _part_costs(every: Sequence[Kind], parts: dict[str, Any]) -> list[float]:
    """Relative cost of each part of :func:`report_and_claims` (sections, guards, claims),
    by rows: the order in which the processes take them, longest first."""
    n = {k.name: float(len(parts.get(k.name, ()))) for k in every}
    with_rows = [k for k in every if k.name in parts]
    # measured on the quick reproduction: a simulation section (figures) costs about 1.7x its
    # guard and 3x its claims; other kinds' parts a few seconds at most
    return (
        [3.0 * n[k.name] + 1.0 for k in every]
        + [1.8 * n[k.name] for k in with_rows]
        + [1.0 * n[k.name] for k in with_rows]
    )


def _claims(
    row_claims: list[tuple[Kind, Any]], file_claims: list[tuple[Kind, Any]]
) -> tuple[Any, Any]:
    """``(claims of the rows, claims read from the folder)`` from every kind's (``None`` where
    there are none), as :func:`compute_claims` and :func:`folder_claims` give them."""
    import pandas as pd

    frames = [got for _, got in row_claims if got is not None]
    frames = [f for f in frames if len(f)] or frames[:1]
    claims = None
    if frames:
        claims = frames[0] if len(frames) == 1 else pd.concat(frames, ignore_index=True)
    files = [f for _, f in file_claims if f is not None and len(f)]
    extra = None
    if files:
        extra = files[0] if len(files) == 1 else pd.concat(files, ignore_index=True)
    return claims, extra


def _write_claims(claims: Any, extra: Any, out: Path) -> None:
    """``tables/claims.csv``: the rows' claims, then the folder's."""
    import pandas as pd

    both = [c for c in (claims, extra) if c is not None and len(c)]
    if both:
        pd.concat(both).to_csv(out / "tables" / "claims.csv", index=False)
    elif claims is not None:
        claims.to_csv(out / "tables" / "claims.csv", index=False)


def _claims_by_kind(
    row_claims: list[tuple[Kind, Any]], file_claims: list[tuple[Kind, Any]]
) -> list[tuple[Kind, Any]]:
    """Every kind's claims (its rows', then those read from the folder), in the order of
    ``tables/claims.csv``: the row ``i`` of the concatenation is the claims table's row ``i``."""
    rows = [(k, got) for k, got in row_claims if got is not None and len(got)]
    files = [(k, got) for k, got in file_claims if got is not None and len(got)]
    return rows + files


def _row_id(i: int) -> str:
    return f"claim-{i + 1}"


#: Verdicts that count as a claim holding.
PASSING = ("reproduced", "holds")


def _claims_table(by_kind: list[tuple[Kind, Any]]) -> str:
    """The claims table (every row, with an ``id`` the matrix links to), collapsed, with every
    kind's note on what its claims mean."""
    import pandas as pd

    if not by_kind:
        return ""
    every = pd.concat([c for _, c in by_kind], ignore_index=True)
    notes = "".join(k.claims_note for k in kinds())
    ids = [_row_id(i) for i in range(len(every))]
    table = every.drop(columns=["detail"]).copy()
    table.insert(0, "#", list(range(1, len(every) + 1)))
    return (
        f'<details id="claims"><summary>Claims table ({len(every)} rows: effect, SE, n,'
        " p-values, by_beta)</summary>"
        + notes
        + '<p><a href="tables/claims.csv">CSV</a> (with a detail column).</p>'
        + html_table(table, "verdict", ids)
        + "</details>"
    )


def _cell(row: Any, i: int, why: str | None) -> str:
    verdict = str(row["verdict"])
    cls, text = _VERDICT_CELLS.get(verdict, ("v-none", verdict))
    effect = row["effect"]
    bits = []
    if isinstance(effect, int | float) and math.isfinite(effect):
        bits.append(f"{effect:+.3g}" if abs(effect) < 1e-3 and effect else f"{effect:+.3f}")
    if row["n"]:
        bits.append(f"n={int(row['n'])}")
    title = html.escape(f"{row['claim']}: {verdict}; {row['detail']}"[:600], quote=True)
    link = ""
    if why and verdict not in PASSING and verdict not in NEUTRAL:
        link = f' <a class="why" href="{html.escape(why)}">why?</a>'
    out = f'<td class="{cls}" title="{title}"><a href="#{_row_id(i)}">{text}</a>'
    if bits or link:  # one line of numbers under the verdict, the explanation link at its end
        out += f"<br><small>{' '.join(bits)}{link}</small>"
    return out + "</td>"


def _cells(rows: list[tuple[int, Any]], why: list[str | None]) -> str:
    """One cell for several claims rows (e.g. a proposition checked in several settings):
    the count of each verdict, the worst row's class, links to the first row not holding."""
    if len(rows) == 1:
        return _cell(rows[0][1], rows[0][0], why[0])
    verdicts = [str(r["verdict"]) for _, r in rows]
    classes = [_VERDICT_CELLS.get(v, ("v-none", v))[0] for v in verdicts]
    worst = min(classes, key=_SEVERITY.index)
    lines = []
    for v in dict.fromkeys(verdicts):
        k = next(j for j, x in enumerate(verdicts) if x == v)
        text = _VERDICT_CELLS.get(v, ("v-none", v))[1]
        line = f'<a href="#{_row_id(rows[k][0])}">{verdicts.count(v)} × {html.escape(text)}</a>'
        if why[k] and v not in PASSING and v not in NEUTRAL:
            line += f' <a class="why" href="{html.escape(why[k] or "")}">why?</a>'
        lines.append(line)
    return f'<td class="{worst}">{"<br>".join(lines)}</td>'


def _explanation_href(kind: Kind, row: Any, docs: dict[str, str]) -> str | None:
    where = kind.explanation(row)
    if where is None or where[0] not in docs:
        return None
    if str(row["verdict"]) == "underpowered" and where[0] == "reproduction.md":
        where = (where[0], "underpowered-and-not-tested")
    return f"{docs[where[0]]}#{where[1]}"


def guard_summary(guard: Any) -> tuple[int, int, int, list[str]]:
    """``(fixed answers, claims they were tested on, claims passed, what passed)`` of a guard
    table; what passed reads ``task (setting): answer k passes claim``."""
    if guard is None or not len(guard):
        return 0, 0, 0, []
    bad = guard[guard["claims_passed"] > 0]
    what = [
        f"{r['task']} ({r['setting']}): answer {int(r['answer'])} passes {r['passed']}"
        for _, r in bad.iterrows()
    ]
    return len(guard), int(guard["claims_tested"].sum()), int(guard["claims_passed"].sum()), what


def guard_untested(guard: Any) -> list[str]:
    """Tasks where the guard tested no claim (every claim about Ours underpowered or not
    tested there: no claim can pass, so the guard cannot tell anything)."""
    if guard is None or not len(guard):
        return []
    return sorted({str(t) for t, g in guard.groupby("task") if g["claims_tested"].sum() == 0})


def _guard_line(guard: Any) -> str:
    """The verdict's line on the fixed-answer guard (a red line listing what passed, if any)."""
    n, tested, passed, what = guard_summary(guard)
    if not n:
        return ""
    head = (
        f"<b>Fixed-answer guard:</b> Ours replaced, in every setting, by a learner that always"
        f" answers one hypothesis ({n} fixed answers, each hypothesis in turn; {tested} claims"
        f" about Ours tested)"
    )
    untested = guard_untested(guard)
    blind = (
        " Not checkable (every claim about Ours underpowered or not tested, so none can"
        f" pass): {html.escape(', '.join(untested))}."
        if untested
        else ""
    )
    if not passed:
        return (
            f'<p class="guard ok">{head}: <b>no claim is passed by a fixed answer</b>.{blind}</p>'
        )
    items = "".join(f"<li>{html.escape(w)}</li>" for w in what)
    return (
        f'<p class="guard bad">{head}: <b>{passed} claims are passed by a fixed answer</b>; such'
        ' a claim does not measure inference (sweep the truth, <code>truths = "all"</code>).'
        f'{blind}</p><ul class="guard">{items}</ul><p><a href="tables/guard.csv">guard.csv</a></p>'
    )


def _matrix_section(
    by_kind: list[tuple[Kind, Any]], docs: dict[str, str], guard: Any = None
) -> str:
    """The verdict by the paper's claims: per kind, a matrix of claims (grouped as the paper
    states them) x columns (tasks x people); a cell gives the verdict, the effect and n, links
    to its row of the claims table and, where the claim does not hold, to its explanation."""
    if not by_kind:
        return "<h2>Verdict by claim</h2><p>No claims: the results hold no rows.</p>"
    import pandas as pd

    every = pd.concat([c for _, c in by_kind], ignore_index=True)
    counts = every["verdict"].value_counts()
    ok = int(sum(counts.get(v, 0) for v in PASSING))
    rest = "".join(
        f"<span><b>{int(counts[v])}</b> {html.escape(str(v))}</span>"
        for v in counts.index
        if v not in PASSING
    )
    head = (
        "<h2>Verdict by claim</h2>"
        f'<p class="counts"><span><b>{ok} of {len(every)}</b> claims hold</span>{rest}</p>'
        + _guard_line(guard)
    )
    blocks, start = [], 0
    kinds_seen: dict[str, list[tuple[int, Any]]] = {}
    for kind, frame in by_kind:
        for j, (_, row) in enumerate(frame.iterrows()):
            kinds_seen.setdefault(kind.name, []).append((start + j, row))
        start += len(frame)
    by_name = {k.name: k for k, _ in by_kind}
    for name, rows in kinds_seen.items():
        blocks.append(_kind_matrix(by_name[name], rows, docs))
    legend = (
        "<p><small>Each cell: the verdict (links to its row of the claims table), the effect"
        " (mean paired difference; for shape claims see the table) and n. ✓ the claimed sign"
        " with p &lt; 0.05 (two-sided Wilcoxon; on the log belief, a proper score, the"
        " paired t-test of the mean); ✗ not: the wrong sign or p ≥ 0.05"
        " (<i>why?</i> links to the explanation); ~ underpowered: too few repetitions for"
        " p &lt; 0.05; – not tested; ! counterexamples found (a conditional proposition"
        " checked where its assumptions fail, see the theory section); = a value computed,"
        " nothing to hold. Columns: each task with the paper's person (always aims at the true"
        " reward) and our person (Boltzmann-rational picks)."
        + (
            f' How the claims are tested: <a href="{docs["reproduction.md"]}">'
            "docs/reproduction.md</a>."
            if "reproduction.md" in docs
            else " How the claims are tested: docs/reproduction.md."
        )
        + "</small></p>"
    )
    return head + legend + "".join(blocks)


def _kind_matrix(kind: Kind, rows: list[tuple[int, Any]], docs: dict[str, str]) -> str:
    placed = [(i, row, kind.matrix_cell(row)) for i, row in rows]
    columns = list(dict.fromkeys((c[2], c[3]) for _, _, c in placed))
    tops = list(dict.fromkeys(t for t, _ in columns))
    groups: dict[str, dict[str, dict[tuple[str, str], list[tuple[int, Any]]]]] = {}
    for i, row, (group, label, top, sub) in placed:
        cell = groups.setdefault(group, {}).setdefault(label, {}).setdefault((top, sub), [])
        cell.append((i, row))
    has_sub = any(sub for _, sub in columns)
    top_row = "".join(
        f'<th colspan="{sum(1 for t, _ in columns if t == top)}">{html.escape(top)}</th>'
        for top in tops
    )
    header = f'<tr><th rowspan="{2 if has_sub else 1}">claim</th>{top_row}</tr>'
    if has_sub:
        header += "<tr>" + "".join(f"<th>{html.escape(sub)}</th>" for _, sub in columns) + "</tr>"
    body = []
    width = len(columns) + 1
    for group, labels in groups.items():
        body.append(f'<tr><th class="group" colspan="{width}">{html.escape(group)}</th></tr>')
        for label, cells in labels.items():
            tds = []
            for col in columns:
                if col not in cells:
                    tds.append('<td class="v-none">–</td>')
                    continue
                got = cells[col]
                tds.append(_cells(got, [_explanation_href(kind, r, docs) for _, r in got]))
            body.append(f'<tr><td class="claim">{html.escape(label)}</td>{"".join(tds)}</tr>')
    verdicts = [str(row["verdict"]) for _, row in rows]
    held = sum(v in PASSING for v in verdicts)
    others = ", ".join(
        f"{verdicts.count(v)} {html.escape(v)}" for v in dict.fromkeys(verdicts) if v not in PASSING
    )
    caption = (
        f"<caption><b>{html.escape(kind.name.capitalize())}:</b> {held} of {len(verdicts)} hold"
        + (f" ({others})" if others else "")
        + "</caption>"
    )
    return (
        f'<table class="matrix" data-kind="{html.escape(kind.name)}">{caption}'
        f"<thead>{header}</thead>"
        f"<tbody>{''.join(body)}</tbody></table>"
    )


def docs_folder() -> Path | None:
    """The source tree's ``docs/`` (a checkout or an editable install), or ``None``."""
    here = Path(__file__).resolve().parents[3] / "docs"
    return here if (here / "reproduction.md").is_file() else None


def github_anchor(text: str, seen: dict[str, int]) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation dropped, spaces to
    hyphens, ``-1``, ``-2`` ... for repeats (so links work on GitHub and in the report)."""
    base = re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-")
    n = seen.get(base, 0)
    seen[base] = n + 1
    return f"{base}-{n}" if n else base


def render_docs(out: Path) -> dict[str, str]:
    """Render :data:`LINKED_DOCS` into ``out/docs/<name>.html`` (headings with GitHub's
    anchors, links between them kept); ``{name: relative href}`` of those rendered."""
    src = docs_folder()
    if src is None:
        return {}
    from markdown_it import MarkdownIt

    md = MarkdownIt("commonmark").enable("table")
    (out / "docs").mkdir(exist_ok=True)
    done: dict[str, str] = {}
    for name in LINKED_DOCS:
        path = src / name
        if not path.is_file():
            continue
        tokens = md.parse(path.read_text(encoding="utf-8"))
        seen: dict[str, int] = {}
        for j, tok in enumerate(tokens):
            if tok.type == "heading_open" and j + 1 < len(tokens):
                tok.attrSet("id", github_anchor(tokens[j + 1].content, seen))
        body = md.renderer.render(tokens, md.options, {})
        for other in LINKED_DOCS:  # links between the rendered docs stay inside the report
            body = body.replace(f'href="{other}', f'href="{other[:-3]}.html')
        body = re.sub(r'(src|href)="(?![a-z]+:|#|[\w.-]+\.html)([^"]*)"', _unlinked, body)
        page = (
            '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
            f"<title>{html.escape(name)}</title><style>{_CSS}</style></head><body>"
            f"<p><small>docs/{html.escape(name)}, rendered with the report;"
            ' <a href="../index.html">back to the report</a></small></p>'
            f"{body}</body></html>\n"
        )
        atomic_write_bytes(out / "docs" / f"{name[:-3]}.html", page.encode("utf-8"))
        done[name] = f"docs/{name[:-3]}.html"
    return done


def _unlinked(m: re.Match[str]) -> str:
    """A link or image of a rendered doc to a file not in the report: kept as text."""
    return f'data-doc-{m.group(1)}="{m.group(2)}"'


def _header(m: dict[str, Any], docs: dict[str, str]) -> str:
    wall = m.get("wall_s")
    return (
        f"<h1>choiceset report: {html.escape(str(m.get('name', '')))}</h1>"
        f"<p>Spec <code>{html.escape(str(m.get('spec_source', '')))}</code>, "
        f"{m.get('cells_total', '?')} cells ({m.get('cells_computed', '?')} computed by the last"
        f" run, {m.get('cells_reused', '?')} reused), status {html.escape(str(m.get('status')))}"
        + (f", wall time {wall:.1f} s" if isinstance(wall, int | float) else "")
        + f", engine {html.escape(str(m.get('engine')))} with {m.get('jobs')} job(s)."
        ' <a href="manifest.json">manifest.json</a>'
        + (
            f'; what the claims mean and the measured numbers: <a href="{docs["reproduction.md"]}">'
            "docs/reproduction.md</a>"
            if "reproduction.md" in docs
            else "; what the claims mean: docs/reproduction.md"
        )
        + ".</p>"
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
    return (
        "<details><summary>Run manifest (hyperparameters, versions, machine, seeds,"
        f' timings)</summary><pre>{text}</pre><a href="manifest.json">manifest.json</a></details>'
    )
