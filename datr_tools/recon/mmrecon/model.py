"""The MM-Recon network: image encoders, a point-cloud transformer, the fused context and a denoiser.

For every anchor (a point of the partial cloud, canonical frame) the fused context is

    z_fused = Concat(z_rgb, z_depth, z_pc)

with ``z_rgb`` / ``z_depth`` the features of the masked-RGB / colourised-depth encoders
sampled at the anchor's pixel (PC^2-style projection) and ``z_pc`` the point-cloud
transformer's answer to the anchor (SPAR3D-style: a linear embedding of xyz and of local
patches, transformer blocks, then cross-attention from the anchor to the tokens). The
denoiser predicts the noise eps of one completion offset x_t (a point the camera did not see,
relative to its anchor) at timestep t given z_fused; a count head says how many offsets the
anchor should add (0..k). The ``rgb-only`` variant drops z_depth and z_pc and predicts a
depth ratio per pixel instead, from which it lifts its anchors.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from datr_tools.recon.mmrecon.config import MMReconConfig


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1), nn.GroupNorm(min(8, cout), cout), nn.SiLU())


class ImageEncoder(nn.Module):
    """A small U-Net: (B, 3, H, W) in [0, 1] -> (B, C, H/2, W/2) feature map."""

    def __init__(self, channels: int):
        super().__init__()
        c = channels
        self.down1 = _conv(3, c, 2)
        self.down2 = nn.Sequential(_conv(c, 2 * c, 2), _conv(2 * c, 2 * c))
        self.down3 = nn.Sequential(_conv(2 * c, 2 * c, 2), _conv(2 * c, 2 * c), _conv(2 * c, 2 * c))
        self.up2 = _conv(4 * c, 2 * c)
        self.up1 = _conv(3 * c, c)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        e1 = self.down1(image)
        e2 = self.down2(e1)
        e3 = self.down3(e2)
        d2 = self.up2(torch.cat([F.interpolate(e3, size=e2.shape[-2:], mode="bilinear", align_corners=False), e2], 1))
        return self.up1(torch.cat([F.interpolate(d2, size=e1.shape[-2:], mode="bilinear", align_corners=False), e1], 1))


def knn_gather(points: torch.Tensor, queries: torch.Tensor, k: int) -> torch.Tensor:
    """Offsets from each query to its k nearest points: (B, Q, k, 3)."""
    k = min(k, points.shape[1])
    idx = torch.cdist(queries, points).topk(k, dim=-1, largest=False).indices
    neighbours = torch.gather(
        points.unsqueeze(1).expand(-1, queries.shape[1], -1, -1), 2, idx.unsqueeze(-1).expand(-1, -1, -1, 3)
    )
    return neighbours - queries.unsqueeze(2)


class PatchEmbedding(nn.Module):
    """Mini-PointNet over a point's neighbourhood plus a linear embedding of its xyz."""

    def __init__(self, width: int, neighbours: int, local_scale: float):
        super().__init__()
        self.neighbours, self.local_scale = neighbours, local_scale
        self.local = nn.Sequential(nn.Linear(3, width), nn.SiLU(), nn.Linear(width, width))
        self.position = nn.Linear(3, width)

    def forward(self, points: torch.Tensor, queries: torch.Tensor) -> torch.Tensor:
        relative = knn_gather(points, queries, self.neighbours) / self.local_scale
        return self.local(relative).max(dim=2).values + self.position(queries)


class PointTransformer(nn.Module):
    """SPAR3D-style point-cloud encoder: patch tokens -> transformer blocks -> per-anchor cross-attention."""

    def __init__(self, config: MMReconConfig):
        super().__init__()
        w = config.width
        self.tokens = config.point_tokens
        self.patch = PatchEmbedding(w, config.patch_neighbours, 4 * config.voxel_canon)
        self.anchor = PatchEmbedding(w, config.patch_neighbours, 2 * config.voxel_canon)
        layer = nn.TransformerEncoderLayer(w, config.heads, 2 * w, dropout=0.0, batch_first=True, norm_first=True)
        self.blocks = nn.TransformerEncoder(layer, config.transformer_layers, enable_nested_tensor=False)
        self.cross = nn.MultiheadAttention(w, config.heads, batch_first=True)
        self.norm = nn.LayerNorm(w)

    def encode(self, points: torch.Tensor) -> torch.Tensor:
        """Patch tokens (B, T, width) of a centred canonical cloud (B, N, 3)."""
        centres = points[:, : self.tokens]  # the cloud arrives shuffled
        return self.blocks(self.patch(points, centres))

    def forward(self, points: torch.Tensor, queries: torch.Tensor, tokens: torch.Tensor | None = None) -> torch.Tensor:
        """points (B, N, 3) centred canonical cloud, queries (B, Q, 3) -> z_pc (B, Q, width).

        ``tokens`` from :meth:`encode` may be passed to answer many query chunks of one cloud.
        """
        tokens = self.encode(points) if tokens is None else tokens
        local = self.anchor(points, queries)
        attended, _ = self.cross(self.norm(local), tokens, tokens, need_weights=False)
        return local + attended


def timestep_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    angles = t.float()[:, None] * freqs[None]
    return torch.cat([angles.sin(), angles.cos()], -1)


class FiLMBlock(nn.Module):
    def __init__(self, width: int):
        super().__init__()
        self.norm = nn.LayerNorm(width, elementwise_affine=False)
        self.film = nn.Linear(width, 2 * width)
        self.mlp = nn.Sequential(nn.Linear(width, width), nn.SiLU(), nn.Linear(width, width))

    def forward(self, h: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        scale, shift = self.film(context).chunk(2, -1)
        return h + self.mlp(self.norm(h) * (1 + scale) + shift)


class Denoiser(nn.Module):
    """eps_theta(x_t, t | z_fused) for one 3-D offset per row."""

    def __init__(self, config: MMReconConfig):
        super().__init__()
        w = config.denoiser_width
        self.freqs = nn.Parameter(torch.randn(3, 32) * 2.0, requires_grad=False)
        self.inp = nn.Linear(3 + 64, w)
        self.time = nn.Sequential(nn.Linear(64, w), nn.SiLU(), nn.Linear(w, w))
        self.context = nn.Linear(config.width, w)
        self.blocks = nn.ModuleList(FiLMBlock(w) for _ in range(config.denoiser_blocks))
        self.out = nn.Sequential(nn.LayerNorm(w), nn.Linear(w, 3))

    def forward(self, x_t: torch.Tensor, t: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        angles = x_t @ self.freqs
        h = self.inp(torch.cat([x_t, angles.sin(), angles.cos()], -1))
        c = F.silu(self.time(timestep_embedding(t, 64)) + self.context(context))
        for block in self.blocks:
            h = block(h, c)
        return self.out(h)


def sample_image(
    features: torch.Tensor, queries: torch.Tensor, intrinsics: torch.Tensor, size_hw: tuple[int, int]
) -> torch.Tensor:
    """Features (B, C, h, w) of a crop at the pixels of canonical points (B, Q, 3) -> (B, Q, C).

    ``intrinsics`` (B, 4) are the crop's (fx, fy, cx, cy) for a crop of ``size_hw`` pixels;
    the feature map covers the same crop at any resolution.
    """
    fx, fy, cx, cy = intrinsics.unbind(-1)
    z = queries[..., 2].clamp_min(1e-3)
    u = fx[:, None] * queries[..., 0] / z + cx[:, None]
    v = fy[:, None] * queries[..., 1] / z + cy[:, None]
    grid = torch.stack([(u + 0.5) / size_hw[1] * 2 - 1, (v + 0.5) / size_hw[0] * 2 - 1], -1).unsqueeze(1)
    return F.grid_sample(
        features, grid.to(features.dtype), mode="bilinear", padding_mode="border", align_corners=False
    )[:, :, 0].transpose(1, 2)


class MMRecon(nn.Module):
    """The whole network; see the module docstring."""

    def __init__(self, config: MMReconConfig):
        super().__init__()
        self.config = config
        c, w = config.image_channels, config.width
        self.rgb_encoder = ImageEncoder(c)
        fused = c + w  # z_rgb and the anchor position
        if config.uses_depth:
            self.depth_encoder = ImageEncoder(c)
            self.point_encoder = PointTransformer(config)
            fused += c + w
        else:
            self.depth_head = nn.Sequential(_conv(c, c), nn.Conv2d(c, 1, 1))
        self.position = nn.Linear(3, w)
        self.fuse = nn.Sequential(nn.Linear(fused, w), nn.SiLU(), nn.Linear(w, w))
        self.count_head = nn.Sequential(nn.Linear(w, w), nn.SiLU(), nn.Linear(w, config.slots_per_anchor + 1))
        self.denoiser = Denoiser(config)

    def encode_images(self, rgb: torch.Tensor, depth_color: torch.Tensor | None) -> dict:
        """(B, 3, H, W) images -> feature maps (and the RGB-only depth ratio map)."""
        maps = {"rgb": self.rgb_encoder(rgb)}
        if self.config.uses_depth:
            maps["depth"] = self.depth_encoder(depth_color)
        else:
            ratio = 1.0 + 0.5 * torch.tanh(self.depth_head(maps["rgb"]))
            maps["depth_ratio"] = F.interpolate(ratio, size=rgb.shape[-2:], mode="bilinear", align_corners=False)[:, 0]
        return maps

    def fused_context(
        self,
        maps: dict,
        intrinsics: torch.Tensor,
        centre: torch.Tensor,
        queries: torch.Tensor,
        points: torch.Tensor | None,
        tokens: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """z_fused of each query anchor (B, Q, 3) -> (B, Q, width).

        ``points`` (B, N, 3) is the shuffled partial cloud (mm-recon only); ``centre`` (B, 3)
        its centre, subtracted before the point network so that the model sees no absolute
        position; ``tokens`` optionally the point transformer's tokens of ``points - centre``.
        """
        size = (self.config.image_height_px, self.config.image_width_px)
        parts = [sample_image(maps["rgb"], queries, intrinsics, size)]
        local = queries - centre[:, None]
        if self.config.uses_depth:
            assert points is not None  # mm-recon (uses_depth) is always given its partial cloud
            parts.append(sample_image(maps["depth"], queries, intrinsics, size))
            parts.append(self.point_encoder(points - centre[:, None], local, tokens))
        parts.append(self.position(local))
        return self.fuse(torch.cat([p.to(parts[-1].dtype) for p in parts], -1))
