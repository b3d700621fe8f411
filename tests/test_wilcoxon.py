"""The claims' two-sided Wilcoxon p against SciPy's: the same number, ties and zeros included
(``choiceset.experiments._claims.wilcoxon_p`` enumerates SciPy's sign flips on one array)."""

from __future__ import annotations

import warnings

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from choiceset.experiments._claims import paired_stats, wilcoxon_p


def scipy_p(d: np.ndarray) -> float:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return float(stats.wilcoxon(d, alternative="two-sided").pvalue)


@settings(max_examples=20, deadline=None)
@given(
    st.lists(
        st.sampled_from([0.0, -0.5, 0.5, 1.0, -1.0, 2.5, 1e-9, -3.0, 1e6]), min_size=1, max_size=17
    )
)
def test_equal_to_scipy_with_ties_and_zeros(values):
    d = np.asarray(values, dtype=np.float64)
    if np.all(d == 0):
        return
    assert wilcoxon_p(d) == scipy_p(d)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=1, max_size=16))
def test_equal_to_scipy_on_distinct_values(values):
    d = np.asarray(values, dtype=np.float64)
    if np.all(d == 0):
        return
    a, b = wilcoxon_p(d), scipy_p(d)
    assert a == b or (np.isnan(a) and np.isnan(b))


def test_known_values_and_paired_stats_use_it():
    # all 6 differences positive, no ties: exact p = 2 / 2**6
    assert wilcoxon_p(np.arange(1.0, 7.0)) == 2 / 64
    # ties and a zero: the sign flips of the 5 non-zero ranks
    d = np.array([1.0, 1.0, 2.0, 0.0, -2.0, 3.0])
    assert wilcoxon_p(d) == scipy_p(d)
    assert paired_stats(d)["wilcoxon_p"] == scipy_p(d)
