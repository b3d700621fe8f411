"""Choice sets: the alternatives each demonstration is compared with (Eq. 3).

A :class:`ChoiceSets` stores G groups of alternatives ragged in one feature matrix, and maps
every demonstration to one group. Eq. 4 of the paper (one set shared by all N demonstrations)
is the case G = 1; per-context sets (each demo compared only with alternatives from its own
context, e.g. its own lava position) are the case G = N.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._errors import EmptyError, ShapeError
from ._validation import as_matrix


@dataclass(frozen=True)
class ChoiceSets:
    """Ragged choice sets with a demo-to-set map.

    Attributes:
        features: ``(M, k)`` float64, feature vectors Phi(xi') of every alternative of every set.
        offsets: ``(G + 1,)`` int64, non-decreasing, ``offsets[0] == 0`` and
            ``offsets[-1] == M``; set g is ``features[offsets[g]:offsets[g + 1]]``. Every set is
            non-empty.
        demo_set: ``(N,)`` int64 in ``[0, G)``: the set each demonstration was chosen from.
    """

    features: np.ndarray
    offsets: np.ndarray
    demo_set: np.ndarray

    def __post_init__(self) -> None:
        feats = as_matrix(self.features, "choice-set features")
        offs = np.asarray(self.offsets)
        dset = np.asarray(self.demo_set)
        if offs.ndim != 1 or offs.size < 2 or not np.issubdtype(offs.dtype, np.integer):
            raise ShapeError("choice-set offsets must be a 1-D integer array of length G + 1 >= 2")
        if offs[0] != 0 or offs[-1] != feats.shape[0]:
            raise ShapeError(
                f"choice-set offsets must start at 0 and end at M={feats.shape[0]}, "
                f"got {offs[0]}..{offs[-1]}"
            )
        if np.any(np.diff(offs) <= 0):
            raise EmptyError("every choice set must contain at least one trajectory")
        if dset.ndim != 1 or dset.size == 0 or not np.issubdtype(dset.dtype, np.integer):
            raise EmptyError("demo_set must be a non-empty 1-D integer array (one entry per demo)")
        if dset.min() < 0 or dset.max() >= offs.size - 1:
            raise ShapeError(f"demo_set entries must lie in [0, {offs.size - 1})")
        for name, val in (
            ("features", feats),
            ("offsets", offs.astype(np.int64)),
            ("demo_set", dset.astype(np.int64)),
        ):
            val = np.array(val, copy=True)
            val.setflags(write=False)
            object.__setattr__(self, name, val)

    # -- shape information -------------------------------------------------------------------
    @property
    def num_features(self) -> int:
        return int(self.features.shape[1])

    @property
    def num_sets(self) -> int:
        return int(self.offsets.size - 1)

    @property
    def num_demos(self) -> int:
        return int(self.demo_set.size)

    @property
    def sizes(self) -> np.ndarray:
        """``(G,)`` number of alternatives in each set."""
        return np.diff(self.offsets)

    @property
    def demos_per_set(self) -> np.ndarray:
        """``(G,)`` how many demonstrations were chosen from each set (the exponent N of Eq. 4)."""
        return np.bincount(self.demo_set, minlength=self.num_sets).astype(np.int64)

    def set_features(self, g: int) -> np.ndarray:
        return self.features[self.offsets[g] : self.offsets[g + 1]]

    # -- constructors ------------------------------------------------------------------------
    @classmethod
    def shared(cls, features: Any, num_demos: int) -> ChoiceSets:
        """One set shared by all ``num_demos`` demonstrations (Eq. 4 exactly)."""
        feats = as_matrix(features, "choice set")
        if num_demos < 1:
            raise EmptyError("the demonstration set is empty")
        return cls(feats, np.array([0, feats.shape[0]]), np.zeros(num_demos, dtype=np.int64))

    @classmethod
    def per_demo(cls, sets: Sequence[Any]) -> ChoiceSets:
        """One set per demonstration, in demonstration order."""
        if len(sets) == 0:
            raise EmptyError("the demonstration set is empty (no choice sets given)")
        mats = [as_matrix(s, f"choice set {i}") for i, s in enumerate(sets)]
        widths = {m.shape[1] for m in mats}
        if len(widths) != 1:
            raise ShapeError(f"choice sets have different feature widths {sorted(widths)}")
        offs = np.concatenate([[0], np.cumsum([m.shape[0] for m in mats])])
        return cls(np.concatenate(mats, axis=0), offs, np.arange(len(mats), dtype=np.int64))

    def including_demos(self, demo_features: np.ndarray) -> ChoiceSets:
        """Return sets in which every demonstration is a member of its own set.

        The paper assumes xi in Xi_R ("it is trivial to add xi to Xi_R"); a demonstration whose
        feature vector is not (exactly) a row of its set is appended to that set.
        """
        demo_features = as_matrix(demo_features, "demo features", width=self.num_features)
        if demo_features.shape[0] != self.num_demos:
            raise ShapeError(
                f"{demo_features.shape[0]} demonstrations but the choice sets map "
                f"{self.num_demos} demonstrations"
            )
        extra: list[list[np.ndarray]] = [[] for _ in range(self.num_sets)]
        any_missing = False
        for i, g in enumerate(self.demo_set):
            s = self.set_features(int(g))
            row = demo_features[i]
            present = first_match(s, row) >= 0 or any(np.array_equal(e, row) for e in extra[g])
            if not present:
                extra[g].append(row)
                any_missing = True
        if not any_missing:
            return self
        blocks, offs = [], [0]
        for g in range(self.num_sets):
            block = self.set_features(g)
            if extra[g]:
                block = np.vstack([block, *extra[g]])
            blocks.append(block)
            offs.append(offs[-1] + block.shape[0])
        return ChoiceSets(np.vstack(blocks), np.asarray(offs), self.demo_set)


def first_match(rows: np.ndarray, row: np.ndarray) -> int:
    """Index of the first of ``rows`` (M, k) equal to ``row`` (k,) (``==`` per entry), or -1.

    Prunes candidates one column at a time while many remain (features with many ties), then
    compares the few left in one go: one pass over the first column instead of a full (M, k)
    comparison per query.
    """
    cand = np.flatnonzero(rows[:, 0] == row[0]) if rows.shape[1] else np.arange(rows.shape[0])
    j = 1
    while cand.size > _FEW_CANDIDATES and j < rows.shape[1]:
        cand = cand[rows[cand, j] == row[j]]
        j += 1
    if cand.size and j < rows.shape[1]:
        cand = cand[np.all(rows[cand, j:] == row[j:], axis=1)]
    return int(cand[0]) if cand.size else -1


#: :func:`first_match` compares whole rows once at most this many candidates are left.
_FEW_CANDIDATES = 32


def _nesting_depth(x: Any) -> int:
    """Nesting depth of a (possibly ragged) list of lists, following the first elements."""
    depth = 0
    while isinstance(x, Sequence | np.ndarray) and not isinstance(x, str | bytes):
        if isinstance(x, np.ndarray):
            return depth + x.ndim
        depth += 1
        if len(x) == 0:
            break
        x = x[0]
    return depth


def as_choice_sets(choice_sets: Any, num_demos: int) -> ChoiceSets:
    """Coerce the accepted spellings of choice sets into :class:`ChoiceSets`.

    Accepted: a :class:`ChoiceSets`; one ``(M, k)`` array shared by all demos; a sequence of
    ``num_demos`` arrays, one per demonstration.
    """
    if isinstance(choice_sets, ChoiceSets):
        if choice_sets.num_demos != num_demos:
            raise ShapeError(
                f"choice sets map {choice_sets.num_demos} demonstrations, got {num_demos}"
            )
        return choice_sets
    if isinstance(choice_sets, np.ndarray) and choice_sets.ndim == 2:
        return ChoiceSets.shared(choice_sets, num_demos)
    if isinstance(choice_sets, Sequence) and not isinstance(choice_sets, str | bytes):
        if len(choice_sets) == 0:
            raise EmptyError("no choice sets given")
        first = choice_sets[0]
        first_ndim = np.ndim(first) if isinstance(first, np.ndarray) else _nesting_depth(first)
        if first_ndim == 1:  # a list of rows: one shared set (as_matrix refuses ragged rows)
            return ChoiceSets.shared(as_matrix(choice_sets, "choice set"), num_demos)
        if len(choice_sets) != num_demos:
            raise ShapeError(
                f"got {len(choice_sets)} per-demonstration choice sets for {num_demos} demos"
            )
        return ChoiceSets.per_demo(choice_sets)
    raise ShapeError(
        "choice_sets must be a ChoiceSets, an (M, k) array or a list of one array per demo"
    )
