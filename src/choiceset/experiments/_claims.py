"""The paper's simulation claims, tested on a results table (private).

For each task setting and claim "A <op> B on metric", the per-repetition difference is

    d_r = mean over the beta grid, excluding beta = 0, of (metric_A - metric_B)

(at beta = 0 the simulated human is uniformly random and every learner's belief is the prior,
so all learners coincide there and it carries no information about the claim). The effect is
``mean(d_r)``, its standard error ``std(d_r, ddof=1) / sqrt(n)``, and two paired tests over
repetitions give two-sided p-values: Wilcoxon signed-rank (the verdict's test) and a paired
t-test (reported beside it). The verdict is "reproduced" when the effect has the claimed sign
and the Wilcoxon p-value is below ``alpha`` (0.05), otherwise "not reproduced"; a claim whose
learners are not in the table is "not tested". The ``by_beta`` column says at how many betas
of the grid the mean difference has the claimed sign, so a pooled verdict cannot hide a range of
beta where the claim fails.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from ._spec import METHODS


class Claim(NamedTuple):
    """A directional claim: ``metric(a) > metric(b)`` (``direction=+1``) or ``<`` (``-1``)."""

    text: str
    metric: str
    a: str
    b: str
    direction: int


CLAIMS: tuple[Claim, ...] = (
    Claim("Ours > Noise on belief in the true reward", "belief_true", "ours", "noise", +1),
    Claim("Ours > BIRL on belief in the true reward", "belief_true", "ours", "birl", +1),
    Claim("BIRL entropy < Ideal entropy (risk-seeking)", "entropy", "birl", "ideal", -1),
    Claim("Noise entropy > Ideal entropy (risk-averse)", "entropy", "noise", "ideal", +1),
    Claim("Ours entropy > Ideal entropy (risk-averse)", "entropy", "ours", "ideal", +1),
)

GROUP_COLUMNS = ("task", "task_params", "generators")
CLAIM_COLUMNS = (
    "task",
    "setting",
    "claim",
    "effect",
    "se",
    "n",
    "wilcoxon_p",
    "ttest_p",
    "verdict",
    "by_beta",
    "detail",
)


def setting_label(task_params: str, generators: str) -> str:
    """Short human-readable label of a task setting ('' for the defaults)."""
    parts = [f"params={task_params}" if task_params not in ("", "{}") else ""]
    parts.append(f"generators={generators}" if generators not in ("", "{}") else "")
    return " ".join(p for p in parts if p)


def paired_stats(d: np.ndarray) -> dict[str, Any]:
    """Effect, standard error and two-sided paired p-values of per-repetition differences."""
    from scipy import stats

    d = np.asarray(d, dtype=np.float64)
    n = int(d.size)
    out: dict[str, Any] = {"n": n, "effect": float(np.mean(d)) if n else math.nan}
    out["se"] = float(np.std(d, ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    if n < 2:
        out.update(wilcoxon_p=math.nan, ttest_p=math.nan, note="fewer than 2 repetitions")
        return out
    if np.all(d == 0):
        out.update(wilcoxon_p=1.0, ttest_p=1.0, note="all differences are zero")
        return out
    out["wilcoxon_p"] = float(stats.wilcoxon(d, alternative="two-sided").pvalue)
    if np.ptp(d) == 0:
        out["ttest_p"] = 0.0  # constant non-zero difference: the t statistic is infinite
        out["note"] = "constant difference"
    else:
        out["ttest_p"] = float(stats.ttest_1samp(d, 0.0, alternative="two-sided").pvalue)
    return out


def _differences(group: Any, claim: Claim) -> Any:
    """Paired differences ``metric_A - metric_B`` indexed by (repetition, beta > 0), or None."""
    sub = group[group["rationality"] > 0]
    methods = set(sub["method"])
    if claim.a not in methods or claim.b not in methods:
        return None
    wide = sub.pivot_table(
        index=["repetition", "rationality"], columns="method", values=claim.metric, aggfunc="mean"
    )
    return (wide[claim.a] - wide[claim.b]).dropna()


def per_repetition_differences(group: Any, claim: Claim) -> np.ndarray | None:
    """``d_r`` for one task setting (rows of one group), or ``None`` if a learner is absent."""
    diff = _differences(group, claim)
    if diff is None:
        return None
    return diff.groupby(level="repetition").mean().to_numpy(dtype=np.float64)


def per_beta_agreement(group: Any, claim: Claim) -> str:
    """At how many betas > 0 the mean difference over repetitions has the claimed sign.

    The verdict pools the beta grid; this column says where along beta the claim holds, e.g.
    ``"8/10 (not at beta = 0.1, 0.2)"``.
    """
    diff = _differences(group, claim)
    if diff is None or diff.empty:
        return ""
    by_beta = diff.groupby(level="rationality").mean()
    agree = np.sign(by_beta.to_numpy()) == claim.direction
    text = f"{int(agree.sum())}/{agree.size}"
    if not agree.all():
        bad = ", ".join(f"{b:g}" for b in by_beta.index.to_numpy()[~agree])
        text += f" (not at beta = {bad})"
    return text


def compute_claims(table: Any, alpha: float = 0.05) -> Any:
    """The claims table (pandas DataFrame with :data:`CLAIM_COLUMNS`) of a results table."""
    import pandas as pd

    rows = []
    cols = [c for c in GROUP_COLUMNS if c in table.columns]
    for gkey, group in table.groupby(cols, sort=True):
        gkey = gkey if isinstance(gkey, tuple) else (gkey,)
        info = dict(zip(cols, gkey, strict=True))
        label = setting_label(info.get("task_params", ""), info.get("generators", ""))
        for claim in CLAIMS:
            row = {"task": info["task"], "setting": label, "claim": claim.text}
            d = per_repetition_differences(group, claim)
            if d is None or d.size == 0:
                missing = [m for m in (claim.a, claim.b) if m not in set(group["method"])]
                why = (
                    f"learner(s) {', '.join(METHODS.get(m, m) for m in missing)} not run"
                    if missing
                    else "no rationality > 0 in the grid"
                )
                row.update(
                    effect=math.nan,
                    se=math.nan,
                    n=0,
                    wilcoxon_p=math.nan,
                    ttest_p=math.nan,
                    verdict="not tested",
                    by_beta="",
                    detail=why,
                )
                rows.append(row)
                continue
            s = paired_stats(d)
            ok = (
                math.isfinite(s["effect"])
                and np.sign(s["effect"]) == claim.direction
                and math.isfinite(s["wilcoxon_p"])
                and s["wilcoxon_p"] < alpha
            )
            sign = ">" if claim.direction > 0 else "<"
            detail = (
                f"mean over repetitions of mean_beta>0 [{claim.metric}({METHODS[claim.a]})"
                f" - {claim.metric}({METHODS[claim.b]})] = {s['effect']:.4g}"
                f" (claimed {sign} 0), n = {s['n']}"
            )
            if "note" in s:
                detail += f"; {s['note']}"
            row.update(
                effect=s["effect"],
                se=s["se"],
                n=s["n"],
                wilcoxon_p=s["wilcoxon_p"],
                ttest_p=s["ttest_p"],
                verdict="reproduced" if ok else "not reproduced",
                by_beta=per_beta_agreement(group, claim),
                detail=detail,
            )
            rows.append(row)
    return pd.DataFrame(rows, columns=list(CLAIM_COLUMNS))


def theory_claims(theory: list[dict[str, Any]]) -> Any:
    """Claims rows from ``run_theory_checks`` results (``TheoryResult.to_dict()`` dicts)."""
    import pandas as pd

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
