"""The verdicts' tests: a claim on the log belief in the truth (a proper score) is tested on its
mean, every other claim by a signed-rank test that must point the claimed way.

The population below is exact, not sampled: two hypotheses under a uniform prior, the truth
drawn from the prior, four Bernoulli observations of success rate 0.75 under the truth (0.25
under the other), and the exact posterior beside the same posterior sharpened (tempered by 3,
an overconfident learner). Its 1024 units hold every outcome in proportion to its
probability, so the tests' numbers are those of the distribution itself.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from choiceset.experiments._claims import (
    MIN_WILCOXON_N,
    paired_stats,
    verdict,
    verdict_test,
)
from choiceset.experiments.kinds.simulation._claims import simulation_claims

TEMPER = 3.0


def _population() -> tuple[np.ndarray, np.ndarray]:
    """Per unit: the log belief in the truth of the exact posterior and of the sharpened one
    (by symmetry the truth is hypothesis 1 in every unit's outcome counts)."""
    n_obs, rate = 4, 0.75
    k = np.arange(n_obs + 1)
    like_true = stats.binom.pmf(k, n_obs, rate)
    like_other = stats.binom.pmf(k, n_obs, 1 - rate)
    exact = like_true / (like_true + like_other)
    sharp = exact**TEMPER / (exact**TEMPER + (1 - exact) ** TEMPER)
    counts = np.rint(like_true * 1024).astype(np.int64)  # 4, 48, 216, 432, 324: exact
    assert counts.sum() == 1024
    return np.repeat(np.log(exact), counts), np.repeat(np.log(sharp), counts)


def test_a_rank_test_prefers_an_overconfident_posterior_and_the_mean_does_not():
    exact, sharp = _population()
    d = exact - sharp  # the exact posterior minus the overconfident one, per unit
    # the exact posterior has the higher expected log score (the log score is proper)...
    assert d.mean() > 0.15
    # ...yet the overconfident one is better in most units, and the signed-rank test says so
    assert np.mean(d < 0) > 0.7
    assert stats.wilcoxon(d, alternative="less").pvalue < 1e-20
    s = paired_stats(d)
    assert s["rank_sign"] == -1 and s["wilcoxon_p"] < 1e-20
    assert s["ttest_p"] < 1e-6
    # the log score's claims are judged on the mean: the exact posterior wins, the
    # overconfident one does not, whichever way the claim is put
    assert verdict_test("log_belief") == "mean"
    assert verdict(s, +1, 0.05, "mean") == "reproduced"
    assert verdict(paired_stats(-d), +1, 0.05, "mean") == "not reproduced"
    # a signed-rank verdict whose ranks point against the claim is never "reproduced", even
    # where the mean has the claimed sign (the two would judge different quantities)
    assert verdict(s, +1, 0.05, "wilcoxon") == "not reproduced"
    assert verdict(paired_stats(-d), -1, 0.05, "wilcoxon") == "not reproduced"


@pytest.mark.parametrize("metric", ["belief_true", "entropy", "map_hit", "error", "regret"])
def test_other_metrics_keep_the_signed_rank_test(metric):
    assert verdict_test(metric) == "wilcoxon"


def test_the_verdict_reads_the_chosen_tests_p_value():
    s = {"n": 20, "effect": 1.0, "wilcoxon_p": 0.01, "ttest_p": 0.2, "rank_sign": 1}
    assert verdict(s, +1, 0.05, "wilcoxon") == "reproduced"
    assert verdict(s, +1, 0.05, "mean") == "not reproduced"
    assert verdict({**s, "n": MIN_WILCOXON_N - 1}, +1, 0.05, "mean") == "underpowered"
    assert verdict({**s, "ttest_p": math.nan}, +1, 0.05, "mean") == "not reproduced"


def _rows(exact: np.ndarray, sharp: np.ndarray) -> pd.DataFrame:
    """A results table of two learners over the population's units at one beta > 0 (and the
    prior at beta = 0), the truth swept over both hypotheses."""
    n = exact.size
    truth = np.arange(n) % 2
    frames = []
    for method, lb in (("ours", exact), ("birl", sharp)):
        for beta in (0.0, 1.0):
            lbt = lb if beta > 0 else np.full(n, math.log(0.5))
            b = np.exp(lbt)
            frames.append(
                pd.DataFrame(
                    {
                        "task": "toy-v0",
                        "task_params": [f'{{"truth":{t}}}' for t in truth],
                        "generators": "",
                        "method": method,
                        "rationality": beta,
                        "repetition": np.arange(n) // 2,
                        "true_index": truth,
                        "truth": truth,
                        "n_hypotheses": 2,
                        "belief_true": b,
                        "log_belief": lbt,
                        "log_belief_true": lbt,
                        "entropy": -(b * np.log(b) + (1 - b) * np.log1p(-b)),
                        "map_index": np.where(b >= 0.5, truth, 1 - truth),
                        "map_hit": (b >= 0.5).astype(float),
                        "map_correct": b >= 0.5,
                    }
                )
            )
    return pd.concat(frames, ignore_index=True)


def test_the_log_score_claim_is_won_by_the_calibrated_learner_and_says_where_ranks_disagree():
    exact, sharp = _population()
    claims = simulation_claims(_rows(exact, sharp))
    row = claims[claims["claim"] == "Ours > BIRL on log belief in the truth"].iloc[0]
    assert row["verdict"] == "reproduced", row["detail"]
    assert "verdict on the mean (paired t-test of the mean" in row["detail"]
    better = int(np.count_nonzero(exact > sharp))
    assert f"Ours better in {better} of {exact.size} units" in row["detail"]
    # the overconfident learner in Ours' place loses the same claim
    swapped = simulation_claims(_rows(sharp, exact))
    row = swapped[swapped["claim"] == "Ours > BIRL on log belief in the truth"].iloc[0]
    assert row["verdict"] == "not reproduced"
