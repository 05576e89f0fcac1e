"""Scale retrieval (DATR paper, eq. 6): s = H_ZED / H_rec, the ratio of two robust tree heights.

A single-view reconstruction has no metric scale; the ZED point cloud of the same frame has
one. Both clouds go through the same pre-processing as trait extraction
(:func:`~datr_tools.skeleton.preprocess.preprocess_cloud`: voxel down-sampling, which evens
out the two clouds' densities, outlier and stray-cluster removal, the up axis found or declared,
the trunk base at z = 0). A tree's height is then the ``high_percentile`` of its heights above
the base — above the ground plane when the cloud shows the ground — less the ``low_percentile``
(percentiles, not extremes, so that a few stray points do not move it). The factor applies
uniformly (about the origin) to the reconstruction's points or mesh (:func:`apply_scale`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.skeleton.preprocess import PreprocessConfig, PreprocessResult, preprocess_cloud
from datr_tools.skeleton.treelike import TreeLikeConfig, check_tree_like


@dataclass(frozen=True)
class ScaleConfig(Config):
    """Options of :func:`retrieve_scale`.

    Attributes
    ----------
    reference_up_axis : str
        Up axis of the reference (ZED) cloud: ``"auto"``, ``"ground"``, ``"pca"`` or a declared
        axis such as ``"-y"`` (camera frame); see :class:`PreprocessConfig`.
    reconstruction_up_axis : str
        The same for the reconstruction (``"+y"`` for y-up graphics frames).
    low_percentile, high_percentile : float
        Heights above the base between these percentiles make the tree height.
    preprocess : PreprocessConfig
        Cleaning of both clouds (its ``up_axis`` is replaced by the two above). Its distances
        (voxel, gaps) are in metres of the reference, and in the reconstruction's own units.
    tree_like : TreeLikeConfig
        The quick look that refuses a reconstruction that is no tree, or a reference that holds
        none, before the expensive steps.
    """

    reference_up_axis: str = "auto"
    reconstruction_up_axis: str = "auto"
    low_percentile: float = 0.1
    high_percentile: float = 99.9
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    tree_like: TreeLikeConfig = field(default_factory=TreeLikeConfig)

    def __post_init__(self):
        if not 0 <= self.low_percentile < self.high_percentile <= 100:
            raise DatrInputError("ScaleConfig needs 0 <= low_percentile < high_percentile <= 100")


@dataclass(frozen=True)
class ScaleResult:
    """A retrieved scale and the heights it came from.

    Attributes
    ----------
    scale : float
        s = H_ZED / H_rec: multiply the reconstruction by it to make it metric.
    h_reference_m : float
        Tree height in the reference cloud (metres).
    h_reconstruction_m : float
        Tree height in the reconstruction, in its own (unscaled) units.
    reference_up_source, reconstruction_up_source : str
        How each up axis was found.
    reference_ground : bool
        True when the reference's height was measured above its ground plane.
    source : str
        One line for the ``scale_source`` column of the trait spreadsheet.
    config : ScaleConfig
    """

    scale: float
    h_reference_m: float
    h_reconstruction_m: float
    reference_up_source: str
    reconstruction_up_source: str
    reference_ground: bool
    source: str
    config: ScaleConfig

    @property
    def s(self) -> float:
        """The scale factor (the paper's s)."""
        return self.scale

    def to_dict(self) -> dict:
        return {**{k: v for k, v in asdict(self).items() if k != "config"}, "config": self.config.to_dict()}


class NoTreeError(DatrInputError):
    """A cloud of scale retrieval that holds no tree; ``role`` says which (``"reference"`` or
    ``"reconstruction"``), so that a command can name its file."""

    def __init__(self, message: str, role: str):
        self.role = role
        super().__init__(f"{message} (the {role})")


def tree_height(prepared: PreprocessResult, *, low_percentile: float, high_percentile: float) -> float:
    """Robust height of a pre-processed tree: from its base (or ground) to the high percentile."""
    z = prepared.points_m[:, 2]
    ground = prepared.ground_height_m
    base = ground if ground is not None else float(np.percentile(z, low_percentile))
    return float(np.percentile(z, high_percentile) - base)


def retrieve_scale(
    reconstruction: np.ndarray, reference_m: np.ndarray, *, config: ScaleConfig = ScaleConfig()
) -> ScaleResult:
    """Scale factor that makes a reconstruction metric: s = H_ZED / H_rec (DATR eq. 6).

    Parameters
    ----------
    reconstruction : ndarray, shape (N, 3)
        Points of the scale-free reconstruction (any units, any frame). Not modified.
    reference_m : ndarray, shape (M, 3)
        The reference cloud in metres (the ZED cloud of the frame; it may show the ground).
    config : ScaleConfig

    Returns
    -------
    ScaleResult
        The factor and the two heights used.

    Raises
    ------
    NoTreeError
        When the reference holds no tree or the reconstruction is none (a plane, random points:
        :func:`~datr_tools.skeleton.treelike.check_tree_like`, within about a second each).
    DatrInputError
        When a cloud is empty or degenerate, or a height is not positive.

    Examples
    --------
    A bundled tree's mesh, shrunk to a quarter as a scale-free reconstruction would be:

    >>> from datr_tools.io.clouds import read_cloud
    >>> from datr_tools.sample_data import sample_path
    >>> tree = read_cloud(sample_path("synth", "r2s_4_0000", "tree.ply"), units="m", mesh_points=60_000)
    >>> result = retrieve_scale(tree.points_m / 4, tree.points_m)
    >>> round(result.scale, 1), round(result.h_reference_m, 2)
    (4.0, 2.85)
    """
    _check_holds_a_tree(reconstruction, reference_m, config)
    reference = preprocess_cloud(
        reference_m, config=dataclasses.replace(config.preprocess, up_axis=config.reference_up_axis)
    )
    h_reference = tree_height(reference, low_percentile=config.low_percentile, high_percentile=config.high_percentile)
    recon_points = np.asarray(reconstruction, dtype=np.float64)
    # pre-processing distances are metric; bring the reconstruction to about a tree's size first
    extent = (
        float(np.linalg.norm(np.ptp(recon_points, axis=0))) if recon_points.ndim == 2 and len(recon_points) else 0.0
    )
    nominal = h_reference / extent if extent > 0 else 1.0
    recon = preprocess_cloud(
        recon_points * nominal, config=dataclasses.replace(config.preprocess, up_axis=config.reconstruction_up_axis)
    )
    h_reconstruction = (
        tree_height(recon, low_percentile=config.low_percentile, high_percentile=config.high_percentile) / nominal
    )
    if not (h_reference > 0 and h_reconstruction > 0):
        raise DatrInputError(
            f"tree heights must be positive (reference {h_reference:.3g} m, reconstruction {h_reconstruction:.3g})"
        )
    scale = h_reference / h_reconstruction
    ground = reference.ground_height_m is not None
    source = f"height ratio to the reference cloud: H_ref {h_reference:.3f} m{' above its ground' if ground else ''} / H_rec {h_reconstruction:.4g}"
    return ScaleResult(
        scale, h_reference, h_reconstruction, reference.up_source, recon.up_source, ground, source, config
    )


TREE_SIZE_M = 3.0  # a reconstruction is brought to about a tree's size for the look at its shape


def _check_holds_a_tree(reconstruction: np.ndarray, reference_m: np.ndarray, config: ScaleConfig) -> None:
    """Refuse a reference that holds no tree (a capture: the ground, posts and the neighbours'
    parts may come with it) or a reconstruction that is no tree (one tree, in any unit: brought
    to a tree's size first, so that the up-axis rule's distances apply), naming which."""
    recon = np.asarray(reconstruction, dtype=np.float64)
    extent = float(np.linalg.norm(np.ptp(recon, axis=0))) if recon.ndim == 2 and len(recon) else 0.0
    sized = recon * (TREE_SIZE_M / extent) if np.isfinite(extent) and extent > 0 else recon
    for role, points, up_axis in (
        ("reference", reference_m, config.reference_up_axis),
        ("reconstruction", sized, config.reconstruction_up_axis),
    ):
        try:
            check_tree_like(
                points,
                preprocess=dataclasses.replace(config.preprocess, up_axis=up_axis),
                metric=role == "reference",
                single_tree=role == "reconstruction",
                config=config.tree_like,
            )
        except DatrInputError as error:
            raise NoTreeError(str(error), role) from None


def apply_scale(geometry, scale: float):
    """The geometry scaled by ``scale`` about the origin (a copy; the input is not modified).

    Parameters
    ----------
    geometry : ndarray of shape (N, 3), or trimesh.Trimesh
    scale : float

    Returns
    -------
    Same type as ``geometry``.

    Examples
    --------
    >>> import numpy as np
    >>> apply_scale(np.array([[1.0, 2.0, 0.5]]), 2.0)
    array([[2., 4., 1.]])
    """
    if not np.isfinite(scale) or scale <= 0:
        raise DatrInputError(f"scale factor must be positive and finite, got {scale}")
    if hasattr(geometry, "vertices") and hasattr(geometry, "faces"):
        scaled = geometry.copy()
        scaled.apply_scale(float(scale))
        return scaled
    return np.asarray(geometry, dtype=np.float64) * float(scale)


def scale_file(
    reconstruction_path: str | Path,
    reference_path: str | Path,
    out_path: str | Path,
    *,
    units: str | None = None,
    reference_units: str | None = None,
    config: ScaleConfig = ScaleConfig(),
) -> ScaleResult:
    """Retrieve the scale of a reconstruction file against a reference cloud file and write it scaled.

    A mesh stays a mesh when ``out_path`` is a mesh format (OBJ, PLY, GLB, STL), otherwise
    the points are written (PLY, XYZ, NPY). The result is also written beside the output as
    ``<out>.scale.json``. The reconstruction's units need not be known (the scale absorbs them):
    without ``units`` and without a unit in the file its coordinates are taken as they are.

    Examples
    --------
    A bundled tree's mesh points as the reference (a PLY in metres) and, a quarter of their
    size, as a reconstruction in an NPY (no unit):

    >>> import json
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from datr_tools.io.clouds import read_cloud, write_cloud
    >>> from datr_tools.sample_data import sample_path
    >>> tree = read_cloud(sample_path("synth", "r2s_4_0000", "tree.ply"), units="m", mesh_points=20_000)
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     folder = Path(folder)
    ...     reference = write_cloud(folder / "zed.ply", tree.points_m)
    ...     np.save(folder / "recon.npy", tree.points_m / 4)
    ...     result = scale_file(folder / "recon.npy", reference, folder / "recon_scaled.ply")
    ...     written = sorted(path.name for path in folder.iterdir())
    ...     recorded = json.loads((folder / "recon_scaled.ply.scale.json").read_text())
    ...     scaled = read_cloud(folder / "recon_scaled.ply").points_m
    >>> round(result.scale, 2), round(recorded["scale"], 2)
    (4.0, 4.0)
    >>> written
    ['recon.npy', 'recon_scaled.ply', 'recon_scaled.ply.scale.json', 'zed.ply']
    >>> round(float(np.ptp(scaled[:, 2])), 2)  # the tree's height again (m)
    2.86
    """
    from datr_tools.io.atomic import write_json_atomic
    from datr_tools.io.clouds import (
        MESH_SUFFIXES,
        is_mesh_file,
        read_cloud,
        read_mesh,
        stated_units,
        write_cloud,
        write_mesh,
    )

    reconstruction_path, out_path = Path(reconstruction_path), Path(out_path)
    recon_units = units or stated_units(reconstruction_path) or "m"
    recon = read_cloud(reconstruction_path, units=recon_units)
    # the reference is a metric capture of the tree (with background): a span beyond 500 m is a unit mistake
    try:
        reference = read_cloud(reference_path, units=reference_units, plausible_span_m=(0.1, 500.0))
    except DatrInputError as error:  # the reference's unit is --reference-units on the command line
        raise DatrInputError(str(error).replace("--units", "--reference-units")) from None
    try:
        result = retrieve_scale(recon.points_m, reference.points_m, config=config)
    except NoTreeError as error:
        raise DatrInputError(str(error), reference_path if error.role == "reference" else reconstruction_path) from None
    except DatrInputError as error:
        raise DatrInputError(
            f"scale retrieval failed against {reference_path} ({error})", reconstruction_path
        ) from None
    if is_mesh_file(reconstruction_path) and out_path.suffix.lower() in MESH_SUFFIXES:
        from datr_tools.io.clouds import METRES_PER_UNIT

        write_mesh(out_path, apply_scale(read_mesh(reconstruction_path), result.scale * METRES_PER_UNIT[recon_units]))
    else:
        write_cloud(out_path, apply_scale(recon.points_m, result.scale))
    write_json_atomic(
        out_path.with_name(out_path.name + ".scale.json"),
        {
            **result.to_dict(),
            "reconstruction": str(reconstruction_path),
            "reference": str(reference_path),
            "reconstruction_units": recon_units,
            "reference_units": reference.units,
            "output": str(out_path),
        },
    )
    return result
