"""Configuration of the counterfactual generators (frozen, validated, TOML/JSON round-trip).

Every hyperparameter of the generators lives here with a documented default; nothing is a
module global. The defaults are the same for every task: the transfer parameters are relative
to the demonstration (multiples of its input-noise level, fractions of its input effort or
input change), so they need no per-task tuning (see ``docs/generators.md``).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

from .._errors import ConfigError


def _real(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{key} must be a real number, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise ConfigError(f"{key} must be finite, got {out}")
    return out


def _positive(value: Any, key: str) -> float:
    out = _real(value, key)
    if out <= 0:
        raise ConfigError(f"{key} must be > 0, got {out}")
    return out


def _integer(value: Any, key: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"{key} must be an integer >= {minimum}, got {value!r}")
    if int(value) < minimum:
        raise ConfigError(f"{key} must be >= {minimum}, got {int(value)}")
    return int(value)


def _floats(
    value: Any, key: str, *, low: float = 0.0, high: float = math.inf, open_high: bool = False
) -> tuple[float, ...]:
    """A non-empty tuple of finite reals in ``(low, high)`` (``(low, high]`` unless open_high)."""
    if isinstance(value, str | bytes | Mapping) or not hasattr(value, "__iter__"):
        raise ConfigError(f"{key} must be a non-empty list of numbers, got {value!r}")
    out = tuple(_real(v, f"{key}[{i}]") for i, v in enumerate(value))
    if not out:
        raise ConfigError(f"{key} must be a non-empty list of numbers, got an empty list")
    for i, v in enumerate(out):
        if not (v > low and (v < high if open_high else v <= high)):
            bracket = ")" if open_high else "]"
            raise ConfigError(f"{key}[{i}] must lie in ({low}, {high}{bracket}, got {v}")
    return out


class _Section:
    """Shared ``from_dict`` / ``to_dict`` for one generator's config section."""

    section: ClassVar[str]
    # Every section is a dataclass; this declaration lets type checkers see it (no runtime effect).
    __dataclass_fields__: ClassVar[dict[str, Any]]

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Any:
        if not isinstance(d, Mapping):
            raise ConfigError(f"{cls.section} must be a table/mapping, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        for key in d:
            if key not in known:
                raise ConfigError(
                    f"unknown key {cls.section}.{key} (known: {', '.join(sorted(known))})"
                )
        return cls(**dict(d))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None:  # TOML has no null: an omitted key means "use the default (None)"
                continue
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


NOISY_REFERENCES = ("noise", "rms")
CONSISTENT_MODES = ("causal", "global")


@dataclass(frozen=True)
class NoisyConfig(_Section):
    """Noisy deformations xi' = g(U + A sigma) (paper, "Noisy Deformations").

    The counterfactual person is *noisier* than the demonstrator: the deformation is sized in
    units of the demonstrator's own input-noise level, estimated from the demonstration alone
    (see :func:`~choiceset.generators.input_noise_level`), and by default it is white (local
    in time, like a momentary slip of the joystick) so that it cannot add a planned, smooth
    change of course that the person did not make. See ``docs/generators.md`` for the
    measurements behind the defaults.

    Attributes:
        scales: deformation sizes: the per-step RMS of the input deformation as a multiple of
            the reference scale (before clipping to the input bounds). Default ``(4, 8, 16)``.
        samples: counterfactuals drawn per scale (one random sigma each). Default 5, so the
            default makes 15 noisy counterfactuals per demonstration.
        order: deformation shape A. 0 (default): A = I, white input noise, local in time;
            k >= 1: A = (R^T R)^{-1} with R the order-k finite-difference matrix (3 = jerk,
            the smooth global deformations of trajectory-deformation work).
        reference: the unit of ``scales``. ``"noise"`` (default): the demonstration's input-noise
            level sigma_hat (robust scale of its second differences); ``"rms"``: the RMS of the
            demonstration's inputs.
        noise_floor: with ``reference = "noise"``, the noise level used is at least
            ``noise_floor * RMS(U_demo)``, so a noise-free demonstration (a planner's, or
            discrete inputs) still gets deformations. Default 0.01.
    """

    section: ClassVar[str] = "noisy"
    scales: tuple[float, ...] = (4.0, 8.0, 16.0)
    samples: int = 5
    order: int = 0
    reference: str = "noise"
    noise_floor: float = 0.01

    def __post_init__(self) -> None:
        object.__setattr__(self, "scales", _floats(self.scales, "noisy.scales"))
        object.__setattr__(self, "samples", _integer(self.samples, "noisy.samples"))
        object.__setattr__(self, "order", _integer(self.order, "noisy.order", minimum=0))
        if self.reference not in NOISY_REFERENCES:
            raise ConfigError(
                f"noisy.reference must be one of {', '.join(NOISY_REFERENCES)}, "
                f"got {self.reference!r}"
            )
        object.__setattr__(self, "noise_floor", _positive(self.noise_floor, "noisy.noise_floor"))

    @property
    def count(self) -> int:
        """Number of counterfactuals made per demonstration."""
        return len(self.scales) * self.samples


@dataclass(frozen=True)
class SparseConfig(_Section):
    """Sparse inputs, Eq. 5: argmin ||xi - g(U)||^2 + lambda ||U||_1^2.

    Attributes:
        effort_fractions: fractions f of the demonstration's input effort ||U_demo||_1 to
            remove; lambda is chosen so that ||U*||_1 = (1 - f) ||U_demo||_1. Each in (0, 1).
            Default ``(0.25, 0.5, 0.75, 0.9)``.
        lambdas: explicit lambda values (the paper's raw parameterisation). When given, they
            replace ``effort_fractions``. Default ``None``.
        tol: certified tolerance: the duality gap of the convex problem is at most
            ``tol * ||xi - g(0)||^2`` (the objective of the zero input). Default ``1e-10``.
        max_iter: iteration cap of the accelerated proximal-gradient solver. Default 20000.
        gn_iters: Gauss-Newton (re-linearisation) iterations when g is nonlinear. Default 15.
        fd_step: relative central finite-difference step of the Jacobian of a nonlinear g.
            Default ``1e-6``.
        dominated: "simpler than what this person did": each counterfactual input lies
            between 0 and the demonstration's input at the same step and axis
            (``min(0, u) <= u' <= max(0, u)``, within the input bounds), so the counterfactual
            never pushes where, when or in a direction the person did not. Default ``True``;
            ``False`` solves Eq. 5 over the whole input box.
    """

    section: ClassVar[str] = "sparse"
    effort_fractions: tuple[float, ...] = (0.25, 0.5, 0.75, 0.9)
    lambdas: tuple[float, ...] | None = None
    tol: float = 1e-10
    max_iter: int = 20000
    gn_iters: int = 15
    fd_step: float = 1e-6
    dominated: bool = True

    def __post_init__(self) -> None:
        s = self.section
        if not isinstance(self.dominated, bool):
            raise ConfigError(f"{s}.dominated must be true or false, got {self.dominated!r}")
        fr = _floats(self.effort_fractions, f"{s}.effort_fractions", high=1.0, open_high=True)
        object.__setattr__(self, "effort_fractions", fr)
        if self.lambdas is not None:
            object.__setattr__(self, "lambdas", _floats(self.lambdas, f"{s}.lambdas"))
        object.__setattr__(self, "tol", _positive(self.tol, f"{s}.tol"))
        object.__setattr__(self, "max_iter", _integer(self.max_iter, f"{s}.max_iter"))
        object.__setattr__(self, "gn_iters", _integer(self.gn_iters, f"{s}.gn_iters"))
        object.__setattr__(self, "fd_step", _positive(self.fd_step, f"{s}.fd_step"))

    @property
    def count(self) -> int:
        return len(self.lambdas) if self.lambdas is not None else len(self.effort_fractions)


@dataclass(frozen=True)
class ConsistentConfig(_Section):
    """Consistent inputs, Eq. 6: argmin ||xi - g(U)||^2 + lambda sum_t ||u_t - u_{t-1}||^2.

    Attributes:
        mode: ``"causal"`` (default): Eq. 6 solved one step at a time with what the person knew
            at that step, u'_t = argmin ||u - u_t||^2 + lambda ||u - u'_{t-1}||^2, i.e. each
            new command only partly replaces the one held (u'_0 = u_0); it never starts a
            change earlier than the person did. ``"global"``: Eq. 6 over the whole trajectory
            at once (smooths with foresight: a late correction is spread to earlier steps).
        change_fractions: fractions f of the demonstration's total squared input change
            sum_t ||u_t - u_{t-1}||^2 to remove; lambda is found by root finding so that the
            counterfactual keeps (1 - f) of it. Each in (0, 1). Default
            ``(0.25, 0.5, 0.75, 0.9)``.
        lambdas: explicit lambda values; when given they replace ``change_fractions``.
            Default ``None``.
        tol: relative tolerance of the root finding on the achieved fraction, and of the
            bounded least-squares solver. Default ``1e-10``.
        gn_iters: Gauss-Newton iterations when g is nonlinear. Default 15.
        fd_step: relative central finite-difference step for a nonlinear g. Default ``1e-6``.
    """

    section: ClassVar[str] = "consistent"
    mode: str = "causal"
    change_fractions: tuple[float, ...] = (0.25, 0.5, 0.75, 0.9)
    lambdas: tuple[float, ...] | None = None
    tol: float = 1e-10
    gn_iters: int = 15
    fd_step: float = 1e-6

    def __post_init__(self) -> None:
        s = self.section
        if self.mode not in CONSISTENT_MODES:
            raise ConfigError(
                f"{s}.mode must be one of {', '.join(CONSISTENT_MODES)}, got {self.mode!r}"
            )
        fr = _floats(self.change_fractions, f"{s}.change_fractions", high=1.0, open_high=True)
        object.__setattr__(self, "change_fractions", fr)
        if self.lambdas is not None:
            object.__setattr__(self, "lambdas", _floats(self.lambdas, f"{s}.lambdas"))
        object.__setattr__(self, "tol", _positive(self.tol, f"{s}.tol"))
        object.__setattr__(self, "gn_iters", _integer(self.gn_iters, f"{s}.gn_iters"))
        object.__setattr__(self, "fd_step", _positive(self.fd_step, f"{s}.fd_step"))

    @property
    def count(self) -> int:
        return len(self.lambdas) if self.lambdas is not None else len(self.change_fractions)


MIRROR_KINDS = ("sparse", "consistent")


@dataclass(frozen=True)
class MirrorConfig(_Section):
    """Two-sided counterfactuals: each sparse / consistent counterfactual reflected through the
    demonstration, so the choice set holds *more* as well as *less* of what the person did.

    A sparse or consistent counterfactual U_s is "less of what the person did" (a smaller or
    later change of course). Alone, such alternatives can only ever tell the robot that the
    person wanted *at least* as much of what they did (every one penalises only the rewards
    that prefer less), so the posterior drifts to the edge of the hypothesis set. The mirror
    of U_s is the same change made the other way: on a continuous interface
    ``U_m = clip(U + step * (U - U_s))`` (more input where, when and in the direction the
    person gave input; within the input box), on a discrete interface the same timing change
    reflected in time (a switch the counterfactual delays by d steps is made d steps earlier;
    an input it lets go of d steps early is held d steps longer). See ``docs/generators.md``
    for the measurements with the truth permuted.

    Attributes:
        of: which generators' counterfactuals are mirrored, a subset of
            ``("sparse", "consistent")``. Default both. An empty list gives the paper's
            one-sided sets.
        step: the reflection's size ``step`` as a multiple of the counterfactual's own change
            ``U - U_s``. Default 1.0 (the mirror image).
        keep_noise: continuous interfaces: a sparse / consistent counterfactual changes the
            person's *intent*, not their execution: the change ``U - U_s`` is replaced by its
            smooth part ``S(U - U_s)`` (a second-difference smoother whose strength is set so
            that the part it removes has the white-noise level estimated from ``U - U_s``
            itself, see :func:`~choiceset.generators.smooth_change`), so the counterfactual
            ``U - S(U - U_s)`` and its mirror ``U + step * S(U - U_s)`` keep the demo's own
            input noise and neither is a better-executed copy of the demonstration. Applies
            to every sparse and consistent counterfactual (mirrored or not). Default ``True``;
            ``False`` (with ``of = []``) gives the paper's sets.
    """

    section: ClassVar[str] = "mirror"
    of: tuple[str, ...] = ()
    step: float = 1.0
    keep_noise: bool = True
    gains: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        of = self.of
        if isinstance(of, str | bytes) or not hasattr(of, "__iter__"):
            raise ConfigError(f"mirror.of must be a list of generator names, got {of!r}")
        names = list(of)
        for n in names:
            if n not in MIRROR_KINDS:
                raise ConfigError(
                    f"mirror.of: unknown generator {n!r} (known: {', '.join(MIRROR_KINDS)})"
                )
        if len(set(names)) != len(names):
            raise ConfigError(f"mirror.of contains duplicates: {names}")
        object.__setattr__(self, "of", tuple(k for k in MIRROR_KINDS if k in names))
        object.__setattr__(self, "step", _positive(self.step, "mirror.step"))
        g = self.gains
        if isinstance(g, str | bytes) or not hasattr(g, "__iter__"):
            raise ConfigError(f"mirror.gains must be a list of numbers, got {g!r}")
        gains = tuple(_real(v, f"mirror.gains[{i}]") for i, v in enumerate(g))
        for i, v in enumerate(gains):
            if v <= 0 or v == 1.0:
                raise ConfigError(f"mirror.gains[{i}] must be > 0 and != 1, got {v}")
        object.__setattr__(self, "gains", gains)
        if not isinstance(self.keep_noise, bool):
            raise ConfigError(f"mirror.keep_noise must be true or false, got {self.keep_noise!r}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "of": list(self.of),
            "step": self.step,
            "keep_noise": self.keep_noise,
            "gains": list(self.gains),
        }


@dataclass(frozen=True)
class ResponseConfig(_Section):
    """Response counterfactuals: the demonstration as this person would have made it for each
    other hypothesis, with the response they demonstrated (continuous interfaces).

    The person's response is fitted to each demonstration with a causal tracking model: from
    an onset step t0 on, every input closes a fraction k of the gap between the next state the
    inputs so far lead to and the next state of the plan aimed at. ``(aimed hypothesis, k,
    t0)`` are fitted by least squares on the one-step prediction error of the demonstrated
    inputs: for every hypothesis and onset step the gain is the least-squares one (in
    ``gain_range``), and the best pair wins; each other hypothesis h then gives
    ``clip(U_D + R_h - R_aimed)`` (``R`` the noise-free responses to the plans under the
    fitted k, t0): the demonstration's own execution noise kept, its intent replaced, done
    with the person's demonstrated lateness and gain, never better-executed or faster than
    the person. Rows are added after the other generators' (label ``"response"``). See
    ``docs/generators.md``, "Response counterfactuals".

    Attributes:
        enabled: add the response counterfactuals. Default ``True`` (``false`` restores the
            sets without them; with ``mirror.keep_noise = false`` too, the paper's sets).
        gain_range: ``(low, high)``, the gains k the fit allows, ``0 < low < high <= 1``.
            Default ``(0.02, 1.0)`` (1: the person reaches the plan's next state at once).
        fd_step: relative finite-difference step of the Jacobian at the demonstration when g
            is nonlinear. Default ``1e-6``.
        min_evidence: nats, ``>= 0``. A row aimed at hypothesis h is evidence against h, so
            it is added only where the demonstration rejects h as the person's aim by at
            least this much: the fit's profile log-likelihood ratio of the best aim over h
            (residual variance of the best fit, AR(1) effective-sample-size correction).
            Default ``0`` (every other hypothesis gets a row); ``2`` is about the 95 %
            likelihood-ratio bound of one parameter (measured in docs/generators.md: it
            removes the rows between neighbouring hypotheses that carry most of the
            evidence on Lavaworld, and changes little on the generated worlds).
        discrete: on a discrete interface, add the discrete response rows (the robot's
            decisions for every other hypothesis taken on the person's own decision clock,
            with the demonstration's slips; docs/generators.md, "Discrete response
            counterfactuals"). Default ``True`` (since 0.4; ``false`` restores the discrete
            sets of earlier versions).
    """

    section: ClassVar[str] = "response"
    enabled: bool = True
    gain_range: tuple[float, ...] = (0.02, 1.0)
    fd_step: float = 1e-6
    min_evidence: float = 0.0
    discrete: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ConfigError(f"response.enabled must be true or false, got {self.enabled!r}")
        g = _floats(self.gain_range, "response.gain_range", high=1.0)
        if len(g) != 2 or not g[0] < g[1]:
            raise ConfigError(
                f"response.gain_range must be [low, high] with low < high, got {list(g)}"
            )
        object.__setattr__(self, "gain_range", g)
        object.__setattr__(self, "fd_step", _positive(self.fd_step, "response.fd_step"))
        ev = _real(self.min_evidence, "response.min_evidence")
        if ev < 0:
            raise ConfigError(f"response.min_evidence must be >= 0 (nats), got {ev}")
        object.__setattr__(self, "min_evidence", ev)
        if not isinstance(self.discrete, bool):
            raise ConfigError(f"response.discrete must be true or false, got {self.discrete!r}")


@dataclass(frozen=True)
class EnvelopeConfig(_Section):
    """The person's demonstrated input envelope: no counterfactual pushes an input axis
    harder than the demonstration did (continuous interfaces).

    Every counterfactual of a demonstration (every kind, the response rows included) is
    clipped per input axis j to ``[-e_j, e_j]`` (within the model's box), with ``e_j`` the
    largest ``|u_t[j]|`` of the demonstration. An alternative that needs more input than the
    person ever gave in this demonstration may be beyond their interface (a weaker grip, an
    axis they cannot reach); keeping within it underestimates what they could do, as the
    paper's sparse inputs do. Discrete interfaces are unchanged. See ``docs/generators.md``,
    "The demonstrated envelope".

    Attributes:
        enabled: clip the counterfactuals to the envelope. Default ``True`` (since 0.3;
            ``false`` gives the sets of 0.2).
    """

    section: ClassVar[str] = "envelope"
    enabled: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ConfigError(f"envelope.enabled must be true or false, got {self.enabled!r}")


_SECTIONS: dict[str, type[_Section]] = {
    "noisy": NoisyConfig,
    "sparse": SparseConfig,
    "consistent": ConsistentConfig,
    "mirror": MirrorConfig,
    "response": ResponseConfig,
    "envelope": EnvelopeConfig,
}


@dataclass(frozen=True)
class GeneratorConfig:
    """All three generators' settings: ``noisy``, ``sparse``, ``consistent``, ``mirror``
    (which of the sparse / consistent counterfactuals are also reflected through the demo) and
    ``response`` (the response counterfactuals, on by default, :class:`ResponseConfig`).

    ``from_dict`` is strict (unknown keys or bad types raise :class:`ConfigError` naming the
    key, e.g. ``sparse.effort_fractions[1]``); ``to_dict`` gives plain lists/floats/ints that
    JSON and TOML can write (``None`` values are omitted).
    """

    noisy: NoisyConfig = field(default_factory=NoisyConfig)
    sparse: SparseConfig = field(default_factory=SparseConfig)
    consistent: ConsistentConfig = field(default_factory=ConsistentConfig)
    mirror: MirrorConfig = field(default_factory=MirrorConfig)
    response: ResponseConfig = field(default_factory=ResponseConfig)
    envelope: EnvelopeConfig = field(default_factory=EnvelopeConfig)

    def count(self, kind: str) -> int:
        """Nominal counterfactuals of ``kind`` per demonstration, the mirrors included."""
        if kind == "scaled":
            return len(self.mirror.gains)
        base = int(getattr(self, kind).count)
        return 2 * base if kind in self.mirror.of else base

    def __post_init__(self) -> None:
        for name, cls in _SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(
                    f"{name} must be a {cls.__name__}, got {type(getattr(self, name)).__name__}"
                )

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> GeneratorConfig:
        if not isinstance(d, Mapping):
            raise ConfigError(f"generator config must be a mapping, got {type(d).__name__}")
        for key in d:
            if key not in _SECTIONS:
                raise ConfigError(
                    f"unknown generator config key {key!r} (known: {', '.join(_SECTIONS)})"
                )
        return cls(**{k: _SECTIONS[k].from_dict(v) for k, v in d.items()})

    def to_dict(self) -> dict[str, Any]:
        """Every section, the defaults included (a cache key made from it names them all)."""
        return {name: getattr(self, name).to_dict() for name in _SECTIONS}
