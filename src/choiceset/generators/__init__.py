"""Counterfactual choice-set generators: noisy, sparse and consistent alternatives.

The robot's estimate of the human's choice set is the demonstrations plus counterfactuals that
are *similar to* or *simpler than* them (paper, "Generating the Choice Set"):

- :func:`noisy_deformations`: the demonstrated inputs with more input noise than the person's
  own (white, sized in units of the noise level estimated from the demonstration);
- :func:`sparse_inputs`: Eq. 5, similar trajectories from sparser inputs (||U||_1^2 penalty),
  by default never more input than the person gave at any step;
- :func:`consistent_inputs`: Eq. 6, similar trajectories from inputs that change less, by
  default solved causally (no change of course earlier than the person's);
- :func:`generate_counterfactuals`: any combination, one Rollouts batch with provenance meta;
  by default the sparse and consistent rows keep the person's own execution noise
  (:class:`MirrorConfig` ``keep_noise``, :func:`smooth_change`), and optional mirrors /
  scaled intents give two-sided alternatives (``docs/generators.md``, "The truth permuted");
- :func:`response_counterfactuals` (optional, :class:`ResponseConfig`): the demonstration as
  this person would have made it for each other hypothesis, with their fitted response.

Generators take only ``(demo, model, ...)``: a :class:`~choiceset.tasks.Demonstration` and the
robot's :class:`~choiceset.tasks.TaskModel`, never the simulated human. Transfer parameters are
relative to the demonstration (its noise level, effort or input change), so the same defaults
serve every task. See ``docs/generators.md``.
"""

from ._basis import deformation_basis
from ._config import (
    ConsistentConfig,
    EnvelopeConfig,
    GeneratorConfig,
    MirrorConfig,
    NoisyConfig,
    ResponseConfig,
    SparseConfig,
)
from ._consistent import solve_consistent
from ._generators import (
    DISCRETE_LOG_LAMBDAS,
    KINDS,
    SLIPS_PER_SCALE,
    causal_filter_matrix,
    consistent_inputs,
    discrete_slips,
    generate_counterfactuals,
    hold_segments,
    input_noise_level,
    mirror_discrete,
    noisy_deformations,
    response_counterfactuals,
    smooth_change,
    sparse_inputs,
)
from ._sparse import solve_sparse, solve_sparse_budgets

__all__ = [
    "DISCRETE_LOG_LAMBDAS",
    "KINDS",
    "SLIPS_PER_SCALE",
    "ConsistentConfig",
    "EnvelopeConfig",
    "GeneratorConfig",
    "MirrorConfig",
    "NoisyConfig",
    "ResponseConfig",
    "SparseConfig",
    "causal_filter_matrix",
    "consistent_inputs",
    "deformation_basis",
    "discrete_slips",
    "generate_counterfactuals",
    "hold_segments",
    "input_noise_level",
    "mirror_discrete",
    "noisy_deformations",
    "response_counterfactuals",
    "smooth_change",
    "solve_consistent",
    "solve_sparse",
    "solve_sparse_budgets",
    "sparse_inputs",
]
