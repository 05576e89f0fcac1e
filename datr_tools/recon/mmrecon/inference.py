"""Sampling MM-Recon: the completed tree (canonical frame), K samples and their per-point spread."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree

from datr_tools.recon.mmrecon.diffusion import cosine_alpha_bar, ddim_sample
from datr_tools.recon.mmrecon.inputs import ModelInputs, lift_mask_pixels
from datr_tools.recon.mmrecon.model import MMRecon


@dataclass(frozen=True)
class CanonicalSample:
    """One sampled completion, canonical frame (camera frame / ``depth_scale_m``).

    Attributes
    ----------
    points : ndarray, shape (N, 3), float32
        Kept anchors (mm-recon: the observed, voxel-downsampled partial cloud) then the generated points.
    observed : ndarray, shape (N,), bool
        True for the kept observed points.
    """

    points: np.ndarray
    observed: np.ndarray


@torch.no_grad()
def sample_completion(
    model: MMRecon, inputs: ModelInputs, *, seed: int = 0, chunk: int = 2048, device: str = "cpu"
) -> CanonicalSample:
    """One completion of a view: counts per anchor, then DDIM over the offsets.

    Parameters
    ----------
    model : MMRecon
        A trained model in eval mode.
    inputs : ModelInputs
        From :func:`~datr_tools.recon.mmrecon.inputs.prepare_inputs` with the model's configuration.
    seed : int
        Seeds the point-transformer input subset, the counts and the diffusion noise.
    """
    config = model.config
    rng = np.random.default_rng(seed)
    generator = torch.Generator(device=device).manual_seed(seed)
    as_tensor = lambda a: torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32)).to(device)
    rgb = as_tensor(inputs.rgb).permute(2, 0, 1)[None]
    depth = as_tensor(inputs.depth_color).permute(2, 0, 1)[None]
    with torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16, enabled=config.bf16):
        maps = model.encode_images(rgb, depth if config.uses_depth else None)
    if config.uses_depth:
        anchors = inputs.anchors
    else:
        anchors = lift_mask_pixels(
            inputs.mask, maps["depth_ratio"][0].float().cpu().numpy(), inputs.intrinsics, config.voxel_canon
        )
    n = len(anchors)
    draw = (
        rng.permutation(n)[: config.input_points]
        if n >= config.input_points
        else rng.integers(0, n, config.input_points)
    )
    cloud = as_tensor(anchors[draw])[None]
    centre = as_tensor(np.median(anchors, 0))[None]
    intrinsics = as_tensor(inputs.intrinsics)[None]
    contexts, counts = [], []
    with torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16, enabled=config.bf16):
        tokens = model.point_encoder.encode(cloud - centre[:, None]) if config.uses_depth else None
        for start in range(0, n, chunk):
            context = model.fused_context(
                maps, intrinsics, centre, as_tensor(anchors[start : start + chunk])[None], cloud, tokens
            )[0]
            probabilities = model.count_head(context).float().softmax(-1)
            counts.append(torch.multinomial(probabilities, 1, generator=generator)[:, 0])
            contexts.append(context)
    context = torch.cat(contexts)
    count = torch.cat(counts)
    slot = torch.arange(config.slots_per_anchor, device=device)
    rows = (slot[None] < count[:, None]).nonzero()[:, 0]
    generated = np.zeros((0, 3), np.float32)
    if len(rows):
        alpha_bar = cosine_alpha_bar(config.diffusion_steps).to(device)
        row_context = context[rows]

        def eps_fn(x, t):
            with torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16, enabled=config.bf16):
                return model.denoiser(x, t, row_context)

        offsets = ddim_sample(
            eps_fn, (len(rows), 3), alpha_bar, config.sampling_steps, generator=generator, device=device
        )
        generated = anchors[rows.cpu().numpy()] + config.offset_std_canon * offsets.cpu().numpy()
    kept = anchors if config.uses_depth else np.zeros((0, 3), np.float32)
    points = np.concatenate([kept, generated]).astype(np.float32)
    return CanonicalSample(points, np.concatenate([np.ones(len(kept), bool), np.zeros(len(generated), bool)]))


def point_spread(samples: list[np.ndarray]) -> np.ndarray:
    """Per-point uncertainty of the first sample: mean distance to the nearest point of each other sample.

    Observed points are kept in every sample, so their spread is 0; a generated point's spread
    says how far the other samples put the surface there. Same unit as the points.
    """
    reference = samples[0]
    if len(samples) < 2:
        return np.zeros(len(reference), np.float32)
    distances = [cKDTree(other).query(reference)[0] for other in samples[1:]]
    return np.mean(distances, axis=0).astype(np.float32)
