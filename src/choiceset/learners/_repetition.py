"""One experiment repetition: all learners at all rationalities on freshly drawn demos (private).

Work per repetition (features are computed once per trajectory and reused everywhere):

1. draw ``n_demos`` contexts; Xi_H per context once (rollout + features once);
2. the demonstration in context j at each beta is a Boltzmann draw from Xi_H with the true
   reward, with common random numbers across betas (one uniform per context through each beta's
   inverse CDF over Xi_H sorted by reward), so curves are smooth in beta and beta = 0 is the
   uniform human; a person with their own ``demonstration_indices`` (e.g. Lavaworld's
   ``"intended"`` demonstrator, who aims at the true reward whatever beta) picks instead;
3. every learner is its registered per-demonstration alternatives function
   (:class:`~choiceset.learners.Learner`): scope ``"demo"`` (Ours, Noise, Ideal) is cached by
   (learner, context index, Xi_H index) and reused across betas; scope ``"context"`` (BIRL,
   BIRL-optima) once per context; the planner optima are shared by BIRL and BIRL-optima;
4. per beta and learner, one posterior (:meth:`Learner.posterior`: Eq. 3, or the robust
   likelihood of ``ours-robust``).

Seeding: ``root = SeedSequence(seed, spawn_key=(task_hash(task), repetition))``; its children
``spawn_key + (p,)`` for ``p`` the position in the fixed order :data:`PURPOSES` are the streams
of the contexts, the human and the five built-in learners; any other learner's stream is
``spawn_key + (len(PURPOSES), sha256(name)[:4])``. Per-context and per-demo streams are keyed
children of those (``+ (j,)`` or ``+ (j, index)``), so every number depends only on
(seed, task, repetition, purpose, key), never on worker, order, which learners run, or which
learners are registered.
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .._choicesets import ChoiceSets
from .._discrete import discrete_posterior
from .._errors import ConfigError, EmptyError, ShapeError
from .._metrics import log_belief_in_true, map_hit
from .._threads import single_blas_thread
from .._validation import check_positive_int, check_rationality
from ..tasks._human import boltzmann_indices
from ..tasks._protocol import Demonstration, Rollouts
from ._alternatives import TIMING_KEYS, AlternativesRequest, _Clock, call_alternatives
from ._builders import human_choice_set, resolve_generator_config
from ._config import LearnerConfig
from ._registry import PURPOSES, Learner, get_learner

#: Columns every row of :class:`RepetitionResult` has (plus ``mean_w0 .. mean_w{k-1}``).
ROW_KEYS: tuple[str, ...] = (
    "task",
    "method",
    "rationality",
    "repetition",
    "seed",
    "n_demos",
    "n_hypotheses",
    "true_index",
    "belief_true",
    "log_belief_true",
    "entropy",
    "risk",
    "map_correct",
    "map_index",
    "choice_set_size",
    "choice_set_size_min",
    "choice_set_size_max",
    "alt_stats",
    "birl_size_belief",
    "log_belief",
    "map_hit",
    "truth",
)

#: BIRL's random-set sizes of the size-sensitivity diagnostic, as multiples of its own size.
BIRL_SIZE_FACTORS: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0)


@dataclass(frozen=True)
class RepetitionResult:
    """Output of :func:`run_repetition`.

    Attributes:
        rows: one dict per (method, rationality), methods in the requested order, betas in the
            requested order. Keys: :data:`ROW_KEYS` and ``mean_w0 .. mean_w{k-1}`` (posterior
            mean weights). ``log_belief`` is the log score log b(theta*) (equal to
            ``log_belief_true``), ``map_hit`` the MAP hit with ties counted fractionally
            (:func:`~choiceset.map_hit`; ``map_correct`` breaks ties by position) and ``truth``
            the true hypothesis' index (equal to ``true_index``; set by ``task_params["truth"]``).
            ``risk`` is entropy minus Ideal's entropy at the same beta, ``None`` when
            Ideal is not run (a null in Parquet, NaN in pandas; rows hold no float NaN).
        timings: seconds spent in ``"simulate"`` (contexts, Xi_H, demo draws), ``"generate"``
            (counterfactuals and BIRL's random sets), ``"plan"`` (planner calls), ``"infer"``
            (posteriors), plus ``"total"``; ``"cpu_<key>"``: the same in CPU seconds of the thread.
            Not part of the bit-identical contract.
    """

    rows: list[dict[str, Any]]
    timings: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.rows:
            raise EmptyError("a repetition result has no rows")
        for r in self.rows:
            missing = [k for k in ROW_KEYS if k not in r]
            if missing:
                raise ShapeError(f"repetition row lacks keys {missing}")
        missing = [k for k in TIMING_KEYS if k not in self.timings]
        if missing:
            raise ShapeError(f"repetition timings lack keys {missing}")


def task_hash(task: str) -> int:
    """A stable 32-bit hash of a task id (Python's ``hash`` is salted per process)."""
    return int.from_bytes(hashlib.sha256(task.encode("utf-8")).digest()[:4], "little")


def _root(task: str, seed: int, repetition: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(int(seed), spawn_key=(task_hash(task), int(repetition)))


def repetition_streams(task: str, seed: int, repetition: int) -> dict[str, np.random.SeedSequence]:
    """One SeedSequence per purpose of :data:`PURPOSES` for this (task, seed, repetition)."""
    return dict(zip(PURPOSES, _root(task, seed, repetition).spawn(len(PURPOSES)), strict=True))


def learner_stream(
    task: str, seed: int, repetition: int, learner: str | Learner
) -> np.random.SeedSequence:
    """The SeedSequence of one learner in this (task, seed, repetition): for a built-in learner
    the same as ``repetition_streams(...)[name]``; for any other learner keyed by its name."""
    lr = learner if isinstance(learner, Learner) else get_learner(learner)
    root = _root(task, seed, repetition)
    return np.random.SeedSequence(
        root.entropy, spawn_key=(*root.spawn_key, *lr.stream), pool_size=root.pool_size
    )


def keyed(ss: np.random.SeedSequence, *key: int) -> np.random.Generator:
    """Generator for the child of ``ss`` at ``key`` (order-independent, unlike ``spawn``)."""
    child = np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, *map(int, key)))
    return np.random.default_rng(child)


def demonstration_indices(
    human: Any, rewards: np.ndarray, betas: np.ndarray, uniform: float
) -> np.ndarray:
    """Which members of Xi_H the simulated person demonstrates at each beta: the person's own
    ``demonstration_indices(rewards, betas, uniform)`` when it has one (e.g. a person who
    always aims at their true reward), else Boltzmann-rational picks
    (:func:`boltzmann_indices`)."""
    pick = getattr(human, "demonstration_indices", None)
    if pick is None:
        return boltzmann_indices(rewards, betas, uniform)
    idx = np.asarray(pick(rewards, betas, uniform), dtype=np.int64).reshape(-1)
    if idx.shape != betas.shape or np.any(idx < 0) or np.any(idx >= rewards.shape[0]):
        raise ShapeError(
            f"demonstration_indices must return {betas.shape[0]} indices into the "
            f"{rewards.shape[0]} members of Xi_H, got {idx.tolist()}"
        )
    return idx


def alternative_stats(
    demo_feats: np.ndarray,
    alternatives: Sequence[np.ndarray],
    kinds: Sequence[np.ndarray],
    hypotheses: np.ndarray,
    true_index: int,
    best_run: np.ndarray,
    beta: float,
) -> str:
    """What a learner's alternatives are, measured with the hidden person (a JSON string).

    Per kind of alternative, summed over the N demonstrations: ``n`` alternatives,
    ``beats_demo`` whose true reward exceeds the demonstration's, ``beats_best`` whose true
    reward exceeds the best run in the person's choice set Xi_H (``best_run`` per context), and
    ``mass``: per hypothesis, the mean over demonstrations of the share of the set's partition
    function exp(beta r_theta) that this kind holds (the demonstration is kind ``"demo"``).
    Only the harness computes this; no learner sees it.
    """
    import json

    true_w = hypotheses[true_index]
    n_h = hypotheses.shape[0]
    out: dict[str, dict[str, Any]] = {}
    shares: dict[str, np.ndarray] = {}
    for j, (alt, lab) in enumerate(zip(alternatives, kinds, strict=True)):
        r_true = alt @ true_w
        r_demo = float(demo_feats[j] @ true_w)
        tol = 1e-9 * max(1.0, abs(r_demo))
        for kind in dict.fromkeys(lab.tolist()):
            sel = lab == kind
            d = out.setdefault(kind, {"n": 0, "beats_demo": 0, "beats_best": 0})
            d["n"] += int(sel.sum())
            d["beats_demo"] += int(np.sum(r_true[sel] > r_demo + tol))
            d["beats_best"] += int(np.sum(r_true[sel] > best_run[j] + tol))
        z = beta * (np.vstack([demo_feats[j : j + 1], alt]) @ hypotheses.T)  # (1 + n, H)
        p = np.exp(z - z.max(axis=0))
        p /= p.sum(axis=0)
        all_lab = np.concatenate([["demo"], lab])
        for kind in dict.fromkeys(all_lab.tolist()):
            shares.setdefault(kind, np.zeros(n_h))
            shares[kind] += p[all_lab == kind].sum(axis=0)
    n = len(alternatives)
    for kind, sh in shares.items():
        out.setdefault(kind, {"n": n if kind == "demo" else 0, "beats_demo": 0, "beats_best": 0})
        out[kind]["mass"] = [round(float(v), 6) for v in sh / n]
    return json.dumps(out, sort_keys=True)


def _birl_size_sensitivity(
    names: Sequence[str],
    learners_: dict[str, Learner],
    lstreams: dict[str, np.random.SeedSequence],
    model: Any,
    contexts: np.ndarray,
    xi_h: list[Rollouts],
    shared: dict[Any, Any],
    clock: _Clock,
    cfg: LearnerConfig,
    k: int,
) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """Per context: BIRL's planner optima and a random feasible set of the largest size of
    :data:`BIRL_SIZE_FACTORS` (drawn from BIRL's stream at a key BIRL itself never uses), for
    the diagnostic of how BIRL's belief depends on the size of its random set."""
    if "birl" not in names or learners_["birl"].name != "birl":
        return None
    from ._builders import planner_optima, random_feasible

    out = []
    for j in range(contexts.shape[0]):
        base = cfg.birl_size if cfg.birl_size is not None else len(xi_h[j])
        with clock.timed("plan"):
            key = ("planner_optima", j)
            if key not in shared:
                shared[key] = planner_optima(model, contexts[j]).features
            opt = shared[key]
        with clock.timed("generate"):
            n_max = max(1, round(max(BIRL_SIZE_FACTORS) * base))
            rnd = random_feasible(model, contexts[j], n_max, keyed(lstreams["birl"], 1 << 20, j))
        out.append((np.asarray(opt).reshape(-1, k), rnd.features))
    return out


def _birl_curve_at(
    curve: list[tuple[np.ndarray, np.ndarray]],
    dfeats: np.ndarray,
    hyps: np.ndarray,
    beta: float,
    true_index: int,
) -> str:
    """JSON ``{size: belief in the true reward}`` of BIRL with the first ``size`` random
    trajectories of the diagnostic set (plus the planner optima) in every context."""
    import json

    n_max = min(r.shape[0] for _, r in curve)
    res = {}
    for f in BIRL_SIZE_FACTORS:
        n = max(1, round(f * n_max / max(BIRL_SIZE_FACTORS)))
        sets = [np.vstack([dfeats[j : j + 1], o, r[:n]]) for j, (o, r) in enumerate(curve)]
        post = discrete_posterior(dfeats, ChoiceSets.per_demo(sets), hyps, beta)
        res[str(n)] = round(post.belief(true_index), 6)
    return json.dumps(res)


def _check_learners(learners: Sequence[str]) -> tuple[str, ...]:
    if isinstance(learners, str):
        learners = (learners,)
    names = tuple(learners)
    if not names:
        raise ConfigError("learners must name at least one learner")
    for n in names:
        get_learner(n)
    if len(set(names)) != len(names):
        raise ConfigError(f"learners contains duplicates: {list(names)}")
    return names


def _check_int(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ConfigError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


#: The work that calls of :func:`run_repetition` share inside :func:`shared_across_truths`:
#: one entry per group of calls that differ only in ``task_params["truth"]``; ``None``
#: outside the block.
_SHARED_RUNS: dict[str, dict[str, Any]] | None = None


@contextmanager
def shared_across_truths() -> Iterator[None]:
    """Inside the block, calls of :func:`run_repetition` that differ only in the true reward
    (``task_params["truth"]``) share their learners' alternatives, the planner optima and
    BIRL's size diagnostic instead of computing them again: given the task, its other
    parameters, the seed, the repetition and the configs, these depend only on the contexts,
    the person's choice sets Xi_H and the demonstrated members, never on the truth (the
    learners' streams are keyed by task, seed and repetition). Each call still draws its own
    contexts and Xi_H and shares only when both are bit-identical to the first call's (and the
    hypotheses too), so every call's rows are exactly those it computes alone. The engine runs
    the truths of one repetition in one such block (one worker); what is shared is dropped at
    the end of the block."""
    global _SHARED_RUNS
    outer = _SHARED_RUNS
    _SHARED_RUNS = {} if outer is None else outer
    try:
        yield
    finally:
        _SHARED_RUNS = outer


def _shared_run(
    group: dict[str, Any], contexts: np.ndarray, xi_h: list[Rollouts], hyps: np.ndarray
) -> dict[str, Any]:
    """The shared work of this call's group inside :func:`shared_across_truths`, else a fresh
    one (also when the contexts, Xi_H or hypotheses differ from the group's first call)."""
    fresh: dict[str, Any] = {"cache": {}, "labels": {}, "shared": {}}
    if _SHARED_RUNS is None:
        return fresh
    key = json.dumps(group, sort_keys=True, default=repr)
    digest = hashlib.sha256(np.ascontiguousarray(contexts).tobytes())
    digest.update(np.ascontiguousarray(hyps).tobytes())
    for r in xi_h:
        digest.update(np.ascontiguousarray(r.features).tobytes())
        digest.update(np.ascontiguousarray(r.inputs).tobytes())
        digest.update(np.ascontiguousarray(r.states).tobytes())
    fresh["inputs"] = digest.hexdigest()
    entry = _SHARED_RUNS.get(key)
    if entry is None or entry["inputs"] != fresh["inputs"]:
        _SHARED_RUNS[key] = entry = fresh
    return entry


@single_blas_thread
def run_repetition(
    task: str,
    *,
    task_params: dict | None = None,
    learners: Sequence[str] = ("ours", "noise", "birl", "ideal"),
    rationalities: Sequence[float],
    n_demos: int = 10,
    repetition: int = 0,
    seed: int = 0,
    generators: dict | None = None,
    learner_config: dict | None = None,
) -> RepetitionResult:
    """Run every learner at every rationality on one freshly drawn set of demonstrations.

    Args:
        task: registered task id, e.g. ``"lavaworld-v0"``.
        task_params: keyword arguments for :func:`choiceset.tasks.make`.
        learners: learner names from :data:`LEARNERS` (built-in or added with
            :func:`register_learner`), in the order of the output rows.
        rationalities: betas >= 0 (beta = 0 is a uniformly random human).
        n_demos: demonstrations (= contexts) per repetition.
        repetition: repetition index; each repetition redraws contexts, demos, counterfactuals
            and the baselines' sets.
        seed: experiment seed.
        generators: :class:`~choiceset.generators.GeneratorConfig` as a dict (Ours and Noise),
            validated whichever learners run.
        learner_config: :class:`LearnerConfig` as a dict (strict).

    Returns:
        :class:`RepetitionResult`; same inputs give bit-identical ``rows``.
    """
    t_start, c_start = time.perf_counter(), time.thread_time()
    if not isinstance(task, str):
        raise ConfigError(f"task must be a registered task id string, got {task!r}")
    names = _check_learners(learners)
    if isinstance(rationalities, str | bytes) or not isinstance(
        rationalities, Sequence | np.ndarray
    ):
        raise ConfigError("rationalities must be a sequence of numbers >= 0")
    betas = np.array([check_rationality(b) for b in rationalities], dtype=np.float64)
    if betas.size == 0:
        raise ConfigError("rationalities is empty")
    n_demos = check_positive_int(n_demos, "n_demos")
    repetition = _check_int(repetition, "repetition", 0)
    seed = _check_int(seed, "seed", 0)
    if task_params is not None and not isinstance(task_params, dict):
        raise ConfigError("task_params must be a mapping or None")
    cfg = LearnerConfig.from_dict(learner_config)
    if generators is not None:
        if cfg.generators is not None:
            raise ConfigError("give the generator config once: generators= or learner_config")
        cfg = replace(cfg, generators=generators)
    cfg = replace(cfg, generators=resolve_generator_config(cfg))  # validate up front
    learners_ = {m: get_learner(m) for m in names}

    from ..tasks import make

    clock = _Clock()
    timings = clock.spent
    streams = repetition_streams(task, seed, repetition)
    lstreams = {m: learner_stream(task, seed, repetition, lr) for m, lr in learners_.items()}

    # 1-2. simulate: contexts, Xi_H per context (features once), CRN demo draws per beta
    with clock.timed("simulate"):
        tk = make(task, **(task_params or {}))
        model, hyps = tk.model, np.asarray(tk.model.hypotheses, dtype=np.float64)
        true_w = hyps[tk.true_index]
        contexts = np.asarray(tk.sample_contexts(n_demos, keyed(streams["contexts"], 0)), float)
        if contexts.ndim != 2 or contexts.shape[0] != n_demos:
            raise ShapeError(
                f"sample_contexts returned shape {contexts.shape}, expected ({n_demos}, c)"
            )
        xi_h: list[Rollouts] = []
        demo_idx = np.empty((betas.size, n_demos), dtype=np.int64)
        for j in range(n_demos):
            r = human_choice_set(tk.human, model, contexts[j], keyed(streams["human"], 0, j))
            xi_h.append(r)
            rewards = r.features @ true_w
            u = keyed(streams["human"], 1, j).random()
            demo_idx[:, j] = demonstration_indices(tk.human, rewards, betas, u)
    k = hyps.shape[1]

    # 3. each learner's alternatives, cached: (learner, j, Xi_H index) or (learner, j);
    #    with one kind label per row (for the diagnostics)
    #    (inside shared_across_truths: shared with the calls of the other truths)
    params = {k: v for k, v in (task_params or {}).items() if k != "truth"}
    run = _shared_run(
        {"task": task, "params": params, "seed": seed, "repetition": repetition,
         "n_demos": n_demos, "learners": list(names), "cfg": repr(cfg)},
        contexts, xi_h, hyps,
    )  # fmt: skip
    cache: dict[tuple[str, int, int] | tuple[str, int], np.ndarray] = run["cache"]
    labels: dict[tuple[str, int, int] | tuple[str, int], np.ndarray] = run["labels"]
    shared: dict[Any, Any] = run["shared"]  # per (key, context): e.g. the planner optima

    def alternatives(lr: Learner, j: int, i: int) -> tuple[np.ndarray, np.ndarray]:
        per_demo = lr.scope == "demo"
        if lr.alternatives_of is not None:  # e.g. ours-robust: the very same sets as Ours
            lr = get_learner(lr.alternatives_of)
            lstreams.setdefault(lr.name, learner_stream(task, seed, repetition, lr))
        key = (lr.name, j, i) if per_demo else (lr.name, j)
        if key not in cache:
            req = AlternativesRequest(
                lr.name,
                model,
                contexts[j],
                j,
                Demonstration(contexts[j], xi_h[j].inputs[i], xi_h[j].states[i])
                if per_demo
                else None,
                xi_h[j].features[i] if per_demo else None,
                keyed(lstreams[lr.name], *key[1:]),
                cfg,
                len(xi_h[j]),
                (lambda: xi_h[j]) if lr.needs_human else None,
                clock,
                shared,
            )
            alt = call_alternatives(lr.alternatives, req, k, clock)
            cache[key] = alt.features.reshape(-1, k)
            labels[key] = alt.row_kinds
        return cache[key], labels[key]

    # 4. per beta, per learner: one posterior, plus the harness's diagnostics
    best_run = np.array([float(np.max(x.features @ true_w)) for x in xi_h])
    rows_by_method: dict[str, list[dict[str, Any]]] = {m: [] for m in names}
    ideal_entropy: dict[int, float] = {}
    if "birl_curve" not in run:
        run["birl_curve"] = _birl_size_sensitivity(
            names, learners_, lstreams, model, contexts, xi_h, shared, clock, cfg, k
        )
    birl_curve = run["birl_curve"]
    for b, beta in enumerate(betas):
        idx = demo_idx[b]
        dfeats = np.stack([xi_h[j].features[idx[j]] for j in range(n_demos)])
        for m in names:
            alts = [alternatives(learners_[m], j, int(idx[j])) for j in range(n_demos)]
            sets = [np.vstack([dfeats[j : j + 1], alts[j][0]]) for j in range(n_demos)]
            with clock.timed("infer"):
                cs = ChoiceSets.per_demo(sets)
                post = learners_[m].posterior(dfeats, cs, hyps, beta, cfg)
            ent = post.entropy
            if m == "ideal":
                ideal_entropy[b] = ent
            lp_true = float(post.log_probs[tk.true_index])
            row: dict[str, Any] = {
                "task": task,
                "method": m,
                "rationality": float(beta),
                "repetition": repetition,
                "seed": seed,
                "n_demos": n_demos,
                "n_hypotheses": int(hyps.shape[0]),
                "true_index": int(tk.true_index),
                "belief_true": math.exp(lp_true),
                "log_belief_true": lp_true,
                "entropy": ent,
                "risk": None,
                "map_correct": bool(post.map_index == tk.true_index),
                "map_index": post.map_index,
                "choice_set_size": float(cs.sizes.mean()),
                "choice_set_size_min": int(cs.sizes.min()),
                "choice_set_size_max": int(cs.sizes.max()),
            }
            for f, v in enumerate(post.mean):
                row[f"mean_w{f}"] = float(v)
            row["alt_stats"] = alternative_stats(
                dfeats,
                [a for a, _ in alts],
                [lab for _, lab in alts],
                hyps,
                tk.true_index,
                best_run,
                float(beta),
            )
            row["birl_size_belief"] = (
                _birl_curve_at(birl_curve, dfeats, hyps, float(beta), tk.true_index)
                if m == "birl" and birl_curve is not None
                else ""
            )
            # proper scores (choiceset._metrics): the log score, read in log space (finite when
            # the belief underflows), and the MAP hit with ties counted fractionally
            row["log_belief"] = log_belief_in_true(post, tk.true_index)
            row["map_hit"] = map_hit(post, tk.true_index)
            row["truth"] = int(tk.true_index)
            rows_by_method[m].append(row)
    if ideal_entropy:
        for m in names:
            for b, row in enumerate(rows_by_method[m]):
                row["risk"] = row["entropy"] - ideal_entropy[b]
    rows = [row for m in names for row in rows_by_method[m]]
    timings = dict(timings)
    timings["total"] = time.perf_counter() - t_start
    timings["cpu_total"] = time.thread_time() - c_start
    return RepetitionResult(rows, timings)
