"""Speed-ups that claim the same numbers as what they replace: each is compared bit for bit
with the expression or library function it stands in for."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

from choiceset._continuous._api import chi_draws
from choiceset._continuous._diagnostics import pareto_k
from choiceset._likelihood import apply_per_segment, segment_exp_sums


@pytest.mark.parametrize("k", [1, 2, 3, 5, 16])
@pytest.mark.parametrize("n", [1, 7, 4096])
def test_chi_draws_are_scipy_chi_rvs(k, n):
    stats = pytest.importorskip("scipy.stats")
    a, b = np.random.default_rng(k * 1000 + n), np.random.default_rng(k * 1000 + n)
    want = stats.chi.rvs(k, size=n, random_state=a)
    got = chi_draws(k, n, b)
    assert got.dtype == want.dtype and np.array_equal(got, want)
    assert a.random() == b.random()  # the same draws taken from the stream


def _log_weights(rng: np.random.Generator, kind: int) -> np.ndarray:
    n = int(rng.integers(20, 3000))
    if kind == 0:
        return rng.standard_normal(n) * rng.uniform(0.01, 10)
    if kind == 1:
        return rng.standard_t(2, n) * rng.uniform(0.1, 5)
    if kind == 2:
        return np.log(rng.pareto(rng.uniform(0.2, 3), n) + 1e-12)
    if kind == 3:
        return np.round(rng.standard_normal(n), 1)  # ties
    lw = rng.standard_normal(n) * 50
    lw[rng.random(n) < 0.1] = -np.inf  # dropped before the fit
    return lw


@pytest.mark.parametrize("kind", range(5))
def test_pareto_k_is_arviz_psislw(kind):
    pytest.importorskip("arviz")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import arviz as az
    rng = np.random.default_rng(kind)
    for _ in range(60):
        lw = _log_weights(rng, kind)
        finite = lw[np.isfinite(lw)]
        _, k = az.psislw(finite - finite.max(), reff=1.0)
        want, got = float(np.asarray(k)), pareto_k(lw)
        assert got == want or (np.isnan(got) and np.isnan(want))
    assert pareto_k(np.zeros(19)) == float("inf")  # too few weights


@pytest.mark.parametrize("n_sets", [1, 5, 64, 65, 300])
def test_per_segment_operations_are_the_repeated_ones(n_sets):
    rng = np.random.default_rng(n_sets)
    sizes = rng.integers(1, 9, size=n_sets)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.intp)
    x = rng.standard_normal((7, int(sizes.sum()))) * 300
    v = rng.standard_normal((7, n_sets)) * 300
    for op in (np.subtract, np.multiply):
        got = x.copy()
        apply_per_segment(op, got, v, starts, sizes)
        assert np.array_equal(got, op(x, np.repeat(v, sizes, axis=1)))
    got_x = x.copy()
    m, s = segment_exp_sums(got_x, starts, sizes)
    want_m = np.maximum.reduceat(x, starts, axis=1)
    want_x = np.exp(x - np.repeat(want_m, sizes, axis=1))
    assert np.array_equal(m, want_m) and np.array_equal(got_x, want_x)
    assert np.array_equal(s, np.add.reduceat(want_x, starts, axis=1))


def test_the_continuous_posterior_imports_neither_scipy_stats_nor_arviz():
    code = (
        "import sys, choiceset._continuous, choiceset.learners, choiceset.cli._learn; "
        "print(sorted(m for m in ('scipy.stats', 'arviz', 'pandas') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_generators_import_no_scipy_until_a_continuous_solve_needs_it():
    """Discrete interfaces never solve Eq. 5 / 6 with SciPy, so importing the generators (the
    CLI's ``learn`` start-up) must not import ``scipy.optimize`` or ``scipy.linalg``."""
    code = (
        "import sys, choiceset.generators; "
        "print(sorted(m for m in ('scipy.optimize', 'scipy.linalg', 'scipy.special') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
