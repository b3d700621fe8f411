"""Learners: ways to build the robot's estimate Xi_R of the human's choice set, per demonstration.

- ``"ours"`` (Algorithm 1): each demo plus its noisy, sparse and consistent counterfactuals.
- ``"noise"`` (D-REX-like, no ranking): each demo plus noisy deformations only.
- ``"birl"``: each demo plus a broad random set of feasible trajectories in its context and the
  planner's optimum for every hypothesis ("the human can produce any trajectory").
- ``"birl-optima"``: the classic variant, each demo compared only with the planner optima.
- ``"ideal"``: the simulated human's true choice set Xi_H (the only learner given the human).

Each is followed by the discrete update :func:`choiceset.discrete_posterior` (Eq. 4).
:func:`run_repetition` is one experiment cell: all learners at all rationalities.

A learner is one per-demonstration function ``(AlternativesRequest) -> Alternatives``;
:func:`register_learner` adds one that :func:`learn`, :func:`run_repetition` and experiment
specs can use by name (see ``docs/learners.md``).
"""

from ._alternatives import SCOPES, Alternatives, AlternativesRequest
from ._builders import (
    OURS_KINDS,
    ChoiceSetInfo,
    alternatives_memo,
    build_birl,
    build_birl_optima,
    build_ideal,
    build_noise,
    build_ours,
    demo_features,
)
from ._config import LearnerConfig
from ._continuous import SAMPLERS, ContinuousLearnResult, learn_continuous
from ._registry import (
    BUILTIN_LEARNERS,
    LEARNERS,
    Learner,
    LearnResult,
    get_learner,
    learn,
    register_learner,
    unregister_learner,
)
from ._repetition import (
    PURPOSES,
    ROW_KEYS,
    TIMING_KEYS,
    RepetitionResult,
    boltzmann_indices,
    learner_stream,
    repetition_streams,
    run_repetition,
    task_hash,
)

__all__ = [
    "BUILTIN_LEARNERS",
    "LEARNERS",
    "OURS_KINDS",
    "PURPOSES",
    "ROW_KEYS",
    "SAMPLERS",
    "SCOPES",
    "TIMING_KEYS",
    "Alternatives",
    "AlternativesRequest",
    "ChoiceSetInfo",
    "ContinuousLearnResult",
    "LearnResult",
    "Learner",
    "LearnerConfig",
    "RepetitionResult",
    "alternatives_memo",
    "boltzmann_indices",
    "build_birl",
    "build_birl_optima",
    "build_ideal",
    "build_noise",
    "build_ours",
    "demo_features",
    "get_learner",
    "learn",
    "learn_continuous",
    "learner_stream",
    "register_learner",
    "repetition_streams",
    "run_repetition",
    "task_hash",
    "unregister_learner",
]
