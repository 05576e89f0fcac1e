"""The nearest-neighbour crown prior: the crowns of the training trees that saw most alike.

A library holds, for every training pair (a generated tree seen by a capture camera, its seen
features spoiled like an extraction's: :mod:`datr_tools.training.crown`), the condition
(:meth:`~datr_tools.crown.tokens.SeenTree.condition`) and the true crown above the frame. A tree's
K crowns are those of the K pairs whose conditions, each field in units of its deviation over
the library and times its weight, lie nearest (Euclidean) to the tree's; their spread is the
prior's uncertainty. The weights say how much each field counts: all 1 in the shipped library;
``datr crown-train --training.weight-trees N`` fits them on held-out generated trees
(:func:`datr_tools.training.crown.fit_field_weights`), which measured better on those trees and
worse through the pipeline (the model card).

Measured against the diffusion prior (:mod:`datr_tools.crown.model`) on the same pairs, it gave
lower height and branch-count errors and a lower whole-tree Chamfer distance on both the engine's
held-out trees and the tuning seed's extractions (the model card), so it is the shipped prior.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from datr_tools.crown.tokens import CONDITION_FIELDS, LEADER_FIELDS, PRIMARY_FIELDS, CrownTokens, SeenTree
from datr_tools.errors import DatrInputError

LIBRARY_FILE = "library.npz"


@dataclass(frozen=True)
class CrownLibrary:
    """Conditions and crowns of the training pairs.

    Attributes
    ----------
    conditions : ndarray, shape (N, len(CONDITION_FIELDS)), float32
    leaders : ndarray, shape (N, len(LEADER_FIELDS)), float32
    primaries : ndarray, shape (M, len(PRIMARY_FIELDS)), float32
        Every pair's primaries, pair after pair.
    offsets : ndarray, shape (N + 1,), int64
        Pair k's primaries are ``primaries[offsets[k]:offsets[k + 1]]``.
    field_weights : ndarray, shape (len(CONDITION_FIELDS),), float32
        Weight of each standardised condition field in the distance (non-negative, not all
        zero); all ones where the library was built without fitting them.
    """

    conditions: np.ndarray
    leaders: np.ndarray
    primaries: np.ndarray
    offsets: np.ndarray
    field_weights: np.ndarray = field(default_factory=lambda: np.ones(len(CONDITION_FIELDS), np.float32))

    def __post_init__(self):
        n = len(self.conditions)
        if (
            n == 0
            or self.conditions.shape != (n, len(CONDITION_FIELDS))
            or self.leaders.shape != (n, len(LEADER_FIELDS))
            or self.primaries.ndim != 2
            or self.primaries.shape[1] != len(PRIMARY_FIELDS)
            or self.offsets.shape != (n + 1,)
            or self.offsets[-1] != len(self.primaries)
        ):
            raise DatrInputError("a crown library's arrays do not fit together (or are empty)")
        weights = self.field_weights
        if (
            weights.shape != (len(CONDITION_FIELDS),)
            or not np.all(np.isfinite(weights) & (weights >= 0))
            or not weights.any()
        ):
            raise DatrInputError(
                "a crown library's field weights must be one non-negative number per condition field, not all zero"
            )

    @classmethod
    def from_pairs(cls, pairs: list[tuple[SeenTree, CrownTokens]]) -> CrownLibrary:
        """The library of (seen tree, crown) pairs."""
        counts = [len(crown.primaries) for _, crown in pairs]
        return cls(
            conditions=np.stack([seen.condition() for seen, _ in pairs]).astype(np.float32),
            leaders=np.stack([crown.leader for _, crown in pairs]).astype(np.float32),
            primaries=np.vstack([crown.primaries for _, crown in pairs])
            .reshape(-1, len(PRIMARY_FIELDS))
            .astype(np.float32),
            offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        )

    def save(self, folder: str | Path) -> Path:
        """``folder/library.npz`` (plain arrays), atomically; returns its path."""
        from datr_tools.io.atomic import atomic_path

        path = Path(folder) / LIBRARY_FILE
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp, open(tmp, "wb") as handle:
            np.savez_compressed(
                handle,
                conditions=self.conditions,
                leaders=self.leaders,
                primaries=self.primaries,
                offsets=self.offsets,
                field_weights=self.field_weights,
            )
        return path

    @classmethod
    def load(cls, folder: str | Path) -> CrownLibrary:
        """Read ``folder/library.npz`` (no pickled objects allowed); a library saved without field
        weights (before 2026-12-25) weighs every field alike.

        Raises
        ------
        DatrInputError
            When the file is missing, unreadable or its arrays do not fit together.
        """
        path = Path(folder) / LIBRARY_FILE
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {name: data[name] for name in ("conditions", "leaders", "primaries", "offsets")}
                if "field_weights" in data:
                    arrays["field_weights"] = data["field_weights"]
        except (OSError, KeyError, ValueError) as error:
            raise DatrInputError(f"not a crown library ({error})", path) from None
        try:
            return cls(**arrays)
        except DatrInputError as error:
            raise DatrInputError(str(error), path) from None

    def crown(self, k: int) -> CrownTokens:
        """Pair k's crown."""
        rows = self.primaries[self.offsets[k] : self.offsets[k + 1]]
        return CrownTokens(leader=self.leaders[k].astype(np.float64), primaries=rows.astype(np.float64))

    def with_field_weights(self, weights: np.ndarray) -> CrownLibrary:
        """The same library with other field weights (shape (len(CONDITION_FIELDS),))."""
        return replace(self, field_weights=np.asarray(weights, dtype=np.float32))

    def nearest_pairs(
        self, conditions: np.ndarray, *, samples: int, field_weights: np.ndarray | None = None
    ) -> np.ndarray:
        """Indices of the ``samples`` pairs nearest to each condition, nearest first.

        Parameters
        ----------
        conditions : ndarray, shape (V, len(CONDITION_FIELDS))
            Conditions (:meth:`SeenTree.condition`) of V seen trees.
        samples : int
        field_weights : ndarray, shape (len(CONDITION_FIELDS),), optional
            Instead of the library's own (what fitting them tries).

        Returns
        -------
        ndarray, shape (V, samples), int64
        """
        weights = self.field_weights if field_weights is None else np.asarray(field_weights)
        scale = np.maximum(self.conditions.std(axis=0), 1e-6)
        rows = np.atleast_2d(conditions)
        found = np.empty((len(rows), min(samples, len(self.conditions))), dtype=np.int64)
        for start in range(0, len(rows), 64):  # 64 rows of distances to every pair at a time: ~60 MB
            chunk = rows[start : start + 64, None, :]
            distance = np.linalg.norm(weights * (self.conditions[None] - chunk) / scale, axis=2)
            found[start : start + 64] = np.argsort(distance, axis=1, kind="stable")[:, :samples]
        return found

    def nearest(self, seen: SeenTree, *, samples: int) -> list[CrownTokens]:
        """The crowns of the ``samples`` pairs whose conditions are nearest to ``seen``'s, nearest first."""
        return [self.crown(int(k)) for k in self.nearest_pairs(seen.condition(), samples=samples)[0]]
