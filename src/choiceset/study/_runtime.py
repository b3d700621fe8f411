"""What the server computes for a study: contexts, scenes, rollouts and learning (private).

* Contexts: each task's demonstration and replay contexts are the study file's, or drawn once
  from the study seed (``SeedSequence(seed, spawn_key=(task, 0 | 1))``), the same for every
  participant, so ratings compare learners on equal footing; the practice run's context is
  drawn from ``(task, 4)``.
* Scenes: a JSON description of one task in one context for the browser's renderer. The
  generic part comes from the task's model (horizon, input bounds, the 2-DoF stick mapping and,
  for affine dynamics, ``G`` and ``c0`` so the page can preview the motion without a round
  trip); a scene builder registered for the task id's prefix adds what its renderer draws
  (:func:`register_scene`). A task without a builder is drawn by the generic renderer, a 2-D
  projection of the first two state coordinates.
* Rollouts: the server recomputes every recorded trajectory with ``task.model.rollout`` from
  the participant's inputs; the browser's preview is never trusted.
* Learning: each learner learns from the participant's demonstrations of a task with
  ``choiceset.learners.learn`` at the study's rationality; the learned behaviour is the robot
  planner's optimum, ``robot_model(model).plan(w, context)``, in each replay context, for the
  posterior-mean weights (``[replay] posterior = "mean"``) or a posterior draw (``"draw"``).
  Seeds: ``SeedSequence(seed, spawn_key=(task, 2, participant seq, learner index))``; posterior
  draw k ``(task, 3, participant seq, learner index, k)``.
* Check: two behaviours' separation is the largest distance between the same drawn point of
  the two (the trace's ``path``, ``tip`` and ``cup_top``, or the first two state coordinates)
  at the same step, over the points, steps and replay contexts, divided by the view's extent;
  below ``[replay] threshold`` the two robots are indistinguishable, and
  ``on_indistinguishable`` says what happens.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._errors import ConfigError, ShapeError
from ..tasks import Demonstration, Task, TaskModel, make, robot_model
from ._config import StudyConfig

__all__ = ["SCENES", "StudyRuntime", "register_scene"]

SceneBuilder = Callable[[TaskModel, np.ndarray], dict[str, Any]]
TraceBuilder = Callable[[TaskModel, np.ndarray], dict[str, Any]]

#: Scene builders by task id prefix (the longest matching prefix wins).
SCENES: dict[str, SceneBuilder] = {}
#: Trace builders by the same prefixes: extra JSON fields for every rolled-out state sequence.
TRACES: dict[str, TraceBuilder] = {}


def register_scene(
    prefix: str, builder: SceneBuilder, *, trace: TraceBuilder | None = None
) -> None:
    """Register the scene builder (and the browser renderer of the same name) for task ids
    starting with ``prefix``; the builder returns the extra fields its renderer draws.
    ``trace(model, states)`` (optional) returns extra fields sent with every ``(n, d)`` state
    sequence the server rolls out for the task (previews, demonstrations, replays), e.g. a
    projection of the states the renderer draws."""
    if not isinstance(prefix, str) or not prefix:
        raise ConfigError(f"a scene prefix must be a non-empty string, got {prefix!r}")
    if trace is not None and not callable(trace):
        raise ConfigError(f"a scene trace must be callable, got {trace!r}")
    SCENES[prefix] = builder
    if trace is None:
        TRACES.pop(prefix, None)
    else:
        TRACES[prefix] = trace


def _lavaworld_scene(model: TaskModel, context: np.ndarray) -> dict[str, Any]:
    params = getattr(model, "params", None)
    start = np.asarray(model.rollout(np.zeros((1, model.horizon, 2)), context)[0, 0])
    goal = np.asarray(model.rollout(np.zeros((1, model.horizon, 2)), context)[0, -1])
    return {
        "start": start.tolist(),
        "goal": goal.tolist(),
        "lava": np.asarray(context, dtype=np.float64).tolist(),
        "lava_radius": float(getattr(params, "lava_distance_unit", 0.3)) / 3.0,
        "bounds": [[-0.25, 1.25], [-0.25, 1.25]],
    }


register_scene("lavaworld", _lavaworld_scene)


def renderer_for(task_id: str) -> str:
    """The renderer (scene builder) key of a task id: its longest registered prefix."""
    best = ""
    for prefix in SCENES:
        if task_id.startswith(prefix) and len(prefix) > len(best):
            best = prefix
    return best or "generic"


@dataclass
class _TaskRuntime:
    task: Task
    contexts: np.ndarray  # (N, c)
    replay_contexts: np.ndarray  # (R, c)
    practice_context: np.ndarray  # (c,) the unrecorded practice run's


class StudyRuntime:
    """The study's tasks made once, with their contexts; thread-safe (read-only after init)."""

    def __init__(self, config: StudyConfig) -> None:
        self.config = config
        self.tasks: list[_TaskRuntime] = []
        for i, t in enumerate(config.tasks):
            task = make(t.id, **t.params)
            ctx = self._contexts(task, t.contexts, t.demonstrations, (i, 0))
            rep = self._contexts(task, t.replay_contexts, t.replays, (i, 1))
            practice = self._contexts(task, None, 1, (i, 4))[0]
            self.tasks.append(_TaskRuntime(task, ctx, rep, practice))
        self._extents: dict[tuple[int, int], float] = {}

    def _contexts(self, task: Task, given: Any, n: int, key: tuple[int, int]) -> np.ndarray:
        if given is not None:
            out = np.asarray(given, dtype=np.float64)
        else:
            rng = np.random.default_rng(np.random.SeedSequence(self.config.seed, spawn_key=key))
            out = np.asarray(task.sample_contexts(n, rng), dtype=np.float64)
        out.setflags(write=False)
        return out

    def minutes(self) -> float:
        """The study's length: ``[study] minutes`` if given, else the estimate (docs/study.md,
        "Duration"), rounded up to whole minutes."""
        if self.config.minutes is not None:
            return float(self.config.minutes)
        total = 0.0
        n = len(self.config.learners)
        for i, t in enumerate(self.config.tasks):
            run_s = int(self.model(i).horizon) * t.step_ms / 1000.0
            one = run_s + 10.0  # a run, starting it and looking at it
            total += 30.0  # instructions
            total += one if t.practice else 0.0
            total += t.demonstrations * one * (1.0 + 0.5 * t.redos)  # half the redos used
            total += 10.0  # learning
            per_robot = run_s / 2 + 10.0 + 8.0 * len(self.config.scales)
            total += n * (per_robot + (15.0 if self.config.comments else 0.0))
        return float(max(1, int(np.ceil(total / 60.0))))

    def model(self, task: int) -> TaskModel:
        return self.tasks[task].task.model

    # ------------------------------------------------------------------ scenes
    def scene(self, task: int, context: np.ndarray) -> dict[str, Any]:
        """The JSON scene of ``task`` in ``context`` (see the module doc)."""
        t = self.config.tasks[task]
        model = self.model(task)
        lin = model.linear_dynamics(context)
        lo, hi = np.asarray(model.input_low), np.asarray(model.input_high)
        scene: dict[str, Any] = {
            "task_id": t.id,
            "renderer": renderer_for(t.id),
            "horizon": int(model.horizon),
            "input_dim": int(model.input_dim),
            "state_dim": int(model.state_dim),
            "input_low": lo.tolist(),
            "input_high": hi.tolist(),
            "context": np.asarray(context).tolist(),
            "step_ms": t.step_ms,
            "display": t.view,  # "2d", or "3d" (the arm's three.js view)
            # stick axis 0 (right = +) drives input 0, axis 1 (up = +, the Gamepad API's y
            # grows downwards) drives input 1; a deflection d in [-1, 1] sends mid + d * half.
            "stick": {"axes": [0, 1], "sign": [1.0, -1.0], "dead_zone": 0.15},
            "dynamics": {"kind": "server"}
            if lin is None
            else {"kind": "linear", "G": lin[0].tolist(), "c0": lin[1].tolist()},
        }
        builder = SCENES.get(scene["renderer"])
        if builder is not None:
            scene.update(builder(model, context))
        else:  # the reach of constant inputs at the box's centre and corners
            corners = np.array([(lo + hi) / 2, lo, hi, [lo[0], hi[1]], [hi[0], lo[1]]])
            u = np.repeat(corners[:, None, :], model.horizon, axis=1)
            states = np.asarray(model.rollout(u, context))
            scene["bounds"] = _bounds(states[..., :2].reshape(-1, 2))
        return scene

    def trace(self, task: int, states: Any) -> dict[str, Any]:
        """The registered trace's fields of ``(n, d)`` states of ``task`` (``{}`` if none)."""
        fn = TRACES.get(renderer_for(self.config.tasks[task].id))
        return {} if fn is None else fn(self.model(task), np.asarray(states, dtype=np.float64))

    # ------------------------------------------------------------------ rollouts
    def check_inputs(self, task: int, inputs: Any, *, prefix: bool = False) -> np.ndarray:
        """``(T, 2)`` float64 inputs within the task's bounds (``prefix``: at most T rows)."""
        model = self.model(task)
        try:
            u = np.asarray(inputs, dtype=np.float64)
        except (TypeError, ValueError):
            raise ShapeError("inputs must be a list of [u0, u1] number pairs") from None
        if prefix and u.size == 0:
            u = u.reshape(0, int(model.input_dim))
        t_len = int(model.horizon)
        rows_ok = 0 <= u.shape[0] <= t_len if prefix and u.ndim == 2 else u.shape[:1] == (t_len,)
        if u.ndim != 2 or u.shape[1] != model.input_dim or not rows_ok:
            want = f"at most {t_len}" if prefix else f"{t_len}"
            raise ShapeError(
                f"inputs must have shape ({want}, {model.input_dim}), got {list(u.shape)}"
            )
        if not np.all(np.isfinite(u)):
            raise ShapeError("inputs must be finite numbers")
        lo, hi = np.asarray(model.input_low), np.asarray(model.input_high)
        tol = 1e-9 * np.maximum(1.0, np.abs(hi - lo))
        if np.any(u < lo - tol) or np.any(u > hi + tol):
            raise ShapeError(f"inputs must lie within the interface's bounds [{lo}, {hi}]")
        return np.clip(u, lo, hi)

    def rollout(self, task: int, inputs: np.ndarray, context: np.ndarray) -> np.ndarray:
        """``(T + 1, d)`` states of ``(T, m)`` inputs (a shorter prefix is padded with the
        interface's neutral input and the matching prefix of states returned)."""
        model = self.model(task)
        t_len = int(model.horizon)
        lo, hi = np.asarray(model.input_low), np.asarray(model.input_high)
        full = np.broadcast_to((lo + hi) / 2, (t_len, model.input_dim)).copy()
        full[: inputs.shape[0]] = inputs
        states = np.asarray(model.rollout(full[None], context))[0]
        return states[: inputs.shape[0] + 1]

    # ------------------------------------------------------------------ learning
    #: Trace fields that are points the views draw of the robot and what it holds.
    DRAWN_POINTS = ("path", "tip", "cup_top")

    def positions(self, task: int, states: Any) -> np.ndarray:
        """``(n, k, p)`` the k points a view draws of ``(n, d)`` states: the trace's ``path``
        (the arm's tool), ``tip`` (the trash's tip) and ``cup_top`` (the cup's rim) when the
        task's trace has them, else the first two state coordinates (k = 1)."""
        x = np.asarray(states, dtype=np.float64)
        tr = self.trace(task, x)
        pts = [np.asarray(tr[k], dtype=np.float64) for k in self.DRAWN_POINTS if k in tr]
        return np.stack(pts, axis=1) if pts else x[:, None, :2]

    def extent(self, task: int, replay: int) -> float:
        """The larger side of the scene's ``bounds`` in replay context ``replay``."""
        key = (task, replay)
        if key not in self._extents:
            b = np.asarray(self.scene(task, self.tasks[task].replay_contexts[replay])["bounds"])
            self._extents[key] = float(np.max(b[:, 1] - b[:, 0]))
        return self._extents[key]

    def separation(self, task: int, a: list[dict[str, Any]], b: list[dict[str, Any]]) -> float:
        """Two behaviours' distance: the largest distance between the same drawn point of the
        two at the same step, over the points, steps and replay contexts, over the view's
        extent."""
        out = 0.0
        for r, (ra, rb) in enumerate(zip(a, b, strict=True)):
            pa, pb = self.positions(task, ra["states"]), self.positions(task, rb["states"])
            d = float(np.max(np.linalg.norm(pa - pb, axis=-1))) / self.extent(task, r)
            out = max(out, d)
        return out

    def _plan(self, task: int, weights: np.ndarray) -> list[dict[str, Any]]:
        robot = robot_model(self.model(task))
        replays = []
        for ctx in self.tasks[task].replay_contexts:
            u = np.asarray(robot.plan(weights, ctx))
            x = np.asarray(robot.rollout(u[None], ctx))[0]
            replays.append({"context": ctx.tolist(), "inputs": u.tolist(), "states": x.tolist()})
        return replays

    def _draw(
        self, task: int, seq: int, j: int, k: int, probs: np.ndarray
    ) -> tuple[np.ndarray, int]:
        """Posterior draw ``k`` of learner ``j``: a hypothesis with its posterior probability
        (seed ``(task, 3, seq, j, k)``); returns its weights and index."""
        rng = np.random.default_rng(
            np.random.SeedSequence(self.config.seed, spawn_key=(task, 3, seq, j, k))
        )
        idx = int(rng.choice(len(probs), p=probs / probs.sum()))
        return np.asarray(self.model(task).hypotheses[idx], dtype=np.float64), idx

    def check_rows(self, task: int, rows: list[dict[str, Any]]) -> dict[str, Any]:
        """Pairwise separations of the rows' replays and the pairs below the threshold."""
        thr = self.config.replay.threshold
        pairs = []
        for a in range(len(rows)):
            for b in range(a + 1, len(rows)):
                d = self.separation(task, rows[a]["replays"], rows[b]["replays"])
                pairs.append(
                    {
                        "learners": [rows[a]["learner"], rows[b]["learner"]],
                        "positions": [rows[a]["position"], rows[b]["position"]],
                        "distance": d,
                        "indistinguishable": bool(d < thr),
                    }
                )
        return {"threshold": thr, "pairs": pairs}

    def warm(self, task: int) -> float:
        """Learn once from neutral demonstrations of ``task`` (the interface's neutral input in
        every demonstration context) and discard the result; returns the seconds it took.

        The first learning of a fresh interpreter pays for what later ones find ready: the
        lazily loaded code and the models' deterministic caches, e.g. the planner's optima in
        the demonstration contexts (the same for every participant), which BIRL compares
        with. A server runs this before its first participant's job (off the request
        thread), so the job at the head of the queue, and every one behind it, does not
        wait for it. The caches hold only deterministic results: the learned numbers are the
        same with or without it."""
        t0 = time.perf_counter()
        model = self.model(task)
        lo, hi = np.asarray(model.input_low), np.asarray(model.input_high)
        u = np.broadcast_to((lo + hi) / 2, (int(model.horizon), int(model.input_dim))).copy()
        demos = [
            {"context": ctx.tolist(), "inputs": u.tolist(), "states": self.rollout(task, u, ctx)}
            for ctx in self.tasks[task].contexts
        ]
        self.learn(task, 0, list(range(len(self.config.learners))), demos)
        return time.perf_counter() - t0

    def learn(
        self, task: int, seq: int, order: list[int], demos: list[dict[str, Any]]
    ) -> tuple[list[dict[str, Any]], dict[str, Any]]:
        """Every learner's belief and replays from one participant's demonstrations of
        ``task``, and the check of their replays (pure: the same demonstrations, seed and
        participant number give the same rows and check).

        The replay of a learner is planned for its posterior mean (``[replay] posterior =
        "mean"``) or for draw 0 of its posterior (``"draw"``). The check's ``action`` is the
        study's ``on_indistinguishable``; with ``"redraw"`` every robot in an indistinguishable
        pair is re-planned from posterior draws 1, 2, ... until no pair is indistinguishable
        or ``redraws`` attempts are spent (the rows then keep the last attempt's plans).

        The same as :meth:`learn_one` for every position, then :meth:`finish` (what a server
        computes one learner at a time)."""
        rows = [self.learn_one(task, seq, pos, j, demos) for pos, j in enumerate(order)]
        return self.finish(task, seq, rows)

    def _learn_rng(self, task: int, seq: int, j: int) -> np.random.Generator:
        key = (task, 2, seq, j)
        return np.random.default_rng(np.random.SeedSequence(self.config.seed, spawn_key=key))

    def prefetch(
        self, task: int, seq: int, j: int, demos: list[dict[str, Any]], memo: dict[str, Any]
    ) -> dict[str, Any]:
        """Learner ``j``'s alternatives of the demonstrations recorded so far, kept in ``memo``
        (:func:`~choiceset.learners.alternatives_memo`; those already in it are not
        computed again); returns ``memo``. A server runs this between a participant's
        demonstrations, so that :meth:`learn_one` with the same memo after the last one
        computes only the last demonstration's alternatives: the same rows as without it
        (each demonstration's alternatives depend on it, its context and its own child of
        the seed ``(task, 2, seq, j)`` only)."""
        from ..learners import LearnerConfig, alternatives_memo, get_learner
        from ..learners._registry import build_sets

        cfg = self.config
        model = self.model(task)
        ds = [Demonstration(d["context"], d["inputs"], d["states"]) for d in demos]
        lcfg = LearnerConfig.from_dict(cfg.learner_config)
        learner = get_learner(cfg.learners[j].name)
        if ds and not learner.needs_human:
            with alternatives_memo(memo):
                build_sets(learner, ds, model, self._learn_rng(task, seq, j), lcfg)
        return memo

    def learn_one(
        self,
        task: int,
        seq: int,
        position: int,
        j: int,
        demos: list[dict[str, Any]],
        memo: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Learner ``j``'s row at ``position``: its belief from the demonstrations and its
        replays (seed ``(task, 2, seq, j)``: the same whatever else is learned, and when);
        the row is final unless :meth:`finish` redraws it (``on_indistinguishable =
        "redraw"``). ``memo``: the alternatives :meth:`prefetch` kept (the same rows)."""
        from ..learners import alternatives_memo, learn

        cfg = self.config
        model = self.model(task)
        ds = [Demonstration(d["context"], d["inputs"], d["states"]) for d in demos]
        hyp = np.asarray(model.hypotheses, dtype=np.float64)
        entry = cfg.learners[j]
        t0 = time.perf_counter()
        rng = self._learn_rng(task, seq, j)
        kept = alternatives_memo(memo) if memo is not None else contextlib.nullcontext()
        with kept:
            res = learn(entry.name, ds, model, cfg.rationality, rng, cfg.learner_config)
        probs = np.asarray(res.posterior.probs, dtype=np.float64)
        weights = probs @ hyp
        if cfg.replay.posterior == "draw":
            plan_w, idx = self._draw(task, seq, j, 0, probs)
            plan = {"source": "draw", "draw": 0, "hypothesis": idx}
        else:
            plan_w, plan = weights, {"source": "mean"}
        plan["weights"] = plan_w.tolist()
        return {
            "learner": entry.name,
            "position": position,
            "probs": probs.tolist(),
            "weights": weights.tolist(),
            "replays": self._plan(task, plan_w),
            "plan": plan,
            "seconds": time.perf_counter() - t0,
            "_j": j,
        }

    def finish(
        self, task: int, seq: int, rows: list[dict[str, Any]]
    ) -> tuple[list[dict[str, Any]], dict[str, Any]]:
        """The check of the rows' replays (in position order, from :meth:`learn_one`) and,
        with ``on_indistinguishable = "redraw"``, the redrawn plans (see :meth:`learn`)."""
        cfg = self.config
        rows = [dict(r) for r in rows]
        check = self.check_rows(task, rows)
        flagged_first = any(p["indistinguishable"] for p in check["pairs"])
        attempts = 0
        if flagged_first and cfg.replay.on_indistinguishable == "redraw":
            for k in range(1, cfg.replay.redraws + 1):
                involved = {
                    pos for p in check["pairs"] if p["indistinguishable"] for pos in p["positions"]
                }
                for pos in sorted(involved):
                    r = rows[pos]
                    t0 = time.perf_counter()
                    w, idx = self._draw(task, seq, r["_j"], k, np.asarray(r["probs"]))
                    r["replays"] = self._plan(task, w)
                    r["plan"] = {
                        "source": "draw",
                        "draw": k,
                        "hypothesis": idx,
                        "weights": w.tolist(),
                    }
                    r["seconds"] += time.perf_counter() - t0
                attempts = k
                check = self.check_rows(task, rows)
                if not any(p["indistinguishable"] for p in check["pairs"]):
                    break
        for r in rows:
            del r["_j"]
        still = any(p["indistinguishable"] for p in check["pairs"])
        check.update(
            action=cfg.replay.on_indistinguishable,
            posterior=cfg.replay.posterior,
            indistinguishable_first=flagged_first,
            indistinguishable=still,
            redraws=attempts,
            excluded=bool(still and cfg.replay.on_indistinguishable == "exclude"),
        )
        return rows, check


def _bounds(xy: np.ndarray) -> list[list[float]]:
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    pad = 0.1 * max(float(np.max(hi - lo)), 1e-6)
    return [[float(lo[0] - pad), float(hi[0] + pad)], [float(lo[1] - pad), float(hi[1] + pad)]]
