"""Whose branch is it: pieces of the mask that lie apart from the target in 3-D, kept or dropped.

The segmenter decides pixel by pixel from what it sees within about 1.4 m; a neighbour's branch
that crosses the target's crown at the tree's own depth reads like the target's. Depth tells
them apart where the image cannot: a branch that crosses in front of the trunk touches it in
the image, not in space. This stage

1. lifts the mask's pixels with depth to points (camera frame, metres) and joins them into
   **3-D pieces** on a voxel grid (``voxel_m``; voxels a voxel apart join, so a gap of up to
   about two voxels is bridged). Pixels without depth (thin twigs, stereo edge loss) belong to
   the piece of their nearest pixel with depth;
2. takes the **target's piece**: the one the trunk's anchor stands in;
3. describes every other piece of at least ``min_area_m2`` (at the trunk's depth) by
   :data:`FEATURES`: its size and shape, how sure the segmenter was of it, where it lies from the
   trunk, and, where it touches the target's piece in the image, whether it lies in front of it
   or behind (a branch passing in front of the trunk occludes it; one of the tree's own that
   merely lost its depth does not);
4. drops a piece when a small learned model of those features (an ensemble of five networks
   with two hidden layers of 16) gives it a probability of being another tree's of at least
   ``drop_probability``.

The tree's own branches fall apart into pieces too (a branch coming at the camera loses its
depth at the junction), so no rule on one feature separates them; the model weighs them together. It
was fitted on labelled frames of the data engine that the segmenter never saw (its model card:
``datr_tools/data/ownership/MODEL_CARD.md``; training: :mod:`datr_tools.training.ownership`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from datr_tools.config import Config, check_range
from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera
from datr_tools.mask.stage import StageResult

FEATURES = (
    "log_area_m2",
    "probability_mean",
    "probability_p10",
    "front_share",
    "behind_share",
    "contact_dz_m",
    "log_contact_px",
    "depth_offset_m",
    "sideways_median_m",
    "sideways_min_m",
    "height_median_m",
    "at_frame_edge",
    "log_elongation",
    "length_m",
    "both_sides_share",
)
WEIGHTS = ("ownership", "ownership.pt")


@dataclass(frozen=True)
class OwnershipConfig(Config):
    """Options of the ownership stage.

    Attributes
    ----------
    voxel_m : float
        Voxel of the 3-D pieces (metres).
    contact_m : float
        A piece touches the target's piece where its pixels lie this close to them in the image
        (metres at the trunk's depth).
    occlusion_dz_m : float
        At a contact a piece lies in front of (behind) the target's when it is this much nearer
        (farther).
    min_area_m2 : float
        Smaller pieces are kept without a look (area at the trunk's depth).
    drop_probability : float
        A piece is dropped when the model's probability that it is another tree's reaches this.
    weights : str
        The model file (``.pt``, :meth:`OwnershipModel.state_dict`); empty: the shipped one.
    enabled : bool
        False passes the mask through.
    """

    voxel_m: float = 0.01
    contact_m: float = 0.02
    occlusion_dz_m: float = 0.06
    min_area_m2: float = 0.0004
    drop_probability: float = 0.5
    weights: str = ""
    enabled: bool = True

    def __post_init__(self):
        check_range(self, "voxel_m", low=0.002, high=0.1)
        check_range(self, "contact_m", low=0.0, high=0.2)
        check_range(self, "occlusion_dz_m", low=0.0, high=1.0)
        check_range(self, "min_area_m2", low=0.0, high=1.0)
        check_range(self, "drop_probability", low=0.0, high=1.0, low_open=True)


@dataclass(frozen=True)
class Pieces:
    """The mask cut into 3-D pieces (:func:`mask_pieces`).

    Attributes
    ----------
    owner : ndarray of int64, shape (H, W)
        Each mask pixel's piece (-1 off the mask, and everywhere when no pixel has depth).
    target : int
        The target's piece (-1 when the anchor stands in none).
    count : int
        Pieces.
    depth_m : ndarray of float32, shape (H, W)
        Depth of the mask's pixels with depth, NaN elsewhere.
    """

    owner: np.ndarray
    target: int
    count: int
    depth_m: np.ndarray


def mask_pieces(
    mask: np.ndarray,
    depth_m: np.ndarray,
    camera: Camera,
    anchor_px: tuple[int, int],
    pixels_per_m: float,
    *,
    voxel_m: float,
) -> Pieces:
    """The mask's pixels joined into 3-D pieces, and the piece the trunk's anchor stands in.

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)
    depth_m : ndarray, shape (H, W)
        Metric depth, NaN where invalid.
    camera : Camera
    anchor_px : (row, column)
        The trunk's anchor (the target stage's choice).
    pixels_per_m : float
        Pixels per metre at the trunk's depth.
    voxel_m : float
        Voxel of the grid the pieces are joined on (voxels one voxel apart join).
    """
    from scipy import ndimage

    with_depth = mask & np.isfinite(depth_m)
    rows, cols = np.nonzero(with_depth)
    owner = np.full(mask.shape, -1, np.int64)
    depth = np.where(with_depth, depth_m, np.nan).astype(np.float32)
    if rows.size == 0:
        return Pieces(owner, -1, 0, depth)
    z = depth_m[rows, cols]
    points = np.stack([(cols - camera.cx) / camera.fx * z, (rows - camera.cy) / camera.fy * z, z], axis=1)
    cells = np.floor((points - points.min(axis=0)) / voxel_m).astype(np.int64)
    grid = np.zeros(cells.max(axis=0) + 1, bool)
    grid[tuple(cells.T)] = True
    labels, count = ndimage.label(ndimage.binary_dilation(grid, structure=np.ones((3, 3, 3), bool)))
    owner[rows, cols] = labels[tuple(cells.T)] - 1
    # a pixel without depth belongs to the piece of its nearest pixel with depth
    box = _box(mask)
    _, (near_rows, near_cols) = ndimage.distance_transform_edt(~with_depth[box], return_indices=True)
    owner[box] = np.where(mask[box], owner[box][near_rows, near_cols], -1)
    return Pieces(owner, _anchor_piece(owner, rows, cols, anchor_px, pixels_per_m), int(count), depth)


def _box(mask: np.ndarray) -> tuple[slice, slice]:
    """The bounding box of ``mask``'s pixels (the whole image when it has none)."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return slice(None), slice(None)
    return slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1)


def _anchor_piece(owner: np.ndarray, rows, cols, anchor_px: tuple[int, int], pixels_per_m: float) -> int:
    """The piece most of the pixels with depth in the 10 cm above the anchor (5 cm either side) are in."""
    row, col = anchor_px
    reach = max(3, int(round(0.05 * pixels_per_m)))
    for box in (1, 3):  # just above the anchor, then a wider look
        near = (np.abs(cols - col) <= box * reach) & (rows <= row + (box - 1) * reach) & (rows >= row - 2 * box * reach)
        if near.any():
            return int(np.bincount(owner[rows[near], cols[near]]).argmax())
    return -1


def piece_features(
    pieces: Pieces,
    probability: np.ndarray,
    anchor_px: tuple[int, int],
    tree_depth_m: float,
    pixels_per_m: float,
    *,
    config: OwnershipConfig = OwnershipConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """The pieces other than the target's worth a look, and their :data:`FEATURES`.

    Parameters
    ----------
    pieces : Pieces
    probability : ndarray of float, shape (H, W)
        The segmenter's probability of each pixel being the target's.
    anchor_px : (row, column)
    tree_depth_m : float
        The trunk's depth (metres).
    pixels_per_m : float
        Pixels per metre at the trunk's depth.

    Returns
    -------
    ids : ndarray of int64, shape (P,)
    features : ndarray of float64, shape (P, len(FEATURES))
    """
    from scipy import ndimage

    owner, width = pieces.owner, pieces.owner.shape[1]
    sizes = np.bincount(owner[owner >= 0], minlength=pieces.count)
    candidates = [
        piece
        for piece in np.flatnonzero(sizes >= max(1.0, config.min_area_m2 * pixels_per_m**2))
        if piece != pieces.target
    ]
    if not candidates or pieces.target < 0:
        return np.zeros(0, np.int64), np.zeros((0, len(FEATURES)))
    has_depth = np.isfinite(pieces.depth_m)
    target = owner == pieces.target
    box = _box(owner >= 0)
    distance, (near_rows, near_cols) = ndimage.distance_transform_edt(~(target & has_depth)[box], return_indices=True)
    depth = pieces.depth_m[box]
    contact = (distance <= config.contact_m * pixels_per_m) & has_depth[box] & (owner[box] >= 0) & ~target[box]
    contact_piece = owner[box][contact]
    contact_dz = depth[contact] - depth[near_rows[contact], near_cols[contact]]
    boxes = ndimage.find_objects(owner + 1)
    axis_col = _target_axis(target, anchor_px, pixels_per_m)
    rows_out = []
    for piece in candidates:
        box = boxes[piece]
        rows, cols = np.nonzero(owner[box] == piece)
        rows, cols = rows + box[0].start, cols + box[1].start
        contact = _Contact(contact_dz[contact_piece == piece], config.occlusion_dz_m)
        rows_out.append(
            _piece_row(
                rows, cols, contact, pieces.depth_m, probability, anchor_px, axis_col, tree_depth_m, pixels_per_m, width
            )
        )
    return np.asarray(candidates, np.int64), np.asarray(rows_out, np.float64)


@dataclass(frozen=True)
class _Contact:
    """Depth differences (metres, the piece's minus the target's) where a piece touches the target's."""

    dz_m: np.ndarray
    occlusion_dz_m: float

    def features(self) -> list[float]:
        """front share, behind share, median difference (clipped to ±0.5 m), log10(1 + contact pixels)."""
        dz = self.dz_m
        if dz.size == 0:
            return [0.0, 0.0, 0.0, 0.0]
        return [
            float((dz < -self.occlusion_dz_m).mean()),
            float((dz > self.occlusion_dz_m).mean()),
            float(np.clip(np.median(dz), -0.5, 0.5)),
            float(np.log10(1 + dz.size)),
        ]


def _piece_row(
    rows,
    cols,
    contact: _Contact,
    depth_m,
    probability,
    anchor_px,
    axis_col,
    tree_depth_m: float,
    pixels_per_m: float,
    width: int,
) -> list[float]:
    """One piece's :data:`FEATURES`, in their order, from its pixels (rows, cols)."""
    anchor_row, anchor_col = anchor_px
    sure = probability[rows, cols]
    spread = np.linalg.eigvalsh(np.cov(np.stack([cols, rows]) / pixels_per_m)) if rows.size > 2 else np.zeros(2)
    sideways = np.abs(cols - anchor_col) / pixels_per_m
    left = cols < axis_col[rows]
    return [
        np.log10(rows.size / pixels_per_m**2),
        float(sure.mean()),
        float(np.percentile(sure, 10)),
        *contact.features(),
        float(np.clip(np.nanmedian(depth_m[rows, cols]) - tree_depth_m, -1.0, 1.0)),
        float(np.median(sideways)),
        float(sideways.min()),
        float((anchor_row - np.median(rows)) / pixels_per_m),
        float(cols.min() <= 2 or cols.max() >= width - 3 or rows.min() <= 2),
        float(0.5 * np.log10(max(spread[1], 1e-9) / max(spread[0], 1e-9))),
        float(4 * np.sqrt(max(spread[1], 0.0))),
        float(min(left.mean(), 1 - left.mean())),
    ]


@dataclass(frozen=True)
class OwnershipModel:
    """An ensemble of small networks (two hidden ReLU layers each) giving a piece's probability of
    being another tree's from its standardised :data:`FEATURES`; the members' probabilities are averaged.

    Attributes
    ----------
    mean, scale : ndarray, shape (F,)
        The training set's feature means and standard deviations.
    layers : tuple of (weights, bias)
        Per layer, weights (E, inputs, outputs) and bias (E, outputs) of the E members.
    """

    mean: np.ndarray
    scale: np.ndarray
    layers: tuple[tuple[np.ndarray, np.ndarray], ...]

    def foreign_probability(self, features: np.ndarray) -> np.ndarray:
        """Probability (P,) that each piece (features (P, len(FEATURES))) is another tree's."""
        x = np.broadcast_to((features - self.mean) / self.scale, (len(self.layers[0][0]), *features.shape))
        for k, (weights, bias) in enumerate(self.layers):
            x = np.einsum("epi,eio->epo", x, weights) + bias[:, None, :]
            if k < len(self.layers) - 1:
                x = np.maximum(x, 0.0)
        return (1.0 / (1.0 + np.exp(-x[..., 0]))).mean(axis=0)

    def state_dict(self) -> dict:
        """Tensors for ``torch.save`` (float32): ``mean``, ``scale``, ``w0``, ``b0``, ``w1``, ..."""
        import torch

        state = {"mean": self.mean, "scale": self.scale}
        for k, (weights, bias) in enumerate(self.layers):
            state[f"w{k}"], state[f"b{k}"] = weights, bias
        return {key: torch.from_numpy(np.asarray(value, np.float32)) for key, value in state.items()}

    @classmethod
    def from_state_dict(cls, state: dict) -> OwnershipModel:
        arrays = {key: value.numpy().astype(np.float64) for key, value in state.items()}
        depth = sum(key.startswith("w") for key in arrays)
        layers = tuple((arrays[f"w{k}"], arrays[f"b{k}"]) for k in range(depth))
        model = cls(arrays["mean"], arrays["scale"], layers)
        inputs = [weights.shape[1] for weights, _ in layers]
        if model.mean.shape != (len(FEATURES),) or model.scale.shape != model.mean.shape or inputs[0] != len(FEATURES):
            raise ValueError(f"the model does not take the {len(FEATURES)} features of this version")
        if np.any(model.scale <= 0) or layers[-1][0].shape[2] != 1:
            raise ValueError("scales must be positive and the last layer must give one value")
        return model


def default_weights_path() -> Path:
    """The shipped model (``datr_tools/data/ownership/ownership.pt``)."""
    from datr_tools.data import packaged_path

    return packaged_path(*WEIGHTS)


@lru_cache(maxsize=4)
def load_ownership_model(path: str | Path | None = None) -> OwnershipModel:
    """The model in ``path`` (a state dict of float tensors, :meth:`OwnershipModel.state_dict`;
    loaded with ``weights_only=True``); the shipped one by default."""
    import torch

    path = Path(path) if path else default_weights_path()
    try:
        return OwnershipModel.from_state_dict(torch.load(path, map_location="cpu", weights_only=True))
    except Exception as error:  # an unreadable, foreign or mismatched file is a bad input
        raise DatrInputError(f"cannot read the ownership model ({type(error).__name__}: {error})", path) from None


def foreign_pieces(
    mask: np.ndarray,
    depth_m: np.ndarray,
    camera: Camera,
    probability: np.ndarray,
    anchor_px: tuple[int, int],
    tree_depth_m: float,
    *,
    config: OwnershipConfig = OwnershipConfig(),
) -> tuple[np.ndarray, dict]:
    """The mask's pixels that the model gives to another tree (bool (H, W)), and what it found.

    Parameters are those of :func:`mask_pieces` and :func:`piece_features`; ``info`` holds the
    pieces looked at, those dropped, and each dropped piece's pixels and probability.
    """
    pixels_per_m = camera.fx / tree_depth_m
    pieces = mask_pieces(mask, depth_m, camera, anchor_px, pixels_per_m, voxel_m=config.voxel_m)
    ids, features = piece_features(pieces, probability, anchor_px, tree_depth_m, pixels_per_m, config=config)
    foreign = np.zeros(mask.shape, bool)
    dropped: list[dict] = []
    if ids.size:
        chance = load_ownership_model(config.weights or None).foreign_probability(features)
        for piece, p in zip(
            ids[chance >= config.drop_probability], chance[chance >= config.drop_probability], strict=True
        ):
            part = pieces.owner == piece
            foreign |= part
            dropped.append({"pixels": int(part.sum()), "foreign_probability": round(float(p), 3)})
    return foreign, {"pieces": pieces.count, "looked_at": int(ids.size), "dropped": dropped}


def _target_axis(target: np.ndarray, anchor_px: tuple[int, int], pixels_per_m: float) -> np.ndarray:
    """Per image row, the column of the target's trunk and leader (float (H,)), followed up from
    the anchor: in each row the median of the target's pixels within 5 cm of the row below's axis
    (kept where there are none); the anchor's column below it."""
    anchor_row, anchor_col = anchor_px
    reach = max(2.0, 0.05 * pixels_per_m)
    axis = np.full(target.shape[0], float(anchor_col))
    current = float(anchor_col)
    for row in range(min(anchor_row, target.shape[0] - 1), -1, -1):
        cols = np.flatnonzero(target[row])
        near = cols[np.abs(cols - current) <= reach]
        if near.size:
            current = float(np.median(near))
        axis[row] = current
    return axis


def ownership_stage(frame, mask: np.ndarray, config: OwnershipConfig) -> StageResult:
    """The masking stage (:class:`~datr_tools.mask.context.MaskStage` contract): the segment
    stage's mask without the pieces :func:`foreign_pieces` gives to another tree."""
    if not config.enabled:
        return StageResult("ownership", mask, {"enabled": False})
    anchor = frame.require("target", "ownership").target
    probability = frame.measured.get("segment_probability")
    if probability is None:  # the segmenter was switched off: nothing to weigh its pieces by
        return StageResult("ownership", mask, {"enabled": True, "skipped": "the segment stage did not run"})
    foreign, info = foreign_pieces(
        mask, frame.depth_m, frame.camera, probability, anchor.anchor_px, anchor.depth_m, config=config
    )
    info = {"enabled": True, **info, "dropped_px": int((mask & foreign).sum())}
    return StageResult("ownership", mask & ~foreign, info, {"foreign": foreign} if frame.debug else None)
