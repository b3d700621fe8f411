"""Claims tables (private): the statistics every kind of work's claims share, and the claims
of a results table gathered from every kind.

A claims table has :data:`CLAIM_COLUMNS`; its verdicts are "reproduced" (the claimed sign and
p < alpha on the verdict's two-sided paired test), "not reproduced", "underpowered" (fewer
pairs than a two-sided Wilcoxon test needs to reach p < alpha: n < 6 at 0.05) and "not
tested" (a learner is not in the table). Which claims exist is each kind's business
(``kinds/``).

The verdict's test depends on the metric (:func:`verdict_test`): a claim on the log belief in the
truth, a proper score, is a claim about its *expectation*, and is tested on the mean (paired
t-test, the Diebold-Mariano test of equal expected scores for independent units); every other
claim by a two-sided Wilcoxon signed-rank test. A rank test is not fit for a proper score: it
counts a confident error of -25 nats as one rank among small differences, so a learner that
is a little more confident in most units and very wrong in a few wins it (it prefers an
overconfident posterior to the exact one, ``tests/test_claims_tests.py``). Both p-values are
in every row; :func:`bulk_text` says where the two disagree.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._kinds import kind_frames, kinds, split_rows

#: Smallest number of paired repetitions at which a two-sided Wilcoxon signed-rank test can
#: reach p < 0.05 (n = 5 gives at best p = 0.0625).
MIN_WILCOXON_N = 6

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


def _short_json(text: str) -> str:
    """``{"a": {"b": 1}, "c": [1, 2]}`` -> ``a.b=1 c=[1,2]`` (compact and readable)."""
    import json

    try:
        data = json.loads(text)
    except (TypeError, ValueError):
        return str(text)

    def flat(prefix: str, v: Any) -> list[str]:
        if isinstance(v, dict):
            return [x for k, w in sorted(v.items()) for x in flat(f"{prefix}{k}.", w)]
        if isinstance(v, list):
            return [f"{prefix[:-1]}=[{','.join(str(x) for x in v)}]"]
        return [f"{prefix[:-1]}={v}"]

    return " ".join(flat("", data)) if isinstance(data, dict) else str(data)


def setting_label(task_params: str, generators: str) -> str:
    """Short human-readable label of a task setting ('' for the defaults)."""
    parts = []
    if task_params not in ("", "{}"):
        parts.append(_short_json(task_params))
    if generators not in ("", "{}"):
        parts.append("generators: " + _short_json(generators))
    return "; ".join(parts)


#: Largest sample whose two-sided Wilcoxon p SciPy computes, with ties or zeros, by its exact
#: sign-flip permutation test (2**13 flips <= its 9999 resamples); above it SciPy uses the
#: normal approximation.
_EXACT_FLIPS_N = 13
_FLIPS: dict[int, np.ndarray] = {}


def _flips(n: int) -> np.ndarray:
    """Every sign pattern of ``n`` observations, ``(2**n, n)`` of +-1 (cached)."""
    got = _FLIPS.get(n)
    if got is None:
        bits = (np.arange(2**n, dtype=np.int64)[:, None] >> np.arange(n, dtype=np.int64)) & 1
        got = _FLIPS[n] = np.where(bits == 1, -1.0, 1.0)
    return got


def wilcoxon_p(d: np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p of paired differences, equal to
    ``scipy.stats.wilcoxon(d, alternative="two-sided").pvalue`` (zeros dropped from the ranks,
    no continuity correction, SciPy's choice of method). Where SciPy enumerates the
    ``2**n`` sign flips (ties or zeros and n <= 13) the same enumeration is done here on one
    array, with SciPy's comparison tolerance: the same p at a few hundredths of the cost; every
    other case is SciPy's own."""
    from scipy import stats

    d = np.asarray(d, dtype=np.float64).reshape(-1)
    n = d.size
    nonzero = d != 0
    if 0 < n <= _EXACT_FLIPS_N and nonzero.any() and np.isfinite(d).all():
        mags = np.abs(d[nonzero])
        if not nonzero.all() or np.unique(mags).size < mags.size:
            ranks = np.zeros(n)
            ranks[nonzero] = stats.rankdata(mags, method="average")
            observed = float(ranks[d > 0].sum())
            null = ((_flips(n) * d) > 0) @ ranks
            gamma = abs(np.finfo(np.float64).eps * 100 * observed)
            less = np.count_nonzero(null <= observed + gamma) / null.size
            greater = np.count_nonzero(null >= observed - gamma) / null.size
            return float(np.clip(2.0 * min(less, greater), 0.0, 1.0))
    return float(stats.wilcoxon(d, alternative="two-sided").pvalue)


def _rank_sign(d: np.ndarray) -> int:
    """The direction the signed-rank statistic points: +1 when the ranks of the positive
    differences outweigh those of the negative ones, -1 when less, 0 when even."""
    from scipy import stats

    nz = d[d != 0]
    if not nz.size:
        return 0
    ranks = stats.rankdata(np.abs(nz), method="average")
    return int(np.sign(ranks[nz > 0].sum() - ranks[nz < 0].sum()))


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
    out["wilcoxon_p"] = wilcoxon_p(d)
    out["rank_sign"] = _rank_sign(d)
    if np.ptp(d) == 0:
        out["ttest_p"] = 0.0  # constant non-zero difference: the t statistic is infinite
        out["note"] = "constant difference"
    else:
        out["ttest_p"] = float(stats.ttest_1samp(d, 0.0, alternative="two-sided").pvalue)
    return out


def stat_columns(s: dict[str, Any]) -> dict[str, Any]:
    """The claims table's statistics columns from :func:`paired_stats`' result."""
    return {k: s[k] for k in ("effect", "se", "n", "wilcoxon_p", "ttest_p")}


def not_tested(row: dict[str, Any], why: str) -> dict[str, Any]:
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
    return row


#: Metrics whose claims are about an expectation of a proper score: tested on the mean.
MEAN_TESTED_METRICS = frozenset({"log_belief", "log_belief_true"})

#: The p-value column each verdict test reads.
_TEST_COLUMN = {"wilcoxon": "wilcoxon_p", "mean": "ttest_p"}


def verdict_test(metric: str) -> str:
    """The verdict's test of claims on ``metric``: ``"mean"`` (paired t-test) for the proper
    scores of :data:`MEAN_TESTED_METRICS`, else ``"wilcoxon"`` (signed-rank)."""
    return "mean" if metric in MEAN_TESTED_METRICS else "wilcoxon"


def verdict_p(s: dict[str, Any], test: str) -> float:
    """The p-value of ``test`` (:func:`verdict_test`) in paired statistics ``s``."""
    return float(s.get(_TEST_COLUMN[test], math.nan))


def verdict_test_label(test: str) -> str:
    """How a detail names the verdict's test."""
    return "paired t-test of the mean" if test == "mean" else "two-sided Wilcoxon signed-rank"


def verdict(s: dict[str, Any], direction: int, alpha: float, test: str = "wilcoxon") -> str:
    """The verdict of paired statistics ``s``: reproduced when the effect has the sign
    ``direction`` and the p-value of ``test`` (:func:`verdict_test`) is below ``alpha`` (a
    signed-rank test's ranks pointing the same way); underpowered below
    :data:`MIN_WILCOXON_N` pairs."""
    if s["n"] < MIN_WILCOXON_N:
        return "underpowered"
    p = verdict_p(s, test)
    ok = (
        math.isfinite(s["effect"])
        and np.sign(s["effect"]) == direction
        and math.isfinite(p)
        and p < alpha
        # a significant signed-rank test must point the claimed way too: its significance
        # may come from the bulk of the units while a few carry the mean the other way
        and (test != "wilcoxon" or s.get("rank_sign", direction) == direction)
    )
    return "reproduced" if ok else "not reproduced"


def bulk_text(d: np.ndarray, s: dict[str, Any], direction: int, a: str, unit: str = "units") -> str:
    """For a claim tested on the mean: how often ``a`` does better unit by unit, the median
    difference and the Wilcoxon p, so a mean carried by a few units is visible beside the
    verdict (empty when there are no differences)."""
    d = np.asarray(d, dtype=np.float64)
    d = d[np.isfinite(d)]
    if not d.size:
        return ""
    better = int(np.count_nonzero(direction * d > 0))
    return (
        f"; verdict on the mean ({verdict_test_label('mean')}; Wilcoxon p = {s['wilcoxon_p']:.2g}):"
        f" {a} better in {better} of {d.size} {unit}, median difference {float(np.median(d)):.3g}"
    )


# names the kinds of work imported before they were public
_not_tested = not_tested
_verdict = verdict


def compute_claims(table: Any, alpha: float = 0.05) -> Any:
    """The claims table (pandas DataFrame with :data:`CLAIM_COLUMNS`) of a results table:
    every kind of work's claims on its own rows, in registration order."""
    import pandas as pd

    frames = kind_frames(split_rows(table), "claims", alpha)
    if not frames:
        return pd.DataFrame([], columns=list(CLAIM_COLUMNS))
    return frames[0] if len(frames) == 1 else pd.concat(frames, ignore_index=True)


def folder_claims(folder: Any) -> Any:
    """Claims that kinds of work read from files of a results folder (e.g. the theory checks),
    or ``None``."""
    import pandas as pd

    frames = [f for k in kinds() if (f := k.folder_claims(folder)) is not None and len(f)]
    if not frames:
        return None
    return frames[0] if len(frames) == 1 else pd.concat(frames, ignore_index=True)
