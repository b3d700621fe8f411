"""Continuous reward weights: priors, the log posterior density, MCMC samplers, MAP and the
Laplace approximation (see docs/continuous.md)."""

from ._api import PosteriorSamples, sample_posterior
from ._density import LogDensity, make_log_density
from ._laplace import Laplace, find_map, laplace
from ._priors import BoxPrior, GaussianPrior, SpherePrior

__all__ = [
    "BoxPrior",
    "GaussianPrior",
    "Laplace",
    "LogDensity",
    "PosteriorSamples",
    "SpherePrior",
    "find_map",
    "laplace",
    "make_log_density",
    "sample_posterior",
]
