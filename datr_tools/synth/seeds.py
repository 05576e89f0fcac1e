"""The real AppleQSM skeletons that seed the Real2Sim generator (``datr_tools/data/seeds/*.json``).

A seed file holds one real tall-spindle tree in centimetres: ``trunk_radius`` (base radius),
``trunk_points`` (centreline, base first), ``branch_points`` (one centreline polyline per
primary branch, starting on the trunk centreline), ``branch_points_radius`` (radius per branch
point), ``branch_internode_ratio`` (where each branch leaves the trunk, 0-1 of its height) and
``branch_angle`` (deg).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.json_files import read_json_object
from datr_tools.skeleton.graph import TreeSkeleton

CM = 0.01
SEED_KEYS = ("trunk_radius", "trunk_points", "branch_points", "branch_points_radius")


@dataclass(frozen=True)
class SeedTree:
    """One real tree of the seed set, in metres (z up, trunk base at the origin).

    Attributes
    ----------
    name : str
        File stem, e.g. ``"tree1"``.
    trunk_m : ndarray, shape (T, 3)
        Trunk centreline, base first.
    trunk_base_radius_m : float
        Trunk radius at the base.
    branches_m : tuple of ndarray, each shape (M, 3)
        Primary branch centrelines, each starting on the trunk centreline.
    branch_radii_m : tuple of ndarray, each shape (M,)
        Radius at each branch point.
    attachment_ratios : ndarray, shape (B,)
        Height of each branch's attachment as a fraction of the trunk height (0-1).
    """

    name: str
    trunk_m: np.ndarray
    trunk_base_radius_m: float
    branches_m: tuple
    branch_radii_m: tuple
    attachment_ratios: np.ndarray

    @property
    def height_m(self) -> float:
        return float(self.trunk_m[-1, 2] - self.trunk_m[0, 2])


def read_seed(path: str | Path) -> SeedTree:
    """Read one seed JSON (centimetres) into a :class:`SeedTree` in metres.

    The trunk base is moved to the origin. Branches with fewer than two points are dropped.

    Raises
    ------
    DatrInputError
        When the file is missing, is not JSON, or lacks the seed keys or has malformed arrays.
    """
    path = Path(path)
    data = read_json_object(path, what="seed skeleton")
    missing = [key for key in SEED_KEYS if key not in data]
    if missing:
        raise DatrInputError(f"seed skeleton JSON lacks {', '.join(missing)}", path)
    try:
        trunk = np.asarray(data["trunk_points"], dtype=np.float64) * CM
        base_radius = float(data["trunk_radius"]) * CM
        polylines = [np.asarray(points, dtype=np.float64).reshape(-1, 3) * CM for points in data["branch_points"]]
        radii = [np.asarray(r, dtype=np.float64).reshape(-1) * CM for r in data["branch_points_radius"]]
    except (TypeError, ValueError) as error:
        raise DatrInputError(f"seed skeleton has a malformed array ({error})", path) from None
    if trunk.ndim != 2 or trunk.shape[1] != 3 or len(trunk) < 2 or not np.all(np.isfinite(trunk)):
        raise DatrInputError(f"trunk_points must be a finite (T, 3) array with T >= 2, got shape {trunk.shape}", path)
    if len(polylines) != len(radii) or any(len(p) != len(r) for p, r in zip(polylines, radii, strict=True)):
        raise DatrInputError("branch_points and branch_points_radius must have the same lengths", path)
    if not base_radius > 0:
        raise DatrInputError(f"trunk_radius must be positive, got {data['trunk_radius']}", path)
    origin = trunk[0].copy()
    trunk = trunk - origin
    keep = [i for i, p in enumerate(polylines) if len(p) >= 2 and np.all(np.isfinite(p))]
    branches = tuple(polylines[i] - origin for i in keep)
    branch_radii = tuple(np.clip(radii[i], 0.0, None) for i in keep)
    height = trunk[-1, 2]
    ratios = np.array([np.clip(b[0, 2] / height, 0.0, 1.0) for b in branches])
    return SeedTree(path.stem, trunk, base_radius, branches, branch_radii, ratios)


def seed_paths(folder: str | Path | None = None) -> list[Path]:
    """The seed JSON files (``datr_tools/data/seeds/tree*.json`` by default), sorted by name."""
    if folder is None:
        from datr_tools.data import packaged_path

        folder = packaged_path("seeds")
    paths = sorted(Path(folder).glob("*.json"))
    if not paths:
        raise DatrInputError("no seed skeleton JSON files in folder", folder)
    return paths


def load_seeds(folder: str | Path | None = None) -> tuple[SeedTree, ...]:
    """All seed trees of a folder (the bundled five by default)."""
    return tuple(read_seed(path) for path in seed_paths(folder))


def trunk_radius_profile(trunk_m: np.ndarray, base_radius_m: float, *, taper: float) -> np.ndarray:
    """Linear taper along the trunk: ``r(s) = r0 (1 + taper s / L)`` for arc length s of L.

    The seeds give only the trunk's base radius; ``taper`` = -0.4 (the public generator's value)
    makes the top 60 % of the base radius.
    """
    steps = np.linalg.norm(np.diff(trunk_m, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    return base_radius_m * (1.0 + taper * arc / arc[-1])


def load_seed_skeleton(path: str | Path, *, trunk_taper: float = -0.4) -> TreeSkeleton:
    """A seed JSON as a :class:`TreeSkeleton` (metres, z up, trunk base at the origin).

    Parameters
    ----------
    path : str or Path
        A seed file (``datr_tools/data/seeds/treeN.json``, centimetres).
    trunk_taper : float
        Relative radius change from trunk base to top (the seeds carry only the base radius).

    Returns
    -------
    TreeSkeleton
        Trunk nodes first (branch 0, order 0), then one order-1 branch per seed polyline,
        attached to the trunk node nearest its first point; branch radii as in the seed.
    """
    seed = read_seed(path)
    positions = [seed.trunk_m]
    radii = [trunk_radius_profile(seed.trunk_m, seed.trunk_base_radius_m, taper=trunk_taper)]
    n_trunk = len(seed.trunk_m)
    parents = [np.arange(-1, n_trunk - 1)]
    branch_id_parts = [np.zeros(n_trunk, dtype=np.int64)]
    count = n_trunk
    for k, (polyline, branch_radii) in enumerate(zip(seed.branches_m, seed.branch_radii_m, strict=True), start=1):
        attachment = int(np.argmin(np.linalg.norm(seed.trunk_m - polyline[0], axis=1)))
        positions.append(polyline)
        radii.append(branch_radii)
        parents.append(np.concatenate([[attachment], count + np.arange(len(polyline) - 1)]))
        branch_id_parts.append(np.full(len(polyline), k, dtype=np.int64))
        count += len(polyline)
    branch_ids = np.concatenate(branch_id_parts)
    return TreeSkeleton(
        positions_m=np.concatenate(positions),
        radii_m=np.concatenate(radii),
        parents=np.concatenate(parents),
        branch_ids=branch_ids,
        orders=(branch_ids > 0).astype(np.int64),
    )
