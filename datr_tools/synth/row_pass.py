"""A synthetic robot pass along one orchard row of N trees (``datr synth --row-pass``).

Layout of ``DIR/``::

    pass/pass.json                the pass (format, frame rate, frame times, world frame)
    pass/frames/rgb_XXXX.png      the frames in time order (row-pass format, docs/formats.md):
    pass/frames/depth_XXXX.png    uint16 depth, camera ``depth_scale`` metres per unit, 0 = invalid
    pass/frames/camera_XXXX.json  intrinsics and the camera-to-world pose (odometry; world z up)
    pass/frames/labels_XXXX.png   ground-truth labels (scene.LABELS; every row tree is 1)
    <tree_id>/tree.ply, skeleton.json, traits.json, manifest.json
                                  each row tree's ground truth in its own tree frame (as
                                  ``datr synth`` writes a tree), its position in the manifest
    row.json                      ``trees``: ``{tree_id, position_m}`` in row order, the trunk's
                                  distance along the row from the pass's first camera position
    config.json                   the configuration

The robot drives along +x at the capture configuration's speed and frame rate, the camera
abeam of the row as in a single-tree capture; every ``frame_stride``-th frame is written. The
pass starts ``margin_m`` before the first trunk and ends ``margin_m`` after the last, so that
the neighbour trees beyond both ends are seen only in part (the trees a pass cuts).
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from datr_tools import __version__
from datr_tools.config import Config, check_range
from datr_tools.errors import DatrInputError
from datr_tools.io.atomic import write_json_atomic
from datr_tools.synth.dataset import SynthConfig, render_capture, tree_seeds, write_view
from datr_tools.synth.generator import generate_tree
from datr_tools.synth.scene import LABELS, build_row_scene
from datr_tools.synth.streams import stream
from datr_tools.synth.views import capture_camera

PASS_FOLDER = "pass"
PASS_FORMAT = "datr row pass"
PASS_FORMAT_VERSION = 1


@dataclass(frozen=True)
class RowPassConfig(Config):
    """A synthetic row pass.

    Attributes
    ----------
    synth : SynthConfig
        Trees, orchard, camera and stereo model (``frames``, view sets and release form unused).
    margin_m : float
        The pass starts this far before the first trunk and ends this far after the last.
    frame_stride : int
        Every this many frames of the pass is written (2 at 15 fps and 2 mph: 11.9 cm apart).
    """

    synth: SynthConfig = field(default_factory=SynthConfig)
    margin_m: float = 0.25
    frame_stride: int = 2

    def __post_init__(self):
        check_range(self, "margin_m", low=0.0, high=5.0)
        check_range(self, "frame_stride", low=1)


def row_positions(n_trees: int, spacing_range_m: tuple[float, float], *, seed: int) -> list[float]:
    """Trunk positions along the row (metres, the first at 0), spaced as the scene configuration says."""
    rng = stream("row_positions", seed)
    return [0.0, *np.cumsum(rng.uniform(*spacing_range_m, n_trees - 1)).tolist()]


def pass_cameras(positions_m: list[float], config: RowPassConfig, *, seed: int):
    """The cameras of the pass in time order: the capture camera of ``seed`` moved along +x from
    ``margin_m`` before the first trunk to ``margin_m`` after the last, one written frame apart."""
    capture = capture_camera(config.synth.capture, seed=seed)
    step = config.synth.capture.frame_step_m * config.frame_stride
    start, end = positions_m[0] - config.margin_m, positions_m[-1] + config.margin_m
    cameras = []
    for k in range(int(np.floor((end - start) / step + 1e-9)) + 1):
        pose = capture.pose.copy()
        pose[0, 3] = start + k * step
        cameras.append(capture.with_pose(pose))
    return cameras


def write_row_pass(
    out_dir: str | Path, n_trees: int, seed: int, config: RowPassConfig = RowPassConfig(), *, progress=None
) -> Path:
    """Generate a row of ``n_trees`` trees of run ``seed`` and write its pass (see the module docstring).

    ``progress`` is called with a line per written frame. The folder appears complete or not at
    all (written under a hidden name, then renamed); an existing complete pass is refused.
    Returns ``out_dir``.
    """
    out_dir = Path(out_dir)
    if (out_dir / "row.json").exists():
        raise DatrInputError("holds a row pass already (row.json): choose another --out", out_dir)
    if n_trees < 1:
        raise DatrInputError(f"a row pass needs at least 1 tree, got {n_trees}")
    synth = config.synth
    trees = [
        (tree_id, generate_tree(tree_seed, synth.tree), tree_seed) for tree_id, tree_seed in tree_seeds(n_trees, seed)
    ]
    positions = row_positions(n_trees, synth.scene.tree_spacing_range_m, seed=seed)
    scene = build_row_scene([tree for _, tree, _ in trees], positions, synth.scene, seed=seed)
    cameras = pass_cameras(positions, config, seed=seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    partial = out_dir / f".{PASS_FOLDER}.partial"
    shutil.rmtree(partial, ignore_errors=True)
    frames = partial / "frames"
    frames.mkdir(parents=True)
    stereo_record = {}
    for index, view, stereo in render_capture(trees[0][1], scene, cameras, synth, seed=seed):
        stereo_record = {"sigma_d_px": stereo.sigma_d_px, "min_range_m": synth.stereo.min_range_m}
        write_view(frames, index, view, depth_m=stereo.depth_m, stereo=stereo_record)
        if progress is not None:
            progress(f"frame {index + 1} of {len(cameras)}")
    frame_period_s = config.frame_stride / synth.capture.fps
    write_json_atomic(
        partial / "pass.json",
        {
            "format": PASS_FORMAT,
            "version": PASS_FORMAT_VERSION,
            "frames": len(cameras),
            "frame_times_s": [round(k * frame_period_s, 6) for k in range(len(cameras))],
            "world": "metres, z up (camera poses are camera-to-world, OpenCV camera axes)",
            "source": f"datr synth --row-pass (datr_tools {__version__})",
        },
    )
    start_x = float(cameras[0].pose[0, 3])
    row = []
    for (tree_id, tree, tree_seed), trunk in zip(trees, scene.parts["row_trunks_xyz_m"], strict=True):
        folder = out_dir / tree_id
        tree_partial = out_dir / f".{tree_id}.partial"
        shutil.rmtree(tree_partial, ignore_errors=True)
        tree_partial.mkdir()
        trimesh.Trimesh(tree.mesh.vertices, tree.mesh.faces, process=False).export(tree_partial / "tree.ply")
        tree.skeleton.save(tree_partial / "skeleton.json")
        write_json_atomic(tree_partial / "traits.json", tree.traits.to_dict())
        position = float(trunk[0]) - start_x
        write_json_atomic(
            tree_partial / "manifest.json",
            {
                "tree_id": tree_id,
                "seed": int(tree_seed),
                "mode": tree.mode,
                "source": tree.source,
                "traits": tree.traits.summary(),
                "row_pass": PASS_FOLDER,
                "position_m": position,
                "trunk_base_world_m": [float(v) for v in trunk],
                "tree_frame": "world minus trunk_base_world_m (unturned)",
                "labels": LABELS,
                "datr_tools_version": __version__,
            },
        )
        shutil.rmtree(folder, ignore_errors=True)
        tree_partial.rename(folder)
        row.append({"tree_id": tree_id, "position_m": position})
    shutil.rmtree(out_dir / PASS_FOLDER, ignore_errors=True)
    partial.rename(out_dir / PASS_FOLDER)
    write_json_atomic(out_dir / "config.json", {"seed": seed, "n_trees": n_trees, **config.to_dict()})
    write_json_atomic(
        out_dir / "row.json",
        {
            "trees": row,
            "pass": PASS_FOLDER,
            "seed": seed,
            "position_m": "trunk distance along the row (x) from the pass's first camera position",
            "scene": {k: v for k, v in scene.parts.items() if k != "row_trunks_xyz_m"},
            "stereo": stereo_record,
        },
    )
    return out_dir


def small_row_pass(out_dir: str | Path, n_trees: int = 3, *, resolution_scale: float = 0.2, seed: int = 21) -> Path:
    """A small virtual row for notebooks, examples and tests: ``n_trees`` trees of run ``seed``
    filmed without shadows at ``resolution_scale`` of the sensor's resolution, every third frame
    written (:func:`write_row_pass`). Returns ``out_dir`` (``pass/`` and ``row.json`` inside)."""
    from datr_tools.synth.dataset import SynthConfig

    small = SynthConfig(shadows=False).with_values({"capture.resolution_scale": resolution_scale})
    return write_row_pass(out_dir, n_trees, seed, RowPassConfig(synth=small, frame_stride=3))
