"""``datr traits``: trait extraction from clouds or meshes into a spreadsheet (and digital twins)."""

from __future__ import annotations

from pathlib import Path

from datr_tools.skeleton.preprocess import UP_AXIS_CHOICES


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "traits",
        help="extract tree traits from point clouds or meshes into traits.xlsx / traits.csv",
        description=(
            "Extract trunk diameter, primary branch count, height and per-branch traits from each INPUT (one tree "
            "per file: PLY/PCD/XYZ/TXT/LAS/LAZ/E57/NPY clouds, OBJ/PLY/GLB/STL meshes) and write or update the "
            "spreadsheet OUT (.xlsx: sheets trees, branches, variables, run; .csv: the tree table, "
            "OUT_branches.csv and OUT_run.json). Rows of trees already in OUT are updated by tree_id. A file "
            "INPUT.scale.json written by `datr scale` supplies the scale_source and scale_factor columns."
        ),
    )
    parser.add_argument("inputs", nargs="+", metavar="INPUT", help="tree clouds or meshes")
    parser.add_argument("--out", required=True, help="traits.xlsx or traits.csv")
    parser.add_argument(
        "--units", choices=("mm", "cm", "m"), help="units of the inputs when the files do not state them"
    )
    parser.add_argument("--tree-id", help="tree_id of the single INPUT (default: the file stem)")
    parser.add_argument("--date", default="", help="capture date (ISO); default: today")
    parser.add_argument(
        "--up",
        default="auto",
        choices=UP_AXIS_CHOICES,
        help="up axis of the inputs (-y for camera-frame clouds); checked against the trunk, refined to its axis",
    )
    parser.add_argument(
        "--mask",
        metavar="RGBA",
        help="the frame's tree mask (an RGBA image with the mask in alpha, or a mask PNG) for a single INPUT "
        "that is a ZED cloud; default: color/<stem>.png beside point/<stem>.ply (DATR's release layout)",
    )
    parser.add_argument(
        "--config", help="an ExtractionConfig JSON (as saved in the run sheet) to use instead of the defaults"
    )
    parser.add_argument(
        "--export",
        metavar="DIR",
        help="also write each tree's digital twin (QSM mesh, skeleton JSON/PLY) to DIR/<tree_id>/",
    )
    parser.set_defaults(handler=run)


def _tree_ids(paths, tree_id):
    from datr_tools.errors import DatrInputError

    if tree_id is not None:
        if len(paths) != 1:
            raise DatrInputError("--tree-id names one tree: give a single INPUT")
        return [tree_id]
    stems = [p.stem for p in paths]
    return [f"{p.parent.name}_{p.stem}" if stems.count(p.stem) > 1 else p.stem for p in paths]


def single_view_of(points_m, path, mask_path=None):
    """The camera view of a cloud that is a ZED depth map back-projected (else None): with the
    frame's mask from ``mask_path``, or from DATR's release layout (``color/<stem>.png`` beside
    ``point/<stem>.ply``), or rebuilt from the points."""
    from datr_tools.errors import DatrInputError
    from datr_tools.io.images import read_rgb
    from datr_tools.traits.view import view_from_cloud

    if mask_path is None and path.parent.name == "point":
        sibling = path.parent.parent / "color" / f"{path.stem}.png"
        mask_path = sibling if sibling.is_file() else None
    mask = None
    if mask_path is not None:
        rgb, alpha = read_rgb(mask_path)
        mask = alpha if alpha is not None else rgb.max(axis=2) > 127
    view = view_from_cloud(points_m, mask=mask)
    if view is None and mask_path is not None and view_from_cloud(points_m) is not None:
        raise DatrInputError(f"the cloud does not project onto the mask of {mask_path}", path)
    return view


def run(args) -> int:
    """Measure every INPUT and write its row after each one (a long batch keeps what it did).

    One tree's bad input becomes its row's ``failed: input: ...`` status, an internal error its
    ``failed: internal error: ...`` status with the traceback saved; a batch goes on either way
    (a single INPUT's internal error is raised, for the command's own traceback log)."""
    import sys

    from datr_tools.errors import DatrInputError

    config, paths = _checked_options(args)
    failed = internal = 0
    for path, tree_id in zip(paths, _tree_ids(paths, args.tree_id), strict=True):
        try:
            record, result = _measured(path, tree_id, args, config)
        except DatrInputError as error:
            message = str(error) if error.path else f"{path}: {error}"
            print(f"datr traits: error: {message} (tree {tree_id})", file=sys.stderr)
            failed += 1
            if len(paths) > 1:  # a batch keeps a row for every input, with why it failed
                _write_row(args, _failed_record(args, tree_id, path, f"failed: input: {message}"), config)
            continue
        except (KeyboardInterrupt, MemoryError):
            raise
        except Exception as error:
            if len(paths) == 1:
                raise
            failed, internal = failed + 1, internal + 1
            _write_row(args, _failed_record(args, tree_id, path, _internal_error(args, path, error)), config)
            continue
        _write_row(args, record, config)
        if args.export:
            from datr_tools.export import export_qsm

            export_qsm(result.skeleton, Path(args.export) / tree_id)
        print(_summary_line(tree_id, result.traits))
    print(
        f"wrote {args.out} ({len(paths) - failed} of {len(paths)} trees)" if failed < len(paths) else "no tree measured"
    )
    return 1 if internal else 2 if failed else 0


def _checked_options(args):
    """The extraction configuration and the input paths, every option checked before any tree is
    measured (an unusable ``--out`` or ``--export`` fails now, not after the batch)."""
    import dataclasses

    from datr_tools.cli import check_output_path
    from datr_tools.errors import DatrInputError
    from datr_tools.io.json_files import read_json_object
    from datr_tools.traits.extract import ExtractionConfig

    if Path(args.out).suffix.lower() not in (".xlsx", ".csv"):
        raise DatrInputError("--out must name a .xlsx or .csv spreadsheet", args.out)
    if args.export:
        check_output_path(args.export, "folder", option="--export")
    config = ExtractionConfig()
    if args.config:
        config = ExtractionConfig.from_dict(read_json_object(args.config, what="configuration"), source=args.config)
    config = dataclasses.replace(config, preprocess=dataclasses.replace(config.preprocess, up_axis=args.up))
    paths = [Path(p) for p in args.inputs]
    if args.mask and len(paths) != 1:
        raise DatrInputError("--mask belongs to one cloud: give a single INPUT")
    return config, paths


def _measured(path: Path, tree_id: str, args, config):
    """(the tree's spreadsheet record, its extraction) for one INPUT."""
    from datr_tools.export import TreeRecord
    from datr_tools.io.clouds import TREE_SPAN_M, read_cloud
    from datr_tools.traits.extract import extract_traits

    cloud = read_cloud(path, units=args.units, plausible_span_m=TREE_SPAN_M)
    view = single_view_of(cloud.points_m, path, Path(args.mask) if args.mask else None)
    result = extract_traits(cloud.points_m, config=config, view=view, progress=_progress(tree_id, cloud))
    scale_source, scale_factor = _scale_of(path, cloud)
    assert result.traits.quality is not None  # measured traits carry their quality
    record = TreeRecord(
        tree_id,
        result.traits,
        status=result.traits.quality.status,
        source_file=str(path),
        date=args.date,
        scale_source=scale_source,
        scale_factor=scale_factor,
        units_source=f"{cloud.units} ({cloud.units_source})",
        trait_methods={"trunk_diameter_cm": result.trunk.method},
    )
    return record, result


def _scale_of(path: Path, cloud) -> tuple[str, float]:
    """(scale_source, scale_factor): from ``INPUT.scale.json`` (written by ``datr scale``) when
    there is one, else the input's own metric units."""
    from datr_tools.errors import DatrInputError
    from datr_tools.io.json_files import read_json_object

    sidecar = path.with_name(path.name + ".scale.json")
    if not sidecar.exists():
        return f"metric input ({cloud.units}, {cloud.units_source})", 1.0
    scale = read_json_object(sidecar, what="scale")
    try:
        return f"scale retrieval ({scale.get('source', '')})", float(scale.get("scale", 1.0))
    except (TypeError, ValueError):
        raise DatrInputError(f"'scale' must be a number, got {scale.get('scale')!r}", sidecar) from None


def _internal_error(args, path: Path, error: Exception) -> str:
    """A bug met on one tree of a batch: the traceback saved, a line on stderr, the row's status."""
    import sys

    from datr_tools.cli import save_traceback

    log = save_traceback(args, error)
    print(
        f"datr traits: internal error on {path}: {type(error).__name__}: {error} (traceback in {log}); going on",
        file=sys.stderr,
    )
    return f"failed: internal error: {type(error).__name__} (traceback in {log})"


def _failed_record(args, tree_id: str, path: Path, status: str):
    """The row of a batch input that could not be measured: NaN traits and why, in ``status``."""
    from datr_tools.export import TreeRecord

    return TreeRecord.failed(tree_id, status, source_file=str(path), date=args.date)


def _write_row(args, record, config) -> None:
    """One tree's rows into ``--out`` (rows of trees already there are updated by tree_id)."""
    from datr_tools.export import write_trait_tables

    write_trait_tables(
        [record],
        args.out,
        config=config.to_dict(),
        run_info={"inputs": " ".join(args.inputs), "units": args.units or "from the files"},
    )


def _summary_line(tree_id: str, traits) -> str:
    assert traits.quality is not None
    return (
        f"{tree_id}: trunk {traits.trunk_diameter_cm:.2f} ± {traits.quality.trunk_uncertainty_cm:.2f} cm "
        f"({traits.quality.trunk_estimator}), {traits.branch_count} primary branches, height {traits.tree_height_m:.2f} m"
        f"  [{traits.quality.status}]"
    )


LARGE_CLOUD_POINTS = 1_000_000


def _progress(tree_id, cloud):
    """Step lines on stderr, with the time since reading, for a cloud large enough to take a while."""
    import sys
    import time

    if len(cloud.points_m) < LARGE_CLOUD_POINTS:
        return None
    start = time.perf_counter()
    print(f"{tree_id}: read {len(cloud.points_m):,} points", file=sys.stderr, flush=True)
    return lambda line: print(f"{tree_id}: {time.perf_counter() - start:6.1f} s  {line}", file=sys.stderr, flush=True)
