"""The log posterior density of reward weights (private).

``log p(theta | D) = log L(theta) + log prior(theta)`` with L from Eq. 4 over ragged choice sets
(:mod:`choiceset._likelihood`). :class:`LogDensity` is the only way the samplers reach the model
(BlackJAX style): it is evaluated on the sampler's unconstrained coordinates z in R^k (see
:mod:`._priors` for the map z -> theta of each prior), batched over C chains at once, so each
evaluation is one ``(M, k) @ (k, C)`` product followed by a segment log-sum-exp.

For large ``M * C`` the rows are processed in blocks with an online (streaming) log-sum-exp, so
memory stays bounded (``_BLOCK_ENTRIES`` floats per temporary) and the feature matrix is read
once per evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any

import numpy as np
from scipy.special import expit

from .._choicesets import ChoiceSets
from .._errors import ConfigError, NumericalError, ShapeError
from .._likelihood import (
    _SHIFT_FREE_BOUND,
    apply_per_segment,
    demo_shifted,
    prepare,
    segment_exp_sums,
)
from .._validation import as_float_array, as_matrix, check_finite_result, check_rationality
from ._priors import BoxPrior, GaussianPrior, Prior, SpherePrior, check_prior
from ._rationality import LOG_BETA_BOUND, RationalityPrior, check_rationality_prior

#: Largest (rows x chains) reward block materialised at once.
_BLOCK_ENTRIES = 1 << 20

#: A term of a set's log-sum-exp more than ``log(M) + _DROP_NATS`` below the set's largest is
#: left out of the sum: all such terms together weigh less than e^-37 < 2^-53 of the largest
#: (which contributes exactly 1), so leaving them out changes the sum by less than half an
#: ulp, i.e. it is exact to rounding, as a float64 sum of them would be.
_DROP_NATS = 37.0

#: Where it is on, the truncated form is used for an evaluation when it keeps at most this
#: fraction of the (chains x rows) terms; otherwise that evaluation takes the dense form
#: (measured break-even at k 4-32, M 3e3-1e5, 8-64 chains: 2-3 % kept).
_SPARSE_MAX_FRACTION = 0.03

#: Bound factor of the float32 screen's rounding (u = 2^-24, with a safety factor of 2) and the
#: largest reward it is used for (float32 range).
_SCREEN_ERR = 2.0 * 2.0**-24
_SCREEN_MAX_REWARD = 1e30


#: Column block of the products ``(C, k) @ (k, M)``: OpenBLAS runs one such product with
#: M = 1e4 (k 16, 8 chains) at half the speed of the same product in blocks of up to 4096
#: columns (float32: 64 us against 30-33 us; float64: 100-116 us against 68-74 us).
_PRODUCT_BLOCK = 4096


def _matmul_blocked(a: np.ndarray, bt: np.ndarray) -> np.ndarray:
    """``a (C, k) @ bt (k, M)`` computed in column blocks of :data:`_PRODUCT_BLOCK`."""
    m = bt.shape[1]
    if m <= _PRODUCT_BLOCK:
        return a @ bt
    out = np.empty((a.shape[0], m), dtype=np.result_type(a, bt))
    for lo in range(0, m, _PRODUCT_BLOCK):
        hi = min(m, lo + _PRODUCT_BLOCK)
        np.matmul(a, bt[:, lo:hi], out=out[:, lo:hi])
    return out


class _Kernel:
    """Precomputed, validated likelihood terms; all methods take ``W`` of shape (C, k)."""

    def __init__(self, demos: np.ndarray, cs: ChoiceSets, beta: float) -> None:
        self.beta = beta
        # every set and the demos drawn from it shifted by the set's first demonstration (the
        # likelihood, its gradient and Hessian are invariant to it): rewards are then reward
        # *differences*, so a large common feature offset cannot cancel between
        # beta * theta . phi and the log-partition
        sum_phi, feats = demo_shifted(demos, cs)
        self.F = np.ascontiguousarray(feats)
        self.M, self.k = self.F.shape
        self.offsets = cs.offsets
        self.G = cs.num_sets
        self.n_g = cs.demos_per_set.astype(np.float64)  # (G,)
        self.sum_phi = sum_phi  # (k,) sum of the shifted demonstration features
        self.row_set = np.repeat(np.arange(self.G), cs.sizes)  # (M,)
        self.row_n = self.n_g[self.row_set]  # (M,)
        self.sizes = cs.sizes
        # largest |Phi_j - ref|: rewards of weights bw satisfy |r_j| <= |bw| * radius
        self.radius = float(np.sqrt(np.einsum("ij,ij->i", self.F, self.F).max()))
        # segment layout for segment_exp_sums (None: one set, a plain max/sum)
        self._segments = (None, None) if self.G == 1 else (self.offsets[:-1], self.sizes)
        # the truncation depth in nats (see _DROP_NATS)
        self._drop = float(np.log(max(1, int(self.sizes.max())))) + _DROP_NATS
        self._f32t_cache: np.ndarray | None = None
        self._ft_cache: np.ndarray | None = None

    @lru_cache(maxsize=8)  # noqa: B019 - one kernel per posterior, few block sizes
    def _blocks(self, rows: int) -> tuple[tuple[int, int, np.ndarray, np.ndarray], ...]:
        """Row blocks ``(a, b, local piece starts, piece set ids)`` of at most ``rows`` rows."""
        out = []
        for a in range(0, self.M, rows):
            b = min(self.M, a + rows)
            inner = self.offsets[(self.offsets > a) & (self.offsets < b)] - a
            starts = np.concatenate([[0], inner]).astype(np.intp)
            out.append((a, b, starts, self.row_set[a + starts]))
        return tuple(out)

    def _rows_per_block(self, c: int) -> int:
        return max(256, _BLOCK_ENTRIES // max(c, 1))

    def _shift_free(self, bw: np.ndarray) -> bool:
        """Whether every reward of the weights ``bw`` (C, k) lies within +-600 (then ``exp``
        needs no max subtraction: exact to rounding, no overflow, no subnormals; at k 16,
        M 1e4, 8 chains this saves about a tenth of an evaluation)."""
        top = float(np.sqrt(np.einsum("ck,ck->c", bw, bw).max())) * self.radius
        return top <= _SHIFT_FREE_BOUND

    @property
    def _f32t(self) -> np.ndarray:
        """``(k, M)`` float32 copy of the features, transposed (for the screening product)."""
        if self._f32t_cache is None:
            self._f32t_cache = self._ft.astype(np.float32)
        return self._f32t_cache

    def _screen(self, bw: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """``(keep, top)``: the ``(C, M)`` mask of the rows the truncated form keeps for the
        weights ``bw`` (C, k) (a superset of those within the depth of their set's largest) and
        the screened maxima ``(C, G)`` (within the rounding bound of the exact ones), or
        ``None`` where nothing can be dropped or the rewards leave float32's range (see
        :meth:`_truncated`)."""
        nb = np.sqrt(np.einsum("ck,ck->c", bw, bw))
        # rewards spread over at most 2 |bw| radius: below the depth nothing can be dropped;
        # above float32's range (or not finite) the screen is not used
        if not (self._drop < 2.0 * float(nb.max()) * self.radius < _SCREEN_MAX_REWARD):
            return None
        r = _matmul_blocked(bw.astype(np.float32), self._f32t)  # (C, M), |r| <= |bw| radius
        slack = self._drop + (2.0 * _SCREEN_ERR * (self.k + 2) * self.radius) * nb + 1e-30
        if self.G == 1:
            top = r.max(axis=1, keepdims=True)  # (C, 1)
            thr = np.nextafter((top - slack[:, None]).astype(np.float32), np.float32(-np.inf))
            return r >= thr, top
        starts, sizes = self._segments
        assert starts is not None and sizes is not None  # G > 1: the sets' layout
        top = np.maximum.reduceat(r, starts, axis=1)  # (C, G)
        thr = np.nextafter((top - slack[:, None]).astype(np.float32), np.float32(-np.inf))
        return r >= np.repeat(thr, sizes, axis=1), top

    def kept_fraction(self, W: np.ndarray) -> np.ndarray:
        """``(C,)`` fraction of the terms the truncated form would keep at the weights ``W``
        (C, k) (1 where it cannot drop any): what :func:`choose_truncation` decides on."""
        out = np.ones(W.shape[0])
        step = max(1, _BLOCK_ENTRIES // self.M)
        for a in range(0, W.shape[0], step):
            screen = self._screen(self.beta * W[a : a + step])
            if screen is not None:
                out[a : a + step] = screen[0].mean(axis=1)
        return out

    def _truncated(
        self, bw: np.ndarray, expected: bool
    ) -> tuple[np.ndarray, np.ndarray | None] | None:
        """The log-partitions ``(C, G)`` (and, with ``expected``, ``(C, k)`` sum_g n_g
        E_softmax_g[Phi]) of the weights ``bw`` (C, k), summing only the terms within
        ``self._drop`` nats of their set's largest (exact to rounding, see :data:`_DROP_NATS`);
        ``None`` when that would keep more than :data:`_SPARSE_MAX_FRACTION` of the terms (the
        dense forms are then faster) or nothing can be dropped.

        At high rationality the softmax of every set is concentrated on a few rows (k 16,
        M 1e4, beta 10, at posterior draws: about 1 % of them). A float32 product screens the
        rows: its rounding error is at most ``e = (k + 2) u |bw| max|Phi|`` (u = 2^-24, any
        summation order), and a row is kept unless it lies more than the depth plus ``2 e``
        (with a safety factor of 2 on e) below the screened maximum, so every row the exact
        rule keeps is kept. The kept rows' rewards are computed in float64 and exponentiated
        shifted by the screened maximum (which exceeds every exact reward by at most e, so
        nothing overflows and the largest term is about 1); the dense ``exp`` and the second
        product over all rows are left out.
        """
        screen = self._screen(bw)
        if screen is None:
            return None
        keep, top = screen
        if np.count_nonzero(keep) > _SPARSE_MAX_FRACTION * keep.size:
            return None
        c = bw.shape[0]
        idx = np.flatnonzero(keep)  # sorted by chain, then row
        ci = idx // self.M
        cj = idx - ci * self.M
        fk = self.F.take(cj, axis=0)  # (n, k) kept rows
        rv = np.einsum("nk,nk->n", fk, bw.take(ci, axis=0))  # their float64 rewards
        # (chain, set) groups are contiguous in this order, and none is empty (its maximum)
        g = self.row_set[cj] if self.G > 1 else 0
        cg = ci * self.G + g
        shift = top.astype(np.float64).ravel()
        first = np.searchsorted(cg, np.arange(c * self.G))
        v = np.exp(rv - shift[cg])
        ssum = np.add.reduceat(v, first)
        lse = (shift + np.log(ssum)).reshape(c, self.G)
        if not expected:
            return lse, None
        fk *= (v * (self.n_g[g] / ssum[cg]))[:, None]
        return lse, np.add.reduceat(fk, first[:: self.G], axis=0)

    def _rewards(self, bw: np.ndarray, a: int = 0, b: int | None = None) -> np.ndarray:
        """``(C, b - a)`` rewards ``beta W @ F[a:b].T`` (a fresh, C-contiguous buffer)."""
        if a == 0 and b is None:  # all rows: the contiguous transpose, in column blocks
            return _matmul_blocked(bw, self._ft)
        return bw @ self.F[a:b].T

    @property
    def _ft(self) -> np.ndarray:
        """``(k, M)`` contiguous transpose of the features (the blocked products)."""
        if self._ft_cache is None:
            self._ft_cache = np.ascontiguousarray(self.F.T)
        return self._ft_cache

    def _weighted_rows(self, p: np.ndarray) -> np.ndarray:
        """``p (C, M) @ F (M, k)``, accumulated over row blocks of :data:`_PRODUCT_BLOCK`
        (one product over M = 1e4 rows runs at half the speed of the blocks: 116 us against
        60 us at k 16, 8 chains)."""
        acc = p[:, :_PRODUCT_BLOCK] @ self.F[:_PRODUCT_BLOCK]
        for lo in range(_PRODUCT_BLOCK, self.M, _PRODUCT_BLOCK):
            acc += p[:, lo : lo + _PRODUCT_BLOCK] @ self.F[lo : lo + _PRODUCT_BLOCK]
        return acc

    # -- log partition and its gradient -----------------------------------------------------
    # Layout: rewards are (C, M) with M contiguous, so max / subtract / exp / sum run in place
    # over contiguous rows (about 3x faster than the (M, C) layout at M >= 1e4).
    def logz(self, W: np.ndarray, truncate: bool = False) -> np.ndarray:
        """``(C, G)`` log-partition of every set for the C weight vectors ``W`` (C, k); with
        ``truncate`` the truncated form where it keeps few terms (:meth:`_truncated`)."""
        bw = self.beta * W
        c = bw.shape[0]
        rows = self._rows_per_block(c)
        if self.M <= rows:
            sparse = self._truncated(bw, expected=False) if truncate else None
            if sparse is not None:
                return sparse[0]
            r = self._rewards(bw)
            starts, sizes = self._segments
            m, s = segment_exp_sums(r, starts, sizes, not self._shift_free(bw))
            return m + np.log(s)
        acc = np.full((c, self.G), -np.inf)
        for a, b, starts, ids in self._blocks(rows):
            sizes = np.diff(np.append(starts, b - a))
            m, s = segment_exp_sums(self._rewards(bw, a, b), starts, sizes)
            acc[:, ids] = np.logaddexp(acc[:, ids], m + np.log(s))
        return acc

    def logz_and_expected(
        self, W: np.ndarray, truncate: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(C, G)`` log-partitions and ``(C, k)`` sum_g n_g E_{softmax_g}[Phi].

        One pass over the features: the shifted exponentials of the value are reused for the
        gradient (no second evaluation of the log-partition).
        """
        bw = self.beta * W
        c = bw.shape[0]
        rows = self._rows_per_block(c)
        if self.M <= rows:
            sparse = self._truncated(bw, expected=True) if truncate else None
            if sparse is not None:
                return sparse  # type: ignore[return-value]
            r = self._rewards(bw)
            starts, sizes = self._segments
            # r <- the (shifted, unless every exponent is within +-600) exponentials
            m, s = segment_exp_sums(r, starts, sizes, not self._shift_free(bw))
            if self.G == 1:
                expected = self._weighted_rows(r)
                expected *= (self.n_g[0] / s[:, 0])[:, None]
                return m + np.log(s), expected
            assert starts is not None and sizes is not None  # G > 1: the sets' layout
            apply_per_segment(np.multiply, r, self.n_g[None, :] / s, starts, sizes)
            return m + np.log(s), self._weighted_rows(r)
        if self.G == 1:  # one streaming pass with online rescaling
            run_m = np.full(c, -np.inf)
            run_s = np.zeros(c)
            run_S = np.zeros((c, self.k))
            for a, b, _, _ in self._blocks(rows):
                r = self._rewards(bw, a, b)
                mb = r.max(axis=1)
                r -= mb[:, None]
                np.exp(r, out=r)
                new_m = np.maximum(run_m, mb)
                old = np.exp(run_m - new_m)
                cur = np.exp(mb - new_m)
                run_s = run_s * old + r.sum(axis=1) * cur
                run_S = run_S * old[:, None] + (r @ self.F[a:b]) * cur[:, None]
                run_m = new_m
            return (run_m + np.log(run_s))[:, None], run_S * (self.n_g[0] / run_s)[:, None]
        lse = self.logz(W)  # two passes for many sets
        expected = np.zeros((c, self.k))
        for a, b, _, _ in self._blocks(rows):
            r = self._rewards(bw, a, b)
            r -= lse[:, self.row_set[a:b]]
            np.exp(r, out=r)
            r *= self.row_n[a:b]
            expected += r @ self.F[a:b]
        return lse, expected

    # -- log-likelihood in theta space -------------------------------------------------------
    def loglik(self, W: np.ndarray, truncate: bool = False) -> np.ndarray:
        return self.beta * (W @ self.sum_phi) - self.logz(W, truncate) @ self.n_g

    def loglik_and_grad(
        self, W: np.ndarray, truncate: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        lse, expected = self.logz_and_expected(W, truncate)
        ll = self.beta * (W @ self.sum_phi) - lse @ self.n_g
        return ll, self.beta * (self.sum_phi[None, :] - expected)

    def loglik_grad_hess(self, w: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """Value, ``(k,)`` gradient and ``(k, k)`` Hessian at one weight vector ``(k,)``.

        Hessian = -beta^2 sum_g n_g Cov_{softmax_g}[Phi].
        """
        lse = self.logz(w[None, :])[0]  # (G,)
        b2 = self.beta**2
        A = np.zeros((self.k, self.k))
        mu = np.zeros((self.G, self.k))
        rows = 1 << 16
        for a, b, starts, ids in self._blocks(rows):
            fb = self.F[a:b]
            p = np.exp(self.beta * (fb @ w) - lse[self.row_set[a:b]])
            pf = fb * p[:, None]
            A += (pf * self.row_n[a:b, None]).T @ fb
            mu[ids] += np.add.reduceat(pf, starts, axis=0)
        expected = self.n_g @ mu
        hess = -b2 * (A - (mu * self.n_g[:, None]).T @ mu)
        val = float(self.beta * (w @ self.sum_phi) - self.n_g @ lse)
        grad = self.beta * (self.sum_phi - expected)
        return val, grad, 0.5 * (hess + hess.T)


@dataclass(frozen=True, eq=False)
class LogDensity:
    """Log posterior density on the sampler's unconstrained coordinates z in R^k.

    Build it with :func:`make_log_density`. For a :class:`GaussianPrior` z is theta itself;
    for a :class:`BoxPrior` theta = low + (high - low) sigmoid(z) and the density includes the
    log-Jacobian; for a :class:`SpherePrior` the density is ``N(z; 0, I) L(z / |z|)`` and
    theta = z / |z|. Values are up to an additive constant (the log evidence).

    Attributes:
        prior: the prior.
        rationality: beta >= 0.
        dim: k.
        truncate: whether evaluations use the truncated log-partition where it keeps few
            terms (exact to rounding; faster at high rationality, slower where the softmax is
            spread out); :func:`with_truncation` sets it, the samplers choose it per posterior.
    """

    prior: Prior
    rationality: float
    _kernel: _Kernel = field(repr=False)
    truncate: bool = False

    @property
    def dim(self) -> int:
        return self._kernel.k

    def kept_fraction(self, z: Any) -> np.ndarray:
        """``(C,)`` fraction of the log-partition terms the truncated form keeps at ``z``."""
        return self._kernel.kept_fraction(self.to_theta(self._z(z)))

    @property
    def rows(self) -> int:
        """Total number of choice-set rows M (demonstrations included)."""
        return self._kernel.M

    # -- coordinates -------------------------------------------------------------------------
    def to_theta(self, z: Any) -> np.ndarray:
        """``(..., k)`` sampler coordinates -> reward weights theta."""
        return self.prior.to_theta(np.asarray(z, dtype=float))

    def from_theta(self, theta: Any) -> np.ndarray:
        """``(..., k)`` reward weights -> sampler coordinates (a right inverse of to_theta)."""
        return self.prior.from_theta(np.asarray(theta, dtype=float))

    def _z(self, z: Any) -> np.ndarray:
        return as_matrix(z, "z", width=self.dim)

    # -- the density -------------------------------------------------------------------------
    def __call__(self, z: Any) -> np.ndarray:
        """``(C, k) -> (C,)`` log density (a single ``(k,)`` point gives shape ``(1,)``)."""
        return self.value_unchecked(self._z(z))

    def value_and_grad(self, z: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(C, k) -> ((C,), (C, k))`` log density and its gradient in z."""
        val, grad = self.value_and_grad_unchecked(self._z(z))
        return val, check_finite_result(grad, "log-density gradient")

    def value_unchecked(self, z: np.ndarray) -> np.ndarray:
        """:meth:`__call__` without input validation (for samplers; z is a finite (C, k))."""
        kern, prior = self._kernel, self.prior
        if isinstance(prior, GaussianPrior):
            out = kern.loglik(z, self.truncate) + _gauss_logp(prior, z)
        elif isinstance(prior, BoxPrior):
            out = kern.loglik(prior.to_theta(z), self.truncate) + _box_logjac(z).sum(axis=1)
        else:
            r = np.linalg.norm(z, axis=1)
            out = kern.loglik(z / r[:, None], self.truncate) - 0.5 * r**2
        return _finite(out)

    def value_and_grad_unchecked(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`value_and_grad` without input validation (for samplers)."""
        kern, prior = self._kernel, self.prior
        if isinstance(prior, GaussianPrior):
            ll, g = kern.loglik_and_grad(z, self.truncate)
            d = z - prior.mean
            pd = d @ prior._prec if prior._diag is None else d * prior._diag
            val = ll + prior._norm - 0.5 * np.einsum("ck,ck->c", d, pd)
            grad = g - pd
        elif isinstance(prior, BoxPrior):
            s = expit(z)
            ll, g = kern.loglik_and_grad(prior.low + prior._width * s, self.truncate)
            val = ll + _box_logjac(z).sum(axis=1)
            grad = g * (prior._width * s * (1 - s)) + (1 - 2 * s)
        else:
            r = np.linalg.norm(z, axis=1)
            u = z / r[:, None]
            ll, g = kern.loglik_and_grad(u, self.truncate)
            tang = g - u * np.einsum("ck,ck->c", u, g)[:, None]
            val, grad = ll - 0.5 * r**2, tang / r[:, None] - z
        return _finite(val), grad

    def hessian(self, z: Any) -> np.ndarray:
        """``(k,) -> (k, k)`` Hessian of the log density in z."""
        z = as_float_array(z, "z", ndim=1)
        if z.size != self.dim:
            raise ShapeError(f"z has {z.size} entries, expected {self.dim}")
        kern, prior = self._kernel, self.prior
        if isinstance(prior, GaussianPrior):
            _, _, h = kern.loglik_grad_hess(z)
            return h + prior.hessian_log_prob(z)
        if isinstance(prior, BoxPrior):
            s = expit(z)
            d = prior._width * s * (1 - s)
            _, g, h = kern.loglik_grad_hess(prior.low + prior._width * s)
            out = h * np.outer(d, d) + np.diag(g * d * (1 - 2 * s) - 2 * s * (1 - s))
            return 0.5 * (out + out.T)
        r = float(np.linalg.norm(z))
        u = z / r
        _, g, h = kern.loglik_grad_hess(u)
        proj = np.eye(self.dim) - np.outer(u, u)
        ug = float(u @ g)
        inner = proj @ h @ proj - np.outer(g, u) - np.outer(u, g) - ug * np.eye(self.dim)
        inner += 3.0 * ug * np.outer(u, u)
        out = inner / r**2 - np.eye(self.dim)
        return 0.5 * (out + out.T)

    # -- theta space (used by find_map / laplace) ------------------------------------------
    def log_likelihood(self, theta: Any) -> np.ndarray:
        """``(C, k) -> (C,)`` log L(theta) of Eq. 4 (no prior)."""
        return _finite(self._kernel.loglik(as_matrix(theta, "theta", width=self.dim)))

    def loglik_grad_hess(self, theta: Any) -> tuple[float, np.ndarray, np.ndarray]:
        """log L, its ``(k,)`` gradient and ``(k, k)`` Hessian at one theta ``(k,)``."""
        return self._kernel.loglik_grad_hess(as_float_array(theta, "theta", ndim=1))


def _gauss_logp(prior: GaussianPrior, z: np.ndarray) -> np.ndarray:
    d = z - prior.mean
    pd = d @ prior._prec if prior._diag is None else d * prior._diag
    return prior._norm - 0.5 * np.einsum("ck,ck->c", d, pd)


def _box_logjac(z: np.ndarray) -> np.ndarray:
    """Elementwise log(s (1 - s)) for s = sigmoid(z), stable for large |z| (constant dropped)."""
    return -np.logaddexp(0.0, -z) - np.logaddexp(0.0, z)


def _finite(x: np.ndarray) -> np.ndarray:
    """Log densities may be -inf (zero density) but never NaN or +inf."""
    if not np.all(x < np.inf):  # False for NaN and +inf
        raise NumericalError("log density is NaN or +inf; inputs are out of the supported range")
    return x


@dataclass(frozen=True, eq=False)
class JointLogDensity:
    """Joint log posterior density of theta and s = log beta on x = (z, s) in R^(k+1).

    ``log p(x) = log L(e^s theta(z)) + [log prior of theta in z] + log p_beta(e^s) + s``:
    the z part is exactly :class:`LogDensity`'s (identity, logistic or sphere coordinates) with
    beta = e^s; the last coordinate is log beta with the Jacobian term s. The likelihood
    depends on beta and theta only through w = beta theta, so one kernel at beta = 1 serves all
    chains (each with its own beta). Gradient in s: ``beta theta . (sum_i phi_i -
    sum_g n_g E_softmax_g[Phi])`` (i.e. beta d/dbeta log L) plus the prior term.

    Attributes:
        prior: the prior of theta. rationality_prior: the prior of beta.
        dim: k + 1. theta_dim: k. truncate: as for :class:`LogDensity`.
    """

    prior: Prior
    rationality_prior: RationalityPrior
    _kernel: _Kernel = field(repr=False)
    truncate: bool = False

    def kept_fraction(self, x: Any) -> np.ndarray:
        """``(C,)`` fraction of the log-partition terms the truncated form keeps at ``x``."""
        x = self._x(x)
        return self._kernel.kept_fraction(self.to_rationality(x)[:, None] * self.to_theta(x))

    rationality = None  # inferred, not fixed

    @property
    def theta_dim(self) -> int:
        return self._kernel.k

    @property
    def dim(self) -> int:
        return self._kernel.k + 1

    @property
    def rows(self) -> int:
        return self._kernel.M

    # -- coordinates -------------------------------------------------------------------------
    def to_theta(self, x: Any) -> np.ndarray:
        """``(..., k + 1)`` sampler coordinates -> ``(..., k)`` theta."""
        return self.prior.to_theta(np.asarray(x, dtype=float)[..., : self.theta_dim])

    def to_rationality(self, x: Any) -> np.ndarray:
        """``(..., k + 1)`` sampler coordinates -> ``(...)`` beta = e^s."""
        return np.exp(np.asarray(x, dtype=float)[..., self.theta_dim])

    def from_theta(self, theta: Any, rationality: Any) -> np.ndarray:
        """theta ``(n, k)`` and beta ``(n,)`` > 0 -> ``(n, k + 1)`` sampler coordinates."""
        z = self.prior.from_theta(np.asarray(theta, dtype=float))
        s = np.log(np.asarray(rationality, dtype=float))
        return np.concatenate([z, np.reshape(s, (*z.shape[:-1], 1))], axis=-1)

    def _x(self, x: Any) -> np.ndarray:
        return as_matrix(x, "x", width=self.dim)

    # -- pieces --------------------------------------------------------------------------------
    def _split(self, x: np.ndarray):
        """theta (C, k), the z-part log density (C,), s (C,), beta (C,), in-support mask."""
        k, prior = self.theta_dim, self.prior
        z, s = x[:, :k], x[:, k]
        ok = np.abs(s) <= LOG_BETA_BOUND
        s_eval = np.where(ok, s, 0.0)
        if isinstance(prior, GaussianPrior):
            theta, extra = z, _gauss_logp(prior, z)
        elif isinstance(prior, BoxPrior):
            theta, extra = prior.to_theta(z), _box_logjac(z).sum(axis=1)
        else:
            r = np.linalg.norm(z, axis=1)
            theta, extra = z / r[:, None], -0.5 * r**2
        return theta, extra, s_eval, np.exp(s_eval), ok

    # -- the density -------------------------------------------------------------------------
    def __call__(self, x: Any) -> np.ndarray:
        """``(C, k + 1) -> (C,)`` log density."""
        return self.value_unchecked(self._x(x))

    def value_and_grad(self, x: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(C, k + 1) -> ((C,), (C, k + 1))`` log density and its gradient in x = (z, s)."""
        val, grad = self.value_and_grad_unchecked(self._x(x))
        return val, check_finite_result(grad, "log-density gradient")

    def value_unchecked(self, x: np.ndarray) -> np.ndarray:
        theta, extra, s, beta, ok = self._split(x)
        ll = self._kernel.loglik(beta[:, None] * theta, self.truncate)
        out = ll + extra + self.rationality_prior.log_prob_log_beta(s)
        return _finite(np.where(ok, out, -np.inf))

    def value_and_grad_unchecked(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k, prior, rp = self.theta_dim, self.prior, self.rationality_prior
        theta, extra, s, beta, ok = self._split(x)
        ll, g1 = self._kernel.loglik_and_grad(beta[:, None] * theta, self.truncate)  # in w, beta 1
        grad = np.empty_like(x)
        g = g1 * beta[:, None]  # gradient in theta
        z = x[:, :k]
        if isinstance(prior, GaussianPrior):
            d = z - prior.mean
            pd = d @ prior._prec if prior._diag is None else d * prior._diag
            grad[:, :k] = g - pd
        elif isinstance(prior, BoxPrior):
            sg = expit(z)
            grad[:, :k] = g * (prior._width * sg * (1 - sg)) + (1 - 2 * sg)
        else:
            r = np.linalg.norm(z, axis=1)
            tang = g - theta * np.einsum("ck,ck->c", theta, g)[:, None]
            grad[:, :k] = tang / r[:, None] - z
        grad[:, k] = np.einsum("ck,ck->c", theta, g) + rp.grad_log_beta(s)
        val = np.where(ok, ll + extra + rp.log_prob_log_beta(s), -np.inf)
        grad[~ok] = 0.0
        return _finite(val), grad

    def hessian(self, x: Any) -> np.ndarray:
        """``(k + 1,) -> (k + 1, k + 1)`` Hessian of the log density in x = (z, s)."""
        x = as_float_array(x, "x", ndim=1)
        if x.size != self.dim:
            raise ShapeError(f"x has {x.size} entries, expected {self.dim}")
        k, prior = self.theta_dim, self.prior
        theta, _, s, beta, _ = self._split(x[None])
        theta, s, beta = theta[0], s[0], float(beta[0])
        w = beta * theta
        _, g1, h1 = self._kernel.loglik_grad_hess(w)
        g, h = beta * g1, beta**2 * h1  # theta-space gradient and Hessian at this beta
        ws = beta * (g1 + h1 @ w)  # d/ds of the theta-gradient
        z = x[:k]
        out = np.zeros((k + 1, k + 1))
        if isinstance(prior, GaussianPrior):
            out[:k, :k] = h + prior.hessian_log_prob(z)
            cross = ws
        elif isinstance(prior, BoxPrior):
            sg = expit(z)
            d = prior._width * sg * (1 - sg)
            out[:k, :k] = h * np.outer(d, d) + np.diag(g * d * (1 - 2 * sg) - 2 * sg * (1 - sg))
            cross = d * ws
        else:
            r = float(np.linalg.norm(z))
            u = theta
            proj = np.eye(k) - np.outer(u, u)
            ug = float(u @ g)
            inner = proj @ h @ proj - np.outer(g, u) - np.outer(u, g) - ug * np.eye(k)
            inner += 3.0 * ug * np.outer(u, u)
            out[:k, :k] = inner / r**2 - np.eye(k)
            cross = proj @ ws / r
        out[:k, k] = out[k, :k] = cross
        out[k, k] = float(w @ g1 + w @ h1 @ w) + float(self.rationality_prior.hess_log_beta(s))
        return 0.5 * (out + out.T)

    # -- (theta, s) space without the coordinate maps (find_map / laplace) -----------------
    def log_likelihood(self, theta: Any, rationality: Any) -> np.ndarray:
        """``(C, k)``, ``(C,)`` -> ``(C,)`` log L(theta; beta) of Eq. 4 (no priors)."""
        t = as_matrix(theta, "theta", width=self.theta_dim)
        b = np.broadcast_to(as_float_array(rationality, "rationality"), (t.shape[0],))
        return _finite(self._kernel.loglik(b[:, None] * t))


def with_truncation(ld: LogDensity | JointLogDensity, on: bool) -> LogDensity | JointLogDensity:
    """The same density with the truncated log-partition on or off (same kernel)."""
    return ld if ld.truncate == on else replace(ld, truncate=on)


def make_log_density(
    demo_features: Any,
    choice_sets: Any,
    rationality: float | None,
    prior: Prior,
    *,
    rationality_prior: RationalityPrior | None = None,
) -> LogDensity | JointLogDensity:
    """Build the log posterior density of theta for demonstrations and their choice sets.

    Args:
        demo_features: ``(N, k)`` features of the demonstrations.
        choice_sets: a :class:`~choiceset.ChoiceSets`, one shared ``(M, k)`` array, or a list
            of N ``(M_i, k)`` arrays (one per demonstration). Each demonstration is added to
            its own set if missing (the paper's assumption xi in Xi_R).
        rationality: beta >= 0; ``None`` when ``rationality_prior`` is given.
        prior: :class:`GaussianPrior`, :class:`SpherePrior` or :class:`BoxPrior` of dimension k.
        rationality_prior: :class:`GammaPrior` or :class:`LogNormalPrior` to infer beta
            jointly (then ``rationality`` must be ``None``).

    Returns:
        :class:`LogDensity` with ``__call__(z (C, k)) -> (C,)``, ``value_and_grad``,
        ``hessian(z (k,))`` and ``dim``; with ``rationality_prior`` a :class:`JointLogDensity`
        on ``x = (z, log beta)`` of dimension k + 1.
    """
    rp = check_joint_args(rationality, rationality_prior)
    beta = 1.0 if rp is not None else check_rationality(rationality)
    demos, cs = prepare(demo_features, choice_sets)
    prior = check_prior(prior, demos.shape[1])
    if isinstance(prior, SpherePrior) and prior.dim < 2:  # pragma: no cover - prior refuses
        raise ShapeError("a sphere prior needs k >= 2")
    if rp is not None:
        return JointLogDensity(prior, rp, _Kernel(demos, cs, 1.0))
    return LogDensity(prior, beta, _Kernel(demos, cs, beta))


def check_joint_args(rationality: Any, rationality_prior: Any) -> RationalityPrior | None:
    """Exactly one of a fixed ``rationality`` and a ``rationality_prior``."""
    if rationality_prior is None:
        if rationality is None:
            raise ConfigError(
                "give a fixed rationality (beta >= 0) or a rationality_prior to infer it"
            )
        return None
    if rationality is not None:
        raise ConfigError(
            "rationality and rationality_prior were both given: pass rationality=None to "
            "infer beta under rationality_prior, or drop rationality_prior to fix beta"
        )
    return check_rationality_prior(rationality_prior)
