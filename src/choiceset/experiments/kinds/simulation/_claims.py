"""The simulation's claims: the paper's claims tested on the simulation's rows (private).

Claims are tested per task setting, with their shape, not only as pooled means:

* **comparisons** "A <op> B on metric": the per-repetition difference
  ``d_r = mean over beta > 0 of (metric_A - metric_B)`` (at beta = 0 the simulated human is
  uniformly random and every learner's belief is the prior); effect ``mean(d_r)``, its standard
  error, a two-sided paired Wilcoxon signed-rank p and a paired t-test p; the verdict's test is
  the Wilcoxon, except on the log belief in the truth, a proper score, whose claims are about
  its expectation and are tested on the mean (the t-test;
  :func:`~choiceset.experiments._claims.verdict_test`), with the units' median and how often A
  is better in the detail;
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
    bulk_text,
    not_tested,
    paired_stats,
    setting_label,
    stat_columns,
    verdict,
    verdict_p,
    verdict_test,
    verdict_test_label,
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
    # the pivot table of the mean, by a groupby (the same frame, about 3x faster)
    return sub.groupby(["repetition", "rationality", "method"])[metric].mean().unstack("method")


def _differences(group: Any, claim: Claim) -> Any:
    """Paired differences ``metric_A - metric_B`` indexed by (repetition, beta > 0), or None."""
    methods = set(group["method"].unique())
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

    if claim.a not in set(group["method"].unique()):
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


def _not_wrong(group: Any, claim: Claim, truths: list[int]) -> tuple[np.ndarray, str, str] | None:
    """At every beta > 0: A's most frequent MAP over the repetitions of each truth is that truth
    (every truth, when the truth is permuted), or A's mean entropy exceeds B's (Ideal's)."""
    methods = set(group["method"].unique())
    if claim.a not in methods or claim.b not in methods:
        return None
    sub = group[group["rationality"] > 0]
    a = sub[sub["method"] == claim.a]
    b = sub[sub["method"] == claim.b]
    betas = np.sort(a["rationality"].unique())
    ok, why = [], []
    for beta in betas:
        ab = a[a["rationality"] == beta]
        modal = _modal_maps(ab, truths)
        ent_a = float(ab["entropy"].mean())
        ent_b = float(b[b["rationality"] == beta]["entropy"].mean())
        good = all(m == t for t, m in modal.items()) or ent_a > ent_b
        ok.append(good)
        if not good:
            maps = ", ".join(str(m) for m in modal.values())
            why.append(f"beta = {beta:g}: MAP {maps}, entropy {ent_a:.3f} <= Ideal's {ent_b:.3f}")
    agree = np.asarray(ok)
    which = ", ".join(str(t) for t in truths)
    detail = (
        f"MAP is the true hypothesis ({which}) or entropy exceeds Ideal's at "
        f"{int(agree.sum())} of {agree.size} betas"
        + ("; fails at " + "; ".join(why) if why else "")
    )
    return agree.astype(float), _agreement_text(agree, betas), detail


def _modal_maps(rows: Any, truths: list[int]) -> dict[int, int]:
    """``{truth: most frequent MAP index}`` (ties: the smallest index)."""
    if len(truths) == 1:
        return {truths[0]: int(rows["map_index"].mode().min())}
    return {
        int(t): int(g["map_index"].mode().min()) for t, g in rows.groupby(TRUTH_COLUMN, sort=True)
    }


# -- the truth permuted ------------------------------------------------------------------------

#: Column of the truth a row was simulated with, where the truth is permuted.
TRUTH_COLUMN = "truth"

#: Repetition units of a truth-permuted setting: ``truth * UNIT_STRIDE + repetition``.
UNIT_STRIDE = 1_000_000

#: Share of Ideal's mean belief in the truth Ours must reach (our person, the top beta).
IDEAL_SHARE = 0.6

#: The claims added where the truth is permuted (the units are (truth, repetition) pairs).
TRUTH_CLAIMS: tuple[Claim, ...] = (
    Claim(
        "Ours' mean log belief in the truth is above the prior's at every beta > 0",
        "log_belief",
        "ours",
        "",
        +1,
        "above_prior",
    ),
    Claim("Ours > Noise on log belief in the truth", "log_belief", "ours", "noise", +1),
    Claim("Ours > BIRL on log belief in the truth", "log_belief", "ours", "birl", +1),
    Claim(
        "Ours' MAP hit rate at the top beta is >= 0.5 and >= twice chance",
        "map_hit",
        "ours",
        "",
        +1,
        "map_rate",
    ),
    Claim(
        f"Ours holds >= {IDEAL_SHARE:.0%} of Ideal's mean belief in the truth at the top beta"
        " (our person)",
        "belief_true",
        "ours",
        "ideal",
        +1,
        "ideal_share",
    ),
)


def pool_truths(table: Any) -> Any:
    """Rows of truth-permuted settings (``truth`` in ``task_params``) with the truth taken out
    of ``task_params`` and ``repetition`` made the (truth, repetition) unit; a ``truth`` column
    holds the truth. Other rows are unchanged."""
    import json

    if not len(table) or "task_params" not in table.columns:
        return table
    params: list[Any] = [
        json.loads(p) if isinstance(p, str) and p else {} for p in table["task_params"]
    ]
    permuted = np.asarray([isinstance(p, dict) and "truth" in p for p in params])
    if not permuted.any():
        return table
    out = table.copy()
    truth = (out[TRUTH_COLUMN] if TRUTH_COLUMN in out.columns else out["true_index"]).to_numpy()
    out.loc[permuted, "task_params"] = [
        json.dumps(
            {k: v for k, v in p.items() if k != "truth"}, sort_keys=True, separators=(",", ":")
        )
        for p, keep in zip(params, permuted, strict=True)
        if keep
    ]
    reps = out["repetition"].to_numpy().astype(np.int64)
    units = np.where(permuted, truth.astype(np.int64) * UNIT_STRIDE + reps, reps)
    out["repetition"] = units
    out[TRUTH_COLUMN] = truth
    out["truth_permuted"] = permuted
    return out


def _above_prior_by_beta(
    group: Any, method: str, metric: str, alpha: float
) -> tuple[list[float], list[dict[str, Any]], list[bool]]:
    """Per beta > 0 for ``method``: the betas, the paired statistics of the units'
    ``metric - log(1 / H)`` and whether each is positive and significant."""
    sub = group[(group["method"] == method) & (group["rationality"] > 0)]
    log_prior = -np.log(sub["n_hypotheses"].to_numpy(float))
    sub = sub.assign(_d=sub[metric].to_numpy(float) - log_prior)
    betas, stats_, holds = [], [], []
    for beta, g in sub.groupby("rationality", sort=True):
        s = paired_stats(g.groupby("repetition")["_d"].mean().to_numpy(np.float64))
        betas.append(float(beta))
        stats_.append(s)
        holds.append(verdict(s, +1, alpha, verdict_test(metric)) == "reproduced")
    return betas, stats_, holds


def _ideal_reference(group: Any, metric: str, alpha: float) -> str:
    """The same test for Ideal (a diagnostic beside Ours' verdict; empty without Ideal's
    rows): where even Ideal is not above the prior, the data hold too little evidence at that
    beta, or Ideal's model of the person is wrong (the paper's person is not Boltzmann)."""
    if "ideal" not in set(group["method"].unique()):
        return ""
    betas, stats_, holds = _above_prior_by_beta(group, "ideal", metric, alpha)
    if not betas:
        return ""
    worst = int(np.argmin([s["effect"] for s in stats_]))
    return (
        f"; for reference Ideal: above the prior at {int(np.sum(holds))} of {len(holds)} betas, "
        f"smallest mean {stats_[worst]['effect']:.3f} at beta = {betas[worst]:g}"
    )


def _possessive(name: str) -> str:
    return f"{name}'" if name.endswith("s") else f"{name}'s"


def _one_answer(group: Any, method: str, beta: float) -> tuple[int, float] | None:
    """``(h, share)``: the hypothesis ``method``'s MAP names most often at ``beta`` over every
    unit, whatever its truth, and the share of units where it does (``None`` without MAP
    rows). Where the truth is swept a learner that reads the data has a share near the
    truths' own shares; a share near 1 is one answer given whatever the person wants."""
    if "map_index" not in group.columns:
        return None
    sub = group[(group["method"] == method) & (group["rationality"] == beta)]
    maps = sub.groupby("repetition")["map_index"].first().to_numpy(np.float64)
    maps = maps[np.isfinite(maps) & (maps >= 0)].astype(np.int64)
    if maps.size == 0:
        return None
    counts = np.bincount(maps)
    return int(np.argmax(counts)), float(np.max(counts) / maps.size)


def _above_prior(group: Any, claim: Claim, alpha: float, details: bool = True) -> dict[str, Any]:
    """Per beta > 0: the units' ``log_belief - log(1 / H)``; holds when it is positive and
    significant at every beta (the mean's test: a proper score's claim is about its
    expectation). Effect: the smallest mean over the betas. The detail gives Ideal's result on
    the same test beside it (:func:`_ideal_reference`; not with ``details=False``)."""
    betas, stats_, holds = _above_prior_by_beta(group, claim.a, claim.metric, alpha)
    worst = int(np.argmin([s["effect"] for s in stats_]))
    s = stats_[worst]
    agree = np.asarray(holds)
    n = min(int(x["n"]) for x in stats_)
    verdict_ = (
        "underpowered"
        if n < MIN_WILCOXON_N
        else ("reproduced" if agree.all() else "not reproduced")
    )
    detail = (
        f"mean over units of log b(truth) - log(1/H) per beta > 0 (claimed > 0 at every beta), "
        f"n = {n} (truth, repetition) units; smallest mean {s['effect']:.3f} at beta = "
        f"{betas[worst]:g} ({verdict_test_label(verdict_test(claim.metric))} p = "
        f"{verdict_p(s, verdict_test(claim.metric)):.2g} there, Wilcoxon p = "
        f"{s['wilcoxon_p']:.2g})"
        + (_ideal_reference(group, claim.metric, alpha) if details else "")
    )
    if not holds[worst] and TRUTH_COLUMN in group.columns:
        mine = _one_answer(group, claim.a, betas[worst])
        ideal = _one_answer(group, "ideal", betas[worst]) if claim.a != "ideal" else None
        if mine is not None:
            detail += (
                f"; at beta = {betas[worst]:g} {_possessive(METHODS.get(claim.a, claim.a))} MAP is "
                f"hypothesis {mine[0]} in {mine[1]:.0%} of the units, whatever their truth"
                + (f" (Ideal's most frequent MAP: {ideal[1]:.0%})" if ideal is not None else "")
            )
    return {
        "effect": s["effect"],
        "se": s["se"],
        "n": n,
        "wilcoxon_p": max(float(x["wilcoxon_p"]) for x in stats_),
        "ttest_p": max(float(x["ttest_p"]) for x in stats_),
        "verdict": verdict_,
        "by_beta": _agreement_text(agree, np.asarray(betas)),
        "detail": detail,
    }


def _top(group: Any, method: str, metric: str) -> Any:
    """Per unit: ``metric`` of ``method`` at the top beta."""
    top = float(group["rationality"].max())
    sub = group[(group["method"] == method) & (group["rationality"] == top)]
    return sub.groupby("repetition")[metric].mean()


def _map_rate(group: Any, claim: Claim) -> tuple[np.ndarray, str, str]:
    n_h = int(group["n_hypotheses"].max())
    need = max(0.5, 2.0 / n_h)
    hits = _top(group, claim.a, claim.metric)
    d = hits.to_numpy(np.float64) - need
    from ...._onesided import one_sided_bound

    detail = (
        f"MAP hit rate of {METHODS.get(claim.a, claim.a)} at the top beta "
        f"{hits.mean():.3f} (needs >= {need:.3f}: 0.5 and twice chance 2/{n_h}); test on "
        f"hit - {need:.3f} per unit, n = {d.size}; on a one-parameter family of {n_h} "
        f"hypotheses, sets of 'less' alternatives only cannot exceed H_H/H = "
        f"{one_sided_bound(n_h):.3f} averaged over truths (docs/theory.md, one-sided sets)"
    )
    return d, f"hit rate {hits.mean():.2f}", detail


def _ideal_share(group: Any, claim: Claim) -> tuple[np.ndarray, str, str]:
    a = _top(group, claim.a, claim.metric)
    b = _top(group, claim.b, claim.metric)
    both = a.index.intersection(b.index)
    d = (a[both] - IDEAL_SHARE * b[both]).to_numpy(np.float64)
    share = float(a[both].mean() / b[both].mean()) if b[both].mean() > 0 else math.nan
    detail = (
        f"{METHODS.get(claim.a, claim.a)} holds {share:.0%} of Ideal's mean belief in the truth "
        f"at the top beta, averaged over truths; test on belief(Ours) - {IDEAL_SHARE} "
        f"belief(Ideal) per unit, n = {d.size}"
    )
    return d, f"share of Ideal {share:.0%}", detail


def simulation_claims(
    table: Any, alpha: float = 0.05, *, about: str | None = None, details: bool = True
) -> Any:
    """The claims table (pandas DataFrame with :data:`CLAIM_COLUMNS`) of simulation rows.

    A setting whose entry sweeps the truth (``truth`` in its ``task_params``) is tested once,
    pooled over its truths: the units are (truth, repetition) pairs, and the claims on proper
    scores (:data:`TRUTH_CLAIMS`) are added; its per-truth numbers are in the report.
    ``about``: only the claims about that learner (e.g. ``"ours"``). ``details=False`` leaves
    out what only the texts need (the per-beta agreement and Ideal's reference beside a
    claim): the verdicts and statistics are the same, for the fixed-answer guard."""
    import pandas as pd

    table = _slim(pool_truths(table))
    rows = []
    cols = [c for c in GROUP_COLUMNS if c in table.columns]
    for gkey, group in table.groupby(cols, sort=True) if len(table) and cols else ():
        gkey = gkey if isinstance(gkey, tuple) else (gkey,)
        info = dict(zip(cols, gkey, strict=True))
        label, permuted = _setting_of(info, group)
        baseline: dict[str, str | None] = {}
        for claim in CLAIMS + (TRUTH_CLAIMS if permuted else ()):
            if about is not None and claim.a != about:
                continue
            row: dict[str, Any] = {"task": info["task"], "setting": label, "claim": claim.text}
            row = _claim_row(group, claim, row, alpha, permuted, details)
            if permuted and _needs_baseline(claim):
                row = _with_baseline(row, group, claim.metric, alpha, baseline)
            rows.append(row)
    return pd.DataFrame(rows, columns=list(CLAIM_COLUMNS))


#: Scores of the truth on which a claim about Ours must also beat every fixed answer (where the
#: truth is permuted): a learner that answers one hypothesis whatever the data scores each of
#: them too, and a claim it could pass would not show inference.
BASELINE_METRICS = ("belief_true", "log_belief", "map_hit")
#: The kinds of claim a fixed answer could pass: a comparison with another learner (which may
#: do worse than a fixed answer), approaching Ideal and a share of Ideal's belief (Ideal may
#: move towards the fixed answer). A fixed answer fails the others by their form: its belief
#: is flat in beta ("rises"), its log score is below the flat prior's (the prior is the best
#: fixed belief under the log score when every truth is swept), its MAP hit rate is chance.
BASELINE_KINDS = ("compare", "approaches", "ideal_share")


def _needs_baseline(claim: Claim) -> bool:
    return claim.a == "ours" and claim.metric in BASELINE_METRICS and claim.kind in BASELINE_KINDS


def _with_baseline(
    row: dict[str, Any], group: Any, metric: str, alpha: float, memo: dict[str, str | None]
) -> dict[str, Any]:
    """A reproduced claim about Ours stays reproduced only if Ours beats every fixed answer
    on ``metric`` (mean over beta > 0 per (truth, repetition) unit); else it is not
    reproduced, and the detail says which answer is as good."""
    if row.get("verdict") != "reproduced":
        return row
    if metric not in memo:
        from ..._guard import constant_scores, fixed_answer_baseline

        ours = group[(group["method"] == "ours") & (group["rationality"] > 0)]
        n_h = int(group["n_hypotheses"].max()) if "n_hypotheses" in group.columns else 0
        found = None
        if len(ours) and n_h >= 2:
            found = fixed_answer_baseline(
                ours,
                range(n_h),
                constant_scores,
                metric,
                +1,
                "repetition",
                alpha,
                label=lambda k: f"hypothesis {k}",
            )
        memo[metric] = found
    why = memo[metric]
    if why is None:
        return row
    return {**row, "verdict": "not reproduced", "detail": f"{row['detail']}; {why}"}


#: The columns the claims read (a results table holds many more: copying them in every
#: filter was most of the claims' time).
_CLAIM_INPUTS = (
    *GROUP_COLUMNS,
    "method",
    "rationality",
    "repetition",
    "truth_permuted",
    "true_index",
    "n_hypotheses",
    "belief_true",
    "log_belief",
    "log_belief_true",
    "entropy",
    "risk",
    "map_index",
    "map_hit",
    "map_correct",
)


def _slim(table: Any) -> Any:
    keep = [c for c in dict.fromkeys((*_CLAIM_INPUTS, TRUTH_COLUMN)) if c in table.columns]
    return table[keep] if len(keep) < len(table.columns) else table


def _setting_of(info: dict[str, Any], group: Any) -> tuple[str, bool]:
    """``(setting label, whether the truth is permuted)`` of one group of pooled rows."""
    label = setting_label(info.get("task_params", ""), info.get("generators", ""))
    permuted = "truth_permuted" in group.columns and bool(group["truth_permuted"].any())
    if permuted:
        n_t = int(group[TRUTH_COLUMN].nunique())
        label = "; ".join(x for x in (label, f"truth permuted over {n_t} hypotheses") if x)
    return label, permuted


def simulation_guard(table: Any, alpha: float = 0.05) -> Any:
    """The fixed-answer guard of simulation rows (``choiceset.experiments._guard``): per task
    setting, each hypothesis in turn as the fixed answer in place of Ours, and the claims about
    Ours it passes. A setting whose truth is not permuted is guarded too: there the answer
    equal to the truth passes, which is what the guard is for."""
    from ..._guard import guard_frame, guard_rows

    table = _slim(pool_truths(table))
    cols = [c for c in GROUP_COLUMNS if c in table.columns]
    if not len(table) or not cols or "n_hypotheses" not in table.columns:
        return guard_frame([])
    groups = []
    for gkey, group in table.groupby(cols, sort=True):
        gkey = gkey if isinstance(gkey, tuple) else (gkey,)
        info = dict(zip(cols, gkey, strict=True))
        label, _ = _setting_of(info, group)
        n_h = int(group["n_hypotheses"].max())
        groups.append((str(info["task"]), label, group, list(range(n_h))))
    rows = guard_rows(
        "simulation",
        groups,
        lambda t: simulation_claims(t, alpha, about="ours", details=False),
        lambda text: text.startswith("Ours"),
    )
    return guard_frame(rows)


def _claim_row(
    group: Any,
    claim: Claim,
    row: dict[str, Any],
    alpha: float,
    permuted: bool,
    details: bool = True,
) -> dict[str, Any]:
    """One claims row of one setting."""
    methods = set(group["method"].unique())
    missing = [m for m in (claim.a, claim.b) if m and m not in methods]
    if missing:
        names = ", ".join(METHODS.get(m, m) for m in missing)
        return not_tested(row, f"learner(s) {names} not run")
    if not (group["rationality"] > 0).any():
        return not_tested(row, "no rationality > 0 in the grid")
    if claim.kind == "not_wrong":
        return _not_wrong_row(group, claim, row, permuted)
    if claim.kind in ("above_prior", "map_rate", "ideal_share"):
        needed = {"above_prior": {"log_belief", "n_hypotheses"}, "map_rate": {"map_hit"}}
        lacking = sorted(needed.get(claim.kind, set()) - set(group.columns))
        if lacking:
            return not_tested(row, f"the table has no {', '.join(lacking)} column")
        if permuted and int(group[TRUTH_COLUMN].nunique()) < 2:
            return not_tested(row, "the truth takes one value: a constant answer could pass")
        if claim.kind == "above_prior":
            row.update(_above_prior(group, claim, alpha, details))
            return row
        if claim.kind == "ideal_share" and "-intended-" in str(row["task"]):
            return not_tested(row, "a claim about our (Boltzmann) person, not the paper's")
    res = _result(group, claim, details)
    if res is None or res[0].size == 0:
        return not_tested(row, "no paired repetitions")
    d, by_beta, detail = res
    s = paired_stats(d)
    if "note" in s:
        detail += f"; {s['note']}"
    test = verdict_test(claim.metric)
    if test == "mean":
        detail += bulk_text(d, s, claim.direction, METHODS.get(claim.a, claim.a))
    verdict_ = verdict(s, claim.direction, alpha, test)
    if verdict_ == "underpowered":
        detail += (
            f"; {s['n']} repetitions: a two-sided Wilcoxon test needs at least "
            f"{MIN_WILCOXON_N} to reach p < {alpha:g}"
        )
    row.update(**stat_columns(s), verdict=verdict_, by_beta=by_beta, detail=detail)
    return row


def _result(group: Any, claim: Claim, details: bool = True) -> tuple[np.ndarray, str, str] | None:
    """``(per-unit values tested, by_beta text, detail)`` of a tested claim."""
    if claim.kind == "rises":
        return _rises(group, claim)
    if claim.kind == "approaches":
        return _approaches(group, claim)
    if claim.kind == "map_rate":
        return _map_rate(group, claim)
    if claim.kind == "ideal_share":
        return _ideal_share(group, claim)
    d = per_repetition_differences(group, claim)
    if d is None or not d.size:
        return None
    sign = ">" if claim.direction > 0 else "<"
    detail = (
        f"mean over repetitions of mean_beta>0 [{claim.metric}"
        f"({METHODS.get(claim.a, claim.a)}) - {claim.metric}"
        f"({METHODS.get(claim.b, claim.b)})] (claimed {sign} 0), n = {d.size}"
    )
    return d, per_beta_agreement(group, claim) if details else "", detail


def _not_wrong_row(group: Any, claim: Claim, row: dict[str, Any], permuted: bool) -> dict[str, Any]:
    if not {"map_index", "true_index"} <= set(group.columns):
        return not_tested(row, "the table has no map_index/true_index columns")
    if permuted:
        truths = sorted(int(t) for t in group[TRUTH_COLUMN].unique())
    else:
        truths = [int(group["true_index"].iloc[0])]
    res = _not_wrong(group, claim, truths)
    assert res is not None
    agree, by_beta, detail = res
    unit_cols = [TRUTH_COLUMN, "repetition"] if permuted else ["repetition"]
    n = int(group[unit_cols].drop_duplicates().shape[0])
    # the same power rule as every other claim: with fewer units than a two-sided Wilcoxon
    # needs, a modal MAP per truth is too noisy to call
    if n < MIN_WILCOXON_N:
        verdict_ = "underpowered"
    else:
        verdict_ = "reproduced" if agree.all() else "not reproduced"
    row.update(
        effect=float(agree.mean()),
        se=math.nan,
        n=n,
        wilcoxon_p=math.nan,
        ttest_p=math.nan,
        verdict=verdict_,
        by_beta=by_beta,
        detail=detail,
    )
    return row
