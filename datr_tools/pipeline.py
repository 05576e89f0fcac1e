"""The whole pipeline for one tree and for a batch: masking → reconstruction → scale retrieval
→ traits → spreadsheet, figures and digital-twin exports.

:func:`run_tree` is the one function a notebook, ``datr run`` and an orchard batch call for a
tree; :func:`run_trees` runs it over many captures, writes each tree's outputs as soon as it is
done and keeps going when one fails (its ``status`` says why).

Frames: a reconstruction comes in the capture view's camera frame (see
:mod:`datr_tools.recon.base`); the pipeline moves it to the capture view's **tree frame** (z up
from the ground plane, trunk base at the origin: :attr:`MaskedCapture.camera_to_tree`), and,
for a method whose scale is not trusted (``Reconstruction.metric`` False), scales it there by
s = H_ZED / H_rec against the masked ZED cloud (the paper's eq. 6). Traits are extracted from
that metric, tree-frame cloud.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.io.camera import transform_points
from datr_tools.mask.pipeline import MaskConfig, MaskedCapture, mask_capture
from datr_tools.recon import (
    DEFAULT_METHOD,
    Reconstruction,
    TreeCapture,
    available_methods,
    capture_sources,
    get_method,
    open_tree_captures,
    reconstruct,
)
from datr_tools.scale.retrieval import ScaleConfig
from datr_tools.skeleton.preprocess import PreprocessConfig
from datr_tools.status import Status
from datr_tools.traits.extract import ExtractionConfig, ExtractionResult, extract_traits
from datr_tools.traits.view import CameraView


def _default_extraction() -> ExtractionConfig:
    # The tree frame from masking is already z up (ground plane, camera pose or trunk axis) with
    # its origin at the trunk's base, found on the capture's own points: every method's
    # reconstruction is measured in that one frame (not re-detected, turned, questioned or moved).
    return ExtractionConfig(
        preprocess=PreprocessConfig(up_axis="+z", refine_up_to_trunk=False, check_upright=False, keep_origin=True)
    )


def _default_scale() -> ScaleConfig:
    # Both clouds are in the capture view's tree frame (z up) when the pipeline retrieves a scale.
    return ScaleConfig(reference_up_axis="+z", reconstruction_up_axis="+z")


TREE_FRAME_SCALE = _default_scale()
"""The scale retrieval's options on two clouds in the tree frame (both z up)."""


@dataclass(frozen=True)
class PipelineConfig(Config):
    """Configuration of the whole pipeline (saved as ``config.json`` next to the outputs).

    Attributes
    ----------
    method : str
        Reconstruction method (a name of :func:`datr_tools.recon.available_methods`).
    recon : Config or None
        The method's configuration; None is replaced by its defaults.
    mask : MaskConfig
    scale : ScaleConfig
        Scale retrieval for methods that are not metric; both up axes are ``+z`` because the
        clouds are in the tree frame.
    traits : ExtractionConfig
        Trait extraction; the up axis is declared ``+z`` because the tree frame is z up.
    """

    method: str = DEFAULT_METHOD
    recon: Any = None
    mask: MaskConfig = field(default_factory=MaskConfig)
    scale: ScaleConfig = field(default_factory=_default_scale)
    traits: ExtractionConfig = field(default_factory=_default_extraction)

    def __post_init__(self):
        entry = get_method(self.method)
        if self.recon is None:
            object.__setattr__(self, "recon", entry.config_type())  # frozen: filled once, at construction
        elif not isinstance(self.recon, entry.config_type):
            raise DatrInputError(
                f"method {self.method!r} takes a {entry.config_type.__name__}, got {type(self.recon).__name__}"
            )

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "recon": self.recon.to_dict(),
            "mask": self.mask.to_dict(),
            "scale": self.scale.to_dict(),
            "traits": self.traits.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str | Path | None = None) -> PipelineConfig:
        """Read a configuration (a run's ``config.json``); ``recon`` is read as the configuration
        of ``method``. Unknown keys and wrong types are refused naming the key."""
        if not isinstance(data, Mapping):
            raise DatrInputError(f"PipelineConfig must be read from an object, got {data!r}", source)
        method = data.get("method", DEFAULT_METHOD)
        if not isinstance(method, str) or method not in available_methods():
            raise DatrInputError(
                f"PipelineConfig 'method' must be one of {', '.join(sorted(available_methods()))}, got {method!r}",
                source,
            )
        recon_data = data.get("recon", {})
        if not isinstance(recon_data, Mapping):
            raise DatrInputError(f"PipelineConfig 'recon' must be an object, got {recon_data!r}", source)
        recon = get_method(method).config_type.from_dict(recon_data, source=source)
        rest = {key: value for key, value in data.items() if key not in ("method", "recon")}
        return cls(method=method, recon=recon).with_values(rest, source=source)


@dataclass(frozen=True)
class TreeResult:
    """Everything the pipeline made for one tree.

    Attributes
    ----------
    tree_id : str
    source : Path or None
        Where the capture was read from.
    masked : MaskedCapture
        The masked capture view.
    reconstruction : Reconstruction
        The method's output (capture view's camera frame).
    points_tree_m : ndarray, shape (N, 3)
        The reconstruction in the tree frame, metres (after scale retrieval where it applies).
    mesh_tree_m : (vertices (V, 3), faces (F, 3)) or None
        The method's mesh in the same frame and scale.
    scale_factor : float
        s applied to the reconstruction (1 for metric methods).
    scale_source : str
        Where the metres came from: ``"metric sensor"`` (``zed-single``, ``zed-planar``), the
        metric capture of ``mm-recon`` (:data:`METRIC_SOURCES`), or the scale retrieval with its
        factor and heights.
    extraction : ExtractionResult or None
        Traits, skeleton and trunk fit; None when trait extraction failed.
    status : Status
        ``ok``, ``warn: <warnings>`` (traits measured, with the mask's doubts
        (:class:`~datr_tools.mask.confidence.MaskConfidence`) and the quality warnings of
        :class:`~datr_tools.traits.definitions.TraitQuality`) or ``failed: <stage>: <message>``.
    seconds : dict
        Wall time per stage (``mask``, ``recon``, ``scale``, ``traits``) and ``total``.
    """

    tree_id: str
    source: Path | None
    masked: MaskedCapture
    reconstruction: Reconstruction
    points_tree_m: np.ndarray
    mesh_tree_m: tuple[np.ndarray, np.ndarray] | None
    scale_factor: float
    scale_source: str
    extraction: ExtractionResult | None
    status: Status
    seconds: dict

    @property
    def camera_to_tree(self) -> np.ndarray:
        return self.masked.camera_to_tree

    def points_world_m(self) -> np.ndarray:
        """The metric reconstruction in the world frame of the capture's camera pose (the tree
        frame of a ``datr synth`` tree): tree frame → capture camera → world."""
        tree_to_world = self.masked.camera.pose @ np.linalg.inv(self.masked.camera_to_tree)
        return transform_points(tree_to_world, self.points_tree_m)


METRIC_SOURCES = {
    "mm-recon": "metric capture (mm-recon: observed points kept as measured, generated points in the camera's metres)"
}
"""Where the metres of a metric method come from, by method; any other metric method is a ``"metric sensor"``."""


def capture_view(masked: MaskedCapture) -> CameraView:
    """What the capture camera saw (mask, depth, camera) for trait extraction in the tree frame."""
    return CameraView(masked.mask, masked.camera, masked.capture.depth_m, masked.camera_to_tree)


def _scale_to_zed(
    points_tree_m: np.ndarray, masked: MaskedCapture, config: ScaleConfig = TREE_FRAME_SCALE
) -> tuple[float, str]:
    """Scale retrieval s = H_ZED / H_rec against the masked ZED cloud, both in the tree frame (z up).

    Parameters
    ----------
    points_tree_m : ndarray, shape (N, 3)
        The reconstruction in the tree frame, in its own (not metric) unit.
    masked : MaskedCapture
        Its ``points_tree_m`` (metres) gives H_ZED.
    config : ScaleConfig
        The scale retrieval's options (both clouds are z up).

    Returns
    -------
    scale : float
        s, to multiply ``points_tree_m`` by (about the tree frame's origin, the trunk base).
    source : str
        s and the two heights it came from.
    """
    from datr_tools.scale import retrieve_scale

    result = retrieve_scale(points_tree_m, masked.points_tree_m, config=config)
    return float(result.scale), f"scale retrieval (s = H_ZED / H_rec = {result.scale:.4g}; {result.source})"


def trait_spread(samples_tree_m: list[np.ndarray]) -> dict:
    """Mean and standard deviation of trunk diameter and branch count over K samples.

    Parameters
    ----------
    samples_tree_m : list of ndarray, shape (N_k, 3)
        The samples of one reconstruction in the tree frame (metres for a metric method; the
        method's own unit, roughly metres, for one that is not).

    Returns
    -------
    dict
        ``samples``, ``failed_extractions`` and, for ``trunk_diameter_cm`` and
        ``branch_count``, ``{"mean", "std"}`` (NaN when no sample could be measured).
    """
    values: dict[str, list[float]] = {"trunk_diameter_cm": [], "branch_count": []}
    failures = 0
    for points in samples_tree_m:
        try:
            traits = extract_traits(points).traits
        except DatrInputError:
            failures += 1
            continue
        values["trunk_diameter_cm"].append(traits.trunk_diameter_cm)
        values["branch_count"].append(traits.branch_count)
    summary: dict[str, Any] = {"samples": len(samples_tree_m), "failed_extractions": failures}
    for name, found in values.items():
        found_array = np.asarray(found, float)
        summary[name] = {
            "mean": float(np.nanmean(found_array)) if len(found_array) else float("nan"),
            "std": float(np.nanstd(found_array)) if len(found_array) else float("nan"),
        }
    return summary


def sample_uncertainty(result: TreeResult) -> dict | None:
    """The spread of a reconstruction made of K > 1 samples (``mm-recon``, ``rgb-only``); None otherwise.

    Returns ``method``, ``tree_id``, ``samples``, ``traits`` (:func:`trait_spread` of the samples
    moved to the tree frame, before any scale retrieval) and ``point_spread_m`` (mean and 95th
    percentile of the per-point spread, metres).
    """
    samples, spread = result.reconstruction.samples_m, result.reconstruction.point_spread_m
    if len(samples) < 2 or spread is None:
        return None
    return {
        "method": result.reconstruction.method,
        "tree_id": result.tree_id,
        "samples": len(samples),
        "traits": trait_spread([transform_points(result.camera_to_tree, s) for s in samples]),
        "point_spread_m": {"mean": float(spread.mean()), "p95": float(np.percentile(spread, 95))},
    }


def write_sample_uncertainty(result: TreeResult, out: str | Path) -> dict[str, Path]:
    """Write :func:`sample_uncertainty` as ``out/uncertainty.json`` and the per-point spread
    (metres, one value per reconstruction point) as ``out/point_spread.npy``, atomically.

    Raises
    ------
    DatrInputError
        When the reconstruction has fewer than two samples.
    """
    from datr_tools.io.atomic import atomic_path, write_json_atomic

    summary = sample_uncertainty(result)
    if summary is None:
        raise DatrInputError(f"{result.reconstruction.method}: the uncertainty needs at least 2 samples", out)
    out = Path(out)
    record = {
        **summary,
        "point_spread_file": "point_spread.npy (per point of the reconstruction, metres; 0 for kept observed points)",
    }
    paths = {"uncertainty": write_json_atomic(out / "uncertainty.json", record)}
    spread = result.reconstruction.point_spread_m
    assert spread is not None  # sample_uncertainty needs it
    with atomic_path(out / "point_spread.npy") as tmp:
        np.save(tmp, spread)
    paths["point_spread"] = out / "point_spread.npy"
    return paths


class StageError(RuntimeError):
    """A stage of :func:`run_tree` failed; ``stage`` names it."""

    def __init__(self, stage: str, error: BaseException):
        self.stage = stage
        self.error = error
        super().__init__(f"{stage}: {error}")


def _open_one(capture: TreeCapture | str | Path) -> TreeCapture:
    if isinstance(capture, TreeCapture):
        return capture
    trees = open_tree_captures(capture)
    if len(trees) != 1:
        raise DatrInputError(f"holds {len(trees)} trees; give one tree (or use run_trees)", capture)
    return trees[0]


def reconstruct_tree(
    capture: TreeCapture | str | Path, config: PipelineConfig = PipelineConfig(), *, debug: bool = False
) -> TreeResult:
    """Masking, reconstruction and scale retrieval of one tree (no traits: ``extraction`` is None).

    Parameters are those of :func:`run_tree`. The reconstruction is moved to the tree frame; a
    method that is not metric (``Reconstruction.metric`` False, e.g. ``rgb-only``) is scaled
    there once by s = H_ZED / H_rec (:func:`_scale_to_zed`), the only scale retrieval of the
    pipeline; a metric one (``zed-single``, ``zed-planar``, ``mm-recon``) keeps its metres
    (``scale_factor`` 1, ``scale_source`` saying where they came from). A failed scale retrieval
    is reported in ``status``.
    """
    capture = _open_one(capture)
    seconds = {}
    start = time.perf_counter()
    try:
        masked = mask_capture(capture.view, config.mask, debug=debug)
    except Exception as error:
        raise StageError("mask", error) from error
    seconds["mask"] = time.perf_counter() - start
    try:
        recon = reconstruct(capture, masked, method=config.method, config=config.recon, debug=debug)
    except Exception as error:
        raise StageError("recon", error) from error
    seconds["recon"] = recon.seconds

    clock = time.perf_counter()
    points = transform_points(masked.camera_to_tree, recon.points_m)
    mesh = None
    if recon.has_mesh:
        assert recon.mesh_vertices_m is not None and recon.mesh_faces is not None  # has_mesh
        mesh = (transform_points(masked.camera_to_tree, recon.mesh_vertices_m), recon.mesh_faces)
    scale, scale_source = 1.0, METRIC_SOURCES.get(recon.method, "metric sensor")
    status = Status.ok().warned(*masked.confidence.warnings())
    if not recon.metric:  # the one place where a reconstruction is rescaled
        try:
            scale, scale_source = _scale_to_zed(points, masked, config.scale)
        except Exception as error:
            scale_source, status = "scale retrieval failed (not metric)", Status.failure("scale", str(error))
        points = points * scale
        mesh = None if mesh is None else (mesh[0] * scale, mesh[1])
    seconds["scale"] = time.perf_counter() - clock
    seconds["total"] = time.perf_counter() - start
    return TreeResult(
        tree_id=capture.tree_id,
        source=capture.source,
        masked=masked,
        reconstruction=recon,
        points_tree_m=points,
        mesh_tree_m=mesh,
        scale_factor=scale,
        scale_source=scale_source,
        extraction=None,
        status=status,
        seconds=seconds,
    )


def run_tree(
    capture: TreeCapture | str | Path, config: PipelineConfig = PipelineConfig(), *, debug: bool = False
) -> TreeResult:
    """Run the pipeline on one tree: masking → reconstruction → scale retrieval → traits.

    Parameters
    ----------
    capture : TreeCapture, str or Path
        The tree (:func:`datr_tools.recon.open_tree_captures`), or a path holding exactly one
        tree: a ``datr synth`` tree folder or a DATR release frame.
    config : PipelineConfig
    debug : bool
        Keep each stage's intermediate images and arrays (mask stages, reconstruction, skeleton).

    Returns
    -------
    TreeResult
        A failure of scale retrieval or trait extraction is reported in ``status`` (the
        reconstruction is kept).

    Raises
    ------
    StageError
        When masking or reconstruction fails (nothing to keep); ``stage`` is ``"mask"`` or
        ``"recon"``.
    """
    return measure_tree(reconstruct_tree(capture, config, debug=debug), config, debug=debug)


def measure_tree(result: TreeResult, config: PipelineConfig = PipelineConfig(), *, debug: bool = False) -> TreeResult:
    """Trait extraction on a reconstructed tree (:func:`reconstruct_tree`), the last stage of
    :func:`run_tree`: ``extraction`` filled in, a failure reported in ``status``."""
    if result.status.failed:
        return dataclasses.replace(result, seconds={**result.seconds, "traits": 0.0})
    clock = time.perf_counter()
    extraction, status = None, result.status
    try:
        extraction = extract_traits(
            result.points_tree_m, config=config.traits, view=capture_view(result.masked), debug=debug
        )
        assert extraction.traits.quality is not None  # measured traits carry their quality
        status = status.warned(*extraction.traits.quality.warnings)
    except Exception as error:
        status = Status.failure("traits", str(error))
    traits_seconds = time.perf_counter() - clock
    seconds = {**result.seconds, "traits": traits_seconds, "total": result.seconds["total"] + traits_seconds}
    return dataclasses.replace(result, extraction=extraction, status=status, seconds=seconds)


@dataclass(frozen=True)
class TreeOutcome:
    """One tree of a batch: its id, source, status, result (when it got that far) and files."""

    tree_id: str
    source: Path | None
    status: Status
    result: TreeResult | None = None
    outputs: dict = field(default_factory=dict)


def failure_status(error: BaseException) -> Status:
    """``failed: <stage>: <message>`` for an exception out of :func:`run_tree` or a reader."""
    if isinstance(error, StageError):
        return Status.failure(error.stage, str(error.error))
    if isinstance(error, DatrInputError):
        return Status.failure("input", str(error))
    return Status.failure(type(error).__name__, str(error))


def iter_tree_sources(paths: Iterable[str | Path]):
    """(tree_id, source, opener, target) for every tree in ``paths`` (``target``: its
    ``target.json`` entry as a dict, empty without one); a path that is not a capture gives one
    entry whose opener raises its error (so a batch reports it and goes on)."""
    for path in paths:
        try:
            sources = capture_sources(path)
        except DatrInputError as error:
            yield Path(path).name or str(path), Path(path), _raiser(error), {}
            continue
        for tree_id, source, view, trajectory in sources:
            try:
                hint = view.target_hint()
            except DatrInputError as error:
                yield tree_id, source, _raiser(error), {}
                continue
            opener = lambda t=tree_id, s=source, v=view, tr=trajectory: TreeCapture(t, v.load(), tr, s)
            yield tree_id, source, opener, {} if hint is None else hint.to_dict()


def _raiser(error: BaseException):
    def opener():
        raise error

    return opener


def write_reconstruction(result: TreeResult, folder: str | Path, *, mask_outputs: bool = True) -> dict[str, Path]:
    """Write a tree's reconstruction (and its masking outputs) into ``folder``, atomically.

    Files: ``reconstruction.ply`` (tree frame: metres, z up, trunk base at the origin),
    ``reconstruction_mesh.ply`` where the method made a mesh, ``reconstruction.json`` (method
    and its configuration, scale factor and source, the camera-to-tree transform and the capture
    pose, so the cloud can be put back in the camera or world frame), and with ``mask_outputs``
    the masking stage's files in ``mask/`` (:func:`datr_tools.mask.pipeline.save_masked_capture`).

    Returns
    -------
    dict of str to Path
    """
    from datr_tools.io.atomic import write_json_atomic
    from datr_tools.io.clouds import write_cloud, write_mesh
    from datr_tools.mask.pipeline import save_masked_capture

    folder = Path(folder)
    paths = {"reconstruction": write_cloud(folder / "reconstruction.ply", result.points_tree_m)}
    if result.mesh_tree_m is not None:
        import trimesh

        vertices, faces = result.mesh_tree_m
        paths["mesh"] = write_mesh(folder / "reconstruction_mesh.ply", trimesh.Trimesh(vertices, faces, process=False))
    if mask_outputs:
        paths.update({f"mask_{key}": path for key, path in save_masked_capture(result.masked, folder / "mask").items()})
    paths["reconstruction_json"] = write_json_atomic(
        folder / "reconstruction.json",
        {
            "tree_id": result.tree_id,
            "source": None if result.source is None else str(result.source),
            "method": result.reconstruction.method,
            "method_config": result.reconstruction.config,
            "metric_as_reconstructed": result.reconstruction.metric,
            "scale_factor": result.scale_factor,
            "scale_source": result.scale_source,
            "frame": "tree frame of the capture view: metres, z up (ground plane), trunk base at the origin",
            "camera_to_tree": result.camera_to_tree,
            "camera_pose": result.masked.camera.pose,
            "points": int(len(result.points_tree_m)),
            "status": str(result.status),
            "seconds": result.seconds,
        },
    )
    return paths


def write_tree_outputs(result: TreeResult, folder: str | Path) -> dict[str, Path]:
    """Everything of one tree into ``folder``: the reconstruction (:func:`write_reconstruction`),
    the traits (``traits.json``), the QSM export (``qsm/``: cylinder meshes PLY/OBJ/GLB, the
    cylinder table, the skeleton JSON and PLY; :func:`datr_tools.export.export_qsm`) and the
    one-page figure ``summary.png`` (input, mask, reconstruction, skeleton with traits)."""
    from datr_tools.export import export_qsm
    from datr_tools.export.figures import tree_sheet_figure
    from datr_tools.io.atomic import write_json_atomic

    folder = Path(folder)
    paths = write_reconstruction(result, folder)
    if result.extraction is not None:
        paths["traits"] = write_json_atomic(folder / "traits.json", result.extraction.traits.to_dict())
        paths.update(export_qsm(result.extraction.skeleton, folder / "qsm"))
    tree_sheet_figure(result, path=folder / "summary.png")
    paths["figure"] = folder / "summary.png"
    return paths


TABLE_NAMES = ("traits.xlsx", "traits.csv")


def _trait_record(outcome: TreeOutcome):
    """The spreadsheet record of a tree (:class:`datr_tools.export.TreeRecord`); NaN traits when
    its traits could not be extracted, so that it still has its row and status."""
    from datr_tools.export import TreeRecord
    from datr_tools.traits.definitions import TreeTraits

    result = outcome.result
    nan = float("nan")
    if result is None or result.extraction is None:
        method = "failed" if result is None else f"{result.reconstruction.method} reconstruction; traits failed"
        return TreeRecord(
            outcome.tree_id,
            TreeTraits(nan, nan, nan, (), method=method),
            status=outcome.status,
            source_file=str(outcome.source or ""),
            scale_source="" if result is None else result.scale_source,
            scale_factor=nan if result is None else result.scale_factor,
        )
    traits = result.extraction.traits
    traits = dataclasses.replace(traits, method=f"{result.reconstruction.method} reconstruction + {traits.method}")
    units = [note for note in result.masked.capture.notes if "unit" in note] or [
        f"capture depth in metres ({result.masked.capture.depth_source})"
    ]
    return TreeRecord(
        outcome.tree_id,
        traits,
        status=outcome.status,
        source_file=str(outcome.source or ""),
        scale_source=result.scale_source,
        scale_factor=result.scale_factor,
        units_source="; ".join(units),
    )


# Written last into a tree's folder by run_trees (after its outputs and its table rows): the
# configuration and source it was made with. A folder without it is incomplete and redone.
COMPLETION_MARKER = "complete.json"


def _json_ready(value):
    import json

    return json.loads(json.dumps(value, default=str))


def finished_tree(folder: Path, source: Path | None, config: PipelineConfig, target: dict) -> dict | None:
    """The completion marker of a tree folder when it was made from ``source`` with ``config``
    and the capture's ``target.json`` entry ``target``, else None."""
    import json

    marker = folder / COMPLETION_MARKER
    try:
        saved = json.loads(marker.read_text())
    except (OSError, ValueError):
        return None
    if (
        not isinstance(saved, dict)
        or not isinstance(saved.get("source"), str)
        or Path(saved["source"]).resolve() != Path(str(source)).resolve()  # the same capture, however named
        or saved.get("config") != _json_ready(config.to_dict())
        or saved.get("target", {}) != target
    ):
        return None
    return saved


def run_trees(
    captures: Iterable[str | Path],
    out: str | Path,
    config: PipelineConfig = PipelineConfig(),
    *,
    progress: bool = True,
    tables: tuple[str, ...] = TABLE_NAMES,
    resume: bool = True,
) -> list[TreeOutcome]:
    """Run the pipeline on every tree of ``captures`` and write everything into ``out``.

    Per tree ``out/<tree_id>/`` (:func:`write_tree_outputs`); for the batch ``out/traits.xlsx``
    and ``out/traits.csv`` (+ ``traits_branches.csv``, ``traits_run.json``) with a ``status``
    column, and ``out/config.json``. Tables are updated after every tree, so an interrupted run
    keeps what it finished. A tree that fails (unreadable capture, masking, reconstruction,
    scale or traits) gets ``status = "failed: <stage>: <reason>"`` and the others go on.

    Parameters
    ----------
    captures : iterable of path
        ``datr synth`` tree folders, DATR frame folders (``color/``, ``point/``) or RGB frames.
    out : path
    config : PipelineConfig
    progress : bool
        Show a progress bar over the trees (tqdm).
    tables : tuple of str
        Spreadsheet names to write in ``out`` (``.xlsx`` and/or ``.csv``).
    resume : bool
        Skip a tree whose folder holds the completion marker (``complete.json``, written after
        its outputs and table rows) of the same source and configuration; its rows stay in the
        tables. False recomputes every tree. A tree folder without the marker (a run killed
        while writing it) is redone.

    Returns
    -------
    list of TreeOutcome
    """
    from tqdm.auto import tqdm  # a progress bar widget in Jupyter, text in a terminal

    from datr_tools.io.atomic import write_json_atomic

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "config.json", config.to_dict())
    outcomes: list[TreeOutcome] = []
    seen: dict[str, int] = {}
    sources = list(iter_tree_sources(captures))
    for tree_id, source, opener, target in tqdm(sources, desc="trees", unit="tree", disable=not progress):
        seen[tree_id] = seen.get(tree_id, 0) + 1
        if seen[tree_id] > 1:  # two captures with one name (e.g. two DATR folders called the same)
            tree_id = f"{tree_id}_{seen[tree_id]}"
        finished = finished_tree(out / tree_id, source, config, target) if resume else None
        if finished is not None and all((out / name).exists() for name in tables):
            status = Status.parse(str(finished.get("status", "ok")))
            outcomes.append(TreeOutcome(tree_id, source, status, None, {"kept": out / tree_id / COMPLETION_MARKER}))
            continue
        (out / tree_id / COMPLETION_MARKER).unlink(missing_ok=True)
        outcomes.append(_run_and_write(tree_id, source, opener, out, config))
        _record_tree(outcomes[-1], target, out, config, tables)
    return outcomes


def _run_and_write(tree_id: str, source, opener, out: Path, config: PipelineConfig) -> TreeOutcome:
    """One tree through :func:`run_tree` and :func:`write_tree_outputs`; a failure becomes its status."""
    result = None
    try:
        result = run_tree(opener(), config)
        return TreeOutcome(tree_id, source, result.status, result, write_tree_outputs(result, out / tree_id))
    except Exception as error:
        failure = failure_status(error) if result is None else Status.failure("outputs", str(error))
        return TreeOutcome(tree_id, source, failure, result)


def _record_tree(
    outcome: TreeOutcome, target: dict, out: Path, config: PipelineConfig, tables: tuple[str, ...]
) -> None:
    """A tree's rows in the batch's tables, then (unless it failed) its completion marker."""
    from datr_tools.export import write_trait_tables
    from datr_tools.io.atomic import write_json_atomic

    for name in tables:
        write_trait_tables(
            [_trait_record(outcome)],
            out / name,
            config=config.to_dict(),
            run_info={"command": "datr run", "method": config.method},
        )
    if not outcome.status.failed:
        marker = {"source": str(outcome.source), "status": str(outcome.status), "config": _json_ready(config.to_dict())}
        write_json_atomic(out / outcome.tree_id / COMPLETION_MARKER, {**marker, "target": target})
