"""Digital-twin export: the cylinder model (QSM) of a skeleton as a mesh, and the skeleton itself.

Every skeleton edge (parent node -> child node) becomes one cylinder frustum whose end radii are
the two nodes' radii — a branch's first segment, which starts on the parent's centreline, takes
the branch's own radius at both ends, as in TreeQSM's cylinder lists. Files (metres):

- ``qsm.ply`` / ``qsm.obj`` / ``qsm.glb``: the closed frustums as one triangle mesh. PLY and OBJ
  are in the tree frame (z up, trunk base at the origin); GLB follows glTF (+Y up): the tree
  frame is turned x -> x, z -> y, y -> -z;
- ``qsm_cylinders.csv``: one row per cylinder (start, end, radii, length, branch, order, parent
  cylinder);
- ``skeleton.json`` (:meth:`TreeSkeleton.save`) and ``skeleton.ply``: nodes with ``radius``,
  ``branch_id`` and ``order`` properties and the edges as a PLY ``edge`` element.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from datr_tools.errors import DatrInputError
from datr_tools.io.atomic import atomic_path
from datr_tools.io.clouds import write_mesh
from datr_tools.skeleton.graph import TreeSkeleton

Z_UP_TO_Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])
QSM_FORMATS = ("ply", "obj", "glb")


def qsm_cylinders(skeleton: TreeSkeleton) -> pd.DataFrame:
    """The cylinder list of a skeleton: one row per edge, in node order.

    Returns
    -------
    pandas.DataFrame
        Columns ``cylinder_id``, ``start_x_m`` ... ``end_z_m``, ``start_radius_m``,
        ``end_radius_m``, ``length_m``, ``branch_id``, ``order``, ``parent_cylinder_id``
        (-1 for cylinders leaving the root).
    """
    edges = skeleton.edges()
    parents, children = edges[:, 0], edges[:, 1]
    start, end = skeleton.positions_m[parents], skeleton.positions_m[children]
    own_branch = skeleton.branch_ids[parents] == skeleton.branch_ids[children]
    start_radius = np.where(own_branch, skeleton.radii_m[parents], skeleton.radii_m[children])
    cylinder_of_child = np.full(skeleton.n_nodes, -1)
    cylinder_of_child[children] = np.arange(len(children))
    table = pd.DataFrame(
        {
            "cylinder_id": np.arange(len(children)),
            **{f"start_{a}_m": start[:, k] for k, a in enumerate("xyz")},
            **{f"end_{a}_m": end[:, k] for k, a in enumerate("xyz")},
            "start_radius_m": start_radius,
            "end_radius_m": skeleton.radii_m[children],
            "length_m": np.linalg.norm(end - start, axis=1),
            "branch_id": skeleton.branch_ids[children],
            "order": skeleton.orders[children],
            "parent_cylinder_id": cylinder_of_child[parents],
        }
    )
    return table


def qsm_mesh(skeleton: TreeSkeleton, *, sides: int = 12, min_radius_m: float = 0.001):
    """The cylinder model as one :class:`trimesh.Trimesh`: a closed frustum per skeleton edge.

    Parameters
    ----------
    skeleton : TreeSkeleton
    sides : int
        Vertices per ring.
    min_radius_m : float
        Radii below this (a node without a fit) are raised to it so that no frustum is flat.
    """
    import trimesh

    if sides < 3:
        raise DatrInputError("a cylinder needs at least 3 sides")
    table = qsm_cylinders(skeleton)
    table = table[table["length_m"] > 1e-9]
    if table.empty:
        raise DatrInputError("the skeleton has no edge of positive length: no cylinder model")
    start = table[[f"start_{a}_m" for a in "xyz"]].to_numpy()
    end = table[[f"end_{a}_m" for a in "xyz"]].to_numpy()
    radii = np.maximum(table[["start_radius_m", "end_radius_m"]].to_numpy(), min_radius_m)
    axis = (end - start) / table["length_m"].to_numpy()[:, None]
    helper = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(axis, u)
    angle = 2 * np.pi * np.arange(sides) / sides
    ring = np.cos(angle)[None, :, None] * u[:, None, :] + np.sin(angle)[None, :, None] * v[:, None, :]
    bottom = start[:, None, :] + radii[:, :1, None] * ring
    top = end[:, None, :] + radii[:, 1:, None] * ring
    n = len(start)
    per = 2 * sides + 2  # two rings and two cap centres per cylinder
    vertices = np.concatenate([bottom, top, start[:, None, :], end[:, None, :]], axis=1).reshape(-1, 3)
    j = np.arange(sides)
    k = (j + 1) % sides
    side = np.concatenate([np.stack([j, k, sides + k], 1), np.stack([j, sides + k, sides + j], 1)])
    caps = np.concatenate(
        [
            np.stack([np.full(sides, 2 * sides), k, j], 1),
            np.stack([np.full(sides, 2 * sides + 1), sides + j, sides + k], 1),
        ]
    )
    local = np.concatenate([side, caps])
    faces = (local[None, :, :] + per * np.arange(n)[:, None, None]).reshape(-1, 3)
    mesh = trimesh.Trimesh(
        vertices=vertices,
        faces=faces,
        process=False,
        face_attributes={"branch_id": np.repeat(table["branch_id"].to_numpy(), len(local))},
    )
    return mesh


def write_skeleton_ply(path: str | Path, skeleton: TreeSkeleton) -> Path:
    """Skeleton nodes (x, y, z, radius, branch_id, order) and edges as an ASCII PLY, atomically."""
    path = Path(path)
    edges = skeleton.edges()
    header = (
        "ply\nformat ascii 1.0\ncomment units m\ncomment DATR Tools skeleton: tree frame, z up, trunk base at the origin\n"
        f"element vertex {skeleton.n_nodes}\nproperty double x\nproperty double y\nproperty double z\n"
        "property double radius\nproperty int branch_id\nproperty int order\n"
        f"element edge {len(edges)}\nproperty int vertex1\nproperty int vertex2\nend_header\n"
    )
    nodes = "".join(
        f"{x:.6f} {y:.6f} {z:.6f} {r:.6f} {b} {o}\n"
        for (x, y, z), r, b, o in zip(
            skeleton.positions_m, skeleton.radii_m, skeleton.branch_ids, skeleton.orders, strict=True
        )
    )
    links = "".join(f"{a} {b}\n" for a, b in edges)
    with atomic_path(path) as tmp:
        tmp.write_text(header + nodes + links)
    return path


def export_qsm(
    skeleton: TreeSkeleton, folder: str | Path, *, formats: tuple[str, ...] = QSM_FORMATS, sides: int = 12
) -> dict[str, Path]:
    """Write the digital twin of a tree: cylinder mesh(es), cylinder table and skeleton files.

    Parameters
    ----------
    skeleton : TreeSkeleton
        Tree frame, metres (e.g. ``ExtractionResult.skeleton``).
    folder : str or Path
        Output folder (created).
    formats : tuple of str
        Mesh formats among ``"ply"``, ``"obj"``, ``"glb"``.
    sides : int
        Vertices per cylinder ring.

    Returns
    -------
    dict
        ``qsm_<format>``, ``cylinders``, ``skeleton_json`` and ``skeleton_ply`` paths.

    Examples
    --------
    The cylinder model of a bundled synthetic tree's true skeleton, one cylinder per edge:

    >>> import tempfile
    >>> import pandas as pd
    >>> from datr_tools.sample_data import sample_path
    >>> skeleton = TreeSkeleton.load(sample_path("synth", "r2s_4_0000", "skeleton.json"))
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     paths = export_qsm(skeleton, folder, formats=("ply",))
    ...     cylinders = pd.read_csv(paths["cylinders"])
    >>> sorted(paths)
    ['cylinders', 'qsm_ply', 'skeleton_json', 'skeleton_ply']
    >>> skeleton.n_nodes, len(cylinders)
    (1248, 1247)
    >>> cylinders.groupby("order").size().to_dict()  # trunk, primary branches, higher orders
    {0: 177, 1: 958, 2: 112}
    """
    unknown = set(formats) - set(QSM_FORMATS)
    if unknown:
        raise DatrInputError(f"unknown QSM mesh format(s) {sorted(unknown)}: use {', '.join(QSM_FORMATS)}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    mesh = qsm_mesh(skeleton, sides=sides)
    paths = {}
    for name in formats:
        out = mesh.copy()
        if name == "glb":
            out.apply_transform(Z_UP_TO_Y_UP)
        paths[f"qsm_{name}"] = write_mesh(folder / f"qsm.{name}", out)
    with atomic_path(folder / "qsm_cylinders.csv") as tmp:
        qsm_cylinders(skeleton).to_csv(tmp, index=False)
    paths["cylinders"] = folder / "qsm_cylinders.csv"
    paths["skeleton_json"] = skeleton.save(folder / "skeleton.json")
    paths["skeleton_ply"] = write_skeleton_ply(folder / "skeleton.ply", skeleton)
    return paths
