"""The Boltzmann likelihood over a choice set (Eq. 3) and the learning rule (Eq. 4), log space.

For weights theta, demonstrations D (features phi_i) and choice sets C_g:

    log P(D | theta) = beta * sum_i theta . phi_i
                       - sum_g n_g * LSE_{xi' in C_g}(beta * theta . Phi(xi'))

with n_g the number of demonstrations drawn from set g. Everything is float64 and computed
with log-sum-exp, so it is finite for any finite beta * reward. The discrete path
(:func:`loglik_parts`) applies beta to reward differences only, ``beta * gap - spread``, so it
stays exact at huge beta (ties keep their ``log`` tie counts instead of being absorbed into a
``beta``-sized number).
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from ._choicesets import ChoiceSets, as_choice_sets, first_match
from ._errors import EmptyError, NumericalError, ShapeError
from ._validation import as_float_array, as_matrix, check_finite_result, check_rationality

#: Largest number of float64 entries materialised at once for the (M, H) reward matrix.
_BLOCK_ENTRIES = 1 << 22

#: Entries of the reused reward buffer of :func:`loglik_parts` (8 MiB: near the cache; at
#: H 1000, M 10^4, k 16 blocks of 0.5 / 1 / 2 / 4 / 8 / 16 MiB took 1.79 / 1.43 / 1.29 / 1.21 /
#: 1.17 / 1.17x the GEMM + exp floor (one shared set, N(0, 1) features, beta 1); the block size
#: changes no result beyond BLAS's rounding of the rewards).
_DISCRETE_BLOCK_ENTRIES = 1 << 20

#: Columns per tile of a large set in the direct (shift-free) form: the (h_block, tile)
#: rewards of one tile (about 0.8 MiB at 100 hypotheses) are exponentiated and summed while
#: they are still in the L2 cache. Measured at H 1000, M 10^4, k 16 (N(0, 1), beta 1), with
#: the sum included: 1.08-1.12x the GEMM + exp floor with tiles of 512-1024 columns, against
#: 1.17-1.23x for whole rows.
_SUM_TILE = 1024

#: Exponents below this are raised to it before ``exp`` (exp(-700) ~ 1e-304, still a normal
#: float; ``exp`` is slow on inputs below about -708).
_EXP_FLOOR = -700.0

#: Largest ``beta * |w| * max_j |Phi_j - ref|`` for which :func:`loglik_parts` exponentiates
#: rewards directly, without subtracting each set's maximum first: every exponent then lies
#: in [-600, 600], where ``exp`` is exact to rounding, fast (no subnormals) and a sum of up to
#: e^100 such terms stays finite.
_SHIFT_FREE_BOUND = 600.0

#: One product per choice set when the used sets hold at least this many rows on average.
_SET_LOOP_MIN_SIZE = 256


def prepare(
    demo_features: Any, choice_sets: Any, include_demos: bool = True
) -> tuple[np.ndarray, ChoiceSets]:
    """Validate demos and choice sets together; make every demo a member of its own set."""
    arr = as_float_array(demo_features, "demo features")
    if arr.size == 0:
        raise EmptyError(f"the demonstration set is empty (demo features of shape {arr.shape})")
    demos = as_matrix(arr, "demo features")
    if demos.shape[1] == 0:
        raise ShapeError("demo features have zero feature columns")
    cs = as_choice_sets(choice_sets, demos.shape[0])
    if cs.num_features != demos.shape[1]:
        raise ShapeError(
            f"demo features have {demos.shape[1]} columns but choice-set features have "
            f"{cs.num_features}"
        )
    if include_demos:
        cs = cs.including_demos(demos)
    return demos, cs


def segment_exp_sums(
    x: np.ndarray, starts: np.ndarray | None, sizes: np.ndarray | None, shift: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Per-segment max ``m`` and sum ``s`` of ``exp(x - m)`` over column segments of ``x``.

    ``x`` (C, M) is overwritten with ``exp(x - m_g)`` (the per-set shifted exponentials, which
    gradients reuse); ``log-sum-exp = m + log(s)``, both ``(C, G)``. Segments start at
    ``starts`` with lengths ``sizes``; ``starts=None`` means one segment over all columns. The
    (C, M) layout keeps every reduction contiguous and the in-place exp avoids temporaries
    (2-4x faster than (M, C) at large M). The one shared primitive of the discrete and the
    continuous likelihoods.

    ``shift=False`` exponentiates ``x`` directly and returns ``m = 0``: exact and faster (no
    max, no subtraction) when the caller knows every entry lies within
    +-:data:`_SHIFT_FREE_BOUND`.
    """
    if not shift:
        np.exp(x, out=x)
        if starts is None:
            s = x.sum(axis=1, keepdims=True)
        else:
            s = np.add.reduceat(x, starts, axis=1)
        return np.zeros_like(s), s
    if starts is None:
        m = x.max(axis=1, keepdims=True)
        x -= m
        np.exp(x, out=x)
        return m, x.sum(axis=1, keepdims=True)
    assert sizes is not None  # starts and sizes are always given together
    m = np.maximum.reduceat(x, starts, axis=1)
    apply_per_segment(np.subtract, x, m, starts, sizes)
    np.exp(x, out=x)
    return m, np.add.reduceat(x, starts, axis=1)


#: Up to this many segments :func:`apply_per_segment` loops over them (a slice each); beyond,
#: one operation with the repeated values.
_SEGMENT_LOOP_MAX = 64


def apply_per_segment(
    op: np.ufunc, x: np.ndarray, v: np.ndarray, starts: np.ndarray, sizes: np.ndarray
) -> None:
    """``x = op(x, np.repeat(v, sizes, axis=1))`` in place, for ``x (C, M)``, ``v (C, G)`` and
    ``G`` segments of ``x``'s columns (``op`` is ``np.subtract`` or ``np.multiply``): the same
    numbers (one elementwise operation per entry), without the ``(C, M)`` temporary when there
    are few segments (at 256 chains and 5 sets of 263 rows, the repeat was about a third of a
    continuous evaluation's log-partition)."""
    if len(starts) > _SEGMENT_LOOP_MAX:
        op(x, np.repeat(v, sizes, axis=1), out=x)
        return
    for g, (a, n) in enumerate(zip(starts.tolist(), sizes.tolist(), strict=True)):
        block = x[:, a : a + n]
        op(block, v[:, g : g + 1], out=block)


def _segment_lse_inplace(x: np.ndarray, cs: ChoiceSets) -> np.ndarray:
    """``(H, G)`` log-sum-exp of ``x`` (H, M) over the sets of ``cs``; ``x`` is overwritten."""
    one = cs.num_sets == 1
    m, s = segment_exp_sums(x, None if one else cs.offsets[:-1], None if one else cs.sizes)
    return m + np.log(s)


def log_partition(weights: np.ndarray, cs: ChoiceSets, beta: float) -> np.ndarray:
    """``(H, G)``: log sum_{xi' in C_g} exp(beta * w_h . Phi(xi')) for each hypothesis and set."""
    return _log_partition_of(cs.features, weights, cs, beta)


def _log_partition_of(
    features: np.ndarray, weights: np.ndarray, cs: ChoiceSets, beta: float
) -> np.ndarray:
    """``(H, G)`` log-partition over the rows of ``features`` (M, k) grouped like ``cs``."""
    h = weights.shape[0]
    m = features.shape[0]
    out = np.empty((h, cs.num_sets))
    step = max(1, _BLOCK_ENTRIES // max(m, 1))
    for lo in range(0, h, step):
        r = (beta * weights[lo : lo + step]) @ features.T  # (h_block, M)
        out[lo : lo + step] = _segment_lse_inplace(r, cs)
    return out


def _set_reference(demos: np.ndarray, cs: ChoiceSets) -> np.ndarray:
    """``(G, k)``: the features of the first demonstration of each set (zeros if it has none).

    The Boltzmann likelihood is invariant to shifting every feature of a set (and the demos
    drawn from it) by the same vector. Shifting by a demonstration's own features before the
    dot product removes the cancellation between beta * theta . phi_i and the log-partition
    (both can be ~1e9 at extreme beta and feature scale): the reward *differences* are then
    computed directly, and a set that contains only the demonstration gives a log-likelihood
    of exactly 0 (Prop. 3).
    """
    n = demos.shape[0]
    first = np.full(cs.num_sets, -1, dtype=np.int64)
    first[cs.demo_set[::-1]] = np.arange(n - 1, -1, -1)
    ref = np.zeros((cs.num_sets, demos.shape[1]))
    has = first >= 0
    ref[has] = demos[first[has]]
    return ref


def demo_shifted(demos: np.ndarray, cs: ChoiceSets) -> tuple[np.ndarray, np.ndarray]:
    """Demo-shifted ``(sum_i (phi_i - ref_g(i)) (k,), features - ref (M, k))``."""
    ref = _set_reference(demos, cs)
    sum_phi = (demos - ref[cs.demo_set]).sum(axis=0)
    feats = cs.features - np.repeat(ref, cs.sizes, axis=0)
    return sum_phi, feats


def log_likelihood(
    weights: Any, demo_features: Any, choice_sets: Any, rationality: float
) -> np.ndarray:
    """Log-likelihood of all demonstrations (Eq. 4 without the prior) for each weight vector.

    Args:
        weights: ``(H, k)`` reward weights (or one ``(k,)`` vector).
        demo_features: ``(N, k)`` features of the demonstrations.
        choice_sets: a :class:`ChoiceSets`, one shared ``(M, k)`` array, or a list of N arrays.
        rationality: beta >= 0.

    Returns:
        ``(H,)`` float64 (a scalar array for a single weight vector).
    """
    beta = check_rationality(rationality)
    demos, cs = prepare(demo_features, choice_sets)
    w = as_float_array_weights(weights, demos.shape[1])
    ll = loglik_prepared(w, demos, cs, beta)
    return ll[0] if np.ndim(weights) == 1 else ll


def as_float_array_weights(weights: Any, k: int) -> np.ndarray:
    w = as_matrix(weights, "reward weights")
    if w.shape[1] != k:
        raise ShapeError(f"reward weights have width {w.shape[1]}, but the features have {k}")
    return w


def _demo_rows(demos: np.ndarray, cs: ChoiceSets) -> np.ndarray:
    """``(N,)`` the row of ``cs.features`` holding each demonstration (first exact match in
    its own set; :meth:`ChoiceSets.including_demos` guarantees there is one)."""
    rows = np.empty(demos.shape[0], dtype=np.int64)
    for i, g in enumerate(cs.demo_set):
        hit = first_match(cs.set_features(int(g)), demos[i])
        if hit < 0:
            raise ShapeError(f"demonstration {i} is not a member of its own choice set")
        rows[i] = int(cs.offsets[g]) + hit
    return rows


def loglik_parts(
    w: np.ndarray, demos: np.ndarray, cs: ChoiceSets, beta: float
) -> tuple[np.ndarray, np.ndarray]:
    """The log-likelihood split as ``beta * gap - spread``, both ``(H,)``, for any finite beta.

    Rewards ``r`` are computed on demo-shifted features (each set shifted by its first
    demonstration's features, so that demonstration has reward exactly 0 and every set's sum
    below holds a term ``exp(0) = 1``). Two exact forms, chosen per hypothesis:

    * bounded (``beta * |w| * max_j |Phi_j - ref| <= _SHIFT_FREE_BOUND``, the usual case):
      ``gap = sum_i r(xi_i)`` and ``spread = sum_g n_g log sum_{C_g} exp(beta r)``. Every
      exponent lies in ``[-bound, bound]``, so nothing overflows or underflows and no max
      subtraction is needed: one product, one ``exp`` and one sum per block.
    * otherwise, with ``m_g`` the largest reward of set g, ``gap = sum_i (r(xi_i) - m_g(i))
      <= 0`` (exactly 0 when every demonstration is the best member of its set) and
      ``spread = sum_g n_g log sum_{C_g} exp(beta (r - m_g))`` in ``[0, sum_g n_g log |C_g|]``.
      Beta multiplies reward *differences* only, so nothing cancels at huge beta: the small
      spread term is never absorbed into a huge ``beta * r``.

    Both give the same ``beta * gap - spread`` (up to rounding); which form a hypothesis gets
    depends only on its own norm, never on the blocking. NaN (an overflowing reward) raises
    :class:`NumericalError`; an overflowing ``beta * gap`` is an exact ``-inf``.

    Speed: the ``(h_block, M)`` rewards are computed into one reused buffer of
    ``_DISCRETE_BLOCK_ENTRIES`` floats (a few MiB, cache-resident, instead of one large
    temporary per block), ``beta = 1`` skips the multiplication, and in the second form
    exponents below ``_EXP_FLOOR`` are raised to it only where a cheap bound says they can
    occur (see :func:`_per_set_sums`).
    """
    h = w.shape[0]
    used = cs.demos_per_set > 0  # sets nobody chose from do not enter the likelihood
    n = cs.demos_per_set[used].astype(np.float64)
    if beta == 0.0:  # every choice uniform: exact, whatever the rewards
        return np.zeros(h), np.full(h, float(n @ np.log(cs.sizes[used])))
    ref = _set_reference(demos, cs)
    feats = cs.features - (ref[0] if cs.num_sets == 1 else np.repeat(ref, cs.sizes, axis=0))
    rows = _demo_rows(demos, cs)
    gap = np.empty(h)
    spread = np.empty(h)
    offs = cs.offsets
    sizes = cs.sizes
    used_sets = np.flatnonzero(used)
    # few large sets: each used set is its own contiguous product (sets nobody chose from are
    # skipped); many small sets: one product over all rows and segmented reductions
    per_set = cs.num_sets == 1 or int(sizes[used].sum()) >= _SET_LOOP_MIN_SIZE * used_sets.size
    width = int(sizes[used].max()) if per_set else feats.shape[0]
    buf = np.empty((max(2, min(h, _DISCRETE_BLOCK_ENTRIES // max(width, 1))) + 1) * width)
    with np.errstate(invalid="ignore", over="ignore"):
        wnorm = np.sqrt((w * w).sum(axis=1))
        # the largest |Phi_j - ref_g| over the rows that enter the products: |r_j| is at most
        # |w| times it, and the spread between two rewards at most twice it
        radius = np.sqrt(_row_norms_sq(feats, offs, used_sets, per_set).max())
        reach = beta * radius * wnorm  # NaN or inf for overflowing weights: second form
    free = np.flatnonzero(reach <= _SHIFT_FREE_BOUND)
    groups: list[tuple[np.ndarray | None, bool]]
    if free.size == h:
        groups = [(None, True)]
    else:
        groups = [(free, True), (np.flatnonzero(~(reach <= _SHIFT_FREE_BOUND)), False)]
    with np.errstate(invalid="ignore", over="ignore"):
        for idx, shift_free in groups:
            wg = w if idx is None else w[idx]
            if wg.shape[0] == 0:
                continue
            gg, sg = _parts_of(wg, feats, cs, rows, used_sets, per_set, width, buf, beta,
                               shift_free, 2.0 * beta * radius)  # fmt: skip
            if idx is None:
                gap, spread = gg, sg
            else:
                gap[idx], spread[idx] = gg, sg
    if np.any(np.isnan(gap)) or not np.all(np.isfinite(spread)):
        raise NumericalError(
            "log-likelihood is not finite: a reward theta . Phi overflows float64 "
            "(inputs are out of the supported range)"
        )
    return gap, spread


def _row_norms_sq(
    feats: np.ndarray, offs: np.ndarray, used_sets: np.ndarray, per_set: bool
) -> np.ndarray:
    """Squared norms of the rows of the used sets (all rows for the segmented layout)."""
    if not per_set:
        return np.einsum("ij,ij->i", feats, feats)
    return np.concatenate(
        [np.einsum("ij,ij->i", f, f) for f in (feats[offs[g] : offs[g + 1]] for g in used_sets)]
    )


def _parts_of(
    w: np.ndarray,
    feats: np.ndarray,
    cs: ChoiceSets,
    rows: np.ndarray,
    used_sets: np.ndarray,
    per_set: bool,
    width: int,
    buf: np.ndarray,
    beta: float,
    shift_free: bool,
    reach_per_norm: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``(gap, spread)`` of :func:`loglik_parts` for the hypotheses ``w``, all in one form."""
    h = w.shape[0]
    used = cs.demos_per_set > 0
    n = cs.demos_per_set[used].astype(np.float64)
    gap = np.empty(h)
    spread = np.empty(h)
    # blocks of at least two rows: a one-row product takes BLAS's matrix-vector path, whose
    # rounding differs from the matrix-matrix kernel (a lone last row joins the block before)
    step = max(2, min(h, _DISCRETE_BLOCK_ENTRIES // max(width, 1)))
    bounds = [*range(0, h, step), h]
    if len(bounds) > 2 and bounds[-1] - bounds[-2] == 1:
        del bounds[-2]
    if shift_free:
        # the demonstrations' own rewards, without beta (gap = their sum); the products
        # below take beta * w, so their entries are the exponents themselves
        gap[:] = (w @ feats[rows].T).sum(axis=1)
        wb = w if beta == 1.0 else beta * w
    else:
        wnorm = np.sqrt((w * w).sum(axis=1))
    for lo, hi in itertools.pairwise(bounds):
        if shift_free:
            s = _shift_free_sums(wb[lo:hi], feats, cs, used_sets, per_set, buf)
        else:
            # beta (r_j - max r) >= -beta |w| * 2 radius: clip only where that can pass -700
            clip = not reach_per_norm * float(wnorm[lo:hi].max()) < -_EXP_FLOOR  # True for NaN
            if per_set:
                m, s, rd = _per_set_sums(w[lo:hi], feats, cs, rows, used_sets, buf, beta, clip)
            else:
                r = buf[: (hi - lo) * width].reshape(hi - lo, width)
                np.matmul(w[lo:hi], feats.T, out=r)  # (h_block, M) rewards, no beta
                rd = r[:, rows]  # (h_block, N) each demonstration's own reward
                m, s = _segmented_sums(r, cs, beta, clip)
            gap[lo:hi] = (rd - m[:, cs.demo_set]).sum(axis=1)
        spread[lo:hi] = np.log(s[:, used]) @ n
    return gap, spread


def _shift_free_sums(
    wb: np.ndarray,
    feats: np.ndarray,
    cs: ChoiceSets,
    used_sets: np.ndarray,
    per_set: bool,
    buf: np.ndarray,
) -> np.ndarray:
    """``(h_block, G)`` sums ``sum_{C_g} exp(wb . Phi)`` (unused sets hold 1), for weights
    ``wb = beta * w`` whose exponents are known to stay within ``+-_SHIFT_FREE_BOUND``."""
    hb = wb.shape[0]
    if not per_set:
        r = buf[: hb * feats.shape[0]].reshape(hb, feats.shape[0])
        np.matmul(wb, feats.T, out=r)
        np.exp(r, out=r)
        return np.add.reduceat(r, cs.offsets[:-1], axis=1)
    s = np.ones((hb, cs.num_sets))
    offs = cs.offsets
    for g in used_sets:
        a, b = int(offs[g]), int(offs[g + 1])
        # column tiles (one for a set of at most 2 tiles): each tile's exp and sum run while
        # it is still in the L2 cache
        tile = b - a if b - a <= 2 * _SUM_TILE else _SUM_TILE
        acc = np.zeros(hb)
        for c0 in range(a, b, tile):
            c1 = min(b, c0 + tile)
            r = buf[: hb * (c1 - c0)].reshape(hb, c1 - c0)
            np.matmul(wb, feats[c0:c1].T, out=r)
            np.exp(r, out=r)
            acc += r.sum(axis=1)
        s[:, g] = acc
    return s


def _per_set_sums(
    wb: np.ndarray,
    feats: np.ndarray,
    cs: ChoiceSets,
    rows: np.ndarray,
    used_sets: np.ndarray,
    buf: np.ndarray,
    beta: float,
    clip: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-set max ``m``, ``sum exp(beta (r - m))`` (both ``(h_block, G)``; unused sets hold
    1) and the demonstrations' rewards ``(h_block, N)``, one contiguous product per used set.

    ``beta (r - m) <= 0`` underflows to 0 at worst and never overflows. Exponents below
    ``_EXP_FLOOR`` (where ``exp`` is below 1e-304) are raised to it when ``clip``: ``exp`` runs
    10-100x slower on inputs whose result is subnormal or zero, and every set's sum holds its
    own maximum's ``exp(0) = 1``, so terms this small cannot change the rounded sum (they lie
    ~290 orders of magnitude below its last bit).
    """
    hb = wb.shape[0]
    m = np.zeros((hb, cs.num_sets))
    s = np.ones((hb, cs.num_sets))
    rd = np.empty((hb, rows.size))
    offs = cs.offsets
    for g in used_sets:
        a, b = int(offs[g]), int(offs[g + 1])
        r = buf[: hb * (b - a)].reshape(hb, b - a)
        np.matmul(wb, feats[a:b].T, out=r)  # (h_block, |C_g|) rewards, no beta
        mine = np.flatnonzero(cs.demo_set == g)
        rd[:, mine] = r[:, rows[mine] - a]
        mg = r.max(axis=1, keepdims=True)
        r -= mg
        _scaled_exp(r, beta, clip)
        m[:, g] = mg[:, 0]
        s[:, g] = r.sum(axis=1)
    return m, s, rd


def _segmented_sums(
    r: np.ndarray, cs: ChoiceSets, beta: float, clip: bool
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_per_set_sums` for many small sets, on the rewards ``r`` (h_block, M) of all
    sets at once (segmented reductions; ``r`` is overwritten)."""
    starts = cs.offsets[:-1]
    m = np.maximum.reduceat(r, starts, axis=1)
    r -= np.repeat(m, cs.sizes, axis=1)
    _scaled_exp(r, beta, clip)
    return m, np.add.reduceat(r, starts, axis=1)


def _scaled_exp(d: np.ndarray, beta: float, clip: bool) -> None:
    """``d <- exp(beta * d)`` in place (``d <= 0``), exponents raised to ``_EXP_FLOOR`` if
    ``clip``."""
    if beta != 1.0:
        d *= beta
    if clip:
        np.maximum(d, _EXP_FLOOR, out=d)
    np.exp(d, out=d)


def combine_parts(gap: np.ndarray, spread: np.ndarray, beta: float) -> np.ndarray:
    """``beta * gap - spread`` (``gap`` may hold exact ``-inf``; ``beta = 0`` gives ``-spread``)."""
    if beta == 0.0:
        return -spread
    with np.errstate(over="ignore"):
        return beta * gap - spread


def loglik_prepared(w: np.ndarray, demos: np.ndarray, cs: ChoiceSets, beta: float) -> np.ndarray:
    """Fast path for already validated inputs: ``(H,)`` log-likelihoods.

    Computed from :func:`loglik_parts` (demo-shifted features, beta applied to reward
    differences), which is mathematically identical to Eq. 4 and exact for a set holding only
    the demonstration.
    """
    gap, spread = loglik_parts(w, demos, cs, beta)
    return check_finite_result(combine_parts(gap, spread, beta), "log-likelihood")


def loglik_and_grad_prepared(
    w: np.ndarray, demos: np.ndarray, cs: ChoiceSets, beta: float
) -> tuple[np.ndarray, np.ndarray]:
    """Log-likelihood ``(C,)`` and its gradient ``(C, k)`` with respect to the weights.

    d/dw log P = beta * (sum_i phi_i - sum_g n_g E_{softmax_g}[Phi]).
    """
    sum_phi, feats = demo_shifted(demos, cs)  # same value, computed on reward differences
    e = (beta * w) @ feats.T  # (C, M) rewards, overwritten below by exp(r - max_g)
    lse = _segment_lse_inplace(e, cs)  # (C, G)
    if cs.num_sets == 1:
        scale = cs.demos_per_set[0] / e.sum(axis=1, keepdims=True)
    else:  # n_g / sum_{set g} exp(r - max_g), repeated over the members of each set
        sums = np.add.reduceat(e, cs.offsets[:-1], axis=1)
        scale = np.repeat(cs.demos_per_set[None, :] / sums, cs.sizes, axis=1)
    e *= scale  # (C, M) n_g * within-set softmax
    expected = e @ feats  # (C, k)
    ll = w @ (beta * sum_phi) - lse @ cs.demos_per_set
    grad = beta * (sum_phi[None, :] - expected)
    return check_finite_result(ll, "log-likelihood"), grad
