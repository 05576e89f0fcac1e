"""Training the crown prior (:mod:`datr_tools.crown`) on the data engine's trees.

A training example is one generated tree (``generate_tree``: its skeleton only, nothing is
rendered) seen by a capture camera (``capture_camera``): the skeleton clipped to the camera's
image is what the frame saw (:func:`~datr_tools.crown.frame.clip_to_frame`), its features the
condition (:func:`~datr_tools.crown.tokens.seen_tree`), the rest the target
(:func:`~datr_tools.crown.tokens.crown_tokens`). Trees the frame does not cut are skipped.
Extraction from a real reconstruction sees less and worse than the exact clipped skeleton, so
each example's seen features are spoiled (:func:`spoil`) the way :class:`SeenNoiseConfig` says,
values measured against the pipeline's extractions on 24 trees of seed 4242 (the model card).

:func:`train_crown` writes the nearest-neighbour library of the spoiled pairs
(:class:`~datr_tools.crown.nearest.CrownLibrary`, the shipped prior), with ``weight_trees`` > 0
its distance's field weights fitted on held-out generated trees (:func:`fit_field_weights`; not
the shipped library's: measured on the model card) and, when asked
(``steps`` > 0), fits the diffusion prior (:func:`fit_diffusion`,
:class:`~datr_tools.crown.model.CrownDenoiser`) on the same pairs.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datr_tools.config import Config, check_range
from datr_tools.crown.config import CrownModelConfig
from datr_tools.crown.tokens import LEADER_FIELDS, SEEN_FIELDS, CrownTokens, SeenTree
from datr_tools.errors import DatrInputError
from datr_tools.synth.generator import TreeConfig
from datr_tools.synth.views import CaptureConfig


@dataclass(frozen=True)
class SeenNoiseConfig(Config):
    """How an exact seen skeleton's features are spoiled to look like an extraction's.

    Measured on the 15 cut trees of ``datr synth --trees 16 --seed 4242 --frames 1`` (raw
    frames) through the pipeline (zed-single; ``benchmarks/measure_seen_noise.py --data DIR``,
    2026-12-24, sixth session), the extraction's features against the exact ones (``seen_tree``
    of the true skeleton clipped to the frame): exit height within 3 cm on every tree (sd
    1.3 cm), direction 0.4-14 deg off (rms 4.3), exit diameter 1.003x (log sd 0.015), taper
    1.00x (log sd 0.08), trunk 1.005x (log sd 0.017), camera 1.3 cm off (rms, 3-D), 90 % of the
    seen primaries found. No leader failed there;
    2 of 23 did on the release-form frames of the first measurement, so the failure chance is
    the pooled 2 in 38. The primaries' length, angle, azimuth and radius errors are the first
    measurement's (23 cut release-form trees of seed 4242): lengths 0.94x (log sd 0.33), crotch
    angles +-11 deg, basal radii 0.58x (log sd 0.45). The library built with the first
    measurement's leader errors (exit diameter 0.974x, 13 % missed) matched today's near-exact
    extractions to trees with wider leaders than theirs: whole-tree counts and heights came out
    high (tuning set: +1.9 primaries above the frame, +0.10 m).

    Attributes
    ----------
    exit_height_sd_m : float
    leader_failure_probability : float
        Chance that the leader's top is another branch: exit height off by
        ``failure_height_sd_m``, direction tilted by 30-90 deg, taper 1-4x steeper.
    failure_height_sd_m : float
    direction_sd_deg : float
    exit_diameter_log_mean, exit_diameter_log_sd : float
    taper_log_mean, taper_log_sd : float
    trunk_log_sd : float
    camera_sd_m : float
    miss_probability : float
        Chance that a seen primary is missed.
    length_log_mean, length_log_sd : float
    angle_sd_deg, azimuth_sd_deg : float
    radius_log_mean, radius_log_sd : float
    """

    exit_height_sd_m: float = 0.015
    leader_failure_probability: float = 0.05
    failure_height_sd_m: float = 0.15
    direction_sd_deg: float = 4.0
    exit_diameter_log_mean: float = 0.003
    exit_diameter_log_sd: float = 0.015
    taper_log_mean: float = 0.0
    taper_log_sd: float = 0.08
    trunk_log_sd: float = 0.02
    camera_sd_m: float = 0.01
    miss_probability: float = 0.10
    length_log_mean: float = -0.06
    length_log_sd: float = 0.3
    angle_sd_deg: float = 11.0
    azimuth_sd_deg: float = 10.0
    radius_log_mean: float = -0.54
    radius_log_sd: float = 0.45


@dataclass(frozen=True)
class CrownTrainConfig(Config):
    """Everything ``datr crown-train`` needs (saved beside the weights).

    Attributes
    ----------
    model : CrownModelConfig
    trees : int
        Generated training trees (run seed ``seed``: ``datr synth`` tree seeds).
    seed : int
    cameras_per_tree : int
        Capture cameras per tree (the data engine's own for that tree, then others).
    spoiled_copies : int
        Spoiled copies of each example's seen features.
    tree : TreeConfig
        The generator (``tree.seed_folder`` picks the seed skeletons: a folder without one
        of the five trains a model that has not seen it).
    capture : CaptureConfig
    noise : SeenNoiseConfig
    batch : int
    steps : int
        Training steps of the diffusion prior; 0 builds the nearest-neighbour library only (the
        shipped prior).
    learning_rate, weight_decay : float
    threads : int
        torch CPU threads.
    workers : int
        Processes that make the training examples.
    weight_trees : int
        Held-out trees (run seed ``weight_seed``, one camera each, spoiled once) on which the
        library's field weights are fitted (:func:`fit_field_weights`); 0 (the default, and the
        shipped library) weighs every field alike. Fitted on 600 trees, the weights lowered the
        held-out views' leader-top error by a tenth, but through the pipeline (71 cut trees of
        seven sets, zed-single / mm-recon) they left the Chamfer distance and the height error
        as they were and raised the count MAE from 2.97 / 3.23 to 3.34 / 3.87 (results page
        2026-12-25).
    weight_seed : int
    weight_samples : int
        K crowns per tree in that fit (``CrownConfig.samples``).
    weight_sweeps : int
        Passes of the coordinate search over the fields.
    """

    model: CrownModelConfig = field(default_factory=CrownModelConfig)
    trees: int = 6000
    seed: int = 2512
    cameras_per_tree: int = 2
    spoiled_copies: int = 2
    tree: TreeConfig = field(default_factory=TreeConfig)
    capture: CaptureConfig = field(default_factory=CaptureConfig)
    noise: SeenNoiseConfig = field(default_factory=SeenNoiseConfig)
    batch: int = 256
    steps: int = 0
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    threads: int = 1
    workers: int = 1
    weight_trees: int = 0
    weight_seed: int = 2513
    weight_samples: int = 32
    weight_sweeps: int = 3

    def __post_init__(self):
        for name in ("trees", "cameras_per_tree", "spoiled_copies", "batch", "threads", "workers", "weight_samples"):
            check_range(self, name, low=1)
        for name in ("steps", "weight_trees", "weight_sweeps"):
            check_range(self, name, low=0)
        check_range(self, "learning_rate", low=0, low_open=True)


@dataclass(frozen=True)
class CrownExample:
    """One training example: the exact seen tree, its true crown and the tree's truth."""

    tree_seed: int
    seen: SeenTree
    crown: CrownTokens
    tree_height_m: float
    branch_count: int
    seen_branch_count: int


def crown_example(tree_seed: int, camera_seed: int, config: CrownTrainConfig) -> CrownExample | None:
    """The example of one tree and one capture camera; None when the frame does not cut the tree."""
    from datr_tools.crown.frame import FrameCut, clip_to_frame
    from datr_tools.crown.tokens import crown_tokens, seen_tree
    from datr_tools.synth.generator import generate_tree
    from datr_tools.synth.views import capture_camera
    from datr_tools.traits.definitions import traits_from_skeleton

    tree = generate_tree(tree_seed, config.tree)
    cut = FrameCut(capture_camera(config.capture, seed=camera_seed))
    if cut.inside(tree.skeleton.positions_m).all():
        return None
    seen_skeleton = clip_to_frame(tree.skeleton, cut)
    seen = seen_tree(seen_skeleton, cut, trunk_diameter_m=tree.traits.trunk_diameter_cm / 100)
    return CrownExample(
        tree_seed=int(tree_seed),
        seen=seen,
        crown=crown_tokens(tree.skeleton, seen, cut),
        tree_height_m=float(tree.traits.tree_height_m),
        branch_count=int(tree.traits.branch_count),
        seen_branch_count=int(traits_from_skeleton(seen_skeleton).branch_count),
    )


def _tree_examples(tree_seed: int, config: CrownTrainConfig) -> list[CrownExample]:
    """The examples of one tree: camera 0 is the one ``datr synth`` gives it, the others are
    drawn from the ``crown_training`` stream of :mod:`datr_tools.synth.streams`."""
    from datr_tools.synth.streams import stream

    extra = stream("crown_training", tree_seed).integers(0, 2**32, config.cameras_per_tree - 1)
    found = (crown_example(tree_seed, int(camera_seed), config) for camera_seed in [tree_seed, *extra.tolist()])
    return [example for example in found if example is not None]


def _chunk_examples(tree_seeds: list[int], config: CrownTrainConfig) -> list[CrownExample]:
    return [example for seed in tree_seeds for example in _tree_examples(seed, config)]


def crown_examples(config: CrownTrainConfig, *, progress=None) -> list[CrownExample]:
    """The examples of ``config.trees`` trees (``datr synth`` seeds of run ``config.seed``), made
    by ``config.workers`` processes in chunks of 100 trees; ``progress(trees done)`` after each chunk."""
    from concurrent.futures import ProcessPoolExecutor

    from datr_tools.synth.dataset import tree_seeds

    seeds = [seed for _, seed in tree_seeds(config.trees, config.seed)]
    chunks = [seeds[k : k + 100] for k in range(0, len(seeds), 100)]
    examples: list[CrownExample] = []
    if config.workers == 1:
        results = (_chunk_examples(chunk, config) for chunk in chunks)
        for done, found in enumerate(results, start=1):
            examples += found
            if progress is not None:
                progress(min(100 * done, len(seeds)))
        return examples
    with ProcessPoolExecutor(config.workers) as pool:
        for done, found in enumerate(pool.map(_chunk_examples, chunks, [config] * len(chunks)), start=1):
            examples += found
            if progress is not None:
                progress(min(100 * done, len(seeds)))
    return examples


def _tilted(direction: np.ndarray, rng: np.random.Generator, angle_rad: float) -> np.ndarray:
    axis = np.cross(direction, rng.normal(size=3))
    axis /= max(np.linalg.norm(axis), 1e-9)
    tilted = np.cos(angle_rad) * direction + np.sin(angle_rad) * np.cross(axis, direction)
    return tilted if tilted[2] >= 0 else -tilted


def spoil(
    seen: SeenTree, crown: CrownTokens, rng: np.random.Generator, noise: SeenNoiseConfig, *, min_length_m: float = 0.1
) -> tuple[SeenTree, CrownTokens]:
    """The seen features of an exact skeleton made as uncertain as an extraction's, and the
    crown measured from the exit they put, with the counted primaries (``min_length_m`` long,
    the trait definition's) the spoiled tree lacks (new objects; the inputs are left as they are)."""
    fields = {name: k for k, name in enumerate(SEEN_FIELDS)}
    failed = rng.random() < noise.leader_failure_probability
    dz = rng.normal(0, noise.failure_height_sd_m if failed else noise.exit_height_sd_m)
    tilt = (
        rng.uniform(np.radians(30), np.radians(90))
        if failed
        else abs(rng.normal(0, np.radians(noise.direction_sd_deg)))
    )
    taper = seen.taper_per_m * np.exp(rng.normal(noise.taper_log_mean, noise.taper_log_sd))
    found = rng.random(len(seen.primaries)) >= noise.miss_probability
    rows = seen.primaries[found].copy()
    rows[:, fields["dz_m"]] -= dz
    rows[:, fields["tip_dz_m"]] -= dz
    rows[:, fields["length_m"]] *= np.exp(rng.normal(noise.length_log_mean, noise.length_log_sd, len(rows)))
    rows[:, fields["start_angle_rad"]] += rng.normal(0, np.radians(noise.angle_sd_deg), len(rows))
    turn = rng.normal(0, np.radians(noise.azimuth_sd_deg), len(rows))
    cos, sin = rows[:, fields["cos_azimuth"]].copy(), rows[:, fields["sin_azimuth"]].copy()
    rows[:, fields["cos_azimuth"]] = cos * np.cos(turn) - sin * np.sin(turn)
    rows[:, fields["sin_azimuth"]] = sin * np.cos(turn) + cos * np.sin(turn)
    rows[:, fields["radius_m"]] *= np.exp(rng.normal(noise.radius_log_mean, noise.radius_log_sd, len(rows)))
    leader = crown.leader.copy()
    leader[0] -= dz
    lengths = seen.primaries[:, fields["length_m"]]
    leader[LEADER_FIELDS.index("missed_primaries")] = float(np.sum(~found & (lengths >= min_length_m)))
    primaries = crown.primaries.copy()
    primaries[:, 0] -= dz
    spoiled = dataclasses.replace(
        seen,
        exit_m=seen.exit_m + np.array([0.0, 0.0, dz]),
        direction=_tilted(seen.direction, rng, tilt),
        exit_diameter_m=seen.exit_diameter_m
        * np.exp(rng.normal(noise.exit_diameter_log_mean, noise.exit_diameter_log_sd)),
        taper_per_m=taper * (rng.uniform(1, 4) if failed else 1.0),
        trunk_diameter_m=seen.trunk_diameter_m * np.exp(rng.normal(0, noise.trunk_log_sd)),
        camera_m=seen.camera_m + rng.normal(0, noise.camera_sd_m, 3),
        primaries=rows,
        primary_ids=seen.primary_ids[found],
    )
    return spoiled, CrownTokens(leader=leader, primaries=primaries)


def spoiled_pairs(examples: list[CrownExample], config: CrownTrainConfig) -> list[tuple[SeenTree, CrownTokens]]:
    """``spoiled_copies`` spoiled (seen, crown) pairs per example (the ``crown_noise`` stream of the run seed)."""
    from datr_tools.synth.streams import stream

    rng = stream("crown_noise", config.seed)
    return [spoil(e.seen, e.crown, rng, config.noise) for e in examples for _ in range(config.spoiled_copies)]


def held_out_views(config: CrownTrainConfig) -> list[tuple[SeenTree, CrownExample]]:
    """The weight fit's views: ``weight_trees`` trees of run ``weight_seed``, one camera each,
    their seen features spoiled once (the ``crown_noise`` stream of ``weight_seed``)."""
    held_out = dataclasses.replace(
        config, trees=config.weight_trees, seed=config.weight_seed, cameras_per_tree=1, spoiled_copies=1
    )
    examples = crown_examples(held_out)
    return [(seen, example) for (seen, _), example in zip(spoiled_pairs(examples, held_out), examples, strict=True)]


@dataclass(frozen=True)
class WeightFit:
    """The field weights :func:`fit_field_weights` found and how they score.

    Attributes
    ----------
    field_weights : ndarray, shape (len(CONDITION_FIELDS),)
    count_mae, leader_top_mae_m : (float, float)
        Whole-tree primary count and leader-top height (m) mean absolute errors on the held-out
        views, with every field weighed alike and with the fitted weights.
    views : int
    """

    field_weights: np.ndarray
    count_mae: tuple[float, float]
    leader_top_mae_m: tuple[float, float]
    views: int

    def to_dict(self) -> dict:
        from datr_tools.crown.tokens import CONDITION_FIELDS

        return {
            "field_weights": dict(zip(CONDITION_FIELDS, map(float, self.field_weights), strict=True)),
            "count_mae_equal_fitted": [round(v, 3) for v in self.count_mae],
            "leader_top_mae_m_equal_fitted": [round(v, 4) for v in self.leader_top_mae_m],
            "views": self.views,
        }


def fit_field_weights(library, views: list[tuple[SeenTree, CrownExample]], *, samples: int, sweeps: int) -> WeightFit:
    """Weights of the library's condition fields that make its K nearest crowns tell the most.

    Each held-out view (a spoiled seen tree and the example it came from) gets the whole-tree
    primary count (its seen primaries of at least the trait definition's minimum length plus
    the mean of its K crowns' :meth:`~datr_tools.crown.tokens.CrownTokens.added_count`) and
    its leader's top (the seen exit's height plus the crowns' mean
    :meth:`~datr_tools.crown.tokens.CrownTokens.leader_height_m`). A coordinate search, field
    after field for ``sweeps`` passes, tries each weight at 0, half, twice and three times
    (a weight at 0 at a half and at 1) and keeps a change that lowers the count MAE plus the
    leader-top MAE, each over its value with equal weights.
    """
    from datr_tools.traits.definitions import TraitConfig

    min_length_m = TraitConfig().min_branch_length_cm / 100
    seen_length = SEEN_FIELDS.index("length_m")
    conditions = np.stack([seen.condition() for seen, _ in views])
    seen_counts = np.array([np.sum(seen.primaries[:, seen_length] >= min_length_m) for seen, _ in views], dtype=float)
    exits = np.array([seen.exit_m[2] for seen, _ in views])
    true_counts = np.array([example.branch_count for _, example in views], dtype=float)
    true_tops = np.array([example.seen.exit_m[2] + example.crown.leader_height_m() for _, example in views])
    crowns = [library.crown(k) for k in range(len(library.conditions))]
    added = np.array([crown.added_count(min_length_m=min_length_m) for crown in crowns], dtype=float)
    rises = np.array([crown.leader_height_m() for crown in crowns])

    def errors(weights: np.ndarray) -> tuple[float, float]:
        found = library.nearest_pairs(conditions, samples=samples, field_weights=weights)
        counts = np.round(seen_counts + added[found].mean(axis=1))
        return float(np.abs(counts - true_counts).mean()), float(
            np.abs(exits + rises[found].mean(axis=1) - true_tops).mean()
        )

    weights = np.ones(conditions.shape[1])
    base = errors(weights)
    floor = np.maximum(base, 1e-9)  # an error already 0 with equal weights must not divide by 0

    def score(trial: np.ndarray) -> float:
        return float(np.sum(np.array(errors(trial)) / floor))

    best = score(weights)
    for _ in range(sweeps):
        for i in range(len(weights)):
            for trial in _one_weight_changed(weights, i):
                trial_score = score(trial)
                if trial_score < best - 1e-4:
                    weights, best = trial, trial_score
    fitted = errors(weights)
    return WeightFit(weights, (base[0], fitted[0]), (base[1], fitted[1]), len(views))


def _one_weight_changed(weights: np.ndarray, i: int) -> list[np.ndarray]:
    """The coordinate search's trials for field ``i``: its weight at 0, half, twice and three times
    (a weight at 0: at a half and at 1), leaving out a trial that weighs nothing."""
    values = (0.0, 0.5 * weights[i], 2 * weights[i], 3 * weights[i]) if weights[i] else (0.5, 1.0)
    trials = []
    for value in values:
        trial = weights.copy()
        trial[i] = value
        if trial.any():
            trials.append(trial)
    return trials


def standardisation(pairs: list[tuple[SeenTree, CrownTokens]]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Mean and deviation of every field over the training pairs (what the model's buffers hold)."""

    def stats(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return rows.mean(axis=0), rows.std(axis=0)

    return {
        "condition": stats(np.stack([seen.condition() for seen, _ in pairs])),
        "seen": stats(np.vstack([seen.primaries for seen, _ in pairs])),
        "leader": stats(np.stack([crown.leader for _, crown in pairs])),
        "primary": stats(np.vstack([crown.primaries for _, crown in pairs])),
    }


def encode_pairs(model, pairs: list[tuple[SeenTree, CrownTokens]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(condition (N, C), seen slots (N, S), state (N, D)) of the pairs, float32."""
    from datr_tools.crown.model import encode_condition, encode_crown

    conditions, seens, states = [], [], []
    for seen, crown in pairs:
        condition, slots = encode_condition(model, seen)
        conditions.append(condition)
        seens.append(slots)
        states.append(encode_crown(model, crown))
    return np.stack(conditions), np.stack(seens), np.stack(states)


def fit_diffusion(pairs: list[tuple[SeenTree, CrownTokens]], config: CrownTrainConfig, *, progress=None):
    """The diffusion prior (:class:`~datr_tools.crown.model.CrownDenoiser`) fitted to the pairs
    (DDPM, v-prediction, AdamW with one-cycle learning rate); returns (model, log records)."""
    import torch

    from datr_tools.crown.model import CrownDenoiser, alpha_bar

    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    start = time.perf_counter()
    model = CrownDenoiser(config.model)
    model.set_standardisation(standardisation(pairs))
    condition, seen, state = (torch.from_numpy(a) for a in encode_pairs(model, pairs))
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimizer, config.learning_rate, total_steps=config.steps, pct_start=0.03
    )
    log, running = [], []
    for step in range(1, config.steps + 1):
        index = torch.randint(len(state), (config.batch,))
        x0 = state[index]
        t = torch.rand(config.batch)
        ab = alpha_bar(t)[:, None]
        noise = torch.randn_like(x0)
        target = ab.sqrt() * noise - (1 - ab).sqrt() * x0
        predicted = model(ab.sqrt() * x0 + (1 - ab).sqrt() * noise, condition[index], seen[index], t)
        loss = torch.nn.functional.mse_loss(predicted, target)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        schedule.step()
        running.append(loss.item())
        if step % 100 == 0 or step == config.steps:
            log.append(
                {"step": step, "loss": float(np.mean(running)), "seconds": round(time.perf_counter() - start, 1)}
            )
            running = []
            if progress is not None:
                progress(f"step {step}: loss {log[-1]['loss']:.4f}")
    return model.eval(), log


def train_crown(
    config: CrownTrainConfig,
    out: str | Path,
    *,
    examples: list[CrownExample] | None = None,
    command: str = "",
    progress=None,
) -> Path:
    """Build the crown prior: ``out/library.npz`` (the nearest-neighbour library of the spoiled
    pairs), with ``config.steps`` > 0 the diffusion model ``out/model.pt`` too, ``config.json``
    (the training configuration; the model's where there is one) and ``train_log.jsonl``.

    Parameters
    ----------
    config : CrownTrainConfig
    out : path
    examples : list of CrownExample, optional
        The training examples (:func:`crown_examples` of ``config`` when not given).
    command : str
        The command that runs this, recorded in the log's first line.
    progress : callable, optional
        Called with a line of text as the work goes on.
    """
    from datr_tools.crown.model import save_crown_model
    from datr_tools.crown.nearest import CrownLibrary
    from datr_tools.io.atomic import atomic_path, write_json_atomic

    report = progress or (lambda line: None)
    start = time.perf_counter()
    report(f"making the examples of {config.trees} trees")
    examples = crown_examples(config, progress=lambda done: report(f"{done} trees")) if examples is None else examples
    if not examples:
        raise DatrInputError("no training tree is cut by its frame: nothing to learn")
    pairs = spoiled_pairs(examples, config)
    out = Path(out)
    library = CrownLibrary.from_pairs(pairs)
    head: dict = {"command": command, "examples": len(examples), "pairs": len(pairs)}
    if config.weight_trees > 0:
        report(f"fitting the library's field weights on {config.weight_trees} held-out trees")
        fit = fit_field_weights(
            library, held_out_views(config), samples=config.weight_samples, sweeps=config.weight_sweeps
        )
        library = library.with_field_weights(fit.field_weights)
        head["weight_fit"] = fit.to_dict()
    head["library"] = library.save(out).name
    head["data_seconds"] = round(time.perf_counter() - start, 1)
    log = []
    if config.steps > 0:
        model, log = fit_diffusion(pairs, config, progress=report)
        save_crown_model(model, out, training=config.to_dict())
    else:
        write_json_atomic(out / "config.json", {"training": config.to_dict()})
    with atomic_path(out / "train_log.jsonl") as tmp:
        tmp.write_text("".join(json.dumps(record) + "\n" for record in [head, *log]))
    return out
