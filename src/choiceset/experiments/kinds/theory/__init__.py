"""The theory checks as a kind of work: ``[theory]``, ``run_theory_checks`` run by
``reproduce`` into ``theory.json`` (reused while its config matches), their claims rows and
the report's theory section (``tables/theory.csv``)."""

from __future__ import annotations

import html
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..._checks import LIMITS, boolean, check_keys, integer, table
from ..._kinds import Kind, ReportContext, SpecContext, register_kind
from ..._report import html_table
from ..._store import StoreError, atomic_write_bytes

__all__ = ["TheoryConfig", "TheoryKind", "load_theory", "run_theory", "theory_claims"]

_THEORY_KEYS = {"enabled", "num_worlds", "seed"}


@dataclass(frozen=True)
class TheoryConfig:
    """``[theory]``: whether ``reproduce`` runs ``run_theory_checks(num_worlds, seed)``."""

    enabled: bool = True
    num_worlds: int = 200
    seed: int = 0


@dataclass(frozen=True)
class TheorySection:
    """The theory checks' part of a spec (``spec.theory``)."""

    theory: TheoryConfig = TheoryConfig()


class TheoryKind(Kind):
    """The theory checks (Propositions 1-4, the coffee example): no cells; ``reproduce`` runs
    them after the cells."""

    name = "theory"
    keys = ("theory",)
    row_kind = "theory"
    claims_label = "Theory checks"
    claims_task = "theory"

    def matrix_cell(self, row: Any) -> tuple[str, str, str, str]:
        # one row per proposition: its checks in every setting counted in one cell
        proposition = str(row["claim"]).split(":", 1)[0]
        return (self.claims_label + " (Props. 1-4, coffee example)", proposition, "checks", "")

    def explanation(self, row: Any) -> tuple[str, str] | None:
        return ("theory.md", "what-holds-and-what-does-not")

    def parse(self, data: dict[str, Any], ctx: SpecContext) -> TheorySection:
        src = ctx.source
        th = table(src, "theory", data.get("theory", {}))
        check_keys(src, "theory", th, _THEORY_KEYS)
        return TheorySection(
            TheoryConfig(
                enabled=boolean(src, "theory.enabled", th.get("enabled", True)),
                num_worlds=integer(
                    src,
                    "theory.num_worlds",
                    th.get("num_worlds", 200),
                    1,
                    LIMITS["theory.num_worlds"],
                ),
                seed=integer(src, "theory.seed", th.get("seed", 0), 0, 2**63 - 1),
            )
        )

    def to_dict(self, section: TheorySection) -> dict[str, Any]:
        t = section.theory
        return {"theory": {"enabled": t.enabled, "num_worlds": t.num_worlds, "seed": t.seed}}

    def cells(self, section: Any, spec: Any, ids: list[str]) -> list[dict[str, Any]]:
        return []

    def on_reproduce(self, section: Any, spec: Any, folder: Path) -> dict[str, Any]:
        return run_theory(spec, folder)

    def folder_claims(self, folder: Path) -> Any:
        theory = load_theory(folder)
        rows = theory.get("results", []) if theory else []
        return theory_claims(rows) if rows else None

    def report(self, ctx: ReportContext) -> str:
        theory = load_theory(ctx.folder)
        rows = theory.get("results", []) if theory else []
        if rows:
            import pandas as pd

            pd.DataFrame(rows).to_csv(ctx.out / "tables" / "theory.csv", index=False)
        return _theory_section(theory, theory_claims(rows) if rows else None, ctx.out)


def run_theory(spec: Any, folder: Path) -> dict[str, Any]:
    """Run (or reuse, if the saved config matches) the theory checks; saves ``theory.json``."""
    cfg = {"num_worlds": spec.theory.num_worlds, "seed": spec.theory.seed}
    path = folder / "theory.json"
    if not spec.theory.enabled:
        data: dict[str, Any] = {
            "status": "disabled",
            "reason": "[theory] enabled = false",
            "config": cfg,
        }
    else:
        if path.is_file():
            old = _read_theory(path)
            if old.get("status") == "ok" and old.get("config") == cfg:
                return old
        try:
            from .... import run_theory_checks
        except (ImportError, AttributeError) as exc:
            data = {"status": "unavailable", "reason": f"theory checks not importable ({exc})"}
        else:
            results = run_theory_checks(num_worlds=cfg["num_worlds"], seed=cfg["seed"])
            data = {"status": "ok", "config": cfg, "results": [r.to_dict() for r in results]}
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, json.dumps(data, indent=2, default=str).encode("utf-8"))
    return data


def _read_theory(path: Path) -> dict[str, Any]:
    """A saved ``theory.json``; an unreadable one is moved aside (kept) and recomputed."""
    import os
    import time

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if isinstance(data, dict):
            return data
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        pass
    target = path.with_name(f"{path.name}.corrupt-{time.strftime('%Y%m%d-%H%M%S')}")
    try:
        os.replace(path, target)
    except OSError as exc:
        raise StoreError(f"{path}: unreadable and cannot be moved aside ({exc})") from None
    print(
        f"choiceset: unreadable {path.name} moved to {target}; recomputing the theory checks",
        file=sys.stderr,
    )
    return {}


def load_theory(folder: Path) -> dict[str, Any] | None:
    """``theory.json`` of a results folder, or ``None``."""
    path = Path(folder) / "theory.json"
    if not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))


def _theory_section(theory: dict[str, Any] | None, theory_df: Any, ctx_out: Path) -> str:
    if theory is None:
        return "<h2>Claims: theory</h2><p>Not run for this results folder.</p>"
    if theory.get("status") != "ok":
        reason = html.escape(str(theory.get("reason", "")))
        return f"<h2>Claims: theory</h2><p class='skipped'>Not available: {reason}</p>"
    if theory_df is None or not len(theory_df):
        return "<h2>Claims: theory</h2><p>The theory checks returned no results.</p>"
    cfg = theory.get("config", {})
    df = theory_df[["claim", "setting", "n", "verdict", "detail"]].rename(columns={"n": "worlds"})
    verdicts = list(df["verdict"])
    found = verdicts.count("counterexamples found")
    violated = verdicts.count("violated")
    return (
        "<h2>Claims: theory (Propositions 1-4, coffee example)</h2>"
        f"<p>{verdicts.count('holds')} of {len(verdicts)} checks hold"
        + (f", {found} found counterexamples" if found else "")
        + (f", <b>{violated} violated</b>" if violated else "")
        + ". Propositions 1-4 are conditional: they assume a perfectly rational human (the"
        " limit β → ∞), injective rewards (no ties) and a choice set of the robot that"
        " contains (Ξ_R ⊇ Ξ_H) or is contained in (Ξ_R ⊆ Ξ_H) the human's. The checks draw"
        " random finite worlds where these assumptions fail too (finite β, ties, non-uniform"
        " priors), so counterexamples are expected there and are reported as found, not"
        " hidden (docs/theory.md: in the paper's own setting, β → ∞ with no ties and a"
        " uniform prior, Prop. 1's entropy ordering holds; its support and likelihood"
        " orderings hold in every world). A <i>violated</i> check is a failure of a"
        " statement that should hold as checked. Which counterexamples are expected and why:"
        + (
            ' <a href="docs/theory.html#what-holds-and-what-does-not">docs/theory.md</a>.'
            if (ctx_out / "docs" / "theory.html").is_file()
            else " docs/theory.md."
        )
        + "</p><details><summary>The theory checks, one row per check and setting</summary>"
        "<p><small>run_theory_checks(num_worlds="
        f"{cfg.get('num_worlds')}, seed={cfg.get('seed')}); "
        '<a href="tables/theory.csv">CSV</a></small></p>' + html_table(df, "verdict") + "</details>"
    )


def theory_claims(theory: list[dict[str, Any]]) -> Any:
    """Claims rows from ``run_theory_checks`` results (``TheoryResult.to_dict()`` dicts)."""
    import pandas as pd

    from ..._claims import CLAIM_COLUMNS

    rows = []
    for t in theory:
        detail = "; ".join(
            f"{k}={t[k]}" for k in ("setting", "prior", "worlds", "violations") if k in t
        )
        if t.get("detail"):
            detail = f"{detail}; {t['detail']}" if detail else str(t["detail"])
        rows.append(
            {
                "task": "theory",
                "setting": str(t.get("setting", "")),
                "claim": f"{t.get('proposition', '?')}: {t.get('check', '')}",
                "effect": math.nan,
                "se": math.nan,
                "n": int(t.get("worlds", 0) or 0),
                "wilcoxon_p": math.nan,
                "ttest_p": math.nan,
                "verdict": str(t.get("verdict", "holds" if t.get("holds") else "violated")),
                "by_beta": "",
                "detail": detail,
            }
        )
    return pd.DataFrame(rows, columns=list(CLAIM_COLUMNS))


register_kind(TheoryKind())
