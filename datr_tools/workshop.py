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
from dataclasses import dataclass, field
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

#: The one virtual tree of the workshop's story (notebooks 00–04) and the real field frame.
STORY_TREE = "r2s_4_0000"
FIELD_TREE = "field_tree"
SETTINGS_FILE = "settings.json"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def sample(*parts: str) -> Path:
    """A path in the checkout's sample data: ``sample("field_tree")``, ``sample("synth", STORY_TREE)``."""
    return sample_path(*parts)


def story_tree() -> Path:
    """The virtual tree the notebooks follow (``sample_data/synth/r2s_4_0000``)."""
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
    from datr_tools.viz.common import outputs_dir

    return outputs_dir(name)


def save_settings(tuned: Any, path: str | Path | None = None) -> Path:
    """Keep the settings of a checker (:class:`~datr_tools.viz.mask_checker.MaskChecker` or
    :class:`~datr_tools.viz.skeleton_checker.SkeletonChecker`) or a ``MaskConfig`` /
    ``ExtractionConfig`` for the batch: merged into ``settings.json`` (default: the notebooks'
    outputs folder), which :func:`settings` reads."""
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
    was saved); ``method`` chooses the reconstruction method."""
    path = Path(path).expanduser() if path is not None else _outputs() / SETTINGS_FILE
    saved = json.loads(path.read_text()) if path.exists() else {}
    config = PipelineConfig()
    if "mask" in saved:
        config = PipelineConfig(method=config.method, mask=MaskConfig.from_dict(saved["mask"], source=path))
    if "traits" in saved:
        from datr_tools.traits import ExtractionConfig

        traits = ExtractionConfig.from_dict(saved["traits"], source=path)
        config = PipelineConfig(method=config.method, mask=config.mask, traits=traits)
    if method is not None:
        config = PipelineConfig(method=method, mask=config.mask, scale=config.scale, traits=config.traits)
    return config


# --- the stages -------------------------------------------------------------------------------


def mask(tree: TreeCapture | Frames | str | Path | None, config: MaskConfig | None = None) -> MaskedCapture:
    """Mask a tree's capture view (:func:`datr_tools.mask.pipeline.mask_capture`, every step kept)."""
    return mask_capture(_tree(tree).view, config or MaskConfig(), debug=True)


def truth_mask(tree: TreeCapture | Frames | str | Path | None) -> np.ndarray | None:
    """The true tree pixels of a virtual tree's capture view (``frames/labels_0000.png``); None
    for a field frame."""
    from datr_tools.evaluate.masks import read_tree_labels

    source = _tree(tree).source
    labels = None if source is None else Path(source) / "frames" / "labels_0000.png"
    return read_tree_labels(labels) if labels is not None and labels.exists() else None


def mask_scores(masked: MaskedCapture, truth: np.ndarray) -> pd.DataFrame:
    """Tree pixels, IoU, precision, recall and thin recall after every masking step
    (:func:`datr_tools.evaluate.masks.score_mask`)."""
    from datr_tools.evaluate.masks import score_mask, thin_structure_mask

    thin = thin_structure_mask(truth)
    keep = ("iou", "precision", "recall", "thin_recall")
    rows = {}
    for name, kept in masked.stage_masks.items():
        score = vars(score_mask(kept, truth, thin=thin))
        rows[name] = {"tree pixels": int(kept.sum()), **{k: round(score[k], 3) for k in keep}}
    return pd.DataFrame(rows).T


def mask_decisions(masked: MaskedCapture) -> pd.DataFrame:
    """What each masking step decided (its ``info``: what ``datr mask`` writes to ``mask.json``)."""
    plain = lambda info: pd.Series({k: v for k, v in info.items() if not isinstance(v, (list, dict))})
    return pd.DataFrame({stage.name: plain(stage.info) for stage in masked.stages}).T.fillna("")


def mask_checker(tree: TreeCapture | Frames | str | Path | None, *, config: MaskConfig | None = None, **options):
    """The interactive mask checker (:class:`datr_tools.viz.mask_checker.MaskChecker`) on a
    tree's capture view, with its truth when the tree is virtual; ``.widget()`` shows it."""
    from datr_tools.viz.mask_checker import MaskChecker

    tree = _tree(tree)
    config = config or settings().mask
    return MaskChecker(tree.view, config=config, truth=truth_mask(tree), **options)


def reconstruct(
    tree: TreeCapture | Frames | str | Path | None, method: str = "mm-recon", *, config: PipelineConfig | None = None
) -> TreeResult:
    """Mask, reconstruct and (for a method that is not metric) scale one tree
    (:func:`datr_tools.pipeline.reconstruct_tree`, intermediate arrays kept)."""
    config = config or settings(method=method)
    if config.method != method:
        config = PipelineConfig(method=method, mask=config.mask, scale=config.scale, traits=config.traits)
    return reconstruct_tree(_tree(tree), config, debug=True)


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


def skeleton_checker(result: TreeResult, **options):
    """The interactive skeleton checker (:class:`datr_tools.viz.skeleton_checker.SkeletonChecker`)
    on a reconstructed tree, in the tree frame with its capture view; ``.widget()`` shows it."""
    from datr_tools.viz.skeleton_checker import SkeletonChecker

    config = options.pop("config", None) or settings().traits
    return SkeletonChecker(result.points_tree_m, view=capture_view(result.masked), config=config, **options)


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
    summary), a measured tree (its skeleton in 3D), a checker (its widget), a pyvista plotter."""
    from datr_tools.traits.extract import ExtractionResult

    if hasattr(thing, "widget"):
        return thing.widget(**options)
    if isinstance(thing, MaskedCapture):
        from datr_tools.viz.mask_checker import stages_figure

        return stages_figure(thing, **options)
    if isinstance(thing, TreeResult):
        if options.pop("in_3d", False) and thing.extraction is not None:
            return show(thing.extraction, **options)
        from datr_tools.export.figures import tree_sheet_figure

        return tree_sheet_figure(thing, **options)
    if isinstance(thing, ExtractionResult):
        from datr_tools.viz.common import show_plotter
        from datr_tools.viz.skeleton_checker import skeleton_plotter

        return show_plotter(skeleton_plotter(thing, **options))
    from datr_tools.viz.common import show_plotter

    return show_plotter(thing)


# --- exercises --------------------------------------------------------------------------------


def answer(question: str, value: Any, expected: Any, *, within: float = 0.0) -> Any:
    """An exercise's answer, checked: prints ``value`` beside the answer sheet's ``expected`` and
    raises AssertionError when they differ (numbers: by more than ``within``), so that running a
    notebook checks its answers against what it computes."""
    if isinstance(expected, (int, float)) and not isinstance(expected, bool):
        agrees = abs(float(value) - float(expected)) <= within
    else:
        agrees = value == expected
    shown = f"{value:.3f}" if isinstance(value, float) else str(value)
    print(f"{question}: {shown}  (answer sheet: {expected}{f' ± {within:g}' if within else ''})")
    assert agrees, f"the answer to {question!r} is now {value!r}, the answer sheet says {expected!r}"
    return value
