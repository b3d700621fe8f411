"""Counterbalancing: the order in which a participant sees the learners' behaviours (private).

The full permutation table of the L learners (L! rows, lexicographic) is assigned server-side
in enrolment order: the n-th participant (0-based) gets row ``n mod L!``. Every block of L!
consecutive participants sees every order exactly once, so each learner appears in each
position equally often (L = 3: six orders; the paper's 10 participants would need 12 for a
complete balance).
"""

from __future__ import annotations

import itertools

from .._errors import ConfigError

__all__ = ["assigned_order", "permutation_table"]


def permutation_table(n_learners: int) -> tuple[tuple[int, ...], ...]:
    """All ``n_learners!`` orders of ``range(n_learners)``, lexicographic."""
    if isinstance(n_learners, bool) or not isinstance(n_learners, int) or not 1 <= n_learners <= 8:
        raise ConfigError(f"n_learners must be an integer in [1, 8], got {n_learners!r}")
    return tuple(itertools.permutations(range(n_learners)))


def assigned_order(sequence: int, n_learners: int) -> tuple[int, ...]:
    """The learner order (indices into the study's learners) of participant number ``sequence``."""
    if isinstance(sequence, bool) or not isinstance(sequence, int) or sequence < 0:
        raise ConfigError(f"sequence must be an integer >= 0, got {sequence!r}")
    table = permutation_table(n_learners)
    return table[sequence % len(table)]
