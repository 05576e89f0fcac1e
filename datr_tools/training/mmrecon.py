"""Training MM-Recon: Real2Sim views cached on disk, the DDPM + count + depth losses, resumable runs.

A run folder holds ``model.pt`` (plain state dict), ``config.json``, ``train_state.pt``
(optimizer state and step, for ``--resume``), ``train_log.jsonl`` (one line per logged step)
and ``checkpoints/step_NNNNNN.pt`` snapshots. Everything loads with ``weights_only=True``.
"""

from __future__ import annotations

import json
import signal
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from datr_tools.errors import DatrInputError
from datr_tools.io.atomic import atomic_path
from datr_tools.recon.mmrecon.checkpoint import save_model
from datr_tools.recon.mmrecon.config import MMReconConfig
from datr_tools.recon.mmrecon.diffusion import cosine_alpha_bar, q_sample
from datr_tools.recon.mmrecon.inputs import assign_targets, lift_mask_pixels, prepare_inputs, voxel_downsample
from datr_tools.recon.mmrecon.model import MMRecon
from datr_tools.training.mmrecon_views import synthetic_view

# The run seed of the training trees (the data engine's ``tree_seeds(n, TRAIN_RUN_SEED, split="train")``);
# its validation split (seeds 2**32 + i) is never trained on.
TRAIN_RUN_SEED = 6
# The shipped checkpoint's training views were drawn with the data engine's first stream
# numbering (datr_tools.synth.streams): kept, so that its training command reproduces it.
TRAINING_STREAMS = "legacy"


@dataclass(frozen=True)
class CachedView:
    """A prepared training view (canonical frame). ``gt_unseen`` / ``gt_all`` are voxel-downsampled."""

    rgb: np.ndarray
    depth_color: np.ndarray
    mask: np.ndarray
    intrinsics: np.ndarray
    anchors: np.ndarray
    depth_ratio: np.ndarray
    gt_unseen: np.ndarray
    gt_all: np.ndarray


def make_cached_view(tree_seed: int, config: MMReconConfig, *, resolution_scale: float = 0.5) -> CachedView:
    """Generate the data engine's tree of ``tree_seed``, render its capture view and prepare it for training."""
    view = synthetic_view(tree_seed, resolution_scale=resolution_scale, random_streams=TRAINING_STREAMS)
    inputs = prepare_inputs(
        view.rgb, view.mask, view.camera, view.partial_points, replace(config, variant="mm-recon"), depth_m=view.depth_m
    )
    scale = inputs.depth_scale_m
    return CachedView(
        rgb=(inputs.rgb * 255).round().astype(np.uint8),
        depth_color=(inputs.depth_color * 255).round().astype(np.uint8),
        mask=inputs.mask,
        intrinsics=inputs.intrinsics,
        anchors=inputs.anchors,
        depth_ratio=inputs.depth_ratio.astype(np.float16),
        gt_unseen=voxel_downsample(view.gt_points[~view.gt_visible] / scale, config.voxel_canon),
        gt_all=voxel_downsample(view.gt_points / scale, config.voxel_canon),
    )


def training_seeds(n_trees: int) -> list[int]:
    """Tree seeds of the training set (the data engine's train split of run ``TRAIN_RUN_SEED``)."""
    from datr_tools.synth.dataset import tree_seeds

    return [seed for _, seed in tree_seeds(n_trees, TRAIN_RUN_SEED, split="train")]


def _view_path(cache_dir: Path, index: int, config: MMReconConfig) -> Path:
    # the crops are made at the configuration's image size (voxel sizes are shared by the presets)
    return cache_dir / f"view_{index:05d}_{config.image_height_px}x{config.image_width_px}.npz"


def load_or_make_view(cache_dir: Path, index: int, config: MMReconConfig) -> CachedView:
    """Training view ``index`` from the cache, made (and cached atomically) when missing."""
    path = _view_path(cache_dir, index, config)
    if path.exists():
        with np.load(path) as data:
            return CachedView(**{k: data[k] for k in data.files})
    view = make_cached_view(training_seeds(index + 1)[index], config)
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        np.savez(handle, **view.__dict__)
    return view


def build_cache(cache_dir: str | Path, indices, config: MMReconConfig, *, progress=None) -> None:
    """Make the training views ``indices`` (skipping cached ones); several processes may share a folder."""
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    for index in indices:
        if not _view_path(cache_dir, index, config).exists():
            load_or_make_view(cache_dir, index, config)
            if progress:
                progress(index)


def mirrored(view: CachedView) -> CachedView:
    """The view of the mirror-image tree (x -> -x in the camera frame): a free, valid augmentation."""
    fx, fy, cx, cy = view.intrinsics
    width = view.rgb.shape[1]
    flip = lambda points: points * np.array([-1, 1, 1], np.float32)
    return CachedView(
        rgb=view.rgb[:, ::-1].copy(),
        depth_color=view.depth_color[:, ::-1].copy(),
        mask=view.mask[:, ::-1].copy(),
        intrinsics=np.array([fx, fy, width - 1 - cx, cy], np.float32),
        anchors=flip(view.anchors),
        depth_ratio=view.depth_ratio[:, ::-1].copy(),
        gt_unseen=flip(view.gt_unseen),
        gt_all=flip(view.gt_all),
    )


def _batch_images(views: list[CachedView], device) -> dict:
    stack = lambda name: torch.from_numpy(np.stack([getattr(v, name) for v in views])).to(device)
    return {
        "rgb": stack("rgb").permute(0, 3, 1, 2).float() / 255,
        "depth_color": stack("depth_color").permute(0, 3, 1, 2).float() / 255,
        "intrinsics": stack("intrinsics").float(),
        "depth_ratio": stack("depth_ratio").float(),
        "mask": stack("mask"),
    }


def _draw(rng: np.random.Generator, n: int, size: int) -> np.ndarray:
    return rng.permutation(n)[:size] if n >= size else rng.integers(0, n, size)


def training_loss(
    model: MMRecon, views: list[CachedView], rng: np.random.Generator, alpha_bar: torch.Tensor, device="cpu"
) -> dict:
    """Losses of one batch: DDPM eps-MSE on the completion offsets, count cross-entropy, (RGB-only) depth L1."""
    config = model.config
    images = _batch_images(views, device)
    maps = model.encode_images(images["rgb"], images["depth_color"] if config.uses_depth else None)
    losses = {}
    anchor_sets, target_sets = [], []
    if config.uses_depth:
        anchor_sets = [v.anchors for v in views]
        target_sets = [v.gt_unseen for v in views]
    else:
        valid = images["mask"] & (images["depth_ratio"] > 0)
        losses["depth"] = (maps["depth_ratio"] - images["depth_ratio"]).abs()[valid].mean()
        predicted = maps["depth_ratio"].detach().float().cpu().numpy()
        for b, view in enumerate(views):
            lifted = lift_mask_pixels(view.mask, predicted[b], view.intrinsics, config.voxel_canon)
            anchor_sets.append(lifted if len(lifted) else view.anchors[:1])
            target_sets.append(view.gt_all)

    queries, centres, clouds, counts, x0, rows = [], [], [], [], [], []
    for b, (anchors, gt) in enumerate(zip(anchor_sets, target_sets, strict=True)):
        targets = assign_targets(anchors, gt, config)
        centres.append(np.median(anchors, 0))
        clouds.append(anchors[_draw(rng, len(anchors), config.input_points)])
        picked = _draw(rng, len(anchors), config.query_anchors)
        queries.append(anchors[picked])
        counts.append(targets.counts[picked])
        for q, a in enumerate(picked):
            start, stop = targets.starts[a], targets.starts[a + 1]
            if stop > start:
                chosen = rng.integers(start, stop, config.slots_per_anchor)
                x0.append(targets.offsets[chosen])
                rows.append(np.full(config.slots_per_anchor, b * config.query_anchors + q))
    as_tensor = lambda a, dtype=torch.float32: torch.from_numpy(np.asarray(a)).to(device=device, dtype=dtype)
    context = model.fused_context(
        maps,
        images["intrinsics"],
        as_tensor(np.stack(centres)),
        as_tensor(np.stack(queries)),
        as_tensor(np.stack(clouds)) if config.uses_depth else None,
    )
    context = context.reshape(-1, context.shape[-1])
    losses["count"] = F.cross_entropy(model.count_head(context).float(), as_tensor(np.concatenate(counts), torch.long))
    if x0:
        x0_t = as_tensor(np.concatenate(x0)) / config.offset_std_canon
        rows_t = as_tensor(np.concatenate(rows), torch.long)
        t = torch.randint(0, config.diffusion_steps, (len(x0_t),), device=device)
        noise = torch.randn_like(x0_t)
        eps = model.denoiser(q_sample(x0_t, t, noise, alpha_bar.to(device)), t, context[rows_t])
        losses["diffusion"] = F.mse_loss(eps.float(), noise)
    losses["total"] = sum(losses.values())
    return losses


def train(
    config: MMReconConfig,
    out: str | Path,
    *,
    cache_dir: str | Path | None = None,
    train_trees: int = 1000,
    device: str = "cpu",
    resume: bool = False,
    log_every: int = 10,
    checkpoint_every: int = 200,
    make_view_every: int = 2,
    time_limit_s: float | None = None,
    seed: int = 0,
    progress=print,
) -> Path:
    """Train (or resume) a model into folder ``out``; returns ``out``.

    Training views of ``train_trees`` distinct Real2Sim trees (:func:`training_seeds`) are
    cached as ``.npz`` in ``cache_dir``. Each step draws its batch from the views cached so far
    (and their mirror images), looking for new ones every 20 steps; every ``make_view_every``
    steps the run makes one missing view itself, so a :func:`build_cache` process beside it
    only speeds the growth up.
    """
    out = Path(out)
    cache = Path(cache_dir) if cache_dir else out / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    model = MMRecon(config).to(device)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    step = 0
    if resume and (out / "train_state.pt").exists():
        saved = MMReconConfig.load(out / "config.json")
        if replace(saved, steps=config.steps) != config:  # only the step budget may change on resume
            raise DatrInputError(
                "the run folder was trained with another configuration; resume with the same one", out / "config.json"
            )
        model.load_state_dict(torch.load(out / "model.pt", map_location=device, weights_only=True))
        state = torch.load(out / "train_state.pt", map_location=device, weights_only=True)
        optimizer.load_state_dict(state["optimizer"])
        step = int(state["step"])
    save_model(model, out)
    schedule = lambda s: (
        min(1.0, (s + 1) / 100) * (0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * min(s, config.steps) / config.steps)))
    )
    alpha_bar = cosine_alpha_bar(config.diffusion_steps)
    rng = np.random.default_rng(seed + step)
    started = time.time()
    views: dict[int, CachedView] = {}
    stop = []  # SIGTERM ends the run at the next step boundary, with a checkpoint
    previous_handler = signal.signal(signal.SIGTERM, lambda *_: stop.append(True)) if _main_thread() else None
    try:
        with open(out / "train_log.jsonl", "a") as log:
            while step < config.steps:
                if time_limit_s is not None and time.time() - started > time_limit_s:
                    progress(f"time limit reached at step {step}")
                    break
                if stop:
                    progress(f"stopped (SIGTERM) at step {step}")
                    break
                if step % 20 == 0 or len(views) < config.batch_trees:
                    _grow(
                        views,
                        cache,
                        train_trees,
                        config,
                        make=step % make_view_every == 0 or len(views) < config.batch_trees,
                    )
                elif step % make_view_every == 0:
                    _grow(views, cache, train_trees, config, make=True)
                keys = list(views)
                batch = [views[keys[i]] for i in rng.integers(0, len(keys), config.batch_trees)]
                batch = [mirrored(v) if rng.random() < 0.5 else v for v in batch]
                for group in optimizer.param_groups:
                    group["lr"] = float(config.learning_rate * schedule(step))
                model.train()
                with torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16, enabled=config.bf16):
                    losses = training_loss(model, batch, rng, alpha_bar, device)
                optimizer.zero_grad(set_to_none=True)
                losses["total"].backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
                optimizer.step()
                step += 1
                if step % log_every == 0 or step == config.steps:
                    record = {
                        "step": step,
                        "wall_s": round(time.time() - started, 1),
                        "lr": optimizer.param_groups[0]["lr"],
                        "views_cached": len(views),
                        **{k: round(v.item(), 5) for k, v in losses.items()},
                    }
                    log.write(json.dumps(record) + "\n")
                    log.flush()
                    progress(json.dumps(record))
                if step % checkpoint_every == 0 or step == config.steps:
                    _checkpoint(model, optimizer, step, out)
    finally:
        if previous_handler is not None:
            signal.signal(signal.SIGTERM, previous_handler)
    _checkpoint(model, optimizer, step, out)
    return out


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _grow(views: dict, cache: Path, train_trees: int, config: MMReconConfig, *, make: bool) -> None:
    """Load every newly cached view; with ``make``, make the first missing one."""
    for index in range(train_trees):
        if index not in views and _view_path(cache, index, config).exists():
            views[index] = load_or_make_view(cache, index, config)
    missing = [i for i in range(train_trees) if i not in views]
    if missing and make:  # from the start: `datr train --build-cache` works from the end
        views[missing[0]] = load_or_make_view(cache, missing[0], config)


def _checkpoint(model: MMRecon, optimizer, step: int, out: Path) -> None:
    save_model(model, out)
    with atomic_path(out / "train_state.pt") as tmp:
        torch.save({"optimizer": optimizer.state_dict(), "step": step}, tmp)
    snapshots = out / "checkpoints"
    snapshots.mkdir(exist_ok=True)
    with atomic_path(snapshots / f"step_{step:06d}.pt") as tmp:
        torch.save(model.state_dict(), tmp)
