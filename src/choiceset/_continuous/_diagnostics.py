"""Convergence diagnostics through ArviZ (private): bulk ESS, rank-normalised split R-hat,
MCSE of the mean, and the PSIS Pareto k of importance weights."""

from __future__ import annotations

import warnings

import numpy as np

with warnings.catch_warnings():  # arviz announces its refactor with a FutureWarning
    warnings.simplefilter("ignore", FutureWarning)
    import arviz as az

#: A sample is flagged when R-hat exceeds this ...
RHAT_MAX = 1.01
#: ... or when its smallest bulk ESS is below this.
ESS_MIN = 100.0
#: Pareto k above this means importance weights (and the Gaussian they test) are unreliable.
PARETO_K_MAX = 0.7


#: Fewest draws per chain (per split half for R-hat) that ArviZ's diagnostics accept.
MIN_DIAGNOSTIC_DRAWS = 4


def summarize(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``samples (chains, draws, k)`` -> bulk ESS, R-hat and MCSE of the mean, each ``(k,)``.

    A diagnostic that the draws cannot support (fewer than :data:`MIN_DIAGNOSTIC_DRAWS` per
    chain, or per half of a single chain for R-hat) is NaN, "not available";
    :func:`~._api.sample_posterior` then says so in its warnings.
    """
    c, n, k = samples.shape
    nan = np.full(k, np.nan)
    # R-hat needs two chains: one chain is split in halves (as split R-hat does anyway)
    half = n // 2
    split = samples if c > 1 else samples[0, : 2 * half].reshape(2, half, k)
    if n < MIN_DIAGNOSTIC_DRAWS:
        return nan, nan.copy(), nan.copy()
    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        # the layout is (chains, draws, k) by construction: arviz's "more chains than draws"
        # shape heuristic does not apply to many-chain samplers
        warnings.filterwarnings("ignore", message="More chains", category=UserWarning)
        ds = az.convert_to_dataset({"theta": samples})
        ess = np.asarray(az.ess(ds, method="bulk")["theta"].values, dtype=float)
        if split.shape[1] >= MIN_DIAGNOSTIC_DRAWS:
            rhat = np.asarray(
                az.rhat(az.convert_to_dataset({"theta": split}))["theta"].values, dtype=float
            )
        else:
            rhat = nan.copy()
        mcse = np.asarray(az.mcse(ds, method="mean")["theta"].values, dtype=float)
    return ess.reshape(k), rhat.reshape(k), mcse.reshape(k)


def pareto_k(log_weights: np.ndarray) -> float:
    """PSIS Pareto shape estimate of ``(n,)`` log importance weights (inf if degenerate)."""
    lw = np.asarray(log_weights, dtype=float)
    lw = lw[np.isfinite(lw)]
    if lw.size < 20:
        return float("inf")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, k = az.psislw(lw - lw.max(), reff=1.0)
    return float(np.asarray(k))
