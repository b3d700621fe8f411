"""Learners with continuous reward weights: the same choice sets, a sphere posterior (private).

A continuous learner is a registered :class:`~choiceset.learners.Learner` (Ours, Noise, BIRL,
...) whose choice sets Xi_R are built exactly as for the discrete belief
(:meth:`Learner.build`, i.e. the learner's ``alternatives`` function through
:func:`~choiceset.learners._builders.build_from`), followed by MCMC over theta on the unit
sphere (:class:`~choiceset.SpherePrior`) with :func:`choiceset.sample_posterior` instead of
the discrete update over ``model.hypotheses``.

Sampler options (:data:`SAMPLER_KEYS` plus the chosen method's own options, e.g.
``step_size`` for ``"mh"``) are passed to :func:`choiceset.sample_posterior` unchanged.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._choicesets import ChoiceSets
from .._errors import ConfigError
from .._threads import single_blas_thread
from .._validation import as_rng, check_rationality
from ..tasks._protocol import Demonstration, SimulatedHuman, TaskModel
from ._builders import ChoiceSetInfo, demo_features
from ._config import LearnerConfig
from ._registry import build_sets, get_learner

#: The samplers a study or ``choiceset learn --continuous`` can name: the library's default
#: (``"auto"``: ``"grid"`` for k <= 3, else a Laplace check, then independence MH or HMC) and
#: the paper's Metropolis-Hastings (``"mh"``: one random-walk chain, fixed step).
SAMPLERS: tuple[str, ...] = ("auto", "mh")

#: Budget keys of :func:`choiceset.sample_posterior` accepted for every sampler.
SAMPLER_KEYS: tuple[str, ...] = (
    "num_samples",
    "num_chains",
    "warmup",
    "target_ess",
    "max_seconds",
)


def check_sampler_options(sampler: str, options: Mapping[str, Any] | None) -> dict[str, Any]:
    """Validated copy of ``options`` for ``sampler`` (a :class:`ConfigError` names the key).

    Budget keys (:data:`SAMPLER_KEYS`) are checked here; any other key must be an option of the
    method (``"auto"`` takes none).
    """
    from .._continuous._api import _DEFAULTS, _check_option

    if sampler not in SAMPLERS:
        raise ConfigError(f"unknown sampler {sampler!r}; known: {', '.join(SAMPLERS)}")
    opts = dict(options or {})
    for key, v in opts.items():
        if key in ("num_samples", "num_chains"):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"sampler {sampler!r}: {key} must be an integer >= 1, got {v!r}")
        elif key == "warmup":
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ConfigError(f"sampler {sampler!r}: warmup must be an integer >= 0, got {v!r}")
        elif key in ("target_ess", "max_seconds"):
            if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0:
                raise ConfigError(f"sampler {sampler!r}: {key} must be a number > 0, got {v!r}")
        else:
            method = "mh" if sampler == "mh" else None
            if method is None or key not in _DEFAULTS[method]:
                known = [*SAMPLER_KEYS, *(_DEFAULTS[method] if method else ())]
                raise ConfigError(
                    f"sampler {sampler!r}: unknown option {key!r}; known: {', '.join(known)}"
                )
            _check_option(method, key, v)
    return opts


@dataclass(frozen=True)
class ContinuousLearnResult:
    """A continuous learner's posterior over the reward direction.

    Attributes:
        samples: the :class:`~choiceset.PosteriorSamples` (unit vectors theta).
        choice_sets: Xi_R, one set per demonstration (the demonstration first).
        info: sizes and kinds of the sets.
        demo_features: ``(N, k)`` Phi of the demonstrations.
        generate_seconds: wall time of building the choice sets.
    """

    samples: Any
    choice_sets: ChoiceSets
    info: ChoiceSetInfo
    demo_features: np.ndarray
    generate_seconds: float

    @property
    def mean_direction(self) -> np.ndarray:
        """``(k,)`` the posterior mean, normalised to unit length (theta_hat)."""
        m = np.asarray(self.samples.mean, dtype=np.float64)
        n = float(np.linalg.norm(m))
        if not np.isfinite(n) or n == 0.0:
            from .._errors import NumericalError

            raise NumericalError("the posterior mean is the zero vector; no direction")
        return m / n


def continuous_learner(name: str) -> Any:
    """The registered learner ``name``, refused when its likelihood is not Eq. 3."""
    lr = get_learner(name)
    if lr.likelihood != "boltzmann":
        raise ConfigError(
            f"learner {name!r} uses the {lr.likelihood!r} likelihood, which has no continuous "
            "sampler; choose a learner with the Boltzmann likelihood (ours, noise, birl, ...)"
        )
    return lr


def build_choice_sets(
    name: str,
    demos: Sequence[Demonstration],
    model: TaskModel,
    rng: Any,
    config: LearnerConfig | dict[str, Any] | None = None,
    *,
    human: SimulatedHuman | None = None,
) -> tuple[ChoiceSets, ChoiceSetInfo, float]:
    """Learner ``name``'s choice sets for ``demos`` and the seconds it took (the very builder
    of the discrete learner)."""
    lr = continuous_learner(name)
    cfg = LearnerConfig.from_dict(config) if not isinstance(config, LearnerConfig) else config
    t0 = time.perf_counter()
    cs, info = build_sets(lr, demos, model, rng, cfg, human)
    return cs, info, time.perf_counter() - t0


def sample_sphere(
    demo_feats: np.ndarray,
    choice_sets: ChoiceSets,
    rationality: float,
    sampler: str,
    rng: Any,
    options: Mapping[str, Any] | None = None,
) -> Any:
    """:func:`choiceset.sample_posterior` with a :class:`~choiceset.SpherePrior`; the
    sampler's convergence warnings are kept in the record (``.warnings``), not re-issued."""
    from .._continuous import SpherePrior, sample_posterior

    opts = check_sampler_options(sampler, options)
    k = int(np.shape(demo_feats)[1])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return sample_posterior(
            demo_feats,
            choice_sets,
            check_rationality(rationality),
            prior=SpherePrior(k),
            method=sampler,
            rng=as_rng(rng),
            **opts,
        )


@single_blas_thread
def learn_continuous(
    name: str,
    demos: Sequence[Demonstration],
    model: TaskModel,
    rationality: float,
    rng: Any,
    config: LearnerConfig | dict[str, Any] | None = None,
    *,
    human: SimulatedHuman | None = None,
    sampler: str = "auto",
    sampler_options: Mapping[str, Any] | None = None,
) -> ContinuousLearnResult:
    """Learner ``name``'s choice sets, then posterior draws of theta on the unit sphere.

    Args:
        name: a registered learner with the Boltzmann likelihood (``"ours"``, ``"noise"``,
            ``"birl"``, ...).
        demos: the demonstrations.
        model: the robot's model of the task.
        rationality: beta >= 0 of Eq. 3 (fixed).
        rng: seed or Generator; child 0 builds the choice sets, child 1 drives the sampler.
        config: :class:`LearnerConfig` (or its dict form).
        human: only for a learner with ``needs_human`` (Ideal).
        sampler: ``"auto"`` (the library's default) or ``"mh"`` (the paper's).
        sampler_options: budgets (:data:`SAMPLER_KEYS`) and the method's options.
    """
    g_sets, g_sample = as_rng(rng).spawn(2)
    check_sampler_options(sampler, sampler_options)
    cs, info, gen_s = build_choice_sets(name, demos, model, g_sets, config, human=human)
    feats = demo_features(demos, model)
    samples = sample_sphere(feats, cs, rationality, sampler, g_sample, sampler_options)
    return ContinuousLearnResult(samples, cs, info, feats, gen_s)
