"""Fit the ownership stage's model (:mod:`datr_tools.mask.ownership`) on labelled engine frames.

    python -m datr_tools.training.ownership --synth-dir D [--synth-dir D2 ...] --cache C --out ownership.pt

Every frame of the ``datr synth`` folders is masked with the default configuration up to the
segmenter (the ownership stage off, so the model sees what it will be given), cut into 3-D
pieces, and every piece worth a look gets its :data:`~datr_tools.mask.ownership.FEATURES` and
its label: another tree's when less than half of its pixels are the target's. An ensemble of
small networks (:class:`OwnershipTrainingConfig`; standardised features, each piece weighted by
the square root of its pixels, so that big pieces count more without drowning the many small
ones) is fitted and written as a state dict (``--out``, loaded with ``weights_only=True``), with
a JSON beside it (same name, ``.json``): the configuration, the data it saw and its
cross-validated scores. Frames masked once are kept in ``--cache`` (one ``.npz`` per frame) and
read back.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.io.atomic import atomic_path, write_json_atomic
from datr_tools.io.camera import Camera
from datr_tools.mask.ownership import FEATURES, OwnershipConfig, OwnershipModel, mask_pieces, piece_features

FOREIGN_BELOW = 0.5  # a piece with less than this share of target pixels is another tree's


def _cache_path(cache: Path, folder: Path, frame_id: str) -> Path:
    return cache / f"{folder.name}__{frame_id.replace('/', '_')}.npz"


def cached_frames(folder: Path, cache: Path) -> list[Path]:
    """Every frame of a ``datr synth`` folder masked once (the mask before ownership, the
    segmenter's probability, the anchor, the labels), kept in ``cache``: the cached files."""
    from datr_tools.evaluate.masks import synth_frames
    from datr_tools.io.synth_layout import synth_frame_indices
    from datr_tools.mask.pipeline import MaskConfig, mask_capture

    trees = sorted(p for p in folder.iterdir() if (p / "frames").is_dir())
    expected = [_cache_path(cache, folder, f"{tree.name}/{k:04d}") for tree in trees for k in synth_frame_indices(tree)]
    if all(path.exists() for path in expected):
        return expected
    config = MaskConfig().with_values({"ownership.enabled": False})
    # trajectory frames are told where the capture view saw the target, as at inference
    for frame_id, capture, truth in synth_frames(folder):
        path = _cache_path(cache, folder, frame_id)
        if path.exists():
            continue
        masked = mask_capture(capture, config, require_tree=False)
        probability = masked.stage("segment").products["segment_probability"]  # type: ignore[index]
        target = masked.target.target
        assert target is not None  # require_tree=False still chooses a target or raises
        camera = capture.camera
        np.savez_compressed(
            path,
            mask=masked.mask,
            truth=truth,
            probability=probability.astype(np.float16),
            depth=capture.depth_m.astype(np.float32),
            anchor=np.array(target.anchor_px),
            tree_depth=target.depth_m,
            camera=np.array([camera.fx, camera.fy, camera.cx, camera.cy]),
        )
    return expected


def frame_pieces(path: Path, config: OwnershipConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(features (P, F), target share (P,), pixels (P,)) of a cached frame's pieces."""
    with np.load(path) as data:
        fx, fy, cx, cy = data["camera"]
        mask, truth, depth = data["mask"], data["truth"], data["depth"]
        camera = Camera(fx=fx, fy=fy, cx=cx, cy=cy, width=mask.shape[1], height=mask.shape[0])
        anchor, tree_depth = (int(data["anchor"][0]), int(data["anchor"][1])), float(data["tree_depth"])
        probability = data["probability"].astype(np.float32)
    pixels_per_m = fx / tree_depth
    pieces = mask_pieces(mask, depth, camera, anchor, pixels_per_m, voxel_m=config.voxel_m)
    ids, features = piece_features(pieces, probability, anchor, tree_depth, pixels_per_m, config=config)
    inside = pieces.owner >= 0
    pixels = np.bincount(pieces.owner[inside], minlength=pieces.count)[ids]
    target_pixels = np.bincount(pieces.owner[inside & truth], minlength=pieces.count)[ids]
    return features, target_pixels / np.maximum(pixels, 1), pixels


@dataclass(frozen=True)
class OwnershipTrainingConfig(Config):
    """How the ownership model is fitted.

    Attributes
    ----------
    members : int
        Networks in the ensemble (their probabilities are averaged).
    hidden : int
        Units in each of the two hidden layers.
    epochs : int
        Full-batch Adam steps.
    learning_rate : float
    weight_decay : float
        Adam's L2 weight decay (the data are a few thousand pieces).
    seed : int
        Seed of the first member (member k uses seed + k).
    """

    members: int = 5
    hidden: int = 16
    epochs: int = 400
    learning_rate: float = 0.01
    weight_decay: float = 0.01
    seed: int = 0


def fit_model(
    features: np.ndarray,
    foreign: np.ndarray,
    weight: np.ndarray,
    *,
    config: OwnershipTrainingConfig = OwnershipTrainingConfig(),
) -> OwnershipModel:
    """An ensemble of two-hidden-layer networks (torch) fitted to ``foreign`` by weighted binary cross entropy."""
    import torch

    mean, scale = features.mean(axis=0), features.std(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    x = torch.tensor((features - mean) / scale, dtype=torch.float32)
    y = torch.tensor(foreign, dtype=torch.float32)
    w = torch.tensor(weight / weight.mean(), dtype=torch.float32)
    members = []
    for member in range(config.members):
        torch.manual_seed(config.seed + member)
        linear = [
            torch.nn.Linear(len(FEATURES), config.hidden),
            torch.nn.Linear(config.hidden, config.hidden),
            torch.nn.Linear(config.hidden, 1),
        ]
        net = torch.nn.Sequential(linear[0], torch.nn.ReLU(), linear[1], torch.nn.ReLU(), linear[2])
        optimiser = torch.optim.Adam(net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
        for _ in range(config.epochs):
            optimiser.zero_grad()
            loss = (torch.nn.functional.binary_cross_entropy_with_logits(net(x)[:, 0], y, reduction="none") * w).mean()
            loss.backward()
            optimiser.step()
        members.append([(layer.weight.detach().numpy().T, layer.bias.detach().numpy()) for layer in linear])
    layers = tuple(
        (
            np.stack([m[k][0] for m in members]).astype(np.float64),
            np.stack([m[k][1] for m in members]).astype(np.float64),
        )
        for k in range(3)
    )
    return OwnershipModel(mean, scale, layers)


def cross_validated(features, foreign, weight, groups, config: OwnershipTrainingConfig, *, folds: int = 5) -> dict:
    """Scores of the model fitted without each fold of frames (grouped by frame): the share of
    foreign and of own pieces (and pixels) it drops at the stage's threshold."""
    from sklearn.model_selection import GroupKFold

    found = np.zeros(len(foreign))
    for train, test in GroupKFold(n_splits=folds).split(features, foreign, groups):
        model = fit_model(features[train], foreign[train], weight[train], config=config)
        found[test] = model.foreign_probability(features[test])
    dropped = found >= OwnershipConfig().drop_probability
    pixels = weight**2
    return {
        "folds": folds,
        "foreign_pieces_dropped": float(dropped[foreign].mean()),
        "own_pieces_dropped": float(dropped[~foreign].mean()),
        "foreign_pixels_dropped": float(pixels[dropped & foreign].sum() / pixels[foreign].sum()),
        "own_pixels_dropped": float(pixels[dropped & ~foreign].sum() / pixels[~foreign].sum()),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m datr_tools.training.ownership", description=__doc__.split("\n")[0])
    parser.add_argument("--synth-dir", action="append", required=True, type=Path)
    parser.add_argument("--cache", required=True, type=Path)
    parser.add_argument("--out", required=True, type=Path)
    args = parser.parse_args(argv)
    args.cache.mkdir(parents=True, exist_ok=True)
    config = OwnershipConfig()
    rows: list[np.ndarray] = []
    shares: list[np.ndarray] = []
    pixels: list[np.ndarray] = []
    groups: list[np.ndarray] = []
    for folder in args.synth_dir:
        for path in cached_frames(folder, args.cache):
            features, share, count = frame_pieces(path, config)
            rows.append(features)
            shares.append(share)
            pixels.append(count)
            groups.append(np.full(len(share), len(groups)))
            print(f"{path.stem}: {len(share)} pieces, {int((share < FOREIGN_BELOW).sum())} foreign", flush=True)
    features, share, count = np.vstack(rows), np.concatenate(shares), np.concatenate(pixels)
    foreign, weight = share < FOREIGN_BELOW, np.sqrt(count)
    if min(foreign.sum(), (~foreign).sum()) < 10:
        raise DatrInputError(
            f"too few pieces to fit: {int(foreign.sum())} foreign and {int((~foreign).sum())} own; add frames",
            args.synth_dir[0],
        )
    training = OwnershipTrainingConfig()
    model = fit_model(features, foreign, weight, config=training)
    record = {
        "features": list(FEATURES),
        "architecture": f"{training.members} networks {len(FEATURES)}-{training.hidden}-{training.hidden}-1 (ReLU), probabilities averaged",
        "foreign_below_target_share": FOREIGN_BELOW,
        "stage_config": config.to_dict(),
        "training_config": training.to_dict(),
        "data": {
            "synth_dirs": [str(folder) for folder in args.synth_dir],
            "frames": len(groups),
            "pieces": len(share),
            "foreign_pieces": int(foreign.sum()),
            "foreign_pixels": int(count[foreign].sum()),
            "own_pixels_in_pieces": int((count * share).sum()),
        },
        "cross_validation": cross_validated(features, foreign, weight, np.concatenate(groups), training),
    }
    import torch

    with atomic_path(args.out) as partial:
        torch.save(model.state_dict(), partial)
    write_json_atomic(args.out.with_suffix(".json"), record)
    print(json.dumps({key: record[key] for key in ("data", "cross_validation")}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
