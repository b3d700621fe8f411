"""Convergence diagnostics through ArviZ (private): bulk ESS, rank-normalised split R-hat,
MCSE of the mean, and the PSIS Pareto k of importance weights."""

from __future__ import annotations

import numpy as np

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

    The same estimators as ArviZ's ``ess(method="bulk")``, ``rhat(method="rank")`` and
    ``mcse(method="mean")`` (Vehtari et al. 2021: rank-normalised split chains, Geyer's initial
    monotone sequence, the larger of the bulk and folded split R-hat), computed for all k
    coordinates at once in NumPy (1.2-4.6x faster than ArviZ through xarray, measured side by
    side: 0.58 s against 1.06 s at 1024 chains x 300 draws x 4, 0.01 s against 0.05 s at
    16 x 100 x 17), and equal to ArviZ's values to rounding (a test compares them). A
    diagnostic that the draws cannot support (fewer than :data:`MIN_DIAGNOSTIC_DRAWS` per
    chain, or per half of a single chain for R-hat) is NaN, "not available";
    :func:`~._api.sample_posterior` then says so in its warnings.
    """
    c, n, k = samples.shape
    nan = np.full(k, np.nan)
    if n < MIN_DIAGNOSTIC_DRAWS:
        return nan, nan.copy(), nan.copy()
    x = np.asarray(samples, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        split = _split_chains(x)
        z = _z_scale(split)
        ess = _ess(z)
        # R-hat needs two chains: one chain is split in halves first (then split again, as
        # split R-hat does)
        half = n // 2
        pre = x if c > 1 else x[0, : 2 * half].reshape(2, half, k)
        if pre.shape[1] >= MIN_DIAGNOSTIC_DRAWS:
            split_r = split if c > 1 else _split_chains(pre)
            z_r = z if c > 1 else _z_scale(split_r)
            folded = np.abs(split_r - np.median(split_r.reshape(-1, k), axis=0))
            rhat = np.maximum(_rhat(z_r), _rhat(_z_scale(folded)))
        else:
            rhat = nan.copy()
        sd = np.std(x.reshape(-1, k), axis=0, ddof=1)
        mcse = sd / np.sqrt(_ess(split))
    bad = np.isnan(x).any(axis=(0, 1))
    for arr in (ess, rhat, mcse):
        arr[bad] = np.nan
    return ess, rhat, mcse


def _split_chains(x: np.ndarray) -> np.ndarray:
    """``(c, n, k)`` -> ``(2c, n // 2, k)``: first and last halves as separate chains."""
    half = x.shape[1] // 2
    return np.concatenate([x[:, :half], x[:, x.shape[1] - half :]], axis=0)


def _z_scale(x: np.ndarray) -> np.ndarray:
    """Rank-normalise each coordinate over all chains and draws (average ranks for ties,
    Blom's offset 3/8, then the normal quantile)."""
    from scipy.special import ndtri  # what scipy.stats.norm.ppf evaluates

    c, n, k = x.shape
    size = c * n
    rows = np.ascontiguousarray(x.reshape(size, k).T)  # (k, c n): contiguous sorts
    order = np.argsort(rows, axis=1)
    srt = np.take_along_axis(rows, order, axis=1)
    starts = np.ones((k, size), dtype=bool)
    starts[:, 1:] = srt[:, 1:] != srt[:, :-1]
    ties = size - np.count_nonzero(starts, axis=1)  # (k,) entries equal to their predecessor
    if np.all(ties <= size // 100):  # few ties (HMC, IMH; folding makes one): fix them up
        base = ndtri((np.arange(1.0, size + 1.0) - 0.375) / (size + 0.25))
        scores = np.broadcast_to(base, (k, size))
        if ties.any():
            scores = scores.copy()
            for j in np.flatnonzero(ties):
                _average_tied(scores[j], np.flatnonzero(~starts[j]), size)
    else:  # many ties (random-walk chains repeat every rejected value)
        scores = ndtri((_sorted_average_ranks(starts) - 0.375) / (size + 0.25))
    z = np.empty((k, size))
    np.put_along_axis(z, order, scores, axis=1)
    return np.ascontiguousarray(z.T).reshape(c, n, k)


def _average_tied(scores: np.ndarray, tied: np.ndarray, size: int) -> None:
    """Give every run of equal sorted values the score of its average rank, in place:
    ``tied`` holds the sorted positions equal to their predecessor (a run a..b has a + 1..b)."""
    from scipy.special import ndtri

    breaks = np.flatnonzero(np.diff(tied) > 1)
    for lo, hi in zip(np.r_[0, breaks + 1], np.r_[breaks, tied.size - 1], strict=True):
        a, b = int(tied[lo]) - 1, int(tied[hi])
        scores[a : b + 1] = ndtri(((a + b) / 2.0 + 1.0 - 0.375) / (size + 0.25))


def _sorted_average_ranks(starts: np.ndarray) -> np.ndarray:
    """1-based average ranks (``scipy.stats.rankdata(method="average")``) of sorted rows, in
    sorted order; ``starts`` marks the entries that differ from their predecessor."""
    k, size = starts.shape
    idx = np.broadcast_to(np.arange(size), (k, size))
    ends = np.ones((k, size), dtype=bool)
    ends[:, :-1] = starts[:, 1:]
    first = np.maximum.accumulate(np.where(starts, idx, 0), axis=1)
    last = np.minimum.accumulate(np.where(ends, idx, size)[:, ::-1], axis=1)[:, ::-1]
    return (first + last) / 2.0 + 1.0


def _rhat(x: np.ndarray) -> np.ndarray:
    """Split-free potential scale reduction of ``x (chains, draws, k)`` per coordinate."""
    n = x.shape[1]
    chain_mean = x.mean(axis=1)
    between = n * np.var(chain_mean, axis=0, ddof=1)
    within = np.var(x, axis=1, ddof=1).mean(axis=0)
    return np.sqrt((between / within + n - 1) / n)


def _ess(x: np.ndarray) -> np.ndarray:
    """Effective sample size of the mean of ``x (chains, draws, k)`` per coordinate: FFT
    autocovariances, Geyer's initial positive then monotone sequence (ArviZ's ``_ess``)."""
    from scipy.fftpack import next_fast_len

    c, n, k = x.shape
    out = np.empty(k)
    m = next_fast_len(2 * n)
    y = x - x.mean(axis=1, keepdims=True)
    f = np.fft.rfft(y, n=m, axis=1)
    f *= np.conjugate(f)
    acov = np.fft.irfft(f, n=m, axis=1)[:, :n] / n  # (c, n, k)
    acov_mean = acov.mean(axis=0)  # (n, k)
    chain_var = np.var(x.mean(axis=1), axis=0, ddof=1) if c > 1 else np.zeros(k)
    size = c * n
    for j in range(k):
        col = x[:, :, j]
        if col.max() - col.min() < np.finfo(float).resolution:
            out[j] = size  # a constant coordinate
            continue
        mean_var = acov_mean[0, j] * n / (n - 1.0)
        var_plus = mean_var * (n - 1.0) / n + chain_var[j]
        rho = 1.0 - (mean_var - acov_mean[:, j]) / var_plus  # (n,) all lags at once
        out[j] = _geyer(rho, n, size)
    return out


def _geyer(rho_all: np.ndarray, n: int, size: int) -> float:
    """ESS from the autocorrelations ``rho_all`` (n,) by Geyer's initial monotone sequence."""
    rho_t = np.zeros(n)
    rho_t[0] = rho_even = 1.0
    rho_t[1] = rho_odd = float(rho_all[1])
    t = 1
    while t < n - 3 and rho_even + rho_odd > 0.0:
        rho_even, rho_odd = float(rho_all[t + 1]), float(rho_all[t + 2])
        if rho_even + rho_odd >= 0:
            rho_t[t + 1] = rho_even
            rho_t[t + 2] = rho_odd
        t += 2
    max_t = t - 2
    if rho_even > 0:
        rho_t[max_t + 1] = rho_even
    t = 1
    while t <= max_t - 2:
        if rho_t[t + 1] + rho_t[t + 2] > rho_t[t - 1] + rho_t[t]:
            rho_t[t + 1] = (rho_t[t - 1] + rho_t[t]) / 2.0
            rho_t[t + 2] = rho_t[t + 1]
        t += 2
    tau = -1.0 + 2.0 * np.sum(rho_t[: max_t + 1]) + np.sum(rho_t[max_t + 1 : max_t + 2])
    tau = max(tau, 1 / np.log10(size))
    return float(size / tau) if not np.isnan(rho_t).any() else float("nan")


def pareto_k(log_weights: np.ndarray) -> float:
    """PSIS Pareto shape estimate of ``(n,)`` log importance weights (inf if degenerate).

    The shape ``k`` that ``arviz.psislw(lw - lw.max(), reff=1.0)`` returns, computed as ArviZ
    computes it (the same expressions in the same order, so the same number; tested), without
    importing ArviZ (about a second, more than the rest of a small continuous posterior): the
    largest ``ceil(min(n / 5, 3 sqrt(n)))`` weights are the tail, whose generalized Pareto
    shape is fitted by the empirical Bayes estimate of Zhang and Stephens (2009) with
    ArviZ's weakly informative prior on ``k``."""
    lw = np.asarray(log_weights, dtype=float)
    lw = lw[np.isfinite(lw)]
    if lw.size < 20:
        return float("inf")
    x = lw - lw.max()
    n = x.size
    cutoff_ind = -int(np.ceil(min(n / 5.0, 3 * (n / 1.0) ** 0.5))) - 1
    xcutoff = max(np.sort(x)[cutoff_ind], np.log(np.finfo(float).tiny))
    tail = x[x > xcutoff]
    if tail.size <= 4:  # not enough tail samples for the fit
        return float("inf")
    return float(_gpd_shape(np.exp(np.sort(tail)) - np.exp(xcutoff)))


def _gpd_shape(ary: np.ndarray) -> float:
    """Empirical Bayes estimate of the generalized Pareto shape of the sorted ``(n,)``
    exceedances ``ary`` (ArviZ's ``_gpdfit``, its shape only)."""
    prior_bs, prior_k = 3, 10
    n = len(ary)
    m_est = 30 + int(n**0.5)
    b_ary = 1 - np.sqrt(m_est / (np.arange(1, m_est + 1, dtype=float) - 0.5))
    b_ary /= prior_bs * ary[int(n / 4 + 0.5) - 1]
    b_ary += 1 / ary[-1]
    k_ary = np.log1p(-b_ary[:, None] * ary).mean(axis=1)
    len_scale = n * (np.log(-(b_ary / k_ary)) - k_ary - 1)
    weights = 1 / np.exp(len_scale - len_scale[:, None]).sum(axis=1)
    real = weights >= 10 * np.finfo(float).eps  # negligible weights removed
    if not np.all(real):
        weights = weights[real]
        b_ary = b_ary[real]
    weights /= weights.sum()
    b_post = np.sum(b_ary * weights)
    k_post = np.log1p(-b_post * ary).mean()
    return float((n * k_post + prior_k * 0.5) / (n + prior_k))
