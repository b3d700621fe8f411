"""Learners: ways to build the robot's estimate Xi_R of the human's choice set, per demonstration.

- ``"ours"`` (Algorithm 1): each demo plus its noisy, sparse and consistent counterfactuals.
- ``"noise"`` (D-REX-like, no ranking): each demo plus noisy deformations only.
- ``"birl"``: each demo plus a broad random set of feasible trajectories in its context and the
  planner's optimum for every hypothesis ("the human can produce any trajectory").
- ``"birl-optima"``: the classic variant, each demo compared only with the planner optima.
- ``"ideal"``: the simulated human's true choice set Xi_H (the only learner given the human).

Each is followed by the discrete update :func:`choiceset.discrete_posterior` (Eq. 4).
:func:`run_repetition` is one experiment cell: all learners at all rationalities.
"""

from ._builders import (
    OURS_KINDS,
    ChoiceSetInfo,
    build_birl,
    build_birl_optima,
    build_ideal,
    build_noise,
    build_ours,
    demo_features,
)
from ._config import LearnerConfig
from ._registry import LEARNERS, Learner, LearnResult, get_learner, learn
from ._repetition import (
    PURPOSES,
    ROW_KEYS,
    TIMING_KEYS,
    RepetitionResult,
    boltzmann_indices,
    repetition_streams,
    run_repetition,
    task_hash,
)

__all__ = [
    "LEARNERS",
    "OURS_KINDS",
    "PURPOSES",
    "ROW_KEYS",
    "TIMING_KEYS",
    "ChoiceSetInfo",
    "LearnResult",
    "Learner",
    "LearnerConfig",
    "RepetitionResult",
    "boltzmann_indices",
    "build_birl",
    "build_birl_optima",
    "build_ideal",
    "build_noise",
    "build_ours",
    "demo_features",
    "get_learner",
    "learn",
    "repetition_streams",
    "run_repetition",
    "task_hash",
]
