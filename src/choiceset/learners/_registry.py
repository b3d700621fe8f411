"""Learner registry by name, :func:`register_learner`, and a one-call ``learn`` (private)."""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from .._choicesets import ChoiceSets
from .._discrete import DiscretePosterior, discrete_posterior
from .._errors import ConfigError, UnknownNameError
from .._threads import single_blas_thread
from ..tasks._protocol import Demonstration, SimulatedHuman, TaskModel
from ._alternatives import SCOPES, AlternativesFn
from ._builders import (
    ChoiceSetInfo,
    birl_fn,
    birl_optima_fn,
    build_birl,
    build_birl_optima,
    build_from,
    build_ideal,
    build_noise,
    build_ours,
    demo_features,
    ideal_fn,
    noise_fn,
    ours_fn,
)
from ._config import LearnerConfig

#: The built-in learners, in their fixed order.
BUILTIN_LEARNERS: tuple[str, ...] = ("ours", "noise", "birl", "birl-optima", "ideal", "ours-robust")

#: Random-stream purposes of :func:`~choiceset.learners.run_repetition`, spawned in this order
#: from the repetition's root SeedSequence (frozen: the built-in learners' streams never move).
#: ``ours-robust`` has no stream of its own: it uses Ours' alternatives.
PURPOSES: tuple[str, ...] = ("contexts", "human", "ours", "noise", "birl", "birl-optima", "ideal")

#: Likelihoods a learner can use: Eq. 3 (``"boltzmann"``) or the uncertain-membership model
#: of :func:`choiceset.robust_log_likelihood` (``"robust"``).
LIKELIHOODS: tuple[str, ...] = ("boltzmann", "robust")

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")


def name_hash(name: str) -> int:
    """A stable 32-bit hash of a learner name (sha256; Python's ``hash`` is salted)."""
    return int.from_bytes(hashlib.sha256(name.encode("utf-8")).digest()[:4], "little")


def stream_key(name: str) -> tuple[int, ...]:
    """Spawn-key suffix of learner ``name``'s stream under a repetition's root SeedSequence.

    Built-in learners keep their position in :data:`PURPOSES` (``(2,)`` .. ``(6,)``); any other
    learner gets ``(len(PURPOSES), name_hash(name))``: it depends on the name only, never on the
    registration order, and never collides with a built-in stream or its keyed children.
    """
    if name in PURPOSES:
        return (PURPOSES.index(name),)
    return (len(PURPOSES), name_hash(name))


@dataclass(frozen=True)
class Learner:
    """A named way to build Xi_R.

    Attributes:
        name: registry name (also the ``method`` column of result rows).
        alternatives: the per-demonstration function ``(AlternativesRequest) -> Alternatives``
            that both :func:`learn` and :func:`~choiceset.learners.run_repetition` call.
        scope: ``"demo"`` (depends on the demonstration; cached per (context, Xi_H index)) or
            ``"context"`` (depends only on the context; once per context, demo not shown).
        needs_human: ``True`` only for learners told Xi_H (Ideal): they alone may call
            ``request.human_choice_set()``.
        description: one line for reports and ``--help``.
        build: ``(demos, model, rng, config) -> (ChoiceSets, ChoiceSetInfo)``; for a learner
            with ``needs_human`` it is ``(demos, model, human, rng, config)``.
        stream: spawn-key suffix of its random stream (:func:`stream_key`).
        likelihood: ``"boltzmann"`` (Eq. 3) or ``"robust"`` (each alternative is in the
            person's set with probability ``config.inclusion``, marginalised; see
            :func:`choiceset.robust_log_likelihood`).
        alternatives_of: name of the learner whose alternatives (and random stream) this one
            reuses, so that two likelihoods are compared on the very same sets; ``None``: its
            own.
    """

    name: str
    alternatives: AlternativesFn
    scope: str
    needs_human: bool
    description: str
    build: Callable[..., tuple[ChoiceSets, ChoiceSetInfo]] = field(repr=False)
    stream: tuple[int, ...] = ()
    likelihood: str = "boltzmann"
    alternatives_of: str | None = None

    def posterior(
        self,
        demo_feats: np.ndarray,
        choice_sets: ChoiceSets,
        hypotheses: np.ndarray,
        rationality: float,
        config: LearnerConfig,
        prior: Any = None,
    ) -> DiscretePosterior:
        """The belief of this learner over ``hypotheses`` given its choice sets."""
        if self.likelihood == "robust":
            from .._robust import robust_discrete_posterior

            return robust_discrete_posterior(
                demo_feats,
                choice_sets,
                hypotheses,
                rationality,
                config.inclusion,
                config.inclusion_weights,
                prior=prior,
            )
        return discrete_posterior(demo_feats, choice_sets, hypotheses, rationality, prior=prior)


def _generic_build(
    name: str, fn: AlternativesFn, scope: str, needs_human: bool
) -> Callable[..., tuple[ChoiceSets, ChoiceSetInfo]]:
    if needs_human:

        def build_h(
            demos: Sequence[Demonstration],
            model: TaskModel,
            human: SimulatedHuman,
            rng: Any,
            config: LearnerConfig,
        ) -> tuple[ChoiceSets, ChoiceSetInfo]:
            return build_from(name, fn, demos, model, rng, config, scope=scope, human=human)

        return build_h

    def build(
        demos: Sequence[Demonstration], model: TaskModel, rng: Any, config: LearnerConfig
    ) -> tuple[ChoiceSets, ChoiceSetInfo]:
        return build_from(name, fn, demos, model, rng, config, scope=scope)

    return build


def _builtin(
    name: str,
    fn: AlternativesFn,
    build: Callable[..., tuple[ChoiceSets, ChoiceSetInfo]],
    scope: str,
    needs_human: bool,
    description: str,
) -> Learner:
    return Learner(name, fn, scope, needs_human, description, build, stream_key(name))


_REGISTRY: dict[str, Learner] = {
    "ours": _builtin(
        "ours",
        ours_fn,
        build_ours,
        "demo",
        False,
        "Algorithm 1: demo + noisy, sparse, consistent counterfactuals",
    ),
    "noise": _builtin(
        "noise", noise_fn, build_noise, "demo", False, "demo + noisy deformations (D-REX-like)"
    ),
    "birl": _builtin(
        "birl",
        birl_fn,
        build_birl,
        "context",
        False,
        "demo + broad random feasible set + planner optima",
    ),
    "birl-optima": _builtin(
        "birl-optima",
        birl_optima_fn,
        build_birl_optima,
        "context",
        False,
        "demo + the planner optimum per hypothesis",
    ),
    "ideal": _builtin(
        "ideal", ideal_fn, build_ideal, "demo", True, "the human's true choice set Xi_H"
    ),
    "ours-robust": Learner(
        "ours-robust",
        ours_fn,
        "demo",
        False,
        "Ours' choice sets, each alternative in the person's set with probability rho",
        _generic_build("ours-robust", ours_fn, "demo", False),
        stream_key("ours"),
        likelihood="robust",
        alternatives_of="ours",
    ),
}

#: All learners by name (a read-only live view): the built-ins in a fixed order, then the ones
#: added with :func:`register_learner`, in registration order.
LEARNERS: MappingProxyType[str, Learner] = MappingProxyType(_REGISTRY)


def register_learner(
    name: str,
    alternatives_fn: AlternativesFn,
    *,
    scope: str = "demo",
    needs_human: bool = False,
    description: str = "",
) -> Learner:
    """Add a learner usable by name in :func:`learn`, :func:`~choiceset.learners.run_repetition`
    and an experiment spec's ``learners = [...]``.

    Args:
        name: new name (letters, digits, ``_ . + -``); an existing name is a
            :class:`ConfigError` (unregister it first).
        alternatives_fn: ``(AlternativesRequest) -> Alternatives``, the alternatives of ONE
            demonstration (the demonstration itself is added as the first row by the caller).
        scope: ``"demo"`` (cached per demonstration) or ``"context"`` (depends only on the
            context; cached once per context and shown no demonstration).
        needs_human: the learner is told the simulated human's Xi_H
            (``request.human_choice_set()``); ``learn`` then requires ``human=``.
        description: one line for reports.

    Returns:
        the registered :class:`Learner`. Its random stream depends only on its name.

    For experiments run in worker processes (``jobs > 1``, Ray), register at import of a module
    listed in the spec's ``[experiment] plugins``, guarded by ``if name not in LEARNERS``.
    """
    if not isinstance(name, str) or not _NAME.match(name):
        raise ConfigError(
            f"learner name must be a non-empty string of letters, digits and _ . + -, got {name!r}"
        )
    if name in _REGISTRY:
        raise ConfigError(f"learner {name!r} is already registered")
    if not callable(alternatives_fn):
        raise ConfigError(f"learner {name!r}: alternatives_fn is not callable")
    if scope not in SCOPES:
        raise ConfigError(f"learner {name!r}: scope must be one of {SCOPES}, got {scope!r}")
    if not isinstance(needs_human, bool):
        raise ConfigError(f"learner {name!r}: needs_human must be a bool")
    if not isinstance(description, str):
        raise ConfigError(f"learner {name!r}: description must be a string")
    key = stream_key(name)
    clash = [m for m, lr in _REGISTRY.items() if lr.stream == key]
    if clash:  # a 32-bit sha256 prefix collision: vanishingly rare, but never silent
        raise ConfigError(f"learner {name!r} would share a random stream with {clash[0]!r}")
    learner = Learner(
        name,
        alternatives_fn,
        scope,
        needs_human,
        description,
        _generic_build(name, alternatives_fn, scope, needs_human),
        key,
    )
    _REGISTRY[name] = learner
    return learner


def unregister_learner(name: str) -> None:
    """Remove a learner added with :func:`register_learner` (built-ins cannot be removed)."""
    if name in BUILTIN_LEARNERS:
        raise ConfigError(f"built-in learner {name!r} cannot be unregistered")
    get_learner(name)
    del _REGISTRY[name]


def get_learner(name: str) -> Learner:
    """The learner registered as ``name``; :class:`UnknownNameError` names the known ones."""
    if not isinstance(name, str) or name not in _REGISTRY:
        raise UnknownNameError(f"unknown learner {name!r}; known learners: {', '.join(_REGISTRY)}")
    return _REGISTRY[name]


@dataclass(frozen=True)
class LearnResult:
    """A learner's belief. ``posterior`` over ``model.hypotheses``; ``choice_sets`` Xi_R."""

    posterior: DiscretePosterior
    choice_sets: ChoiceSets
    info: ChoiceSetInfo


def build_sets(
    learner: Learner,
    demos: Sequence[Demonstration],
    model: TaskModel,
    rng: Any,
    cfg: LearnerConfig,
    human: SimulatedHuman | None = None,
) -> tuple[ChoiceSets, ChoiceSetInfo]:
    """``learner``'s choice sets for ``demos``: ``human`` is required for a learner with
    ``needs_human`` (Ideal) and refused for every other learner."""
    if learner.needs_human:
        if human is None:
            raise ConfigError(f"learner {learner.name!r} needs the simulated human (human=...)")
        return learner.build(demos, model, human, rng, cfg)
    if human is not None:
        raise ConfigError(f"learner {learner.name!r} must not be given the human")
    return learner.build(demos, model, rng, cfg)


@single_blas_thread
def learn(
    name: str,
    demos: Sequence[Demonstration],
    model: TaskModel,
    rationality: float,
    rng: Any,
    config: LearnerConfig | dict[str, Any] | None = None,
    *,
    human: SimulatedHuman | None = None,
    prior: Any = None,
) -> LearnResult:
    """Build learner ``name``'s choice sets and update the discrete belief (Eq. 4).

    ``human`` must be given for a learner with ``needs_human`` (``"ideal"``) and is refused for
    every other learner.
    """
    learner = get_learner(name)
    cfg = LearnerConfig.from_dict(config) if not isinstance(config, LearnerConfig) else config
    cs, info = build_sets(learner, demos, model, rng, cfg, human)
    feats = demo_features(demos, model)
    post = learner.posterior(feats, cs, np.asarray(model.hypotheses), rationality, cfg, prior)
    return LearnResult(post, cs, info)
