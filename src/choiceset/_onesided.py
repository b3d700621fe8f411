"""One-sided choice sets: what a learner can infer when every alternative has "less" (private).

The paper's choice sets *underestimate* the person: each sparse or consistent counterfactual
is the demonstration with less of what the person did. When the reward hypotheses form a
one-parameter family, that design has a ceiling, stated and checked here.

**Proposition (one-sided sets).** Let the hypotheses be ``theta_j = a + w_j e`` with
``w_1 < ... < w_H`` (a one-parameter family: Lavaworld's lava weight, the arm tasks'
clearance / placement / upright weights), and let every alternative xi in every demonstration's
set have *no more of the direction e than the demonstration*: ``e . (Phi(xi) - Phi(xi_D)) <= 0``.
Then for every beta >= 0

1. each demonstration's likelihood ``P(xi_D | theta_j)`` is non-decreasing in ``w_j``
   (``theta_j . Delta = a . Delta + w_j (e . Delta)`` is non-increasing in ``w_j`` for every
   alternative), so under a flat prior the posterior ``b_1 <= b_2 <= ... <= b_H``;
2. hence ``b_k <= 1 / (H - k + 1)`` (``b_k`` is at most each of the ``H - k + 1`` beliefs
   ``b_k .. b_H``, which sum to at most 1), the MAP set always contains ``w_H``, and the
   tie-shared MAP hit of truth ``k`` (``1 / #maximisers`` if ``k`` is a maximiser) is also at
   most ``1 / (H - k + 1)``;
3. averaged over the truths (each hypothesis the truth in turn), belief in the truth and MAP hit
   rate are at most ``H_H / H`` (``H_H`` the H-th harmonic number): 0.61, 0.52, 0.46, 0.41 for
   H = 3, 4, 5, 6, whatever the person does and however many demonstrations there are; the
   constant answer "the largest weight" attains it for the MAP hit rate. The mean log belief in
   the truth is at most ``-log(H!) / H`` (-1.10 for H = 6; the prior's is -log H = -1.79).

So a MAP hit rate of 1/2 averaged over six truths needs alternatives with *more* of e than the
demonstration (two-sided evidence); no choice of which "less" alternatives to include reaches
it. :func:`sidedness` measures, for real sets, how many alternatives have more / less of e.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ._errors import ConfigError, ShapeError
from ._validation import as_float_array, check_positive_int

#: Relative tolerance of :func:`one_parameter_family`'s rank test.
_FAMILY_RTOL = 1e-9


class OneParameterFamily(NamedTuple):
    """Hypotheses ``theta_j = base + positions[j] * direction`` (``direction`` a unit vector).

    ``order`` lists the hypothesis indices by increasing position (``positions[order]`` is
    strictly increasing).
    """

    base: np.ndarray  # (k,)
    direction: np.ndarray  # (k,), unit norm
    positions: np.ndarray  # (H,)
    order: np.ndarray  # (H,) int


def one_parameter_family(hypotheses: Any) -> OneParameterFamily | None:
    """The one-parameter family the hypotheses lie on, or ``None`` if they do not.

    ``hypotheses`` is ``(H, k)`` with H >= 2 distinct rows; they form a family when every
    difference ``theta_j - theta_0`` is a multiple of one direction (rank 1, relative
    tolerance 1e-9 of the largest difference). The direction's sign makes the first
    hypothesis' position 0 and the largest position positive; ``base`` is ``theta_0``.
    """
    h = as_float_array(hypotheses, "hypotheses")
    if h.ndim != 2 or h.shape[0] < 2:
        raise ShapeError(f"hypotheses must be (H, k) with H >= 2, got shape {h.shape}")
    d = h - h[0]
    scale = float(np.max(np.linalg.norm(d, axis=1)))
    if scale == 0.0:
        return None
    far = int(np.argmax(np.linalg.norm(d, axis=1)))
    e = d[far] / np.linalg.norm(d[far])
    pos = d @ e
    if np.max(np.linalg.norm(d - pos[:, None] * e, axis=1)) > _FAMILY_RTOL * scale:
        return None
    order = np.argsort(pos, kind="stable")
    if np.any(np.diff(pos[order]) <= _FAMILY_RTOL * scale):
        return None  # repeated hypotheses
    return OneParameterFamily(h[0].copy(), e, pos, order)


def one_sided_bound(num_hypotheses: int) -> float:
    """``H_H / H``: the truth-averaged belief and MAP hit ceiling of one-sided sets."""
    n = check_positive_int(num_hypotheses, "num_hypotheses")
    return float(np.sum(1.0 / np.arange(1, n + 1)) / n)


def one_sided_log_bound(num_hypotheses: int) -> float:
    """``-log(H!) / H``: the ceiling of the truth-averaged mean log belief of one-sided sets."""
    n = check_positive_int(num_hypotheses, "num_hypotheses")
    return float(-np.sum(np.log(np.arange(1, n + 1))) / n)


class Sidedness(NamedTuple):
    """How many alternatives have more / less of the family's direction than their demo.

    Attributes:
        more: alternatives with ``e . (Phi(xi) - Phi(xi_D)) > tol`` (evidence against large
            weights).
        less: alternatives with ``e . Delta < -tol`` (evidence against small weights).
        level: the others (``|e . Delta| <= tol``).
        one_sided_demos: demonstrations none of whose alternatives has more.
        demos: demonstrations examined.
    """

    more: int
    less: int
    level: int
    one_sided_demos: int
    demos: int

    @property
    def share_more(self) -> float:
        n = self.more + self.less + self.level
        return self.more / n if n else 0.0


def sidedness(
    demo_features: Any, alternative_features: Any, direction: Any, *, tol: float = 1e-9
) -> Sidedness:
    """Count the alternatives on each side of their demonstration along ``direction``.

    Args:
        demo_features: ``(N, k)`` features of the N demonstrations.
        alternative_features: a list of N ``(M_i, k)`` arrays, demonstration i's alternatives
            (the demonstration itself may be among them; it counts as level).
        direction: ``(k,)`` the family's direction (:attr:`OneParameterFamily.direction`).
        tol: ``|e . Delta|`` at most this (times the largest ``|e . Phi|``) counts as level.
    """
    demos = as_float_array(demo_features, "demo_features")
    e = as_float_array(direction, "direction")
    if demos.ndim != 2 or e.shape != (demos.shape[1],):
        raise ShapeError(
            f"demo_features must be (N, k) and direction (k,), got {demos.shape} and {e.shape}"
        )
    if isinstance(alternative_features, np.ndarray) or len(alternative_features) != len(demos):
        raise ShapeError("alternative_features must be a list of one (M_i, k) array per demo")
    if not np.isfinite(tol) or tol < 0:
        raise ConfigError(f"tol must be a finite number >= 0, got {tol!r}")
    more = less = level = one_sided = 0
    for i, alts in enumerate(alternative_features):
        a = as_float_array(alts, f"alternative_features[{i}]")
        if a.ndim != 2 or a.shape[1] != demos.shape[1]:
            raise ShapeError(f"alternative_features[{i}] must be (M, {demos.shape[1]})")
        proj = (a - demos[i]) @ e
        scale = max(float(np.max(np.abs(a @ e), initial=0.0)), abs(float(demos[i] @ e)), 1.0)
        cut = tol * scale
        m = int(np.sum(proj > cut))
        le = int(np.sum(proj < -cut))
        more += m
        less += le
        level += a.shape[0] - m - le
        one_sided += m == 0
    return Sidedness(more, less, level, one_sided, len(demos))


def monotone_share(log_likelihood: Any, order: Any, *, atol: float = 1e-9) -> float:
    """Share of rows of ``(N, H)`` per-demo log-likelihoods non-decreasing along ``order``."""
    ll = as_float_array(log_likelihood, "log_likelihood")
    if ll.ndim != 2:
        raise ShapeError(f"log_likelihood must be (N, H), got shape {ll.shape}")
    o = np.asarray(order)
    if o.shape != (ll.shape[1],):
        raise ShapeError(f"order must have shape ({ll.shape[1]},), got {o.shape}")
    if ll.shape[0] == 0:
        raise ShapeError("log_likelihood has no rows")
    steps = np.diff(ll[:, o], axis=1)
    return float(np.mean(np.all(steps >= -atol, axis=1)))


# --------------------------------------------------------------------------------------------
# Executable checks (rows of ``choiceset theory``)
# --------------------------------------------------------------------------------------------
def _random_family_worlds(
    rng: np.random.Generator, num_worlds: int, two_sided: bool
) -> list[tuple[np.ndarray, np.ndarray, list[np.ndarray]]]:
    """Random one-parameter worlds: ``(hypotheses (H, k), demos (N, k), sets [N x (M, k)])``.

    Alternatives are demo + Delta with a random Delta; for one-sided worlds the component of
    Delta along the family's direction is made <= 0 (``-|.|``); for two-sided worlds it keeps
    its random sign.
    """
    out = []
    for _ in range(num_worlds):
        k = int(rng.integers(2, 5))
        h = int(rng.integers(2, 8))
        n = int(rng.integers(1, 6))
        base = rng.normal(size=k)
        e = rng.normal(size=k)
        e /= np.linalg.norm(e)
        w = np.sort(rng.normal(size=h) * 2.0)
        w[1:] = np.maximum(w[1:], w[:-1] + 1e-3)  # distinct
        hyps = base + w[:, None] * e
        demos = rng.normal(size=(n, k))
        sets = []
        for i in range(n):
            m = int(rng.integers(1, 30))
            delta = rng.normal(size=(m, k))
            along = delta @ e
            if not two_sided:
                delta += (-np.abs(along) - along)[:, None] * e
            sets.append(np.vstack([demos[i], demos[i] + delta]))
        out.append((hyps, demos, sets))
    return out


def onesided_checks(
    rng: np.random.Generator, num_worlds: int, betas: Any
) -> list[Any]:  # list[TheoryResult]; typed loosely to avoid an import cycle
    """Rows of the theory table for the one-sided proposition (module docstring)."""
    from ._discrete import discrete_posterior
    from ._theory import TheoryResult

    rows = []
    worlds = _random_family_worlds(rng, num_worlds, two_sided=False)
    two = _random_family_worlds(rng, num_worlds, two_sided=True)
    for beta in betas:
        ok_mono = ok_bound = 0
        interior = 0
        for hyps, demos, sets in worlds:
            fam = one_parameter_family(hyps)
            assert fam is not None
            post = discrete_posterior(demos, sets, hyps, beta)
            p = np.exp(post.log_probs[fam.order])
            ll = post.log_likelihood[fam.order]
            hh = hyps.shape[0]
            ok_mono += bool(np.all(np.diff(ll) >= -1e-9 * (1.0 + np.abs(ll[1:]))))
            ok_bound += bool(np.all(p <= 1.0 / (hh - np.arange(hh)) + 1e-12))
        for hyps, demos, sets in two:
            fam = one_parameter_family(hyps)
            assert fam is not None
            post = discrete_posterior(demos, sets, hyps, beta)
            lp = post.log_probs[fam.order]
            interior += int(np.argmax(lp)) < hyps.shape[0] - 1
        setting = f"beta={beta:g}"
        rows.append(
            TheoryResult(
                "One-sided",
                "one-parameter hypotheses, every alternative with no more of the family's "
                "direction e than its demo: each demo's likelihood is non-decreasing in w",
                setting,
                "uniform",
                num_worlds,
                ok_mono,
                num_worlds - ok_mono,
                "holds" if ok_mono == num_worlds else "violated",
                "theta_j . Delta = a . Delta + w_j (e . Delta) is non-increasing in w_j when "
                "e . Delta <= 0, so 1 / sum exp(beta theta_j . Delta) is non-decreasing",
            )
        )
        rows.append(
            TheoryResult(
                "One-sided",
                "same worlds: belief in the k-th smallest weight <= 1 / (H - k + 1), so the "
                "truth-averaged belief and MAP hit rate are <= H_H / H",
                setting,
                "uniform",
                num_worlds,
                ok_bound,
                num_worlds - ok_bound,
                "holds" if ok_bound == num_worlds else "violated",
                f"H_H / H = {one_sided_bound(3):.3f}, {one_sided_bound(4):.3f}, "
                f"{one_sided_bound(5):.3f}, {one_sided_bound(6):.3f} for H = 3, 4, 5, 6",
            )
        )
        rows.append(
            TheoryResult(
                "One-sided",
                "two-sided alternatives (e . Delta of either sign): the MAP is below the "
                "largest weight in some worlds",
                setting,
                "uniform",
                num_worlds,
                0,
                0,
                "value",
                f"MAP below the largest weight in {interior} of {num_worlds} random two-sided "
                "worlds (one-sided worlds: never, by the proposition)",
            )
        )
    return rows
