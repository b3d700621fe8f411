"""Continuous reward weights: priors, the log posterior density, MCMC samplers, MAP and the
Laplace approximation (see docs/continuous.md)."""

from ._api import PosteriorSamples, sample_posterior
from ._density import JointLogDensity, LogDensity, make_log_density
from ._laplace import JointMode, Laplace, find_map, laplace
from ._priors import BoxPrior, GaussianPrior, SpherePrior
from ._rationality import GammaPrior, LogNormalPrior

__all__ = [
    "BoxPrior",
    "GammaPrior",
    "GaussianPrior",
    "JointLogDensity",
    "JointMode",
    "Laplace",
    "LogDensity",
    "LogNormalPrior",
    "PosteriorSamples",
    "SpherePrior",
    "find_map",
    "laplace",
    "make_log_density",
    "sample_posterior",
]
