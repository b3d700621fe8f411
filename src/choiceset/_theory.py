"""The paper's Theoretical Analysis (Props. 1-4) and the coffee example as executable checks.

Random finite worlds
--------------------
A world has N contexts (one demonstration each). Context n has a pool of P trajectories with
random feature vectors Phi (P, k); the human's true choice set Xi_H is a random subset of the
pool (>= 2 members); the rational human demonstrates xi_n = argmax_{Xi_H} theta* . Phi. The
robot has H random reward hypotheses (unit vectors, one of them theta*) and compares each demo
with Xi_R, which is Xi_H itself (Ideal), a random subset of Xi_H that contains the demo
(underestimate) or Xi_H plus random extra pool members (overestimate). Half the worlds use
small integer features and hypotheses so that reward ties occur.

The limit beta -> infinity is computed exactly, not with a big beta: P(xi | theta, Xi) =
[xi maximises theta . Phi over Xi] / #maximisers (the Boltzmann limit, which also handles
ties), and the likelihood of several demos is the product. When no hypothesis makes the demo a
maximiser the limit posterior is undefined (0/0); such worlds are counted and reported. Finite
beta uses the library's log-space code (:func:`choiceset.discrete_posterior`).
"""

from __future__ import annotations

import json as _json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy.special import entr

from ._choicesets import ChoiceSets
from ._discrete import discrete_posterior
from ._errors import ConfigError, ShapeError
from ._onesided import onesided_checks
from ._validation import as_float_array, as_rng, check_positive_int, check_rationality

VERDICTS = ("holds", "violated", "counterexamples found", "value")

#: Default rationalities of the finite-beta checks.
DEFAULT_RATIONALITIES = (0.5, 2.0, 10.0)
#: Absolute tolerance on entropy comparisons (nats) and relative one on log-likelihoods.
_ENT_TOL = 1e-12
_LL_RTOL = 1e-9


@dataclass(frozen=True)
class TheoryResult:
    """One row of the theory table.

    Attributes:
        proposition: e.g. ``"Prop. 1"`` or ``"Coffee"``.
        check: what was checked, one line.
        setting: ``"limit"`` (beta -> infinity, exact argmax likelihood) or ``"beta=..."``.
        prior: ``"uniform"``, ``"Dirichlet(1)"``, ...
        worlds: number of worlds / cases examined.
        holds: cases in which the claim held.
        violations: cases in which it did not (``holds + violations <= worlds``; cases that
            are undefined, e.g. a 0/0 limit posterior, are neither).
        verdict: one of ``"holds"``, ``"violated"``, ``"counterexamples found"``, ``"value"``.
        detail: numbers behind the verdict, e.g. a bound and its Monte Carlo estimate, or one
            concrete counterexample.
    """

    proposition: str
    check: str
    setting: str
    prior: str
    worlds: int
    holds: int
    violations: int
    verdict: str
    detail: str = ""

    def __post_init__(self) -> None:
        for name in ("worlds", "holds", "violations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 0:
                raise ConfigError(f"TheoryResult.{name} must be an integer >= 0, got {v!r}")
            object.__setattr__(self, name, int(v))
        if self.holds + self.violations > self.worlds:
            raise ConfigError("TheoryResult: holds + violations exceeds worlds")
        if self.verdict not in VERDICTS:
            raise ConfigError(
                f"TheoryResult.verdict must be one of {VERDICTS}, got {self.verdict!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# --------------------------------------------------------------------------------------------
# Exact limit (beta -> infinity) likelihood and posterior
# --------------------------------------------------------------------------------------------
def limit_likelihood(rewards: np.ndarray, mask: np.ndarray, demo: np.ndarray) -> np.ndarray:
    """Exact beta -> infinity likelihood of the demonstrations, vectorised over worlds.

    Args:
        rewards: ``(W, N, H, P)`` r_theta_h(xi_p) for each world, context, hypothesis and pool
            trajectory.
        mask: ``(W, N, P)`` bool, the choice set Xi_R of each context (must contain the demo).
        demo: ``(W, N)`` int, pool index of each context's demonstration.

    Returns:
        ``(W, H)``: prod_n [xi_n maximises theta_h over Xi_R,n] / #maximisers.
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    if rewards.ndim != 4 or mask.shape != rewards.shape[:2] + rewards.shape[3:]:
        raise ShapeError("rewards must be (W, N, H, P) and mask (W, N, P)")
    if not np.all(np.take_along_axis(mask, demo[..., None], axis=-1)):
        raise ConfigError("every demonstration must be a member of its choice set")
    r = np.where(mask[:, :, None, :], rewards, -np.inf)
    is_max = r == r.max(axis=-1, keepdims=True)  # (W, N, H, P); -inf never ties (mask non-empty)
    count = is_max.sum(axis=-1)
    idx = np.broadcast_to(demo[:, :, None, None], (*is_max.shape[:3], 1))
    hit = np.take_along_axis(is_max, idx, axis=-1)[..., 0]
    return np.prod(hit / count, axis=1)


def limit_posterior(prior: np.ndarray, lik: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(posterior (W, H), defined (W,))``: prior * lik normalised; 0 (not NaN) if undefined."""
    un = prior * lik
    z = un.sum(axis=-1, keepdims=True)
    defined = z[:, 0] > 0
    post = np.divide(un, z, out=np.zeros_like(un), where=z > 0)
    return post, defined


def _entropy_rows(p: np.ndarray) -> np.ndarray:
    return entr(p).sum(axis=-1)


# --------------------------------------------------------------------------------------------
# Random worlds
# --------------------------------------------------------------------------------------------
class Worlds(NamedTuple):
    """W random finite worlds (see the module docstring). Shapes in the field names' comments."""

    features: np.ndarray  # (W, N, P, k)
    hypotheses: np.ndarray  # (W, H, k)
    true_index: np.ndarray  # (W,)
    ideal: np.ndarray  # (W, N, P) bool, Xi_H
    subset: np.ndarray  # (W, N, P) bool, random subset of Xi_H containing the demo
    superset: np.ndarray  # (W, N, P) bool, Xi_H plus >= 1 extra pool member
    singleton: np.ndarray  # (W, N, P) bool, {xi}
    demo: np.ndarray  # (W, N) pool index of the demonstration
    prior: np.ndarray  # (W, H) Dirichlet(1) prior
    integer: np.ndarray  # (W,) bool, integer features (ties possible)

    def rewards(self) -> np.ndarray:
        """``(W, N, H, P)`` rewards theta_h . Phi(xi_p)."""
        return np.einsum("whk,wnpk->wnhp", self.hypotheses, self.features)


def _ranks(keys: np.ndarray) -> np.ndarray:
    return np.argsort(np.argsort(keys, axis=-1), axis=-1)


def random_worlds(
    rng: Any,
    num_worlds: int,
    *,
    num_contexts: int = 2,
    pool_size: int = 8,
    num_hypotheses: int = 6,
    num_features: int = 3,
) -> Worlds:
    """Draw ``num_worlds`` random finite worlds (vectorised; deterministic in ``rng``)."""
    rng = as_rng(rng)
    w = check_positive_int(num_worlds, "num_worlds")
    n = check_positive_int(num_contexts, "num_contexts")
    p = check_positive_int(pool_size, "pool_size", minimum=3)
    h = check_positive_int(num_hypotheses, "num_hypotheses", minimum=2)
    k = check_positive_int(num_features, "num_features")
    integer = np.arange(w) % 2 == 1
    feats = rng.normal(size=(w, n, p, k))
    feats[integer] = rng.integers(-2, 3, size=(int(integer.sum()), n, p, k))
    hyps = rng.normal(size=(w, h, k))
    hyps[integer] = rng.integers(-2, 3, size=(int(integer.sum()), h, k))
    zero = np.all(hyps == 0, axis=-1)
    hyps[zero, 0] = 1.0
    hyps[~integer] /= np.linalg.norm(hyps[~integer], axis=-1, keepdims=True)
    true = rng.integers(0, h, size=w)
    # Xi_H: a random subset of the pool with 2..P-1 members (room for a strict superset)
    size_h = rng.integers(2, p, size=(w, n))
    ideal = _ranks(rng.random((w, n, p))) < size_h[..., None]
    r_true = np.einsum("wk,wnpk->wnp", hyps[np.arange(w), true], feats)
    demo = np.argmax(np.where(ideal, r_true, -np.inf), axis=-1)
    onehot = np.arange(p) == demo[..., None]
    # subset: the demo first, then random members of Xi_H; 1..|Xi_H| of them
    keys = np.where(ideal, rng.random((w, n, p)), 2.0)
    keys[onehot] = -1.0
    size_s = rng.integers(1, size_h + 1)
    subset = _ranks(keys) < size_s[..., None]
    # superset: Xi_H first, then random others; |Xi_H| + 1 .. P members
    keys = np.where(ideal, -1.0, rng.random((w, n, p)))
    size_x = size_h + rng.integers(1, p - size_h + 1)
    superset = _ranks(keys) < size_x[..., None]
    prior = rng.dirichlet(np.ones(h), size=w)
    return Worlds(feats, hyps, true, ideal, subset, superset, onehot, demo, prior, integer)


def _world_choice_sets(worlds: Worlds, i: int, mask: np.ndarray) -> tuple[np.ndarray, ChoiceSets]:
    f = worlds.features[i]
    demos = f[np.arange(f.shape[0]), worlds.demo[i]]
    return demos, ChoiceSets.per_demo([f[n][mask[i, n]] for n in range(f.shape[0])])


def _fmt(v: np.ndarray) -> str:
    return "[" + ", ".join(f"{x:.3g}" for x in np.asarray(v).ravel()) + "]"


def _theorem(n_bad: int) -> str:
    return "holds" if n_bad == 0 else "violated"


def _explore(n_bad: int) -> str:
    return "holds" if n_bad == 0 else "counterexamples found"


# --------------------------------------------------------------------------------------------
# Prop. 1 - 3 in the limit
# --------------------------------------------------------------------------------------------
def _limit_checks(worlds: Worlds) -> list[TheoryResult]:
    out: list[TheoryResult] = []
    w, h = worlds.prior.shape
    rew = worlds.rewards()
    lik = {
        name: limit_likelihood(rew, getattr(worlds, name), worlds.demo)
        for name in ("ideal", "subset", "superset", "singleton")
    }
    uniform = np.full((w, h), 1.0 / h)
    ties = int(worlds.integer.sum())

    # Prop. 1: supports (prior-independent for a prior with full support)
    post = {name: limit_posterior(uniform, lk) for name, lk in lik.items()}
    s_id, s_sub, s_sup = (post[n][0] > 0 for n in ("ideal", "subset", "superset"))
    ok = np.all(~s_sup | s_id, axis=1) & np.all(~s_id | s_sub, axis=1)
    undefined = int((~post["superset"][1]).sum())
    out.append(
        TheoryResult(
            "Prop. 1",
            "support(b_super) ⊆ support(b_ideal) ⊆ support(b_sub)",
            "limit",
            "any (full support)",
            w,
            int(ok.sum()),
            int((~ok).sum()),
            _theorem(int((~ok).sum())),
            f"{ties} worlds with integer features (reward ties); superset posterior undefined "
            f"(no hypothesis explains a demo, empty support) in {undefined} worlds; mean support "
            f"size super/ideal/sub = {s_sup.sum(1).mean():.2f}/{s_id.sum(1).mean():.2f}/"
            f"{s_sub.sum(1).mean():.2f}",
        )
    )

    # Prop. 1: entropy ordering. A world is "tied" when some hypothesis has several maximisers
    # in some choice set; then the limit likelihood 1/#maximisers is not 0/1.
    rmask = {n: np.where(getattr(worlds, n)[:, :, None, :], rew, -np.inf) for n in lik}
    tied = np.zeros(w, dtype=bool)
    for r in rmask.values():
        tied |= np.any((r == r.max(axis=-1, keepdims=True)).sum(axis=-1) > 1, axis=(1, 2))
    cases = (
        ("uniform", uniform, ~tied, "injective rewards (no ties)"),
        ("uniform", uniform, tied, "worlds with reward ties"),
        ("Dirichlet(1)", worlds.prior, np.ones(w, dtype=bool), "all worlds"),
    )
    for prior_name, prior, sel, which in cases:
        b = {n: limit_posterior(prior, lik[n]) for n in ("ideal", "subset", "superset")}
        ent = {n: _entropy_rows(v[0]) for n, v in b.items()}
        defined = b["superset"][1] & sel
        bad_sup = defined & (ent["superset"] > ent["ideal"] + _ENT_TOL)
        bad_sub = sel & (ent["ideal"] > ent["subset"] + _ENT_TOL)
        bad = bad_sup | bad_sub
        n_def = int((defined | bad_sub).sum())
        detail = (
            f"{which}: H(b_super) <= H(b_ideal) failed in {int(bad_sup.sum())}, H(b_ideal) <= "
            f"H(b_sub) failed in {int(bad_sub.sum())} of {int(sel.sum())} worlds; "
            f"{int((sel & ~b['superset'][1]).sum())} with undefined b_super skipped"
        )
        if which == "all worlds":
            detail += f" ({int((bad & ~tied).sum())} of the failures in worlds without ties)"
        if prior_name == "uniform" and which.startswith("injective"):
            detail += "; b is uniform on its support, so H = log|support| and Prop. 1 carries over"
        if bad.any():
            # prefer a counterexample without ties (it then comes from the prior alone)
            i = int(
                np.flatnonzero(bad & ~tied)[0] if np.any(bad & ~tied) else np.flatnonzero(bad)[0]
            )
            a, c = ("superset", "ideal") if bad_sup[i] else ("ideal", "subset")
            detail += (
                f". Counterexample (world {i}, {'ties' if tied[i] else 'no ties'}): "
                f"prior={_fmt(prior[i])}; b_{a}={_fmt(b[a][0][i])} "
                f"H={ent[a][i]:.4f} > b_{c}={_fmt(b[c][0][i])} H={ent[c][i]:.4f} nats"
            )
        out.append(
            TheoryResult(
                "Prop. 1",
                "entropy order H(b_super) <= H(b_ideal) <= H(b_sub)",
                "limit",
                prior_name if which == "all worlds" else f"{prior_name}, {which.split(' (')[0]}",
                int(sel.sum()),
                n_def - int(bad.sum()),
                int(bad.sum()),
                _explore(int(bad.sum())),
                detail,
            )
        )

    out.append(_prop1_constructed())

    # Prop. 2
    b_id, _ = post["ideal"]
    b_sub, _ = post["subset"]
    b_sup, def_sup = post["superset"]
    idx = np.arange(w)
    ok_id = b_id[idx, worlds.true_index] > 0
    ok_sub = b_sub[idx, worlds.true_index] > 0
    out.append(
        TheoryResult(
            "Prop. 2",
            "Ideal and subset (contains xi) keep theta* in the support: b(theta*) > 0",
            "limit",
            "uniform",
            w,
            int((ok_id & ok_sub).sum()),
            int((~(ok_id & ok_sub)).sum()),
            _theorem(int((~(ok_id & ok_sub)).sum())),
            f"min b_ideal(theta*) = {b_id[idx, worlds.true_index].min():.3g}; "
            f"min b_sub(theta*) = {b_sub[idx, worlds.true_index].min():.3g}",
        )
    )
    wrong = def_sup & (b_sup[idx, worlds.true_index] == 0)
    single = wrong & (np.max(b_sup, axis=1) == 1.0)
    out.append(
        TheoryResult(
            "Prop. 2",
            "superset: b(theta*) = 0, all belief on wrong rewards (frequency)",
            "limit",
            "uniform",
            w,
            int(wrong.sum()),
            0,
            "value",
            f"{int(wrong.sum())}/{w} random worlds ({wrong.mean():.1%}); in {int(single.sum())} "
            f"of them one wrong reward gets b = 1; b_super undefined in {int((~def_sup).sum())}",
        )
    )
    out.append(_prop2_constructed())

    # Prop. 3 in the limit: Xi_R = {xi} gives b = prior exactly
    n_ok = 0
    for prior in (uniform, worlds.prior):
        b_single, _ = limit_posterior(prior, lik["singleton"])
        n_ok += int(np.all(b_single == prior / prior.sum(axis=1, keepdims=True), axis=1).sum())
    out.append(
        TheoryResult(
            "Prop. 3",
            "Xi_R = {xi}: b == prior exactly (uniform and Dirichlet(1) priors)",
            "limit",
            "uniform+Dirichlet(1)",
            2 * w,
            n_ok,
            2 * w - n_ok,
            _theorem(2 * w - n_ok),
            "the limit likelihood is exactly 1 for every hypothesis",
        )
    )
    return out


def _prop1_constructed() -> TheoryResult:
    """A hand-built injective world where a subset lowers the entropy (non-uniform prior)."""
    feats = np.array([[0.0, 1.0], [1.0, 0.0]])  # xi, a
    hyps = np.array([[1.0, 0.0], [0.0, 1.0], [-(0.5**0.5), 0.5**0.5]])
    prior = np.array([[0.8, 0.1, 0.1]])
    rew = (hyps @ feats.T)[None, None]
    demo = np.array([[0]])
    b_id, _ = limit_posterior(prior, limit_likelihood(rew, np.array([[[True, True]]]), demo))
    b_sub, _ = limit_posterior(prior, limit_likelihood(rew, np.array([[[True, False]]]), demo))
    h_id, h_sub = _entropy_rows(b_id)[0], _entropy_rows(b_sub)[0]
    found = bool(h_sub < h_id)
    return TheoryResult(
        "Prop. 1",
        "constructed injective world: the subset {xi} has LOWER entropy than Ideal",
        "limit",
        "(0.8, 0.1, 0.1)",
        1,
        int(not found),
        int(found),
        "counterexamples found" if found else "holds",
        "Phi: xi=(0,1), a=(1,0); Xi_H={xi,a}, Xi_R={xi}; theta=(1,0),(0,1),(-1,1)/sqrt2, "
        f"theta*=(0,1); b_ideal={_fmt(b_id[0])} H={h_id:.4f} > b_sub={_fmt(b_sub[0])} "
        f"H={h_sub:.4f} nats (swap the roles, Xi_H={{xi}} and Xi_R={{xi,a}}, for a superset "
        "with higher entropy): the support order holds, the entropy order does not",
    )


def _prop2_constructed() -> TheoryResult:
    """A hand-built world: a superset makes b(theta*) = 0 and b(theta') = 1."""
    feats = np.array([[0.5, 0.5], [0.0, 0.0], [1.0, 0.0]])  # xi, a worse option, an extra one
    hyps = np.array([[1.0, 0.0], [0.0, 1.0]])  # theta* (index 0), theta'
    rew = (hyps @ feats.T)[None, None]  # (1, 1, 2, 3)
    ideal = np.array([[[True, True, False]]])
    sup = np.array([[[True, True, True]]])
    demo = np.array([[0]])
    b_id, _ = limit_posterior(np.full((1, 2), 0.5), limit_likelihood(rew, ideal, demo))
    b_sup, _ = limit_posterior(np.full((1, 2), 0.5), limit_likelihood(rew, sup, demo))
    ok = b_sup[0, 0] == 0 and b_sup[0, 1] == 1 and b_id[0, 0] > 0
    return TheoryResult(
        "Prop. 2",
        "constructed world: a superset gives b(theta*) = 0 and b(theta') = 1",
        "limit",
        "uniform",
        1,
        int(ok),
        int(not ok),
        _theorem(int(not ok)),
        "Phi: xi=(.5,.5), Xi_H={xi,(0,0)}, Xi_R=Xi_H+{(1,0)}; theta*=(1,0), theta'=(0,1); "
        f"b_ideal={_fmt(b_id[0])}, b_super={_fmt(b_sup[0])}",
    )


# --------------------------------------------------------------------------------------------
# Props. 1-3 at finite beta (library log-space code)
# --------------------------------------------------------------------------------------------
def _finite_checks(worlds: Worlds, beta: float) -> list[TheoryResult]:
    w, h = worlds.prior.shape
    setting = f"beta={beta:g}"
    ll = {n: np.empty((w, h)) for n in ("ideal", "subset", "superset")}
    lp_dir = {n: np.empty((w, h)) for n in ll}
    single_ll_zero = 0
    single_dev = 0.0
    single_ok = 0
    for i in range(w):
        for name in ll:
            demos, cs = _world_choice_sets(worlds, i, getattr(worlds, name))
            post = discrete_posterior(demos, cs, worlds.hypotheses[i], beta, prior=worlds.prior[i])
            ll[name][i] = post.log_likelihood
            lp_dir[name][i] = post.log_probs
        demos, cs = _world_choice_sets(worlds, i, worlds.singleton)
        post = discrete_posterior(demos, cs, worlds.hypotheses[i], beta, prior=worlds.prior[i])
        target = worlds.prior[i] / worlds.prior[i].sum()
        dev = float(np.max(np.abs(post.probs - target) / target))
        zero = bool(np.all(post.log_likelihood == 0.0))
        single_ll_zero += zero
        single_dev = max(single_dev, dev)
        single_ok += zero and dev <= 1e-13
    out: list[TheoryResult] = []

    # likelihood ordering for every hypothesis (Prop. 1's proof step; holds at any beta)
    def leq(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return a <= b + _LL_RTOL * (1.0 + np.abs(b))

    ok = np.all(leq(ll["superset"], ll["ideal"]) & leq(ll["ideal"], ll["subset"]), axis=1)
    out.append(
        TheoryResult(
            "Prop. 1",
            "P(xi|theta,Xi_super) <= P(xi|theta,Xi_H) <= P(xi|theta,Xi_sub) for every theta",
            setting,
            "none (likelihood)",
            w,
            int(ok.sum()),
            int((~ok).sum()),
            _theorem(int((~ok).sum())),
            "log-space likelihoods of the library, tolerance 1e-9 relative",
        )
    )
    # entropy ordering at finite beta
    lse = {n: v - np.logaddexp.reduce(v, axis=1, keepdims=True) for n, v in ll.items()}
    for prior_name, logb in (("uniform", lse), ("Dirichlet(1)", lp_dir)):
        ent = {n: _entropy_rows(np.exp(v)) for n, v in logb.items()}
        bad_sup = ent["superset"] > ent["ideal"] + _ENT_TOL
        bad_sub = ent["ideal"] > ent["subset"] + _ENT_TOL
        bad = bad_sup | bad_sub
        detail = (
            f"H(b_super) <= H(b_ideal) failed in {int(bad_sup.sum())}, "
            f"H(b_ideal) <= H(b_sub) failed in {int(bad_sub.sum())} worlds"
        )
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            a, c = ("superset", "ideal") if bad_sup[i] else ("ideal", "subset")
            detail += (
                f". Counterexample (world {i}): b_{a}={_fmt(np.exp(logb[a][i]))} "
                f"H={ent[a][i]:.4f} > b_{c}={_fmt(np.exp(logb[c][i]))} H={ent[c][i]:.4f} nats"
            )
        out.append(
            TheoryResult(
                "Prop. 1",
                "entropy order H(b_super) <= H(b_ideal) <= H(b_sub)",
                setting,
                prior_name,
                w,
                int((~bad).sum()),
                int(bad.sum()),
                _explore(int(bad.sum())),
                detail,
            )
        )
    # Prop. 2 at finite beta: how often does overestimating flip the MAP to a wrong reward?
    true = worlds.true_index
    map_id = np.argmax(lse["ideal"], axis=1)
    map_sup = np.argmax(lse["superset"], axis=1)
    map_sub = np.argmax(lse["subset"], axis=1)
    flip = (map_id == true) & (map_sup != true)
    out.append(
        TheoryResult(
            "Prop. 2",
            "MAP right under Ideal but wrong under the superset (frequency)",
            setting,
            "uniform",
            w,
            int(flip.sum()),
            0,
            "value",
            f"{int(flip.sum())}/{w} worlds; MAP = theta* under Ideal "
            f"{np.mean(map_id == true):.1%}, "
            f"superset {np.mean(map_sup == true):.1%}, subset {np.mean(map_sub == true):.1%}",
        )
    )
    out.append(
        TheoryResult(
            "Prop. 3",
            "Xi_R = {xi}: log-likelihood exactly 0 and b == prior (Dirichlet(1) prior)",
            setting,
            "Dirichlet(1)",
            w,
            single_ok,
            w - single_ok,
            _theorem(w - single_ok),
            f"log-likelihood == 0 exactly in {single_ll_zero}/{w}; max relative |b - prior| = "
            f"{single_dev:.1e} (normalisation rounding)",
        )
    )
    return out


# --------------------------------------------------------------------------------------------
# Prop. 4
# --------------------------------------------------------------------------------------------
def _check_size(choice_set_size: Any) -> int:
    return check_positive_int(choice_set_size, "choice_set_size", minimum=2)


def prop4_bound(choice_set_size: int, rationality: float, num_demos: int) -> float:
    """Prop. 4: 1 - ((|Xi_H| - 2 + e^beta) / (|Xi_H| - 1 + e^beta))^N, computed stably.

    With q = 1 / (|Xi_H| - 1 + e^beta) = exp(-logaddexp(beta, log(|Xi_H| - 1))) the bound is
    -expm1(N * log1p(-q)); finite (and correctly tiny) for beta up to 1e3 and beyond.

    Args:
        choice_set_size: |Xi_H| >= 2 (rewards are normalised to [0, 1] over Xi_H).
        rationality: beta >= 0.
        num_demos: N >= 1.
    """
    n = _check_size(choice_set_size)
    beta = check_rationality(rationality)
    big_n = check_positive_int(num_demos, "num_demos")
    q = np.exp(-np.logaddexp(beta, np.log(n - 1.0)))
    return float(-np.expm1(big_n * np.log1p(-q)))


def _worst_case_rewards(n: int) -> np.ndarray:
    """Normalised rewards over Xi_H maximising the chance of the minimal trajectory (index 0)."""
    r = np.zeros(n)
    r[1] = 1.0
    return r


def prop4_monte_carlo(
    choice_set_size: int,
    rationality: float,
    num_demos: int,
    rng: Any,
    num_sims: int = 20_000,
    rewards: Any = None,
) -> tuple[float, float]:
    """Monte Carlo P(minimal-reward xi in D) for a Boltzmann human giving N demonstrations.

    Each simulation draws N choices from softmax(beta * r) over Xi_H (inverse-CDF sampling,
    vectorised over simulations and demos) and records whether trajectory 0 (reward 0) appears.

    Args:
        choice_set_size: |Xi_H| >= 2.
        rationality: beta >= 0.
        num_demos: N >= 1.
        rng: numpy Generator, SeedSequence or int seed.
        num_sims: number of simulated teaching sessions.
        rewards: optional ``(|Xi_H|,)`` rewards normalised to [0, 1] with ``rewards[0] == 0``;
            default: the worst case of the proof (one trajectory with reward 1, the rest 0).

    Returns:
        ``(estimate, standard_error)`` with standard_error = sqrt(p (1 - p) / num_sims) at the
        estimate (0 when the estimate is 0 or 1).
    """
    n = _check_size(choice_set_size)
    beta = check_rationality(rationality)
    big_n = check_positive_int(num_demos, "num_demos")
    sims = check_positive_int(num_sims, "num_sims")
    gen = as_rng(rng)
    if rewards is None:
        r = _worst_case_rewards(n)
    else:
        r = as_float_array(rewards, "rewards")  # refuses complex and non-finite rewards
        if r.shape != (n,):
            raise ShapeError(f"rewards must be a finite ({n},) vector")
        if r[0] != 0 or r.min() < 0 or r.max() != 1:
            raise ConfigError("rewards must be normalised to [0, 1] with rewards[0] == 0")
    logits = beta * r
    p = np.exp(logits - np.logaddexp.reduce(logits))
    cdf = np.cumsum(p)
    cdf[-1] = 1.0
    u = gen.random((sims, big_n))
    choice = np.searchsorted(cdf, u, side="right")
    shown = np.any(choice == 0, axis=1)
    est = float(shown.mean())
    return est, float(np.sqrt(est * (1.0 - est) / sims))


def _prop4_exact(rewards: np.ndarray, beta: float, num_demos: np.ndarray) -> np.ndarray:
    """Exact P(trajectory 0 in D) = 1 - (1 - softmax_0)^N, rows of ``rewards`` (W, n)."""
    logits = beta * rewards
    logp0 = logits[:, 0] - np.logaddexp.reduce(logits, axis=1)
    return -np.expm1(num_demos * np.log1p(-np.exp(logp0)))


def _prop4_checks(rng: np.random.Generator, num_worlds: int, betas: Sequence[float]) -> list:
    out: list[TheoryResult] = []
    ex = prop4_bound(2, 5.0, 50)
    out.append(
        TheoryResult(
            "Prop. 4",
            "worked example |Xi_H|=2, beta=5, N=50 (paper: at most 29%)",
            "beta=5",
            "n/a",
            1,
            int(abs(ex - 0.29) < 0.005),
            int(abs(ex - 0.29) >= 0.005),
            "value",
            f"bound = {ex:.4f}",
        )
    )
    cases = [(2, 5.0, 50), (3, 0.5, 5), (5, 1.0, 10), (10, 3.0, 20)]
    lines, n_ok = [], 0
    for size, beta, n_demos in cases:
        bound = prop4_bound(size, beta, n_demos)
        est, _ = prop4_monte_carlo(size, beta, n_demos, rng, num_sims=20_000)
        se = np.sqrt(bound * (1 - bound) / 20_000)  # exact SE under the bound (= worst case)
        ok = abs(est - bound) <= 4 * se
        n_ok += ok
        lines.append(
            f"(|Xi_H|={size}, beta={beta:g}, N={n_demos}): bound {bound:.4f}, MC {est:.4f}"
        )
    out.append(
        TheoryResult(
            "Prop. 4",
            "MC of a Boltzmann human on the worst-case layout matches the bound (|diff| <= 4 SE)",
            "beta=" + "/".join(f"{c[1]:g}" for c in cases),
            "n/a",
            len(cases),
            n_ok,
            len(cases) - n_ok,
            _theorem(len(cases) - n_ok),
            "; ".join(lines) + "; 20000 sims each",
        )
    )
    bad, total, tightest = 0, 0, 0.0
    for beta in betas:
        sizes = rng.integers(2, 13, size=num_worlds)
        demo_counts = rng.integers(1, 51, size=num_worlds)
        raw = rng.random((num_worlds, 12))
        raw[np.arange(12)[None, :] >= sizes[:, None]] = np.nan
        lo, hi = np.nanmin(raw, axis=1), np.nanmax(raw, axis=1)
        norm = (raw - lo[:, None]) / (hi - lo)[:, None]
        # put the minimal trajectory first; padded entries get -inf logits (not in Xi_H)
        amin = np.nanargmin(norm, axis=1)
        rows = np.arange(num_worlds)
        norm[rows, amin], norm[rows, 0] = norm[rows, 0], norm[rows, amin]
        rew = np.where(np.isnan(norm), -np.inf, norm)
        with np.errstate(invalid="ignore"):
            exact = _prop4_exact(rew, beta, demo_counts)
        bounds = np.array(
            [prop4_bound(s, beta, d) for s, d in zip(sizes, demo_counts, strict=True)]
        )
        over = exact > bounds * (1 + 1e-12)
        bad += int(over.sum())
        total += num_worlds
        tightest = max(tightest, float(np.max(exact / bounds)))
    out.append(
        TheoryResult(
            "Prop. 4",
            "random normalised reward layouts never exceed the bound (exact probability)",
            "beta=" + "/".join(f"{b:g}" for b in betas),
            "n/a",
            total,
            total - bad,
            bad,
            _theorem(bad),
            f"|Xi_H| in 2..12, N in 1..50; max exact/bound = {tightest:.4f}",
        )
    )
    return out


# --------------------------------------------------------------------------------------------
# The coffee example ("Importance of Choice Sets")
# --------------------------------------------------------------------------------------------
#: Feature: fraction of coffee spilled. r_upright = -spill, r_spill = +spill.
COFFEE_HYPOTHESES = np.array([[-1.0], [1.0]])
COFFEE_DEMO_SPILL = 0.75


def coffee_beliefs(betas: Any) -> dict[str, np.ndarray]:
    """Beliefs ``b(r_upright)`` for the coffee example at each beta, per choice set.

    Returns a dict with ``(B,)`` arrays for the keys ``"full"`` (BIRL: spill 0..1 in steps of
    0.01), ``"ideal"`` (Xi_H: spill 0.75..1), ``"under"`` (the demo plus simpler alternatives
    that spill more: 0.8, 0.9, 1.0) and ``"full_closed_form"`` = 1 - sigmoid(beta (2 s - 1)).
    """
    betas = np.atleast_1d(as_float_array(betas, "rationality"))
    for b in betas:
        check_rationality(b)
    demo = np.array([[COFFEE_DEMO_SPILL]])
    sets = {
        "full": np.arange(101)[:, None] / 100.0,
        "ideal": np.arange(75, 101)[:, None] / 100.0,
        "under": np.array([[0.75], [0.8], [0.9], [1.0]]),
    }
    out = {
        name: np.array([discrete_posterior(demo, s, COFFEE_HYPOTHESES, b).probs[0] for b in betas])
        for name, s in sets.items()
    }
    out["full_closed_form"] = 1.0 / (1.0 + np.exp(betas * (2 * COFFEE_DEMO_SPILL - 1)))
    return out


def _coffee_checks() -> list[TheoryResult]:
    betas = np.logspace(-3, 3, 61)
    b = coffee_beliefs(betas)
    setting = "beta in [1e-3, 1e3] (61)"
    n = betas.size
    full_ok = (1 - b["full"]) > 0.5
    cf_err = float(np.max(np.abs(b["full"] - b["full_closed_form"])))
    i1 = int(np.argmin(np.abs(betas - 1.0)))
    rows = [
        TheoryResult(
            "Coffee",
            "BIRL full spectrum (spill 0..100%): b(r_spill) > 1/2 for every beta > 0",
            setting,
            "uniform",
            n,
            int(full_ok.sum()),
            int((~full_ok).sum()),
            _theorem(int((~full_ok).sum())),
            f"b(r_spill) = sigmoid(beta (2*0.75 - 1)) by symmetry (max deviation {cf_err:.1e}); "
            f"{1 - b['full'][i1]:.3f} at beta=1, -> 1 as beta grows; the exact limit is 0/0 "
            "(xi maximises neither reward over the full spectrum)",
        )
    ]
    for key, what in (
        ("under", "underestimate {xi} + spill-more alternatives (80, 90, 100%)"),
        ("ideal", "Ideal Xi_H (spill >= 75%)"),
    ):
        ok = b[key] > 0.5
        rows.append(
            TheoryResult(
                "Coffee",
                f"{what}: b(r_upright) > 1/2 for every beta > 0",
                setting,
                "uniform",
                n,
                int(ok.sum()),
                int((~ok).sum()),
                _theorem(int((~ok).sum())),
                f"b(r_upright) = {b[key][i1]:.3f} at beta=1, {b[key][-1]:.3f} at beta=1e3; "
                "limit: xi is the argmax for r_upright only, so b(r_upright) = 1",
            )
        )
    return rows


# --------------------------------------------------------------------------------------------
# Entry points
# --------------------------------------------------------------------------------------------
def run_theory_checks(
    *,
    num_worlds: int = 500,
    seed: int = 0,
    rationalities: Sequence[float] = DEFAULT_RATIONALITIES,
) -> list[TheoryResult]:
    """Run every check; deterministic in ``seed``.

    Args:
        num_worlds: random worlds per setting (limit and each rationality).
        seed: integer seed (or a numpy Generator / SeedSequence).
        rationalities: the finite betas (> 0) of the finite-beta checks.

    Returns:
        The rows of the theory table: Props. 1-4, the one-sided proposition
        (:mod:`choiceset._onesided`), then the coffee example.
    """
    w = check_positive_int(num_worlds, "num_worlds")
    if isinstance(rationalities, str | bytes) or len(rationalities) == 0:
        raise ConfigError("rationalities must be a non-empty sequence of numbers")
    betas = [check_rationality(b) for b in rationalities]
    if any(b == 0 for b in betas):
        raise ConfigError("rationalities must be > 0 for the theory checks")
    root = np.random.SeedSequence(as_rng(seed).integers(0, 2**63))
    s_worlds, s_prop4, s_onesided = root.spawn(3)
    worlds = random_worlds(np.random.default_rng(s_worlds), w)
    results = _limit_checks(worlds)
    for beta in betas:
        results.extend(_finite_checks(worlds, beta))
    results.extend(_prop4_checks(np.random.default_rng(s_prop4), w, betas))
    results.extend(onesided_checks(np.random.default_rng(s_onesided), w, betas))
    results.extend(_coffee_checks())
    order = {"Prop. 1": 0, "Prop. 2": 1, "Prop. 3": 2, "Prop. 4": 3, "One-sided": 4, "Coffee": 5}
    return sorted(results, key=lambda r: order[r.proposition])  # stable: limit rows first


def theory_command(as_json: bool = False, num_worlds: int = 500, seed: int = 0) -> None:
    """Body of ``choiceset theory``: print the table (rich) or a JSON list of row dicts."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"--seed must be an integer >= 0, got {seed!r}")
    results = run_theory_checks(num_worlds=num_worlds, seed=seed)
    if as_json:
        print(_json.dumps([r.to_dict() for r in results], indent=2))
        return
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    table = Table(title=f"Theoretical analysis as executable checks (seed {seed})", expand=True)
    table.add_column("prop.", no_wrap=True)
    table.add_column("check", ratio=5, overflow="fold")
    table.add_column("setting", ratio=2, overflow="fold")
    table.add_column("prior", ratio=2, overflow="fold")
    for col in ("worlds", "holds", "viol."):
        table.add_column(col, justify="right", no_wrap=True)
    table.add_column("verdict", ratio=2, overflow="fold")
    colour = {"holds": "green", "violated": "red", "counterexamples found": "yellow"}
    for r in results:
        v = f"[{colour[r.verdict]}]{r.verdict}[/]" if r.verdict in colour else r.verdict
        table.add_row(
            r.proposition,
            r.check,
            r.setting,
            r.prior,
            str(r.worlds),
            str(r.holds),
            str(r.violations),
            v,
        )
    console = Console()
    if not console.is_terminal:  # piped: do not squeeze the table into 80 columns
        console = Console(width=140)
    console.print(table)
    for r in results:
        if r.verdict in ("counterexamples found", "violated", "value"):
            text = escape(f"{r.check} ({r.setting}, {r.prior}): {r.detail}")
            console.print(f"[bold]{r.proposition}[/] {text}", highlight=False)
