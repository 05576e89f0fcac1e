"""``mm-recon`` and ``rgb-only``: MM-Recon behind the reconstruction interface.

Both return the completed tree in the capture view's camera frame and a mesh (marching cubes
on the distance field of the cloud); the metres come from
:func:`datr_tools.recon.mmrecon.reconstruct.reconstruct_view`, which rescales nothing:

- ``mm-recon`` is a metric capture (``metric=True``): the masked ZED cloud, unchanged, then the
  generated points, canonical offsets times the partial cloud's median depth.
- ``rgb-only`` measures nothing in 3-D (``metric=False``): its generated points times the median
  observed depth in the mask, made metric by the pipeline's one scale retrieval
  (:func:`datr_tools.pipeline.reconstruct_tree`).

With ``samples`` K > 1 the K completions are returned (``Reconstruction.samples_m``) with the
per-point spread (``point_spread_m``: mean distance to the nearest point of the other samples;
0 for observed points); the per-trait spread over the samples is measured by the pipeline
(:func:`datr_tools.pipeline.sample_uncertainty`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from datr_tools.errors import DatrInputError
from datr_tools.recon.base import CrownOption, Reconstruction, register_method


@dataclass(frozen=True)
class MMReconMethodConfig(CrownOption):
    """Options of the learned methods (and ``infer_crown``, :class:`~datr_tools.recon.base.CrownOption`).

    Attributes
    ----------
    checkpoint : str
        Checkpoint folder (``model.pt`` + ``config.json``); empty: the shipped one in
        ``datr_tools/data/mmrecon/<method>``.
    samples : int
        K completions; K > 1 measures the uncertainty.
    seed : int
        Seed of the first sample.
    device : str
        torch device.
    mesh_voxel_mm : float
        Grid step of the mesh (0: no mesh).
    """

    checkpoint: str = ""
    samples: int = 1
    seed: int = 0
    device: str = "cpu"
    mesh_voxel_mm: float = 6.0


def shipped_checkpoint(method: str) -> Path:
    """The checkpoint folder shipped in ``datr_tools/data/mmrecon/`` for ``method``."""
    from datr_tools.data import packaged_path

    return packaged_path("mmrecon", method)


@lru_cache(maxsize=4)
def _load(folder: str, device: str):
    from datr_tools.recon.mmrecon.checkpoint import load_model

    return load_model(folder, device=device)


def _reconstruct(method: str, tree, masked, config: MMReconMethodConfig, debug: bool) -> Reconstruction:
    from datr_tools.recon.mmrecon.reconstruct import mesh_from_points, reconstruct_view

    if config.samples < 1:
        raise DatrInputError(f"{method}: samples must be at least 1, got {config.samples}")
    folder = Path(config.checkpoint) if config.checkpoint else shipped_checkpoint(method)
    model = _load(str(folder), config.device)
    if model.config.variant != method:
        raise DatrInputError(f"the checkpoint is a {model.config.variant!r} model, not {method!r}", folder)
    capture = masked.capture
    result = reconstruct_view(
        model,
        capture.rgb,
        capture.depth_m,
        masked.mask,
        capture.camera,
        masked.points_camera_m,
        samples=config.samples,
        seed=config.seed,
        device=config.device,
    )
    vertices = faces = None
    if config.mesh_voxel_mm > 0:
        vertices, faces = mesh_from_points(result.points_m, voxel_m=config.mesh_voxel_mm / 1000)
    extras = {
        "observed": result.observed,
        "metres_per_unit": result.metres_per_unit,
        "scale_source": result.scale_source,
    }
    return Reconstruction(
        points_m=result.points_m,
        method=method,
        metric=result.metric,
        mesh_vertices_m=vertices,
        mesh_faces=faces,
        samples_m=tuple(result.samples_m) if config.samples > 1 else (),
        point_spread_m=result.point_spread_m,
        observed=result.observed,
        debug=extras,
    )


@register_method(
    "mm-recon",
    config_type=MMReconMethodConfig,
    description="MM-Recon: diffusion completion of the ZED view from RGB, colourised depth and the partial cloud",
)
def reconstruct_mm_recon(tree, masked, *, config: MMReconMethodConfig, debug: bool = False) -> Reconstruction:
    """The multi-modal model: the masked ZED cloud kept as measured, the unseen surface generated in its metres."""
    return _reconstruct("mm-recon", tree, masked, config, debug)


@register_method(
    "rgb-only",
    config_type=MMReconMethodConfig,
    description="MM-Recon's RGB-only ablation (no depth or point tokens; anchors lifted with a predicted depth)",
)
def reconstruct_rgb_only(tree, masked, *, config: MMReconMethodConfig, debug: bool = False) -> Reconstruction:
    """The ablation: everything from the masked RGB; not metric (the pipeline's scale retrieval makes it so)."""
    return _reconstruct("rgb-only", tree, masked, config, debug)
