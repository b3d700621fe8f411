"""Counterfactual choice-set generators: noisy, sparse and consistent alternatives.

The robot's estimate of the human's choice set is the demonstrations plus counterfactuals that
are *similar to* or *simpler than* them (paper, "Generating the Choice Set"):

- :func:`noisy_deformations`: smooth random deformations of the demonstrated inputs;
- :func:`sparse_inputs`: Eq. 5, similar trajectories from sparser inputs (||U||_1^2 penalty);
- :func:`consistent_inputs`: Eq. 6, similar trajectories from inputs that change less;
- :func:`generate_counterfactuals`: any combination, one Rollouts batch with provenance meta.

Generators take only ``(demo, model, ...)``: a :class:`~choiceset.tasks.Demonstration` and the
robot's :class:`~choiceset.tasks.TaskModel`, never the simulated human. Transfer parameters are
relative to the demonstration (fraction of input RMS / effort / change), so the same defaults
serve every task. See ``docs/generators.md``.
"""

from ._basis import deformation_basis
from ._config import ConsistentConfig, GeneratorConfig, NoisyConfig, SparseConfig
from ._consistent import solve_consistent
from ._generators import (
    KINDS,
    consistent_inputs,
    generate_counterfactuals,
    noisy_deformations,
    sparse_inputs,
)
from ._sparse import solve_sparse, solve_sparse_budgets

__all__ = [
    "KINDS",
    "ConsistentConfig",
    "GeneratorConfig",
    "NoisyConfig",
    "SparseConfig",
    "consistent_inputs",
    "deformation_basis",
    "generate_counterfactuals",
    "noisy_deformations",
    "solve_consistent",
    "solve_sparse",
    "solve_sparse_budgets",
    "sparse_inputs",
]
