"""Generalised-cylinder meshes of tree skeletons (metres, the skeleton's frame).

Every branch becomes one closed tube: rings around its centreline (parallel-transport frames,
so the surface does not twist), a flat disc at its base (buried inside the parent branch, or on
the ground for the trunk) and a hemispherical dome at its tip. Each tube is watertight on its
own; tubes overlap where a branch leaves its parent, which ray casting does not mind.
"""

from __future__ import annotations

import numpy as np
import trimesh

from datr_tools.errors import DatrInputError
from datr_tools.skeleton.graph import TRUNK_BRANCH_ID, TreeSkeleton

# Vertex attributes carried by the mesh for texturing (see :func:`tube_mesh`).
BARK_ATTRIBUTES = ("arc_m", "cos_theta", "sin_theta", "radius_m")


def _tube_axis(skeleton: TreeSkeleton, branch_id: int) -> tuple[np.ndarray, np.ndarray]:
    """Centreline and radii of one branch's tube, from the attachment point outwards.

    The attachment node belongs to the parent, so the tube starts there with the radius of the
    branch's own first node; repeated points are dropped.
    """
    nodes = skeleton.branch_nodes(branch_id)
    start = skeleton.attachment_node(branch_id)
    points = skeleton.positions_m[nodes]
    radii = skeleton.radii_m[nodes]
    if start >= 0:
        points = np.vstack([skeleton.positions_m[start], points])
        radii = np.concatenate([radii[:1], radii])
    keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9])
    return points[keep], radii[keep]


def _transport_frames(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tangents and rotation-minimising normals / binormals along a polyline, each (M, 3)."""
    segments = np.diff(points, axis=0)
    segments /= np.linalg.norm(segments, axis=1, keepdims=True)
    tangents = np.empty_like(points)
    tangents[0], tangents[-1] = segments[0], segments[-1]
    tangents[1:-1] = segments[:-1] + segments[1:]
    norms = np.linalg.norm(tangents, axis=1, keepdims=True)
    # A full reversal has no bisector; fall back to the incoming segment there.
    flat = norms[:, 0] < 1e-9
    tangents[flat] = np.vstack([segments[:1], segments])[flat]
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)

    normals = np.empty_like(points)
    helper = np.eye(3)[int(np.argmin(np.abs(tangents[0])))]
    normal = np.cross(tangents[0], helper)
    normal /= np.linalg.norm(normal)
    for i, tangent in enumerate(tangents):
        projected = normal - (normal @ tangent) * tangent
        length = np.linalg.norm(projected)
        if length < 1e-6:  # the previous normal is parallel to this tangent: restart the frame
            projected = np.cross(tangent, np.eye(3)[int(np.argmin(np.abs(tangent)))])
            length = np.linalg.norm(projected)
        normal = projected / length
        normals[i] = normal
    return tangents, normals, np.cross(tangents, normals)


def _tube(points, radii, sides, *, dome_rings=2):
    """Vertices, faces and bark attributes of one closed tube."""
    tangents, normals, binormals = _transport_frames(points)
    theta = 2 * np.pi * np.arange(sides) / sides
    cos, sin = np.cos(theta), np.sin(theta)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])

    # Dome rings at the tip: latitude phi from the last ring towards the apex.
    phis = np.pi / 2 * np.arange(1, dome_rings + 1) / (dome_rings + 1)
    tip_r, tip_t, tip_p = radii[-1], tangents[-1], points[-1]
    ring_centres = np.vstack([points, tip_p + np.outer(tip_r * np.sin(phis), tip_t)])
    ring_radii = np.concatenate([radii, tip_r * np.cos(phis)])
    ring_normals = np.vstack([normals, np.repeat(normals[-1:], dome_rings, axis=0)])
    ring_binormals = np.vstack([binormals, np.repeat(binormals[-1:], dome_rings, axis=0)])
    ring_arc = np.concatenate([arc, arc[-1] + tip_r * np.sin(phis)])
    n_rings = len(ring_centres)

    offsets = ring_normals[:, None, :] * cos[None, :, None] + ring_binormals[:, None, :] * sin[None, :, None]
    rings = ring_centres[:, None, :] + ring_radii[:, None, None] * offsets
    base_centre, apex = points[0], tip_p + tip_r * tip_t
    vertices = np.vstack([rings.reshape(-1, 3), base_centre, apex])
    base_index, apex_index = n_rings * sides, n_rings * sides + 1

    i, j = np.meshgrid(np.arange(n_rings - 1), np.arange(sides), indexing="ij")
    a = i * sides + j
    b = i * sides + (j + 1) % sides
    c = (i + 1) * sides + (j + 1) % sides
    d = (i + 1) * sides + j
    side_faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    jj = np.arange(sides)
    base_faces = np.stack([np.full(sides, base_index), (jj + 1) % sides, jj], axis=1)
    last = (n_rings - 1) * sides
    apex_faces = np.stack([last + jj, last + (jj + 1) % sides, np.full(sides, apex_index)], axis=1)
    faces = np.concatenate([side_faces, base_faces, apex_faces])

    attributes = {
        "arc_m": np.concatenate([np.repeat(ring_arc, sides), [0.0, arc[-1] + tip_r]]),
        "cos_theta": np.concatenate([np.tile(cos, n_rings), [1.0, 1.0]]),
        "sin_theta": np.concatenate([np.tile(sin, n_rings), [0.0, 0.0]]),
        "radius_m": np.concatenate([np.repeat(ring_radii, sides), [radii[0], 0.0]]),
    }
    return vertices, faces, attributes


def tube_mesh(
    skeleton: TreeSkeleton,
    *,
    trunk_sides: int = 48,
    branch_sides: int = 12,
    twig_sides: int = 8,
    dome_rings: int = 2,
) -> trimesh.Trimesh:
    """A generalised-cylinder surface of a skeleton: one closed tube per branch.

    Parameters
    ----------
    skeleton : TreeSkeleton
        Centrelines and radii (metres).
    trunk_sides, branch_sides, twig_sides : int
        Vertices per ring on the trunk (order 0), primary branches (order 1) and higher orders.
        The trunk's default of 48 keeps a horizontal section's diameter within 0.2 % of the
        skeleton's (the inscribed polygon of n sides loses 1 - cos(pi / n) of the radius).
    dome_rings : int
        Rings of the hemispherical cap closing each tip.

    Returns
    -------
    trimesh.Trimesh
        Mesh in the skeleton's frame (not merged or re-ordered). ``face_attributes["branch_id"]``
        (int64, per face) names the branch of each face; ``vertex_attributes`` hold the bark
        coordinates ``arc_m`` (distance along the branch from its base, m), ``cos_theta`` and
        ``sin_theta`` (angle around the branch) and ``radius_m``, for texturing.
    """
    if min(trunk_sides, branch_sides, twig_sides) < 3 or dome_rings < 0:
        raise DatrInputError("tube_mesh needs at least 3 sides per ring and a non-negative dome_rings")
    vertices, faces, branch_of_face = [], [], []
    attributes: dict[str, list[np.ndarray]] = {name: [] for name in BARK_ATTRIBUTES}
    count = 0
    for branch_id in np.unique(skeleton.branch_ids):
        points, radii = _tube_axis(skeleton, int(branch_id))
        if len(points) < 2:
            continue
        order = skeleton.branch_order(int(branch_id))
        sides = trunk_sides if branch_id == TRUNK_BRANCH_ID else branch_sides if order == 1 else twig_sides
        v, f, attrs = _tube(points, radii, sides, dome_rings=dome_rings)
        vertices.append(v)
        faces.append(f + count)
        branch_of_face.append(np.full(len(f), branch_id, dtype=np.int64))
        for name in BARK_ATTRIBUTES:
            attributes[name].append(attrs[name])
        count += len(v)
    if not vertices:
        raise DatrInputError("skeleton has no branch with two distinct points: nothing to mesh")
    return trimesh.Trimesh(
        vertices=np.concatenate(vertices),
        faces=np.concatenate(faces),
        vertex_attributes={name: np.concatenate(values) for name, values in attributes.items()},
        face_attributes={"branch_id": np.concatenate(branch_of_face)},
        process=False,
    )


def section_diameter(
    mesh: trimesh.Trimesh, *, height_m: float, centre_xy: np.ndarray, search_radius_m: float = 0.1
) -> float:
    """Area-equivalent diameter (m) of a mesh's horizontal section around a vertical axis.

    The plane z = ``height_m`` cuts the mesh; the segments within ``search_radius_m`` of
    ``centre_xy`` (the trunk centreline at that height) bound one section, whose area A gives
    the diameter 2 sqrt(A / pi). Used to check ground-truth trunk diameters against meshes;
    the section must be clear of other branches.

    Examples
    --------
    A 5 cm cylinder, then a bundled synthetic tree's trunk cut at 30 cm around its centreline,
    beside the tree's true trunk diameter (cm):

    >>> import json
    >>> import numpy as np
    >>> import trimesh
    >>> from datr_tools.io.clouds import read_mesh
    >>> from datr_tools.sample_data import sample_path
    >>> post = trimesh.creation.cylinder(radius=0.025, height=1.0, sections=64)
    >>> round(section_diameter(post, height_m=0.3, centre_xy=np.zeros(2)), 3)
    0.05
    >>> tree = sample_path("synth", "r2s_4_0000")
    >>> skeleton = TreeSkeleton.load(tree / "skeleton.json")
    >>> trunk = skeleton.positions_m[skeleton.branch_nodes(TRUNK_BRANCH_ID)]
    >>> centre = np.array([np.interp(0.3, trunk[:, 2], trunk[:, k]) for k in range(2)])
    >>> cut_cm = 100 * section_diameter(read_mesh(tree / "tree.ply"), height_m=0.3, centre_xy=centre)
    >>> truth_cm = json.loads((tree / "traits.json").read_text())["trunk_diameter_cm"]
    >>> round(cut_cm, 2), round(truth_cm, 2)
    (4.72, 4.73)
    """
    segments = trimesh.intersections.mesh_plane(mesh, plane_normal=[0, 0, 1], plane_origin=[0, 0, height_m])
    if len(segments) == 0:
        raise DatrInputError(f"the mesh does not reach z = {height_m} m")
    ends = segments[:, :, :2] - np.asarray(centre_xy, dtype=np.float64)[:2]
    near = np.all(np.linalg.norm(ends, axis=2) < search_radius_m, axis=1)
    a, b = ends[near, 0], ends[near, 1]
    # Fan triangles from the centre: the cut segments come unoriented, and a trunk section is
    # star-shaped around its centreline.
    area = 0.5 * np.sum(np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    return float(2 * np.sqrt(area / np.pi))
