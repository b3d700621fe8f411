"""Robot kinematics as public API: :mod:`choiceset.robots.panda` (Franka Panda)."""
