"""Learner registry by name, and a one-call ``learn`` (private)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from .._choicesets import ChoiceSets
from .._discrete import DiscretePosterior, discrete_posterior
from .._errors import ConfigError, UnknownNameError
from ..tasks._protocol import Demonstration, SimulatedHuman, TaskModel
from ._builders import (
    ChoiceSetInfo,
    build_birl,
    build_birl_optima,
    build_ideal,
    build_noise,
    build_ours,
    demo_features,
)
from ._config import LearnerConfig


@dataclass(frozen=True)
class Learner:
    """A named way to build Xi_R.

    Attributes:
        name: registry name.
        build: ``(demos, model, rng, config) -> (ChoiceSets, ChoiceSetInfo)``; for the one learner
            with ``needs_human`` it is ``(demos, model, human, rng, config)``.
        needs_human: ``True`` only for Ideal, the hypothetical learner that is told Xi_H.
        description: one line for reports and ``--help``.
    """

    name: str
    build: Callable[..., tuple[ChoiceSets, ChoiceSetInfo]]
    needs_human: bool
    description: str


#: All learners, in a fixed order (this order also fixes the random streams of run_repetition;
#: new learners are appended, never inserted).
LEARNERS: MappingProxyType[str, Learner] = MappingProxyType(
    {
        "ours": Learner(
            "ours",
            build_ours,
            False,
            "Algorithm 1: demo + noisy, sparse, consistent counterfactuals",
        ),
        "noise": Learner("noise", build_noise, False, "demo + noisy deformations (D-REX-like)"),
        "birl": Learner(
            "birl", build_birl, False, "demo + broad random feasible set + planner optima"
        ),
        "birl-optima": Learner(
            "birl-optima", build_birl_optima, False, "demo + the planner optimum per hypothesis"
        ),
        "ideal": Learner("ideal", build_ideal, True, "the human's true choice set Xi_H"),
    }
)


def get_learner(name: str) -> Learner:
    """The learner registered as ``name``; :class:`UnknownNameError` names the known ones."""
    if not isinstance(name, str) or name not in LEARNERS:
        raise UnknownNameError(f"unknown learner {name!r}; known learners: {', '.join(LEARNERS)}")
    return LEARNERS[name]


@dataclass(frozen=True)
class LearnResult:
    """A learner's belief. ``posterior`` over ``model.hypotheses``; ``choice_sets`` Xi_R."""

    posterior: DiscretePosterior
    choice_sets: ChoiceSets
    info: ChoiceSetInfo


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

    ``human`` must be given for ``"ideal"`` and is refused for every other learner.
    """
    learner = get_learner(name)
    cfg = LearnerConfig.from_dict(config) if not isinstance(config, LearnerConfig) else config
    if learner.needs_human:
        if human is None:
            raise ConfigError(f"learner {name!r} needs the simulated human (human=...)")
        cs, info = learner.build(demos, model, human, rng, cfg)
    else:
        if human is not None:
            raise ConfigError(f"learner {name!r} must not be given the human")
        cs, info = learner.build(demos, model, rng, cfg)
    feats = demo_features(demos, model)
    post = discrete_posterior(feats, cs, np.asarray(model.hypotheses), rationality, prior=prior)
    return LearnResult(post, cs, info)
