"""The nearest-neighbour crown prior: the crowns of the training trees that saw most alike.

A library holds, for every training pair (a generated tree seen by a capture camera, its seen
features spoiled like an extraction's: :mod:`datr_tools.training.crown`), the condition
(:meth:`~datr_tools.crown.tokens.SeenTree.condition`) and the true crown above the frame. A tree's
K crowns are those of the K pairs whose conditions, each field in units of its deviation over
the library, lie nearest (Euclidean) to the tree's; their spread is the prior's uncertainty.

Measured against the diffusion prior (:mod:`datr_tools.crown.model`) on the same pairs, it gave
lower height and branch-count errors and a lower whole-tree Chamfer distance on both the engine's
held-out trees and the tuning seed's extractions (the model card), so it is the shipped prior.
"""

from __future__ import annotations

from dataclasses import dataclass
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
    """

    conditions: np.ndarray
    leaders: np.ndarray
    primaries: np.ndarray
    offsets: np.ndarray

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
                handle, conditions=self.conditions, leaders=self.leaders, primaries=self.primaries, offsets=self.offsets
            )
        return path

    @classmethod
    def load(cls, folder: str | Path) -> CrownLibrary:
        """Read ``folder/library.npz`` (no pickled objects allowed).

        Raises
        ------
        DatrInputError
            When the file is missing, unreadable or its arrays do not fit together.
        """
        path = Path(folder) / LIBRARY_FILE
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {name: data[name] for name in ("conditions", "leaders", "primaries", "offsets")}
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

    def nearest(self, seen: SeenTree, *, samples: int) -> list[CrownTokens]:
        """The crowns of the ``samples`` pairs whose conditions are nearest to ``seen``'s, nearest first."""
        scale = np.maximum(self.conditions.std(axis=0), 1e-6)
        distance = np.linalg.norm((self.conditions - seen.condition()) / scale, axis=1)
        return [self.crown(int(k)) for k in np.argsort(distance, kind="stable")[:samples]]
