"""choiceset: inclusive reward learning over choice sets generated from demonstrations.

The public API is re-exported here. Submodules are imported lazily on first attribute access
so that ``import choiceset`` and the CLI start fast.

Subpackages: :mod:`choiceset.tasks` (task interface, registry, environments),
:mod:`choiceset.generators` (counterfactual choice-set generators),
:mod:`choiceset.learners` (Ours, Noise, BIRL, Ideal), :mod:`choiceset.experiments`
(sweeps, results store, report).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from ._choicesets import ChoiceSets
from ._discrete import DiscretePosterior, discrete_posterior
from ._errors import (
    ChoiceSetError,
    ConfigError,
    EmptyError,
    NonFiniteError,
    NumericalError,
    ShapeError,
    UnknownNameError,
)
from ._likelihood import log_likelihood

__version__ = "0.4.1"

# name -> module that defines it (imported on first access)
_LAZY: dict[str, str] = {
    # continuous reward weights
    "sample_posterior": "._continuous",
    "PosteriorSamples": "._continuous",
    "find_map": "._continuous",
    "laplace": "._continuous",
    "Laplace": "._continuous",
    "make_log_density": "._continuous",
    "LogDensity": "._continuous",
    "GaussianPrior": "._continuous",
    "SpherePrior": "._continuous",
    "BoxPrior": "._continuous",
    "GammaPrior": "._continuous",
    "LogNormalPrior": "._continuous",
    "JointLogDensity": "._continuous",
    "JointMode": "._continuous",
    # uncertain-membership (robust) likelihood
    "robust_log_likelihood": "._robust",
    "robust_discrete_posterior": "._robust",
    # metrics
    "belief_in_true": "._metrics",
    "log_belief_in_true": "._metrics",
    "map_hit": "._metrics",
    "posterior_mean_error": "._metrics",
    "entropy": "._metrics",
    "risk": "._metrics",
    "weight_error": "._metrics",
    "regret": "._metrics",
    # demonstrations on disk
    "save_demonstrations": "._demofile",
    "load_demonstrations": "._demofile",
    "DemonstrationFile": "._demofile",
    "DemonstrationFileError": "._demofile",
    # recorded trajectories (choiceset.trajectories)
    "Trajectory": ".trajectories",
    "TrajectoryModel": ".trajectories",
    "LearningTask": ".trajectories",
    "load_trajectories": ".trajectories",
    "save_trajectories": ".trajectories",
    # theory
    "prop4_bound": "._theory",
    "prop4_monte_carlo": "._theory",
    "run_theory_checks": "._theory",
    "TheoryResult": "._theory",
    # one-sided sets (docs/theory.md)
    "OneParameterFamily": "._onesided",
    "Sidedness": "._onesided",
    "one_parameter_family": "._onesided",
    "one_sided_bound": "._onesided",
    "one_sided_log_bound": "._onesided",
    "sidedness": "._onesided",
    "monotone_share": "._onesided",
}

_SUBPACKAGES = (
    "tasks",
    "generators",
    "learners",
    "experiments",
    "worlds",
    "cli",
    "trajectories",
    "robots",
)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    if name in _SUBPACKAGES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'choiceset' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY) | set(_SUBPACKAGES))


__all__ = [
    "ChoiceSetError",
    "ChoiceSets",
    "ConfigError",
    "DiscretePosterior",
    "EmptyError",
    "NonFiniteError",
    "NumericalError",
    "ShapeError",
    "UnknownNameError",
    "discrete_posterior",
    "log_likelihood",
    *_LAZY,
]

if TYPE_CHECKING:  # pragma: no cover
    from ._continuous import (  # noqa: F401
        BoxPrior,
        GammaPrior,
        GaussianPrior,
        JointLogDensity,
        JointMode,
        Laplace,
        LogDensity,
        LogNormalPrior,
        PosteriorSamples,
        SpherePrior,
        find_map,
        laplace,
        make_log_density,
        sample_posterior,
    )
    from ._demofile import (  # noqa: F401
        DemonstrationFile,
        DemonstrationFileError,
        load_demonstrations,
        save_demonstrations,
    )
    from ._metrics import (  # noqa: F401
        belief_in_true,
        entropy,
        log_belief_in_true,
        map_hit,
        posterior_mean_error,
        regret,
        risk,
        weight_error,
    )
    from ._onesided import (  # noqa: F401
        OneParameterFamily,
        Sidedness,
        monotone_share,
        one_parameter_family,
        one_sided_bound,
        one_sided_log_bound,
        sidedness,
    )
    from ._robust import robust_discrete_posterior, robust_log_likelihood  # noqa: F401
    from ._theory import TheoryResult, prop4_bound, prop4_monte_carlo, run_theory_checks  # noqa: F401
    from .trajectories import (  # noqa: F401
        LearningTask,
        Trajectory,
        TrajectoryModel,
        load_trajectories,
        save_trajectories,
    )
