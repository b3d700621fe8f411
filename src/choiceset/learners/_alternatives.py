"""The per-demonstration interface every learner implements (private).

A learner is one function ``alternatives_fn(request) -> Alternatives``: given ONE demonstration
(or, for a context-scoped learner, only its context) it returns the alternatives that learner
puts next to the demonstration in Xi_R. The demonstration itself is added as the set's first row
by the caller (the paper's xi in Xi_R), so the function returns only the *other* rows.

The same function drives :func:`~choiceset.learners.learn` / the ``build_*`` functions (one call
per demonstration) and :func:`~choiceset.learners.run_repetition` (one call per cache key,
reused across rationalities).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._errors import ConfigError, NonFiniteError, ShapeError
from ..tasks._protocol import Demonstration, Rollouts, TaskModel
from ._config import LearnerConfig

#: Timing buckets of :func:`~choiceset.learners.run_repetition` (``RepetitionResult.timings``).
TIMING_KEYS: tuple[str, ...] = ("simulate", "generate", "plan", "infer")

#: Cache scopes of a learner's alternatives: ``"demo"`` (depends on the demonstration: cached
#: by (learner, context, Xi_H index)) or ``"context"`` (depends only on the context: once per
#: context; the function is not shown the demonstration).
SCOPES: tuple[str, ...] = ("demo", "context")


@dataclass(frozen=True)
class Alternatives:
    """The alternatives of ONE demonstration (the demonstration itself not included).

    Attributes:
        features: ``(n, k)`` float64 feature rows, ``n >= 0``, finite.
        counts: kind -> number of rows of that kind (e.g. ``{"noisy": 15, "sparse": 4}``); the
            counts add up to ``n`` and the rows are grouped by kind in this order (the first
            ``counts[first kind]`` rows are of the first kind, ...). Default:
            ``{"alternative": n}``. Kinds show up in
            :class:`~choiceset.learners.ChoiceSetInfo` (``"demo"`` is reserved).
    """

    features: np.ndarray
    counts: Mapping[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        f = np.asarray(self.features, dtype=np.float64)
        if f.ndim != 2:
            raise ShapeError(f"Alternatives.features must be (n, k), got shape {f.shape}")
        if not np.all(np.isfinite(f)):
            raise NonFiniteError("Alternatives.features contains NaN or inf")
        counts = dict(self.counts) if self.counts else {"alternative": f.shape[0]}
        out: dict[str, int] = {}
        for kind, c in counts.items():
            if not isinstance(kind, str) or not kind or kind == "demo":
                raise ConfigError(f"Alternatives.counts: bad kind {kind!r} ('demo' is reserved)")
            if isinstance(c, bool) or int(c) != c or int(c) < 0:
                raise ConfigError(f"Alternatives.counts[{kind!r}] must be an integer >= 0")
            out[kind] = int(c)
        if sum(out.values()) != f.shape[0]:
            raise ShapeError(
                f"Alternatives.counts add up to {sum(out.values())}, features have "
                f"{f.shape[0]} rows"
            )
        f = f.copy() if f is self.features else f
        f.setflags(write=False)
        object.__setattr__(self, "features", f)
        object.__setattr__(self, "counts", out)

    @property
    def row_kinds(self) -> np.ndarray:
        """``(n,)`` the kind of every row: rows are grouped by kind in the order of ``counts``."""
        return np.repeat(np.array(list(self.counts), dtype=object), list(self.counts.values()))

    @classmethod
    def from_rollouts(cls, r: Rollouts, kind: str | None = None) -> Alternatives:
        """From a :class:`~choiceset.tasks.Rollouts`: all rows of ``kind``, or (``None``)
        counted by the ``meta["generator"]`` labels (``"alternative"`` when there are none)."""
        if kind is not None:
            return cls(r.features, {kind: len(r)})
        labels = np.asarray([str(x) for x in r.meta.get("generator", ["alternative"] * len(r))])
        counts: dict[str, int] = {}
        for lab in labels:
            counts[lab] = counts.get(lab, 0) + 1
        order = np.concatenate(
            [np.flatnonzero(labels == lab) for lab in counts] or [np.zeros(0, np.int64)]
        )
        return cls(r.features[order], counts)  # rows grouped by kind (see ``row_kinds``)


class _Clock:
    """Seconds per timing bucket; nested :meth:`timed` blocks are not double counted.

    ``spent`` holds wall seconds per bucket of :data:`TIMING_KEYS` and, under ``cpu_<bucket>``,
    the CPU seconds of the calling thread in it (``time.thread_time``: what the bucket cost on
    a loaded machine, without the time the thread waited for a core)."""

    def __init__(self) -> None:
        self.spent: dict[str, float] = dict.fromkeys(TIMING_KEYS, 0.0)
        self.spent.update(dict.fromkeys((f"cpu_{k}" for k in TIMING_KEYS), 0.0))
        self._children: list[tuple[float, float]] = []

    @contextmanager
    def timed(self, bucket: str) -> Iterator[None]:
        if bucket not in TIMING_KEYS:
            raise ConfigError(f"unknown timing bucket {bucket!r} (known: {', '.join(TIMING_KEYS)})")
        self._children.append((0.0, 0.0))
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            yield
        finally:
            elapsed, cpu = time.perf_counter() - t0, time.thread_time() - c0
            inner, inner_cpu = self._children.pop()
            self.spent[bucket] += elapsed - inner
            self.spent[f"cpu_{bucket}"] += cpu - inner_cpu
            if self._children:
                w, c = self._children[-1]
                self._children[-1] = (w + elapsed, c + cpu)


@dataclass(frozen=True, eq=False)
class AlternativesRequest:
    """What a learner's ``alternatives_fn`` may use for ONE demonstration.

    Attributes:
        learner: the learner's registered name.
        model: the robot's :class:`~choiceset.tasks.TaskModel`.
        context: ``(c,)`` the context (world) the demonstration was given in.
        index: the context's index (``j`` in a repetition, the demo's index in ``learn``);
            pass it as ``source=`` to the generators.
        demo: the :class:`~choiceset.tasks.Demonstration`; ``None`` for scope ``"context"``.
        demo_features: ``(k,)`` its feature row (the set's first row); ``None`` for ``"context"``.
        rng: the learner's own stream for this cache key (see :func:`run_repetition`).
        config: the :class:`~choiceset.learners.LearnerConfig` (generators resolved).
        human_set_size: |Xi_H| in this context when the caller knows it (``run_repetition``),
            else ``None``; BIRL sizes its random set with it. Only a size, never the set.
    """

    learner: str
    model: TaskModel
    context: np.ndarray
    index: int
    demo: Demonstration | None
    demo_features: np.ndarray | None
    rng: np.random.Generator
    config: LearnerConfig
    human_set_size: int | None = None
    _human_set: Callable[[], Rollouts] | None = field(default=None, repr=False)
    _clock: _Clock = field(default_factory=_Clock, repr=False)
    _shared: dict[Any, Any] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        ctx = np.array(self.context, dtype=np.float64)  # a copy: the caller's stays intact
        if ctx.ndim != 1:
            raise ShapeError(f"AlternativesRequest.context must be (c,), got shape {ctx.shape}")
        ctx.setflags(write=False)
        object.__setattr__(self, "context", ctx)
        if (self.demo is None) != (self.demo_features is None):
            raise ShapeError("AlternativesRequest: demo and demo_features go together")
        if isinstance(self.index, bool) or int(self.index) != self.index or self.index < 0:
            raise ShapeError(f"AlternativesRequest.index must be an int >= 0, got {self.index!r}")

    def human_choice_set(self) -> Rollouts:
        """The simulated human's true Xi_H in this context; only for ``needs_human`` learners."""
        if self._human_set is None:
            raise ConfigError(
                f"learner {self.learner!r} asked for the human's choice set but is not "
                "registered with needs_human=True"
            )
        return self._human_set()

    def timed(self, bucket: str) -> Any:
        """Context manager: time spent inside goes to ``bucket`` (one of :data:`TIMING_KEYS`);
        the rest of the function's time is ``"generate"``. E.g. planner calls are ``"plan"``."""
        return self._clock.timed(bucket)

    def shared(self, key: str, fn: Callable[[], Any]) -> Any:
        """``fn()`` computed once per (``key``, context) and shared by every learner of the
        same call (e.g. the planner optima that BIRL and BIRL-optima both use). ``fn`` must
        depend only on the model and the context, never on ``rng`` or the demonstration."""
        k = (str(key), self.index)
        if k not in self._shared:
            self._shared[k] = fn()
        return self._shared[k]


AlternativesFn = Callable[[AlternativesRequest], Alternatives]


def call_alternatives(
    fn: AlternativesFn, request: AlternativesRequest, k: int, clock: _Clock
) -> Alternatives:
    """Run ``fn`` on ``request`` with its time in ``clock`` (default bucket ``"generate"``)
    and check what it returned: an :class:`Alternatives` with ``k`` feature columns."""
    with clock.timed("generate"):
        out = fn(request)
    if not isinstance(out, Alternatives):
        raise ConfigError(
            f"learner {request.learner!r}: the alternatives function must return an "
            f"Alternatives, got {type(out).__name__}"
        )
    if out.features.shape[1] != k and out.features.shape[0] > 0:
        raise ShapeError(
            f"learner {request.learner!r}: alternatives have {out.features.shape[1]} feature "
            f"columns, the task has {k}"
        )
    return out
