"""The notebooks' front door: open frames, mask, check, reconstruct, measure, write a spreadsheet, show.

Every function here calls the library's own stages (:mod:`datr_tools.recon.capture`,
:mod:`datr_tools.mask.pipeline`, :mod:`datr_tools.pipeline`, :mod:`datr_tools.viz`, ...); none
computes anything of its own, so a notebook cell stays a few short lines and gives what
``datr run`` gives. Import it as ``import datr_tools.workshop as dt``::

    frames = dt.open_frames("~/orchard/2026-02-03")   # a capture, or a folder of capture folders
    tree = frames.open(0)                              # its first tree
    dt.show(dt.mask(tree))                             # the masking steps
    dt.spreadsheet(frames)                             # every tree into one spreadsheet

Settings tuned in a checker travel to the batch through :func:`save_settings` (a
``settings.json`` in the notebooks' outputs folder), which :func:`settings` reads back.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from datr_tools.errors import DatrInputError
from datr_tools.mask.pipeline import MaskConfig, MaskedCapture, mask_capture
from datr_tools.pipeline import (
    PipelineConfig,
    TreeResult,
    capture_view,
    measure_tree,
    reconstruct_tree,
    run_trees,
)
from datr_tools.recon.capture import TreeCapture, capture_sources, open_tree_captures
from datr_tools.sample_data import sample_path
from datr_tools.viz.common import describe_views, file_link, outputs_dir, show_plotter

__all__ = ["describe_views", "file_link", "outputs_dir", "show_plotter"]  # re-exported for the notebooks

#: The one virtual tree of the workshop's story (notebooks 00–04) and the real field frame.
STORY_TREE = "r2s_4_0000"
FIELD_TREE = "field_tree"
SETTINGS_FILE = "settings.json"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def sample(*parts: str) -> Path:
    """A path in the checkout's sample data: ``sample("field_tree")``, ``sample("synth", STORY_TREE)``.

    Examples
    --------
    The real field frame's photo, and the story tree's true traits:

    >>> sample("field_tree", "color", "frame_00001.png").name
    'frame_00001.png'
    >>> sample("synth", STORY_TREE, "traits.json").relative_to(sample()).as_posix()
    'synth/r2s_4_0000/traits.json'
    """
    return sample_path(*parts)


def story_tree() -> Path:
    """The virtual tree the notebooks follow (``sample_data/synth/r2s_4_0000``).

    Examples
    --------
    Its folder: the true tree (surface, skeleton, traits) and the two frames the camera took:

    >>> tree = story_tree()
    >>> tree.name, sorted(path.name for path in tree.iterdir())
    ('r2s_4_0000', ['frames', 'manifest.json', 'skeleton.json', 'traits.json', 'tree.ply'])
    >>> sorted(path.name for path in (tree / "frames").glob("rgb_*.png"))
    ['rgb_0000.png', 'rgb_0001.png']
    """
    return sample_path("synth", STORY_TREE)


def _resolve(path: str | Path | None) -> Path:
    if path is None or str(path).strip() in ("", "sample", "field_tree"):
        return sample_path(FIELD_TREE)
    return Path(str(path).strip()).expanduser()


@dataclass(frozen=True)
class Frames:
    """What :func:`open_frames` found in a folder.

    Attributes
    ----------
    path : Path
        The folder (or frame) asked for, ``~`` expanded.
    captures : tuple of Path
        The captures that can be used, each a path :func:`datr_tools.pipeline.run_trees` accepts
        (a ``datr synth`` tree folder, a DATR frame folder ``color/`` + ``point/``, an RGB frame).
    tree_ids : tuple of str
        The trees in them, in order (a DATR folder of several colour frames holds several).
    skipped : tuple of (Path, str)
        What was there but cannot be used, and why.
    """

    path: Path
    captures: tuple[Path, ...]
    tree_ids: tuple[str, ...]
    skipped: tuple[tuple[Path, str], ...] = ()
    _index: tuple[tuple[str, Path], ...] = field(default=(), repr=False)

    def __len__(self) -> int:
        return len(self.tree_ids)

    def report(self) -> str:
        """Plain words: how many trees, in which captures, and what could not be used."""
        lines = [f"{self.path}: {len(self.tree_ids)} tree(s) in {len(self.captures)} capture(s)"]
        lines += [f"  - {tree_id}" for tree_id in self.tree_ids]
        if self.skipped:
            lines.append(f"not used ({len(self.skipped)}):")
            lines += [f"  - {path.name}: {why}" for path, why in self.skipped]
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.report()

    def _repr_pretty_(self, printer, cycle) -> None:  # IPython's display of the object
        printer.text(self.report())

    def open(self, tree: int | str = 0) -> TreeCapture:
        """One tree, read (:func:`datr_tools.recon.open_tree_captures`): by position or id."""
        if not self.tree_ids:
            raise DatrInputError("no tree found here", self.path)
        if isinstance(tree, str):
            if tree not in self.tree_ids:
                raise DatrInputError(f"no tree {tree!r}; the trees are {', '.join(self.tree_ids)}", self.path)
            tree = self.tree_ids.index(tree)
        tree_id, capture = self._index[tree]
        return next(t for t in open_tree_captures(capture) if t.tree_id == tree_id)


def _why(error: DatrInputError) -> str:
    return str(error).removeprefix(f"{error.path}: ")


def _trees_in(path: Path) -> list[str]:
    return [tree_id for tree_id, *_ in capture_sources(path)]


def open_frames(path: str | Path | None = None, *, quiet: bool = False) -> Frames:
    """Find the trees in ``path`` and say what was found and what could not be used.

    ``path`` is a capture (a ``datr synth`` tree folder, a DATR frame folder
    ``<tree>/color/*.png`` + ``<tree>/point/*.ply``, one RGB frame) or a folder of such captures
    (DATR's release layout, a ``datr synth`` output folder); ``~`` is expanded. None (or
    ``"sample"``) is the real field frame of the sample data. Nothing is read but the file
    names; :meth:`Frames.open` reads a tree.

    Raises
    ------
    DatrInputError
        When ``path`` does not exist, or holds no capture at all (the message lists why each
        entry was refused).

    Examples
    --------
    >>> frames = open_frames(sample("synth"), quiet=True)
    >>> frames.tree_ids
    ('r2s_4_0000', 'r2s_4_0001', 'r2s_4_0002')
    >>> [(path.name, why) for path, why in frames.skipped][0]
    ('README.md', 'not a frame (a file that is not an image)')
    """
    path = _resolve(path)
    if not path.exists():
        raise DatrInputError("not found (check the spelling; '~' is your home folder)", path)
    captures: list[Path] = []
    index: list[tuple[str, Path]] = []
    skipped: list[tuple[Path, str]] = []
    try:
        for tree_id in _trees_in(path):
            index.append((tree_id, path))
        captures.append(path)
    except DatrInputError as refused:
        if not path.is_dir():
            raise
        for entry in sorted(path.iterdir()):
            if entry.name.startswith((".", "_")):
                continue
            if entry.is_file() and entry.suffix.lower() not in IMAGE_SUFFIXES:
                skipped.append((entry, "not a frame (a file that is not an image)"))
                continue
            try:
                trees = _trees_in(entry)
            except DatrInputError as error:
                skipped.append((entry, _why(error)))
                continue
            captures.append(entry)
            index += [(tree_id, entry) for tree_id in trees]
        if not captures:
            reasons = "; ".join(f"{p.name}: {why}" for p, why in skipped) or "the folder is empty"
            raise DatrInputError(f"{_why(refused)}; nor a folder of captures ({reasons})", path) from None
    frames = Frames(path, tuple(captures), tuple(t for t, _ in index), tuple(skipped), tuple(index))
    if not quiet:
        print(frames.report())
    return frames


def _tree(tree: TreeCapture | Frames | str | Path | None) -> TreeCapture:
    if isinstance(tree, TreeCapture):
        return tree
    return (tree if isinstance(tree, Frames) else open_frames(tree, quiet=True)).open(0)


# --- settings: tuned in a checker, carried into the batch -------------------------------------


def _outputs(name: str = "") -> Path:
    return outputs_dir(name)


def save_settings(tuned: Any, path: str | Path | None = None) -> Path:
    """Keep the settings of a checker (:class:`~datr_tools.viz.mask_checker.MaskChecker` or
    :class:`~datr_tools.viz.skeleton_checker.SkeletonChecker`) or a ``MaskConfig`` /
    ``ExtractionConfig`` for the batch: merged into ``settings.json`` (default: the notebooks'
    outputs folder), which :func:`settings` reads.

    Examples
    --------
    A tuned ground threshold kept in a temporary ``settings.json``, and the batch's settings read back:

    >>> import json
    >>> import tempfile
    >>> from pathlib import Path
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = save_settings(MaskConfig().with_values({"ground.min_height_m": 0.05}), Path(folder) / "settings.json")
    ...     print(list(json.loads(path.read_text())), settings(path).mask.ground.min_height_m)
    mask settings saved to .../settings.json
    ['mask'] 0.05
    """
    from datr_tools.traits import ExtractionConfig

    config = getattr(tuned, "config", tuned)
    if isinstance(config, MaskConfig):
        key = "mask"
    elif isinstance(config, ExtractionConfig):
        key = "traits"
    else:
        raise DatrInputError(f"cannot save settings of a {type(tuned).__name__}")
    path = Path(path).expanduser() if path is not None else _outputs() / SETTINGS_FILE
    saved = json.loads(path.read_text()) if path.exists() else {}
    saved[key] = config.to_dict()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(saved, indent=2, default=str))
    print(f"{key} settings saved to {path}")
    return path


def settings(path: str | Path | None = None, *, method: str | None = None) -> PipelineConfig:
    """The pipeline's configuration with what :func:`save_settings` kept (defaults where nothing
    was saved); ``method`` chooses the reconstruction method. Saved trait settings keep the
    pipeline's cloud preparation (the tree frame is z up, its origin at the trunk's foot)."""
    path = Path(path).expanduser() if path is not None else _outputs() / SETTINGS_FILE
    saved = json.loads(path.read_text()) if path.exists() else {}
    config = PipelineConfig()
    if "mask" in saved:
        config = PipelineConfig(method=config.method, mask=MaskConfig.from_dict(saved["mask"], source=path))
    if "traits" in saved:
        from datr_tools.traits import ExtractionConfig

        traits = ExtractionConfig.from_dict(saved["traits"], source=path)
        # the batch measures in the tree frame (z up, origin at the trunk's foot): its preparation stays
        traits = replace(traits, preprocess=config.traits.preprocess)
        config = PipelineConfig(method=config.method, mask=config.mask, traits=traits)
    if method is not None:
        config = PipelineConfig(method=method, mask=config.mask, scale=config.scale, traits=config.traits)
    return config


# --- the stages -------------------------------------------------------------------------------


def mask(tree: TreeCapture | Frames | str | Path | None, config: MaskConfig | None = None) -> MaskedCapture:
    """Mask a tree's capture view (:func:`datr_tools.mask.pipeline.mask_capture`, every step kept).

    Examples
    --------
    >>> masked = mask(story_tree())
    >>> [step.name for step in masked.stages]
    ['distance', 'sky', 'ground', 'target', 'segment', 'ownership']
    >>> round(float(mask_scores(masked, truth_mask(story_tree()))["iou"].iloc[-1]), 2)
    0.79
    """
    return mask_capture(_tree(tree).view, config or MaskConfig(), debug=True)


def truth_mask(tree: TreeCapture | Frames | str | Path | None) -> np.ndarray | None:
    """The true tree pixels of a virtual tree's capture view (``frames/labels_0000.png``); None
    for a field frame.

    Examples
    --------
    The story tree covers 29,999 of its photo's 480 x 768 pixels; the field frame has no truth:

    >>> truth = truth_mask(story_tree())
    >>> truth.shape, int(truth.sum())
    ((768, 480), 29999)
    >>> truth_mask(sample("field_tree")) is None
    True
    """
    from datr_tools.evaluate.masks import read_tree_labels

    source = _tree(tree).source
    labels = None if source is None else Path(source) / "frames" / "labels_0000.png"
    return read_tree_labels(labels) if labels is not None and labels.exists() else None


def mask_scores(masked: MaskedCapture, truth: np.ndarray) -> pd.DataFrame:
    """Tree pixels, IoU, precision, recall and thin recall after every masking step
    (:func:`datr_tools.evaluate.masks.score_mask`).

    Examples
    --------
    The story tree masked with the default settings: each rule-based step drops background,
    the segmenter then keeps the tree (thousands of pixels: the rendered sky's edge moves a few
    hundred pixels between machines):

    >>> scores = mask_scores(mask(story_tree()), truth_mask(story_tree()))
    >>> list(scores.columns)
    ['tree pixels', 'iou', 'precision', 'recall', 'thin_recall']
    >>> (scores["tree pixels"] / 1000).round().astype(int).to_dict()
    {'input': 369, 'distance': 277, 'sky': 154, 'ground': 81, 'target': 81, 'segment': ...}
    >>> float(scores.loc["ground", "iou"]), round(float(scores.loc["segment", "iou"]), 1)
    (0.355, 0.7)
    """
    from datr_tools.evaluate.masks import score_mask, thin_structure_mask

    thin = thin_structure_mask(truth)
    keep = ("iou", "precision", "recall", "thin_recall")
    rows = {}
    for name, kept in masked.stage_masks.items():
        score = vars(score_mask(kept, truth, thin=thin))
        rows[name] = {"tree pixels": int(kept.sum()), **{k: round(score[k], 3) for k in keep}}
    return pd.DataFrame(rows).T


def mask_decisions(masked: MaskedCapture) -> pd.DataFrame:
    """What each masking step decided (its ``info``: what ``datr mask`` writes to ``mask.json``).

    Examples
    --------
    The field frame: DATR's own mask is kept, so no ground is looked for, and the cleanup
    replaces the segmenter:

    >>> decisions = mask_decisions(mask(sample("field_tree")))
    >>> list(decisions.index)
    ['distance', 'sky', 'ground', 'target', 'cleanup']
    >>> decisions.loc["ground", "skipped"]
    "prior mask (DATR's own masking): stage skipped"
    >>> decisions.loc["distance", "threshold_source"], round(decisions.loc["distance", "max_depth_m"], 2)
    ('central tree depth + margin', 2.21)
    """
    plain = lambda info: pd.Series({k: v for k, v in info.items() if not isinstance(v, (list, dict))})
    return pd.DataFrame({stage.name: plain(stage.info) for stage in masked.stages}).T.fillna("")


def mask_checker(tree: TreeCapture | Frames | str | Path | None, *, config: MaskConfig | None = None, **options):
    """The interactive mask checker (:class:`datr_tools.viz.mask_checker.MaskChecker`) on a
    tree's capture view, with its truth when the tree is virtual; ``.widget()`` shows it.

    ``config`` defaults to the mask settings :func:`save_settings` kept.

    Examples
    --------
    Notebook 01's exercise on the story tree (the shipped settings): taking the bottom 20 cm
    as ground costs the ground step the trunk's foot (its recall drops), and the segmenter puts
    it back (the final recall holds):

    >>> checker = mask_checker(story_tree(), config=MaskConfig(), window_size=(300, 400))
    >>> checker.stages
    ('distance', 'sky', 'ground', 'target', 'segment', 'ownership')
    >>> recalls = lambda: [round(checker.scores(step)["recall"], 2) for step in ("ground", "segment")]
    >>> before = recalls()
    >>> _ = checker.update("ground.min_height_m", 0.20)
    >>> before, recalls()
    ([0.97, 0.93], [0.94, 0.93])
    """
    from datr_tools.viz.mask_checker import MaskChecker

    tree = _tree(tree)
    config = config or settings().mask
    return MaskChecker(tree.view, config=config, truth=truth_mask(tree), **options)


def reconstruct(
    tree: TreeCapture | Frames | str | Path | None,
    method: str = "mm-recon",
    *,
    samples: int | None = None,
    config: PipelineConfig | None = None,
    masked: MaskedCapture | None = None,
) -> TreeResult:
    """Mask, reconstruct and (for a method that is not metric) scale one tree
    (:func:`datr_tools.pipeline.reconstruct_tree`, intermediate arrays kept); ``samples``: how
    many times MM-Recon is asked (their spread is its uncertainty); ``masked``: the tree's
    capture view masked already (:func:`saved_mask`), used instead of masking it again.
    ``config`` defaults to the settings :func:`save_settings` kept.

    Examples
    --------
    The field frame with the camera's own points (``zed-single``: metric, nothing to scale) and
    the shipped settings:

    >>> result = reconstruct(sample("field_tree"), "zed-single", config=PipelineConfig(method="zed-single"))
    >>> str(result.status), result.reconstruction.method, result.scale_source, result.scale_factor
    ('ok', 'zed-single', 'metric sensor', 1.0)
    >>> result.points_tree_m.shape
    (110710, 3)
    """
    config = config or settings(method=method)
    recon = config.recon if config.method == method else None
    if samples is not None:
        from datr_tools.recon.mmrecon_backend import MMReconMethodConfig

        recon = MMReconMethodConfig(samples=samples)
    config = PipelineConfig(method=method, recon=recon, mask=config.mask, scale=config.scale, traits=config.traits)
    return reconstruct_tree(_tree(tree), config, debug=True, masked=masked)


def measure(
    tree: TreeResult | TreeCapture | Frames | str | Path | None, *, config: PipelineConfig | None = None
) -> TreeResult:
    """The traits of a reconstructed tree (:func:`datr_tools.pipeline.measure_tree`); a capture
    is reconstructed first with MM-Recon."""
    config = config or settings()
    if not isinstance(tree, TreeResult):
        tree = reconstruct(tree, config.method, config=config)
    return measure_tree(tree, config, debug=True)


def traits_table(*results: TreeResult, names: tuple[str, ...] = ()) -> pd.DataFrame:
    """The main traits and status of measured trees, one column each."""
    columns = {}
    for i, result in enumerate(results):
        row: dict[str, Any] = {"status": str(result.status)}
        if result.extraction is not None:
            row.update(result.extraction.traits.summary())
        columns[names[i] if i < len(names) else result.tree_id] = row
    return pd.DataFrame(columns)


def skeleton_checker(tree: TreeResult | np.ndarray, *, view=None, config=None, **options):
    """The interactive skeleton checker (:class:`datr_tools.viz.skeleton_checker.SkeletonChecker`)
    on a reconstructed tree (tree frame, its capture view) or on a cloud (``view``: its camera's
    view, :class:`~datr_tools.traits.view.CameraView`); ``.widget()`` shows it.

    Examples
    --------
    Notebook 04's exercise on the field frame: counting only the primary branches of 20 cm or
    more leaves 15 of 22:

    >>> cloud, view = release_cloud(sample("field_tree"))
    >>> checker = skeleton_checker(cloud.points_m, view=view, window_size=(300, 400))
    >>> before = checker.result.traits.branch_count
    >>> before, checker.update("traits.min_branch_length_cm", 20).traits.branch_count
    (22, 15)
    """
    from datr_tools.traits import ExtractionConfig
    from datr_tools.viz.skeleton_checker import SkeletonChecker

    if isinstance(tree, TreeResult):
        config = config or settings().traits
        return SkeletonChecker(tree.points_tree_m, view=capture_view(tree.masked), config=config, **options)
    return SkeletonChecker(tree, view=view, config=config or ExtractionConfig(), **options)


def spreadsheet(
    frames: Frames | str | Path | None = None,
    out: str | Path = "my_trees",
    *,
    config: PipelineConfig | None = None,
    method: str | None = None,
) -> pd.DataFrame:
    """Every tree of ``frames`` through the whole chain into one spreadsheet
    (:func:`datr_tools.pipeline.run_trees`), with the settings saved by :func:`save_settings`.

    ``out`` is a folder name in the notebooks' outputs folder (or a path). Returns the
    spreadsheet's ``trees`` sheet: one row per tree, its status first.

    Examples
    --------
    The three bundled virtual trees in DATR's release form, with the camera's points
    (``zed-single``) and the shipped settings, into a temporary folder:

    >>> import tempfile
    >>> frames = open_frames(sample("synth", "release"), quiet=True)
    >>> with tempfile.TemporaryDirectory() as out:
    ...     trees = spreadsheet(frames, out, config=PipelineConfig(method="zed-single"))
    spreadsheet: .../traits.xlsx
    >>> list(trees["tree_id"]), [status.split(":")[0] for status in trees["status"]]
    (['r2s_4_0000', 'r2s_4_0001', 'r2s_4_0002'], ['warn', 'warn', 'warn'])
    >>> trees["trunk_diameter_cm"].round(1).tolist(), trees["branch_count_seen"].tolist()
    ([4.5, 3.3, 3.4], [22, 22, 7])
    """
    from datr_tools.export import read_trait_tables

    frames = frames if isinstance(frames, Frames) else open_frames(frames)
    config = config or settings(method=method)
    folder = Path(out).expanduser() if Path(out).is_absolute() or str(out).startswith("~") else _outputs(str(out))
    run_trees(list(frames.captures), folder, config)
    print(f"spreadsheet: {folder / 'traits.xlsx'}")
    trees = read_trait_tables(folder / "traits.xlsx")["trees"]
    kept = [tree for tree in trees["tree_id"] if tree in frames.tree_ids]
    return trees.set_index("tree_id").loc[kept].reset_index()


def show(thing: Any, **options):
    """Draw what a stage returned: a masked capture (its steps), a tree result (its one-page
    summary), a checker (its widget); a measured tree or a pyvista plotter go to :func:`show_3d`.

    Examples
    --------
    The story tree's photo in DATR's release form, masked (each step: kept green, removed
    magenta), then measured (its one-page summary):

    >>> import matplotlib.pyplot as plt
    >>> tree = open_frames(sample("synth", "release", STORY_TREE), quiet=True).open(0)
    >>> figure = show(mask(tree))
    >>> [text.get_text() for text in figure.legends[0].get_texts()]
    ['kept after this stage', 'removed by this stage', 'removed earlier']
    >>> plt.close(figure)
    >>> config = PipelineConfig(method="zed-single")
    >>> figure = show(measure(reconstruct(tree, "zed-single", config=config), config=config))
    >>> figure.get_suptitle(), len(figure.axes)
    ('r2s_4_0000', 5)
    >>> plt.close(figure)
    """
    if hasattr(thing, "widget"):
        return thing.widget(**options)
    if isinstance(thing, MaskedCapture):
        from datr_tools.viz.mask_checker import stages_figure

        return stages_figure(thing, **options)
    if isinstance(thing, TreeResult) and not options.pop("in_3d", False):
        from datr_tools.export.figures import tree_sheet_figure

        return tree_sheet_figure(thing, **options)
    return show_3d(thing, **options)


def show_3d(thing: Any, **options):
    """A 3D view: a measured tree (:class:`~datr_tools.traits.extract.ExtractionResult`, or a tree
    result's) as its skeleton over its points, or a pyvista plotter; live where trame runs.

    Examples
    --------
    The story tree as the camera saw it, measured: outside Jupyter (or off screen) a picture:

    >>> points, view = seen_by_the_camera(story_tree())
    >>> picture = show_3d(measure_cloud(points, view=view), window_size=(300, 400))
    >>> type(picture).__name__, picture.size
    ('Image', (300, 400))
    """
    from datr_tools.traits.extract import ExtractionResult

    if isinstance(thing, TreeResult) and thing.extraction is not None:
        thing = thing.extraction
    if isinstance(thing, ExtractionResult):
        from datr_tools.viz.skeleton_checker import skeleton_plotter

        return show_plotter(skeleton_plotter(thing, **options))
    return show_plotter(thing)


# --- notebook helpers: one call for what a cell shows ------------------------------------------


@dataclass(frozen=True)
class VirtualPhoto:
    """A photo taken by hand of a virtual tree (:func:`virtual_photo`)."""

    scene: Any
    camera: Any
    view: Any
    zed: Any

    def report(self) -> str:
        from datr_tools.synth.scene import LABELS

        tree = np.mean(self.view.labels == LABELS["target_tree"])
        return (
            f"{self.camera.width} x {self.camera.height} pixels; the tree covers {tree:.1%} of the photo;\n"
            f"{np.mean(self.zed.depth_m == 0):.1%} of pixels have no depth, {self.zed.fattened.mean():.1%} "
            f"have depth smeared from an edge, {self.zed.spurious.mean():.1%} have false depth in the sky"
        )

    def figure(self):
        from datr_tools.viz.synth import frame_figure

        return frame_figure(self.view.rgb, self.zed.depth_m, self.view.labels)


def virtual_photo(tree, *, seed: int = 2024, resolution_scale: float = 0.25, sky: str = "clear") -> VirtualPhoto:
    """Build the orchard around a virtual tree, place the camera, render the photo and simulate the
    stereo camera's depth (:mod:`datr_tools.synth`), at ``resolution_scale`` of the ZED X Mini.

    Examples
    --------
    Notebook 00's tree (seed 2024) photographed at a tenth of the ZED X Mini's resolution:

    >>> import matplotlib.pyplot as plt
    >>> from datr_tools.synth.generator import TreeConfig, generate_tree
    >>> photo = virtual_photo(generate_tree(2024, TreeConfig(mode="real2sim")), resolution_scale=0.1)
    >>> print(photo.report())
    120 x 192 pixels; the tree covers 5.3% of the photo;
    29.0% of pixels have no depth, 10.2% have depth smeared from an edge, 1.3% have false depth in the sky
    >>> figure = photo.figure()
    >>> [axis.get_title() for axis in figure.axes[:3]]
    ['RGB', 'ZED depth (black: invalid)', 'labels']
    >>> plt.close(figure)
    """
    from datr_tools.synth.render import render
    from datr_tools.synth.scene import SceneConfig, build_orchard_scene
    from datr_tools.synth.stereo import simulate_stereo
    from datr_tools.synth.views import CaptureConfig, capture_camera

    scene = build_orchard_scene(tree, SceneConfig(sky=sky), seed=seed)
    camera = capture_camera(CaptureConfig(resolution_scale=resolution_scale), seed=seed)
    view = render(scene, camera)
    return VirtualPhoto(scene, camera, view, simulate_stereo(view.depth_m, camera, seed=seed))


def model_inputs_figure(tree: TreeCapture, masked: MaskedCapture):
    """What MM-Recon is given (:func:`datr_tools.recon.mmrecon.inputs.prepare_inputs`): the masked
    photo, the colourised depth and the anchors' pixels.

    Examples
    --------
    The story tree's photo in DATR's release form (its own mask, kept):

    >>> import matplotlib.pyplot as plt
    >>> tree = open_frames(sample("synth", "release", STORY_TREE), quiet=True).open(0)
    >>> figure = model_inputs_figure(tree, mask(tree))
    >>> [axis.get_title() for axis in figure.axes[:3]]
    ['masked RGB (crop)', 'colourised depth (crop)', '7493 anchors (partial cloud)']
    >>> plt.close(figure)
    """
    from datr_tools.recon.mmrecon.checkpoint import load_model
    from datr_tools.recon.mmrecon.figures import input_panels
    from datr_tools.recon.mmrecon.inputs import prepare_inputs
    from datr_tools.recon.mmrecon_backend import shipped_checkpoint

    model = load_model(shipped_checkpoint("mm-recon"))
    view = tree.view
    inputs = prepare_inputs(
        view.rgb, masked.mask, view.camera, masked.points_camera_m, model.config, depth_m=view.depth_m
    )
    return input_panels(inputs, title=tree.tree_id)


def _to_world(result: TreeResult, points_tree_m: np.ndarray) -> np.ndarray:
    from datr_tools.io.camera import transform_points

    tree_to_world = np.asarray(result.masked.camera.pose) @ np.linalg.inv(np.asarray(result.camera_to_tree))
    return transform_points(tree_to_world, points_tree_m)


@dataclass(frozen=True)
class Comparison:
    """Several methods on one virtual tree beside its true surface (:func:`compare_methods`).

    ``results``: each method's :class:`~datr_tools.pipeline.TreeResult`; ``truth_tree_m``: points
    of the true surface in the tree frame; ``scores``: one row per method
    (:func:`datr_tools.evaluate.metrics.geometry_scores`, world frame).
    """

    results: dict[str, TreeResult]
    truth_tree_m: np.ndarray
    scores: pd.DataFrame

    def clouds(self) -> dict[str, np.ndarray]:
        return {**{m: r.points_tree_m for m, r in self.results.items()}, "ground truth": self.truth_tree_m}

    def observed(self, method: str) -> np.ndarray:
        """Which points of ``method`` the camera measured (the others the model filled in)."""
        result = self.results[method]
        return np.asarray(result.reconstruction.debug.get("observed", np.ones(len(result.points_tree_m), bool)))

    def figure(self):
        from datr_tools.viz.recon import reconstruction_figure

        observed = {m: self.observed(m) for m in self.results if m != "rgb-only"}
        title = "what the camera measured, what the models add, the truth"
        return reconstruction_figure(self.clouds(), observed=observed, title=title)

    def plotter(self, method: str = "mm-recon"):
        from datr_tools.viz.recon import reconstruction_plotter

        result = self.results[method]
        return reconstruction_plotter(result.points_tree_m, labels=result.point_labels, reference_m=self.truth_tree_m)


def whole_tree(tree: TreeCapture | Frames | str | Path | None, *, masked: MaskedCapture | None = None) -> TreeResult:
    """The whole pipeline on one tree, as ``datr run`` measures it (the settings of
    :func:`save_settings`, the crown prior filling in what the frame cut off); ``masked``: its
    capture view masked already (:func:`saved_mask`).

    Examples
    --------
    The story tree: MM-Recon (``datr run``'s method) and its trait extraction; the photo cuts
    the tree, so the crown prior infers the whole tree's height above what the frame saw:

    >>> result = whole_tree(open_frames(story_tree(), quiet=True).open(0))
    >>> result.reconstruction.method, result.status.level
    ('mm-recon', 'warn')
    >>> summary = result.extraction.traits.summary()
    >>> summary["crown_inferred"], round(summary["tree_height_seen_m"], 1), summary["tree_height_m"] > 2.5
    (True, 2.0, True)
    """
    config = settings()
    return measure_tree(reconstruct_tree(_tree(tree), config, masked=masked), config)


def whole_tree_view(result: TreeResult, comparison: Comparison):
    """A 3D view of a whole-pipeline result over the true tree of a comparison of the same tree:
    measured points blue, filled in orange, inferred above the frame teal.

    Examples
    --------
    The story tree, compared with the camera's points alone and measured whole from the same
    mask; the view's corner text counts each kind of point:

    >>> tree = open_frames(story_tree(), quiet=True).open(0)
    >>> comparison = compare_methods(tree, ("zed-single",))
    >>> whole = whole_tree(tree, masked=comparison.results["zed-single"].masked)
    >>> plotter = whole_tree_view(whole, comparison)
    >>> text = next(a for a in plotter.actors.values() if type(a).__name__ == "CornerAnnotation").GetText(0)
    >>> print(text)
    blue: measured by the camera (...)
    orange: filled in by the model (...)
    teal: inferred above the frame (crown prior) (...)
    (metres, z up from the ground)
    >>> f"({len(comparison.results['zed-single'].points_tree_m)})" in text.splitlines()[0]  # the camera's own
    True
    >>> plotter.close()
    """
    from datr_tools.viz.recon import reconstruction_plotter

    return reconstruction_plotter(result.points_tree_m, labels=result.point_labels, reference_m=comparison.truth_tree_m)


def whole_tree_table(result: TreeResult, tree: TreeCapture) -> pd.DataFrame:
    """Height and primary branches: what the frame saw, the whole-tree estimate with its sd, the truth.

    Examples
    --------
    The story tree measured whole (:func:`whole_tree`); the truth is 2.87 m and 32 primary branches:

    >>> tree = open_frames(story_tree(), quiet=True).open(0)
    >>> table = whole_tree_table(whole_tree(tree), tree)
    >>> list(table.columns)
    ['seen in the frame', 'whole tree (estimate)', 'sd', 'truth']
    >>> table["truth"].tolist(), round(float(table.loc["height (m)", "seen in the frame"]), 1)
    ([2.87, 32.0], 2.0)
    """
    assert result.extraction is not None and tree.source is not None  # a measured virtual tree
    estimate, truth = result.extraction.traits.summary(), true_traits(tree.source)
    columns = {
        "seen in the frame": [estimate["tree_height_seen_m"], estimate["branch_count_seen"]],
        "whole tree (estimate)": [estimate["tree_height_m"], estimate["branch_count"]],
        "sd": [estimate["tree_height_sd_m"], estimate["branch_count_sd"]],
        "truth": [truth["tree_height_m"], truth["branch_count"]],
    }
    return pd.DataFrame(columns, index=["height (m)", "primary branches"]).round(2)


def compare_methods(
    tree: TreeCapture, methods=("zed-single", "mm-recon", "rgb-only"), *, masked: MaskedCapture | None = None
) -> Comparison:
    """Reconstruct a virtual tree with each method (:func:`reconstruct`; from ``masked``, its
    capture view masked already, when given) and score each against 60,000 points of its true
    surface (``tree.ply``).

    Examples
    --------
    The story tree with the camera's points alone (the cheapest method): a Chamfer distance of
    0.11 m to its true surface, a quarter of which lies farther than 5 cm from any point (the
    camera sees one side):

    >>> comparison = compare_methods(open_frames(story_tree(), quiet=True).open(0), ("zed-single",))
    >>> list(comparison.scores.columns)
    ['cd_l2_m', 'cd_l2_sq_m2', 'jsd', 'fscore_1cm', 'fscore_2cm', 'gt_uncovered_5cm']
    >>> comparison.scores.loc["zed-single", ["cd_l2_m", "gt_uncovered_5cm"]].astype(float).round(2).tolist()
    [0.11, 0.25]
    >>> list(comparison.results), comparison.truth_tree_m.shape
    (['zed-single'], (60000, 3))
    """
    import trimesh
    from tqdm.auto import tqdm

    from datr_tools.evaluate.metrics import geometry_scores
    from datr_tools.io.camera import transform_points

    methods = tqdm(methods, desc="reconstructing", unit="method")
    results = {m: reconstruct(tree, m, masked=masked) for m in methods}
    assert tree.source is not None  # a virtual tree's folder
    truth_world = trimesh.sample.sample_surface(trimesh.load(Path(tree.source) / "tree.ply"), 60000, seed=0)[0]
    first = next(iter(results.values()))
    world_to_tree = np.asarray(first.camera_to_tree) @ np.linalg.inv(np.asarray(first.masked.camera.pose))
    scores = {m: geometry_scores(_to_world(r, r.points_tree_m), truth_world).as_row() for m, r in results.items()}
    return Comparison(results, transform_points(world_to_tree, truth_world), pd.DataFrame(scores).T)


def uncertainty_figure(result: TreeResult):
    """The camera's points, the reconstruction and its per-point spread between samples (clipped at 5 cm).

    Examples
    --------
    MM-Recon asked twice on the story tree's photo in DATR's release form (the shipped settings):

    >>> import matplotlib.pyplot as plt
    >>> tree = sample("synth", "release", STORY_TREE)
    >>> figure = uncertainty_figure(reconstruct(tree, "mm-recon", samples=2, config=PipelineConfig()))
    >>> figure.get_suptitle()
    'r2s_4_0000 (spread ≤ 5 cm)'
    >>> [axis.get_title().splitlines()[0] for axis in figure.axes[:3]]
    ["camera's points", 'MM-Recon', 'MM-Recon uncertainty']
    >>> plt.close(figure)
    """
    from datr_tools.viz.recon import reconstruction_figure

    recon = result.reconstruction
    spread = None if recon.point_spread_m is None else recon.point_spread_m.clip(0, 0.05)
    clouds = {"camera's points": result.masked.points_tree_m, "MM-Recon": result.points_tree_m}
    clouds["MM-Recon uncertainty"] = result.points_tree_m
    observed = {"MM-Recon": np.asarray(recon.debug.get("observed", np.ones(len(result.points_tree_m), bool)))}
    return reconstruction_figure(
        clouds, observed=observed, spread_m={"MM-Recon uncertainty": spread}, title=f"{result.tree_id} (spread ≤ 5 cm)"
    )


def sample_spread_table(result: TreeResult) -> pd.DataFrame:
    """Trunk diameter and branch count on each of MM-Recon's samples: their mean and spread
    (:func:`datr_tools.pipeline.sample_uncertainty`).

    Examples
    --------
    MM-Recon asked twice on the story tree's photo in DATR's release form (the shipped settings);
    a method without samples has no spread:

    >>> tree = sample("synth", "release", STORY_TREE)
    >>> table = sample_spread_table(reconstruct(tree, "mm-recon", samples=2, config=PipelineConfig()))
    >>> list(table.columns)
    ['mean of 2 samples', 'spread between them (sd)']
    >>> list(table.index)
    ['points', 'points added by the model', 'trunk diameter (cm)', 'primary branches']
    >>> round(float(table.loc["trunk diameter (cm)", "mean of 2 samples"]), 1)
    3.4
    >>> sample_spread_table(reconstruct(tree, "zed-single", config=PipelineConfig(method="zed-single")))
    Traceback (most recent call last):
    datr_tools.errors.DatrInputError: one sample only: reconstruct with samples=2 or more
    """
    from datr_tools.pipeline import sample_uncertainty

    found = sample_uncertainty(result)
    if found is None:
        raise DatrInputError("one sample only: reconstruct with samples=2 or more")
    added = int((~np.asarray(result.reconstruction.debug.get("observed", []), bool)).sum())
    rows = {"points": (len(result.points_tree_m), ""), "points added by the model": (added, "")}
    for name, label in (("trunk_diameter_cm", "trunk diameter (cm)"), ("branch_count", "primary branches")):
        rows[label] = (round(found["traits"][name]["mean"], 2), round(found["traits"][name]["std"], 2))
    columns = [f"mean of {found['samples']} samples", "spread between them (sd)"]
    return pd.DataFrame.from_dict(rows, orient="index", columns=columns)


@dataclass(frozen=True)
class ScaleDemo:
    """A known scale on a virtual tree (:func:`scale_demo`): a shrunken, turned copy of its
    surface as the "reconstruction", the camera's points as the reference."""

    true_scale: float
    recon_points: np.ndarray
    reconstruction: Any
    zed_points_m: np.ndarray
    result: Any
    tree_height_m: float

    @property
    def error_pct(self) -> float:
        return 100 * (self.result.scale / self.true_scale - 1)

    def table(self) -> pd.Series:
        r = self.result
        return pd.Series(
            {
                "scale found": round(r.scale, 4),
                "true scale": self.true_scale,
                "error (%)": round(self.error_pct, 2),
                "height in the camera's points (m)": round(r.h_reference_m, 3),
                "height of the whole tree (m)": self.tree_height_m,
                "height in the reconstruction (its units)": round(r.h_reconstruction_m, 4),
                "up found from (camera's points)": r.reference_up_source,
                "up found from (reconstruction)": r.reconstruction_up_source,
            }
        )


def scale_demo(tree_dir: str | Path, true_scale: float = 2.7, *, whole_tree: bool = False) -> ScaleDemo:
    """Scale retrieval (:func:`datr_tools.scale.retrieve_scale`) on a virtual tree's surface shrunk
    by ``true_scale`` and turned y up, against the camera's points of its capture view; by default
    only the part of the surface the photo shows (``whole_tree``: all of it). The surface is
    written to ``03_scale/tree_surface.ply`` in the notebooks' outputs folder.

    Examples
    --------
    The story tree's surface 2.7 times too small: against the camera's points scale retrieval
    finds it within a few percent; with the whole tree, which the photo cuts, 31 % short
    (the outputs folder a temporary one here):

    >>> import os
    >>> import tempfile
    >>> from pathlib import Path
    >>> from unittest import mock
    >>> with tempfile.TemporaryDirectory() as outputs, mock.patch.dict(os.environ, DATR_OUTPUTS=outputs):
    ...     demo = scale_demo(story_tree(), true_scale=2.7)
    ...     whole = scale_demo(story_tree(), whole_tree=True)
    ...     print(sorted(path.name for path in (Path(outputs) / "03_scale").iterdir()))
    ['tree_surface.ply']
    >>> round(demo.result.scale, 2), round(demo.error_pct, 1), round(whole.error_pct)
    (2.63, -2.6, -31)
    """
    from datr_tools.io.clouds import read_cloud, read_mesh, write_mesh
    from datr_tools.scale import apply_scale, retrieve_scale
    from datr_tools.synth.dataset import read_frame

    tree_dir = Path(tree_dir)
    frame = read_frame(tree_dir / "frames", 0)
    zed, _ = frame.camera.unproject(frame.depth_m, mask=frame.labels == 1)
    z_up_to_y_up = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])
    mesh = read_mesh(tree_dir / "tree.ply")
    surface = read_cloud(write_mesh(_outputs("03_scale") / "tree_surface.ply", mesh), mesh_points=80_000).points_m
    if not whole_tree:
        surface = surface[frame.camera.project(surface)[0][:, 1] >= 0]  # the part the photo shows
    recon_points = apply_scale(surface, 1 / true_scale) @ z_up_to_y_up[:3, :3].T
    reconstruction = apply_scale(mesh, 1 / true_scale)
    reconstruction.apply_transform(z_up_to_y_up)
    height = json.loads((tree_dir / "traits.json").read_text())["tree_height_m"]
    return ScaleDemo(true_scale, recon_points, reconstruction, zed, retrieve_scale(recon_points, zed), height)


def field_scale_table(stand_in_factor: float = 37.0) -> pd.DataFrame:
    """The field cloud (millimetres) as the reference for a stand-in reconstruction ``factor``
    times too large, with the up axis found (``auto``) and declared (``-y``).

    Examples
    --------
    Both ways of finding up (from the cloud's principal axis, or declared) give the stand-in's
    scale back, 1 / 37, within half a percent:

    >>> table = field_scale_table(37.0)
    >>> list(table.index), table["scale found"].tolist(), table["scale expected"].tolist()
    (['auto', '-y'], [0.02713, 0.02713], [0.02703, 0.02703])
    >>> table["tree height in the camera's points (m)"].tolist()
    [1.973, 1.973]
    >>> [source.split(" (")[0].split(";")[0] for source in table["up from"]]
    ['input axis -y', 'declared -y']
    """
    from datr_tools.io.clouds import read_cloud
    from datr_tools.scale import ScaleConfig, retrieve_scale

    field = read_cloud(sample_path(FIELD_TREE, "point", "frame_00001.ply"), units="mm")
    rows = {}
    for up in ("auto", "-y"):
        config = ScaleConfig(reference_up_axis=up, reconstruction_up_axis=up)
        found = retrieve_scale(field.points_m * stand_in_factor, field.points_m, config=config)
        rows[up] = {
            "tree height in the camera's points (m)": round(found.h_reference_m, 3),
            "scale found": round(found.scale, 5),
            "scale expected": round(1 / stand_in_factor, 5),
            "up from": found.reference_up_source,
        }
    return pd.DataFrame(rows).T


TRAIT_NAMES = {"trunk_diameter_cm": "trunk diameter (cm)", "branch_count": "primary branches"}
TRAIT_NAMES["tree_height_m"] = "tree height (m)"


def true_traits(tree_dir: str | Path) -> dict:
    """A virtual tree's true traits (its ``traits.json``).

    Examples
    --------
    >>> truth = true_traits(story_tree())
    >>> round(truth["trunk_diameter_cm"], 2), truth["branch_count"], round(truth["tree_height_m"], 2), truth["method"]
    (4.73, 32, 2.87, 'ground_truth')
    """
    return json.loads((Path(tree_dir) / "traits.json").read_text())


def versus_truth(truth: dict | None = None, **measured) -> pd.DataFrame:
    """The main traits, true (when given) and measured (keyword: column name, value: an
    extraction result), one column each.

    Examples
    --------
    The story tree's true surface measured, beside its true traits:

    >>> from datr_tools.io.clouds import read_cloud
    >>> surface = read_cloud(story_tree() / "tree.ply", units="m", mesh_points=60_000)
    >>> versus_truth(true_traits(story_tree()), all_round=measure_cloud(surface.points_m)).round(2)
                          true  all round
    trunk diameter (cm)   4.73       4.72
    primary branches     32.00      32.00
    tree height (m)       2.87       2.87
    """
    columns = {} if truth is None else {"true": {TRAIT_NAMES[k]: truth[k] for k in TRAIT_NAMES}}
    for name, extraction in measured.items():
        summary = extraction.traits.summary()
        columns[name.replace("_", " ")] = {TRAIT_NAMES[k]: summary[k] for k in TRAIT_NAMES}
    return pd.DataFrame(columns)


def measure_cloud(points_m: np.ndarray, *, view=None, config=None):
    """Traits of a cloud (:func:`datr_tools.traits.extract_traits`).

    Examples
    --------
    The story tree as the camera saw it (its true pixels, the stereo camera's depth): one side
    of it, cut at the photo's top edge (the height and branch count are lower bounds):

    >>> points, view = seen_by_the_camera(story_tree())
    >>> traits = measure_cloud(points, view=view).traits
    >>> round(traits.trunk_diameter_cm, 1), traits.branch_count, round(traits.tree_height_m, 2)
    (4.5, 21, 1.95)
    >>> traits.quality.height_truncated, str(traits.quality.status).split(":")[0]
    (True, 'warn')
    """
    from datr_tools.traits import ExtractionConfig, extract_traits

    return extract_traits(points_m, config=config or ExtractionConfig(), view=view)


def seen_by_the_camera(tree_dir: str | Path):
    """A virtual tree's points in its capture view (its true pixels, the stereo camera's depth)
    and that view (:class:`~datr_tools.traits.view.CameraView`).

    Examples
    --------
    The stereo camera gives depth to 17,733 of the story tree's 29,999 pixels:

    >>> points, view = seen_by_the_camera(story_tree())
    >>> points.shape, view.mask.shape, int(view.mask.sum())
    ((17733, 3), (768, 480), 29999)
    """
    from datr_tools.synth.dataset import read_frame
    from datr_tools.traits.view import CameraView

    frame = read_frame(Path(tree_dir) / "frames", 0)
    pixels = frame.labels == 1
    points, _ = frame.camera.unproject(frame.depth_m, mask=pixels)
    depth = np.where(frame.depth_m > 0, frame.depth_m, np.nan)
    return points, CameraView(pixels, frame.camera, depth, np.eye(4))


def release_cloud(folder: str | Path | None = None):
    """A DATR release frame's cloud (millimetres, camera frame) and the view rebuilt with the
    colour frame's transparency mask (:func:`datr_tools.traits.view.view_from_cloud`).

    Examples
    --------
    The field frame (also the default, None): 110,875 points read as millimetres (declared, not
    guessed), and DATR's mask of its 1200 x 1920 photo:

    >>> cloud, view = release_cloud(sample("field_tree"))
    >>> cloud.points_m.shape, cloud.units_source, view.mask.shape, int(view.mask.sum())
    ((110875, 3), 'declared', (1920, 1200), 188467)
    """
    from datr_tools.io.clouds import read_cloud
    from datr_tools.io.frames import read_rgb
    from datr_tools.traits.view import view_from_cloud

    folder = _resolve(folder)
    colour = sorted((folder / "color").glob("*.png"))[0]
    cloud = read_cloud(folder / "point" / f"{colour.stem}.ply", units="mm")
    _, alpha = read_rgb(colour)
    return cloud, view_from_cloud(cloud.points_m, mask=alpha)


def quality(extraction) -> None:
    """Print how the trunk was measured and the quality notes (what to check before use).

    Examples
    --------
    The story tree as the camera saw it: the photo cuts its top.

    >>> points, view = seen_by_the_camera(story_tree())
    >>> quality(measure_cloud(points, view=view))
    trunk measured by median of 3 clean heights within 2 cm of 30 cm, by silhouette, ± 0.42 cm
    check before use:
     - The tree reaches the top of the photo: its height and branch count are at least these values.
    """
    from datr_tools.viz.skeleton_checker import quality_notes

    trunk = extraction.trunk
    print(f"trunk measured by {trunk.method}, ± {trunk.uncertainty_cm:.2f} cm")
    notes = quality_notes(extraction)
    print("check before use:" if notes else "no quality warnings")
    for note in notes:
        print(" -", note)


def trait_record(tree_id: str, extraction, source: str | Path, scale_source: str = "metric sensor", **fields):
    """A spreadsheet row (:class:`datr_tools.export.TreeRecord`) of measured traits; the status
    comes from their quality flags.

    Examples
    --------
    The story tree as the camera saw it (a warning: the photo cuts its top):

    >>> points, view = seen_by_the_camera(story_tree())
    >>> source = story_tree() / "frames" / "depth_0000.png"
    >>> record = trait_record("r2s_4_0000_zed", measure_cloud(points, view=view), source)
    >>> record.tree_id, record.status.level, record.scale_source, record.traits.branch_count
    ('r2s_4_0000_zed', 'warn', 'metric sensor', 21)
    >>> record.trait_methods
    {'trunk_diameter_cm': 'median of 3 clean heights within 2 cm of 30 cm, by silhouette'}
    """
    from datr_tools.export import TreeRecord

    traits = extraction.traits
    methods = {"trunk_diameter_cm": extraction.trunk.method}
    return TreeRecord(
        tree_id, traits, status=traits.quality.status, source_file=str(source), scale_source=scale_source,
        trait_methods=methods, **fields,
    )  # fmt: skip


def write_records(records, path: str | Path, **options) -> dict[str, pd.DataFrame]:
    """Write records into a spreadsheet (:func:`datr_tools.export.write_trait_tables`), show its
    link and return its sheets.

    Examples
    --------
    One record into a temporary spreadsheet (outside Jupyter the link is its path):

    >>> import tempfile
    >>> from pathlib import Path
    >>> points, view = seen_by_the_camera(story_tree())
    >>> record = trait_record("r2s_4_0000_zed", measure_cloud(points, view=view), story_tree())
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     sheets = write_records([record], Path(folder) / "traits.xlsx")
    the spreadsheet: .../traits.xlsx
    >>> list(sheets), sheets["trees"]["tree_id"].tolist(), sheets["trees"]["branch_count"].tolist()
    (['trees', 'branches', 'variables', 'run'], ['r2s_4_0000_zed'], [21])
    """
    from IPython.display import display

    from datr_tools.export import read_trait_tables, write_trait_tables

    write_trait_tables(list(records), path, **options)
    display(file_link(path, "the spreadsheet"))
    return read_trait_tables(path)


# --- one tree's story: what each notebook keeps for the next -----------------------------------
#
# 00 runs the story tree through ``datr run`` (where the day ends); 01 keeps its mask beside its
# settings; 02 starts from them and keeps its reconstructions; 03 scales 02's rgb-only one and 04
# measures 02's MM-Recon one. Each reader says in one printed line what it found, and when the
# notebook before was not run it makes the same thing again with the default settings.

DAY_END_OUTPUTS, MASK_OUTPUTS, RECON_OUTPUTS = "00_day_end", "01_masking", "02_reconstruction"
DAY_END_COLUMNS = ["status", "trunk_diameter_cm", "branch_count", "tree_height_m", "tree_height_seen_m"]
DAY_END_COLUMNS += ["branch_count_seen", "scale_source"]


@dataclass(frozen=True)
class DayEnd:
    """One tree through ``datr run`` (:func:`day_end`).

    Attributes
    ----------
    row : pd.Series
        The tree's main columns of the spreadsheet's ``trees`` sheet (:data:`DAY_END_COLUMNS`;
        diameters in cm, heights in m).
    spreadsheet : Path
        The spreadsheet (``traits.xlsx``).
    summary : Path
        The tree's one-page figure (``<tree_id>/summary.png``).
    """

    row: pd.Series
    spreadsheet: Path
    summary: Path

    def figure(self):
        """The one-page figure, for a notebook cell to show."""
        from IPython.display import Image

        return Image(filename=str(self.summary))


def day_end(
    tree: str | Path | None = None,
    *,
    method: str = "zed-single",
    out: str = DAY_END_OUTPUTS,
    config: PipelineConfig | None = None,
) -> DayEnd:
    """Where the day ends: a tree through the whole chain into a spreadsheet row and its
    ``summary.png``, as ``datr run`` writes them (:func:`spreadsheet`). A second call finds the
    finished tree and reads it back.

    Parameters
    ----------
    tree : str or Path, optional
        A capture holding one tree; default :func:`story_tree`.
    method : str
        The reconstruction: ``zed-single`` (the camera's points alone, a few seconds) or
        ``mm-recon`` (``datr run``'s default).
    out : str
        A folder in the notebooks' outputs folder (an absolute path: that folder).
    config : PipelineConfig, optional
        The pipeline's settings, ``method`` included; default: the shipped ones (not what a
        checker saved: the day's end comes before any tuning).

    Returns
    -------
    DayEnd
        The tree's row (diameters in cm, heights in m) and where its files are.

    Examples
    --------
    The story tree (the default) into a temporary folder: the photo cuts its top, so the row is
    a warning, with the height and branch count seen in the frame beside the whole tree's; a
    second call reads the finished tree back:

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as out:
    ...     day = day_end(out=out)
    ...     again = day_end(out=out)
    ...     print(day.spreadsheet.name, day.summary.relative_to(out).as_posix(), day.summary.exists())
    spreadsheet: .../traits.xlsx
    spreadsheet: .../traits.xlsx
    traits.xlsx r2s_4_0000/summary.png True
    >>> day.row.name, day.row["status"].split(":")[0], day.row["scale_source"], again.row.equals(day.row)
    ('r2s_4_0000', 'warn', 'metric sensor', True)
    >>> round(float(day.row["trunk_diameter_cm"]), 1), bool(day.row["tree_height_m"] > day.row["tree_height_seen_m"])
    (4.2, True)
    """
    frames = open_frames(story_tree() if tree is None else tree, quiet=True)
    trees = spreadsheet(frames, out, config=config or PipelineConfig(method=method))
    folder = _outputs(out)
    row = trees.set_index("tree_id").iloc[0]
    return DayEnd(row[DAY_END_COLUMNS].rename(row.name), folder / "traits.xlsx", folder / str(row.name) / "summary.png")


def _read_mask(path: Path) -> np.ndarray:
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise DatrInputError("cannot read the mask", path)
    return image > 127


def save_mask(checked: Any, *, name: str = MASK_OUTPUTS) -> Path:
    """Keep a mask for the next notebook, which :func:`saved_mask` reads.

    Parameters
    ----------
    checked : MaskChecker or MaskedCapture
        A mask checker (its current mask) or a masked capture.
    name : str
        The folder in the notebooks' outputs folder (an absolute path: that folder). It gets what
        :func:`datr_tools.mask.pipeline.save_masked_capture` writes: ``mask.png``, the masked
        photo, the colourised depth, the tree's points (metres, camera and tree frame) and
        ``mask.json`` (settings, decisions, the photo it was made from).

    Returns
    -------
    Path
        The folder.

    Examples
    --------
    The story tree's photo in DATR's release form, masked, kept in a temporary folder:

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     kept = save_mask(mask(sample("synth", "release", STORY_TREE)), name=folder)
    ...     print(sorted(path.name for path in kept.iterdir()))
    mask (29,836 tree pixels) saved to ...
    ['mask.json', 'mask.png', 'masked_depth_colour.png', 'masked_rgb_white.png', 'masked_rgba.png',
     'partial_cloud_camera.ply', 'partial_cloud_tree.ply']
    """
    from datr_tools.mask.pipeline import save_masked_capture

    masked = getattr(checked, "masked", checked)
    if not isinstance(masked, MaskedCapture):
        raise DatrInputError(f"cannot save the mask of a {type(checked).__name__}")
    folder = _outputs(name)
    save_masked_capture(masked, folder)
    print(f"mask ({int(masked.mask.sum()):,} tree pixels) saved to {folder}")
    return folder


def saved_mask(tree: TreeCapture | Frames | str | Path | None, *, name: str = MASK_OUTPUTS) -> MaskedCapture:
    """The tree's mask as notebook 01 kept it (:func:`save_mask`, :func:`save_settings`).

    The tree is masked with the saved settings (clicks included), which gives the masking's
    steps and decisions; where the saved ``mask.png`` differs, it is the final mask
    (:func:`datr_tools.mask.pipeline.with_final_mask`). One printed line says what was found.

    Parameters
    ----------
    tree : TreeCapture, Frames, str or Path
        The tree (as :func:`mask` takes it).
    name : str
        The folder in the notebooks' outputs folder that :func:`save_mask` wrote (an absolute
        path: that folder).

    Returns
    -------
    MaskedCapture
        Without a saved mask of this tree's photo (01 not run, or run on another tree), the
        tree masked with the default settings.

    Examples
    --------
    In an empty temporary folder, no mask: the tree (here the story tree's photo in DATR's
    release form) is masked with the default settings; once :func:`save_mask` kept one, it is
    read back:

    >>> import tempfile
    >>> tree = open_frames(sample("synth", "release", STORY_TREE), quiet=True).open(0)
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     first = saved_mask(tree, name=folder)
    ...     _ = save_mask(first, name=folder)
    ...     again = saved_mask(tree, name=folder)
    notebook 01's mask is not in ... (run 01 first to start from it): masking with the default settings
    mask (29,836 tree pixels) saved to ...
    notebook 01's mask and settings (...): 29,836 tree pixels
    >>> bool((again.mask == first.mask).all()), [step.name for step in again.stages]
    (True, ['distance', 'sky', 'ground', 'target', 'cleanup'])
    """
    from datr_tools.mask.pipeline import with_final_mask

    tree, folder = _tree(tree), _outputs(name)
    report = folder / "mask.json"
    saved = json.loads(report.read_text()) if report.exists() else {}
    photo = str(Path(tree.view.sources.get("rgb", "")).resolve())
    if not saved or str(Path(saved.get("sources", {}).get("rgb", "")).resolve()) != photo:
        where = f"is not in {folder}" if not saved else f"in {folder} is of another photo"
        print(f"notebook 01's mask {where} (run 01 first to start from it): masking with the default settings")
        return mask(tree, MaskConfig())
    masked = mask(tree, settings().mask)
    kept = _read_mask(folder / "mask.png")
    differ = int((kept != masked.mask).sum()) if kept.shape == masked.mask.shape else kept.size
    if differ:
        masked = with_final_mask(masked, kept, name="01's mask", info={"source": str(folder / "mask.png")})
    again = f"; {differ:,} pixels differ from masking again, 01's kept" if differ else ""
    print(f"notebook 01's mask and settings ({folder}): {int(kept.sum()):,} tree pixels{again}")
    return masked


def save_reconstructions(comparison: Comparison, *, name: str = RECON_OUTPUTS) -> Path:
    """Keep a comparison's reconstructions for the next notebooks, which
    :func:`saved_reconstruction` reads.

    Parameters
    ----------
    comparison : Comparison
        Reconstructions of one tree from one mask (:func:`compare_methods`).
    name : str
        The folder in the notebooks' outputs folder (an absolute path: that folder). Each
        method gets ``<method>/`` with ``reconstruction.ply`` (tree frame, metres) and
        ``reconstruction.json`` (the scale factor applied and where it came from;
        :func:`datr_tools.pipeline.write_reconstruction`); their mask goes once into ``mask/``,
        with the camera's points of the tree (metres): the reference of scale retrieval.

    Returns
    -------
    Path
        The folder.

    Examples
    --------
    The story tree's reconstruction from the camera's points kept in a temporary folder (an
    absolute ``name``), then read back by :func:`saved_reconstruction`:

    >>> import tempfile
    >>> comparison = compare_methods(open_frames(story_tree(), quiet=True).open(0), ("zed-single",))
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     kept = save_reconstructions(comparison, name=folder)
    ...     print(sorted(path.name for path in kept.iterdir()), sorted(p.name for p in (kept / "zed-single").iterdir()))
    ...     back = saved_reconstruction("zed-single", name=folder)
    saved to ...: zed-single and their mask
    ['mask', 'zed-single'] ['reconstruction.json', 'reconstruction.ply']
    notebook 02's zed-single reconstruction (...zed-single): ... points, scale 1
    >>> back.tree_id, back.scale_factor, len(back.points_tree_m) == len(comparison.results["zed-single"].points_tree_m)
    ('r2s_4_0000', 1.0, True)
    """
    from datr_tools.mask.pipeline import save_masked_capture
    from datr_tools.pipeline import write_reconstruction

    folder = _outputs(name)
    for method, result in comparison.results.items():
        write_reconstruction(result, folder / method, mask_outputs=False)
    save_masked_capture(next(iter(comparison.results.values())).masked, folder / "mask")
    print(f"saved to {folder}: {', '.join(comparison.results)} and their mask")
    return folder


@dataclass(frozen=True)
class SavedReconstruction:
    """A reconstruction notebook 02 kept for the next ones (:func:`saved_reconstruction`).

    Attributes
    ----------
    tree_id, method : str
    points_tree_m : ndarray, shape (N, 3)
        The reconstruction in the tree frame (metres, z up, the trunk's foot at the origin), as
        the pipeline wrote it: a method that is not metric is scaled already (``scale_factor``).
    scale_factor : float
        The scale s the pipeline applied (1 for a metric method).
    scale_source : str
        Where its metres came from.
    camera_points_tree_m : ndarray, shape (M, 3)
        The camera's (ZED) points of the tree in the same frame, metres: the scale's reference.
    view : CameraView
        What the capture camera saw (mask, depth, camera), for trait extraction.
    source : Path
        The tree's capture folder.
    folder : Path or None
        Where it was read from; None when it was made again (02's outputs missing).
    """

    tree_id: str
    method: str
    points_tree_m: np.ndarray
    scale_factor: float
    scale_source: str
    camera_points_tree_m: np.ndarray
    view: Any
    source: Path
    folder: Path | None

    @property
    def as_reconstructed(self) -> np.ndarray:
        """The points in the method's own unit, before scale retrieval (``points_tree_m / scale_factor``)."""
        return self.points_tree_m / self.scale_factor

    def traits(self, *, config=None):
        """Its traits (:func:`datr_tools.traits.extract_traits`) as the pipeline measures them:
        in the tree frame, with the camera's view (default: the trait settings of :func:`settings`)."""
        from datr_tools.traits import extract_traits

        return extract_traits(self.points_tree_m, config=config or settings().traits, view=self.view)


def _made_again(result: TreeResult) -> SavedReconstruction:
    return SavedReconstruction(
        tree_id=result.tree_id,
        method=result.reconstruction.method,
        points_tree_m=result.points_tree_m,
        scale_factor=result.scale_factor,
        scale_source=result.scale_source,
        camera_points_tree_m=result.masked.points_tree_m,
        view=capture_view(result.masked),
        source=Path(str(result.source)),
        folder=None,
    )


def saved_reconstruction(
    method: str = "mm-recon", *, tree: TreeCapture | str | Path | None = None, name: str = RECON_OUTPUTS
) -> SavedReconstruction:
    """A reconstruction of a tree as notebook 02 kept it (:func:`save_reconstructions`); one
    printed line says what was found.

    Parameters
    ----------
    method : str
        The reconstruction method whose result to read.
    tree : TreeCapture, str or Path, optional
        The tree; default :func:`story_tree` (its capture gives the view's camera and depth).
    name : str
        The folder in the notebooks' outputs folder that :func:`save_reconstructions` wrote (an
        absolute path: that folder).

    Returns
    -------
    SavedReconstruction
        Without 02's reconstruction of this tree, the tree reconstructed now with ``method`` and
        the default settings (``folder`` None).

    Examples
    --------
    In an empty temporary folder (notebook 02 not run), the story tree is reconstructed now,
    from the camera's points (metric: scale 1):

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     saved = saved_reconstruction("zed-single", name=folder)
    notebook 02's zed-single reconstruction is not in ... (run 02 first): reconstructing it now, default settings
    >>> saved.tree_id, saved.method, saved.scale_factor, saved.scale_source, saved.folder
    ('r2s_4_0000', 'zed-single', 1.0, 'metric sensor', None)
    >>> saved.points_tree_m.shape[1], saved.view.mask.shape, saved.source.name
    (3, (768, 480), 'r2s_4_0000')
    """
    from datr_tools.io.clouds import read_cloud
    from datr_tools.traits.view import CameraView

    tree = _tree(story_tree() if tree is None else tree)
    folder = _outputs(name)
    info_file = folder / method / "reconstruction.json"
    info = json.loads(info_file.read_text()) if info_file.exists() else {}
    if info.get("tree_id") != tree.tree_id:
        where = f"is not in {folder}" if not info else f"in {folder} is of {info.get('tree_id')}"
        print(f"notebook 02's {method} reconstruction {where} (run 02 first): reconstructing it now, default settings")
        return _made_again(reconstruct(tree, method, config=PipelineConfig(method=method)))
    points = read_cloud(folder / method / "reconstruction.ply", units="m").points_m
    camera_points = read_cloud(folder / "mask" / "partial_cloud_tree.ply", units="m").points_m
    mask_m = _read_mask(folder / "mask" / "mask.png")
    view = CameraView(mask_m, tree.view.camera, tree.view.depth_m, np.asarray(info["camera_to_tree"]))
    scale, source = float(info["scale_factor"]), str(info["scale_source"])
    print(f"notebook 02's {method} reconstruction ({folder / method}): {len(points):,} points, scale {scale:.4g}")
    return SavedReconstruction(
        tree.tree_id, method, points, scale, source, camera_points, view, Path(str(tree.source)), folder / method
    )


@dataclass(frozen=True)
class ScaleCheck:
    """Scale retrieval on a saved reconstruction beside what the true tree gives (:func:`scale_check`).

    ``found``: against the camera's points; ``true``: against the true tree's surface below the
    photo's top edge (``truth_tree_m``, tree frame, metres), what the camera's points would give
    if they held every point of the tree they see.
    """

    saved: SavedReconstruction
    found: Any
    true: Any
    truth_tree_m: np.ndarray

    @property
    def scaled_points(self) -> np.ndarray:
        """The reconstruction in metres (its own unit times the scale found), tree frame."""
        from datr_tools.scale import apply_scale

        return apply_scale(self.saved.as_reconstructed, self.found.scale)

    @property
    def error_pct(self) -> float:
        """The scale found against the true one, percent."""
        return 100 * (self.found.scale / self.true.scale - 1)

    def table(self) -> pd.Series:
        found, true = self.found, self.true
        rows = {
            "scale found (s = H_ZED / H_rec)": round(found.scale, 4),
            "scale notebook 02 applied": round(self.saved.scale_factor, 4),
            "height in the camera's points (m)": round(found.h_reference_m, 3),
            "height in the reconstruction (its units)": round(found.h_reconstruction_m, 3),
            "true height of the tree in the photo (m)": round(true.h_reference_m, 3),
            "scale the true height gives": round(true.scale, 4),
            "error (%)": round(self.error_pct, 2),
        }
        return pd.Series(rows, name=f"{self.saved.method}, {self.saved.tree_id}")

    def figure(self):
        """The camera's points, the scaled reconstruction and the true tree in the photo, front and side."""
        from datr_tools.viz.recon import reconstruction_figure

        scaled = f"{self.saved.method}, scaled"
        clouds = {"camera's points": self.saved.camera_points_tree_m, scaled: self.scaled_points}
        clouds["ground truth"] = self.truth_tree_m
        made = {scaled: np.zeros(len(self.scaled_points), bool)}  # every point of it is the model's (orange)
        return reconstruction_figure(clouds, observed=made, title="the same part of the tree, in metres")


def scale_check(saved: SavedReconstruction) -> ScaleCheck:
    """Scale retrieval (:func:`datr_tools.scale.retrieve_scale`: s = H_ZED / H_rec, both clouds
    in the tree frame, z up) of a saved reconstruction in its own unit, against the camera's
    points and against the true surface below the photo's top edge.

    Parameters
    ----------
    saved : SavedReconstruction
        A reconstruction of a virtual tree (its capture folder holds the true surface ``tree.ply``).

    Returns
    -------
    ScaleCheck
        Both scale retrievals (heights in metres for the clouds in metres) and the true surface
        the photo shows (80,000 points sampled, tree frame, metres).

    Examples
    --------
    Notebook 03's check on the story tree's RGB-only reconstruction (made now: no notebook 02
    outputs in the temporary folder): the camera's points, short of the true tree in the photo,
    give a scale a few percent low:

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     check = scale_check(saved_reconstruction("rgb-only", name=folder))
    notebook 02's rgb-only reconstruction is not in ... (run 02 first): reconstructing it now, default settings
    >>> round(check.found.scale, 2), round(check.true.scale, 2), round(check.error_pct)
    (1.02, 1.05, -3)
    >>> len(check.table())  # the scales, the heights they come from, the error
    7
    """
    from datr_tools.io.camera import transform_points
    from datr_tools.io.clouds import read_cloud
    from datr_tools.pipeline import TREE_FRAME_SCALE
    from datr_tools.scale import retrieve_scale

    camera = saved.view.camera
    surface = read_cloud(saved.source / "tree.ply", units="m", mesh_points=80_000).points_m
    surface = surface[camera.project(surface)[0][:, 1] >= 0]  # the part the photo shows
    truth = transform_points(np.asarray(saved.view.camera_to_points) @ np.linalg.inv(camera.pose), surface)
    recon = saved.as_reconstructed
    found = retrieve_scale(recon, saved.camera_points_tree_m, config=TREE_FRAME_SCALE)
    return ScaleCheck(saved, found, retrieve_scale(recon, truth, config=TREE_FRAME_SCALE), truth)


# --- notebook 05: a row pass ------------------------------------------------------------------

ROW_COLUMNS = ["tree_id", "position_m", "status", "trunk_diameter_cm", "trunk_diameter_uncertainty_cm"]
ROW_COLUMNS += ["branch_count", "tree_height_m", "height_truncated"]


def open_row(path: str | Path | None = None, work: str | Path | None = None):
    """A row pass (:func:`datr_tools.row.passes.open_row_pass`; ``~`` expanded) and, for the
    default (None), a small virtual row of three trees filmed into ``work`` with its true tree
    positions. Returns (row pass, true trees or None).

    Examples
    --------
    The default row (a fifth of the ZED X Mini's resolution, a second or so) filmed into a
    temporary folder:

    >>> import tempfile
    >>> from pathlib import Path
    >>> with tempfile.TemporaryDirectory() as work:
    ...     row_pass, truth = open_row(None, Path(work) / "virtual_row")
    /...virtual_row/pass: 16 frames; the camera drove 2.68 m
    >>> len(row_pass.frames), [round(tree["position_m"], 2) for tree in truth]
    (16, [0.25, 1.34, 2.52])
    """
    from datr_tools.row.passes import open_row_pass

    truth = None
    if path is None or str(path).strip() in ("", "sample"):
        from datr_tools.synth.row_pass import small_row_pass

        row_dir = Path(work) if work is not None else _outputs("05_row") / "virtual_row"
        if not (row_dir / "row.json").exists():
            small_row_pass(row_dir, 3)
        path, truth = row_dir / "pass", json.loads((row_dir / "row.json").read_text())["trees"]
    row_pass = open_row_pass(Path(str(path)).expanduser())
    centres = row_pass.camera_centres_m()
    print(f"{row_pass.folder}: {len(row_pass.frames)} frames; the camera drove {centres[-1, 0] - centres[0, 0]:.2f} m")
    return row_pass, truth


def found_trees_table(trees, truth=None) -> pd.DataFrame:
    """The trees found along a pass, one row each (with the true positions of a virtual row).

    Examples
    --------
    The default virtual row of :func:`open_row` (filmed into a temporary folder): each tree
    found within a few centimetres of where it stands:

    >>> import tempfile
    >>> from pathlib import Path
    >>> from datr_tools.row.find import find_trees
    >>> with tempfile.TemporaryDirectory() as work:
    ...     row_pass, truth = open_row(None, Path(work) / "virtual_row")
    ...     found = found_trees_table(find_trees(row_pass), truth)
    /...virtual_row/pass: 16 frames; the camera drove 2.68 m
    >>> found[["tree_id", "status", "position_m", "true_position_m"]].round(2)
                tree_id status  position_m  true_position_m
    0  virtual_row_t000  found        0.24             0.25
    1  virtual_row_t001  found        1.33             1.34
    2  virtual_row_t002  found        2.50             2.52
    """
    found = pd.DataFrame([tree.to_dict() for tree in trees]).drop(columns=["trajectory_frames"])
    if truth is not None and len(truth) == len(trees):
        found["true_position_m"] = [t["position_m"] for t in truth]
    return found


def run_row(row_pass, out: str | Path, *, method: str = "zed-single", workers: int = 2):
    """Every tree of a pass on a local Dask cluster (:func:`datr_tools.row.run.run_row`) with the
    settings saved by :func:`save_settings`; prints the dashboard's link and the time.

    Examples
    --------
    A virtual row of one tree at a tenth of the ZED X Mini's resolution on a cluster of one
    worker (starting it takes most of the few seconds); the pass also shows the tree before it,
    cut by the pass's start:

    >>> import tempfile
    >>> from pathlib import Path
    >>> from datr_tools.synth.row_pass import small_row_pass
    >>> with tempfile.TemporaryDirectory() as work:
    ...     row = small_row_pass(Path(work) / "row", 1, resolution_scale=0.1)
    ...     result = run_row(row / "pass", Path(work) / "out", workers=1)
    Dask dashboard: ...
    2 trees, 1 computed in ... s
    >>> trees = result.trees[ROW_COLUMNS]
    >>> trees["tree_id"].tolist(), [status.split(":")[0] for status in trees["status"]]
    (['row_t000', 'row_t001'], ['cut', 'warn'])
    >>> trees["position_m"].round(1).tolist(), trees["trunk_diameter_cm"].notna().tolist()  # measured?
    ([-0.4, 0.2], [False, True])
    >>> import matplotlib.pyplot as plt
    >>> plt.get_fignums()  # the row plot it saved (row_plot.png) is closed
    []
    """
    from datr_tools.row.config import RowRunConfig
    from datr_tools.row.run import run_row as run

    source = getattr(row_pass, "folder", row_pass)
    dashboard = lambda link: print("Dask dashboard:", link or "not available")
    result = run([source], out, settings(method=method), RowRunConfig(workers=workers), on_dashboard=dashboard)
    print(f"{len(result.trees)} trees, {len(result.computed)} computed in {result.seconds:.0f} s")
    return result


# --- exercises --------------------------------------------------------------------------------


def answer(question: str, value: Any, expected: Any, *, within: float = 0.0) -> Any:
    """An exercise's answer, checked: prints ``value`` beside the answer sheet's ``expected`` and
    raises AssertionError when they differ (numbers: by more than ``within``), so that running a
    notebook checks its answers against what it computes.

    Examples
    --------
    >>> answer("primary branches of at least 20 cm", 15, 15)
    primary branches of at least 20 cm: 15  (answer sheet: 15)
    15
    >>> answer("recall", 0.80, 0.893, within=0.015)
    Traceback (most recent call last):
    AssertionError: the answer to 'recall' is now 0.8, the answer sheet says 0.893
    """
    if isinstance(expected, (int, float)) and not isinstance(expected, bool):
        agrees = abs(float(value) - float(expected)) <= within
    else:
        agrees = value == expected
    shown = f"{value:.3f}" if isinstance(value, float) else str(value)
    print(f"{question}: {shown}  (answer sheet: {expected}{f' ± {within:g}' if within else ''})")
    assert agrees, f"the answer to {question!r} is now {value!r}, the answer sheet says {expected!r}"
    return value
