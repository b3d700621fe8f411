"""Method ``"grid"``: an adaptive cube-sphere partition with rigorous upper bounds, and
independence MH with the resulting piecewise proposal (private).

For a :class:`~._priors.SpherePrior` with fixed beta the target is the direction u on the
sphere S^(k-1) with density proportional to L(u) (Eq. 4). This module builds, without any
random numbers, a proposal density q on the sphere whose ratio L / q is bounded everywhere,
so independence Metropolis-Hastings with it is uniformly ergodic and its acceptance rate is
about the proposal's *efficiency* (the ratio of the posterior mass to the proposal's bound).

Cells (the cube-sphere)
    The sphere is the radial projection of the faces of the cube [-1, 1]^k: face (axis a,
    sign s), a point p in [-1, 1]^(k-1) of the face's parameter space maps to
    u = normalize(s e_a + sum_j p_j e_j) (gnomonic; j runs over the other axes in order).
    A cell is an axis-aligned box [lo, lo + side]^(k-1) in a face's parameter space with a
    dyadic side 2^(1 - level); splitting halves every side (2^(k-1) children), so the leaves
    always partition the sphere. The surface element is dsigma = (1 + |p|^2)^(-k/2) dp, hence a
    point drawn uniformly in the box has, on the sphere, the density
    (1 + |p|^2)^(k/2) / side^(k-1) -- exactly, whatever the cell's area.

The upper bound (why the method cannot miss a mode or a plateau)
    f(w) = beta w . sum_i phi_i - sum_g n_g logsumexp_j(beta w . Phi_gj) is concave in w in
    R^k (a linear function minus log-sum-exps of linear functions). With c the cell's centre
    direction and g = grad f(c) (the full R^k gradient), for every u in the cell
    f(u) <= f(c) + g . (u - c). Write g = g_t + (g . c) c with g_t tangential; then
    g_t . (u - c) = g_t . u <= |g_t| sin(angle(u, c)) <= |g_t| |u - c| and
    (g . c)(c . u - 1) = -(g . c) |u - c|^2 / 2, so
    ``f(u) <= UB = f(c) + |g_t| d + max(0, -g . c) d^2 / 2`` with d the largest chord from c to
    the cell. d is attained at a vertex of the box (see :func:`_max_chord`), so it is computed
    exactly from the 2^(k-1) corners. A small slack (1e-9 relative) absorbs rounding. Because
    every cell's proposal weight is proportional to area * exp(UB), L / q is bounded by the
    same constant on every cell and no region of posterior mass can be under-covered.

Refinement (branch and bound)
    f and its gradient are evaluated (batched) at every cell's centre and corners. The
    estimated mass of a cell is area * exp(f_lo) with f_lo the smallest of those values, its
    bound area * exp(UB); the *efficiency* is sum(area exp(f_lo)) / sum(area exp(UB)) (a
    pessimistic estimate of the acceptance rate: a cliff anywhere in a cell lowers f_lo).
    Each round splits (1) every cell whose bound exceeds the best value seen by more than
    1 nat (log-scale phase: with slopes of 1e4 nats/rad the first bounds are thousands of nats
    too high, and a split by mass alone would split one cell per round) and (2) the cells
    with the largest gaps area (exp(UB) - exp(f_lo)): the smallest set holding half of the
    total gap, plus every cell whose gap exceeds the mean gap. It never splits a cell whose
    bound is more than ``margin`` nats below the best value seen (its mass is exp(-margin)
    relative, i.e. zero in float64 arithmetic) nor beyond ``max_depth``; it stops when the
    efficiency
    reaches ``efficiency``, when ``max_cells`` leaves exist, or when no cell may be split.
    Cells are never dropped: the proposal covers the whole sphere, so the sampler is exact
    (a frozen cell merely keeps its coarse, still valid, bound).

Sampling
    The sampler works in the sphere prior's coordinates z = r u (target N(z; 0, I) L(z/|z|)):
    a proposal draws a cell with probability pi_c = area_c exp(UB_c) / sum, u uniformly in the
    cell's box, and r ~ chi_k independently; the radial parts of target and proposal are
    identical, so log p(z) - log q(z) = f(u) - log q_dir(u) + const. ``log_prob`` of any z
    locates its cell (face = argmax |u_i|, then the one leaf whose integer box index at its
    own level contains the face parameters: a sorted-key lookup per level), which
    :func:`~._samplers.imh_init` needs for user-given ``init``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from scipy.special import gammaln, logsumexp

from .._errors import ConfigError, NumericalError
from ._density import JointLogDensity, LogDensity
from ._priors import SpherePrior

#: Largest k (feature count) the method accepts; ``"auto"`` uses it up to :data:`AUTO_MAX_DIM`.
GRID_MAX_DIM = 4
#: ``"auto"`` picks ``"grid"`` for a sphere prior with fixed beta and k <= this.
AUTO_MAX_DIM = 3

#: Defaults of the method's options (see the module documentation of ``_api``).
GRID_DEFAULTS: dict[str, Any] = {
    "initial_level": 2,
    "efficiency": 0.7,
    "margin": 40.0,
    "max_cells": 200_000,
    "max_depth": None,  # the most a leaf key allows, at most 24 (k=3: 24, k=4: 18)
}

_GL_POINTS = 4  # Gauss-Legendre points per side for the cells' areas ...
_GL_SIDE = 0.25  # ... on sub-boxes of at most this side
_EVAL_CHUNK = 4096  # directions per kernel call
_MAX_ROUNDS = 400
_SLACK = 1e-9
_LOG_TOL = 1.0  # nats: a bound this far above the best value always splits its cell


class GridInfo(NamedTuple):
    """What the ``"grid"`` method's refinement did.

    Attributes:
        cells: leaves of the final partition.
        depth: deepest level of a leaf (a leaf of level L has side 2^(1 - L) on its face).
        efficiency: the estimated proposal efficiency sum(area exp(f_lo)) /
            sum(area exp(UB)) at the end (a pessimistic estimate of the acceptance rate).
        evaluations: directions at which the log-likelihood and its gradient were evaluated.
        rounds: refinement rounds.
        stopped_by: ``"efficiency"`` (the target was reached), ``"max_cells"``,
            ``"max_depth"`` (no cell may be split further) or ``"rounds"``.
        seconds: wall time of the refinement.
    """

    cells: int
    depth: int
    efficiency: float
    evaluations: int
    rounds: int
    stopped_by: str
    seconds: float


# -- geometry --------------------------------------------------------------------------------
def _others(k: int) -> np.ndarray:
    """``(k, k - 1)``: the axes of a face's parameters, per face axis."""
    return np.array([[j for j in range(k) if j != a] for a in range(k)], dtype=np.intp)


def face_points(face: np.ndarray, p: np.ndarray, k: int) -> np.ndarray:
    """``(..., k)`` unnormalised points s e_a + sum_j p_j e_j of faces ``face`` (...) at
    parameters ``p`` (..., k - 1); face = 2 a + (0 for s = +1, 1 for s = -1)."""
    face = np.asarray(face)
    axis = face // 2
    sign = 1.0 - 2.0 * (face % 2)
    shape = np.broadcast_shapes(face.shape, p.shape[:-1])
    v = np.zeros((*shape, k))
    axis_b = np.broadcast_to(axis, shape)
    np.put_along_axis(v, axis_b[..., None], np.broadcast_to(sign, shape)[..., None], axis=-1)
    cols = _others(k)[axis_b]  # (..., k - 1)
    np.put_along_axis(v, cols, np.broadcast_to(p, (*shape, k - 1)), axis=-1)
    return v


def to_direction(face: np.ndarray, p: np.ndarray, k: int) -> np.ndarray:
    """Unit directions of face parameters (the gnomonic map)."""
    v = face_points(face, p, k)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def locate(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Face (n,) and face parameters (n, k - 1) of directions ``u`` (n, k) (any scale)."""
    k = u.shape[1]
    axis = np.argmax(np.abs(u), axis=1)
    ua = np.take_along_axis(u, axis[:, None], axis=1)[:, 0]
    face = 2 * axis + (ua < 0)
    p = np.take_along_axis(u, _others(k)[axis], axis=1) / np.abs(ua)[:, None]
    return face, np.clip(p, -1.0, 1.0)


def log_sphere_area(k: int) -> float:
    """log of the area 2 pi^(k/2) / Gamma(k/2) of S^(k-1)."""
    return float(np.log(2.0) + 0.5 * k * np.log(np.pi) - gammaln(0.5 * k))


def _gl_rule(k: int) -> tuple[np.ndarray, np.ndarray]:
    """Tensor Gauss-Legendre nodes ``(n, k - 1)`` in [0, 1]^(k-1) and weights ``(n,)`` (sum 1)."""
    t, w = np.polynomial.legendre.leggauss(_GL_POINTS)
    x, w = 0.5 * (t + 1.0), 0.5 * w
    grids = np.meshgrid(*([x] * (k - 1)), indexing="ij")
    wg = np.meshgrid(*([w] * (k - 1)), indexing="ij")
    nodes = np.stack([g.reshape(-1) for g in grids], axis=1)
    weights = np.prod(np.stack([g.reshape(-1) for g in wg], axis=1), axis=1)
    return nodes, weights


def cell_log_area(lo: np.ndarray, side: np.ndarray, k: int) -> np.ndarray:
    """``(n,)`` log spherical area of boxes ``[lo, lo + side]`` (n, k - 1), i.e. the integral
    of (1 + |p|^2)^(-k/2) over the box, by a tensor Gauss-Legendre rule (4 points per side,
    composite on sub-boxes of side <= 1/4: relative error below 1e-9 against the closed form
    of k = 3 at every level)."""
    nodes, weights = _gl_rule(k)
    out = np.empty(side.shape[0])
    for s in np.unique(side):
        sel = np.flatnonzero(side == s)
        m = max(1, int(np.ceil(s / _GL_SIDE - 1e-9)))  # sub-boxes per side
        sub = np.stack(np.meshgrid(*([np.arange(m)] * (k - 1)), indexing="ij"), -1)
        sub = sub.reshape(-1, k - 1)
        pts = ((sub[:, None, :] + nodes[None]) / m).reshape(-1, k - 1)  # in [0, 1]^(k-1)
        w = np.tile(weights, sub.shape[0]) / sub.shape[0]
        for a in range(0, sel.size, _EVAL_CHUNK):
            idx = sel[a : a + _EVAL_CHUNK]
            p = lo[idx, None, :] + s * pts[None]
            dens = (1.0 + np.einsum("ncj,ncj->nc", p, p)) ** (-0.5 * k)
            out[idx] = (k - 1) * np.log(s) + np.log(dens @ w)
    return out


def _corners(k: int) -> np.ndarray:
    """``(2^(k-1), k - 1)`` the box corner offsets in {0, 1}^(k-1)."""
    g = np.meshgrid(*([np.array([0.0, 1.0])] * (k - 1)), indexing="ij")
    return np.stack([x.reshape(-1) for x in g], axis=1)


def _max_chord(c: np.ndarray, corner_u: np.ndarray) -> np.ndarray:
    """``(n,)`` largest chord |u - c| from the centre direction ``c`` (n, k) to the cell.

    Claim: over a radially projected box, the angle to a fixed direction c with c . v > 0 on
    the box is largest at a vertex. Proof: for t in (0, 1] the set {v : c . v >= t |v|} is a
    convex cone, and its intersection with the face's affine plane {v_a = s} is convex; so
    h(p) = c . v(p) / |v(p)| has convex superlevel sets on the box (h is quasi-concave), and a
    quasi-concave function attains its minimum over a polytope at a vertex (every point is a
    convex combination of the vertices, and h of it is at least their smallest value). The
    chord 2 sin(angle / 2) increases with the angle. The condition c . v > 0 holds on every
    cell: c . v(p) is proportional to 1 + p_c . p (p_c the box centre); a box of level >= 1
    never straddles 0 in any coordinate (its edges are dyadic), so p_c . p >= 0, and the
    level-0 box has p_c = 0.
    """
    return np.sqrt(np.max(np.sum((corner_u - c[:, None, :]) ** 2, axis=-1), axis=1))


# -- the partition ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class GridProposal:
    """The piecewise proposal on z = r u (cells x uniform-in-box x chi_k radius).

    Attributes:
        k: dimension. face, level: ``(n,)`` per leaf. lo: ``(n, k - 1)`` box corners.
        log_pi: ``(n,)`` log probability of each leaf (area exp(UB), normalised).
        info: :class:`GridInfo`.
    """

    k: int
    face: np.ndarray
    level: np.ndarray
    lo: np.ndarray
    log_pi: np.ndarray
    info: GridInfo
    max_depth: int
    _side: np.ndarray = field(init=False, repr=False)
    _cum: np.ndarray = field(init=False, repr=False)
    _keys: np.ndarray = field(init=False, repr=False)
    _order: np.ndarray = field(init=False, repr=False)
    _levels: np.ndarray = field(init=False, repr=False)
    _log_chi: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = self.face.shape[0]
        if (
            self.lo.shape != (n, self.k - 1)
            or self.level.shape != (n,)
            or self.log_pi.shape != (n,)
        ):
            raise NumericalError("grid proposal arrays have inconsistent shapes")
        side = 2.0 ** (1.0 - self.level)
        cum = np.cumsum(np.exp(self.log_pi - self.log_pi.max()))
        idx = np.rint((self.lo + 1.0) / side[:, None]).astype(np.int64)
        keys = _keys(self.face, self.level, idx, self.k, self.max_depth)
        order = np.argsort(keys, kind="stable")
        object.__setattr__(self, "_side", side)
        object.__setattr__(self, "_cum", cum)
        object.__setattr__(self, "_keys", keys[order])
        object.__setattr__(self, "_order", order)
        object.__setattr__(self, "_levels", np.unique(self.level))
        # log normaliser of the chi_k radius density divided by r^(k-1): z-density of r u is
        # exp(-r^2/2) q_dir(u) / (2^(k/2 - 1) Gamma(k/2))
        object.__setattr__(
            self, "_log_chi", float((0.5 * self.k - 1) * np.log(2.0) + gammaln(0.5 * self.k))
        )

    @property
    def num_cells(self) -> int:
        return int(self.face.shape[0])

    def _log_q_dir(self, cell: np.ndarray, p: np.ndarray) -> np.ndarray:
        """log density on the sphere (w.r.t. surface measure) at face parameters p of cells."""
        nv2 = 1.0 + np.einsum("nj,nj->n", p, p)
        log_vol = (self.k - 1) * np.log(self._side[cell])
        return self.log_pi[cell] - log_vol + 0.5 * self.k * np.log(nv2)

    def sample_directions(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(n, k)`` unit directions drawn from the cell mixture and their ``(n,)`` log
        density with respect to the surface measure."""
        u0 = rng.random(n)
        cell = np.minimum(
            np.searchsorted(self._cum, u0 * self._cum[-1], side="right"), self.num_cells - 1
        )
        p = self.lo[cell] + self._side[cell][:, None] * rng.random((n, self.k - 1))
        return to_direction(self.face[cell], p, self.k), self._log_q_dir(cell, p)

    def sample_and_log_prob(
        self, rng: np.random.Generator, n: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(n, k)`` draws z = r u and their ``(n,)`` log density in z."""
        u, lq = self.sample_directions(rng, n)
        r2 = rng.chisquare(self.k, size=n)
        return u * np.sqrt(r2)[:, None], lq - 0.5 * r2 - self._log_chi

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return self.sample_and_log_prob(rng, n)[0]

    def cell_of(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Leaf index (n,) and face parameters (n, k - 1) of directions ``u`` (n, k)."""
        face, p = locate(u)
        out = np.full(u.shape[0], -1, dtype=np.intp)
        for lev in self._levels:
            side = 2.0 ** (1.0 - float(lev))
            top = (1 << int(lev)) - 1
            idx = np.clip(np.floor((p + 1.0) / side), 0, top).astype(np.int64)
            key = _keys(face, np.full(face.shape, lev), idx, self.k, self.max_depth)
            pos = np.minimum(np.searchsorted(self._keys, key), self._keys.size - 1)
            hit = (self._keys[pos] == key) & (out < 0)
            out[hit] = self._order[pos[hit]]
        if np.any(out < 0):  # pragma: no cover - the leaves partition every face
            raise NumericalError("a direction lies in no cell of the grid partition")
        return out, p

    def log_prob_directions(self, u: np.ndarray) -> np.ndarray:
        """``(n,)`` log density on the sphere of unit directions ``u`` (n, k)."""
        cell, p = self.cell_of(u)
        return self._log_q_dir(cell, p)

    def log_prob(self, z: np.ndarray) -> np.ndarray:
        """``(n,)`` log density of arbitrary points z (n, k), z != 0."""
        z = np.asarray(z, dtype=float)
        r2 = np.einsum("nk,nk->n", z, z)
        return self.log_prob_directions(z) - 0.5 * r2 - self._log_chi


def _key_bits(k: int, max_depth: int) -> int:
    return (k - 1) * max_depth


def _head_bits(k: int, max_depth: int) -> int:
    return int(np.ceil(np.log2(2 * k * (max_depth + 1))))


def default_depth(k: int) -> int:
    """The default ``max_depth``: 24 levels, or fewer where a leaf's key needs it (k >= 4)."""
    d = 24
    while (k - 1) * d + _head_bits(k, d) > 62:
        d -= 1
    return d


def check_depth(k: int, initial_level: int, max_depth: int) -> None:
    """A leaf's key (face, level, box index) must fit in 63 bits."""
    if initial_level > max_depth:
        raise ConfigError(
            f"option 'initial_level' of method 'grid' ({initial_level}) exceeds 'max_depth' "
            f"({max_depth})"
        )
    if _key_bits(k, max_depth) + _head_bits(k, max_depth) > 62:
        most = default_depth(k)
        raise ConfigError(
            f"option 'max_depth' of method 'grid' is {max_depth}; with k={k} at most {most} "
            "levels are supported"
        )


def _keys(face: np.ndarray, level: np.ndarray, idx: np.ndarray, k: int, depth: int) -> np.ndarray:
    """Unique int64 keys of leaves (face, level, integer box index (n, k - 1))."""
    key = (face.astype(np.int64) * (depth + 1) + level.astype(np.int64)) << _key_bits(k, depth)
    for j in range(k - 1):
        key = key | (idx[:, j].astype(np.int64) << (j * depth))
    return key


class _Evaluated(NamedTuple):
    f_c: np.ndarray  # (n,) f at the centre
    f_lo: np.ndarray  # (n,) smallest f over centre and corners
    ub: np.ndarray  # (n,) the rigorous upper bound of f on the cell
    log_area: np.ndarray  # (n,)


def _evaluate(
    ld: LogDensity, face: np.ndarray, lo: np.ndarray, side: np.ndarray
) -> tuple[_Evaluated, int]:
    """Bounds of cells; returns them and the number of directions evaluated."""
    k = ld.dim
    kern = ld._kernel
    corners = _corners(k)
    pc = lo + 0.5 * side[:, None]
    c = to_direction(face, pc, k)  # (n, k)
    cu = to_direction(face[:, None], lo[:, None, :] + side[:, None, None] * corners[None], k)
    n, nc = c.shape[0], corners.shape[0]
    f_c = np.empty(n)
    g = np.empty((n, k))
    f_corner = np.empty(n * nc)
    flat_cu = cu.reshape(-1, k)
    for a in range(0, n, _EVAL_CHUNK):
        b = min(n, a + _EVAL_CHUNK)
        f_c[a:b], g[a:b] = kern.loglik_and_grad(c[a:b])
    for a in range(0, n * nc, _EVAL_CHUNK):
        b = min(n * nc, a + _EVAL_CHUNK)
        f_corner[a:b] = kern.loglik(flat_cu[a:b])
    if not (np.all(np.isfinite(f_c)) and np.all(np.isfinite(g)) and np.all(np.isfinite(f_corner))):
        raise NumericalError(
            "the log-likelihood or its gradient is not finite on the sphere (method 'grid')"
        )
    d = _max_chord(c, cu)
    gc = np.einsum("nk,nk->n", g, c)
    gt = np.sqrt(np.maximum(np.einsum("nk,nk->n", g, g) - gc**2, 0.0))
    ub = f_c + gt * d + np.maximum(0.0, -gc) * 0.5 * d**2
    ub = ub + _SLACK * (1.0 + np.abs(f_c) + np.abs(ub - f_c))
    f_lo = np.minimum(f_c, f_corner.reshape(n, nc).min(axis=1))
    return _Evaluated(f_c, f_lo, ub, cell_log_area(lo, side, k)), n * (1 + nc)


def check_grid_target(ld: Any, prior: Any) -> None:
    """The method needs a sphere prior, a fixed rationality and k <= :data:`GRID_MAX_DIM`."""
    if isinstance(ld, JointLogDensity):
        raise ConfigError(
            "method 'grid' needs a fixed rationality; with rationality_prior use 'hmc', "
            "'imh', 'rwmh' or 'auto'"
        )
    if not isinstance(prior, SpherePrior):
        raise ConfigError(
            f"method 'grid' samples directions on the unit sphere and needs a SpherePrior, got "
            f"{type(prior).__name__}"
        )
    if ld.dim > GRID_MAX_DIM:
        raise ConfigError(
            f"method 'grid' supports k <= {GRID_MAX_DIM} features (its cells grow as "
            f"2^(k-1) per split), got k={ld.dim}; use 'hmc', 'imh' or 'auto'"
        )


def build_grid(ld: LogDensity, opts: dict[str, Any]) -> GridProposal:
    """Refine the cube-sphere partition for the posterior ``ld`` (deterministic)."""
    t0 = time.perf_counter()
    k = ld.dim
    level0 = int(opts["initial_level"])
    max_depth = default_depth(k) if opts["max_depth"] is None else int(opts["max_depth"])
    target = float(opts["efficiency"])
    margin = float(opts["margin"])
    max_cells = int(opts["max_cells"])
    check_depth(k, level0, max_depth)
    nchild = 1 << (k - 1)
    per_face = 1 << level0
    # the initial uniform level: per_face^(k-1) boxes on each of the 2k faces
    grid = np.stack(
        np.meshgrid(*([np.arange(per_face)] * (k - 1)), indexing="ij"), axis=-1
    ).reshape(-1, k - 1)
    face = np.repeat(np.arange(2 * k), grid.shape[0])
    side0 = 2.0 / per_face
    lo = np.tile(-1.0 + grid * side0, (2 * k, 1))
    level = np.full(face.shape, level0)
    ev, evals = _evaluate(ld, face, lo, np.full(face.shape, side0))
    f_c, f_lo, ub, la = ev
    corners = _corners(k)
    rounds = 0
    stopped = "rounds"
    eff = 0.0
    while True:
        lu = la + ub
        lz = logsumexp(lu)
        eff = float(np.exp(min(0.0, logsumexp(la + f_lo) - lz)))
        if eff >= target:
            stopped = "efficiency"
            break
        if rounds >= _MAX_ROUNDS:
            break
        best = float(f_c.max())
        gap = np.exp(lu - lz) - np.exp(la + f_lo - lz)
        eligible = (level < max_depth) & (ub >= best - margin) & (gap > 0)
        room = (max_cells - face.size) // (nchild - 1)
        if room <= 0:
            stopped = "max_cells"
            break
        if not eligible.any():
            stopped = "max_depth"
            break
        # (1) every cell whose bound exceeds the best value seen by more than a nat (it might
        # hold far more mass than anything known: log-scale phase) ...
        high = np.flatnonzero(eligible & (ub > best + _LOG_TOL))
        high = high[np.argsort(-(ub[high] + la[high]), kind="stable")]
        # (2) ... and, by mass, the largest gaps: the smallest set holding half of the total
        # gap, plus every cell whose gap exceeds the mean gap of the candidates
        cand = np.flatnonzero(eligible)
        cand = cand[np.argsort(-gap[cand], kind="stable")]
        cum = np.cumsum(gap[cand])
        take = max(
            int(np.searchsorted(cum, 0.5 * cum[-1])) + 1,
            int(np.count_nonzero(gap[cand] >= cum[-1] / cand.size)),
        )
        mass = cand[:take]
        order = np.concatenate([high, mass[~np.isin(mass, high)]])
        split = order[:room]
        # children: halve every side
        s_child = 2.0 ** (-level[split].astype(float))  # side of the children: 2^(1 - (L+1))
        c_lo = (lo[split][:, None, :] + s_child[:, None, None] * corners[None]).reshape(-1, k - 1)
        c_face = np.repeat(face[split], nchild)
        c_level = np.repeat(level[split] + 1, nchild)
        c_side = np.repeat(s_child, nchild)
        cev, n_ev = _evaluate(ld, c_face, c_lo, c_side)
        evals += n_ev
        keep = np.ones(face.size, dtype=bool)
        keep[split] = False
        face = np.concatenate([face[keep], c_face])
        lo = np.concatenate([lo[keep], c_lo])
        level = np.concatenate([level[keep], c_level])
        f_c = np.concatenate([f_c[keep], cev.f_c])
        f_lo = np.concatenate([f_lo[keep], cev.f_lo])
        ub = np.concatenate([ub[keep], cev.ub])
        la = np.concatenate([la[keep], cev.log_area])
        rounds += 1
    lu = la + ub
    info = GridInfo(
        cells=int(face.size),
        depth=int(level.max()),
        efficiency=eff,
        evaluations=int(evals),
        rounds=rounds,
        stopped_by=stopped,
        seconds=time.perf_counter() - t0,
    )
    return GridProposal(k, face, level, lo, lu - logsumexp(lu), info, max_depth)
