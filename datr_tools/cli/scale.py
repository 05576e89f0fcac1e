"""``datr scale``: make a reconstruction metric with the ZED cloud's tree height (s = H_ZED / H_rec)."""

from __future__ import annotations

from datr_tools.skeleton.preprocess import UP_AXIS_CHOICES


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "scale",
        help="scale retrieval: s = H_ZED / H_rec, applied to a reconstruction",
        description=(
            "Scale a reconstruction (cloud or mesh, any units) to metres by the ratio of the tree's height in a "
            "reference cloud (the ZED cloud of the frame) to its height in the reconstruction (DATR eq. 6). Writes "
            "SCALED (a mesh stays a mesh when SCALED has a mesh suffix) and SCALED.scale.json with the factor, the "
            "heights and how the up axes were found."
        ),
    )
    parser.add_argument(
        "reconstruction", metavar="RECON", help="reconstruction: PLY/OBJ/GLB/STL mesh or PLY/PCD/XYZ/LAS/E57/NPY cloud"
    )
    parser.add_argument(
        "--reference", required=True, metavar="ZED_CLOUD", help="the metric reference cloud (e.g. the ZED point cloud)"
    )
    parser.add_argument(
        "--out", required=True, metavar="SCALED", help="output: .ply/.obj/.glb/.stl (mesh input) or .ply/.xyz/.npy"
    )
    parser.add_argument(
        "--reference-units", choices=("mm", "cm", "m"), help="units of the reference when the file does not state them"
    )
    parser.add_argument(
        "--units", choices=("mm", "cm", "m"), help="units of the reconstruction (optional: the scale absorbs them)"
    )
    parser.add_argument(
        "--reference-up",
        default="auto",
        choices=UP_AXIS_CHOICES,
        help="up axis of the reference (-y for a camera-frame cloud)",
    )
    parser.add_argument("--up", default="auto", choices=UP_AXIS_CHOICES, help="up axis of the reconstruction")
    parser.set_defaults(handler=run)


def run(args) -> int:
    from pathlib import Path

    from datr_tools.errors import DatrInputError
    from datr_tools.io.clouds import MESH_SUFFIXES, is_mesh_file
    from datr_tools.scale import ScaleConfig, scale_file

    clouds = (".ply", ".xyz", ".txt", ".npy")
    writable = sorted(set(MESH_SUFFIXES) | set(clouds)) if is_mesh_file(args.reconstruction) else clouds
    if Path(args.out).suffix.lower() not in writable:
        raise DatrInputError(f"--out must end in one of {', '.join(writable)}", args.out)
    config = ScaleConfig(reference_up_axis=args.reference_up, reconstruction_up_axis=args.up)
    result = scale_file(
        args.reconstruction,
        args.reference,
        args.out,
        units=args.units,
        reference_units=args.reference_units,
        config=config,
    )
    print(
        f"s = {result.scale:.6g}  (H_ref {result.h_reference_m:.3f} m / H_rec {result.h_reconstruction_m:.4g}; "
        f"reference up: {result.reference_up_source}; reconstruction up: {result.reconstruction_up_source})"
    )
    print(f"wrote {args.out} and {args.out}.scale.json")
    return 0
