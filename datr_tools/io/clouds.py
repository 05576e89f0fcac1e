"""Reading point clouds and meshes with their units; writing clouds and meshes atomically.

Supported inputs: point clouds in PLY, PCD, XYZ/TXT/CSV, LAS/LAZ, E57 and NPY; meshes in OBJ,
PLY (with faces), GLB/GLTF and STL, which are sampled uniformly on their surface.

Units rule (explicit, never a silent guess): a declared unit (``units="mm"``) wins; otherwise the
unit comes from the file — a ``units <u>`` comment in a PLY/PCD/XYZ/OBJ header (the way
:func:`write_cloud` records it), the linear unit of a LAS/LAZ coordinate system, or the format
itself where its specification fixes one (E57 and glTF/GLB are metres). With neither,
:func:`read_cloud` raises :class:`~datr_tools.errors.DatrInputError` asking for the unit. How the
unit was found is reported in :attr:`Cloud.units_source`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.atomic import atomic_path

METRES_PER_UNIT = {"m": 1.0, "cm": 0.01, "mm": 0.001}
_UNIT_WORDS = {
    "m": "m",
    "meter": "m",
    "meters": "m",
    "metre": "m",
    "metres": "m",
    "cm": "cm",
    "centimeter": "cm",
    "centimeters": "cm",
    "centimetre": "cm",
    "centimetres": "cm",
    "mm": "mm",
    "millimeter": "mm",
    "millimeters": "mm",
    "millimetre": "mm",
    "millimetres": "mm",
}
POINT_SUFFIXES = (".ply", ".pcd", ".xyz", ".txt", ".csv", ".las", ".laz", ".e57", ".npy")
MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".stl")
_UNITS_COMMENT = re.compile(r"\bunits?\b\s*[:=]?\s*([a-z]+)", re.IGNORECASE)


@dataclass(frozen=True)
class Cloud:
    """A point cloud in metres with where it came from.

    Attributes
    ----------
    points_m : ndarray, shape (N, 3), float64
        Points in metres, in the file's own frame (no re-orientation).
    units : str
        Unit of the file's coordinates (``"m"``, ``"cm"`` or ``"mm"``).
    units_source : str
        How ``units`` was found, in words (``"declared"``, ``"PLY header comment"``...).
    source : Path or None
        The file read.
    from_mesh : bool
        True when the points were sampled on a mesh surface.
    colors : ndarray, shape (N, 3), float64 in [0, 1], or None
    """

    points_m: np.ndarray
    units: str
    units_source: str
    source: Path | None = None
    from_mesh: bool = False
    colors: np.ndarray | None = None


def parse_units(units: str | None) -> str | None:
    """Normalise a unit name (``"millimetres"`` -> ``"mm"``); None stays None."""
    if units is None:
        return None
    unit = _UNIT_WORDS.get(str(units).strip().lower())
    if unit is None:
        raise DatrInputError(f"unknown unit {units!r}: use m, cm or mm")
    return unit


_UNITS_LINE = re.compile(r"^(?:comment|#)\s*units?\s*[:=]?\s*(\S+)\s*$", re.IGNORECASE)


def _units_from_comments(lines: list[str], path: Path | None = None) -> str | None:
    for line in lines:
        match = _UNITS_COMMENT.search(line)
        if match and match.group(1).lower() in _UNIT_WORDS:
            return _UNIT_WORDS[match.group(1).lower()]
        whole = _UNITS_LINE.match(line)
        if whole:  # a line that is only a unit declaration, with a unit we do not know
            raise DatrInputError(
                f"the header declares an unknown unit {whole.group(1)!r} ({line!r}): use m, cm or mm", path
            )
    return None


def _text_header(path: Path, *, end: bytes | None, comment: bytes, limit: int = 200) -> list[str]:
    """Comment lines at the top of a text-headed file (PLY up to ``end_header``, others ``#``)."""
    lines = []
    with open(path, "rb") as handle:
        for _ in range(limit):
            raw = handle.readline()
            if not raw:
                break
            if end is not None and raw.strip() == end:
                break
            stripped = raw.strip()
            if stripped.startswith(comment):
                lines.append(stripped.decode("utf-8", "replace"))
            elif end is None and stripped and not stripped.startswith(b"#"):
                break
    return lines


def _ply_has_faces(path: Path) -> bool:
    with open(path, "rb") as handle:
        for _ in range(200):
            line = handle.readline().strip()
            if not line or line == b"end_header":
                break
            parts = line.split()
            if len(parts) == 3 and parts[0] == b"element" and parts[1] == b"face":
                try:
                    return int(parts[2]) > 0
                except ValueError:
                    raise DatrInputError(
                        f"PLY header: element count {parts[2].decode('ascii', 'replace')!r} is not a number", path
                    ) from None
    return False


_PLY_TYPE_BYTES = {
    "char": 1,
    "uchar": 1,
    "int8": 1,
    "uint8": 1,
    "short": 2,
    "ushort": 2,
    "int16": 2,
    "uint16": 2,
    "int": 4,
    "uint": 4,
    "int32": 4,
    "uint32": 4,
    "float": 4,
    "float32": 4,
    "double": 8,
    "float64": 8,
}


def check_ply_body(path: str | Path) -> None:
    """Refuse a PLY file whose body holds fewer vertices than its header declares.

    A truncated binary PLY is otherwise read with the missing vertices as (0, 0, 0) points.
    For a binary body the vertex block's size in bytes is checked (elements before it of fixed
    row size included); for an ASCII body, the number of lines.

    Raises
    ------
    DatrInputError
        Naming the file, the vertices declared and what the file holds.
    """
    path = Path(path)
    file_format, elements, body_start = _ply_header(path)
    names = [name for name, _, _ in elements]
    if "vertex" not in names:
        return
    vertices = elements[names.index("vertex")][1]
    if file_format == "ascii":
        with open(path, "rb") as handle:
            handle.seek(body_start)
            lines = sum(1 for line in handle if line.strip())
        before = sum(count for _, count, _ in elements[: names.index("vertex")])
        if lines < before + vertices:
            raise DatrInputError(
                f"truncated PLY: the header declares {vertices} vertices, the body holds "
                f"{max(lines - before, 0)} lines of them",
                path,
            )
        return
    rows = [(count, row) for _, count, row in elements[: names.index("vertex") + 1]]
    if any(row is None for _, row in rows):
        return  # a list property (variable row size) up to the vertices: the body's size is not known
    sizes = [count * row for count, row in rows]
    held = path.stat().st_size - body_start
    if held < sum(sizes):
        row = elements[names.index("vertex")][2]
        complete = max(held - sum(sizes[:-1]), 0) // row if row else 0
        raise DatrInputError(
            f"truncated PLY: the header declares {vertices} vertices, the file holds {complete} "
            f"({held} of {sum(sizes)} body bytes)",
            path,
        )


def _ply_header(path: Path) -> tuple[str | None, list[list[Any]], int]:
    """(format, elements as [name, count, row size in bytes or None past a list property], the
    body's offset) of a PLY file's header."""
    with open(path, "rb") as handle:
        if handle.readline().strip() != b"ply":
            raise DatrInputError("not a PLY file (no 'ply' magic)", path)
        file_format = None
        elements: list[list[Any]] = []
        for _ in range(10_000):
            line = handle.readline()
            if not line:
                raise DatrInputError("PLY header has no end_header line", path)
            parts = line.decode("ascii", "replace").split()
            if not parts or parts[0] in ("comment", "obj_info"):
                continue
            if parts[0] == "end_header":
                break
            if parts[0] == "format" and len(parts) >= 2:
                file_format = parts[1]
            elif parts[0] == "element" and len(parts) == 3:
                try:
                    elements.append([parts[1], int(parts[2]), 0])
                except ValueError:
                    raise DatrInputError(f"PLY header: element count {parts[2]!r} is not a number", path) from None
            elif parts[0] == "property" and elements:
                _add_property(elements[-1], parts, line, path)
        return file_format, elements, handle.tell()


def _add_property(element: list[Any], parts: list[str], line: bytes, path: Path) -> None:
    """Add a property line's size to its element's row size (a list property has no fixed size:
    the size check stops before its element)."""
    if len(parts) < 3 or (parts[1] == "list" and len(parts) < 5):
        raise DatrInputError(f"PLY header: malformed property line {line.decode('ascii', 'replace').strip()!r}", path)
    element[2] = None if parts[1] == "list" or element[2] is None else element[2] + _PLY_TYPE_BYTES.get(parts[1], 0)


def check_las_header(path: str | Path) -> None:
    """Refuse a LAS/LAZ file whose header does not fit the file (sizes, offsets, record counts)
    before laspy reads it: laspy trusts the header and loops for a long time on a corrupt one.

    Raises
    ------
    DatrInputError
        Naming the file and the header field that does not fit.
    """
    import struct

    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as handle:
        head = handle.read(375)
    if len(head) < 227 or head[:4] != b"LASF":
        raise DatrInputError("not a LAS/LAZ file (no 'LASF' signature, or a header shorter than 227 bytes)", path)
    major, minor = head[24], head[25]
    header_size, point_offset, n_vlrs = struct.unpack("<HII", head[94:104])
    point_format, record_length, legacy_count = head[104] & 0x3F, *struct.unpack("<HI", head[105:111])
    count = legacy_count
    if (major, minor) >= (1, 4) and len(head) >= 255:
        count = max(count, struct.unpack("<Q", head[247:255])[0])
    problems = []
    if major != 1 or minor > 4:
        problems.append(f"version {major}.{minor} is not LAS 1.0-1.4")
    if not 227 <= header_size <= point_offset <= size:
        problems.append(
            f"header size {header_size} and point data offset {point_offset} do not fit a file of {size} bytes"
        )
    if n_vlrs * 54 > max(point_offset - header_size, 0):
        problems.append(f"{n_vlrs} variable-length records do not fit before the point data")
    if point_format > 10 or record_length == 0:
        problems.append(f"point format {point_format} with {record_length}-byte records is not valid")
    compressed = path.suffix.lower() == ".laz" or bool(head[104] & 0x80)
    if not compressed and count * record_length > size - point_offset:
        problems.append(
            f"{count} points of {record_length} bytes do not fit in {size - point_offset} bytes of point data"
        )
    if problems:
        raise DatrInputError(f"corrupt LAS/LAZ header: {'; '.join(problems)}", path)


def _las_units(path: Path) -> str | None:
    import laspy

    check_las_header(path)
    try:
        with laspy.open(path) as reader:
            vlrs = list(reader.header.vlrs) + list(getattr(reader, "evlrs", None) or [])
    except Exception as error:  # laspy raises many types on a corrupt file
        raise DatrInputError(f"cannot read the LAS/LAZ file ({type(error).__name__}: {error})", path) from None
    for vlr in vlrs:
        text = ""
        for attribute in ("string", "wkt"):
            value = getattr(vlr, attribute, None)
            if isinstance(value, bytes):
                value = value.decode("utf-8", "replace")
            if isinstance(value, str):
                text += value
        match = re.search(r'(?:LENGTH)?UNIT\["([^"]+)"', text)
        if match:
            name = match.group(1).lower()
            if name in ("metre", "meter", "m"):
                return "m"
            raise DatrInputError(f"LAS coordinate unit {match.group(1)!r} is not supported: declare the unit", path)
    return None


def _read_points(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Raw coordinates (N, 3) and colours (N, 3) or None of a point-cloud file."""
    suffix = path.suffix.lower()
    if suffix in (".ply", ".pcd"):
        import open3d as o3d

        if suffix == ".ply":
            check_ply_body(path)
        cloud = o3d.io.read_point_cloud(str(path))  # type: ignore[arg-type]  # open3d's stub says PathLike; str is accepted
        colors = np.asarray(cloud.colors) if cloud.has_colors() else None
        return np.asarray(cloud.points), colors
    if suffix in (".xyz", ".txt", ".csv"):
        import warnings

        try:
            with warnings.catch_warnings():  # an empty file: "input contained no data" (refused below as empty)
                warnings.simplefilter("ignore", UserWarning)
                data = np.loadtxt(path, comments="#", delimiter="," if suffix == ".csv" else None, ndmin=2)
        except ValueError as error:
            raise DatrInputError(f"cannot parse numbers ({error})", path) from None
        if data.size and data.shape[1] < 3:
            raise DatrInputError(f"needs at least 3 columns (x y z), found {data.shape[1]}", path)
        colors = data[:, 3:6] / (255.0 if data[:, 3:6].max(initial=0) > 1 else 1.0) if data.shape[1] >= 6 else None
        return data[:, :3], colors
    if suffix in (".las", ".laz"):
        import laspy

        check_las_header(path)
        try:
            las = laspy.read(path)
            return np.stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)], axis=1), None
        except Exception as error:  # laspy raises many types on a corrupt file
            raise DatrInputError(f"cannot read the LAS/LAZ file ({type(error).__name__}: {error})", path) from None
    if suffix == ".e57":
        import pye57

        try:
            e57 = pye57.E57(str(path))
            scans = [e57.read_scan(i, ignore_missing_fields=True) for i in range(e57.scan_count)]
            points = (
                np.concatenate([np.stack([s["cartesianX"], s["cartesianY"], s["cartesianZ"]], axis=1) for s in scans])
                if scans
                else np.zeros((0, 3))
            )
        except Exception as error:  # libE57 raises its own types on a corrupt file
            raise DatrInputError(f"cannot read the E57 file ({type(error).__name__}: {error})", path) from None
        return points, None
    if suffix == ".npy":
        try:
            data = np.load(path, allow_pickle=False)
        except Exception as error:  # a corrupt header, a truncated body, pickled objects
            raise DatrInputError(f"cannot read the NPY file ({type(error).__name__}: {error})", path) from None
        if not isinstance(data, np.ndarray) or data.ndim != 2 or data.shape[1] < 3:
            raise DatrInputError(f"NPY cloud must have shape (N, 3), got {getattr(data, 'shape', None)}", path)
        if data.dtype.kind not in "iuf":
            raise DatrInputError(f"NPY cloud must hold numbers, got dtype {data.dtype}", path)
        return data[:, :3].astype(np.float64), None
    raise DatrInputError(
        f"unsupported file type {suffix!r}: use one of {', '.join(sorted(set(POINT_SUFFIXES + MESH_SUFFIXES)))}", path
    )


def read_mesh(path: str | Path):
    """A mesh file as a single :class:`trimesh.Trimesh` (scenes are concatenated)."""
    import trimesh

    path = Path(path)
    if not path.exists():
        raise DatrInputError("file not found", path)
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as error:  # trimesh raises many types on corrupt files
        raise DatrInputError(f"cannot read mesh ({error})", path) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise DatrInputError("mesh has no faces", path)
    return mesh


def _stated_units(path: Path) -> tuple[str | None, str]:
    """The unit a file states (or None) and where it states it, in words."""
    suffix = path.suffix.lower()
    if suffix in (".glb", ".gltf"):
        return "m", "glTF specification (metres)"
    if suffix == ".e57":
        return "m", "E57 specification (coordinates in metres)"
    if suffix == ".ply":
        return _units_from_comments(
            _text_header(path, end=b"end_header", comment=b"comment"), path
        ), "PLY header comment"
    if suffix in (".pcd", ".xyz", ".txt", ".csv", ".obj"):
        return _units_from_comments(
            _text_header(path, end=None, comment=b"#"), path
        ), f"{suffix[1:].upper()} header comment"
    if suffix in (".las", ".laz"):
        return _las_units(path), "LAS coordinate system"
    return None, f"{suffix[1:].upper()} (no unit metadata)"


def stated_units(path: str | Path) -> str | None:
    """The unit a cloud or mesh file states for its coordinates (``"m"``, ``"cm"``, ``"mm"``), or None."""
    path = Path(path)
    if not path.exists():
        raise DatrInputError("file not found", path)
    if not path.is_file():
        raise DatrInputError("is a folder, not a cloud or mesh file", path)
    return _stated_units(path)[0]


def is_mesh_file(path: str | Path) -> bool:
    """True for files read as meshes (OBJ, GLB, GLTF, STL, and PLY files with faces)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".ply":
        return path.is_file() and _ply_has_faces(path)
    return suffix in MESH_SUFFIXES


def read_cloud(
    path: str | Path,
    *,
    units: str | None = None,
    mesh_points: int = 200_000,
    seed: int = 0,
    plausible_span_m: tuple[float, float] | None = None,
) -> Cloud:
    """Read a point cloud or a mesh (sampled to points) and convert it to metres.

    Parameters
    ----------
    path : str or Path
        A point cloud (PLY, PCD, XYZ/TXT/CSV, LAS/LAZ, E57, NPY) or a mesh (OBJ, PLY with faces,
        GLB/GLTF, STL).
    units : {"m", "cm", "mm"}, optional
        Unit of the file's coordinates. When omitted it must come from the file (see the
        module docstring); a declared unit overrides the file's, and the override is reported.
    mesh_points : int
        Number of points sampled uniformly (by area) on a mesh surface.
    seed : int
        Seed of the mesh sampling.
    plausible_span_m : (float, float), optional
        The range of the cloud's largest extent (metres) that fits what the file should hold
        (:data:`TREE_SPAN_M` for one tree); outside it the unit is taken as wrong and refused.

    Returns
    -------
    Cloud
        Points in metres, the unit and how it was found.

    Raises
    ------
    DatrInputError
        Missing or unreadable file, unknown unit, non-finite coordinates, coordinates beyond
        ``MAX_COORDINATE_M``, an extent outside ``plausible_span_m``, empty or degenerate (fewer
        than 10 points, or all points on a line) cloud.

    Examples
    --------
    A bundled synthetic tree's mesh sampled to points (the tree stands 2.87 m tall), and DATR's
    field cloud, whose PLY states no unit (the camera's depths are in millimetres):

    >>> import numpy as np
    >>> from datr_tools.sample_data import sample_path
    >>> tree = read_cloud(sample_path("synth", "r2s_4_0000", "tree.ply"), units="m", mesh_points=10_000)
    >>> tree.points_m.shape, tree.from_mesh, round(float(np.ptp(tree.points_m[:, 2])), 2)
    ((10000, 3), True, 2.87)
    >>> read_cloud(sample_path("field_tree", "point", "frame_00001.ply"))
    Traceback (most recent call last):
    ...
    datr_tools.errors.DatrInputError: ...frame_00001.ply: the file does not state its units: declare them ...
    >>> field = read_cloud(sample_path("field_tree", "point", "frame_00001.ply"), units="mm")
    >>> len(field.points_m), field.units_source, round(float(np.median(field.points_m[:, 2])), 2)
    (110875, 'declared', 1.41)
    """
    path = Path(path)
    declared = parse_units(units)
    if not path.exists():
        raise DatrInputError("file not found", path)
    if not path.is_file():
        raise DatrInputError("is a folder, not a cloud or mesh file", path)
    file_units, where = _stated_units(path)
    from_mesh = is_mesh_file(path)
    if from_mesh:
        import trimesh

        raw, _ = trimesh.sample.sample_surface(read_mesh(path), int(mesh_points), seed=seed)
        colors = None
    else:
        raw, colors = _read_points(path)
    if declared is not None:
        unit = declared
        units_source = (
            "declared" if file_units in (None, declared) else f"declared (overrides {file_units} from the {where})"
        )
    elif file_units is not None:
        unit, units_source = file_units, where
    else:
        raise DatrInputError("the file does not state its units: declare them (units='m'|'cm'|'mm', or --units)", path)
    raw = np.asarray(raw, dtype=np.float64)
    finite = np.all(np.isfinite(raw), axis=1)
    if raw.ndim == 2 and len(raw) and not finite.all():
        raise DatrInputError(
            f"{int((~finite).sum())} of {len(raw)} points have non-finite coordinates (NaN or inf)", path
        )
    points = raw[finite] * METRES_PER_UNIT[unit]
    colors = None if colors is None or len(colors) != len(raw) else np.asarray(colors, dtype=np.float64)[finite]
    check_cloud(points, path=path)
    largest = float(np.abs(points).max())
    if largest > MAX_COORDINATE_M:
        raise DatrInputError(
            f"coordinates reach {largest:.3g} m (unit {unit}, {units_source}): far beyond any tree or scan "
            f"(limit {MAX_COORDINATE_M:g} m); is the unit right, or are the values corrupt?",
            path,
        )
    if plausible_span_m is not None:
        check_plausible_span(points, plausible_span_m, unit=unit, units_source=units_source, path=path)
    points.setflags(write=False)
    return Cloud(points, unit, units_source, path, from_mesh, colors)


# Coordinates beyond this (metres) are refused: no tree or orchard scan reaches 100 km, and
# open3d's voxel grid overflows on such clouds ("voxel_size is too small").
MAX_COORDINATE_M = 1e5
# The largest extent of one tree's cloud, metres: a sapling's 0.1 m to a whole tree with some
# ground and background (30 m). A millimetre cloud read as metres spans 1000 times too much.
TREE_SPAN_M = (0.1, 50.0)


def check_plausible_span(
    points_m: np.ndarray, bounds: tuple[float, float], *, unit: str, units_source: str, path: str | Path | None = None
) -> None:
    """Refuse a cloud whose largest extent (metres) lies outside ``bounds``, naming the unit it
    was read in and the unit that would make it plausible."""
    points_m = np.asarray(points_m, dtype=np.float64)
    span = float((points_m.max(axis=0) - points_m.min(axis=0)).max())
    low, high = bounds
    if low <= span <= high:
        return
    raw_span = span / METRES_PER_UNIT[unit]
    # the units that would make the span plausible, the one nearest a typical tree's 3 m first
    fits = sorted(
        (u for u, f in METRES_PER_UNIT.items() if u != unit and low <= raw_span * f <= high),
        key=lambda u: abs(np.log(raw_span * METRES_PER_UNIT[u] / 3.0)),
    )
    likely = (
        f"the file is likely in {fits[0]}: declare that unit (--units {fits[0]})"
        if fits
        else "check the unit and the file"
    )
    raise DatrInputError(
        f"the cloud spans {span:.3g} m read as {unit} ({units_source}), implausible "
        f"({low:g}-{high:g} m expected); {likely}",
        path,
    )


def check_cloud(points: np.ndarray, *, path: str | Path | None = None, min_points: int = 10) -> np.ndarray:
    """Raise :class:`DatrInputError` unless ``points`` is a finite (N, 3) cloud spanning a plane or more."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise DatrInputError(f"point cloud must have shape (N, 3), got {points.shape}", path)
    if len(points) < min_points:
        raise DatrInputError(f"point cloud is empty or too small ({len(points)} points, need {min_points})", path)
    if not np.all(np.isfinite(points)):
        raise DatrInputError("point cloud has non-finite coordinates", path)
    spread = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if spread[0] == 0 or spread[1] <= 1e-9 * spread[0]:
        raise DatrInputError("point cloud is degenerate (all points on one point or line)", path)
    return points


def write_cloud(
    path: str | Path,
    points_m: np.ndarray,
    *,
    colors: np.ndarray | None = None,
    labels: np.ndarray | None = None,
    label_names: tuple[str, ...] = (),
    single_precision: bool = False,
    comments: tuple[str, ...] = (),
) -> Path:
    """Write a cloud in metres, atomically; PLY (binary, with a ``units m`` comment), XYZ or NPY.

    Parameters
    ----------
    points_m : ndarray, shape (N, 3)
        Points in metres.
    colors : ndarray, shape (N, 3), optional
        Colours (PLY only): uint8 as they are, floats in [0, 1] otherwise.
    labels : ndarray, shape (N,), optional
        A class per point (PLY only): the ``uchar label`` property, read back by
        :func:`read_point_labels`.
    label_names : tuple of str
        What each label value means, recorded in the header as ``comment labels 0=a 1=b ...``.
    single_precision : bool
        PLY coordinates as float32 (half the size; 0.1 mm resolution at 1 km) instead of float64.
    comments : tuple of str
        Extra PLY header comments (e.g. the frame the points are in).

    Returns
    -------
    Path
        ``path``.

    Examples
    --------
    A cloud written to PLY records its unit, so :func:`read_cloud` needs none to read it back:

    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> points = np.random.default_rng(0).uniform(0.0, 1.0, (100, 3))
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = write_cloud(Path(folder) / "cloud.ply", points)
    ...     header = path.read_bytes().split(b"end_header")[0].decode().strip()
    ...     back = read_cloud(path)
    >>> print(header)
    ply
    format binary_little_endian 1.0
    comment units m
    element vertex 100
    property double x
    property double y
    property double z
    >>> back.units, back.units_source, bool(np.array_equal(back.points_m, points))
    ('m', 'PLY header comment', True)
    """
    path = Path(path)
    points = np.asarray(points_m, dtype=np.float64)
    suffix = path.suffix.lower()
    with atomic_path(path) as tmp:
        if suffix == ".ply":
            kind, name = ("<f4", "float") if single_precision else ("<f8", "double")
            fields = [("x", kind), ("y", kind), ("z", kind)]
            properties = f"property {name} x\nproperty {name} y\nproperty {name} z\n"
            if colors is not None:
                fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
                properties += "property uchar red\nproperty uchar green\nproperty uchar blue\n"
            if labels is not None:
                fields.append(("label", "u1"))
                properties += "property uchar label\n"
                names = " ".join(f"{k}={name}" for k, name in enumerate(label_names))
                comments = (*comments, *((f"labels {names}",) if names else ()))
            record = np.empty(len(points), dtype=fields)
            record["x"], record["y"], record["z"] = points.T
            if colors is not None:
                colors = np.asarray(colors)
                rgb = colors if colors.dtype == np.uint8 else np.clip(np.round(colors * 255), 0, 255).astype(np.uint8)
                record["red"], record["green"], record["blue"] = rgb.T
            if labels is not None:
                record["label"] = np.asarray(labels, dtype=np.uint8)
            extra = "".join(f"comment {comment}\n" for comment in comments)
            header = f"ply\nformat binary_little_endian 1.0\ncomment units m\n{extra}element vertex {len(points)}\n{properties}end_header\n"
            with open(tmp, "wb") as handle:
                handle.write(header.encode("ascii"))
                handle.write(record.tobytes())
        elif suffix in (".xyz", ".txt"):
            np.savetxt(tmp, points, fmt="%.6f", header="units m")
        elif suffix == ".npy":
            with open(tmp, "wb") as handle:
                np.save(handle, points)
        else:
            raise DatrInputError(f"cannot write clouds as {suffix!r}: use .ply, .xyz or .npy", path)
    return path


_PLY_NUMPY = {"float": "<f4", "double": "<f8", "uchar": "u1", "uint8": "u1", "float32": "<f4", "float64": "<f8"}


def read_point_labels(path: str | Path) -> tuple[np.ndarray, tuple[str, ...]]:
    """The per-point ``label`` property of a binary PLY cloud written by :func:`write_cloud`, and
    the names its header gives the values (``comment labels 0=observed 1=completed ...``).

    Returns
    -------
    labels : ndarray of uint8, shape (N,)
    names : tuple of str
        Names by value (empty when the header names none).

    Raises
    ------
    DatrInputError
        When the file is not such a PLY or has no label property.
    """
    path = Path(path)
    check_ply_body(path)
    with open(path, "rb") as handle:
        lines = []
        while (line := handle.readline()) and line.strip() != b"end_header":
            lines.append(line.decode("ascii", "replace").split())
        body = handle.read()
    properties = [(words[2], words[1]) for words in lines if words[:1] == ["property"] and len(words) == 3]
    if ["format", "binary_little_endian", "1.0"] not in lines or "label" not in dict(properties):
        raise DatrInputError("not a binary PLY cloud with a per-point label property", path)
    if any(kind not in _PLY_NUMPY for _, kind in properties):
        raise DatrInputError("PLY with a property type other than float, double or uchar", path)
    count = next(int(words[2]) for words in lines if words[:2] == ["element", "vertex"])
    record = np.frombuffer(body, dtype=[(name, _PLY_NUMPY[kind]) for name, kind in properties], count=count)
    names: dict[int, str] = {}
    for words in lines:
        if words[:2] == ["comment", "labels"]:
            names.update((int(key), value) for key, _, value in (item.partition("=") for item in words[2:]))
    return record["label"].copy(), tuple(names[k] for k in sorted(names))


def write_mesh(path: str | Path, mesh) -> Path:
    """Write a :class:`trimesh.Trimesh` (metres) atomically; the format follows the suffix (PLY, OBJ, GLB, STL)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise DatrInputError(f"cannot write meshes as {suffix!r}: use {', '.join(MESH_SUFFIXES)}", path)
    with atomic_path(path) as tmp:
        if suffix == ".ply":
            data = mesh.export(file_type="ply")
            data = data.replace(b"\nelement ", b"\ncomment units m\nelement ", 1)
            tmp.write_bytes(data)
        elif suffix == ".obj":
            tmp.write_text("# units m\n" + mesh.export(file_type="obj"))
        else:
            mesh.export(tmp, file_type=suffix[1:])
    return path
