"""The built-in kinds of work, registered on import in this order: the simulation sweep
(``simulation``), the simulated user study (``study``), the theory checks (``theory``) and the
benchmark of generated worlds (``worlds``).

Each is a sub-package that imports the engine's core modules and never another kind.
"""

from __future__ import annotations

from . import simulation, study, theory, worlds

__all__ = ["simulation", "study", "theory", "worlds"]
