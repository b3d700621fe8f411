"""The simulation's claims: the paper's claims tested on the simulation's rows (private).

Claims are tested per task setting, with their shape, not only as pooled means:

* **comparisons** "A <op> B on metric": the per-repetition difference
  ``d_r = mean over beta > 0 of (metric_A - metric_B)`` (at beta = 0 the simulated human is
  uniformly random and every learner's belief is the prior); effect ``mean(d_r)``, its standard
  error, a two-sided paired Wilcoxon signed-rank p (the verdict's test) and a paired t-test p
  beside it;
* **"rises with beta"**: per repetition, Spearman's rank correlation ``rho_r`` between beta
  (> 0) and learner A's belief in the true reward; the effect is ``mean(rho_r)`` and the
  Wilcoxon test is on the ``rho_r``; the detail says in how many repetitions it rises;
* **"approaches Ideal"**: the belief gap ``gap_r(beta) = belief_Ideal - belief_A``; the effect is
  ``d_r = gap_r(first beta > 0) - gap_r(top beta)`` (the gap closes), Wilcoxon on ``d_r``. When A
  is significantly *above* Ideal at the top beta (Wilcoxon on the top-beta gap, p < 0.05) there
  is nothing left to approach and the test reported is that one; the detail gives A's share of
  Ideal's belief at the top beta;
* **"not confidently wrong"**: at every beta > 0, A's most frequent MAP hypothesis over the
  repetitions is the true one, or A's mean entropy exceeds Ideal's; a deterministic check of
  the whole curve (no p-value), "not reproduced" names the betas where it fails.

Verdicts: "reproduced" (claimed sign and p < ``alpha``), "not reproduced", "underpowered"
(fewer repetitions than a two-sided Wilcoxon test needs to reach p < alpha: n < 6 at 0.05),
"not tested" (a learner is not in the table). The ``by_beta`` column says at how many betas the
claim holds *with a margin*: the mean difference over repetitions has the claimed sign and
exceeds both twice its standard error and :data:`AGREEMENT_FLOOR` (a difference of a few
thousandths is not agreement); curve claims report the betas where their condition holds.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from ..._claims import (
    CLAIM_COLUMNS,
    GROUP_COLUMNS,
    MIN_WILCOXON_N,
    not_tested,
    paired_stats,
    setting_label,
    verdict,
)
from ..._spec import METHODS

#: Smallest absolute mean difference that counts as agreement at one beta.
AGREEMENT_FLOOR = 0.005


class Claim(NamedTuple):
    """A claim about learner ``a`` (against ``b`` where it compares two learners).

    ``kind``: ``"compare"`` (``metric(a) > metric(b)`` for ``direction=+1``, ``<`` for -1),
    ``"rises"``, ``"approaches"`` or ``"not_wrong"`` (see the module docstring).
    """

    text: str
    metric: str
    a: str
    b: str
    direction: int
    kind: str = "compare"


CLAIMS: tuple[Claim, ...] = (
    Claim("Ours > Noise on belief in the true reward", "belief_true", "ours", "noise", +1),
    Claim("Ours > BIRL on belief in the true reward", "belief_true", "ours", "birl", +1),
    Claim("BIRL entropy < Ideal entropy (risk-seeking)", "entropy", "birl", "ideal", -1),
    Claim("Noise entropy > Ideal entropy (risk-averse)", "entropy", "noise", "ideal", +1),
    Claim("Ours entropy > Ideal entropy (risk-averse)", "entropy", "ours", "ideal", +1),
    Claim(
        "Ours' belief in the true reward rises with beta (extrapolation)",
        "belief_true",
        "ours",
        "",
        +1,
        "rises",
    ),
    Claim("Ours approaches Ideal as beta grows", "belief_true", "ours", "ideal", +1, "approaches"),
    Claim(
        "Ours is not confidently wrong (MAP is the truth, or entropy above Ideal's)",
        "entropy",
        "ours",
        "ideal",
        +1,
        "not_wrong",
    ),
)


def _wide(group: Any, metric: str) -> Any:
    """``(repetition, rationality > 0) x method`` table of one metric."""
    sub = group[group["rationality"] > 0]
    return sub.pivot_table(
        index=["repetition", "rationality"], columns="method", values=metric, aggfunc="mean"
    )


def _differences(group: Any, claim: Claim) -> Any:
    """Paired differences ``metric_A - metric_B`` indexed by (repetition, beta > 0), or None."""
    methods = set(group["method"])
    if claim.a not in methods or claim.b not in methods:
        return None
    wide = _wide(group, claim.metric)
    return (wide[claim.a] - wide[claim.b]).dropna()


def per_repetition_differences(group: Any, claim: Claim) -> np.ndarray | None:
    """``d_r`` of a comparison claim for one task setting, or ``None`` if a learner is absent."""
    diff = _differences(group, claim)
    if diff is None:
        return None
    return diff.groupby(level="repetition").mean().to_numpy(dtype=np.float64)


def _agreement_text(agree: np.ndarray, betas: np.ndarray) -> str:
    text = f"{int(agree.sum())}/{agree.size}"
    if not agree.all():
        bad = ", ".join(f"{b:g}" for b in betas[~agree])
        text += f" (not at beta = {bad})"
    return text


def per_beta_agreement(group: Any, claim: Claim) -> str:
    """At how many betas > 0 the claim holds with a margin, e.g. ``"8/10 (not at beta = 0.1,
    0.2)"``: the mean difference has the claimed sign and exceeds twice its standard error
    and :data:`AGREEMENT_FLOOR`."""
    diff = _differences(group, claim)
    if diff is None or diff.empty:
        return ""
    g = diff.groupby(level="rationality")
    mean = g.mean().to_numpy()
    n = g.count().to_numpy()
    sd = g.std(ddof=1).fillna(0.0).to_numpy()
    se = np.where(n > 1, sd / np.sqrt(np.maximum(n, 1)), np.inf)
    agree = (claim.direction * mean > np.maximum(2 * se, AGREEMENT_FLOOR)) & np.isfinite(se)
    return _agreement_text(agree, g.mean().index.to_numpy())


def _rises(group: Any, claim: Claim) -> tuple[np.ndarray, str, str] | None:
    from scipy import stats

    if claim.a not in set(group["method"]):
        return None
    wide = _wide(group, claim.metric)[claim.a].dropna()
    rhos = []
    for _, s in wide.groupby(level="repetition"):
        b = s.index.get_level_values("rationality").to_numpy(float)
        y = s.to_numpy(float)
        if b.size < 3 or np.ptp(y) == 0:
            rhos.append(0.0)
            continue
        rhos.append(float(stats.spearmanr(b, y).statistic))
    r = np.asarray(rhos)
    by_rep = wide.groupby(level="rationality").mean()
    steps = np.diff(by_rep.to_numpy())
    detail = (
        f"Spearman rho(beta, belief of {METHODS.get(claim.a, claim.a)}) per repetition: mean "
        f"{r.mean():.3f}, > 0 in {int((r > 0).sum())} of {r.size} repetitions; mean curve "
        f"{by_rep.iloc[0]:.3f} at beta = {by_rep.index[0]:g} -> {by_rep.iloc[-1]:.3f} at "
        f"beta = {by_rep.index[-1]:g}, peak {by_rep.max():.3f} at beta = {by_rep.idxmax():g}"
    )
    rising = np.concatenate([[True], steps >= -AGREEMENT_FLOOR])
    return r, _agreement_text(rising, by_rep.index.to_numpy()), detail


def _approaches(group: Any, claim: Claim) -> tuple[np.ndarray, str, str] | None:
    diff = _differences(group, claim)
    if diff is None or diff.empty:
        return None
    gap = -diff  # Ideal - A
    betas = np.sort(gap.index.get_level_values("rationality").unique().to_numpy(float))
    lo, hi = betas[0], betas[-1]
    g = gap.unstack("rationality")
    d = (g[lo] - g[hi]).dropna().to_numpy(float)
    wide = _wide(group, claim.metric)
    top = wide.xs(hi, level="rationality")
    share = (
        float(top[claim.a].mean() / top[claim.b].mean()) if top[claim.b].mean() > 0 else math.nan
    )
    mean_gap = g.mean(axis=0)
    top_gap = g[hi].dropna().to_numpy(float)
    reached = ""
    top = paired_stats(top_gap)
    closing = paired_stats(d)
    closes = closing["effect"] > 0 and closing["wilcoxon_p"] < 0.05
    if (
        not closes
        and top_gap.size >= MIN_WILCOXON_N
        and top["effect"] < 0
        and math.isfinite(top["wilcoxon_p"])
        and top["wilcoxon_p"] < 0.05
    ):
        # already above Ideal at the top beta (significantly): nothing left to approach, the
        # claim holds; the test reported is the one on the top-beta gap
        d = -top_gap
        reached = (
            f"; {METHODS.get(claim.a, claim.a)} is above Ideal at the top beta (gap "
            f"{top['effect']:.3f}, Wilcoxon p = {top['wilcoxon_p']:.2g}): the test is on that gap"
        )
    detail = (
        f"gap = belief(Ideal) - belief({METHODS.get(claim.a, claim.a)}): {mean_gap[lo]:.3f} at "
        f"beta = {lo:g}, {mean_gap[hi]:.3f} at beta = {hi:g} (largest {mean_gap.max():.3f} at "
        f"beta = {mean_gap.idxmax():g}); at the top beta "
        f"{METHODS.get(claim.a, claim.a)} holds {share:.0%} of Ideal's belief" + reached
    )
    return d, f"top-beta share of Ideal {share:.0%}", detail


def _not_wrong(group: Any, claim: Claim, true_index: int) -> tuple[np.ndarray, str, str] | None:
    methods = set(group["method"])
    if claim.a not in methods or claim.b not in methods:
        return None
    sub = group[group["rationality"] > 0]
    a = sub[sub["method"] == claim.a]
    b = sub[sub["method"] == claim.b]
    betas = np.sort(a["rationality"].unique())
    ok, why = [], []
    for beta in betas:
        ab = a[a["rationality"] == beta]
        modal = int(ab["map_index"].mode().min())
        ent_a = float(ab["entropy"].mean())
        ent_b = float(b[b["rationality"] == beta]["entropy"].mean())
        good = modal == true_index or ent_a > ent_b
        ok.append(good)
        if not good:
            why.append(f"beta = {beta:g}: MAP {modal}, entropy {ent_a:.3f} <= Ideal's {ent_b:.3f}")
    agree = np.asarray(ok)
    detail = (
        f"MAP is the true hypothesis ({true_index}) or entropy exceeds Ideal's at "
        f"{int(agree.sum())} of {agree.size} betas"
        + ("; fails at " + "; ".join(why) if why else "")
    )
    return agree.astype(float), _agreement_text(agree, betas), detail


def simulation_claims(table: Any, alpha: float = 0.05) -> Any:
    """The claims table (pandas DataFrame with :data:`CLAIM_COLUMNS`) of simulation rows."""
    import pandas as pd

    rows = []
    cols = [c for c in GROUP_COLUMNS if c in table.columns]
    for gkey, group in table.groupby(cols, sort=True) if len(table) and cols else ():
        gkey = gkey if isinstance(gkey, tuple) else (gkey,)
        info = dict(zip(cols, gkey, strict=True))
        label = setting_label(info.get("task_params", ""), info.get("generators", ""))
        methods = set(group["method"])
        for claim in CLAIMS:
            row: dict[str, Any] = {"task": info["task"], "setting": label, "claim": claim.text}
            missing = [m for m in (claim.a, claim.b) if m and m not in methods]
            if missing:
                names = ", ".join(METHODS.get(m, m) for m in missing)
                rows.append(not_tested(row, f"learner(s) {names} not run"))
                continue
            if not (group["rationality"] > 0).any():
                rows.append(not_tested(row, "no rationality > 0 in the grid"))
                continue
            if claim.kind == "not_wrong":
                if not {"map_index", "true_index"} <= set(group.columns):
                    rows.append(not_tested(row, "the table has no map_index/true_index columns"))
                    continue
                true_index = int(group["true_index"].iloc[0])
                res = _not_wrong(group, claim, true_index)
                assert res is not None
                agree, by_beta, detail = res
                row.update(
                    effect=float(agree.mean()),
                    se=math.nan,
                    n=int(group["repetition"].nunique()),
                    wilcoxon_p=math.nan,
                    ttest_p=math.nan,
                    verdict="reproduced" if agree.all() else "not reproduced",
                    by_beta=by_beta,
                    detail=detail,
                )
                rows.append(row)
                continue
            if claim.kind == "rises":
                res = _rises(group, claim)
            elif claim.kind == "approaches":
                res = _approaches(group, claim)
            else:
                d = per_repetition_differences(group, claim)
                res = None
                if d is not None and d.size:
                    sign = ">" if claim.direction > 0 else "<"
                    detail = (
                        f"mean over repetitions of mean_beta>0 [{claim.metric}"
                        f"({METHODS.get(claim.a, claim.a)}) - {claim.metric}"
                        f"({METHODS.get(claim.b, claim.b)})] (claimed {sign} 0), n = {d.size}"
                    )
                    res = (d, per_beta_agreement(group, claim), detail)
            if res is None or res[0].size == 0:
                rows.append(not_tested(row, "no paired repetitions"))
                continue
            d, by_beta, detail = res
            s = paired_stats(d)
            if "note" in s:
                detail += f"; {s['note']}"
            verdict_ = verdict(s, claim.direction, alpha)
            if verdict_ == "underpowered":
                detail += (
                    f"; {s['n']} repetitions: a two-sided Wilcoxon test needs at least "
                    f"{MIN_WILCOXON_N} to reach p < {alpha:g}"
                )
            row.update(
                effect=s["effect"],
                se=s["se"],
                n=s["n"],
                wilcoxon_p=s["wilcoxon_p"],
                ttest_p=s["ttest_p"],
                verdict=verdict_,
                by_beta=by_beta,
                detail=detail,
            )
            rows.append(row)
    return pd.DataFrame(rows, columns=list(CLAIM_COLUMNS))
