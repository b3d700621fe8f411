"""Task interface, registry and the built-in tasks (registered lazily by id)."""

from ._human import boltzmann_choice, boltzmann_log_probs
from ._protocol import Demonstration, Rollouts, SimulatedHuman, TaskModel, robot_model, rollouts
from ._registry import (
    MissingExtraError,
    Task,
    TaskSpec,
    make,
    register,
    registered,
    spec,
    unregister,
)
from ._truth import hypothesis_names, resolve_truth

# Built-in tasks. Entry points are imported only when a task is made.
register(
    "lavaworld-v0",
    "choiceset.tasks.lavaworld:make_lavaworld",
    description="2-D point mass to a goal; the person sees lava only when close to it "
    "(Boltzmann-rational picks from their limited choice set).",
)
register(
    "lander-v0",
    "choiceset.tasks.lander:make_lander",
    extra="gym",
    requires=("gymnasium", "Box2D"),
    description="LunarLander-v3 (Box2D): land on the pad centre; the pilot re-decides every 5 "
    "steps (Boltzmann-rational picks from their limited choice set).",
)
register(
    "lander-intended-v0",
    "choiceset.tasks.lander:make_lander_intended",
    extra="gym",
    requires=("gymnasium", "Box2D"),
    description="Lander with the paper's demonstrator: always flies the true hypothesis' "
    "(limited) controller; beta enters only the learner.",
)
register(
    "lavaworld-intended-v0",
    "choiceset.tasks.lavaworld:make_lavaworld_intended",
    description="Lavaworld with the paper's simulated person: always aims at the true reward, "
    "blends toward it by 0.1 per step once the lava is seen; beta enters only the learner.",
)
register(
    "cartpole-v0",
    "choiceset.tasks.cartpole:make_cartpole",
    description="Gymnasium's CartPole-v1 dynamics (pure NumPy), 200 steps; the person keeps the "
    "pole upright but re-decides only every 7 steps (140 ms) and slips (Boltzmann picks).",
)
register(
    "cartpole-intended-v0",
    "choiceset.tasks.cartpole:make_cartpole_intended",
    description="Cartpole with the paper's simulated person: always aims at the true reward "
    "(upright) with the same reaction limit; beta enters only the learner.",
)

register(
    "swarm-v0",
    "choiceset.tasks.swarm:make_swarm",
    extra="bullet",
    requires=("pybullet",),
    description="Three PyBullet race cars through a course of cubes; the person steers one car "
    "at a time, the others keep their last command (Boltzmann picks).",
)
register(
    "swarm-intended-v0",
    "choiceset.tasks.swarm:make_swarm_intended",
    extra="bullet",
    requires=("pybullet",),
    description="Swarm with the paper's demonstrator: always plans for the true reward within "
    "the one-car limit; beta enters only the learner.",
)
# Procedurally generated worlds (choiceset.worlds): world=i, seed=s pick one.
register(
    "world-v0",
    "choiceset.worlds:make_world",
    description="A generated world: random affine dynamics, features and reward directions; a "
    "person with a random limitation (Boltzmann-rational picks); world=i, seed=s.",
)
register(
    "world-intended-v0",
    "choiceset.worlds:make_world_intended",
    description="A generated world with the paper's person: always aims at the true reward "
    "within the limitation; beta enters only the learner.",
)
# The user study's Franka Panda tasks (PyBullet's bundled model; kinematics in NumPy).
for _name, _what in (
    ("constraint", "trash into a bin behind a post; the joystick moves position only"),
    ("precision", "stack a marker; noise is injected into the robot's motion"),
    ("coupling", "carry a cup upright; moving across the table also tilts it"),
):
    register(
        f"arm-{_name}-v0",
        f"choiceset.tasks.arm:make_{_name}",
        extra="bullet",
        requires=("pybullet",),
        description=f"Franka Panda, 2-DoF joystick at 10 Hz: {_what} (Boltzmann-rational picks "
        "from the limited choice set; participant=p for person p).",
    )
    register(
        f"arm-{_name}-intended-v0",
        f"choiceset.tasks.arm:make_{_name}_intended",
        extra="bullet",
        requires=("pybullet",),
        description=f"Arm {_name.capitalize()} with the paper's demonstrator: always aims at the "
        "true reward within the limitation; beta enters only the learner.",
    )
del _name, _what

__all__ = [
    "Demonstration",
    "MissingExtraError",
    "Rollouts",
    "SimulatedHuman",
    "Task",
    "TaskModel",
    "TaskSpec",
    "boltzmann_choice",
    "boltzmann_log_probs",
    "hypothesis_names",
    "make",
    "register",
    "registered",
    "resolve_truth",
    "robot_model",
    "rollouts",
    "spec",
    "unregister",
]
