"""The orchard around a synthetic tree: its row, the row behind, ground, trellis and sky.

World frame = the target tree's frame: z up, the target's trunk base at the origin, the tree
row along x (y = 0), the robot's alley at negative y (the camera looks towards +y), the next
row ``back_row_offset_m`` behind at positive y.

Every surface is one triangle soup with per-face labels and materials, so a single ray cast
gives depth, labels and everything shading needs. Label values (``labels_XXXX.png``) are
:data:`LABELS`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.skeleton.mesh import BARK_ATTRIBUTES, tube_mesh
from datr_tools.synth.generator import SyntheticTree, TreeConfig, generate_tree
from datr_tools.synth.streams import stream

LABELS = {
    "sky": 0,
    "target_tree": 1,
    "neighbour_tree": 2,
    "ground": 3,
    "post": 4,
    "wire": 5,
    "back_row_tree": 6,
}
MATERIALS = {"bark": 0, "ground": 1, "wood": 2, "metal": 3}
SKIES = ("clear", "overcast")


@dataclass(frozen=True)
class SceneConfig(Config):
    """The orchard block around the target tree.

    Attributes
    ----------
    tree_spacing_range_m : tuple of float
        In-row distance between neighbouring trunks.
    neighbours_per_side : int
        Trees on each side of the target in its row (enough for a 30-frame trajectory).
    back_row_offset_range_m : tuple of float
        Distance from the target row to the row behind it.
    back_row_half_length_m : float
        The back row spans x in [-this, this].
    far_rows : int
        Further rows behind the back row (same row spacing), coarse meshes, labelled as back
        row: they fill the horizon as in an orchard block and lie beyond the depth range.
    tree_variants : int
        Distinct neighbour trees generated per scene; every neighbour is one of them, turned
        about its trunk (and mirrored), which keeps a scene cheap to build.
    row_jitter_m : float
        Standard deviation of trunk positions across the row.
    post_spacing_m : float
        Distance between trellis posts along a row.
    post_diameter_m, post_height_m : float
        Wooden trellis posts.
    wire_heights_m : tuple of float
        Trellis wires along each row.
    wire_diameter_m : float
        Steel wire thickness.
    sky : str
        ``"clear"``, ``"overcast"`` or ``"random"`` (``overcast_probability`` of the scenes overcast).
    overcast_probability : float
        Used when ``sky`` is ``"random"``.
    sun_elevation_range_deg : tuple of float
        Sun elevation on clear days.
    neighbour_tree : TreeConfig
        How neighbour trees are drawn (coarser meshes than the target).
    """

    tree_spacing_range_m: tuple[float, float] = (0.6, 1.2)
    neighbours_per_side: int = 4
    back_row_offset_range_m: tuple[float, float] = (3.0, 4.0)
    back_row_half_length_m: float = 5.0
    far_rows: int = 2
    tree_variants: int = 3
    row_jitter_m: float = 0.04
    post_spacing_m: float = 6.0
    post_diameter_m: float = 0.10
    post_height_m: float = 3.0
    wire_heights_m: tuple[float, ...] = (0.9, 1.5, 2.1, 2.7)
    wire_diameter_m: float = 0.004
    sky: str = "random"
    overcast_probability: float = 0.5
    sun_elevation_range_deg: tuple[float, float] = (20.0, 55.0)
    neighbour_tree: TreeConfig = field(
        default_factory=lambda: TreeConfig(mode="mixed", trunk_sides=12, branch_sides=6, twig_sides=5)
    )

    def __post_init__(self):
        if self.sky not in (*SKIES, "random"):
            raise DatrInputError(f"SceneConfig.sky must be clear, overcast or random, got {self.sky!r}")
        if self.tree_variants < 1 or self.neighbours_per_side < 0:
            raise DatrInputError("SceneConfig needs tree_variants >= 1 and neighbours_per_side >= 0")


@dataclass(frozen=True)
class Lighting:
    """Sky and sun of a scene.

    Attributes
    ----------
    sky : str
        ``"clear"`` or ``"overcast"``.
    sun_direction : ndarray, shape (3,)
        Unit vector towards the sun (world frame).
    exposure : float
        Overall brightness factor of the capture.
    seed : int
        Seed of the procedural textures (bark, ground, clouds).
    """

    sky: str
    sun_direction: np.ndarray
    exposure: float
    seed: int


@dataclass(frozen=True)
class OrchardScene:
    """A triangle soup with per-face labels/materials and per-vertex shading attributes.

    Attributes
    ----------
    vertices : ndarray, shape (V, 3), float32
    faces : ndarray, shape (F, 3), uint32
    vertex_normals : ndarray, shape (V, 3), float32
        Smooth normals for shading.
    bark : ndarray, shape (V, 4), float32
        Bark coordinates per vertex (``arc_m``, ``cos_theta``, ``sin_theta``, ``radius_m``);
        zero off the trees.
    face_labels : ndarray, shape (F,), uint8
        :data:`LABELS` value of each face.
    face_materials : ndarray, shape (F,), uint8
        :data:`MATERIALS` value of each face.
    face_tints : ndarray, shape (F, 3), float32
        Base colour (linear RGB, 0-1) of each face.
    lighting : Lighting
    target : SyntheticTree
        The tree at the origin.
    parts : dict
        Where things stand (trunk positions of neighbours, back row, posts) for the record.
    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_normals: np.ndarray
    bark: np.ndarray
    face_labels: np.ndarray
    face_materials: np.ndarray
    face_tints: np.ndarray
    lighting: Lighting
    target: SyntheticTree
    parts: dict

    def raycasting_scene(self):
        """An open3d ``RaycastingScene`` of the whole soup (geometry id 0)."""
        import open3d as o3d

        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(self.vertices), o3d.core.Tensor(self.faces))  # type: ignore[call-overload]  # open3d's stub makes dtype and device required
        return scene

    def label_mesh(self, label: str) -> trimesh.Trimesh:
        """The faces of one label as a mesh (e.g. ``"target_tree"``), for checks and views."""
        keep = self.face_labels == LABELS[label]
        mesh = trimesh.Trimesh(self.vertices, self.faces[keep], process=False)
        mesh.remove_unreferenced_vertices()
        return mesh


class _SoupBuilder:
    def __init__(self):
        self.vertices, self.faces, self.normals, self.bark = [], [], [], []
        self.labels, self.materials, self.tints = [], [], []
        self.count = 0

    def add(self, mesh: trimesh.Trimesh, *, label: str, material: str, tint, transform=None, bark: bool = False):
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        normals = np.asarray(mesh.vertex_normals, dtype=np.float64)
        if transform is not None:
            vertices = vertices @ transform[:3, :3].T + transform[:3, 3]
            normals = normals @ transform[:3, :3].T
        self.vertices.append(vertices.astype(np.float32))
        self.normals.append(normals.astype(np.float32))
        self.faces.append((np.asarray(mesh.faces) + self.count).astype(np.uint32))
        if bark:
            self.bark.append(
                np.stack([mesh.vertex_attributes[name] for name in BARK_ATTRIBUTES], axis=1).astype(np.float32)
            )
        else:
            self.bark.append(np.zeros((len(vertices), 4), np.float32))
        n = len(mesh.faces)
        self.labels.append(np.full(n, LABELS[label], np.uint8))
        self.materials.append(np.full(n, MATERIALS[material], np.uint8))
        self.tints.append(np.broadcast_to(np.asarray(tint, np.float32), (n, 3)))
        self.count += len(vertices)

    def arrays(self) -> dict:
        return {
            "vertices": np.concatenate(self.vertices),
            "faces": np.concatenate(self.faces),
            "vertex_normals": np.concatenate(self.normals),
            "bark": np.concatenate(self.bark),
            "face_labels": np.concatenate(self.labels),
            "face_materials": np.concatenate(self.materials),
            "face_tints": np.concatenate(self.tints),
        }


def _turn(azimuth: float, position, mirror: bool = False) -> np.ndarray:
    c, s = np.cos(azimuth), np.sin(azimuth)
    transform = np.eye(4)
    transform[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag([-1.0 if mirror else 1.0, 1, 1])
    transform[:3, 3] = position
    return transform


def bark_tint(rng: np.random.Generator) -> np.ndarray:
    """A dormant apple bark colour (grey-brown, linear RGB 0-1)."""
    grey = rng.uniform(0.09, 0.17)
    warmth = rng.uniform(0.0, 0.035)
    return np.array([grey + warmth, grey + 0.3 * warmth, grey - 0.4 * warmth])


def _row_positions(rng, spacing_range, count_per_side: int) -> list[float]:
    xs, x = [], 0.0
    for _ in range(count_per_side):
        x += rng.uniform(*spacing_range)
        xs.append(x)
    left, x = [], 0.0
    for _ in range(count_per_side):
        x -= rng.uniform(*spacing_range)
        left.append(x)
    return sorted(left) + xs


def _add_far_rows(soup, rng, coarse, config: SceneConfig, back_offset: float, row_span_x: tuple[float, float]):
    """Rows beyond the back row (coarse meshes, labelled back row) along ``row_span_x`` widened
    by the view's spread with distance; their y positions."""
    far_rows = []
    for row in range(2, config.far_rows + 2):
        y0 = row * back_offset
        half_length = config.back_row_half_length_m + 0.5 * y0  # the view widens with distance
        x = row_span_x[0] - half_length + rng.uniform(0, 1.0)
        while x <= row_span_x[1] + half_length:
            transform = _turn(
                rng.uniform(0, 2 * np.pi),
                (x, y0 + rng.normal(0, config.row_jitter_m), 0.0),
                mirror=bool(rng.random() < 0.5),
            )
            soup.add(
                coarse[int(rng.integers(len(coarse)))],
                label="back_row_tree",
                material="bark",
                tint=bark_tint(rng),
                transform=transform,
                bark=True,
            )
            x += rng.uniform(*config.tree_spacing_range_m)
        far_rows.append(float(y0))
    return far_rows


def _add_post(soup, rng, config: SceneConfig, x: float, y0: float, posts: list) -> None:
    post = trimesh.creation.cylinder(radius=config.post_diameter_m / 2, height=config.post_height_m, sections=16)
    post.apply_translation([x, y0 + 0.05, config.post_height_m / 2])
    soup.add(post, label="post", material="wood", tint=np.array([0.30, 0.24, 0.17]) * rng.uniform(0.8, 1.15))
    posts.append([float(x), y0 + 0.05])


def _add_wires(soup, config: SceneConfig, y0: float, span_x: tuple[float, float]) -> None:
    for z in config.wire_heights_m:
        wire = trimesh.creation.cylinder(radius=config.wire_diameter_m / 2, height=span_x[1] - span_x[0], sections=6)
        wire.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
        wire.apply_translation([(span_x[0] + span_x[1]) / 2, y0 + 0.05 - config.post_diameter_m / 2, z])
        soup.add(wire, label="wire", material="metal", tint=[0.42, 0.43, 0.45])


def _add_ground_and_sky(soup, rng, config: SceneConfig, span_x: tuple[float, float]) -> Lighting:
    lo, hi = span_x
    ground = trimesh.Trimesh(
        vertices=[[lo, -30, 0], [hi, -30, 0], [hi, 40, 0], [lo, 40, 0]], faces=[[0, 1, 2], [0, 2, 3]], process=False
    )
    soup.add(ground, label="ground", material="ground", tint=[1.0, 1.0, 1.0])
    sky = (
        config.sky
        if config.sky != "random"
        else ("overcast" if rng.random() < config.overcast_probability else "clear")
    )
    elevation = np.radians(rng.uniform(*config.sun_elevation_range_deg))
    azimuth = rng.uniform(0, 2 * np.pi)
    sun = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    return Lighting(sky=sky, sun_direction=sun, exposure=float(rng.uniform(0.85, 1.15)), seed=int(rng.integers(2**31)))


def build_orchard_scene(tree: SyntheticTree, config: SceneConfig = SceneConfig(), *, seed: int) -> OrchardScene:
    """The orchard around ``tree`` (placed at the origin), drawn from ``seed``.

    Parameters
    ----------
    tree : SyntheticTree
        The target tree (labelled 1).
    config : SceneConfig
        Layout, trellis and sky.
    seed : int
        Scene seed: neighbour trees, their places, posts, sky and textures follow from it.

    Returns
    -------
    OrchardScene
    """
    rng = stream("scene_layout", seed)
    soup = _SoupBuilder()
    soup.add(tree.mesh, label="target_tree", material="bark", tint=bark_tint(rng), bark=True)

    variant_seeds = rng.integers(0, 2**31, config.tree_variants)
    variants = [generate_tree(int(s), config.neighbour_tree) for s in variant_seeds]
    row_x = _row_positions(rng, config.tree_spacing_range_m, config.neighbours_per_side)
    back_offset = rng.uniform(*config.back_row_offset_range_m)
    back_x, x = [], -config.back_row_half_length_m + rng.uniform(0, 1.0)
    while x <= config.back_row_half_length_m:
        back_x.append(x)
        x += rng.uniform(*config.tree_spacing_range_m)
    placed: dict[str, list[list[float]]] = {"neighbour_tree": [], "back_row_tree": []}
    for label, xs, y0 in (("neighbour_tree", row_x, 0.0), ("back_row_tree", back_x, back_offset)):
        for x in xs:
            position = (x, y0 + rng.normal(0, config.row_jitter_m), 0.0)
            variant = int(rng.integers(len(variants)))
            transform = _turn(rng.uniform(0, 2 * np.pi), position, mirror=bool(rng.random() < 0.5))
            soup.add(
                variants[variant].mesh,
                label=label,
                material="bark",
                tint=bark_tint(rng),
                transform=transform,
                bark=True,
            )
            placed[label].append([float(v) for v in position])
    coarse = [tube_mesh(v.skeleton, trunk_sides=6, branch_sides=4, twig_sides=3, dome_rings=0) for v in variants]
    far_rows = _add_far_rows(soup, rng, coarse, config, back_offset, (0.0, 0.0))

    # Trellis: posts halfway between two trees (the first one 0.45-3 m from the target, so
    # it is in view about half the time), then every post_spacing_m; wires along both rows.
    half_length = config.back_row_half_length_m + 10.0
    posts: list[list[float]] = []
    for y0, row_xs in ((0.0, np.sort([0.0, *row_x])), (back_offset, np.sort(back_x))):
        gaps = (row_xs[1:] + row_xs[:-1]) / 2
        near = gaps[(np.abs(gaps) >= 0.45) & (np.abs(gaps) <= 3.0)]
        first = float(rng.choice(near)) if len(near) else rng.uniform(0.45, 3.0) * rng.choice([-1, 1])
        for x in first + config.post_spacing_m * np.arange(-4, 5):
            if abs(x) >= half_length:
                continue
            if len(gaps) and row_xs[0] < x < row_xs[-1]:
                x = float(gaps[np.argmin(np.abs(gaps - x))])
            _add_post(soup, rng, config, x, y0, posts)
        _add_wires(soup, config, y0, (-half_length, half_length))
    lighting = _add_ground_and_sky(soup, rng, config, (-40.0, 40.0))
    sky, sun = lighting.sky, lighting.sun_direction
    parts = {
        "neighbour_trunks_xyz_m": placed["neighbour_tree"],
        "back_row_trunks_xyz_m": placed["back_row_tree"],
        "back_row_offset_m": float(back_offset),
        "far_rows_y_m": far_rows,
        "posts_xy_m": posts,
        "wire_heights_m": list(config.wire_heights_m),
        "neighbour_tree_seeds": [int(s) for s in variant_seeds],
        "sky": sky,
        "sun_direction": sun.tolist(),
    }
    return OrchardScene(**soup.arrays(), lighting=lighting, target=tree, parts=parts)


def build_row_scene(
    trees: list[SyntheticTree], positions_x_m: list[float], config: SceneConfig = SceneConfig(), *, seed: int
) -> OrchardScene:
    """One orchard row of target trees along x (a robot pass's scene), drawn from ``seed``.

    Tree ``k`` stands upright with its trunk base at ``(positions_x_m[k], y_k, 0)`` (``y_k`` a
    ``row_jitter_m`` jitter), unturned, labelled ``target_tree``; ``neighbours_per_side``
    neighbour trees continue the row beyond both ends; the back and far rows, posts every
    ``post_spacing_m`` (between two trees), wires, ground and sky are as in
    :func:`build_orchard_scene`. ``parts["row_trunks_xyz_m"]`` holds the row trees' trunk bases.
    """
    if len(trees) != len(positions_x_m) or not trees:
        raise DatrInputError("a row scene needs one position per tree, and at least one tree")
    rng = stream("row_scene", seed)
    soup = _SoupBuilder()
    row_trunks = []
    for tree, x in zip(trees, positions_x_m, strict=True):
        position = np.array([float(x), rng.normal(0, config.row_jitter_m), 0.0])
        transform = np.eye(4)
        transform[:3, 3] = position
        soup.add(tree.mesh, label="target_tree", material="bark", tint=bark_tint(rng), transform=transform, bark=True)
        row_trunks.append(position.tolist())
    first, last = float(min(positions_x_m)), float(max(positions_x_m))
    variant_seeds = rng.integers(0, 2**31, config.tree_variants)
    variants = [generate_tree(int(s), config.neighbour_tree) for s in variant_seeds]
    beyond = _row_positions(rng, config.tree_spacing_range_m, config.neighbours_per_side)
    neighbour_x = [first + x for x in beyond if x < 0] + [last + x for x in beyond if x > 0]
    back_offset = rng.uniform(*config.back_row_offset_range_m)
    back_x, x = [], first - config.back_row_half_length_m + rng.uniform(0, 1.0)
    while x <= last + config.back_row_half_length_m:
        back_x.append(x)
        x += rng.uniform(*config.tree_spacing_range_m)
    placed: dict[str, list[list[float]]] = {"neighbour_tree": [], "back_row_tree": []}
    for label, xs, y0 in (("neighbour_tree", neighbour_x, 0.0), ("back_row_tree", back_x, back_offset)):
        for x in xs:
            place = (x, y0 + rng.normal(0, config.row_jitter_m), 0.0)
            transform = _turn(rng.uniform(0, 2 * np.pi), place, mirror=bool(rng.random() < 0.5))
            variant = variants[int(rng.integers(len(variants)))]
            soup.add(variant.mesh, label=label, material="bark", tint=bark_tint(rng), transform=transform, bark=True)
            placed[label].append([float(v) for v in place])
    coarse = [tube_mesh(v.skeleton, trunk_sides=6, branch_sides=4, twig_sides=3, dome_rings=0) for v in variants]
    far_rows = _add_far_rows(soup, rng, coarse, config, back_offset, (first, last))
    span = (first - config.back_row_half_length_m - 10.0, last + config.back_row_half_length_m + 10.0)
    posts: list[list[float]] = []
    for y0, row_xs in ((0.0, np.sort([*positions_x_m, *neighbour_x])), (back_offset, np.sort(back_x))):
        gaps = (row_xs[1:] + row_xs[:-1]) / 2
        x = float(row_xs[0]) + rng.uniform(0.0, config.post_spacing_m)
        while x < row_xs[-1]:
            _add_post(soup, rng, config, float(gaps[np.argmin(np.abs(gaps - x))]), y0, posts)
            x += config.post_spacing_m
        _add_wires(soup, config, y0, span)
    lighting = _add_ground_and_sky(soup, rng, config, (span[0] - 30.0, span[1] + 30.0))
    parts = {
        "row_trunks_xyz_m": row_trunks,
        "neighbour_trunks_xyz_m": placed["neighbour_tree"],
        "back_row_trunks_xyz_m": placed["back_row_tree"],
        "back_row_offset_m": float(back_offset),
        "far_rows_y_m": far_rows,
        "posts_xy_m": posts,
        "wire_heights_m": list(config.wire_heights_m),
        "neighbour_tree_seeds": [int(s) for s in variant_seeds],
        "sky": lighting.sky,
        "sun_direction": lighting.sun_direction.tolist(),
    }
    return OrchardScene(**soup.arrays(), lighting=lighting, target=trees[0], parts=parts)


def tree_only_scene(tree: SyntheticTree, *, seed: int) -> OrchardScene:
    """The tree alone (no ground, trellis or neighbours), for object-centric training views."""
    rng = stream("tree_only_scene", seed)
    soup = _SoupBuilder()
    soup.add(tree.mesh, label="target_tree", material="bark", tint=bark_tint(rng), bark=True)
    lighting = Lighting(
        sky="studio",
        sun_direction=np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81]),
        exposure=1.0,
        seed=int(rng.integers(2**31)),
    )
    return OrchardScene(**soup.arrays(), lighting=lighting, target=tree, parts={"sky": "studio"})
