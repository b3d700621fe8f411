"""Cartpole: Gymnasium's CartPole-v1 dynamics over a fixed horizon, a person who reacts late.

Dynamics (pure NumPy, step for step those of ``gymnasium.make("CartPole-v1")``): state
``s = (x, x_dot, theta, theta_dot)``, explicit Euler with ``tau = 0.02`` s, gravity 9.8, cart
mass 1.0, pole mass 0.1, pole half-length 0.5. The person's interface has two actions, push
left or push right, as in Gymnasium (there is no "no push"); the input is a 1-D value ``u`` in
``[-1, 1]`` with ``discrete_inputs = [[-1], [1]]`` and force ``10 u`` (``u = +1`` is
Gymnasium's action 1). There is no termination: every episode lasts ``horizon`` steps (the
pole may fall and swing; the features score that).

Features (k = 4), each the fraction of the T steps ``t = 1 .. T`` at which the state is in a
band, times ``feature_scale``:

* ``upright``: ``|theta| < 12 deg`` (Gymnasium's failure angle);
* ``tilted``: ``12 deg <= theta < 18 deg`` (a band of width 6 deg centred on pi / 12 = 15 deg,
  disjoint from ``upright``);
* ``left``: the cart is more than ``side_margin`` (0.5 m) left of the centre, ``x < -0.5``;
* ``right``: ``x > 0.5``.

Hypotheses: the four unit vectors, "keep the pole upright" (the person's true reward), "hold it
tilted at about pi / 12", "drive left", "drive right". The context is the initial state, drawn
as in Gymnasium's ``reset``: uniform in ``[-0.05, 0.05]^4``.

The robot's planner is a search over a library of closed-loop controllers (bang-bang LQR
toward upright set points at several cart positions, angle-holding controllers for several
tilts, constant pushes), all rolled out in one batch; the best one under the weights wins.
The simulated person (:class:`CartpoleHuman`) runs the planner's controller for the reward
they pursue, but re-decides their action only every ``reaction_steps`` steps (7 = 140 ms) and
holds it in between, and slips (sends the other action) with probability ``slip_prob`` per
decision. Their choice set Xi_H is that limited policy for every hypothesis,
``draws_per_hypothesis`` draws each (the slips and the phase of the reaction clock are the
randomness). Two demonstrators, as in Lavaworld: ``"boltzmann"`` (``cartpole-v0``) and
``"intended"`` (``cartpole-intended-v0``, always a draw aimed at the true reward).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .._errors import ConfigError, ShapeError
from .._validation import as_float_array, as_rng, check_finite_result
from ._human import HypothesisMajorHuman
from ._params import TaskParams, build_task, readonly
from ._registry import MissingExtraError, Task

__all__ = [
    "DEMONSTRATORS",
    "CartpoleHuman",
    "CartpoleModel",
    "CartpoleParams",
    "choice_set_spread",
    "make_cartpole",
    "make_cartpole_intended",
    "make_gym_env",
]

#: How a Cartpole demonstration is drawn from the person's choice set.
DEMONSTRATORS = ("boltzmann", "intended")

# Gymnasium CartPole-v1 constants (gymnasium/envs/classic_control/cartpole.py)
GRAVITY = 9.8
MASSCART = 1.0
MASSPOLE = 0.1
TOTAL_MASS = MASSPOLE + MASSCART
LENGTH = 0.5  # half the pole's length
POLEMASS_LENGTH = MASSPOLE * LENGTH
FORCE_MAG = 10.0
TAU = 0.02

UPRIGHT_ANGLE = 12 * 2 * np.pi / 360  # Gymnasium's theta_threshold_radians
TILT_LOW, TILT_HIGH = UPRIGHT_ANGLE, 18 * 2 * np.pi / 360  # band centred on pi / 12

#: Bytes of rows of states a model keeps for :meth:`CartpoleModel.rollout` (6.4 kB a row at
#: the default horizon).
_MEMO_BYTES = 64 * 2**20


@dataclass(frozen=True)
class CartpoleParams(TaskParams):
    """Cartpole configuration; every field has a documented default.

    Attributes:
        horizon: T, number of inputs (T + 1 states). Default 200 (4 s; Gymnasium's CartPole-v0
            limit, no termination before it).
        side_margin: the ``left`` / ``right`` features count steps with ``x < -side_margin`` /
            ``x > side_margin``. Default 0.5 m.
        feature_scale: common multiplier of the four features (nats per unit at beta = 1).
            Default 8.5, by the rule of docs/tasks.md: the best trajectory of the person's
            choice set beats its median one by about 5 nats under the true reward at beta = 1
            (see :func:`choice_set_spread`).
        true_hypothesis: index of the person's true reward among (upright, tilted, left,
            right). Default 0 (upright).
        reaction_steps: the person re-decides their action every this many steps and holds it
            in between. Default 7 (140 ms).
        slip_prob: probability that a decision sends the other action. Default 0.05.
        draws_per_hypothesis: draws of the limited policy per hypothesis in the choice set
            (M = 4 * draws). Default 20.
        demonstrator: ``"boltzmann"`` (default; a Boltzmann-rational pick from Xi_H) or
            ``"intended"`` (a draw aimed at the true reward whatever beta).
    """

    _task: ClassVar[str] = "cartpole"
    _truth_field: ClassVar[str] = "true_hypothesis"

    @property
    def true_index(self) -> int:
        """Row of the hypotheses that is the person's true reward (``true_hypothesis``)."""
        return self.true_hypothesis

    horizon: int = 200
    side_margin: float = 0.5
    feature_scale: float = 8.5
    true_hypothesis: int = 0
    reaction_steps: int = 7
    slip_prob: float = 0.05
    draws_per_hypothesis: int = 20
    demonstrator: str = "boltzmann"

    def __post_init__(self) -> None:
        def integer(name: str, minimum: int) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or int(v) < minimum:
                raise ConfigError(f"{name} must be an integer >= {minimum}, got {v!r}")
            object.__setattr__(self, name, int(v))

        def real(name: str) -> float:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
                raise ConfigError(f"{name} must be a number, got {v!r}")
            if not np.isfinite(float(v)):
                raise ConfigError(f"{name} must be finite, got {v!r}")
            object.__setattr__(self, name, float(v))
            return float(v)

        integer("horizon", 2)
        integer("true_hypothesis", 0)
        integer("reaction_steps", 1)
        integer("draws_per_hypothesis", 1)
        if self.true_hypothesis > 3:
            raise ConfigError(f"true_hypothesis must be in 0..3, got {self.true_hypothesis}")
        if real("side_margin") < 0:
            raise ConfigError(f"side_margin must be >= 0, got {self.side_margin}")
        if real("feature_scale") <= 0:
            raise ConfigError(f"feature_scale must be > 0, got {self.feature_scale}")
        if not 0 <= real("slip_prob") <= 1:
            raise ConfigError(f"slip_prob must be in [0, 1], got {self.slip_prob}")
        if self.demonstrator not in DEMONSTRATORS:
            raise ConfigError(
                f"demonstrator must be one of {', '.join(DEMONSTRATORS)}, got {self.demonstrator!r}"
            )


def step(state: np.ndarray, u: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """One Euler step of CartPole-v1, batched: ``(B, 4)`` states, ``(B,)`` inputs in [-1, 1].

    The operations are those of Gymnasium's ``CartPoleEnv.step`` in the same order (force
    ``10 u``), so ``u = +-1`` reproduces it to rounding. ``out`` (``(B, 4)``) receives the
    new state when given.
    """
    x, x_dot, theta, theta_dot = state[:, 0], state[:, 1], state[:, 2], state[:, 3]
    force = FORCE_MAG * u
    costheta = np.cos(theta)
    sintheta = np.sin(theta)
    temp = (force + POLEMASS_LENGTH * np.square(theta_dot) * sintheta) / TOTAL_MASS
    thetaacc = (GRAVITY * sintheta - costheta * temp) / (
        LENGTH * (4.0 / 3.0 - MASSPOLE * np.square(costheta) / TOTAL_MASS)
    )
    xacc = temp - POLEMASS_LENGTH * thetaacc * costheta / TOTAL_MASS
    if out is None:
        out = np.empty_like(state)
    out[:, 0] = x + TAU * x_dot
    out[:, 1] = x_dot + TAU * xacc
    out[:, 2] = theta + TAU * theta_dot
    out[:, 3] = theta_dot + TAU * thetaacc
    return out


class _Stepper:
    """:func:`step` on contiguous ``(B,)`` rows into buffers allocated once: the same
    operations in the same order (so the same doubles), about 23 small ufunc calls a step
    instead of about 35 and their allocations. The constants are arrays of ``B`` copies (an
    array operand costs NumPy about half the call overhead of a Python float; the products
    are the same)."""

    def __init__(self, b: int) -> None:
        self.cos, self.sin, self.tmp, self.temp, self.den = (np.empty(b) for _ in range(5))
        self.d = np.empty((4, b))  # the derivatives (x_dot, xacc, theta_dot, thetaacc)
        self.pl, self.mp, self.tm, self.length, self.g, self.four_thirds = (
            np.full(b, v)
            for v in (POLEMASS_LENGTH, MASSPOLE, TOTAL_MASS, LENGTH, GRAVITY, 4.0 / 3.0)
        )
        self.tau = np.full((4, b), TAU)

    def __call__(self, s: np.ndarray, force: np.ndarray, out: np.ndarray) -> None:
        """``(4, B)`` state ``s`` and forces ``(B,)`` (``FORCE_MAG * u``): the next state
        into ``out`` ``(4, B)``."""
        cos, sin, tmp, temp, den, d = self.cos, self.sin, self.tmp, self.temp, self.den, self.d
        pl, tm = self.pl, self.tm
        mul, div, sub = np.multiply, np.divide, np.subtract
        thetaacc, xacc = d[3], d[1]
        np.cos(s[2], cos)
        np.sin(s[2], sin)
        # temp = (force + POLEMASS_LENGTH * theta_dot**2 * sin) / TOTAL_MASS
        np.square(s[3], tmp)
        mul(pl, tmp, tmp)
        mul(tmp, sin, tmp)
        np.add(force, tmp, temp)
        div(temp, tm, temp)
        # thetaacc = (GRAVITY sin - cos temp) / (LENGTH (4/3 - MASSPOLE cos**2 / TOTAL_MASS))
        np.square(cos, den)
        mul(self.mp, den, den)
        div(den, tm, den)
        sub(self.four_thirds, den, den)
        mul(self.length, den, den)
        mul(self.g, sin, thetaacc)
        mul(cos, temp, tmp)
        sub(thetaacc, tmp, thetaacc)
        div(thetaacc, den, thetaacc)
        # xacc = temp - POLEMASS_LENGTH * thetaacc * cos / TOTAL_MASS
        mul(pl, thetaacc, xacc)
        mul(xacc, cos, xacc)
        div(xacc, tm, xacc)
        sub(temp, xacc, xacc)
        d[0::2] = s[1::2]
        mul(self.tau, d, d)
        np.add(s, d, out)


def _fly(s0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``(B, T)`` inputs in [-1, 1] from the ``(4,)`` initial state: ``(B, T + 1, 4)`` states,
    stepped by :class:`_Stepper` on a ``(T + 1, 4, B)`` array."""
    b, t_len = u.shape
    s_all = np.empty((t_len + 1, 4, b))
    s_all[0] = s0[:, None]
    force = FORCE_MAG * np.ascontiguousarray(u.T)  # (T, B)
    stepper = _Stepper(b)
    for t in range(t_len):
        stepper(s_all[t], force[t], s_all[t + 1])
    return np.ascontiguousarray(s_all.transpose(2, 0, 1))


def _lqr_gain() -> np.ndarray:
    """``(4,)`` discrete-time LQR gain of the upright linearisation: ``u = -K s``.

    Q = diag(1, 1, 10, 1), R = 1 on the linearised Euler map (force 10 u).
    """
    from scipy.linalg import solve_discrete_are

    a_den = LENGTH * (4.0 / 3.0 - MASSPOLE / TOTAL_MASS)
    # theta_acc = (g theta - F / M) / a_den ; x_acc = F / M - ml theta_acc / M
    dth_dth = GRAVITY / a_den
    dth_du = -FORCE_MAG / TOTAL_MASS / a_den
    dx_dth = -POLEMASS_LENGTH * dth_dth / TOTAL_MASS
    dx_du = FORCE_MAG / TOTAL_MASS - POLEMASS_LENGTH * dth_du / TOTAL_MASS
    a = np.eye(4) + TAU * np.array(
        [[0, 1, 0, 0], [0, 0, dx_dth, 0], [0, 0, 0, 1], [0, 0, dth_dth, 0]], dtype=np.float64
    )
    b = TAU * np.array([[0.0], [dx_du], [0.0], [dth_du]])
    q, r = np.diag([1.0, 1.0, 10.0, 1.0]), np.array([[1.0]])
    p = solve_discrete_are(a, b, q, r)
    k = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    return k[0]


@dataclass(frozen=True, eq=False)
class CartpoleModel:
    """What the robot knows about Cartpole (implements :class:`~choiceset.tasks.TaskModel`).

    Shapes: T = ``horizon``, m = 1, d = 4, k = 4 features, c = 4 (the initial state), H = 4.

    The controller library (:attr:`controllers`, ``(L, 6)`` rows ``(kx, kv, kth, kw, x_ref,
    th_ref)`` plus :attr:`constant_inputs`) is what :meth:`plan` searches; a controller sends
    ``sign(-(kx (x - x_ref) + kv x_dot + kth (theta - th_ref) + kw theta_dot))`` (``+1`` on
    ties); a constant controller always sends the same action.
    """

    params: CartpoleParams = field(default_factory=CartpoleParams)
    horizon: int = field(init=False)
    input_dim: int = field(init=False, default=1)
    state_dim: int = field(init=False, default=4)
    context_dim: int = field(init=False, default=4)
    feature_names: tuple[str, ...] = field(
        init=False, default=("upright", "tilted", "left", "right")
    )
    hypotheses: np.ndarray = field(init=False, repr=False)
    input_low: np.ndarray = field(init=False, repr=False)
    input_high: np.ndarray = field(init=False, repr=False)
    discrete_inputs: np.ndarray | None = field(init=False, repr=False)
    controllers: np.ndarray = field(init=False, repr=False)
    _library_memo: dict[bytes, np.ndarray] = field(default_factory=dict, init=False, repr=False)
    _memo: dict[tuple[bytes, bytes], np.ndarray] = field(
        default_factory=dict, init=False, repr=False
    )
    _memo_bytes: list[int] = field(default_factory=lambda: [0], init=False, repr=False)

    def __post_init__(self) -> None:
        p = self.params
        if not isinstance(p, CartpoleParams):
            raise ConfigError("params must be a CartpoleParams")
        fix = object.__setattr__
        fix(self, "horizon", p.horizon)
        fix(self, "hypotheses", readonly(np.eye(4)))
        fix(self, "input_low", readonly([-1.0]))
        fix(self, "input_high", readonly([1.0]))
        fix(self, "discrete_inputs", readonly([[-1.0], [1.0]]))
        fix(self, "controllers", readonly(self._library()))

    # ------------------------------------------------------------------ controllers
    @staticmethod
    def _library() -> np.ndarray:
        """Closed-loop bang-bang controllers: upright LQR at cart set points and tilt holders.

        Rows ``(kx, kv, kth, kw, x_ref, th_ref)``; the last two rows are the constant pushes
        (left, right), encoded with all gains 0 and ``x_ref = -1`` / ``+1`` as the action.
        """
        k = _lqr_gain()
        rows = [[*k, x_ref, 0.0] for x_ref in (0.0, -1.0, -2.0, 1.0, 2.0)]
        # angle holders: PD on theta about th_ref, no cart-position feedback (the cart must
        # keep accelerating to hold a tilt)
        for th_ref in (np.pi / 12, np.pi / 15, np.pi / 10):
            rows.append([0.0, 0.0, k[2], k[3], 0.0, th_ref])
        rows += [[0.0, 0.0, 0.0, 0.0, -1.0, 0.0], [0.0, 0.0, 0.0, 0.0, 1.0, 0.0]]
        return np.asarray(rows, dtype=np.float64)

    def decide(self, controller: np.ndarray, state: np.ndarray) -> np.ndarray:
        """``(B,)`` actions in {-1, +1} of controllers ``(B, 6)`` at states ``(B, 4)``."""
        c = controller
        err = (
            c[:, 0] * (state[:, 0] - c[:, 4])
            + c[:, 1] * state[:, 1]
            + c[:, 2] * (state[:, 2] - c[:, 5])
            + c[:, 3] * state[:, 3]
        )
        const = np.all(c[:, :4] == 0, axis=1)
        act = np.where(-err >= 0, 1.0, -1.0)
        return np.where(const, np.where(c[:, 4] >= 0, 1.0, -1.0), act)

    def run_controllers(
        self,
        controllers: np.ndarray,
        context: Any,
        reaction_steps: int = 1,
        phase: np.ndarray | None = None,
        slips: np.ndarray | None = None,
        due: np.ndarray | None = None,
        sent: np.ndarray | None = None,
    ) -> np.ndarray:
        """``(B, T, 1)`` inputs of ``B`` closed-loop controllers, optionally limited.

        Args:
            controllers: ``(B, 6)`` rows of the library format.
            context: ``(4,)`` initial state.
            reaction_steps: decisions only at steps ``t`` with ``(t + phase) % reaction_steps
                == 0`` (and at t = 0); the action is held in between.
            phase: ``(B,)`` ints, the reaction clock's phase (default 0).
            slips: ``(B, T)`` bools: a decision taken at a step where this is True sends the
                other action.
            due: ``(T,)`` bools, the decision steps of every controller (replaces
                ``reaction_steps`` and ``phase``).
            sent: ``(T,)`` inputs, NaN except at decision steps where that input is sent
                instead of the controller's decision (and then held).
        """
        s0 = self._context(context)
        c = np.asarray(controllers, dtype=np.float64)
        b, t_len = c.shape[0], self.horizon
        ph = np.zeros(b, dtype=np.int64) if phase is None else np.asarray(phase, dtype=np.int64)
        sl = np.zeros((b, t_len), dtype=bool) if slips is None else np.asarray(slips, dtype=bool)
        # :meth:`decide` and :func:`step` on contiguous (B,) rows (the same operations in the
        # same order), with what does not depend on the state computed once
        t_all = np.arange(t_len)[:, None]
        if due is None:
            due = ((t_all + ph) % reaction_steps == 0) | (t_all == 0)  # (T, B)
        else:
            due = np.broadcast_to(np.asarray(due, dtype=bool).reshape(t_len, 1), (t_len, b))
        forced = None if sent is None else np.asarray(sent, dtype=np.float64).reshape(t_len)
        flip = np.where(sl.T, -1.0, 1.0)  # a slip sends the other action: -a, exactly
        k = np.ascontiguousarray(c.T)  # (6, B)
        const = np.all(c[:, :4] == 0, axis=1)
        const_act = np.where(c[:, 4] >= 0, 1.0, -1.0)
        s, nxt = np.empty((4, b)), np.empty((4, b))
        s[:] = s0[:, None]
        acts = np.zeros((t_len, b))
        act, err, tmp, new, force = (np.zeros(b) for _ in range(5))
        le = np.empty(b, dtype=bool)
        force_mag, zero = np.full(b, FORCE_MAG), np.zeros(b)
        mul, add, sub = np.multiply, np.add, np.subtract
        stepper = _Stepper(b)
        for t in range(t_len):
            # err = kx (x - x_ref) + kv x_dot + kth (theta - th_ref) + kw theta_dot
            sub(s[0], k[4], err)
            mul(k[0], err, err)
            mul(k[1], s[1], tmp)
            add(err, tmp, err)
            sub(s[2], k[5], tmp)
            mul(k[2], tmp, tmp)
            add(err, tmp, err)
            mul(k[3], s[3], tmp)
            add(err, tmp, err)
            new.fill(-1.0)
            np.copyto(new, 1.0, where=np.less_equal(err, zero, le))  # -err >= 0
            np.copyto(new, const_act, where=const)
            mul(new, flip[t], new)
            np.copyto(act, new, where=due[t])
            if forced is not None and not np.isnan(forced[t]):
                act.fill(forced[t])
            acts[t] = act
            mul(force_mag, act, force)
            stepper(s, force, nxt)
            s, nxt = nxt, s
        return np.ascontiguousarray(acts.T)[..., None]

    def decisions(
        self, weights: Any, context: Any, states: Any, steps: Any, inputs: Any = None
    ) -> np.ndarray:
        """``(H, N, 1)`` the robot's closed-loop action for each of ``(H, 4)`` weights (the
        library controller :meth:`controller_for` picks) at ``(N, 4)`` states (``steps`` and
        the demonstrated ``inputs`` are not needed: the controllers are stationary)."""
        ctx = self._context(context)
        W = as_float_array(weights, "weights", ndim=2)
        x = as_float_array(states, "states", ndim=2)
        if x.shape[1] != 4:
            raise ShapeError(f"states must have shape (N, 4), got {x.shape}")
        c = np.stack([self.controller_for(w, ctx) for w in W])  # (H, 6)
        n = x.shape[0]
        a = self.decide(np.repeat(c, n, axis=0), np.tile(x, (c.shape[0], 1)))
        return a.reshape(c.shape[0], n, 1)

    def run_decisions(
        self, weights: Any, context: Any, due: Any, sent: Any, inputs: Any = None
    ) -> np.ndarray:
        """``(H, T, 1)`` closed-loop runs of the robot's controller for each of ``(H, 4)``
        weights, re-deciding only at the ``(T,)`` steps ``due`` and holding in between, with
        the input ``sent[t]`` (``(T, 1)``, NaN where none) sent instead at those steps."""
        ctx = self._context(context)
        W = as_float_array(weights, "weights", ndim=2)
        c = np.stack([self.controller_for(w, ctx) for w in W])
        return self.run_controllers(c, ctx, due=due, sent=np.asarray(sent)[:, 0])

    def controller_for(self, weights: Any, context: Any) -> np.ndarray:
        """``(6,)`` the library controller whose rollout scores best under ``weights``."""
        theta = self._weights(weights)
        r = self._library_features(context) @ theta
        return np.asarray(self.controllers[int(np.argmax(r))])  # first on ties

    def _library_features(self, context: Any) -> np.ndarray:
        """``(L, 4)`` features of every library controller's rollout in ``context``; they do
        not depend on the weights, so the model keeps them per context (every hypothesis'
        search, the person's and the planner's, reads the same ones)."""
        key = self._context(context).tobytes()
        if key not in self._library_memo:
            if len(self._library_memo) >= 4096:
                self._library_memo.clear()
            u = self.run_controllers(self.controllers, context)
            self._library_memo[key] = readonly(self.features(self.rollout(u, context), context))
        return self._library_memo[key]

    # ------------------------------------------------------------------ protocol
    def _context(self, context: Any) -> np.ndarray:
        ctx = as_float_array(context, "context", ndim=1)
        if ctx.shape != (4,):
            raise ShapeError(f"cartpole context is the (4,) initial state, got {ctx.shape}")
        return ctx

    def _weights(self, weights: Any) -> np.ndarray:
        theta = as_float_array(weights, "weights", ndim=1)
        if theta.shape != (4,):
            raise ShapeError(f"weights must have shape (4,), got {theta.shape}")
        return theta

    @property
    def hypothesis_names(self) -> tuple[str, ...]:
        """One name per hypothesis (the feature each one rewards), for ``truth=``."""
        return tuple(self.feature_names)

    def sample_contexts(self, n: int, rng: Any) -> np.ndarray:
        """``(n, 4)`` initial states, uniform in ``[-0.05, 0.05]^4`` (Gymnasium's reset)."""
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ConfigError(f"n must be an integer >= 0, got {n!r}")
        return as_rng(rng).uniform(-0.05, 0.05, size=(int(n), 4))

    def rollout(self, inputs: Any, context: Any) -> np.ndarray:
        """Dynamics: ``(B, T, 1)`` inputs in [-1, 1] -> ``(B, T + 1, 4)`` states (batched).

        The model remembers the rows it stepped (per context and inputs, the latest 64 MiB):
        a row seen before is that row's states, the same numbers (the rows of
        a batch do not interact), and equal rows of one batch are stepped once."""
        s0 = self._context(context)
        u = as_float_array(inputs, "inputs")
        if u.ndim != 3 or u.shape[1:] != (self.horizon, 1):
            raise ShapeError(f"inputs must have shape (B, {self.horizon}, 1), got {u.shape}")
        u = np.clip(u[..., 0], -1.0, 1.0)
        out = np.empty((u.shape[0], self.horizon + 1, 4))
        memo, ctx = self._memo, s0.tobytes()
        todo: dict[tuple[bytes, bytes], list[int]] = {}
        for i, row in enumerate(u):
            key = (ctx, row.tobytes())
            hit = memo.get(key)
            if hit is None:
                todo.setdefault(key, []).append(i)
            else:
                out[i] = hit
        if todo:  # rows not seen before, each distinct one stepped once
            x = _fly(s0, u[[rows[0] for rows in todo.values()]])
            for j, (key, rows) in enumerate(todo.items()):
                out[rows] = x[j]
                memo[key] = x[j].copy()
                self._memo_bytes[0] += x[j].nbytes
            while self._memo_bytes[0] > _MEMO_BYTES and len(memo) > 1:  # the oldest go first
                self._memo_bytes[0] -= memo.pop(next(iter(memo))).nbytes
        return out

    def features(self, states: Any, context: Any) -> np.ndarray:
        """Phi: ``(B, T + 1, 4)`` -> ``(B, 4)`` fractions of steps 1..T in each band, scaled."""
        self._context(context)
        x = as_float_array(states, "states")
        if x.ndim != 3 or x.shape[1:] != (self.horizon + 1, 4):
            raise ShapeError(f"states must have shape (B, {self.horizon + 1}, 4), got {x.shape}")
        pos, th = x[:, 1:, 0], x[:, 1:, 2]
        m = self.params.side_margin
        phi = np.stack(
            [
                np.mean(np.abs(th) < UPRIGHT_ANGLE, axis=1),
                np.mean((th >= TILT_LOW) & (th < TILT_HIGH), axis=1),
                np.mean(pos < -m, axis=1),
                np.mean(pos > m, axis=1),
            ],
            axis=1,
        )
        return check_finite_result(self.params.feature_scale * phi, "cartpole features")

    def linear_dynamics(self, context: Any) -> None:
        """``None``: the dynamics are nonlinear."""
        self._context(context)
        return None

    def plan(self, weights: Any, context: Any) -> np.ndarray:
        """Best ``(T, 1)`` inputs for ``weights``: the best controller of the library, run
        open loop from the known initial state (the dynamics are deterministic)."""
        ctx = self._context(context)
        c = self.controller_for(weights, ctx)
        return check_finite_result(self.run_controllers(c[None], ctx)[0], "cartpole plan")

    def random_inputs(self, n: int, context: Any, rng: Any) -> np.ndarray:
        """``(n, T, 1)`` random hold patterns of +-1: each trajectory draws a mean hold length
        log-uniform in [1, 50] steps and a bias p(+1) uniform in [0, 1], then holds each action
        for a geometric number of steps of that mean."""
        self._context(context)
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ConfigError(f"n must be an integer >= 0, got {n!r}")
        g = as_rng(rng)
        n, t_len = int(n), self.horizon
        mean_hold = np.exp(g.uniform(0.0, np.log(50.0), size=(n, 1)))
        p_right = g.uniform(0.0, 1.0, size=(n, 1))
        switch = g.random((n, t_len)) < 1.0 / mean_hold
        switch[:, 0] = True
        pick = np.where(g.random((n, t_len)) < p_right, 1.0, -1.0)
        first = np.where(switch, np.arange(t_len), 0)
        start = np.maximum.accumulate(first, axis=1)  # step at which the segment began
        u = np.take_along_axis(pick, start, axis=1)
        return u[..., None]


@dataclass(frozen=True, eq=False)
class CartpoleHuman(HypothesisMajorHuman):
    """The reaction-time-limited person (implements :class:`~choiceset.tasks.SimulatedHuman`).

    For the reward they pursue they run the planner's controller (:meth:`CartpoleModel.
    controller_for`, cached per context), but decide only every ``reaction_steps`` steps (at a
    random phase of their reaction clock) and hold the action in between; each decision slips
    to the other action with probability ``slip_prob``.
    """

    model: CartpoleModel
    true_weights: np.ndarray
    _plans: dict[bytes, np.ndarray] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        w = as_float_array(self.true_weights, "true_weights", ndim=1)
        if w.shape != (4,):
            raise ShapeError(f"true_weights must have shape (4,), got {w.shape}")
        object.__setattr__(self, "true_weights", readonly(w))

    @property
    def params(self) -> CartpoleParams:
        return self.model.params

    def controllers(self, context: Any) -> np.ndarray:
        """``(H, 6)`` the controller the person would run for each hypothesis (cached)."""
        ctx = self.model._context(context)
        key = ctx.tobytes()
        if key not in self._plans:
            if len(self._plans) >= 4096:
                self._plans.clear()
            c = np.stack([self.model.controller_for(w, ctx) for w in self.model.hypotheses])
            self._plans[key] = readonly(c)
        return self._plans[key]

    def trajectories(self, context: Any, hypothesis: Any, rng: Any) -> np.ndarray:
        """``(B, T, 1)`` limited-policy inputs for hypothesis indices ``(B,)``."""
        g = as_rng(rng)
        h = np.asarray(hypothesis, dtype=np.int64).reshape(-1)
        p = self.params
        phase = g.integers(0, p.reaction_steps, size=h.size)
        slips = g.random((h.size, self.model.horizon)) < p.slip_prob
        return self.model.run_controllers(
            self.controllers(context)[h], context, p.reaction_steps, phase, slips
        )

    @property
    def true_index(self) -> int:
        return self.params.true_hypothesis


def choice_set_spread(task: Task, n_contexts: int = 40, seed: int = 5) -> np.ndarray:
    """``(n_contexts,)`` true reward of Xi_H's best member minus its median one, per context,
    in nats at beta = 1 (the rule that sets ``feature_scale``; docs/tasks.md)."""
    g = np.random.default_rng(seed)
    human = task.human
    out = []
    for ctx in task.sample_contexts(n_contexts, g):
        r = human.rewards(human.choice_set(ctx, g), ctx)  # type: ignore[attr-defined]
        out.append(float(np.max(r) - np.median(r)))
    return np.asarray(out)


def make_cartpole(**params: Any) -> Task:
    """Make ``cartpole-v0``; keyword arguments override :class:`CartpoleParams` defaults."""
    return _make(params, "cartpole-v0")


#: Defaults of ``cartpole-intended-v0`` that differ from :class:`CartpoleParams`'.
INTENDED_DEFAULTS: dict[str, Any] = {"demonstrator": "intended"}


def make_cartpole_intended(**params: Any) -> Task:
    """Cartpole with the paper's simulated person: always a draw aimed at the true reward."""
    return _make({**INTENDED_DEFAULTS, **params}, "cartpole-intended-v0")


def _make(params: dict[str, Any], task_id: str) -> Task:
    return build_task(task_id, CartpoleParams, CartpoleModel, CartpoleHuman, params)


def make_gym_env(model: CartpoleModel | Task, weights: Any) -> Any:
    """A ``gymnasium.Env`` over the person's interface with the reward of ``weights``.

    ``model`` is a :class:`CartpoleModel` or a Cartpole :class:`~choiceset.tasks.Task`;
    ``weights`` a ``(4,)`` reward (e.g. ``task.model.hypotheses[1]``, "tilted").

    Observation: the state ``(x, x_dot, theta, theta_dot)`` (float64); actions ``Discrete(2)``
    (0 = push left, u = -1; 1 = push right, u = +1, as in Gymnasium); ``reset`` draws the
    initial state like :meth:`CartpoleModel.sample_contexts`; the reward of a step is
    ``weights . phi_t / T`` (``phi_t`` the scaled band indicators of the new state), so an
    episode's return is ``weights . Phi``; the episode is truncated after ``horizon`` steps and
    never terminates. Needs gymnasium (``pip install 'choiceset[gym]'``).
    """
    try:
        import gymnasium as gym
        from gymnasium import spaces
    except ImportError:
        raise MissingExtraError(
            "the Cartpole Gymnasium env needs 'gymnasium': install it with  "
            "pip install 'choiceset[gym]'"
        ) from None
    inner = model.model if isinstance(model, Task) else model
    if not isinstance(inner, CartpoleModel):
        raise ConfigError(f"make_gym_env needs a CartpoleModel or task, got {type(inner).__name__}")
    cart: CartpoleModel = inner
    theta = cart._weights(weights)

    class CartpoleEnv(gym.Env):
        metadata = {"render_modes": []}  # noqa: RUF012 (gymnasium declares it so)

        def __init__(self) -> None:
            self.model = cart
            self.weights = theta
            self.observation_space = spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float64)
            self.action_space = spaces.Discrete(2)
            self._state = np.zeros(4)
            self._t = 0

        def reset(
            self, *, seed: int | None = None, options: dict[str, Any] | None = None
        ) -> tuple[np.ndarray, dict[str, Any]]:
            super().reset(seed=seed)
            self._state = self.model.sample_contexts(1, self.np_random)[0]
            self._t = 0
            return self._state.copy(), {}

        def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
            if not self.action_space.contains(action):
                raise ValueError(f"action must be 0 or 1, got {action!r}")
            u = 1.0 if int(action) == 1 else -1.0
            self._state = step(self._state[None], np.array([u]))[0]
            self._t += 1
            m = self.model
            th, pos = self._state[2], self._state[0]
            band = np.array(
                [
                    abs(th) < UPRIGHT_ANGLE,
                    TILT_LOW <= th < TILT_HIGH,
                    pos < -m.params.side_margin,
                    pos > m.params.side_margin,
                ],
                dtype=np.float64,
            )
            r = float(m.params.feature_scale * band @ self.weights / m.horizon)
            return self._state.copy(), r, False, self._t >= m.horizon, {"u": u}

    return CartpoleEnv()
