"""The task interface: what the robot knows (``TaskModel``) and who teaches it (``SimulatedHuman``).

The split is the honesty rule of the library. Counterfactual generators and learners other than
Ideal receive only a :class:`TaskModel` and :class:`Demonstration` records: the dynamics
g(U; context), the features Phi, the input bounds, a planner and the reward hypotheses. The
simulated human's reward, policy and limitation live in a separate object that the robot never
sees; only the Ideal learner (a hypothetical gold standard) is handed the human's choice set.

Shapes: B trajectories, T inputs per trajectory (horizon), m input dimensions, d state
dimensions, k features, c context dimensions, H hypotheses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .._errors import ShapeError
from .._validation import as_float_array


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, dtype=np.float64, copy=True)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Demonstration:
    """One demonstrated trajectory in its context.

    Attributes:
        context: ``(c,)`` what the robot observes about the episode (e.g. the lava position).
        inputs: ``(T, m)`` the person's input sequence U.
        states: ``(T + 1, d)`` the resulting trajectory xi = g(U; context).
    """

    context: np.ndarray
    inputs: np.ndarray
    states: np.ndarray

    def __post_init__(self) -> None:
        ctx = as_float_array(self.context, "context", ndim=1)
        u = as_float_array(self.inputs, "inputs", ndim=2)
        x = as_float_array(self.states, "states", ndim=2)
        if x.shape[0] != u.shape[0] + 1:
            raise ShapeError(f"states must have T+1={u.shape[0] + 1} rows, got {x.shape[0]}")
        object.__setattr__(self, "context", _frozen(ctx))
        object.__setattr__(self, "inputs", _frozen(u))
        object.__setattr__(self, "states", _frozen(x))


@dataclass(frozen=True)
class Rollouts:
    """A batch of B trajectories in one context, with their features computed once.

    Attributes:
        context: ``(c,)``.
        inputs: ``(B, T, m)``.
        states: ``(B, T + 1, d)``.
        features: ``(B, k)`` Phi(xi) for each trajectory.
        meta: free-form provenance columns, each a length-B sequence (e.g. generator, lambda).
    """

    context: np.ndarray
    inputs: np.ndarray
    states: np.ndarray
    features: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        u = as_float_array(self.inputs, "inputs", ndim=3)
        x = as_float_array(self.states, "states", ndim=3)
        f = as_float_array(self.features, "features", ndim=2)
        b = u.shape[0]
        if x.shape[0] != b or f.shape[0] != b:
            raise ShapeError("inputs, states and features must have the same batch size")
        if x.shape[1] != u.shape[1] + 1:
            raise ShapeError("states must have one more time step than inputs")
        for k, v in self.meta.items():
            if len(v) != b:
                raise ShapeError(f"meta column {k!r} has length {len(v)}, expected {b}")
        object.__setattr__(self, "context", _frozen(as_float_array(self.context, "context", 1)))
        object.__setattr__(self, "inputs", _frozen(u))
        object.__setattr__(self, "states", _frozen(x))
        object.__setattr__(self, "features", _frozen(f))

    def __len__(self) -> int:
        return int(self.inputs.shape[0])


@runtime_checkable
class TaskModel(Protocol):
    """What the robot knows about a task. Implement this for your own robot.

    Required attributes: ``horizon`` (T), ``input_dim`` (m), ``state_dim`` (d),
    ``context_dim`` (c), ``feature_names`` (k names), ``hypotheses`` ``(H, k)``,
    ``input_low`` / ``input_high`` ``(m,)`` bounds (``-inf``/``inf`` when unbounded) and
    ``discrete_inputs``: ``None`` for continuous inputs, else an ``(A, m)`` array of the only
    input values the interface can send (generators then project onto it).
    """

    # Read-only members, so that frozen dataclasses and properties satisfy the protocol too.
    @property
    def horizon(self) -> int: ...
    @property
    def input_dim(self) -> int: ...
    @property
    def state_dim(self) -> int: ...
    @property
    def context_dim(self) -> int: ...
    @property
    def feature_names(self) -> tuple[str, ...]: ...
    @property
    def hypotheses(self) -> np.ndarray: ...
    @property
    def input_low(self) -> np.ndarray: ...
    @property
    def input_high(self) -> np.ndarray: ...
    @property
    def discrete_inputs(self) -> np.ndarray | None: ...

    def rollout(self, inputs: np.ndarray, context: np.ndarray) -> np.ndarray:
        """Dynamics g: ``(B, T, m)`` inputs -> ``(B, T + 1, d)`` states, batched."""
        ...

    def features(self, states: np.ndarray, context: np.ndarray) -> np.ndarray:
        """Features Phi: ``(B, T + 1, d)`` states -> ``(B, k)``, batched."""
        ...

    def linear_dynamics(self, context: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """``(G, c0)`` with vec(states) = G @ vec(inputs) + c0 when g is affine, else ``None``.

        ``G`` has shape ``((T + 1) * d, T * m)``; vec is row-major (C order).
        """
        ...

    def plan(self, weights: np.ndarray, context: np.ndarray) -> np.ndarray:
        """Best ``(T, m)`` inputs the robot can execute for reward weights ``(k,)``."""
        ...

    def random_inputs(self, n: int, context: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``(n, T, m)`` broad, feasible inputs (the 'any trajectory' set of BIRL)."""
        ...


@runtime_checkable
class SimulatedHuman(Protocol):
    """A limited teacher. Only the experiment harness (and the Ideal learner) touch it."""

    def choice_set(self, context: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Xi_H in this context, as ``(M, T, m)`` inputs (this person can produce nothing else)."""
        ...

    def demonstrate(
        self, context: np.ndarray, rationality: float, rng: np.random.Generator
    ) -> np.ndarray:
        """``(T, m)`` inputs of one demonstration at rationality beta."""
        ...


def robot_model(model: TaskModel) -> TaskModel:
    """What the robot itself can execute: ``model.robot`` when the task sets one, else ``model``.

    A task whose teleoperation interface is narrower than the robot (one car of three at a time,
    position-only joystick, a coupled mapping) keeps the interface in the :class:`TaskModel` the
    generators see (demonstrations and the Noise/Ours counterfactuals live there: the robot
    knows its own joystick mapping, which is not knowledge of the person) and puts the robot's
    full capability in an attribute ``robot``: another :class:`TaskModel` with the same
    ``feature_names``, ``hypotheses`` and ``context_dim`` but its own inputs, ``rollout``,
    ``plan`` and ``random_inputs``. BIRL's "any feasible trajectory" set, the planner optima and
    the planner behind Regret use :func:`robot_model`. Where the two coincide (Lavaworld,
    Cartpole, Lander) a task sets no ``robot`` and nothing changes.
    """
    robot = getattr(model, "robot", None)
    if robot is None:
        return model
    if tuple(robot.feature_names) != tuple(model.feature_names):
        raise ShapeError(
            f"model.robot.feature_names {tuple(robot.feature_names)} differ from the "
            f"interface's {tuple(model.feature_names)}"
        )
    if np.shape(robot.hypotheses) != np.shape(model.hypotheses) or not np.array_equal(
        robot.hypotheses, model.hypotheses
    ):
        raise ShapeError("model.robot.hypotheses differ from the interface's hypotheses")
    if int(robot.context_dim) != int(model.context_dim):
        raise ShapeError(
            f"model.robot.context_dim {robot.context_dim} differs from the interface's "
            f"{model.context_dim}"
        )
    return robot


def rollouts(model: TaskModel, inputs: np.ndarray, context: np.ndarray, **meta: Any) -> Rollouts:
    """Roll inputs out through the model and compute features once: the canonical constructor."""
    u = np.asarray(inputs, dtype=np.float64)
    if u.ndim == 2:
        u = u[None]
    if u.ndim != 3 or u.shape[1:] != (model.horizon, model.input_dim):
        raise ShapeError(
            f"inputs must have shape (B, {model.horizon}, {model.input_dim}), got {u.shape}"
        )
    x = model.rollout(u, context)
    return Rollouts(context, u, x, model.features(x, context), dict(meta))
