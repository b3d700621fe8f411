"""The built-in learners' choice sets Xi_R (Algorithm 1 and the baselines), one set per demo
(private).

Each built-in learner is one per-demonstration *alternatives function*
(``request -> Alternatives``, see :mod:`._alternatives`): :func:`ours_fn`, :func:`noise_fn`,
:func:`birl_fn`, :func:`birl_optima_fn`, :func:`ideal_fn`. :func:`build_from` turns any such
function into a builder: a ragged :class:`~choiceset.ChoiceSets` with one set per demonstration
(in demonstration order, ``demo_set == arange(N)``) whose **first row is the demonstration
itself**, followed by that learner's alternatives, plus a :class:`ChoiceSetInfo` with the size
of every set and how many rows of each kind it holds.
:func:`~choiceset.learners.run_repetition` calls the same functions, with caching.

The robot-side builders (Ours, Noise, BIRL, BIRL-optima) take ``(demos, model, rng, config)``
only: they cannot reach the simulated human. :func:`build_ideal` is the single exception and
takes the human explicitly.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import hashlib
from collections.abc import Iterator, Mapping, MutableMapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._choicesets import ChoiceSets
from .._errors import ConfigError, EmptyError, ShapeError
from .._parallel import current_demo_jobs, run_parts
from .._threads import single_blas_thread
from .._validation import as_rng
from ..tasks._protocol import (
    Demonstration,
    Rollouts,
    SimulatedHuman,
    TaskModel,
    robot_model,
    rollouts,
)
from ._alternatives import (
    SCOPES,
    Alternatives,
    AlternativesFn,
    AlternativesRequest,
    _Clock,
    call_alternatives,
)
from ._config import NOISE_DEFORMATIONS, OURS_KINDS, LearnerConfig


@dataclass(frozen=True)
class ChoiceSetInfo:
    """What a builder put in each demonstration's set.

    Attributes:
        method: learner name.
        sizes: ``(N,)`` int64, number of rows of each demo's set (the demonstration included).
        counts: kind -> ``(N,)`` int64 rows of that kind per set; kinds are ``"demo"`` plus the
            generator names (``"noisy"``, ``"sparse"``, ``"consistent"``), ``"optimum"``
            (planner optima), ``"random"`` (random feasible trajectories) or ``"human"`` (Xi_H).
            The counts of a set add up to its size.
        row_kinds: per set, ``(size,)`` the kind of each row in row order (``"demo"`` first);
            empty when the builder did not record it. For diagnostics that split a set by kind.
    """

    method: str
    sizes: np.ndarray
    counts: dict[str, np.ndarray] = field(default_factory=dict)
    row_kinds: tuple[np.ndarray, ...] = ()

    def __post_init__(self) -> None:
        sizes = np.asarray(self.sizes, dtype=np.int64)
        if sizes.ndim != 1 or sizes.size == 0 or np.any(sizes < 1):
            raise ShapeError("ChoiceSetInfo.sizes must be a non-empty (N,) array of sizes >= 1")
        counts = {}
        for kind, c in self.counts.items():
            c = np.asarray(c, dtype=np.int64)
            if c.shape != sizes.shape:
                raise ShapeError(f"ChoiceSetInfo.counts[{kind!r}] must have shape {sizes.shape}")
            c.setflags(write=False)
            counts[kind] = c
        if counts and not np.array_equal(sum(counts.values()), sizes):
            raise ShapeError("ChoiceSetInfo.counts must add up to sizes")
        rows = tuple(np.asarray(r, dtype=str) for r in self.row_kinds)
        if rows and (
            len(rows) != sizes.size
            or any(r.shape != (int(n),) for r, n in zip(rows, sizes, strict=True))
        ):
            raise ShapeError("ChoiceSetInfo.row_kinds must give one kind per row of every set")
        for r in rows:
            r.setflags(write=False)
        sizes.setflags(write=False)
        object.__setattr__(self, "sizes", sizes)
        object.__setattr__(self, "counts", counts)
        object.__setattr__(self, "row_kinds", rows)

    @property
    def mean_size(self) -> float:
        return float(self.sizes.mean())

    @property
    def min_size(self) -> int:
        return int(self.sizes.min())

    @property
    def max_size(self) -> int:
        return int(self.sizes.max())


# -- helpers -----------------------------------------------------------------------------------


def _check_demos(demos: Sequence[Demonstration]) -> list[Demonstration]:
    demos = list(demos)
    if not demos:
        raise EmptyError("no demonstrations given to the learner")
    for i, d in enumerate(demos):
        if not isinstance(d, Demonstration):
            raise ShapeError(f"demonstration {i} must be a Demonstration, got {type(d).__name__}")
    return demos


def demo_features(demos: Sequence[Demonstration], model: TaskModel) -> np.ndarray:
    """``(N, k)`` features Phi of each demonstration, from its recorded states and context."""
    rows = [model.features(d.states[None], d.context)[0] for d in _check_demos(demos)]
    return np.asarray(rows, dtype=np.float64)


def child_generators(rng: Any, n: int) -> list[np.random.Generator]:
    """``n`` independent child generators of ``rng`` (an int seed, SeedSequence or Generator)."""
    return list(as_rng(rng).spawn(n))


def assemble(
    method: str,
    demo_feats: np.ndarray,
    alternatives: Sequence[np.ndarray],
    kinds: Sequence[Mapping[str, int]],
) -> tuple[ChoiceSets, ChoiceSetInfo]:
    """One set per demo: the demo's feature row first, then its ``(n_i, k)`` alternatives.

    ``kinds[i]`` maps kind -> number of rows of ``alternatives[i]`` of that kind.
    """
    n = demo_feats.shape[0]
    if len(alternatives) != n or len(kinds) != n:
        raise ShapeError(f"{method}: need one block of alternatives per demonstration")
    sets = [
        np.vstack(
            [demo_feats[i : i + 1], np.asarray(alternatives[i]).reshape(-1, demo_feats.shape[1])]
        )
        for i in range(n)
    ]
    cs = ChoiceSets.per_demo(sets)
    all_kinds = sorted({k for d in kinds for k in d})
    counts = {"demo": np.ones(n, dtype=np.int64)}
    for k in all_kinds:
        counts[k] = np.array([d.get(k, 0) for d in kinds], dtype=np.int64)
    # the rows of a block are grouped by kind in its counts' order (Alternatives)
    row_kinds = tuple(
        np.asarray(["demo"] + [k for k, c in d.items() for _ in range(int(c))], dtype=str)
        for d in kinds
    )
    return cs, ChoiceSetInfo(method, cs.sizes, counts, row_kinds)


def without_first_match(rows: np.ndarray, row: np.ndarray) -> np.ndarray:
    """``rows`` without the first row bit-equal to ``row`` (the demo, its set's first row)."""
    match = np.flatnonzero(np.all(rows == row, axis=1))
    return np.delete(rows, match[:1], axis=0) if match.size else rows


# -- per-demonstration / per-context pieces ----------------------------------------------------


def resolve_generator_config(config: LearnerConfig) -> Any:
    """The :class:`~choiceset.generators.GeneratorConfig` of a learner config."""
    from ..generators import GeneratorConfig

    g = config.generators
    if g is None:
        return GeneratorConfig()
    if isinstance(g, GeneratorConfig):
        return g
    return GeneratorConfig.from_dict(dict(g))


def resolve_noise_deformations(config: LearnerConfig) -> Any:
    """The :class:`~choiceset.generators.NoisyConfig` of the Noise learner."""
    from ..generators import NoisyConfig

    nd = config.noise_deformations
    if nd is None:
        return NoisyConfig.from_dict(NOISE_DEFORMATIONS)
    if isinstance(nd, NoisyConfig):
        return nd
    return NoisyConfig.from_dict(dict(nd))


def ours_alternatives(
    demo: Demonstration, model: TaskModel, rng: Any, config: LearnerConfig, source: int = 0
) -> Rollouts:
    """Algorithm 1's counterfactuals of one demonstration: ``config.ours_kinds`` (by default
    noisy, sparse and consistent)."""
    from ..generators import generate_counterfactuals

    gen = resolve_generator_config(config)
    kinds = config.ours_kinds
    return generate_counterfactuals(demo, model, as_rng(rng), gen, kinds=kinds, source=source)


def noise_alternatives(
    demo: Demonstration,
    model: TaskModel,
    rng: Any,
    config: LearnerConfig,
    size: int,
    source: int = 0,
) -> Rollouts:
    """Exactly ``size`` noisy deformations of one demonstration (the Noise / D-REX-like set).

    Whole batches of the Noise learner's deformations (``config.noise_deformations``, see
    :func:`resolve_noise_deformations`) (every deformation size) are
    drawn from independent child streams of ``rng`` until at least ``size`` are collected; if
    that overshoots, ``size`` of them are kept uniformly at random (so no deformation size is
    favoured).
    """
    from ..generators import (
        EnvelopeConfig,
        GeneratorConfig,
        ResponseConfig,
        generate_counterfactuals,
    )

    # the noisy deformations only: never Ours' response rows nor its envelope
    gen = GeneratorConfig(
        noisy=resolve_noise_deformations(config),
        response=ResponseConfig(enabled=False),
        envelope=EnvelopeConfig(enabled=False),
    )
    rng = as_rng(rng)
    n_batches = -(-int(size) // max(1, gen.noisy.count))
    batches = []
    for child in rng.spawn(n_batches):
        r = generate_counterfactuals(demo, model, child, gen, kinds=("noisy",), source=source)
        if len(r) == 0:
            raise EmptyError("the noisy generator returned no trajectories; cannot build Noise")
        batches.append(r)
    out = _concat_rollouts(batches)
    if len(out) > size:
        keep = np.sort(rng.choice(len(out), size=int(size), replace=False))
        out = _take(out, keep)
    return out


def _take(r: Rollouts, idx: np.ndarray) -> Rollouts:
    meta = {k: [v[i] for i in idx] for k, v in r.meta.items()}
    return Rollouts(r.context, r.inputs[idx], r.states[idx], r.features[idx], meta)


def _concat_rollouts(batches: Sequence[Rollouts]) -> Rollouts:
    if len(batches) == 1:
        return batches[0]
    sl = slice(None)
    meta: dict[str, Any] = {}
    keys = set.intersection(*(set(b.meta) for b in batches)) if batches else set()
    for k in sorted(keys):
        col: list[Any] = []
        for b in batches:
            col.extend(list(b.meta[k]))
        meta[k] = col[sl]
    return Rollouts(
        batches[0].context,
        np.concatenate([b.inputs for b in batches])[sl],
        np.concatenate([b.states for b in batches])[sl],
        np.concatenate([b.features for b in batches])[sl],
        meta,
    )


@single_blas_thread
def planner_optima(model: TaskModel, context: np.ndarray) -> Rollouts:
    """The planner's best trajectory for each of the H hypotheses of ``model.hypotheses``, planned
    and rolled out with the robot's own capability (:func:`~choiceset.tasks.robot_model`); one
    ``plan_many(weights (H, k), context) -> (H, T, m)`` call when the model offers that
    optional batched planner, else H ``plan`` calls."""
    model = robot_model(model)
    hyps = np.asarray(model.hypotheses, dtype=np.float64)
    many = getattr(model, "plan_many", None)  # optional: H plans searched together
    if callable(many):
        u = np.asarray(many(hyps, context), dtype=np.float64)
        want = (hyps.shape[0], int(model.horizon), int(model.input_dim))
        if u.shape != want:
            raise ShapeError(f"plan_many must return {want} plans, got shape {u.shape}")
    else:
        u = np.stack([np.asarray(model.plan(w, context), dtype=np.float64) for w in hyps])
    return rollouts(model, u, context, generator=["optimum"] * hyps.shape[0])


def random_feasible(model: TaskModel, context: np.ndarray, n: int, rng: Any) -> Rollouts:
    """``n`` broad feasible trajectories in ``context`` (``random_inputs`` of the robot's own
    capability, :func:`~choiceset.tasks.robot_model`: BIRL's "any feasible trajectory")."""
    model = robot_model(model)
    u = model.random_inputs(int(n), context, as_rng(rng))
    return rollouts(model, u, context, generator=["random"] * int(n))


def human_choice_set(
    human: SimulatedHuman, model: TaskModel, context: np.ndarray, rng: Any
) -> Rollouts:
    """The simulated human's true choice set Xi_H in ``context``, features computed once."""
    u = human.choice_set(context, as_rng(rng))
    return rollouts(model, u, context, generator=["human"] * int(np.shape(u)[0]))


def ours_count(config: LearnerConfig) -> int:
    """Counterfactuals of full Algorithm 1 per demonstration: the sum of the three generators'
    counts (independent of the ``ours_kinds`` ablation, so Noise's default size is too)."""
    gen = resolve_generator_config(config)
    return int(sum(gen.count(kind) for kind in (*OURS_KINDS, "scaled")))


def noise_size_for(config: LearnerConfig) -> int:
    """Noise's number of deformations per demo: ``noise_size``, else :func:`ours_count`."""
    if config.noise_size is not None:
        return config.noise_size
    return ours_count(config)


# -- the built-in learners' alternatives functions ---------------------------------------------


def ours_fn(req: AlternativesRequest) -> Alternatives:
    """Ours (Algorithm 1): the demonstration's noisy, sparse and consistent counterfactuals."""
    assert req.demo is not None  # registered with scope "demo"
    r = ours_alternatives(req.demo, req.model, req.rng, req.config, source=req.index)
    return Alternatives.from_rollouts(r)


def noise_fn(req: AlternativesRequest) -> Alternatives:
    """Noise (D-REX-like, no ranking): noisy deformations of the demonstration only."""
    assert req.demo is not None  # registered with scope "demo"
    size = noise_size_for(req.config)
    r = noise_alternatives(req.demo, req.model, req.rng, req.config, size, source=req.index)
    return Alternatives(r.features, {"noisy": len(r)})


def shared_optima(req: AlternativesRequest) -> np.ndarray:
    """``(H, k)`` features of the planner optima in the request's context, timed as ``"plan"``
    and computed once per context for every learner that asks (BIRL, BIRL-optima)."""
    with req.timed("plan"):
        return req.shared("planner_optima", lambda: planner_optima(req.model, req.context).features)


def birl_fn(req: AlternativesRequest) -> Alternatives:
    """BIRL: "the human can produce any feasible trajectory" (scope: context).

    The planner's optimum for every hypothesis (so Xi_R contains the best the robot can do) and
    ``birl_size`` random feasible trajectories; ``birl_size=None`` means |Xi_H| when the caller
    knows it (``run_repetition``), else ``birl_fallback_size``.
    """
    opt = shared_optima(req)
    cfg = req.config
    if cfg.birl_size is not None:
        n = cfg.birl_size
    elif req.human_set_size is not None:
        n = int(req.human_set_size)
    else:
        n = cfg.birl_fallback_size
    rnd = random_feasible(req.model, req.context, n, req.rng)
    return Alternatives(np.vstack([opt, rnd.features]), {"optimum": len(opt), "random": len(rnd)})


def birl_optima_fn(req: AlternativesRequest) -> Alternatives:
    """BIRL-optima (classic variant): the H planner optima only (scope: context; no rng)."""
    opt = shared_optima(req)
    return Alternatives(opt, {"optimum": len(opt)})


def ideal_fn(req: AlternativesRequest) -> Alternatives:
    """Ideal (hypothetical gold standard): Xi_H in the demo's context, the demo taken out (it is
    its set's first row). A demo not bit-exactly in Xi_H leaves Xi_H whole (needs_human)."""
    assert req.demo_features is not None  # registered with scope "demo"
    rows = without_first_match(req.human_choice_set().features, req.demo_features)
    return Alternatives(rows, {"human": rows.shape[0]})


# -- alternatives kept between calls -----------------------------------------------------------

#: The memo :func:`build_from` reads and fills (``None``: every call computes its sets).
_MEMO: contextvars.ContextVar[MutableMapping[str, Alternatives] | None] = contextvars.ContextVar(
    "choiceset_alternatives_memo", default=None
)


@contextlib.contextmanager
def alternatives_memo(memo: MutableMapping[str, Alternatives]) -> Iterator[None]:
    """Within the block, :func:`build_from` keeps every demonstration's alternatives in
    ``memo`` and takes them from it when asked again for the same demonstration.

    What one demonstration's alternatives depend on is its key: the learner, the
    demonstration's index, its context, inputs and states (the context alone for a
    ``scope="context"`` learner) and its random stream (the seed sequence of child ``i`` of
    the caller's ``rng``, which does not depend on how many demonstrations follow). So a
    caller that learns from the first demonstrations as they come (e.g. the study server,
    between a participant's demonstrations) and again from all of them at the end gets the
    same numbers as one call at the end, and the last call computes only the new
    demonstration's set. A memo is for one model and one :class:`LearnerConfig` (they are
    not part of the key); learners given the simulated human never use it.
    """
    token = _MEMO.set(memo)
    try:
        yield
    finally:
        _MEMO.reset(token)


def _memo_key(name: str, scope: str, index: int, demo: Demonstration, g: Any) -> str | None:
    """The memo key of one request (``None``: its stream cannot be named, so no memo)."""
    seq = getattr(getattr(g, "bit_generator", None), "seed_seq", None)
    if not isinstance(seq, np.random.SeedSequence):
        return None
    h = hashlib.sha256()
    h.update(repr((name, scope, int(index), seq.entropy, seq.spawn_key, seq.pool_size)).encode())
    parts = [demo.context] if scope == "context" else [demo.context, demo.inputs, demo.states]
    for a in parts:
        a = np.ascontiguousarray(a, dtype=np.float64)
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


# -- the builders ------------------------------------------------------------------------------


def build_from(
    name: str,
    fn: AlternativesFn,
    demos: Sequence[Demonstration],
    model: TaskModel,
    rng: Any,
    config: LearnerConfig,
    *,
    scope: str = "demo",
    human: SimulatedHuman | None = None,
) -> tuple[ChoiceSets, ChoiceSetInfo]:
    """One set per demonstration from a learner's alternatives function.

    Demonstration ``i`` gets child ``i`` of ``rng`` (``rng.spawn(N)``) as its request's ``rng``
    and ``index=i``; for ``scope="context"`` the function is not shown the demonstration. With
    ``human`` given, ``request.human_choice_set()`` draws Xi_H in the demo's context from the same
    child stream.
    """
    if scope not in SCOPES:
        raise ConfigError(f"learner {name!r}: scope must be one of {SCOPES}, got {scope!r}")
    demos = _check_demos(demos)
    feats = demo_features(demos, model)
    k = feats.shape[1]
    clock = _Clock()
    shared: dict[Any, Any] = {}
    requests = []
    for i, (d, g) in enumerate(zip(demos, child_generators(rng, len(demos)), strict=True)):
        human_set = None
        if human is not None:
            human_set = lambda d=d, g=g: human_choice_set(human, model, d.context, g)  # noqa: E731
        req = AlternativesRequest(
            name,
            model,
            np.asarray(d.context, dtype=np.float64),
            i,
            d if scope == "demo" else None,
            feats[i] if scope == "demo" else None,
            g,
            config,
            None,
            human_set,
            clock,
            shared,
        )
        requests.append(req)
    memo = _MEMO.get() if human is None else None
    keys: list[str | None] = [None] * len(requests)
    if memo is not None:  # streams are named before any part draws from them
        keys = [
            _memo_key(name, scope, i, d, r.rng)
            for i, (d, r) in enumerate(zip(demos, requests, strict=True))
        ]
    todo = [i for i, key in enumerate(keys) if memo is None or key is None or key not in memo]
    # one part per demonstration (its own stream, context and shared work), side by side
    # within ``choiceset._parallel.demo_jobs``: the same numbers as one after the other
    done = run_parts(
        [functools.partial(call_alternatives, fn, requests[i], k, clock) for i in todo],
        current_demo_jobs(),
    )
    by_index = dict(zip(todo, done, strict=True))
    if memo is not None:
        for i, key in enumerate(keys):
            if key is None:
                continue
            if i in by_index:
                memo[key] = by_index[i]
            else:
                by_index[i] = memo[key]
    got = [by_index[i] for i in range(len(requests))]
    alts = [a.features.reshape(-1, k) for a in got]
    return assemble(name, feats, alts, [a.counts for a in got])


def build_ours(
    demos: Sequence[Demonstration], model: TaskModel, rng: Any, config: LearnerConfig
) -> tuple[ChoiceSets, ChoiceSetInfo]:
    """Ours (Algorithm 1): each demo with its noisy, sparse and consistent counterfactuals."""
    return build_from("ours", ours_fn, demos, model, rng, config)


def build_noise(
    demos: Sequence[Demonstration], model: TaskModel, rng: Any, config: LearnerConfig
) -> tuple[ChoiceSets, ChoiceSetInfo]:
    """Noise (D-REX-like, no ranking): each demo with noisy deformations only, the smooth
    deformations of ``config.noise_deformations`` sized from the demo (docs/learners.md)."""
    return build_from("noise", noise_fn, demos, model, rng, config)


def build_birl(
    demos: Sequence[Demonstration], model: TaskModel, rng: Any, config: LearnerConfig
) -> tuple[ChoiceSets, ChoiceSetInfo]:
    """BIRL: "the human can produce any feasible trajectory".

    Each demo is compared with ``birl_size`` random feasible trajectories in its context plus the
    planner's optimum for every hypothesis (so Xi_R contains the best the robot can do).
    """
    return build_from("birl", birl_fn, demos, model, rng, config, scope="context")


def build_birl_optima(
    demos: Sequence[Demonstration], model: TaskModel, rng: Any, config: LearnerConfig
) -> tuple[ChoiceSets, ChoiceSetInfo]:
    """BIRL-optima (classic variant): each demo compared only with the H planner optima.

    Deterministic; ``rng`` is accepted for a uniform signature and not used.
    """
    return build_from("birl-optima", birl_optima_fn, demos, model, rng, config, scope="context")


def build_ideal(
    demos: Sequence[Demonstration],
    model: TaskModel,
    human: SimulatedHuman,
    rng: Any,
    config: LearnerConfig,
) -> tuple[ChoiceSets, ChoiceSetInfo]:
    """Ideal (hypothetical gold standard): Xi_R = Xi_H, the human's true set in each context.

    The only builder handed the simulated human. A demonstration not (bit-exactly) present in
    Xi_H is still its set's first row, so the set is Xi_H plus the demo.
    """
    return build_from("ideal", ideal_fn, demos, model, rng, config, human=human)
