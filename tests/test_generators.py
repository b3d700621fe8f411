"""Tests of the counterfactual choice-set generators (choiceset.generators)."""

from __future__ import annotations

import ast
import json
import pathlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from choiceset import ConfigError, ShapeError, UnknownNameError
from choiceset.generators import (
    ConsistentConfig,
    EnvelopeConfig,
    GeneratorConfig,
    MirrorConfig,
    NoisyConfig,
    ResponseConfig,
    SparseConfig,
    consistent_inputs,
    deformation_basis,
    generate_counterfactuals,
    input_noise_level,
    mirror_discrete,
    noisy_deformations,
    smooth_change,
    solve_consistent,
    solve_sparse,
    sparse_inputs,
)
from choiceset.tasks import Demonstration, Rollouts, TaskModel
from choiceset.tasks.toy import PointMass, TanhMass

# -- small task models implementing the TaskModel protocol ----------------------------------


class Guarded:
    """A TaskModel wrapper that fails on any attribute outside the TaskModel protocol (the
    optional ``plan_many`` is looked up and absent here)."""

    ALLOWED = frozenset(
        (
            "horizon input_dim state_dim context_dim feature_names hypotheses input_low "
            "input_high discrete_inputs rollout features linear_dynamics plan random_inputs"
        ).split()
    )

    def __init__(self, inner: TaskModel) -> None:
        object.__setattr__(self, "_inner", inner)
        object.__setattr__(self, "touched", set())

    def __getattr__(self, name: str):
        if name == "plan_many":
            raise AttributeError(name)
        if name not in Guarded.ALLOWED:
            raise AssertionError(f"generator touched non-protocol attribute {name!r}")
        self.touched.add(name)
        return getattr(self._inner, name)


def make_demo(model: PointMass, rng: np.random.Generator, scale: float = 0.6) -> Demonstration:
    T = model.horizon
    t = np.linspace(0, 1, T)[:, None]
    base = np.hstack([np.sin(3 * t), np.cos(2 * t)]) * scale
    u = np.clip(base + 0.3 * rng.standard_normal((T, 2)), model.input_low, model.input_high)
    ctx = rng.normal(size=2)
    return Demonstration(ctx, u, model.rollout(u[None], ctx)[0])


def l1(U: np.ndarray) -> np.ndarray:
    return np.sum(np.abs(U), axis=(-2, -1))


def change(U: np.ndarray) -> np.ndarray:
    return np.sum(np.diff(U, axis=-2) ** 2, axis=(-2, -1))


# -- contract -------------------------------------------------------------------------------

MODELS = [PointMass(), PointMass(discrete=True), TanhMass()]


@pytest.mark.parametrize("model", MODELS, ids=["linear", "discrete", "nonlinear"])
def test_generate_contract_and_feasibility(model: PointMass) -> None:
    demo = make_demo(model, np.random.default_rng(1))
    out = generate_counterfactuals(demo, model, rng=3, source=4)
    cfg = GeneratorConfig()
    B = cfg.noisy.count + cfg.sparse.count + cfg.consistent.count
    assert isinstance(out, Rollouts) and len(out) == B
    assert out.inputs.shape == (B, model.horizon, 2)
    for col in ("generator", "param_name", "param", "lam", "objective", "source_demo"):
        assert len(out.meta[col]) == B
    assert set(out.meta["generator"]) == {"noisy", "sparse", "consistent"}
    assert np.all(out.meta["source_demo"] == 4)
    assert np.all(np.isnan(out.meta["lam"][out.meta["generator"] == "noisy"]))
    assert np.all(np.isfinite(out.meta["objective"]))
    # every counterfactual is g(U) of its own, feasible inputs
    np.testing.assert_array_equal(out.states, model.rollout(out.inputs, demo.context))
    np.testing.assert_array_equal(out.features, model.features(out.states, demo.context))
    assert np.all(out.inputs >= model.input_low) and np.all(out.inputs <= model.input_high)
    if model.discrete_inputs is not None:
        rows = {tuple(r) for r in model.discrete_inputs}
        assert all(tuple(u) in rows for u in out.inputs.reshape(-1, 2))


def test_kinds_and_order() -> None:
    model = PointMass()
    demo = make_demo(model, np.random.default_rng(2))
    out = generate_counterfactuals(demo, model, 0, kinds=("consistent", "sparse"))
    assert list(out.meta["generator"]) == ["consistent"] * 4 + ["sparse"] * 4
    assert len(generate_counterfactuals(demo, model, 0, kinds="noisy")) == 15
    with pytest.raises(ConfigError, match="kinds"):
        generate_counterfactuals(demo, model, 0, kinds=())
    with pytest.raises(UnknownNameError, match="bogus"):
        generate_counterfactuals(demo, model, 0, kinds=("noisy", "bogus"))


def test_determinism_by_seed() -> None:
    model = PointMass()
    demo = make_demo(model, np.random.default_rng(3))
    a = generate_counterfactuals(demo, model, rng=11)
    b = generate_counterfactuals(demo, model, rng=np.random.default_rng(11))
    c = generate_counterfactuals(demo, model, rng=12)
    np.testing.assert_array_equal(a.inputs, b.inputs)
    assert not np.array_equal(a.inputs, c.inputs)
    with pytest.raises(ConfigError, match="rng"):
        noisy_deformations(demo, model, None)


def test_demo_shape_mismatch() -> None:
    demo = make_demo(PointMass(horizon=5), np.random.default_rng(0))
    with pytest.raises(ShapeError):
        sparse_inputs(demo, PointMass(horizon=6))


# -- the human cannot be reached --------------------------------------------------------------


@pytest.mark.parametrize("base", [PointMass(), TanhMass()], ids=["linear", "nonlinear"])
def test_generators_touch_only_the_task_model_protocol(base: PointMass) -> None:
    demo = make_demo(base, np.random.default_rng(4))
    guarded = Guarded(base)
    out = generate_counterfactuals(demo, guarded, rng=0)
    assert len(out) > 0
    assert "rollout" in guarded.touched
    # the response rows (default) use the robot's planner for its own hypotheses; without
    # them the generators need neither
    assert {"plan", "hypotheses"} <= guarded.touched
    off = Guarded(base)
    cfg = GeneratorConfig.from_dict({"response": {"enabled": False}})
    assert len(generate_counterfactuals(demo, off, rng=0, config=cfg)) > 0
    assert not off.touched & {"plan", "hypotheses"}


def test_generator_modules_import_no_human_code() -> None:
    import choiceset.generators as gen

    external = {
        "numpy",
        "scipy",
        "__future__",
        "collections",
        "dataclasses",
        "typing",
        "math",
        "numbers",
        "itertools",
    }
    internal = {"_errors", "_validation", "_threads", "tasks._protocol"}  # never tasks/_registry
    pkg = pathlib.Path(gen.__file__).parent
    for path in sorted(pkg.glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                mod = node.module or ""
                if node.level == 0:
                    assert mod.split(".")[0] in external, f"{path.name} imports {mod}"
                elif node.level == 2:
                    assert mod in internal, f"{path.name} imports ..{mod}"
                    assert "SimulatedHuman" not in {a.name for a in node.names}, path.name
                else:
                    assert node.level == 1, path.name  # siblings inside generators/
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    assert alias.name.split(".")[0] in external, f"{path.name}: {alias.name}"
            elif isinstance(node, ast.Name):
                assert node.id not in {"importlib", "__import__", "SimulatedHuman"}, path.name
            elif isinstance(node, ast.Attribute):
                assert node.attr not in {"human", "choice_set", "demonstrate", "true_index"}


# -- Eq. 5 against a generic solver ------------------------------------------------------------


def _random_affine(rng: np.random.Generator, T: int = 6, m: int = 2):
    model = PointMass(horizon=T)
    G, c0 = model.linear_dynamics(np.zeros(2))
    G = G + 0.2 * rng.standard_normal(G.shape)  # generic, still injective affine dynamics
    target = G @ rng.normal(size=T * m) + c0 + 0.3 * rng.standard_normal(G.shape[0])
    return G, c0, target


def _reference_sparse(G, c0, target, lam, lo, hi):
    """Eq. 5 as a smooth bound-constrained problem in (p, q), u = p - q, by L-BFGS-B."""
    n = G.shape[1]
    b = target - c0

    def fun(z):
        p, q = z[:n], z[n:]
        r = G @ (p - q) - b
        s = np.sum(p + q)
        g = 2 * G.T @ r
        return r @ r + lam * s * s, np.concatenate([g + 2 * lam * s, -g + 2 * lam * s])

    up = None if not np.isfinite(hi) else hi
    uq = None if not np.isfinite(lo) else -lo
    # L-BFGS-B can stop early on "relative reduction" with a stale memory: restart it from its
    # own answer until the objective stops falling (the problem is convex, so this converges)
    z, best = np.zeros(2 * n), np.inf
    for _ in range(20):
        res = minimize(
            fun,
            z,
            jac=True,
            method="L-BFGS-B",
            bounds=[(0, up)] * n + [(0, uq)] * n,
            options={"ftol": 1e-16, "gtol": 1e-13, "maxiter": 50000, "maxcor": 50},
        )
        if res.fun >= best - 1e-15 * max(1.0, abs(best)):
            break
        z, best = res.x, res.fun
    return min(best, res.fun)


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    log_lam=st.floats(-3, 1),
    bound=st.sampled_from([np.inf, 1.0, 0.4]),
)
def test_solve_sparse_matches_generic_solver(seed: int, log_lam: float, bound: float) -> None:
    rng = np.random.default_rng(seed)
    G, c0, target = _random_affine(rng)
    lam = 10.0**log_lam
    u, obj, gap = solve_sparse(G, c0, target, lam, -bound, bound)
    ref = _reference_sparse(G, c0, target, lam, -bound, bound)
    scale = float(np.sum((target - c0) ** 2))
    assert np.all(np.abs(u) <= bound + 1e-12)
    r = G @ u + c0 - target
    assert obj == pytest.approx(r @ r + lam * np.sum(np.abs(u)) ** 2, rel=1e-12)
    assert 0 <= gap <= 1e-9 * scale
    # the certificate bounds the suboptimality; the generic solver is never better by more
    assert obj <= ref + gap + 1e-10 * scale
    assert obj == pytest.approx(ref, rel=1e-7, abs=1e-9 * scale)


# -- Eq. 6 against a generic solver ------------------------------------------------------------


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    log_lam=st.floats(-3, 2),
    bound=st.sampled_from([np.inf, 1.0, 0.3]),
)
def test_solve_consistent_matches_generic_solver(seed: int, log_lam: float, bound: float) -> None:
    rng = np.random.default_rng(seed)
    G, c0, target = _random_affine(rng)
    lam = 10.0**log_lam
    T, m = 6, 2
    u, obj, resid = solve_consistent(G, c0, target, lam, -bound, bound, input_dim=m)

    def fun(x):
        r = G @ x + c0 - target
        d = np.diff(x.reshape(T, m), axis=0)
        gd = np.zeros((T, m))
        gd[1:] += 2 * d
        gd[:-1] -= 2 * d
        return r @ r + lam * np.sum(d * d), 2 * G.T @ r + lam * gd.ravel()

    bnds = None if not np.isfinite(bound) else [(-bound, bound)] * (T * m)
    res = minimize(
        fun,
        np.zeros(T * m),
        jac=True,
        method="L-BFGS-B",
        bounds=bnds,
        options={"ftol": 1e-16, "gtol": 1e-13, "maxiter": 50000, "maxcor": 50},
    )
    scale = float(np.sum((target - c0) ** 2))
    assert np.all(np.abs(u) <= bound)
    assert obj <= res.fun + 1e-10 * scale
    assert obj == pytest.approx(res.fun, rel=1e-8)
    assert resid <= 1e-8 * max(1.0, scale)


# -- the path / spectral solvers against independent cold solves at T = 40 ---------------------


def test_sparse_path_matches_cold_solves_at_T40() -> None:
    """All effort fractions from one homotopy path vs a cold BVLS solve of Eq. 5 at each lambda."""
    from scipy.optimize import lsq_linear

    from choiceset.generators._sparse import solve_sparse_budgets

    model = PointMass(horizon=40)
    demo = make_demo(model, np.random.default_rng(7))
    G, c0 = model.linear_dynamics(demo.context)
    b = demo.states.reshape(-1) - c0
    n = G.shape[1]
    effort = float(np.sum(np.abs(demo.inputs)))
    fractions = (0.25, 0.5, 0.75, 0.9)
    sols = solve_sparse_budgets(G, c0, demo.states, [(1 - f) * effort for f in fractions], -1, 1)
    scale = float(b @ b)
    for f, (u, lam, gap) in zip(fractions, sols, strict=True):
        assert lam > 0 and 0 <= gap <= 1e-10 * scale
        assert np.sum(np.abs(u)) == pytest.approx((1 - f) * effort, rel=1e-10)
        A = np.vstack([np.hstack([G, -G]), np.full((1, 2 * n), np.sqrt(lam))])
        ref = lsq_linear(A, np.concatenate([b, [0.0]]), bounds=(0, 1), method="bvls", tol=1e-14)
        u_ref = ref.x[:n] - ref.x[n:]

        def obj(v, lam=lam):
            r = G @ v - b
            return r @ r + lam * np.sum(np.abs(v)) ** 2

        assert obj(u) <= obj(u_ref) + gap + 1e-12 * scale
        assert obj(u) == pytest.approx(obj(u_ref), rel=1e-9)
        assert 1 - np.sum(np.abs(u_ref)) / effort == pytest.approx(f, abs=1e-6)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), bound=st.sampled_from([np.inf, 1.0, 0.4]))
def test_sparse_path_matches_iterative_solver(seed: int, bound: float) -> None:
    """The exact path and the iterative (FISTA + secant) solver give the same Eq. 5 solutions."""
    from choiceset.generators._sparse import _solve_sparse_budget_iterative, solve_sparse_budgets

    rng = np.random.default_rng(seed)
    G, c0, target = _random_affine(rng)
    b = target - c0
    u_ls = np.clip(np.linalg.lstsq(G, b, rcond=None)[0], -bound, bound)
    budgets = np.array([0.1, 0.5, 0.9, 1.5]) * float(np.sum(np.abs(u_ls)))
    scale = float(b @ b)
    for s, (u, lam, cert) in zip(
        budgets, solve_sparse_budgets(G, c0, target, budgets, -bound, bound), strict=True
    ):
        v, lam_v, _ = _solve_sparse_budget_iterative(G, c0, target, s, -bound, bound)
        assert np.all(np.abs(u) <= bound) and 0 <= cert <= 1e-9 * scale
        assert np.sum(np.abs(u)) <= s * (1 + 1e-9)
        ru, rv = G @ u - b, G @ v - b
        assert ru @ ru == pytest.approx(rv @ rv, rel=1e-7, abs=1e-9 * scale)
        assert lam == pytest.approx(lam_v, rel=1e-5, abs=1e-9)


def test_consistent_spectral_matches_cold_solves_at_T40() -> None:
    """Change fractions by the one-eigendecomposition solver vs cold bounded least squares."""
    from scipy.optimize import lsq_linear

    from choiceset.generators._consistent import _Consistent, change_operator

    model = PointMass(horizon=40, bound=0.7)
    demo = make_demo(model, np.random.default_rng(8))
    G, c0 = model.linear_dynamics(demo.context)
    b = demo.states.reshape(-1) - c0
    D = change_operator(40, 2)
    prob = _Consistent(G, c0, demo.states, -0.7, 0.7, 2)
    total = change(demo.inputs)
    for f in (0.25, 0.5, 0.75, 0.9):
        u, lam = prob.for_change((1 - f) * total)
        u, resid = prob.certified(u, lam)
        assert resid <= 1e-8 * max(1.0, float(b @ b))
        A = np.vstack([G, np.sqrt(lam) * D])
        rhs = np.concatenate([b, np.zeros(D.shape[0])])
        u_ref = lsq_linear(A, rhs, bounds=(-0.7, 0.7), method="bvls", tol=1e-14).x

        def obj(v, lam=lam):
            r = G @ v - b
            dv = D @ v
            return r @ r + lam * dv @ dv

        assert obj(u) == pytest.approx(obj(u_ref), rel=1e-9)
        assert 1 - float((D @ u_ref) @ (D @ u_ref)) / total == pytest.approx(f, abs=1e-6)


# -- monotone in lambda, fractions achieved ------------------------------------------------------


def test_sparsity_and_consistency_decrease_with_lambda() -> None:
    model = PointMass(horizon=15)
    demo = make_demo(model, np.random.default_rng(5))
    lams = tuple(np.geomspace(1e-3, 1e2, 9))
    sp = sparse_inputs(demo, model, SparseConfig(lambdas=lams))
    co = consistent_inputs(demo, model, ConsistentConfig(lambdas=lams))
    assert np.all(np.diff(l1(sp.inputs)) <= 1e-9)
    assert l1(sp.inputs)[-1] < 0.5 * l1(sp.inputs)[0]
    assert np.all(np.diff(change(co.inputs)) <= 1e-9)
    assert change(co.inputs)[-1] < 0.1 * change(co.inputs)[0]
    assert np.all(sp.meta["certificate"] <= 1e-8 * np.sum(demo.states**2))
    assert list(sp.meta["param_name"]) == ["lambda"] * 9
    np.testing.assert_allclose(sp.meta["lam"], lams)
    # sparser inputs really are sparse: many exact zeros at large lambda
    assert np.count_nonzero(sp.inputs[-1]) < sp.inputs[-1].size


@pytest.mark.parametrize("model", [PointMass(), TanhMass()], ids=["linear", "nonlinear"])
def test_fraction_parameterisation_is_achieved(model: PointMass) -> None:
    demo = make_demo(model, np.random.default_rng(6))
    fr = (0.2, 0.5, 0.8)
    sp = sparse_inputs(demo, model, SparseConfig(effort_fractions=fr, dominated=False))
    co = consistent_inputs(demo, model, ConsistentConfig(change_fractions=fr, mode="global"))
    np.testing.assert_allclose(1 - l1(sp.inputs) / l1(demo.inputs[None]), fr, atol=1e-6)
    np.testing.assert_allclose(1 - change(co.inputs) / change(demo.inputs[None]), fr, atol=1e-6)
    np.testing.assert_allclose(sp.meta["achieved"], fr, atol=1e-6)
    np.testing.assert_allclose(co.meta["achieved"], fr, atol=1e-6)
    assert np.all(np.diff(sp.meta["lam"]) > 0) and np.all(np.diff(co.meta["lam"]) > 0)
    # more removed -> further from the demo
    assert np.all(np.diff(np.sum((sp.states - demo.states) ** 2, (1, 2))) > 0)
    if model.linear_dynamics(demo.context) is not None:
        # the fraction solution is the Eq. 5 / Eq. 6 solution at the reported lambda
        for i, lam in enumerate(sp.meta["lam"]):
            u, _, _ = solve_sparse(
                *model.linear_dynamics(demo.context), demo.states.ravel(), lam, -1.0, 1.0
            )
            np.testing.assert_allclose(u.reshape(-1, 2), sp.inputs[i], atol=1e-6)
        for i, lam in enumerate(co.meta["lam"]):
            u, _, _ = solve_consistent(
                *model.linear_dynamics(demo.context),
                demo.states.ravel(),
                lam,
                -1.0,
                1.0,
                input_dim=2,
            )
            np.testing.assert_allclose(u.reshape(-1, 2), co.inputs[i], atol=1e-8)


def test_nonlinear_lambda_mode_decreases_objective_from_demo() -> None:
    model = TanhMass()
    demo = make_demo(model, np.random.default_rng(7))
    lam = 0.05
    sp = sparse_inputs(demo, model, SparseConfig(lambdas=(lam,)))
    at_demo = lam * l1(demo.inputs[None])[0] ** 2  # the demo reproduces xi exactly
    assert sp.meta["objective"][0] < at_demo
    assert np.isnan(sp.meta["certificate"][0])


# -- noisy deformations ----------------------------------------------------------------------


def test_deformation_basis_is_smooth_symmetric_and_scaled() -> None:
    A = deformation_basis(20)
    assert A.shape == (20, 20)
    np.testing.assert_allclose(A, A.T)
    assert np.sum(A * A) == pytest.approx(20)
    assert np.all(np.linalg.eigvalsh(A) > 0)
    # smoother than white noise: the impulse response has small second differences
    col = A[:, 10] / np.max(np.abs(A[:, 10]))
    assert np.max(np.abs(np.diff(col, 2))) < 0.1


def test_noisy_sizes_follow_fractions() -> None:
    model = PointMass(bound=10.0)  # bounds inactive: the RMS is exactly the fraction
    demo = make_demo(model, np.random.default_rng(8))
    cfg = NoisyConfig(scales=(0.1, 0.3), samples=4, reference="rms", order=3)
    out = noisy_deformations(demo, model, 0, cfg)
    assert len(out) == 8
    rms = np.sqrt(np.mean((out.inputs - demo.inputs) ** 2, axis=(1, 2)))
    np.testing.assert_allclose(rms / np.sqrt(np.mean(demo.inputs**2)), [0.1] * 4 + [0.3] * 4)
    np.testing.assert_allclose(out.meta["achieved"], out.meta["param"])
    assert np.all(out.meta["objective"] > 0)


# -- configuration ---------------------------------------------------------------------------


def test_config_round_trip_json() -> None:
    cfg = GeneratorConfig(sparse=SparseConfig(lambdas=(0.1, 1.0)), noisy=NoisyConfig(samples=2))
    d = json.loads(json.dumps(cfg.to_dict()))
    assert GeneratorConfig.from_dict(d) == cfg
    assert "lambdas" not in GeneratorConfig().to_dict()["sparse"]
    assert GeneratorConfig.from_dict({}) == GeneratorConfig()


@pytest.mark.parametrize(
    ("d", "key"),
    [
        ({"bogus": {}}, "bogus"),
        ({"sparse": {"effort_fraction": [0.5]}}, "sparse.effort_fraction"),
        ({"sparse": {"effort_fractions": [0.5, 1.0]}}, r"sparse.effort_fractions\[1\]"),
        ({"sparse": {"effort_fractions": []}}, "sparse.effort_fractions"),
        ({"consistent": {"change_fractions": "0.5"}}, "consistent.change_fractions"),
        ({"consistent": {"lambdas": [-1.0]}}, r"consistent.lambdas\[0\]"),
        ({"noisy": {"samples": 2.5}}, "noisy.samples"),
        ({"noisy": {"samples": True}}, "noisy.samples"),
        ({"noisy": {"scales": [float("nan")]}}, r"noisy.scales\[0\]"),
        ({"noisy": {"reference": "loud"}}, "noisy.reference"),
        ({"consistent": {"mode": "smooth"}}, "consistent.mode"),
        ({"sparse": {"dominated": 1}}, "sparse.dominated"),
        ({"noisy": []}, "noisy"),
        ({"sparse": {"tol": 0}}, "sparse.tol"),
        ({"mirror": {"of": ["noisy"]}}, "mirror.of"),
        ({"mirror": {"of": "sparse"}}, "mirror.of"),
        ({"mirror": {"step": 0}}, "mirror.step"),
        ({"mirror": {"keep_noise": 1}}, "mirror.keep_noise"),
        ({"mirror": {"gains": [1.0]}}, r"mirror.gains\[0\]"),
        ({"mirror": {"bogus": 1}}, "mirror.bogus"),
    ],
)
def test_config_errors_name_the_key(d: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=key):
        GeneratorConfig.from_dict(d)


def test_solver_argument_errors() -> None:
    G, c0 = PointMass(horizon=3).linear_dynamics(np.zeros(2))
    x = np.ones(8)
    with pytest.raises(ConfigError, match="lam"):
        solve_sparse(G, c0, x, 0.0)
    with pytest.raises(ConfigError, match="zero input"):
        solve_sparse(G, c0, x, 1.0, 0.5, 1.0)
    with pytest.raises(ShapeError):
        solve_consistent(G, c0, np.ones(7), 1.0, input_dim=2)
    with pytest.raises(ConfigError, match="config"):
        sparse_inputs(
            make_demo(PointMass(horizon=3), np.random.default_rng(0)),
            PointMass(horizon=3),
            NoisyConfig(),
        )


def test_on_the_registered_lavaworld_task() -> None:
    """The built-in task (Engineer D's model) through the guard: affine, certified, feasible."""
    from choiceset.tasks import make

    try:
        task = make("lavaworld-v0")
    except Exception as exc:  # pragma: no cover - task not available in this checkout
        pytest.skip(f"lavaworld-v0 not available: {exc}")
    model = task.model
    rng = np.random.default_rng(0)
    ctx = task.sample_contexts(1, rng)[0]
    u = task.human.demonstrate(ctx, 5.0, rng)  # the harness makes the demo, not the generator
    demo = Demonstration(ctx, u, model.rollout(u[None], ctx)[0])
    # the paper's Eq. 5 / 6 solutions (keep_noise off): fractions achieved, certified
    off = ResponseConfig(enabled=False)
    paper = GeneratorConfig(mirror=MirrorConfig(keep_noise=False), response=off)
    out = generate_counterfactuals(demo, Guarded(model), rng=1, config=paper)
    np.testing.assert_array_equal(out.states, model.rollout(out.inputs, ctx))
    assert np.all(out.inputs >= model.input_low) and np.all(out.inputs <= model.input_high)
    gen = out.meta["generator"]
    np.testing.assert_allclose(
        out.meta["achieved"][gen != "noisy"], [0.25, 0.5, 0.75, 0.9] * 2, atol=1e-6
    )
    scale = float(np.sum(demo.states**2))
    assert np.all(out.meta["certificate"][gen == "sparse"] <= 1e-8 * scale)
    # the default keeps the demo's execution noise: the change from the demo is smooth (its
    # response rows, on by default, are compared on their own elsewhere)
    dflt = generate_counterfactuals(
        demo, Guarded(model), rng=1, config=GeneratorConfig(response=off)
    )
    assert len(dflt) == len(out)
    assert np.all(dflt.inputs >= model.input_low) and np.all(dflt.inputs <= model.input_high)
    simple = dflt.meta["generator"] != "noisy"
    kept = np.mean([input_noise_level(c) for c in dflt.inputs[simple] - demo.inputs[None]])
    removed = np.mean([input_noise_level(c) for c in out.inputs[simple] - demo.inputs[None]])
    assert kept < 0.5 * removed  # the Eq. 5 / 6 solutions take much of the tremor out


# -- "similar or simpler than what this person did": causal, dominated, noisier ---------------


@pytest.mark.parametrize("model", [PointMass(), TanhMass()], ids=["linear", "nonlinear"])
def test_default_sparse_never_exceeds_the_demo_input(model: PointMass) -> None:
    """Dominated Eq. 5: every input between 0 and the demo's, same step, same axis."""
    demo = make_demo(model, np.random.default_rng(16))
    fr = (0.2, 0.5, 0.8)
    sp = sparse_inputs(demo, model, SparseConfig(effort_fractions=fr))
    u = demo.inputs[None]
    tol = 1e-9
    assert np.all(sp.inputs >= np.minimum(0, u) - tol)
    assert np.all(sp.inputs <= np.maximum(0, u) + tol)
    np.testing.assert_allclose(sp.meta["achieved"], fr, atol=1e-6)
    if model.linear_dynamics(demo.context) is not None:
        # it is the Eq. 5 optimum over the dominated box (the solver's own certificate)
        G, c0 = model.linear_dynamics(demo.context)
        lo, hi = np.minimum(0, u[0]).ravel(), np.maximum(0, u[0]).ravel()
        for i, lam in enumerate(sp.meta["lam"]):
            ref, _, _ = solve_sparse(G, c0, demo.states.ravel(), lam, lo, hi)
            np.testing.assert_allclose(sp.inputs[i].ravel(), ref, atol=1e-6)


def test_causal_consistent_is_the_stepwise_eq6_solution() -> None:
    """Each step minimises ||u - u_t||^2 + lam ||u - u'_{t-1}||^2 given the past only."""
    model = PointMass(horizon=12)
    demo = make_demo(model, np.random.default_rng(17))
    lams = (0.3, 2.0)
    co = consistent_inputs(demo, model, ConsistentConfig(lambdas=lams))
    for i, lam in enumerate(lams):
        ref = np.empty_like(demo.inputs)
        ref[0] = demo.inputs[0]
        for t in range(1, demo.inputs.shape[0]):  # the reference loops over steps on purpose
            ref[t] = (demo.inputs[t] + lam * ref[t - 1]) / (1 + lam)
        np.testing.assert_allclose(co.inputs[i], ref, atol=1e-12)
    # causal: changing the demo's future never changes the counterfactual's past
    later = demo.inputs.copy()
    later[7:] += 0.3
    from choiceset.generators import causal_filter_matrix

    L = causal_filter_matrix(12, 0.7)
    np.testing.assert_array_equal((L @ later)[:7], (L @ demo.inputs)[:7])


def test_causal_consistent_fractions_are_achieved_and_monotone() -> None:
    model = PointMass(horizon=20)
    demo = make_demo(model, np.random.default_rng(18))
    fr = (0.25, 0.5, 0.75, 0.9)
    co = consistent_inputs(demo, model, ConsistentConfig(change_fractions=fr))
    np.testing.assert_allclose(1 - change(co.inputs) / change(demo.inputs[None]), fr, atol=1e-9)
    assert np.all(np.diff(co.meta["lam"]) > 0)
    assert np.all(co.meta["certificate"] < 1e-9)


def test_noise_level_estimate_recovers_white_noise_on_a_smooth_signal() -> None:
    """sigma_hat of smooth intent + white noise: within sampling error of the true sigma."""
    from choiceset.generators import input_noise_level

    rng = np.random.default_rng(19)
    T, sigma, reps = 400, 0.01, 200
    t = np.linspace(0, 1, T)[:, None]
    smooth = np.hstack([np.sin(3 * t), 0.5 * t**2])
    est = np.array(
        [input_noise_level(smooth + sigma * rng.standard_normal((T, 2))) for _ in range(reps)]
    )
    # MAD efficiency is ~37 %: sd of one estimate ~ sigma / sqrt(0.37 * n_eff), n_eff ~ T m / 3
    se = sigma / np.sqrt(0.37 * T * 2 / 3) / np.sqrt(reps)
    assert abs(est.mean() - sigma) < 5 * se + 0.02 * sigma
    assert input_noise_level(smooth) < 1e-3 * sigma * 10


def test_default_noisy_deformations_are_white_and_sized_by_the_noise_level() -> None:
    from choiceset.generators import input_noise_level

    model = PointMass(bound=100.0)  # bounds inactive
    demo = make_demo(model, np.random.default_rng(20))
    out = noisy_deformations(demo, model, 0)
    cfg = NoisyConfig()
    assert len(out) == cfg.count
    ref = max(input_noise_level(demo.inputs), cfg.noise_floor * np.sqrt(np.mean(demo.inputs**2)))
    rms = np.sqrt(np.mean((out.inputs - demo.inputs) ** 2, axis=(1, 2)))
    np.testing.assert_allclose(rms / ref, np.repeat(cfg.scales, cfg.samples))
    assert set(out.meta["param_name"]) == {"scale_noise"}


def test_gauss_newton_many_equals_one_at_a_time():
    """Lockstep Gauss-Newton takes each problem's own iterations: the same answers as solving
    the problems one by one (bit for bit), with shared rollouts."""
    import choiceset.generators._common as C
    from choiceset.generators._sparse import solve_sparse_budget

    model = TanhMass()
    rng = np.random.default_rng(5)
    ctx = np.zeros(model.context_dim)
    u = rng.uniform(-1.5, 1.5, size=(model.horizon, model.input_dim))
    target = model.rollout(u[None], ctx)[0].reshape(-1)
    u_flat = u.reshape(-1)
    low, high = np.minimum(0.0, u_flat), np.maximum(0.0, u_flat)
    effort = float(np.abs(u_flat).sum())

    def problem(frac):
        budget = frac * effort

        def sub(J, c0, tg, x):
            return solve_sparse_budget(J, c0, tg, budget, low, high, tol=1e-10, max_iter=500)[0]

        def merit(X, U):
            return np.sum((X - target) ** 2, 1)

        return frac * u_flat, sub, merit

    probs = [problem(f) for f in (0.2, 0.5, 0.8)]
    one = [C.gauss_newton(model, ctx, target, u0, s, m, 15, 1e-6) for u0, s, m in probs]
    U, cur = C.gauss_newton_many(
        model,
        ctx,
        target,
        np.stack([p[0] for p in probs]),
        [p[1] for p in probs],
        [p[2] for p in probs],
        15,
        1e-6,
    )
    for i, (u_i, c_i) in enumerate(one):
        np.testing.assert_array_equal(U[i], u_i)
        assert cur[i] == c_i


# -- two-sided counterfactuals (mirror section) ---------------------------------------------

# the mirror designs as measured: without the envelope (which caps what the mirrors add)
TWO_SIDED = GeneratorConfig(
    mirror=MirrorConfig(of=("sparse", "consistent")), envelope=EnvelopeConfig(enabled=False)
)
SCALED = GeneratorConfig(
    mirror=MirrorConfig(gains=(0.5, 1.5)), envelope=EnvelopeConfig(enabled=False)
)


def _affine_optimum_task() -> tuple[PointMass, Demonstration, np.ndarray, int]:
    """An affine task with a known optimum: reward w x_final - effort, w in (0.5, 1, 1.5); the
    demonstration is the optimum for w = 1 (u = (w / 2, 0) at every step)."""
    hyps = np.array([[w, 0.0, -1.0] for w in (0.5, 1.0, 1.5)])
    model = PointMass(horizon=10, bound=1.0, hypotheses=hyps)
    u = np.tile([0.5, 0.0], (10, 1))
    ctx = np.zeros(2)
    return model, Demonstration(ctx, u, model.rollout(u[None], ctx)[0]), hyps, 1


@pytest.mark.parametrize("cfg", [TWO_SIDED, SCALED], ids=["mirror", "scaled"])
def test_two_sided_alternatives_beat_the_demo_above_and_below_the_truth(cfg) -> None:
    model, demo, hyps, true = _affine_optimum_task()
    out = generate_counterfactuals(demo, model, 0, cfg, kinds=("sparse", "consistent"))
    r_demo = model.features(demo.states[None], demo.context)[0] @ hyps.T
    beats = out.features @ hyps.T > r_demo[None] + 1e-9  # (n, H)
    assert not beats[:, true].any()  # the demo is the optimum of the true reward
    assert beats[:, :true].any() and beats[:, true + 1 :].any()  # evidence on both sides
    # the paper's one-sided sets only ever beat the demo under the lower weight
    one = generate_counterfactuals(demo, model, 0, kinds=("sparse", "consistent"))
    assert not (one.features @ hyps.T > r_demo[None] + 1e-9)[:, true + 1 :].any()


@pytest.mark.parametrize("model", MODELS, ids=["linear", "discrete", "nonlinear"])
def test_mirrors_are_feasible_deterministic_and_reflect_the_change(model: PointMass) -> None:
    demo = make_demo(model, np.random.default_rng(21))
    a = generate_counterfactuals(demo, model, 5, TWO_SIDED)
    b = generate_counterfactuals(demo, model, 5, TWO_SIDED)
    np.testing.assert_array_equal(a.inputs, b.inputs)
    np.testing.assert_array_equal(a.states, model.rollout(a.inputs, demo.context))
    assert np.all(a.inputs >= model.input_low) and np.all(a.inputs <= model.input_high)
    if model.discrete_inputs is not None:
        rows = {tuple(r) for r in model.discrete_inputs}
        assert all(tuple(u) in rows for u in a.inputs.reshape(-1, 2))
    names = a.meta["param_name"]
    mir = np.array([str(n).startswith("mirror_") for n in names])
    assert mir.any() and len(a) <= TWO_SIDED.count("noisy") + 2 * 4 + 2 * 4
    u = demo.inputs
    assert not np.any(np.all(a.inputs[mir] == u[None], axis=(1, 2)))  # no copy of the demo
    if model.discrete_inputs is None:
        for kind in ("sparse", "consistent"):
            base = a.inputs[(a.meta["generator"] == kind) & ~mir]
            ref = np.clip(u[None] + (u[None] - base), model.input_low, model.input_high)
            np.testing.assert_allclose(a.inputs[(a.meta["generator"] == kind) & mir], ref)


def test_mirror_discrete_reflects_timing_in_time() -> None:
    u = np.array([[0.0], [0.0], [0.0], [1.0], [1.0], [1.0], [0.0], [0.0]])
    late = u.copy()
    late[3:5] = 0.0  # the switch at 3 made 2 steps later
    np.testing.assert_array_equal(
        mirror_discrete(u, late)[:, 0], [0, 1, 1, 1, 1, 1, 0, 0]
    )  # ... and 2 steps earlier
    early = u.copy()
    early[5] = 0.0  # let go one step early
    np.testing.assert_array_equal(mirror_discrete(u, early)[:, 0], [0, 0, 0, 1, 1, 1, 1, 0])


def test_smooth_change_removes_white_noise_only() -> None:
    rng = np.random.default_rng(22)
    T, sigma = 200, 0.01
    t = np.linspace(0, 1, T)[:, None]
    smooth = np.hstack([np.sin(3 * t), t**2])
    r = smooth + sigma * rng.standard_normal((T, 2))
    S = smooth_change(r[None])[0]
    removed = np.sqrt(np.mean((r - S) ** 2))
    assert removed == pytest.approx(input_noise_level(r), rel=1e-6)
    assert np.sqrt(np.mean((S - smooth) ** 2)) < 0.5 * sigma
    np.testing.assert_array_equal(smooth_change(np.zeros((1, T, 2))), np.zeros((1, T, 2)))
    # the same intent at twice the control rate: the same split (no step count involved)
    T2 = 2 * T
    t2 = np.linspace(0, 1, T2)[:, None]
    r2 = np.hstack([np.sin(3 * t2), t2**2]) + sigma * rng.standard_normal((T2, 2))
    S2 = smooth_change(r2[None])[0]
    assert np.sqrt(np.mean((S2 - np.hstack([np.sin(3 * t2), t2**2])) ** 2)) < 0.5 * sigma


def test_mirror_config_round_trip_and_defaults() -> None:
    m = MirrorConfig()
    assert m.of == () and m.keep_noise is True and m.gains == ()
    cfg = GeneratorConfig(mirror=MirrorConfig(of=["consistent", "sparse"], gains=[0.5]))
    assert cfg.mirror.of == ("sparse", "consistent")
    assert GeneratorConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert cfg.count("sparse") == 8 and cfg.count("scaled") == 1
    assert GeneratorConfig().count("sparse") == 4


def test_two_sided_generators_touch_only_the_task_model_protocol() -> None:
    base = PointMass()
    demo = make_demo(base, np.random.default_rng(23))
    guarded = Guarded(base)
    cfg = GeneratorConfig(
        mirror=MirrorConfig(of=("sparse", "consistent"), gains=(0.5, 1.5)),
        response=ResponseConfig(enabled=False),
    )
    assert len(generate_counterfactuals(demo, guarded, 0, cfg)) > 0
    assert not guarded.touched & {"plan", "hypotheses"}


@pytest.mark.parametrize("lam", [0.0, 1e-12, 0.7, 7.5, 1e9, np.inf])
def test_causal_filter_matrix_is_its_closed_form(lam: float) -> None:
    """``L[t, s] = a (1 - a)^(t - s)`` for 1 <= s <= t, ``L[t, 0] = (1 - a)^t``, 0 above the
    diagonal (a = 1 / (1 + lam)), element by element as the powers of each lag."""
    from choiceset.generators import causal_filter_matrix

    T = 30
    a = 1.0 / (1.0 + lam)
    L = causal_filter_matrix(T, lam)
    for t in range(T):
        assert L[t, 0] == (1.0 - a) ** t
        for s in range(1, T):
            assert L[t, s] == (a * (1.0 - a) ** (t - s) if s <= t else 0.0)
