"""``external``: reconstructions made by other tools (COLMAP, Nerfacto, InstantMesh, ...).

One file per tree in a folder, named by tree id: ``<folder>/<tree_id>.ply`` (cloud or mesh),
``.obj``, ``.glb``/``.gltf``, ``.stl``, ``.pcd``, ``.las``/``.laz``, ``.xyz`` or ``.npy``. The
file is read with :func:`datr_tools.io.clouds.read_cloud` (its unit declared here or stated by
the file); a mesh is sampled to points and kept as the reconstruction's mesh. The file's frame
is declared: ``world`` (the frame of the capture's camera poses — the tree frame of a
``datr synth`` tree, as a COLMAP/Nerfacto run with the trajectory poses gives) or ``camera``
(the capture view's camera frame). Tools that cannot give a metric result (InstantMesh) set
``metric=False`` so the pipeline retrieves the scale from the ZED cloud.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import transform_points
from datr_tools.recon.base import CrownOption, Reconstruction, register_method


@dataclass(frozen=True)
class ExternalConfig(CrownOption):
    """Where the external reconstructions are and how to read them.

    Attributes
    ----------
    infer_crown : bool
        Off by default: another tool's reconstruction may hold the whole tree
        (:class:`~datr_tools.recon.base.CrownOption`).
    folder : str
        Folder with one file per tree id.
    frame : {"world", "camera"}
        Frame of the files' coordinates.
    units : str or None
        Unit of the files' coordinates (m, cm, mm); None reads it from each file.
    metric : bool
        False when the files' scale is not to be trusted (scale retrieval then applies).
    mesh_points : int
        Points sampled on a mesh surface.
    """

    infer_crown: bool = False
    folder: str = "external"
    frame: str = "world"
    units: str | None = None
    metric: bool = True
    mesh_points: int = 100_000


def find_external_file(folder: str | Path, tree_id: str) -> Path:
    """The file of ``tree_id`` in ``folder`` (exactly one supported suffix)."""
    from datr_tools.io.clouds import MESH_SUFFIXES, POINT_SUFFIXES

    folder = Path(folder)
    if not folder.is_dir():
        raise DatrInputError("external reconstruction folder not found", folder)
    suffixes = set(POINT_SUFFIXES) | set(MESH_SUFFIXES)
    found = sorted(p for p in folder.glob(f"{tree_id}.*") if p.suffix.lower() in suffixes)
    if not found:
        raise DatrInputError(f"no reconstruction for tree {tree_id!r} (expected {tree_id}.ply|.obj|.glb|...)", folder)
    if len(found) > 1:
        raise DatrInputError(
            f"several reconstructions for tree {tree_id!r}: {', '.join(p.name for p in found)}", folder
        )
    return found[0]


@register_method(
    "external",
    config_type=ExternalConfig,
    description="a reconstruction made by another tool, read from FOLDER/<tree_id>.ply|.obj|.glb",
)
def reconstruct_external(tree, masked, *, config: ExternalConfig, debug: bool = False) -> Reconstruction:
    """Read the tree's file from ``config.folder`` and express it in the capture view's camera frame."""
    from datr_tools.io.clouds import METRES_PER_UNIT, is_mesh_file, read_cloud, read_mesh

    if config.frame not in ("world", "camera"):
        raise DatrInputError(f"external frame must be 'world' or 'camera', got {config.frame!r}")
    path = find_external_file(config.folder, tree.tree_id)
    cloud = read_cloud(path, units=config.units, mesh_points=config.mesh_points)
    world_to_camera = np.linalg.inv(tree.camera.pose) if config.frame == "world" else np.eye(4)
    vertices = faces = None
    if is_mesh_file(path):
        mesh = read_mesh(path)
        vertices = transform_points(world_to_camera, np.asarray(mesh.vertices) * METRES_PER_UNIT[cloud.units])
        faces = np.asarray(mesh.faces)
    return Reconstruction(
        points_m=transform_points(world_to_camera, cloud.points_m),
        method="external",
        metric=config.metric,
        mesh_vertices_m=vertices,
        mesh_faces=faces,
        debug={"source": str(path), "units": cloud.units, "units_source": cloud.units_source} if debug else {},
    )
