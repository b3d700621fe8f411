"""Tests of method "grid" (cube-sphere branch and bound + independence MH on sphere priors)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import choiceset as cs
from choiceset._continuous import _grid
from choiceset._continuous._diagnostics import summarize
from choiceset._errors import ConfigError


# -- geometry --------------------------------------------------------------------------------
def _uniform_cells(k: int, level: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = 1 << level
    idx = np.stack(np.meshgrid(*([np.arange(n)] * (k - 1)), indexing="ij"), -1).reshape(-1, k - 1)
    face = np.repeat(np.arange(2 * k), idx.shape[0])
    side = np.full(face.size, 2.0 / n)
    lo = np.tile(-1.0 + idx * (2.0 / n), (2 * k, 1))
    return face, lo, side


def _random_cells(k: int, n: int, rng: np.random.Generator, top: int = 12):
    level = rng.integers(0, top, size=n)
    face = rng.integers(0, 2 * k, size=n)
    side = 2.0 ** (1.0 - level)
    idx = np.floor(rng.random((n, k - 1)) * (1 << level)[:, None])
    return face, -1.0 + idx * side[:, None], side


@pytest.mark.parametrize(("k", "level"), [(2, 3), (3, 2), (3, 4), (4, 2)])
def test_cell_areas_sum_to_the_sphere(k, level):
    _face, lo, side = _uniform_cells(k, level)
    total = np.exp(_grid.cell_log_area(lo, side, k)).sum()
    assert total == pytest.approx(np.exp(_grid.log_sphere_area(k)), rel=1e-7)


def test_cell_area_matches_the_closed_form_for_k3():
    """Area of a gnomonic rectangle: the sum of +-atan(xy / sqrt(1 + x^2 + y^2)) at corners."""
    rng = np.random.default_rng(0)
    _face, lo, side = _random_cells(3, 200, rng, top=8)
    hi = lo + side[:, None]

    def f(x, y):
        return np.arctan(x * y / np.sqrt(1 + x**2 + y**2))

    exact = f(hi[:, 0], hi[:, 1]) - f(lo[:, 0], hi[:, 1]) - f(hi[:, 0], lo[:, 1])
    exact = exact + f(lo[:, 0], lo[:, 1])
    np.testing.assert_allclose(np.exp(_grid.cell_log_area(lo, side, 3)), exact, rtol=1e-6)


def test_uniform_in_box_density_by_monte_carlo():
    """(1 + |p|^2)^(k/2) / vol is the density on the sphere of a uniform draw in the box: the
    importance estimate of the cell's area from box draws matches the share of uniform sphere
    draws that fall in the cell."""
    rng = np.random.default_rng(1)
    k = 3
    face = np.array([4])  # axis 2, positive
    lo, side = np.array([[-0.3, 0.1]]), np.array([0.5])
    n = 400_000
    p = lo + side * rng.random((n, 2))
    dens = (1 + (p**2).sum(axis=1)) ** (k / 2) / side[0] ** 2
    est_box = np.mean(1.0 / dens)
    u = cs.SpherePrior(3).sample(n, rng)
    f2, p2 = _grid.locate(u)
    inside = (f2 == face[0]) & np.all((p2 >= lo) & (p2 < lo + side), axis=1)
    est_sphere = inside.mean() * 4 * np.pi
    se = np.sqrt(inside.mean() / n) * 4 * np.pi
    assert abs(est_box - est_sphere) < 4 * se
    area = np.exp(_grid.cell_log_area(lo, side, k))[0]
    assert abs(est_sphere - area) < 4 * se
    # the mapped draws lie on the sphere and in the face's cell
    v = _grid.to_direction(np.full(n, face[0]), p, k)
    f3, p3 = _grid.locate(v)
    assert np.all(f3 == face[0]) and np.allclose(p3, p)


@pytest.mark.parametrize("k", [2, 3, 4])
def test_chord_bound_holds_for_random_points(k):
    rng = np.random.default_rng(k)
    face, lo, side = _random_cells(k, 400, rng)
    c = _grid.to_direction(face, lo + 0.5 * side[:, None], k)
    corners = _grid._corners(k)
    cu = _grid.to_direction(face[:, None], lo[:, None, :] + side[:, None, None] * corners, k)
    d = _grid._max_chord(c, cu)
    p = lo[:, None, :] + side[:, None, None] * rng.random((400, 50, k - 1))
    u = _grid.to_direction(face[:, None], p, k)
    chord = np.linalg.norm(u - c[:, None, :], axis=-1)
    assert np.all(chord <= d[:, None] * (1 + 1e-12))


# -- the upper bound -------------------------------------------------------------------------
def _random_posterior(k: int, scale: float, rng: np.random.Generator):
    feats = scale * rng.standard_normal((40, k))
    demos = feats[rng.choice(40, size=3)]
    return cs.make_log_density(
        demos, [feats[:15], feats[10:30], feats[25:]], 1.0, cs.SpherePrior(k)
    )


@pytest.mark.parametrize("k", [2, 3, 4])
@pytest.mark.parametrize("scale", [1.0, 30.0, 1e4])
def test_upper_bound_holds_in_random_cells(k, scale):
    rng = np.random.default_rng(int(10 * k + np.log10(scale)))
    ld = _random_posterior(k, scale, rng)
    face, lo, side = _random_cells(k, 300, rng)
    ev, _ = _grid._evaluate(ld, face, lo, side)
    p = lo[:, None, :] + side[:, None, None] * rng.random((300, 40, k - 1))
    u = _grid.to_direction(face[:, None], p, k).reshape(-1, k)
    f = ld.log_likelihood(u).reshape(300, 40)
    assert np.all(f <= ev.ub[:, None])
    assert np.all(ev.f_lo <= ev.f_c) and np.all(ev.f_c <= ev.ub)


# -- moments against an independent quadrature ----------------------------------------------
def _fibonacci(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    th = np.pi * (1 + 5**0.5) * i
    return np.column_stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)])


def _reference(ld, n: int = 1_000_000) -> tuple[np.ndarray, np.ndarray]:
    """Posterior mean and second moments E[u u^T] on S^2 by an equal-area Fibonacci rule, and
    the rule's error, estimated as the difference to the rule with a quarter of the points."""
    out = []
    for m in (n, n // 4):
        u = _fibonacci(m)
        ll = np.concatenate([ld.log_likelihood(u[a : a + 100_000]) for a in range(0, m, 100_000)])
        w = np.exp(ll - ll.max())
        w /= w.sum()
        out.append(np.concatenate([w @ u, (w[:, None] * _pairs(u)).sum(axis=0)]))
    return out[0], np.abs(out[0] - out[1])


def _pairs(u: np.ndarray) -> np.ndarray:
    i, j = np.triu_indices(u.shape[-1])
    return u[..., i] * u[..., j]


def _plateau(scale: float = 3e3, seed: int = 3):
    """Every demonstration beats its alternatives inside a polygon of directions around c0;
    outside the log-likelihood falls with slope ~ scale nats / rad."""
    rng = np.random.default_rng(seed)
    c0 = np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    sets, demos = [], []
    for _ in range(3):
        t = rng.standard_normal((6, 3))
        t -= np.outer(t @ c0, c0)
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        phi = rng.normal(size=3) * scale
        demos.append(phi)
        sets.append(np.vstack([phi, phi + scale * (-0.25 * c0 + t)]))  # theta . delta < 0 at c0
    return np.array(demos), sets, 1.0


def _two_modes():
    """Sets of the form {0, +-s e_j}: -softplus(s theta_j) - softplus(-s theta_j) for j = 2, 3,
    concave in R^3 and largest on the sphere near +-e1; a weak set tilts mass towards +e1."""
    s, e = 12.0, np.eye(3)
    alts = [s * e[1], -s * e[1], s * e[2], -s * e[2], -1.5 * e[0]]
    return np.zeros((5, 3)), [np.vstack([np.zeros(3), a]) for a in alts], 1.0


def _smooth():
    rng = np.random.default_rng(7)
    feats = rng.standard_normal((30, 3))
    return feats[[1, 4, 9]], feats, 2.0


CASES = {"smooth": _smooth, "plateau": _plateau, "two-modes": _two_modes}


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    args = CASES[request.param]()
    ld = cs.make_log_density(*args, cs.SpherePrior(3))
    return request.param, args, *_reference(ld)


def test_moments_match_quadrature(case):
    name, args, ref, ref_err = case
    res = cs.sample_posterior(
        *args, prior=cs.SpherePrior(3), method="grid", rng=11, num_samples=300
    )
    assert res.method == "grid" and res.grid is not None
    assert res.grid.stopped_by == "efficiency" and res.grid.efficiency >= 0.7
    assert res.rhat.max() < 1.01 and not res.warnings
    assert res.acceptance > 0.5
    x = np.concatenate([res.samples, _pairs(res.samples)], axis=2)
    _, _, mcse = summarize(x)
    est = x.reshape(-1, x.shape[2]).mean(axis=0)
    assert np.all(np.abs(est - ref) <= 4 * mcse + ref_err + 1e-12), (name, est - ref, mcse)
    if name == "two-modes":  # both modes visited, in the right proportion
        assert 0.0 < ref[0] < 0.9 and np.mean(res.flat[:, 0] < 0) > 0.05


# -- the proposal, determinism, init, the API ------------------------------------------------
@pytest.fixture(scope="module")
def plateau_grid():
    ld = cs.make_log_density(*_plateau(), cs.SpherePrior(3))
    return ld, _grid.build_grid(ld, dict(_grid.GRID_DEFAULTS))


def test_proposal_density_is_normalised_and_located(plateau_grid):
    _ld, prop = plateau_grid
    rng = np.random.default_rng(5)
    z, lq = prop.sample_and_log_prob(rng, 5000)
    np.testing.assert_allclose(prop.log_prob(z), lq, rtol=1e-12, atol=1e-9)
    # integral of q_dir over the sphere by uniform draws: E_unif[q_dir] * area = 1
    u = cs.SpherePrior(3).sample(200_000, rng)
    q = np.exp(prop.log_prob_directions(u)) * 4 * np.pi
    assert abs(q.mean() - 1.0) < 4 * q.std() / np.sqrt(q.size)
    # every leaf is found by its own centre
    c = _grid.to_direction(prop.face, prop.lo + 0.5 * prop._side[:, None], 3)
    np.testing.assert_array_equal(prop.cell_of(c)[0], np.arange(prop.num_cells))


def test_refinement_is_deterministic_and_recorded(plateau_grid):
    ld, prop = plateau_grid
    again = _grid.build_grid(ld, dict(_grid.GRID_DEFAULTS))
    np.testing.assert_array_equal(again.log_pi, prop.log_pi)
    info = prop.info
    assert info.stopped_by == "efficiency" and info.efficiency >= 0.7
    assert info.cells == prop.num_cells and info.depth > 2 and info.evaluations > info.cells


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_same_seed_same_draws_and_init():
    args = _smooth()
    kw = dict(prior=cs.SpherePrior(3), method="grid", num_samples=30, num_chains=8)
    a = cs.sample_posterior(*args, rng=3, **kw)
    b = cs.sample_posterior(*args, rng=3, **kw)
    np.testing.assert_array_equal(a.samples, b.samples)
    init = np.tile([0.0, 0.0, -5.0], (8, 1))  # any point, not normalised, anywhere
    init[1] = [1.0, 1.0, 1.0]  # exactly on a cube edge
    c = cs.sample_posterior(*args, rng=3, init=init, warmup=0, **kw)
    assert c.samples.shape == (8, 30, 3)
    np.testing.assert_allclose(np.linalg.norm(c.flat, axis=1), 1.0)


def test_refusals_and_option_checks():
    d, f, beta = _smooth()
    with pytest.raises(ConfigError, match="SpherePrior"):
        cs.sample_posterior(d, f, beta, prior=cs.GaussianPrior(np.zeros(3)), method="grid", rng=0)
    with pytest.raises(ConfigError, match="fixed rationality"):
        cs.sample_posterior(
            d,
            f,
            prior=cs.SpherePrior(3),
            rationality_prior=cs.GammaPrior(2.0, 1.0),
            method="grid",
            rng=0,
        )
    rng = np.random.default_rng(0)
    f6 = rng.standard_normal((20, 6))
    with pytest.raises(ConfigError, match="k <= 4"):
        cs.sample_posterior(f6[:2], f6, 1.0, prior=cs.SpherePrior(6), method="grid", rng=0)
    for opt, bad in [
        ("efficiency", 1.0),
        ("efficiency", 0),
        ("margin", -1.0),
        ("max_cells", 0),
        ("initial_level", -1),
        ("max_depth", 2.5),
        ("max_depth", 40),
    ]:
        with pytest.raises(ConfigError, match="max_depth|" + opt):
            cs.sample_posterior(
                d, f, beta, prior=cs.SpherePrior(3), method="grid", rng=0, **{opt: bad}
            )
    with pytest.raises(ConfigError, match="initial_level"):
        cs.sample_posterior(
            d, f, beta, prior=cs.SpherePrior(3), method="grid", rng=0, initial_level=5, max_depth=4
        )


@pytest.mark.filterwarnings("ignore:.*R-hat:RuntimeWarning")
def test_budget_warning_keeps_the_draws_exact():
    args = _plateau()
    with pytest.warns(RuntimeWarning, match="max_cells"):
        res = cs.sample_posterior(
            *args,
            prior=cs.SpherePrior(3),
            method="grid",
            rng=0,
            num_samples=100,
            num_chains=16,
            max_cells=200,
        )
    assert res.grid.stopped_by == "max_cells" and res.grid.cells <= 200
    assert any("grid refinement stopped" in w for w in res.warnings)


def test_auto_picks_grid_only_for_low_dimensional_spheres():
    d, f, beta = _smooth()
    res = cs.sample_posterior(d, f, beta, prior=cs.SpherePrior(3), rng=0, num_samples=50)
    assert res.method == "grid" and res.grid is not None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        g = cs.sample_posterior(
            d, f, beta, prior=cs.GaussianPrior(np.zeros(3)), rng=0, num_samples=20, warmup=20
        )
        rng = np.random.default_rng(0)
        f16 = rng.standard_normal((30, 16))
        s16 = cs.sample_posterior(
            f16[:3], f16, 1.0, prior=cs.SpherePrior(16), rng=0, num_samples=20, warmup=20
        )
        joint = cs.sample_posterior(
            d,
            f,
            prior=cs.SpherePrior(3),
            rng=0,
            num_samples=20,
            warmup=20,
            rationality_prior=cs.GammaPrior(2.0, 1.0),
        )
    assert g.method != "grid" and g.grid is None
    assert s16.method in ("imh", "hmc")
    assert joint.method in ("imh", "hmc")


def test_circle_posterior_matches_quadrature_and_target_ess_stops_early():
    """k = 2 (Lavaworld's width): a cliff-walled arc, exact moments by 2e5 equally spaced
    angles (the periodic trapezoid rule); a target ESS ends the sampling early."""
    rng = np.random.default_rng(4)
    feats = 1e3 * rng.standard_normal((12, 2))
    args = (feats[:2] + 200.0, [feats[:6], feats[6:]], 1.0)
    ld = cs.make_log_density(*args, cs.SpherePrior(2))
    a = 2 * np.pi * (np.arange(200_000) + 0.5) / 200_000
    u = np.column_stack([np.cos(a), np.sin(a)])
    ll = ld.log_likelihood(u)
    w = np.exp(ll - ll.max())
    ref = np.concatenate([w @ u, w @ _pairs(u)]) / w.sum()
    res = cs.sample_posterior(*args, prior=cs.SpherePrior(2), method="grid", rng=2, num_samples=300)
    x = np.concatenate([res.samples, _pairs(res.samples)], axis=2)
    _, _, mcse = summarize(x)
    est = x.reshape(-1, x.shape[2]).mean(axis=0)
    assert res.rhat.max() < 1.01 and res.grid.stopped_by == "efficiency"
    assert np.all(np.abs(est - ref) <= 4 * mcse + 1e-9), (est - ref, mcse)
    short = cs.sample_posterior(
        *args, prior=cs.SpherePrior(2), method="grid", rng=2, num_samples=2000, target_ess=400
    )
    assert short.stopped_by == "target" and short.target_reached and short.num_draws < 2000
