"""The built-in kinds of work, registered on import in this order: the simulation sweep
(``simulation``), the simulated user study (``study``) and the theory checks (``theory``).

Each is a sub-package that imports the engine's core modules and never another kind.
"""

from __future__ import annotations

from . import simulation, study, theory

__all__ = ["simulation", "study", "theory"]
