"""Learner configuration: the sizes of the baselines' choice sets, Ours' generators (private)."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any

from .._errors import ConfigError

#: Counterfactual kinds of Algorithm 1 (the generator names of ``choiceset.generators``).
OURS_KINDS: tuple[str, ...] = ("noisy", "sparse", "consistent")

#: The Noise learner's default deformations (``LearnerConfig.noise_deformations``), as the
#: mapping form of a :class:`~choiceset.generators.NoisyConfig`: smooth (order 3) deformations
#: of 0.25, 0.5 and 1 times the RMS of the demonstration's inputs.
NOISE_DEFORMATIONS: dict[str, Any] = {
    "scales": [0.25, 0.5, 1.0],
    "samples": 5,
    "order": 3,
    "reference": "rms",
}


def _opt_size(value: Any, name: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < 1:
        raise ConfigError(f"learner config {name!r} must be an integer >= 1 or None, got {value!r}")
    return int(value)


def _reals(value: Any, name: str) -> tuple[float, ...]:
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        value = (value,)
    if isinstance(value, str | bytes) or not isinstance(value, list | tuple):
        raise ConfigError(f"learner config {name!r} must be a number or a list of numbers")
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
            raise ConfigError(f"learner config {name!r}: {v!r} is not a finite number")
        out.append(float(v))
    if not out:
        raise ConfigError(f"learner config {name!r} must not be empty")
    return tuple(out)


def _probabilities(value: Any, name: str) -> tuple[float, ...]:
    out = _reals(value, name)
    for v in out:
        if not 0 < v < 1:
            raise ConfigError(
                f"learner config {name!r}: every value must lie strictly between 0 and 1, got {v}"
            )
    return out


def _ours_kinds(value: Any) -> tuple[str, ...]:
    """Validated ``ours_kinds``: a non-empty list of distinct names of :data:`OURS_KINDS`,
    returned in the canonical order of :data:`OURS_KINDS` (so equal subsets give equal sets)."""
    if isinstance(value, str) or not isinstance(value, list | tuple):
        raise ConfigError(
            f"learner config 'ours_kinds' must be a list of generator names "
            f"({', '.join(OURS_KINDS)}), got {value!r}"
        )
    names = list(value)
    if not names:
        raise ConfigError("learner config 'ours_kinds' must name at least one generator")
    for n in names:
        if n not in OURS_KINDS:
            raise ConfigError(
                f"learner config 'ours_kinds': unknown generator {n!r} "
                f"(known: {', '.join(OURS_KINDS)})"
            )
    if len(set(names)) != len(names):
        raise ConfigError(f"learner config 'ours_kinds' contains duplicates: {names}")
    return tuple(k for k in OURS_KINDS if k in names)


@dataclass(frozen=True)
class LearnerConfig:
    """How large the learners' choice sets Xi_R are. Defaults are the same for every task.

    Attributes:
        birl_size: number of random feasible trajectories (``model.random_inputs``) in BIRL's
            set for each context, *in addition to* the planner's optimum for every hypothesis.
            ``None`` (default) matches the size of the human's choice set |Xi_H| in the same
            context when :func:`~choiceset.learners.run_repetition` knows it, so BIRL and Ideal
            compare the demonstration with equally many alternatives; a builder called on its
            own then uses ``birl_fallback_size``.
        birl_fallback_size: BIRL's random-set size when ``birl_size`` is ``None`` and no
            |Xi_H| is known (default 256).
        noise_size: number of noisy deformations in Noise's set per demonstration. ``None``
            (default) matches the number of counterfactuals Ours generates per demonstration
            (noisy + sparse + consistent counts of the same generator config: 15 + 4 + 4 = 23
            with the generators' defaults), so Noise and Ours differ in *which* alternatives
            they consider, not in how many.
        noise_deformations: the deformations of the Noise learner (the paper's D-REX-like
            baseline, "an instance of our formalism where the only counterfactuals are noisy
            deformations" xi' = xi + A sigma with A the smooth deformation shape), as a
            :class:`~choiceset.generators.NoisyConfig`, its mapping form, or ``None`` for
            :data:`NOISE_DEFORMATIONS`: smooth (``order = 3``, the minimum-jerk shape of
            trajectory deformations) input deformations sized as fractions 0.25, 0.5 and 1
            of the RMS of the demonstration's own inputs (``reference = "rms"``). Independent
            of the generator config of Ours (``generators``). On a discrete interface the
            noisy generator's timing slips are used (``order`` does not apply).
        generators: the counterfactual generator config used by Ours: a
            :class:`~choiceset.generators.GeneratorConfig`, its ``to_dict()`` form, or ``None``
            for the generators' documented defaults (validated when first used).
        ours_kinds: which counterfactual generators Ours uses (an ablation knob), a non-empty
            subset of ``("noisy", "sparse", "consistent")`` (default: all three, Algorithm 1).
            Stored in that canonical order whatever order it is given in. Only Ours' sets
            change: Noise's default size stays the full Algorithm 1 count.
        include_demo: the demonstration is always a member of its own set (the paper's
            assumption xi in Xi_R). Kept as a documented constant; ``False`` is refused.
        inclusion: for learners with the robust likelihood (``ours-robust``): the probability
            rho in (0, 1) that each generated alternative is in the person's true choice set,
            or several values marginalised under ``inclusion_weights``. Default ``(0.9,)``: one
            alternative the person could not have produced costs at most log 10 nats.
        inclusion_weights: prior weights of the ``inclusion`` values; ``None`` (default) is
            uniform.
    """

    birl_size: int | None = None
    birl_fallback_size: int = 256
    noise_size: int | None = None
    noise_deformations: Any = None
    generators: Any = None
    ours_kinds: tuple[str, ...] = OURS_KINDS
    include_demo: bool = True
    inclusion: tuple[float, ...] = (0.9,)
    inclusion_weights: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "inclusion", _probabilities(self.inclusion, "inclusion"))
        if self.inclusion_weights is not None:
            wts = _reals(self.inclusion_weights, "inclusion_weights")
            if len(wts) != len(self.inclusion) or min(wts) < 0 or sum(wts) <= 0:
                raise ConfigError(
                    "learner config 'inclusion_weights' needs one weight >= 0 per 'inclusion' "
                    f"value ({len(self.inclusion)}) with a positive sum, got {list(wts)}"
                )
            object.__setattr__(self, "inclusion_weights", wts)
        if self.noise_deformations is not None and not (
            isinstance(self.noise_deformations, dict) or hasattr(self.noise_deformations, "to_dict")
        ):
            raise ConfigError(
                "learner config 'noise_deformations' must be a NoisyConfig, a mapping or None, "
                f"got {type(self.noise_deformations).__name__}"
            )
        if self.generators is not None and not (
            isinstance(self.generators, dict) or hasattr(self.generators, "to_dict")
        ):
            raise ConfigError(
                "learner config 'generators' must be a GeneratorConfig, a mapping or None, got "
                f"{type(self.generators).__name__}"
            )
        object.__setattr__(self, "birl_size", _opt_size(self.birl_size, "birl_size"))
        object.__setattr__(self, "noise_size", _opt_size(self.noise_size, "noise_size"))
        object.__setattr__(self, "ours_kinds", _ours_kinds(self.ours_kinds))
        for name in ("birl_fallback_size",):
            v = _opt_size(getattr(self, name), name)
            if v is None:
                raise ConfigError(f"learner config {name!r} must be an integer >= 1")
            object.__setattr__(self, name, v)
        if self.include_demo is not True:
            raise ConfigError(
                "learner config 'include_demo' must be True: a demonstration is always a "
                "member of its own choice set"
            )

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> LearnerConfig:
        """Strict constructor: unknown keys are a :class:`ConfigError` naming them."""
        if data is None:
            return cls()
        if isinstance(data, LearnerConfig):
            return data
        if not isinstance(data, dict):
            raise ConfigError(f"learner config must be a mapping, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(
                f"unknown learner config key(s) {unknown}; known keys: {sorted(known)}"
            )
        data = dict(data)
        if isinstance(data.get("generators"), dict):  # strict, with the generators' own keys
            from ..generators import GeneratorConfig

            data["generators"] = GeneratorConfig.from_dict(data["generators"])
        if isinstance(data.get("noise_deformations"), dict):
            from ..generators import NoisyConfig

            data["noise_deformations"] = NoisyConfig.from_dict(data["noise_deformations"])
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able form (``generators`` as a mapping or ``None``, ``ours_kinds`` a list)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["ours_kinds"] = list(self.ours_kinds)
        out["inclusion"] = list(self.inclusion)
        if self.inclusion_weights is None:
            del out["inclusion_weights"]  # TOML has no null: omitted means uniform
        else:
            out["inclusion_weights"] = list(self.inclusion_weights)
        g = self.generators
        out["generators"] = g.to_dict() if hasattr(g, "to_dict") else (dict(g) if g else None)
        nd = self.noise_deformations
        if nd is None:
            del out["noise_deformations"]  # TOML has no null: omitted means the default
        else:
            out["noise_deformations"] = nd.to_dict() if hasattr(nd, "to_dict") else dict(nd)
        return out
