"""Writing synthetic trees to disk (the ``datr synth`` layout) and reading their frames back.

Layout of one tree, ``DIR/<tree_id>/``::

    tree.ply            ground-truth tube mesh of the target tree (world = tree frame, metres)
    skeleton.json       TreeSkeleton.save
    traits.json         TreeTraits.to_dict (ground truth)
    manifest.json       tree_id, seed, split, mode, source seed tree, scene layout, frames, configs
    frames/rgb_XXXX.png       8-bit RGB
    frames/depth_XXXX.png     uint16 millimetres (camera depth_scale), 0 = invalid (ZED model)
    frames/labels_XXXX.png    uint8, scene.LABELS (1 = target tree)
    frames/camera_XXXX.json   Camera.to_dict + the stereo model's sigma_d in this image's pixels
    frames/cloud_XXXX.ply     ZED-style cloud of the valid depth: metres, camera frame, RGB
    views/<set>/...           optional training view sets (same four files per view, no cloud)

With ``release_form`` the capture view is also written in DATR's release form into
``DIR/release/<tree_id>/`` (:mod:`datr_tools.synth.release`: masked RGBA, ZED cloud in
millimetres), which ``datr run DIR/release/*`` reads like a real field frame.

Frame 0000 is the capture view (robot abeam of the tree); 0001.. are the trajectory along
the row. A tree folder appears only once complete (written under a hidden name, then renamed),
so an interrupted run keeps the finished trees and a rerun skips them.

Splits: ``train`` (trees of a run seed), ``val2`` (R2S-Val-2: 30 frozen trees made with the
current data engine: field realism) and ``val`` (R2S-Val: the first frozen 30 trees, made with
the first engine's configuration, :meth:`SynthConfig.v1`, so that older figures stay comparable).
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import trimesh

from datr_tools import __version__
from datr_tools.config import Config, check_range
from datr_tools.errors import DatrInputError
from datr_tools.io.atomic import atomic_path, write_json_atomic
from datr_tools.io.camera import Camera
from datr_tools.io.clouds import write_cloud
from datr_tools.io.json_files import read_json_object
from datr_tools.io.synth_layout import FRAMES_FOLDER, frame_file
from datr_tools.synth.generator import SyntheticTree, TreeConfig, generate_tree
from datr_tools.synth.release import RELEASE_FOLDER, ReleaseConfig, write_release_frame
from datr_tools.synth.render import RenderResult, render
from datr_tools.synth.scene import LABELS, OrchardScene, SceneConfig, build_orchard_scene, tree_only_scene
from datr_tools.synth.stereo import StereoConfig, simulate_stereo
from datr_tools.synth.streams import NUMBERINGS, stream
from datr_tools.synth.views import (
    ZERO123PP_AZIMUTHS_DEG,
    ZERO123PP_ELEVATIONS_DEG,
    CaptureConfig,
    capture_camera,
    fit_radius,
    object_camera,
    orbit_pose,
    trajectory_cameras,
)

ZED_CLOUD_COMMENT = "ZED-style cloud, camera frame (x right, y down, z forward)"

SPLITS = ("train", "val", "val2")
VIEW_SETS = ("zero123pp", "random")
# The frozen validation splits (30 trees each). Their tree seeds lie above every training seed
# (training seeds are 32-bit), so no training run can draw a validation tree.
VAL_TREES = 30
VAL_SEED_BASE = 2**32
VAL_SPLITS = {"val": ("r2s_val", VAL_SEED_BASE), "val2": ("r2s_val2", VAL_SEED_BASE + 1000)}


@dataclass(frozen=True)
class SynthConfig(Config):
    """Everything ``datr synth`` needs to write a tree (saved as ``config.json`` per run).

    Attributes
    ----------
    tree, scene, capture, stereo : the stage configurations
    frames : int
        Frames per tree: the capture view plus ``frames - 1`` trajectory frames.
    cloud_stride : int
        The ZED cloud keeps every n-th pixel in both directions (1: all valid pixels).
    view_sets : tuple of str
        Training view sets to render (``"zero123pp"``, ``"random"``).
    view_size_px : int
        Side of the square training views (Zero123++: 320).
    view_fov_deg : float
        Field of view of the training views.
    random_views : int
        Views in the ``"random"`` set (the paper's LRM set: 32).
    shadows : bool
        Cast sun shadows on clear days.
    release_form : bool
        Also write the capture view in DATR's release form (``DIR/release/<tree_id>/``).
    release : ReleaseConfig
        How the release form's mask is made.
    random_streams : {"named", "legacy"}
        Numbering of the random streams (:mod:`datr_tools.synth.streams`); the frozen splits
        ``val`` and ``val2`` always use ``"legacy"``, the numbering they were made with.
    """

    tree: TreeConfig = field(default_factory=TreeConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    capture: CaptureConfig = field(default_factory=CaptureConfig)
    stereo: StereoConfig = field(default_factory=StereoConfig)
    frames: int = 1
    cloud_stride: int = 1
    view_sets: tuple[str, ...] = ()
    view_size_px: int = 320
    view_fov_deg: float = 30.0
    random_views: int = 32
    shadows: bool = True
    release_form: bool = False
    release: ReleaseConfig = field(default_factory=ReleaseConfig)
    random_streams: str = "named"

    def __post_init__(self):
        if self.frames < 1:
            raise DatrInputError(f"frames must be at least 1 (the capture view), got {self.frames}")
        if self.cloud_stride < 1:
            raise DatrInputError(f"cloud stride must be at least 1, got {self.cloud_stride}")
        check_range(self, "random_views", low=1)
        if self.random_streams not in NUMBERINGS:
            raise DatrInputError(f"random_streams must be one of {', '.join(NUMBERINGS)}, got {self.random_streams!r}")
        check_range(self, "view_size_px", low=16)
        check_range(self, "view_fov_deg", low=0, high=180, low_open=True, high_open=True)
        unknown = [v for v in self.view_sets if v not in VIEW_SETS]
        if unknown:
            raise DatrInputError(f"unknown view set(s) {', '.join(unknown)}: choose from {', '.join(VIEW_SETS)}")

    def v1(self) -> SynthConfig:
        """This configuration with the first data engine's trees, camera and stereo model (the
        frozen split ``val``); resolution, frames and outputs are kept."""
        return replace(
            self,
            tree=TreeConfig.v1(mode=self.tree.mode),
            capture=CaptureConfig.v1(resolution_scale=self.capture.resolution_scale, portrait=self.capture.portrait),
            stereo=StereoConfig.v1(),
        )


def tree_seeds(n_trees: int, seed: int, *, split: str = "train") -> list[tuple[str, int]]:
    """(tree_id, tree seed) of the trees of a run.

    ``train``: tree i of run seed S has the 32-bit seed drawn by ``SeedSequence([S, i])`` and
    the id ``r2s_<S>_<i:04d>``. ``val``: the first frozen split, tree i (0-29) has seed
    ``2**32 + i`` and the id ``r2s_val_<i:02d>`` whatever the run seed; ``val2``: seed
    ``2**32 + 1000 + i``, id ``r2s_val2_<i:02d>``.
    """
    if split not in SPLITS:
        raise DatrInputError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
    if n_trees < 1:
        raise DatrInputError(f"number of trees must be at least 1, got {n_trees}")
    if split in VAL_SPLITS:
        if n_trees > VAL_TREES:
            raise DatrInputError(f"the validation split has {VAL_TREES} trees, asked for {n_trees}")
        prefix, base = VAL_SPLITS[split]
        return [(f"{prefix}_{i:02d}", base + i) for i in range(n_trees)]
    if seed < 0:
        raise DatrInputError(f"seed must be non-negative, got {seed}")
    return [
        (f"r2s_{seed}_{i:04d}", int(np.random.SeedSequence([seed, i]).generate_state(1)[0])) for i in range(n_trees)
    ]


def _write_png(path: Path, image: np.ndarray) -> None:
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), image):
            raise DatrInputError("could not write PNG", path)


def depth_to_png_units(depth_m: np.ndarray, camera: Camera) -> np.ndarray:
    """Metric depth -> uint16 depth units (``camera.depth_scale`` metres each), 0 = invalid or out of range."""
    units = np.round(np.nan_to_num(depth_m, nan=0.0, posinf=0.0) / camera.depth_scale)
    return np.where((units > 0) & (units <= 65535), units, 0).astype(np.uint16)


def write_view(
    folder: Path,
    index: int,
    view: RenderResult,
    *,
    depth_m: np.ndarray | None = None,
    stereo: dict | None = None,
    cloud_stride: int | None = None,
) -> None:
    """Write one view's ``rgb/depth/labels/camera_XXXX`` (and ``cloud_XXXX.ply`` when ``cloud_stride``).

    ``depth_m`` is the depth to store (the simulated ZED depth; the exact depth by default).
    """
    depth_m = view.depth_m if depth_m is None else depth_m
    _write_png(frame_file(folder, "rgb", index), view.rgb)
    _write_png(frame_file(folder, "depth", index), depth_to_png_units(depth_m, view.camera))
    _write_png(frame_file(folder, "labels", index), view.labels)
    camera_data = view.camera.to_dict()
    if stereo is not None:
        camera_data["stereo"] = stereo
    write_json_atomic(frame_file(folder, "camera", index), camera_data)
    if cloud_stride:
        sub = np.zeros(depth_m.shape, bool)
        sub[::cloud_stride, ::cloud_stride] = True
        points, pixels = view.camera.unproject(depth_m, sub)
        write_cloud(
            frame_file(folder, "cloud", index),
            points,
            colors=view.rgb[pixels[:, 0], pixels[:, 1]],
            single_precision=True,
            comments=(ZED_CLOUD_COMMENT,),
        )


def render_view_set(
    tree: SyntheticTree,
    kind: str,
    *,
    seed: int,
    size_px: int = 320,
    fov_deg: float = 30.0,
    n_random: int = 32,
    query_elevation_range_deg: tuple[float, float] = (0.0, 15.0),
    random_elevation_range_deg: tuple[float, float] = (-10.0, 45.0),
) -> list[RenderResult]:
    """Object-centric training views of the tree alone (white background, label 1 = tree, 0 = none).

    Parameters
    ----------
    tree : SyntheticTree
    kind : str
        ``"zero123pp"``: a query view from the robot's side (azimuth 0, a random elevation)
        then six targets at azimuths +30, 90, ..., 330 deg from it and elevations +20/-10
        alternating (Zero123++ v1.2). ``"random"``: ``n_random`` views at uniform azimuths
        and elevations (the LRM set).
    seed : int
        Seed of the view directions and the bark colour.
    size_px, fov_deg : square image size and field of view; the orbit radius frames the tree.

    Returns
    -------
    list of RenderResult
        Exact depth (no stereo model: training targets); cameras look at the tree's
        bounding-box centre.
    """
    if kind not in VIEW_SETS:
        raise DatrInputError(f"unknown view set {kind!r}: choose from {', '.join(VIEW_SETS)}")
    rng = stream("training_views", seed)
    lo, hi = tree.mesh.bounds
    centre = (lo + hi) / 2
    radius = fit_radius(float(np.linalg.norm(hi - lo) / 2), fov_deg)
    if kind == "zero123pp":
        query_azimuth = 0.0
        angles = [(query_azimuth, rng.uniform(*query_elevation_range_deg))]
        angles += [
            (query_azimuth + a, e) for a, e in zip(ZERO123PP_AZIMUTHS_DEG, ZERO123PP_ELEVATIONS_DEG, strict=True)
        ]
    else:
        angles = list(
            zip(rng.uniform(0, 360, n_random), rng.uniform(*random_elevation_range_deg, n_random), strict=True)
        )
    scene = tree_only_scene(tree, seed=seed)
    raycaster = scene.raycasting_scene()
    return [
        render(
            scene, object_camera(size_px, fov_deg, orbit_pose(centre, radius, az, el)), raycaster=raycaster, blur_px=0.0
        )
        for az, el in angles
    ]


def render_capture(tree: SyntheticTree, scene: OrchardScene, cameras: list[Camera], config: SynthConfig, *, seed: int):
    """Render the robot frames of a tree: yields (index, RenderResult, StereoDepth)."""
    raycaster = scene.raycasting_scene()
    for index, camera in enumerate(cameras):
        view = render(
            scene,
            camera,
            raycaster=raycaster,
            shadows=config.shadows,
            sensor_seed=seed,
            frame=index,
            random_streams=config.random_streams,
        )
        stereo = simulate_stereo(
            view.depth_m,
            camera,
            config.stereo,
            seed=seed,
            frame=index,
            random_streams=config.random_streams,
            labels=view.labels,
        )
        yield index, view, stereo


def robot_cameras(tree: SyntheticTree, config: SynthConfig, *, seed: int) -> list[Camera]:
    """The capture view then ``frames - 1`` trajectory views."""
    capture = capture_camera(config.capture, seed=seed)
    return [capture, *trajectory_cameras(capture, config.frames - 1, config.capture)]


def write_tree(
    out_dir: str | Path,
    tree_id: str,
    tree_seed: int,
    config: SynthConfig = SynthConfig(),
    *,
    split: str = "train",
    overwrite: bool = False,
    tree: SyntheticTree | None = None,
) -> Path:
    """Generate one tree, its orchard and frames, and write ``out_dir/<tree_id>/``.

    Returns the tree folder. An existing complete folder (with ``manifest.json``) is kept
    unless ``overwrite``. ``tree`` is the tree to film (one read from a skeleton file); by default
    ``generate_tree(tree_seed, config.tree)``. Its scene, cameras and stereo noise draw from
    ``tree_seed`` either way.
    """
    out_dir = Path(out_dir)
    final = out_dir / tree_id
    release = out_dir / RELEASE_FOLDER / tree_id
    complete = (final / "manifest.json").exists() and (not config.release_form or (release / "point").is_dir())
    if complete and not overwrite:
        return final
    partial = out_dir / f".{tree_id}.partial"
    shutil.rmtree(partial, ignore_errors=True)
    frames = partial / FRAMES_FOLDER
    frames.mkdir(parents=True)

    tree = generate_tree(tree_seed, config.tree) if tree is None else tree
    scene = build_orchard_scene(tree, config.scene, seed=tree_seed)
    cameras = robot_cameras(tree, config, seed=tree_seed)
    trimesh.Trimesh(tree.mesh.vertices, tree.mesh.faces, process=False).export(partial / "tree.ply")
    tree.skeleton.save(partial / "skeleton.json")
    write_json_atomic(partial / "traits.json", tree.traits.to_dict())
    stereo_record = {}
    for index, view, stereo in render_capture(tree, scene, cameras, config, seed=tree_seed):
        stereo_record = {
            "sigma_d_px": stereo.sigma_d_px,
            "sigma_z": "z**2 * sigma_d_px / (fx * baseline_m)",
            "min_range_m": config.stereo.min_range_m,
            "max_range_m": config.stereo.max_range_m,
        }
        write_view(frames, index, view, depth_m=stereo.depth_m, stereo=stereo_record, cloud_stride=config.cloud_stride)
        if index == 0 and config.release_form:
            release_partial = out_dir / RELEASE_FOLDER / f".{tree_id}.partial"
            shutil.rmtree(release_partial, ignore_errors=True)
            write_release_frame(
                release_partial,
                view.rgb,
                depth_to_png_units(stereo.depth_m, view.camera),
                view.labels,
                view.camera,
                seed=tree_seed,
                random_streams=config.random_streams,
                config=config.release,
            )
    view_files = {}
    for kind in config.view_sets:
        views = render_view_set(
            tree,
            kind,
            seed=tree_seed,
            size_px=config.view_size_px,
            fov_deg=config.view_fov_deg,
            n_random=config.random_views,
        )
        for index, view in enumerate(views):
            write_view(partial / "views" / kind, index, view)
        view_files[kind] = len(views)

    manifest = {
        "tree_id": tree_id,
        "seed": int(tree_seed),
        "split": split,
        "mode": tree.mode,
        "source": tree.source,
        "tree_features": tree.features(),
        "dropped_branches": tree.dropped_branches,
        "traits": tree.traits.summary(),
        "frames": len(cameras),
        "capture_view": "0000",
        "trajectory_step_m": config.capture.trajectory_step_m,
        "view_sets": view_files,
        "labels": LABELS,
        "scene": scene.parts,
        "stereo": stereo_record,
        "config": config.to_dict(),
        "datr_tools_version": __version__,
    }
    if config.release_form:
        # the release folder first: a tree folder with its manifest is a finished tree
        if release.exists():
            shutil.rmtree(release)
        release_partial.rename(release)
        manifest["release"] = str(Path(RELEASE_FOLDER) / tree_id)
    write_json_atomic(partial / "manifest.json", manifest)
    if final.exists():
        shutil.rmtree(final)
    partial.rename(final)
    return final


def synthesize(
    out_dir: str | Path,
    n_trees: int,
    seed: int,
    config: SynthConfig = SynthConfig(),
    *,
    split: str = "train",
    overwrite: bool = False,
    progress=None,
) -> list[Path]:
    """Write ``n_trees`` trees of a run (see :func:`tree_seeds`) and the run's ``config.json``."""
    trees = tree_seeds(n_trees, seed, split=split)
    if split == "val":
        config = config.v1()
    if split in VAL_SPLITS:
        config = replace(config, random_streams="legacy")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out_dir / "config.json", {"split": split, "seed": seed, "n_trees": n_trees, **config.to_dict()})
    written = []
    for tree_id, tree_seed in trees:
        written.append(write_tree(out_dir, tree_id, tree_seed, config, split=split, overwrite=overwrite))
        if progress is not None:
            progress(written[-1])
    return written


def skeleton_tree_seed(tree_id: str, seed: int) -> int:
    """The 32-bit tree seed of a tree read from a skeleton file: from the run seed and the tree's id."""
    import zlib

    return int(np.random.SeedSequence([seed, zlib.crc32(tree_id.encode("utf-8"))]).generate_state(1)[0])


def synthesize_from_skeletons(
    out_dir: str | Path,
    paths: list[str | Path],
    seed: int,
    config: SynthConfig = SynthConfig(),
    *,
    overwrite: bool = False,
    progress=None,
) -> list[Path]:
    """Film given tree skeletons (AppleQSM JSON, :func:`~datr_tools.synth.generator.tree_from_skeleton`)
    like generated trees: ``out_dir/<file stem>/`` in the layout of :func:`write_tree`, the
    truth from each skeleton, and the run's ``config.json``.

    Raises
    ------
    DatrInputError
        When a file is not a skeleton, or two files have the same stem (the tree id).
    """
    from datr_tools.synth.generator import tree_from_skeleton

    files = [Path(p) for p in paths]
    stems = [p.stem for p in files]
    repeated = sorted({stem for stem in stems if stems.count(stem) > 1})
    if repeated:
        raise DatrInputError(f"two skeleton files would be tree {repeated[0]!r}: give files with different names")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(
        out_dir / "config.json", {"from_skeletons": [str(p) for p in files], "seed": seed, **config.to_dict()}
    )
    written = []
    for path in files:
        tree_seed = skeleton_tree_seed(path.stem, seed)
        tree = tree_from_skeleton(path, config.tree, seed=tree_seed)
        written.append(
            write_tree(out_dir, path.stem, tree_seed, config, split="skeleton", overwrite=overwrite, tree=tree)
        )
        if progress is not None:
            progress(written[-1])
    return written


@dataclass(frozen=True)
class SynthFrame:
    """One written frame read back (metres, labels, camera)."""

    rgb: np.ndarray
    depth_m: np.ndarray
    labels: np.ndarray
    camera: Camera


def read_frame(folder: str | Path, index: int = 0) -> SynthFrame:
    """Read ``rgb/depth/labels/camera_XXXX`` from a ``frames/`` (or ``views/<set>/``) folder.

    Examples
    --------
    A bundled tree's capture view (0.4 x the ZED X Mini's resolution, portrait), its target
    tree's pixels and their depth (m), and the trajectory frame 11.9 cm back along the row:

    >>> import numpy as np
    >>> from datr_tools.sample_data import sample_path
    >>> frames = sample_path("synth", "r2s_4_0000", "frames")
    >>> frame = read_frame(frames, 0)
    >>> frame.rgb.shape, frame.depth_m.dtype, frame.camera.shape
    ((768, 480, 3), dtype('float32'), (768, 480))
    >>> tree = frame.labels == LABELS["target_tree"]
    >>> seen = tree & (frame.depth_m > 0)  # the stereo depth misses most thin branches
    >>> int(tree.sum()), int(seen.sum()), round(float(np.median(frame.depth_m[seen])), 2)
    (29999, 17733, 1.45)
    >>> np.round(read_frame(frames, 1).camera.pose[:3, 3] - frame.camera.pose[:3, 3], 3)
    array([-0.119,  0.   ,  0.   ])
    """
    folder = Path(folder)
    camera = Camera.load(frame_file(folder, "camera", index))
    images = {}
    for key, flag in (("rgb", cv2.IMREAD_COLOR), ("depth", cv2.IMREAD_UNCHANGED), ("labels", cv2.IMREAD_UNCHANGED)):
        path = frame_file(folder, key, index)
        image = cv2.imread(str(path), flag)
        if image is None:
            raise DatrInputError("frame image missing or unreadable", path)
        if image.shape[:2] != camera.shape:
            raise DatrInputError(f"image is {image.shape[:2]}, its camera says {camera.shape}", path)
        images[key] = image
    return SynthFrame(
        rgb=cv2.cvtColor(images["rgb"], cv2.COLOR_BGR2RGB),
        depth_m=images["depth"].astype(np.float32) * np.float32(camera.depth_scale),
        labels=images["labels"],
        camera=camera,
    )


def read_manifest(tree_dir: str | Path) -> dict:
    """A tree folder's ``manifest.json``.

    Examples
    --------
    >>> from datr_tools.sample_data import sample_path
    >>> manifest = read_manifest(sample_path("synth", "r2s_4_0000"))
    >>> manifest["tree_id"], manifest["mode"], manifest["frames"], manifest["scene"]["sky"]
    ('r2s_4_0000', 'real2sim', 2, 'overcast')
    >>> {name: round(value, 2) for name, value in manifest["traits"].items() if name != "method"}
    {'trunk_diameter_cm': 4.73, 'branch_count': 32, 'tree_height_m': 2.87, 'mean_branch_length_cm': 58.5,
     'mean_branch_diameter_mm': 17.95, 'mean_crotch_angle_deg': 78.2}
    >>> read_manifest(sample_path("synth"))
    Traceback (most recent call last):
    ...
    datr_tools.errors.DatrInputError: ...synth...: not a complete datr synth tree folder (no manifest.json)
    """
    return read_json_object(
        Path(tree_dir) / "manifest.json",
        what="manifest",
        missing="not a complete datr synth tree folder (no manifest.json)",
    )
