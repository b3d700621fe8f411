"""The user study's Franka Panda tasks: Constraint, Precision and Coupling (extra ``bullet``).

A 7-DoF Panda (PyBullet's bundled model, kinematics in NumPy) teleoperated with a 2-DoF
joystick at 10 Hz through a damped pseudo-inverse. Each task's person uses a limited interface
(``task.model``: position-only control, injected motion noise, translation coupled to
rotation); the robot's own capability is ``task.model.robot``. See docs/tasks.md.
"""

from ._model import (
    ArmHuman,
    ArmModel,
    ArmParams,
    Participant,
    participant_traits,
)
from ._tasks import (
    make_constraint,
    make_constraint_intended,
    make_coupling,
    make_coupling_intended,
    make_precision,
    make_precision_intended,
)
from ._teleop import TeleopResult
from ._teleop import record as teleoperate

__all__ = [
    "ArmHuman",
    "ArmModel",
    "ArmParams",
    "Participant",
    "TeleopResult",
    "make_constraint",
    "make_constraint_intended",
    "make_coupling",
    "make_coupling_intended",
    "make_precision",
    "make_precision_intended",
    "participant_traits",
    "teleoperate",
]
