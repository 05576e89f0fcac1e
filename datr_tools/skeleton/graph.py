"""The tree skeleton: a rooted tree of centreline nodes with radii, branch ids and orders.

The same type carries the ground truth of a synthetic tree (``datr_tools.synth``) and the
skeleton extracted from a point cloud (``datr_tools.skeleton``), so that one function,
:func:`datr_tools.traits.traits_from_skeleton`, defines the traits for both.

Structure: node ``i`` hangs from ``parents[i]`` (-1 for the root, the base of the trunk).
All nodes of one branch share a ``branch_ids`` value and form a path from the node
nearest the parent branch outwards; the parent of a branch's first node lies on the parent
branch (the attachment). Branch 0 is the trunk / central leader (order 0); branches attached
to it are primary (order 1); branches attached to primaries are order 2, and so on.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.atomic import write_json_atomic
from datr_tools.io.json_files import read_json_object

if TYPE_CHECKING:
    import networkx

TRUNK_BRANCH_ID = 0


@dataclass(frozen=True)
class TreeSkeleton:
    """A tree skeleton in metres (z up, trunk base at the origin in the tree frame).

    Attributes
    ----------
    positions_m : ndarray, shape (N, 3), float64
        Centreline node positions in metres.
    radii_m : ndarray, shape (N,), float64
        Branch radius at each node in metres.
    parents : ndarray, shape (N,), int64
        Parent node index of each node, -1 for the root (exactly one root, node 0).
    branch_ids : ndarray, shape (N,), int64
        Branch of each node; 0 is the trunk.
    orders : ndarray, shape (N,), int64
        Branch order of each node: 0 trunk, 1 primary, 2 secondary.
    """

    positions_m: np.ndarray
    radii_m: np.ndarray
    parents: np.ndarray
    branch_ids: np.ndarray
    orders: np.ndarray

    def __post_init__(self):
        arrays = {
            "positions_m": np.asarray(self.positions_m, dtype=np.float64),
            "radii_m": np.asarray(self.radii_m, dtype=np.float64),
            "parents": np.asarray(self.parents, dtype=np.int64),
            "branch_ids": np.asarray(self.branch_ids, dtype=np.int64),
            "orders": np.asarray(self.orders, dtype=np.int64),
        }
        n = len(arrays["positions_m"])
        if n == 0 or arrays["positions_m"].shape != (n, 3):
            raise DatrInputError(
                f"skeleton positions must have shape (N, 3) with N > 0, got {arrays['positions_m'].shape}"
            )
        for name in ("radii_m", "parents", "branch_ids", "orders"):
            if arrays[name].shape != (n,):
                raise DatrInputError(f"skeleton {name} must have shape ({n},), got {arrays[name].shape}")
        parents = arrays["parents"]
        if parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, n)):
            raise DatrInputError(
                "skeleton nodes must be topologically ordered: node 0 is the root and every parent precedes its child"
            )
        if not np.all(np.isfinite(arrays["positions_m"])) or not np.all(arrays["radii_m"] >= 0):
            raise DatrInputError("skeleton positions must be finite and radii non-negative")
        for name, value in arrays.items():
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def n_nodes(self) -> int:
        return len(self.positions_m)

    def branch_nodes(self, branch_id: int) -> np.ndarray:
        """Node indices of one branch, from its base outwards."""
        return np.flatnonzero(self.branch_ids == branch_id)

    def branch_order(self, branch_id: int) -> int:
        return int(self.orders[self.branch_nodes(branch_id)[0]])

    def attachment_node(self, branch_id: int) -> int:
        """The node of the parent branch this branch leaves from (-1 for the trunk)."""
        return int(self.parents[self.branch_nodes(branch_id)[0]])

    def parent_branch(self, branch_id: int) -> int:
        """Branch id of the parent branch (-1 for the trunk)."""
        node = self.attachment_node(branch_id)
        return -1 if node < 0 else int(self.branch_ids[node])

    def branch_polyline(self, branch_id: int) -> np.ndarray:
        """Centreline of a branch from its attachment point on the parent branch, shape (M, 3)."""
        nodes = self.branch_nodes(branch_id)
        start = self.attachment_node(branch_id)
        if start >= 0:
            nodes = np.concatenate([[start], nodes])
        return self.positions_m[nodes]

    def edges(self) -> np.ndarray:
        """(parent, child) pairs, shape (N - 1, 2)."""
        children = np.arange(1, self.n_nodes)
        return np.stack([self.parents[children], children], axis=1)

    def to_networkx(self) -> networkx.Graph:
        """An undirected graph with node attributes ``pos``, ``radius``, ``branch_id``, ``order``."""
        import networkx as nx

        graph = nx.Graph()
        for i in range(self.n_nodes):
            graph.add_node(
                i,
                pos=self.positions_m[i],
                radius=float(self.radii_m[i]),
                branch_id=int(self.branch_ids[i]),
                order=int(self.orders[i]),
            )
        for parent, child in self.edges():
            graph.add_edge(
                int(parent),
                int(child),
                length=float(np.linalg.norm(self.positions_m[child] - self.positions_m[parent])),
            )
        return graph

    def transformed(self, transform: np.ndarray, *, scale: float = 1.0) -> TreeSkeleton:
        """The skeleton under ``p -> R (scale p) + t`` for a 4x4 rigid ``transform``; radii scale too."""
        transform = np.asarray(transform, dtype=np.float64)
        positions = (scale * self.positions_m) @ transform[:3, :3].T + transform[:3, 3]
        return TreeSkeleton(positions, self.radii_m * scale, self.parents, self.branch_ids, self.orders)

    def to_dict(self) -> dict:
        return {
            "units": "m",
            "positions_m": self.positions_m.tolist(),
            "radii_m": self.radii_m.tolist(),
            "parents": self.parents.tolist(),
            "branch_ids": self.branch_ids.tolist(),
            "orders": self.orders.tolist(),
        }

    def save(self, path: str | Path) -> Path:
        """Write ``skeleton.json`` atomically."""
        return write_json_atomic(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> TreeSkeleton:
        data = read_json_object(path, what="skeleton")
        missing = [k for k in ("positions_m", "radii_m", "parents", "branch_ids", "orders") if k not in data]
        if missing:
            raise DatrInputError(f"skeleton JSON lacks {', '.join(missing)}", path)
        try:
            return cls(data["positions_m"], data["radii_m"], data["parents"], data["branch_ids"], data["orders"])
        except DatrInputError as error:
            raise DatrInputError(str(error), path) from None
