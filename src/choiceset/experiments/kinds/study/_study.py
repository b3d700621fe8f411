"""The simulated user study with continuous rewards (private): ``[[studies]]`` and
``[sampler_options]``, the ``"study"`` cell kind, Error and Regret, the Fig.-4-style figure and
the paired claims.

A study entry names a registered task and how many simulated participants it has; each
participant gives a few demonstrations (``demos``, an integer or an inclusive ``[lo, hi]``
range drawn per participant), every learner of the entry builds its choice sets from them with
its registered alternatives function (the very sets of the discrete learner) and each sampler
of ``samplers`` draws theta on the unit sphere (:class:`~choiceset.SpherePrior`) with
:func:`choiceset.sample_posterior`. One cell is one (task, participant): cells parallelise
over participants, and every learner and sampler of a participant sees the same
demonstrations (paired by participant).

Participants: a task that takes a ``participant`` parameter (``make(task_id,
participant=p)``) makes a distinct simulated person per integer ``p``; a task without it is
the same person for every participant, with the participant's own random streams (contexts,
demonstrations, counterfactuals, sampler). Which one applies is read from the factory's
signature or, for a factory taking ``**params``, from the parameters the task records
(:func:`accepts_participant`), and is recorded in the ``participant_aware`` column.

Metrics (per participant, learner and sampler):

* ``error`` = || theta*/|theta*| - theta_hat/|theta_hat| || with theta_hat the posterior mean
  (:func:`choiceset.weight_error`): between unit vectors, in [0, 2];
* ``regret`` = mean over the participant's contexts of ``u . Phi(xi*) - u . Phi(xi_R)``, with
  ``u`` the unit true weights, ``xi*`` the robot planner's trajectory for ``u`` and ``xi_R``
  its trajectory for theta_hat, both planned and rolled out with the robot's own capability
  (:func:`choiceset.tasks.robot_model`). Planners are approximate, so a regret can be slightly
  negative; it is not clipped.

Truth: an entry with ``truths = "all"`` (or a list of hypothesis indices) sweeps the
participant's true reward: its cells set ``task_params["truth"]`` to each index in turn, with
the entry's ``participants`` per truth (participant ``p`` of every truth shares its seeds:
common random numbers). Claims pool the (truth, participant) units, the summary and figure
average over truths and the report adds a per-truth table. An entry without ``truths`` keeps
its cells (and their keys) unchanged.

Seeding: ``root = SeedSequence(seed, spawn_key=(task_hash(task), STUDY_KEY, participant))``;
keyed children ``0`` (number of demonstrations), ``1`` (contexts), ``2, j`` (demonstration
j), ``3, *learner.stream`` (a learner: ``0`` its choice sets, ``1, sha(sampler)`` a sampler).
"""

from __future__ import annotations

import inspect
import json
import math
import numbers
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ...._errors import ConfigError
from ..._checks import names as _core_names
from ._truths import pool_study_truths

#: Spawn-key component that separates study streams from the repetition streams of a task.
STUDY_KEY = 0x5354

#: Default learners of a study entry (the paper's Fig. 4).
STUDY_LEARNERS: tuple[str, ...] = ("ours", "noise", "birl")

_STUDY_KEYS = {
    "id",
    "params",
    "optional",
    "participants",
    "demos",
    "rationality",
    "learner_rationality",
    "learners",
    "samplers",
    "truths",
}
MAX_PARTICIPANTS = 10_000
MAX_STUDY_DEMOS = 1_000

#: Rows of a study cell carry this in their ``cell_kind`` column (simulation rows have none).
STUDY_ROW_KIND = "study"


@dataclass(frozen=True)
class StudyEntry:
    """One ``[[studies]]`` entry (see ``docs/experiments.md``).

    Attributes:
        id: registered task id.
        params: the task's keyword parameters.
        optional: skip (and report) the entry when the task is not registered or its extra is
            missing, instead of an error.
        participants: simulated participants (cells), numbered ``0 .. participants - 1``.
        demos: ``(lo, hi)``: each participant gives between lo and hi demonstrations (drawn
            uniformly per participant; ``lo == hi`` for a fixed number).
        rationality: the simulated person's beta (``human.demonstrate``).
        learner_rationality: the learners' beta in Eq. 3 (default: ``rationality``).
        learners: learner names (Boltzmann likelihood).
        samplers: ``"auto"`` and/or ``"mh"`` (:data:`choiceset.learners.SAMPLERS`).
        truths: ``"all"``, a tuple of hypothesis indices, or ``None`` (the task's own truth);
            ``participants`` is per truth.
    """

    id: str
    params: dict[str, Any] = field(default_factory=dict)
    optional: bool = False
    participants: int = 10
    demos: tuple[int, int] = (3, 5)
    rationality: float = 1.0
    learner_rationality: float | None = None
    learners: tuple[str, ...] = STUDY_LEARNERS
    samplers: tuple[str, ...] = ("auto",)
    truths: str | tuple[int, ...] | None = None

    @property
    def beta_learner(self) -> float:
        return self.rationality if self.learner_rationality is None else self.learner_rationality

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "id": self.id,
            "params": dict(self.params),
            "optional": self.optional,
            "participants": self.participants,
            "demos": list(self.demos),
            "rationality": self.rationality,
            "learners": list(self.learners),
            "samplers": list(self.samplers),
        }
        if self.learner_rationality is not None:
            out["learner_rationality"] = self.learner_rationality
        if self.truths is not None:  # only when given: entries without it keep their keys
            out["truths"] = self.truths if isinstance(self.truths, str) else list(self.truths)
        return out

    def entry_truths(self) -> tuple[int | None, ...]:
        """The truths the entry's cells use: ``(None,)`` for the task's own truth."""
        if self.truths is None:
            return (None,)
        if isinstance(self.truths, str):  # "all"
            from ..._checks import n_hypotheses

            return tuple(range(n_hypotheses(self.id, self.params)))
        return tuple(self.truths)

    def n_truths(self) -> int:
        """How many truths the entry sweeps (1 for an "all" entry whose task cannot be made
        here, e.g. its extra is missing)."""
        if self.truths is None:
            return 1
        if not isinstance(self.truths, str):
            return len(self.truths)
        try:
            return len(self.entry_truths())
        except Exception:
            return 1


# -- spec parsing --------------------------------------------------------------------------


def _err(src: str, key: str, msg: str) -> ConfigError:
    return ConfigError(f"{src}: {key}: {msg}")


def _int(src: str, key: str, v: Any, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise _err(src, key, f"must be an integer >= {lo}, got {v!r}")
    if not lo <= int(v) <= hi:
        raise _err(src, key, f"must lie in [{lo}, {hi}], got {v}")
    return int(v)


def parse_studies(raw: Any, src: str) -> tuple[StudyEntry, ...]:
    """Validated ``[[studies]]`` entries; every error is one line naming the key."""
    from ....learners import LEARNERS
    from ....learners._continuous import SAMPLERS
    from ..._checks import beta as _beta
    from ..._checks import check_int_bounds as _check_int_bounds
    from ..._checks import check_keys as _check_keys
    from ..._checks import check_task_params as _check_task_params
    from ..._checks import find_task_id as _resolve_task_id
    from ..._checks import table as _table

    if raw is None:
        return ()
    if not isinstance(raw, list) or not raw:
        raise _err(src, "studies", "must be a non-empty array of tables ([[studies]])")
    continuous = [m for m, lr in LEARNERS.items() if lr.likelihood == "boltzmann"]
    out = []
    for i, t in enumerate(raw):
        where = f"studies[{i}]"
        t = _table(src, where, t)
        _check_keys(src, where, t, _STUDY_KEYS)
        if "id" not in t:
            raise _err(src, f"{where}.id", "missing")
        tid = t["id"]
        if not isinstance(tid, str) or not tid:
            raise _err(src, f"{where}.id", f"must be a non-empty string, got {tid!r}")
        params = _table(src, f"{where}.params", t.get("params", {}))
        _check_int_bounds(src, f"{where}.params", params, "tasks.params")
        optional = t.get("optional", False)
        if not isinstance(optional, bool):
            raise _err(src, f"{where}.optional", f"must be true or false, got {optional!r}")
        resolved = _resolve_task_id(tid)
        if resolved is None and not optional:
            from ....tasks import registered

            known = ", ".join(sorted(registered())) or "none"
            raise _err(src, f"{where}.id", f"unknown task {tid!r} (registered: {known})")
        if resolved is not None:
            _check_task_params(src, where, resolved, params)
        parts = _int(src, f"{where}.participants", t.get("participants", 10), 1, MAX_PARTICIPANTS)
        d = t.get("demos", [3, 5])
        if isinstance(d, list):
            if len(d) != 2:
                raise _err(src, f"{where}.demos", f"must be an integer or [lo, hi], got {d!r}")
            lo = _int(src, f"{where}.demos[0]", d[0], 1, MAX_STUDY_DEMOS)
            hi = _int(src, f"{where}.demos[1]", d[1], 1, MAX_STUDY_DEMOS)
            if hi < lo:
                raise _err(src, f"{where}.demos", f"hi ({hi}) must be >= lo ({lo})")
        else:
            lo = hi = _int(src, f"{where}.demos", d, 1, MAX_STUDY_DEMOS)
        beta = _beta(src, f"{where}.rationality", t.get("rationality", 1.0))
        lbeta = (
            None
            if "learner_rationality" not in t
            else _beta(src, f"{where}.learner_rationality", t["learner_rationality"])
        )
        learners = _core_names(
            src, f"{where}.learners", t.get("learners", list(STUDY_LEARNERS)), continuous, "learner"
        )
        samplers = _core_names(
            src, f"{where}.samplers", t.get("samplers", ["auto"]), SAMPLERS, "sampler"
        )
        truths = None
        if "truths" in t:
            from ..._checks import check_truths, parse_truths

            truths = parse_truths(src, where, t["truths"], params)
            if resolved is not None:
                check_truths(src, where, resolved, params, truths)
        out.append(
            StudyEntry(
                resolved or tid,
                dict(params),
                optional,
                parts,
                (lo, hi),
                beta,
                lbeta,
                learners,
                samplers,
                truths,
            )
        )
    keys = [(s.id, json.dumps(s.params, sort_keys=True)) for s in out]
    if len(set(keys)) != len(keys):
        raise _err(src, "studies", "the same task id with the same params appears twice")
    return tuple(out)


def parse_sampler_options(raw: Any, src: str) -> dict[str, dict[str, Any]]:
    """Validated ``[sampler_options.<sampler>]`` tables (budgets shared by every study)."""
    from ....learners._continuous import SAMPLERS, check_sampler_options
    from ..._checks import table as _table

    raw = _table(src, "sampler_options", raw if raw is not None else {})
    out = {}
    for name, opts in raw.items():
        if name not in SAMPLERS:
            raise _err(
                src, f"sampler_options.{name}", f"unknown sampler (known: {', '.join(SAMPLERS)})"
            )
        opts = _table(src, f"sampler_options.{name}", opts)
        try:
            out[name] = check_sampler_options(name, opts)
        except ConfigError as exc:
            raise _err(src, f"sampler_options.{name}", str(exc)) from None
    return out


def available_studies(spec: Any) -> tuple[list[str], list[tuple[str, str]]]:
    """Study task ids that can run here and ``(id, reason)`` of optional ones that cannot."""
    from ..._checks import split_available

    return split_available(getattr(spec, "studies", ()), str(spec.source), "study task")


def expand_study_cells(spec: Any, tasks: list[str] | None = None) -> list[dict[str, Any]]:
    """One ``"study"`` cell per (study entry, truth, generator setting, participant); an entry
    without ``truths`` has no ``truth`` in its cells' ``task_params``."""
    from ..._cells import SCHEMA_VERSION

    cells = []
    for s in getattr(spec, "studies", ()):
        if tasks is not None and s.id not in tasks:
            continue
        opts = {name: dict(spec.sampler_options.get(name, {})) for name in s.samplers}
        for truth, gen, p in [
            (h, g, p)
            for h in s.entry_truths()
            for g in spec.generators
            for p in range(s.participants)
        ]:
            params = dict(s.params) if truth is None else {**s.params, "truth": truth}
            cells.append(
                {
                    "schema": SCHEMA_VERSION,
                    "kind": "study",
                    "task": s.id,
                    "task_params": params,
                    "generators": dict(gen),
                    "learner_config": dict(spec.learner_config),
                    "learners": list(s.learners),
                    "samplers": list(s.samplers),
                    "sampler_options": opts,
                    "rationality": s.rationality,
                    "learner_rationality": s.beta_learner,
                    "demos": list(s.demos),
                    "seed": spec.seed,
                    "participant": p,
                    "repetition": p,
                }
            )
    return cells


# -- the cell ------------------------------------------------------------------------------


_AWARE: dict[tuple[str, str], bool] = {}


def accepts_participant(task_id: str, params: dict[str, Any] | None = None) -> bool:
    """Whether ``make(task_id, participant=p)`` makes simulated person ``p``: the factory has a
    ``participant`` keyword parameter, or (a factory taking ``**params``) the task made with
    ``params`` records a ``participant`` parameter in ``task.params`` (its parameter dataclass
    has that field). Cached per process."""
    import importlib

    from ....tasks import make
    from ....tasks import spec as task_spec

    key = (task_id, json.dumps(params or {}, sort_keys=True))
    if key in _AWARE:
        return _AWARE[key]
    s = task_spec(task_id)
    factory = s.factory
    if factory is None:
        module, _, attr = s.entry_point.partition(":")
        factory = getattr(importlib.import_module(module), attr)
    try:
        sig = inspect.signature(factory).parameters
    except (TypeError, ValueError):  # pragma: no cover - builtins without a signature
        sig = {}  # type: ignore[assignment]
    p = sig.get("participant")
    if p is not None and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY):
        aware = True
    elif any(q.kind == q.VAR_KEYWORD for q in sig.values()):
        aware = "participant" in dict(make(task_id, **(params or {})).params)
    else:
        aware = False
    _AWARE[key] = aware
    return aware


def _keyed(ss: np.random.SeedSequence, *key: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, *map(int, key)))


def _unit(v: Any) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n == 0.0:
        raise ConfigError("the task's true weights have norm 0; Error and Regret need a direction")
    return v / n


def _finite(v: Any) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


@dataclass(frozen=True)
class Participant:
    """One simulated participant's session: their task and demonstrations (for tests and
    notebooks; :func:`study_cell` rebuilds it from the cell)."""

    task: Any
    demos: tuple[Any, ...]
    aware: bool
    root: np.random.SeedSequence


def participant_session(cell: dict[str, Any]) -> Participant:
    """Make the task for the cell's participant and draw their demonstrations."""
    from ....learners import task_hash
    from ....tasks import make
    from ....tasks._protocol import Demonstration

    task_id = cell["task"]
    p = int(cell["participant"])
    params = dict(cell["task_params"] or {})
    aware = accepts_participant(task_id, params)
    root = np.random.SeedSequence(int(cell["seed"]), spawn_key=(task_hash(task_id), STUDY_KEY, p))
    tk = make(task_id, **params, participant=p) if aware else make(task_id, **params)
    lo, hi = (int(x) for x in cell["demos"])
    n = int(np.random.default_rng(_keyed(root, 0)).integers(lo, hi + 1))
    contexts = np.asarray(tk.sample_contexts(n, np.random.default_rng(_keyed(root, 1))), float)
    demos = []
    for j in range(n):
        g = np.random.default_rng(_keyed(root, 2, j))
        u = np.asarray(tk.human.demonstrate(contexts[j], float(cell["rationality"]), g), float)
        x = tk.model.rollout(u[None], contexts[j])[0]
        demos.append(Demonstration(contexts[j], u, x))
    return Participant(tk, tuple(demos), aware, root)


def planned_features(robot: Any, weights: np.ndarray, context: np.ndarray) -> np.ndarray:
    """``(n, k)`` features of the robot's planned trajectories for ``(n, k)`` reward weights in
    one context: one ``robot.plan_many(weights, context)`` call when the model has it (a
    batched search, the same answer as ``plan`` per row), else ``plan`` per row; rolled out
    together."""
    from ....tasks import rollouts

    many = getattr(robot, "plan_many", None)
    if callable(many):
        u = np.asarray(many(weights, context), dtype=np.float64)
    else:
        u = np.stack([np.asarray(robot.plan(w, context), dtype=np.float64) for w in weights])
    return rollouts(robot, u, context).features


def beating_alternatives(
    demo_feats: np.ndarray,
    choice_sets: Any,
    true_u: np.ndarray,
    rationality: float,
    row_kinds: Sequence[np.ndarray] = (),
) -> tuple[float, float, dict[str, float]]:
    """What a learner's sets hold, measured with the hidden participant's true reward
    direction ``u`` (no learner sees it): ``(share, mass, mass by kind)``, the mean over
    demonstrations of the share of the demonstration's set whose true reward ``u . Phi``
    exceeds the demonstration's, of those alternatives' share of the set's Eq. 3 partition
    function ``exp(beta u . Phi)`` at the learner's beta, and that mass split by the kind of
    row (``row_kinds``, per set, e.g. ``ChoiceSetInfo.row_kinds``; ``{}`` without them). Such
    an alternative is, to Eq. 3, evidence against the truth: a set that holds many of them
    pulls the posterior away from it."""
    shares, masses = [], []
    by_kind: dict[str, float] = {}
    n = demo_feats.shape[0]
    for j in range(n):
        g = int(choice_sets.demo_set[j])
        r = choice_sets.set_features(g) @ true_u
        r_demo = float(demo_feats[j] @ true_u)
        beats = r > r_demo + 1e-9 * max(1.0, abs(r_demo))
        z = rationality * r
        w = np.exp(z - z.max())
        shares.append(float(beats.mean()))
        masses.append(float(w[beats].sum() / w.sum()))
        if len(row_kinds) > g and row_kinds[g].shape == r.shape:
            kinds = row_kinds[g]
            for kind in dict.fromkeys(kinds[beats].tolist()):
                part = float(w[beats & (kinds == kind)].sum() / w.sum())
                by_kind[kind] = by_kind.get(kind, 0.0) + part / n
    return float(np.mean(shares)), float(np.mean(masses)), by_kind


def study_cell(cell: dict[str, Any]) -> tuple[list[dict[str, Any]], dict[str, float]]:
    """The ``"study"`` cell kind: one participant, every learner and sampler of the entry."""
    from ...._metrics import weight_error
    from ...._threads import single_blas_thread
    from ....learners import get_learner
    from ....learners._builders import demo_features, resolve_generator_config
    from ....learners._config import LearnerConfig
    from ....learners._continuous import build_choice_sets, continuous_learner, sample_sphere
    from ....learners._registry import name_hash
    from ....tasks import robot_model

    @single_blas_thread
    def run() -> tuple[list[dict[str, Any]], dict[str, float]]:
        t_start = time.perf_counter()
        timings = {"simulate": 0.0, "generate": 0.0, "plan": 0.0, "infer": 0.0}
        timings.update({f"cpu_{k}": 0.0 for k in list(timings)})
        t0, c0 = time.perf_counter(), time.thread_time()
        ses = participant_session(cell)
        tk, demos = ses.task, list(ses.demos)
        model = tk.model
        robot = robot_model(model)
        timings["simulate"] = time.perf_counter() - t0
        timings["cpu_simulate"] = time.thread_time() - c0
        cfg = LearnerConfig.from_dict(dict(cell["learner_config"] or {}))
        if cell["generators"]:
            cfg = replace(cfg, generators=cell["generators"])
        cfg = replace(cfg, generators=resolve_generator_config(cfg))
        true_u = _unit(tk.true_weights)
        k = true_u.size
        feats = demo_features(demos, model)
        rows = []
        hats = []
        for name in cell["learners"]:
            lr = continuous_learner(name)
            lss = _keyed(ses.root, 3, *lr.stream)
            human = tk.human if get_learner(name).needs_human else None
            c0 = time.thread_time()
            cs, info, gen_s = build_choice_sets(
                name, demos, model, np.random.default_rng(_keyed(lss, 0)), cfg, human=human
            )
            timings["generate"] += gen_s
            timings["cpu_generate"] += time.thread_time() - c0
            beat_share, beat_mass, beat_kinds = beating_alternatives(
                feats, cs, true_u, float(cell["learner_rationality"]), info.row_kinds
            )
            for sampler in cell["samplers"]:
                opts = dict(cell["sampler_options"].get(sampler, {}))
                g = np.random.default_rng(_keyed(lss, 1, name_hash(sampler)))
                t0, c0 = time.perf_counter(), time.thread_time()
                ps = sample_sphere(feats, cs, float(cell["learner_rationality"]), sampler, g, opts)
                timings["infer"] += time.perf_counter() - t0
                timings["cpu_infer"] += time.thread_time() - c0
                hat = _unit(ps.mean)
                hats.append(hat)
                row: dict[str, Any] = {
                    "cell_kind": STUDY_ROW_KIND,
                    "task": cell["task"],
                    "method": name,
                    "sampler": sampler,
                    "sampler_method": ps.method,
                    "participant": int(cell["participant"]),
                    "repetition": int(cell["participant"]),
                    "participant_aware": bool(ses.aware),
                    "seed": int(cell["seed"]),
                    "n_demos": len(demos),
                    "rationality": float(cell["rationality"]),
                    "learner_rationality": float(cell["learner_rationality"]),
                    "error": float(weight_error(true_u, ps.mean)),
                    "regret": 0.0,  # below, once every theta_hat is known
                    "rhat_max": _finite(np.max(ps.rhat)),
                    "ess_min": _finite(np.min(ps.ess)),
                    "mcse_max": _finite(np.max(ps.mcse)),
                    "target_ess": opts.get("target_ess"),
                    "target_reached": ps.target_reached,
                    "stopped_by": ps.stopped_by,
                    "acceptance": _finite(ps.acceptance),
                    "num_chains": ps.num_chains,
                    "num_draws": ps.num_draws,
                    "sampler_s": float(ps.seconds),
                    "generate_s": float(gen_s),
                    "choice_set_size": float(info.mean_size),
                    "beats_demo": beat_share,
                    "beating_mass": beat_mass,
                    "beating_by_kind": json.dumps(
                        {k: round(v, 6) for k, v in sorted(beat_kinds.items())}
                    ),
                    "warnings": "; ".join(ps.warnings),
                }
                if "truth" in (cell["task_params"] or {}):  # swept: the truth's index
                    row["truth"] = int(cell["task_params"]["truth"])
                for f in range(k):
                    row[f"mean_w{f}"] = float(hat[f])
                    row[f"true_w{f}"] = float(true_u[f])
                rows.append(row)
        # Regret: per context, the robot's plans for the true direction and every theta_hat
        # (one batched search when the robot's model has plan_many)
        t0, c0 = time.perf_counter(), time.thread_time()
        weights = np.vstack([true_u, *hats])
        lost = np.zeros(len(hats))
        for d in demos:
            r = true_u @ planned_features(robot, weights, d.context).T  # (1 + n,)
            lost += r[0] - r[1:]
        for row, value in zip(rows, lost / len(demos), strict=True):
            row["regret"] = float(value)
        timings["plan"] += time.perf_counter() - t0
        timings["cpu_plan"] += time.thread_time() - c0
        timings["total"] = time.perf_counter() - t_start
        return rows, timings

    return run()


# -- analysis ------------------------------------------------------------------------------


METRICS: tuple[tuple[str, str], ...] = (("error", "Error"), ("regret", "Regret"))
STUDY_GROUP = ("task", "task_params", "generators", "sampler")


#: The paper's user-study claims: (text, metric, a, b); each is "a lower than b".
STUDY_CLAIMS: tuple[tuple[str, str, str, str], ...] = (
    ("Ours has lower Error than Noise", "error", "ours", "noise"),
    ("Ours has lower Error than BIRL", "error", "ours", "birl"),
    ("Ours has lower Regret than Noise", "regret", "ours", "noise"),
    ("Ours has lower Regret than BIRL", "regret", "ours", "birl"),
)


def _setting(info: dict[str, Any]) -> str:
    from ..._claims import setting_label

    label = setting_label(info.get("task_params", ""), info.get("generators", ""))
    study = f"study, sampler {info['sampler']}"
    return "; ".join(x for x in (label, study, info.get("truths", "")) if x)


#: A study posterior counts as converged when its largest R-hat is at most this and its
#: smallest bulk ESS at least :data:`CONVERGED_ESS` (the library's own sampler checks).
CONVERGED_RHAT, CONVERGED_ESS = 1.01, 100.0


def _unconverged(rows: Any) -> str:
    """Why the posteriors behind a comparison cannot be trusted ('' when they can): a claim on
    Error or Regret computed from chains that did not mix would measure the sampler."""
    if "rhat_max" not in rows or "ess_min" not in rows or not len(rows):
        return ""
    rhat = rows["rhat_max"].astype(float)
    ess = rows["ess_min"].astype(float)
    bad = (rhat > CONVERGED_RHAT) | (ess < CONVERGED_ESS) | rhat.isna() | ess.isna()
    if not bool(bad.any()):
        return ""
    return (
        f"the sampler did not converge for {int(bad.sum())} of {len(rows)} posteriors (max R-hat "
        f"{float(rhat.max()):.3f}, min ESS {float(ess.min()):.0f}; needs R-hat <= "
        f"{CONVERGED_RHAT} and ESS >= {CONVERGED_ESS:.0f}): a comparison would measure the "
        "sampler, not the learners"
    )


def _units(group: Any) -> str:
    permuted = "truth_permuted" in group.columns and bool(group["truth_permuted"].any())
    return "(truth, participant) units" if permuted else "participants"


def study_claims(study: Any, alpha: float = 0.05) -> Any:
    """Claims rows (the columns of the simulation claims) of study rows: per task setting and
    sampler, "Ours lower than B" on Error and Regret, paired by participant (by (truth,
    participant) unit where the entry sweeps the truth: one test pooled over the truths); the
    verdict's test is the two-sided Wilcoxon signed-rank test, a paired t-test p beside it;
    underpowered below 6 units."""
    import pandas as pd

    from ..._claims import CLAIM_COLUMNS, MIN_WILCOXON_N, paired_stats, stat_columns
    from ..._claims import not_tested as _not_tested
    from ..._claims import verdict as _verdict

    rows: list[dict[str, Any]] = []
    if not len(study):
        return pd.DataFrame(rows, columns=list(CLAIM_COLUMNS))
    study = pool_study_truths(study)
    unit = "repetition" if "truth_permuted" in study.columns else "participant"
    cols = [c for c in STUDY_GROUP if c in study.columns]
    for gkey, group in study.groupby(cols, sort=True):
        gkey = gkey if isinstance(gkey, tuple) else (gkey,)
        info = dict(zip(cols, gkey, strict=True))
        if "truth_permuted" in group.columns and bool(group["truth_permuted"].any()):
            n_t = int(group["truth"].nunique())
            info["truths"] = f"truth permuted over {n_t} truths"
        units = _units(group)
        methods = set(group["method"].unique())
        baseline: dict[str, str | None] = {}
        for text, metric, a, b in STUDY_CLAIMS:
            row: dict[str, Any] = {"task": info["task"], "setting": _setting(info), "claim": text}
            if a not in methods or b not in methods:
                missing = ", ".join(m for m in (a, b) if m not in methods)
                rows.append(_not_tested(row, f"learner(s) {missing} not run"))
                continue
            unconverged = _unconverged(group[group["method"].isin([a, b])])
            if unconverged:
                rows.append(_not_tested(row, unconverged))
                continue
            wide = group.pivot_table(index=unit, columns="method", values=metric, aggfunc="mean")
            if a not in wide.columns or b not in wide.columns:
                rows.append(_not_tested(row, f"no {metric} values of {a} or {b}"))
                continue
            d = (wide[a] - wide[b]).dropna().to_numpy(np.float64)
            s = paired_stats(d)
            verdict = _verdict(s, -1, alpha)
            detail = (
                f"mean over {units} of {metric}({a}) - {metric}({b}) (claimed < 0), "
                f"n = {d.size} {units}; two-sided Wilcoxon signed-rank (verdict), paired t "
                "beside it"
            )
            if "note" in s:
                detail += f"; {s['note']}"
            if verdict == "underpowered":
                detail += f"; a two-sided Wilcoxon test needs at least {MIN_WILCOXON_N} pairs"
            if verdict == "reproduced" and a == "ours" and metric == "error" and "truths" in info:
                # where the truth is permuted, Ours must also beat every fixed answer (each
                # swept truth's direction for every participant) on Error: a claim a fixed
                # answer can pass does not show inference
                if "error" not in baseline:  # once per group: both Error claims use it
                    baseline["error"] = _error_baseline(group, unit, alpha)
                if baseline["error"] is not None:
                    verdict = "not reproduced"
                    detail += f"; {baseline['error']}"
            row.update(
                **stat_columns(s),
                verdict=verdict,
                by_beta=f"{int(np.sum(d < 0))}/{d.size} {units}",
                detail=detail,
            )
            rows.append(row)
    return pd.DataFrame(rows, columns=list(CLAIM_COLUMNS))


def _truth_answers(group: Any) -> list[tuple[int, tuple[list[str], np.ndarray]]]:
    """The fixed answers of one pooled study group: per swept truth, ``(truth, (the task's
    true-weight columns, its unit reward direction))``."""
    import pandas as pd

    every = [c for c in group.columns if re.fullmatch(r"true_w\d+", str(c))]
    true_cols = [c for c in every if group[c].notna().all()]  # the task's own weights
    if not true_cols:
        return []
    truth = group["truth"] if "truth" in group.columns else pd.Series(0, index=group.index)
    return [
        (int(t), (true_cols, _unit(g[true_cols].iloc[0].to_numpy(np.float64))))
        for t, g in group.groupby(truth, sort=True)
    ]


def _error_baseline(group: Any, unit: str, alpha: float) -> str | None:
    """``None`` when Ours' Error is below every fixed answer's (paired by unit), else why not."""
    from ..._guard import fixed_answer_baseline

    ours = group[group["method"] == "ours"]
    answers = _truth_answers(group)
    if not len(ours) or len(answers) < 2:
        return None
    return fixed_answer_baseline(
        ours,
        answers,
        _fixed_direction,
        "error",
        -1,
        unit,
        alpha,
        label=lambda a: f"truth {a[0]}'s direction for every participant",
    )


def study_guard(study: Any, alpha: float = 0.05) -> Any:
    """The fixed-answer guard of study rows (``choiceset.experiments._guard``): per task
    setting and sampler, each truth's reward direction in turn as Ours' estimate for every
    participant, and the Error claims it passes. Regret needs the robot's plans for the fixed
    answer, which the rows do not hold: the Regret claims are not part of the study's guard."""
    from ..._guard import guard_frame, guard_rows

    if not len(study) or "true_w0" not in study.columns:
        return guard_frame([])
    pooled = pool_study_truths(study)
    cols = [c for c in STUDY_GROUP if c in pooled.columns]
    groups = []
    for gkey, group in pooled.groupby(cols, sort=True):
        info = dict(zip(cols, gkey if isinstance(gkey, tuple) else (gkey,), strict=True))
        if "truth_permuted" in group.columns and bool(group["truth_permuted"].any()):
            info["truths"] = f"truth permuted over {int(group['truth'].nunique())} truths"
        raw = study.loc[group.index]
        groups.append((str(info["task"]), _setting(info), raw, _truth_answers(group)))
    out = guard_rows(
        "study",
        groups,
        lambda t: study_claims(t, alpha),
        lambda text: "Error" in text,
        note="the reward direction of truth k for every participant; Error claims only"
        " (Regret needs the robot's plans for the fixed answer)",
        compared=("noise", "birl"),
        answer_rows=_fixed_direction,
    )
    return guard_frame(out)


def _fixed_direction(ours: Any, answer: tuple[int, tuple[list[str], np.ndarray]]) -> Any:
    """Ours' study rows with the estimate replaced by one unit direction for every
    participant: its Error against each row's truth, no Regret (no plans), no sampler."""
    true_cols, w = answer[1]
    const = ours.copy()
    true_u = const[true_cols].to_numpy(np.float64)
    true_u = true_u / np.linalg.norm(true_u, axis=1, keepdims=True)
    const["error"] = np.linalg.norm(true_u - w[None, :], axis=1)
    const["regret"] = np.nan
    const["rhat_max"], const["ess_min"] = 1.0, np.inf
    for c, v in zip(true_cols, w, strict=True):
        const["mean_w" + c[len("true_w") :]] = float(v)
    return const


def study_summary(study: Any) -> Any:
    """Per (task setting, sampler, learner): mean and SE over participants (over (truth,
    participant) units, so averaged over truths, where the entry sweeps the truth; ``n``
    counts them) of Error and Regret,
    the worst R-hat and smallest ESS over participants, the share of cells whose ESS target was
    reached, and the mean seconds of choice-set generation and sampling per participant."""
    import pandas as pd

    if not len(study):
        return pd.DataFrame()
    study = pool_study_truths(study)
    unit = "repetition" if "truth_permuted" in study.columns else "participant"
    cols = [c for c in STUDY_GROUP if c in study.columns]
    out = []
    for gkey, g in study.groupby([*cols, "method"], sort=True):
        gkey = gkey if isinstance(gkey, tuple) else (gkey,)
        row = dict(zip([*cols, "method"], gkey, strict=True))
        n = int(g[unit].nunique())
        if unit == "repetition":
            row["truths"] = int(g["truth"].nunique()) if bool(g["truth_permuted"].any()) else 1
        row["n"] = n
        for metric, _ in METRICS:
            v = g[metric].to_numpy(float)
            row[f"{metric}_mean"] = float(v.mean())
            row[f"{metric}_se"] = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else 0.0
        row["rhat_max"] = float(g["rhat_max"].max()) if "rhat_max" in g else math.nan
        row["ess_min"] = float(g["ess_min"].min()) if "ess_min" in g else math.nan
        reached = g["target_reached"] if "target_reached" in g else None
        row["target_reached"] = (
            f"{int(reached.fillna(False).astype(bool).sum())}/{len(g)}"
            if reached is not None and reached.notna().any()
            else "no target"
        )
        for diag in ("beats_demo", "beating_mass"):  # rows of older versions lack them
            row[diag] = float(g[diag].mean()) if diag in g else math.nan
        row["beating_by_kind"] = _mean_kinds(g["beating_by_kind"]) if "beating_by_kind" in g else ""
        row["sampler_method"] = ",".join(sorted(set(g["sampler_method"].unique())))
        row["sampler_s"] = float(g["sampler_s"].mean())
        row["generate_s"] = float(g["generate_s"].mean())
        out.append(row)
    return pd.DataFrame(out)


def _mean_kinds(values: Any) -> str:
    """The mean over rows of ``beating_by_kind`` JSON objects (a kind absent from a row counts
    0), as JSON sorted by mass."""
    rows: list[dict[str, float]] = [
        json.loads(v) if isinstance(v, str) and v else {} for v in values
    ]
    if not rows:
        return ""
    kinds = sorted({k for r in rows for k in r})
    mean = {k: sum(r.get(k, 0.0) for r in rows) / len(rows) for k in kinds}
    return json.dumps({k: round(v, 4) for k, v in sorted(mean.items(), key=lambda kv: -kv[1])})


def study_truth_table(study: Any) -> Any:
    """Per (task setting, sampler, truth, learner) of entries that sweep the truth: the mean
    and SE over the truth's participants of Error and Regret, and ``n`` (empty when no entry
    sweeps it)."""
    import pandas as pd

    pooled = pool_study_truths(study)
    if not len(pooled) or "truth_permuted" not in pooled.columns:
        return pd.DataFrame()
    sub = pooled[pooled["truth_permuted"].astype(bool)]
    if not len(sub):
        return pd.DataFrame()
    keys = [*[c for c in STUDY_GROUP if c in sub.columns], "truth", "method"]
    out = []
    for gkey, g in sub.groupby(keys, sort=True):
        row = dict(zip(keys, gkey, strict=True))
        row["n"] = int(g["participant"].nunique())
        for metric, _ in METRICS:
            v = g[metric].to_numpy(float)
            row[f"{metric}_mean"] = float(v.mean())
            row[f"{metric}_se"] = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else 0.0
        out.append(row)
    return pd.DataFrame(out)


def _truth_html(table: Any) -> str:
    """Error and Regret per truth (rows) and learner (columns), one table per task setting."""
    from ..._report import html_table as _html_table
    from ..._spec import METHODS

    if not len(table):
        return ""
    parts = [
        "<p><b>Per truth</b> (entries that sweep the truth): mean Error and Regret over each"
        " truth's participants, per true hypothesis (index into the task's hypotheses) and"
        " learner; the claims, the figure and the table above pool or average over the truths."
        ' <a href="tables/study_truths.csv">CSV</a></p>'
    ]
    keys = [c for c in STUDY_GROUP if c in table.columns]
    for gkey, g in table.groupby(keys, sort=True):
        info = dict(zip(keys, gkey, strict=True))
        wide = g.assign(learner=[METHODS.get(m, m) for m in g["method"]]).pivot(
            index="truth", columns="learner", values=["error_mean", "regret_mean"]
        )
        wide.columns = [
            f"{'Error' if m == 'error_mean' else 'Regret'}: {lr}" for m, lr in wide.columns
        ]
        wide = wide.reset_index()
        parts.append(f"<p><small>{info['task']}; {_setting(info)}</small></p>")
        parts.append(_html_table(wide))
    return "".join(parts)


def plot_study(summary: Any, stem: Path) -> list[Path]:
    """The Fig.-4-style figure: one row per task (and setting), Error and Regret as bars per
    learner (one group per sampler), error bars +-1 standard error over participants."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ...._figures import save_svg
    from ..._spec import METHODS
    from ..._styles import learner_color

    keys = [c for c in ("task", "task_params", "generators") if c in summary.columns]
    groups = list(summary.groupby(keys, sort=True))
    fig = Figure(figsize=(8.0, 2.4 * len(groups) + 0.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.atleast_2d(fig.subplots(len(groups), 2, squeeze=False))
    for r, (gkey, g) in enumerate(groups):
        gkey = gkey if isinstance(gkey, tuple) else (gkey,)
        task = str(gkey[0])
        samplers = sorted(set(g["sampler"].unique()))
        methods = [m for m in METHODS if m in set(g["method"].unique())]
        methods += sorted(set(g["method"].unique()) - set(methods))
        width = 0.8 / max(1, len(methods))
        for c, (metric, label) in enumerate(METRICS):
            ax = axes[r, c]
            for i, m in enumerate(methods):
                sub = g[g["method"] == m].set_index("sampler").reindex(samplers)
                x = np.arange(len(samplers)) + (i - (len(methods) - 1) / 2) * width
                ax.bar(
                    x,
                    sub[f"{metric}_mean"].to_numpy(float),
                    width,
                    yerr=sub[f"{metric}_se"].to_numpy(float),
                    color=learner_color(m),
                    capsize=3,
                    label=METHODS.get(m, m),
                )
            ax.set_xticks(np.arange(len(samplers)), [f"sampler {s}" for s in samplers])
            ax.set_ylabel(label)
            ax.set_title(f"{task}: {label}", fontsize=9)
            ax.grid(axis="y", alpha=0.3)
        axes[r, 0].legend(fontsize=7, frameon=False)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    fig.savefig(paths[0], dpi=130)
    save_svg(fig, paths[1])
    return paths


def study_section(study: Any, out: Path) -> str:
    """The report's user-study section (figure, Error/Regret and diagnostics table); writes
    ``figures/study.png|svg`` and ``tables/study.csv``."""
    from ..._report import html_table as _html_table
    from ..._spec import METHODS

    if not len(study):
        return ""
    summary = study_summary(study)
    summary.to_csv(out / "tables" / "study.csv", index=False)
    truths = study_truth_table(study)
    if len(truths):
        truths.to_csv(out / "tables" / "study_truths.csv", index=False)
    png, svg = plot_study(summary, out / "figures" / "study")
    show = summary.drop(columns=[c for c in ("task_params", "generators") if c in summary])
    show["method"] = [METHODS.get(m, m) for m in show["method"]]
    n = int(summary["n"].max())
    return (
        "<h2>User study in simulation (continuous rewards)</h2><p>Per task and learner: Error"
        " ||θ/|θ| − θ̂/|θ̂|||, θ̂ the posterior mean on the unit sphere, and Regret"
        " u·Φ(ξ*) − u·Φ(ξ_R) averaged over each participant's contexts (u the unit true"
        " weights, ξ* and ξ_R the robot planner's trajectories for u and θ̂). Bars: mean over"
        f" participants (up to {n}; (truth, participant) units, averaged over truths, where"
        " the entry sweeps the truth), error bars ±1 standard error. Claims are in the claims"
        " table (paired by participant, or by (truth, participant) unit).</p>"
        f'<p><img src="figures/{png.name}" alt="user study"><br><small>'
        f'<a href="figures/{svg.name}">SVG</a>; <a href="tables/study.csv">CSV</a></small></p>'
        + _why_not(summary)
        + "<p><small>beats_demo: the mean share of a demonstration's set whose true reward"
        " u·Φ exceeds the demonstration's; beating_mass: those alternatives' share of the"
        " set's Eq. 3 partition function at the learner's beta (measured with the hidden"
        " participant; no learner sees it). To Eq. 3 such an alternative is evidence against"
        " the truth, so a learner whose sets hold more of it is pulled further from the truth:"
        " where Ours does not beat Noise, compare their beating_mass.</small></p>"
        "<p><small>rhat_max: the largest R-hat over the participants' posteriors; ess_min: the"
        " smallest bulk ESS; target_reached: cells whose ESS target was met; sampler_s and"
        " generate_s: mean seconds per participant cell for sampling and for building the"
        " choice sets.</small></p>"
        + "<details><summary>Error, Regret and sampler diagnostics per learner</summary>"
        + _html_table(show)
        + "</details>"
        + _truth_html(truths)
        + "<details><summary>every participant cell</summary>"
        + _html_table(_cell_rows(study))
        + "</details>"
    )


def _largest_kinds(row: Any) -> str:
    text = row.get("beating_by_kind", "") if hasattr(row, "get") else ""
    kinds = json.loads(text) if isinstance(text, str) and text else {}
    top = [f"{k} {v:.0%}" for k, v in list(kinds.items())[:2] if v >= 0.005]
    return f" ({', '.join(top)})" if top else ""


def _unmixed(row: Any, name: str) -> str:
    rhat, ess = float(row.get("rhat_max", math.nan)), float(row.get("ess_min", math.nan))
    if rhat <= CONVERGED_RHAT and ess >= CONVERGED_ESS:
        return ""
    whose = "Ours'" if name == "Ours" else f"{name}'s"
    return f"; {whose} chains did not converge (R-hat {rhat:.2f}, ESS {ess:.0f})"


def _why_not(summary: Any) -> str:
    """Per task setting where Ours' mean Error or Regret is not below a baseline's: the two
    learners' means with the beating-alternative diagnostics beside them (HTML list, '' when
    Ours is below both everywhere or the diagnostics are absent)."""
    import html

    if not len(summary) or "beating_mass" not in summary:
        return ""
    keys = [c for c in ("task", "task_params", "generators", "sampler") if c in summary]
    items = []
    for gkey, g in summary.groupby(keys, sort=True):
        by = g.set_index("method")
        if "ours" not in by.index:
            continue
        o = by.loc["ours"]
        for other in ("noise", "birl"):
            if other not in by.index:
                continue
            b = by.loc[other]
            worse = [
                label
                for metric, label in METRICS
                if not float(o[f"{metric}_mean"]) < float(b[f"{metric}_mean"])
            ]
            if not worse:
                continue
            head = gkey[0] if isinstance(gkey, tuple) else gkey
            sampler = f", sampler {g['sampler'].iloc[0]}" if "sampler" in g else ""
            name = "BIRL" if other == "birl" else "Noise"
            items.append(
                f"<li>{html.escape(str(head))}{html.escape(sampler)}: Ours' mean"
                f" {' and '.join(worse)} not below {name}'s (Error"
                f" {float(o['error_mean']):.3f} vs {float(b['error_mean']):.3f}, Regret"
                f" {float(o['regret_mean']):.3g} vs {float(b['regret_mean']):.3g});"
                " alternatives that beat the demonstration under the truth:"
                f" {float(o['beats_demo']):.1%} of Ours' sets, holding"
                f" {float(o['beating_mass']):.0%} of its partition function"
                + _largest_kinds(o)
                + ", against"
                f" {float(b['beats_demo']):.1%} / {float(b['beating_mass']):.0%} of {name}'s"
                + _unmixed(o, "Ours")
                + _unmixed(b, name)
                + "</li>"
            )
    if not items:
        return ""
    return (
        "<p><b>Where Ours is not ahead</b> (means over units; the claims table has the tests),"
        " with what each learner's sets hold:</p><ul>" + "".join(items) + "</ul>"
    )


def _cell_rows(study: Any) -> Any:
    cols = [
        "task",
        "truth",
        "participant",
        "n_demos",
        "method",
        "sampler",
        "sampler_method",
        "error",
        "regret",
        "rhat_max",
        "ess_min",
        "target_reached",
        "stopped_by",
        "num_draws",
        "sampler_s",
        "generate_s",
    ]
    keep = [c for c in cols if c in study.columns]
    order = [c for c in ("task", "truth", "participant", "method", "sampler") if c in keep]
    return study[keep].sort_values(order)


def resolved_sampler_options(sampler: str, given: dict[str, Any] | None) -> dict[str, Any]:
    """``given`` with :func:`choiceset.sample_posterior`'s defaults filled in (for reports);
    values chosen per problem are described in words."""
    from ...._continuous._api import _DEFAULTS, _WARMUP

    if sampler == "mh":
        base: dict[str, Any] = {
            "num_samples": 1000,
            "num_chains": 1,
            "warmup": _WARMUP["mh"],
            **_DEFAULTS["mh"],
        }
    else:
        base = {
            "num_samples": 1000,
            "num_chains": "by the cost of one evaluation (default_chains: 8 to 256)",
            "warmup": f"by method (imh {_WARMUP['imh']}, hmc {_WARMUP['hmc']})",
        }
    return {**base, **dict(given or {})}


def studies_hyperparameters(spec_dict: dict[str, Any]) -> dict[str, Any]:
    """The studies' settings for the manifest, the samplers' defaults filled in."""
    names = sorted({s for st in spec_dict.get("studies", []) for s in st.get("samplers", [])})
    given = spec_dict.get("sampler_options", {})
    return {
        "studies": spec_dict.get("studies", []),
        "sampler_options": {n: resolved_sampler_options(n, given.get(n)) for n in names},
    }
