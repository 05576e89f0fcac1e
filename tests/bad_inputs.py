"""A corpus of bad inputs made from the good sample files, for ``tests/cli/test_bad_inputs.py``.

Nothing here is committed as a binary blob: every bad file is written by a function of this
module into a temporary folder, from the bundled sample data (``sample_data/``). A case is a
``datr`` command line and the file its error message must name; every case must end with exit
status 2, ``datr <command>: error: <file>: <what is wrong>`` on stderr, no traceback, quickly.

Run ``python tests/bad_inputs.py OUT`` to write the corpus into OUT and list its cases.
"""

from __future__ import annotations

import json
import shutil
import struct
import sys
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_data"
SYNTH_TREE = SAMPLE / "synth" / "r2s_4_0001"
SYNTH_FRAMES = SYNTH_TREE / "frames"
FIELD = SAMPLE / "field_tree"


@dataclass(frozen=True)
class Case:
    """One bad input: ``argv`` of ``datr`` (``{OUT}`` stands for a fresh output path) and the
    file or option its error message must name."""

    name: str
    argv: tuple[str, ...]
    names: str
    code: int = 2


# ------------------------------------------------------------------------------------------
# good material


def good_points_camera() -> np.ndarray:
    """The synthetic frame's ZED cloud (camera frame, metres), float64."""
    return read_binary_ply_xyz(SYNTH_FRAMES / "cloud_0000.ply")


def read_binary_ply_xyz(path: Path) -> np.ndarray:
    import open3d as o3d

    return np.asarray(o3d.io.read_point_cloud(str(path)).points, dtype=np.float64)


def ply_bytes(
    points: np.ndarray,
    *,
    comments: tuple[str, ...] = ("units m",),
    ascii: bool = False,
    count: str | None = None,
    extra_header: str = "",
    dtype: str = "double",
) -> bytes:
    """A PLY file of ``points`` (its header's vertex count may be replaced by ``count``)."""
    points = np.asarray(points, dtype=np.float64)
    header = "ply\n" + f"format {'ascii' if ascii else 'binary_little_endian'} 1.0\n"
    header += "".join(f"comment {c}\n" for c in comments)
    header += f"element vertex {len(points) if count is None else count}\n"
    header += "".join(f"property {dtype} {axis}\n" for axis in "xyz") + extra_header + "end_header\n"
    if ascii:
        body = "".join(f"{x} {y} {z}\n" for x, y, z in points).encode()
    else:
        body = points.astype("<f8" if dtype == "double" else "<f4").tobytes()
    return header.encode("ascii") + body


def png_header_only(width: int, height: int) -> bytes:
    """A PNG whose header declares ``width`` x ``height`` (RGB, 8 bit) with a token body."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\x00" * 64)) + chunk(b"IEND", b"")
    )


def good_camera() -> dict:
    return json.loads((SYNTH_FRAMES / "camera_0000.json").read_text())


# ------------------------------------------------------------------------------------------
# bad files: name -> writer(path) ; the suffix of the name is the file's suffix


def _rng():
    return np.random.default_rng(15)


def _write(path: Path, data: bytes | str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(data, str):
        path.write_text(data)
    else:
        path.write_bytes(data)
    return path


def _npy(path: Path, array) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, array, allow_pickle=True)
    return path


def _truncate(path: Path, data: bytes, keep: float | int) -> Path:
    size = int(len(data) * keep) if isinstance(keep, float) else keep
    return _write(path, data[:size])


def _cloud_writers() -> dict[str, Callable[[Path], Path]]:
    """Bad camera-frame clouds (PLY), each a writer of one file."""
    pts = good_points_camera()
    good = ply_bytes(pts)
    header_end = good.index(b"end_header\n") + len(b"end_header\n")
    writers: dict[str, Callable[[Path], Path]] = {
        "truncated_half.ply": lambda p: _truncate(p, good, 0.5),
        "truncated_one_byte.ply": lambda p: _truncate(p, good, len(good) - 1),
        "truncated_after_header.ply": lambda p: _truncate(p, good, header_end),
        "truncated_in_header.ply": lambda p: _truncate(p, good, 40),
        "ascii_truncated.ply": lambda p: _truncate(p, ply_bytes(pts[:2000], ascii=True), 0.6),
        "no_end_header.ply": lambda p: _write(p, good[: good.index(b"end_header")]),
        "count_many.ply": lambda p: _write(p, ply_bytes(pts, count="many")),
        "count_float.ply": lambda p: _write(p, ply_bytes(pts, count="12.5")),
        "count_negative.ply": lambda p: _write(p, ply_bytes(pts, count="-5")),
        "count_huge.ply": lambda p: _write(p, ply_bytes(pts, count="99999999999")),
        "face_many.ply": lambda p: _write(
            p, ply_bytes(pts, extra_header="element face many\nproperty list uchar int vertex_indices\n")
        ),
        "no_magic.ply": lambda p: _write(p, good[3:]),
        "empty.ply": lambda p: _write(p, b""),
        "text.ply": lambda p: _write(p, "this is not a point cloud\n"),
        "random_bytes.ply": lambda p: _write(p, _rng().bytes(5000)),
        "random_body.ply": lambda p: _write(p, good[:header_end] + _rng().bytes(len(good) - header_end)),
        "nan_coordinates.ply": lambda p: _write(p, ply_bytes(np.where(_rng().random(pts.shape) < 0.1, np.nan, pts))),
        "inf_coordinates.ply": lambda p: _write(p, ply_bytes(np.where(_rng().random(pts.shape) < 0.01, np.inf, pts))),
        "all_nan.ply": lambda p: _write(p, ply_bytes(np.full_like(pts, np.nan))),
        "huge_coordinates.ply": lambda p: _write(p, ply_bytes(pts * 1e30)),
        "mm_declared_m.ply": lambda p: _write(p, ply_bytes(pts * 1000, comments=("units m",))),
        "m_declared_mm.ply": lambda p: _write(p, ply_bytes(pts, comments=("units mm",))),
        "unit_feet.ply": lambda p: _write(p, ply_bytes(pts, comments=("units ft",))),
        "zero_vertices.ply": lambda p: _write(p, ply_bytes(pts[:0])),
        "three_points.ply": lambda p: _write(p, ply_bytes(pts[:3])),
        "one_point_repeated.ply": lambda p: _write(p, ply_bytes(np.repeat(pts[:1], 500, axis=0))),
        "collinear.ply": lambda p: _write(p, ply_bytes(np.linspace([0, -1, 1.5], [0, 1, 1.5], 500))),
        "behind_camera.ply": lambda p: _write(p, ply_bytes(pts * [1, 1, -1])),
        "float_as_double.ply": lambda p: _write(p, ply_bytes(pts, dtype="float")[: -len(pts) * 6]),
        "folder.ply": lambda p: (p.mkdir(parents=True, exist_ok=True), p)[1],
    }
    return writers


def _other_cloud_writers() -> dict[str, Callable[[Path], Path]]:
    """Bad clouds of the other formats (for datr traits and datr scale)."""
    pts = good_points_camera()

    def npy_bytes(array) -> bytes:
        import io

        buffer = io.BytesIO()
        np.save(buffer, array)
        return buffer.getvalue()

    def las_bytes() -> bytes:
        import io

        import laspy

        las = laspy.LasData(laspy.LasHeader(point_format=3, version="1.2"))
        las.x, las.y, las.z = pts.T
        buffer = io.BytesIO()
        las.write(buffer)
        return buffer.getvalue()

    return {
        "truncated.las": lambda p: _truncate(p, las_bytes(), 0.5),
        "header_only.las": lambda p: _truncate(p, las_bytes(), 227),
        "corrupt.npy": lambda p: _write(p, b"\x93NUMPY" + _rng().bytes(300)),
        "truncated.npy": lambda p: _truncate(p, npy_bytes(pts), 0.5),
        "text.npy": lambda p: _write(p, "1 2 3\n4 5 6\n"),
        "object.npy": lambda p: _npy(p, np.array([{"x": 1}, None], dtype=object)),
        "two_columns.npy": lambda p: _npy(p, pts[:, :2]),
        "one_dimensional.npy": lambda p: _npy(p, pts[:, 0]),
        "three_dimensional.npy": lambda p: _npy(p, pts.reshape(-1, 3, 1)),
        "strings.npy": lambda p: _npy(p, np.array([["a", "b", "c"]] * 20)),
        "complex.npy": lambda p: _npy(p, pts.astype(np.complex128)),
        "nan.npy": lambda p: _npy(p, np.where(_rng().random(pts.shape) < 0.1, np.nan, pts)),
        "empty.npy": lambda p: _npy(p, np.zeros((0, 3))),
        "huge.npy": lambda p: _npy(p, pts * 1e300),
        "mm_as_m.npy": lambda p: _npy(p, pts * 1000),
        "corrupt.las": lambda p: _write(p, b"LASF" + _rng().bytes(400)),
        "empty.las": lambda p: _write(p, b""),
        "text.laz": lambda p: _write(p, "not a laz file\n"),
        "corrupt.e57": lambda p: _write(p, b"ASTM-E57" + _rng().bytes(2000)),
        "empty.e57": lambda p: _write(p, b""),
        "garbage.xyz": lambda p: _write(p, "x y z\nfoo bar baz\n"),
        "two_columns.xyz": lambda p: _write(p, "# units m\n" + "".join(f"{a} {b}\n" for a, b in pts[:100, :2])),
        "nan.xyz": lambda p: _write(p, "# units m\n" + "".join(f"{a} {b} nan\n" for a, b, _ in pts[:100])),
        "binary.csv": lambda p: _write(p, _rng().bytes(1000)),
        "corrupt.obj": lambda p: _write(p, "# units m\nv 1 2\nf 1 2 3 4 5\nthis is no obj\n"),
        "no_faces.obj": lambda p: _write(p, "# units m\nv 0 0 0\nv 1 0 0\nv 0 1 0\n"),
        "corrupt.stl": lambda p: _write(p, b"solid x\n" + _rng().bytes(300)),
        "corrupt.glb": lambda p: _write(p, b"glTF" + _rng().bytes(300)),
        "unsupported.foo": lambda p: _write(p, "1 2 3\n"),
        "folder.npy": lambda p: (p.mkdir(parents=True, exist_ok=True), p)[1],
    }


def _not_a_tree_writers() -> dict[str, Callable[[Path], Path]]:
    """Well-formed metric clouds that hold no tree (for datr traits and datr scale)."""
    rng = _rng()
    square = rng.uniform(-1.0, 1.0, (40000, 2))
    ground = np.column_stack([square * 2, rng.normal(0.0, 0.005, len(square))])
    return {
        "noise.ply": lambda p: _write(p, ply_bytes(rng.uniform(0.0, 2.0, (100000, 3)))),
        "flat_plane.ply": lambda p: _write(p, ply_bytes(np.column_stack([square, np.zeros(len(square))]))),
        "vertical_plane.ply": lambda p: _write(
            p, ply_bytes(np.column_stack([square[:, 0], 0 * square[:, 0], square[:, 1] + 1]))
        ),
        "empty_scene.ply": lambda p: _write(
            p, ply_bytes(np.vstack([ground, rng.uniform(-2.0, 2.0, (300, 3)) + [0, 0, 2]]))
        ),
    }


def _image_writers() -> dict[str, Callable[[Path], Path]]:
    good = (SYNTH_FRAMES / "rgb_0000.png").read_bytes()
    return {
        "truncated.png": lambda p: _truncate(p, good, 0.3),
        "huge_header.png": lambda p: _write(p, png_header_only(24000, 24000)),
        "zero_size.png": lambda p: _write(p, png_header_only(0, 10)),
        "random.png": lambda p: _write(p, _rng().bytes(3000)),
        "empty.png": lambda p: _write(p, b""),
        "corrupt.jpg": lambda p: _write(p, b"\xff\xd8\xff\xe0" + _rng().bytes(500)),
        "wrong_suffix.bmp": lambda p: _write(p, good),
        "folder.png": lambda p: (p.mkdir(parents=True, exist_ok=True), p)[1],
        "float_tiff_as.png": lambda p: _write(p, b"II*\x00" + _rng().bytes(100)),
    }


def _depth_writers() -> dict[str, Callable[[Path], Path]]:
    import cv2

    depth_png = cv2.imread(str(SYNTH_FRAMES / "depth_0000.png"), cv2.IMREAD_UNCHANGED)
    metres = np.where(depth_png > 0, depth_png / 1000.0, np.nan).astype(np.float32)

    def png(path: Path, image) -> Path:
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), image)
        return path

    return {
        "depth_mm.npy": lambda p: _npy(p, metres * 1000),
        "depth_integer.npy": lambda p: _npy(p, depth_png.astype(np.int32)),
        "depth_corrupt.npy": lambda p: _write(p, b"\x93NUMPY\x01\x00" + _rng().bytes(200)),
        "depth_object.npy": lambda p: _npy(p, np.array([None, 1], dtype=object)),
        "depth_all_nan.npy": lambda p: _npy(p, np.full_like(metres, np.nan)),
        "depth_negative.npy": lambda p: _npy(p, -metres),
        "depth_3d.npy": lambda p: _npy(p, np.stack([metres] * 3, axis=2)),
        "depth_wrong_size.npy": lambda p: _npy(p, metres[:100, :100]),
        "depth_km.npy": lambda p: _npy(p, metres * 1e5),
        "depth_8bit.png": lambda p: png(p, (depth_png // 256).astype(np.uint8)),
        "depth_zero.png": lambda p: png(p, np.zeros_like(depth_png)),
        "depth_truncated.png": lambda p: _truncate(p, (SYNTH_FRAMES / "depth_0000.png").read_bytes(), 0.2),
        "depth_huge_header.png": lambda p: _write(p, png_header_only(30000, 20000)),
        "depth_wrong_size.png": lambda p: png(p, depth_png[:200, :150]),
        "depth_colour.png": lambda p: png(p, np.stack([depth_png] * 3, axis=2)),
        "depth.txt": lambda p: _write(p, "1 2 3\n"),
    }


def _camera_writers() -> dict[str, Callable[[Path], Path]]:
    def camera(path: Path, **changes) -> Path:
        data = good_camera()
        for key, value in changes.items():
            if value is _DROP:
                data.pop(key)
            else:
                data[key] = value
        return _write(path, json.dumps(data))

    pose = np.asarray(good_camera()["pose"])
    reflect = pose.copy()
    reflect[:3, 0] *= -1
    return {
        "cam_nan_cx.json": lambda p: _write(p, json.dumps(good_camera()).replace('"cx": 376.16444', '"cx": NaN')),
        "cam_nan_fx.json": lambda p: _write(
            p, json.dumps(good_camera()).replace('"fx": 504.9121600000001', '"fx": NaN')
        ),
        "cam_inf_cy.json": lambda p: _write(p, json.dumps(good_camera()).replace('"cy": 232.8306', '"cy": Infinity')),
        "cam_zero_fx.json": lambda p: camera(p, fx=0),
        "cam_negative_fy.json": lambda p: camera(p, fy=-504.9),
        "cam_zero_width.json": lambda p: camera(p, width=0),
        "cam_negative_height.json": lambda p: camera(p, height=-768),
        "cam_wrong_width.json": lambda p: camera(p, width=481),
        "cam_string_fx.json": lambda p: camera(p, fx="five hundred"),
        "cam_list_fx.json": lambda p: camera(p, fx=[1, 2]),
        "cam_missing_fx.json": lambda p: camera(p, fx=_DROP),
        "cam_depth_scale_one.json": lambda p: camera(p, depth_scale=1.0),
        "cam_depth_scale_zero.json": lambda p: camera(p, depth_scale=0.0),
        "cam_depth_scale_micro.json": lambda p: camera(p, depth_scale=1e-6),
        "cam_negative_baseline.json": lambda p: camera(p, baseline_m=-0.05),
        "cam_pose_zero.json": lambda p: camera(p, pose=np.zeros((4, 4)).tolist()),
        "cam_pose_nan.json": lambda p: _write(
            p,
            json.dumps({**good_camera(), "pose": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}).replace(
                '"pose": [[1, ', '"pose": [[NaN, '
            ),
        ),
        "cam_pose_scaled.json": lambda p: camera(p, pose=(np.diag([2.0, 2.0, 2.0, 1.0])).tolist()),
        "cam_pose_reflection.json": lambda p: camera(p, pose=reflect.tolist()),
        "cam_pose_singular.json": lambda p: camera(p, pose=[[1, 0, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
        "cam_pose_3x3.json": lambda p: camera(p, pose=np.eye(3).tolist()),
        "cam_pose_last_row.json": lambda p: camera(p, pose=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [1, 1, 1, 1]]),
        "cam_pose_text.json": lambda p: camera(p, pose="identity"),
        "cam_not_json.json": lambda p: _write(p, "{fx: 1,"),
        "cam_array.json": lambda p: _write(p, "[1, 2, 3]"),
        "cam_null.json": lambda p: _write(p, "null"),
        "cam_empty.json": lambda p: _write(p, ""),
        "cam_binary.json": lambda p: _write(p, _rng().bytes(200)),
    }


_DROP = object()


def _config_writers() -> dict[str, Callable[[Path], Path]]:
    return {
        "mask_unknown_key.json": lambda p: _write(p, json.dumps({"distance": {"max_depth": 3}})),
        "mask_string_number.json": lambda p: _write(p, json.dumps({"distance": {"max_depth_m": "three"}})),
        "mask_negative_depth.json": lambda p: _write(p, json.dumps({"distance": {"max_depth_m": -1}})),
        "mask_nan_depth.json": lambda p: _write(p, '{"distance": {"max_depth_m": NaN}}'),
        "mask_negative_margin.json": lambda p: _write(p, json.dumps({"distance": {"tree_depth_margin_m": -0.2}})),
        "mask_zero_threshold.json": lambda p: _write(p, json.dumps({"segment": {"threshold": 0}})),
        "mask_not_object.json": lambda p: _write(p, "[1, 2]"),
        "mask_broken.json": lambda p: _write(p, "{"),
        "traits_string_number.json": lambda p: _write(p, json.dumps({"preprocess": {"voxel_size_mm": "four"}})),
        "traits_unknown_key.json": lambda p: _write(p, json.dumps({"preproces": {}})),
        "traits_negative_voxel.json": lambda p: _write(p, json.dumps({"preprocess": {"voxel_size_mm": -4}})),
        "traits_nan_ratio.json": lambda p: _write(p, '{"preprocess": {"outlier_std_ratio": NaN}}'),
        "traits_list.json": lambda p: _write(p, "[]"),
        "run_unknown_method.json": lambda p: _write(p, json.dumps({"method": "no-such-method"})),
        "run_unknown_key.json": lambda p: _write(p, json.dumps({"mask": {"sky": {"colour_tol": 3}}})),
        "run_bad_type.json": lambda p: _write(p, json.dumps({"mask": {"segment": {"threshold": "two"}}})),
        "run_negative_depth.json": lambda p: _write(p, json.dumps({"mask": {"distance": {"max_depth_m": -1}}})),
        "run_broken.json": lambda p: _write(p, '{"mask": '),
    }


# the bad clouds also tried as the cloud of a whole DATR frame folder (datr run, datr reconstruct)
DATR_CLOUD_CASES = (
    "truncated_half.ply",
    "count_many.ply",
    "mm_declared_m.ply",
    "m_declared_mm.ply",
    "nan_coordinates.ply",
    "folder.ply",
    "random_body.ply",
    "zero_vertices.ply",
    "behind_camera.ply",
    "huge_coordinates.ply",
)


def write_files(folder: Path) -> dict[str, Path]:
    """Write every bad file into ``folder`` (one subfolder per kind); name -> path."""
    folder = Path(folder)
    files = {}
    for kind, writers in (
        ("cloud", _cloud_writers()),
        ("other", _other_cloud_writers()),
        ("not_a_tree", _not_a_tree_writers()),
        ("image", _image_writers()),
        ("depth", _depth_writers()),
        ("camera", _camera_writers()),
        ("config", _config_writers()),
    ):
        for name, writer in writers.items():
            files[name] = writer(folder / kind / name)
    good = folder / "good"
    good.mkdir(parents=True, exist_ok=True)
    for name in ("rgb_0000.png", "depth_0000.png", "camera_0000.json", "cloud_0000.ply"):
        shutil.copy(SYNTH_FRAMES / name, good / name)
    files["good_metric_cloud.ply"] = _write(good / "tree_metric.ply", ply_bytes(good_points_camera()[::4]))
    return files


def datr_frame_folder(folder: Path, cloud: Path | None = None, rgb: Path | None = None) -> Path:
    """A DATR frame folder (``color/frame_00001.png`` + ``point/frame_00001.ply``) of the field
    sample with the cloud or the colour frame replaced."""
    (folder / "color").mkdir(parents=True, exist_ok=True)
    (folder / "point").mkdir(parents=True, exist_ok=True)
    shutil.copy(rgb or FIELD / "color" / "frame_00001.png", folder / "color" / "frame_00001.png")
    target = folder / "point" / "frame_00001.ply"
    if cloud is not None and cloud.is_dir():
        target.mkdir()
    else:
        shutil.copy(cloud or FIELD / "point" / "frame_00001.ply", target)
    return folder


def synth_tree_folder(folder: Path, **replace: Path) -> Path:
    """A copy of a ``datr synth`` tree (capture view only) with files of frame 0 replaced
    (``camera=``, ``depth=``, ``rgb=``, ``cloud=``)."""
    shutil.copytree(SYNTH_TREE, folder, ignore=shutil.ignore_patterns("*_0001.*"))
    for key, source in replace.items():
        suffix = {"camera": ".json", "depth": ".png", "rgb": ".png", "cloud": ".ply"}[key]
        target = folder / "frames" / f"{key}_0000{suffix}"
        target.unlink()
        if source.is_dir():
            target.mkdir()
        else:
            shutil.copy(source, target)
    return folder


def row_pass_folder(
    folder: Path, *, drop: tuple[str, ...] = (), camera_1: Path | None = None, pass_json: str | None = None
) -> Path:
    """A two-frame row pass made of the sample tree's two frames (capture view, one trajectory
    frame 11.9 cm along the row), with files dropped, frame 1's camera replaced or a pass.json."""
    (folder / "frames").mkdir(parents=True)
    for frame in ("0000", "0001"):
        for kind, suffix in (("rgb", ".png"), ("depth", ".png"), ("camera", ".json")):
            name = f"{kind}_{frame}{suffix}"
            if name not in drop:
                shutil.copy(SYNTH_FRAMES / name, folder / "frames" / name)
    if camera_1 is not None:
        shutil.copy(camera_1, folder / "frames" / "camera_0001.json")
    if pass_json is not None:
        _write(folder / "pass.json", pass_json)
    return folder


ROW_PASS_CASES = {
    "missing_depth": {"drop": ("depth_0001.png",)},
    "missing_camera": {"drop": ("camera_0001.json",)},
    "one_frame": {"drop": ("rgb_0001.png", "depth_0001.png", "camera_0001.json")},
    "static_poses": {"camera_1": SYNTH_FRAMES / "camera_0000.json"},
    "bad_format": {"pass_json": json.dumps({"format": "zed recording"})},
    "pass_json_not_json": {"pass_json": "{not json"},
}


# ------------------------------------------------------------------------------------------
# the cases


def case_names() -> list[str]:
    """The names of every case, without writing any file (for pytest's parametrisation)."""
    return [case.name for case in cases(Path("/nonexistent"), files=None)]


def cases(folder: Path, files: dict[str, Path] | None) -> list[Case]:
    """Every case, with paths inside ``folder`` (the files from :func:`write_files`).

    With ``files`` None only the names and command lines are built (nothing is read)."""

    def f(name: str) -> str:
        if files is None:
            return str(folder / name)
        return str(files[name])

    good = folder / "good"
    rgb, depth, camera, cloud = (
        str(good / n) for n in ("rgb_0000.png", "depth_0000.png", "camera_0000.json", "cloud_0000.ply")
    )
    metric = str(good / "tree_metric.ply")
    out = "{OUT}"
    found: list[Case] = []

    def add(name, argv, names, code=2):
        found.append(Case(name, tuple(argv), names, code))

    cloud_files = list(_CLOUD_NAMES)
    other_files = list(_OTHER_NAMES)

    def units(name, option="--units"):  # the PLY files state their unit (or fail to); the others are declared metres
        return [] if name.endswith(".ply") else [option, "m"]

    for name in [n for n in cloud_files + other_files if n != "behind_camera.ply"]:  # any frame is a frame for traits
        add(f"traits-{name}", ["traits", f(name), *units(name), "--out", f"{out}.csv"], f(name))
    # a reconstruction's unit is absorbed by the scale: a wrong unit is no error there
    # (nor is a cloud mirrored in z: scale retrieval takes any cloud, not only camera-frame ones)
    for name in [
        n
        for n in cloud_files + other_files
        if n not in ("mm_declared_m.ply", "m_declared_mm.ply", "mm_as_m.npy", "behind_camera.ply")
    ]:
        add(
            f"scale-recon-{name}",
            ["scale", f(name), "--reference", cloud, *units(name), "--out", f"{out}.ply"],
            f(name),
        )
    for name in [n for n in cloud_files if n != "behind_camera.ply"]:
        add(f"scale-reference-{name}", ["scale", metric, "--reference", f(name), "--out", f"{out}.ply"], f(name))
    # NaN and inf points are the ZED's own marks of invalid depth: a ZED cloud drops them (documented)
    for name in [n for n in cloud_files if n not in ("nan_coordinates.ply", "inf_coordinates.ply")]:
        add(f"mask-cloud-{name}", ["mask", "--rgb", rgb, "--cloud", f(name), "--camera", camera, "--out", out], f(name))
    for name in _IMAGE_NAMES:
        add(f"mask-rgb-{name}", ["mask", "--rgb", f(name), "--depth", depth, "--camera", camera, "--out", out], f(name))
    for name in _DEPTH_NAMES:
        add(f"mask-depth-{name}", ["mask", "--rgb", rgb, "--depth", f(name), "--camera", camera, "--out", out], f(name))
    for name in _CAMERA_NAMES:
        add(f"mask-camera-{name}", ["mask", "--rgb", rgb, "--depth", depth, "--camera", f(name), "--out", out], f(name))
    for name in _CONFIG_NAMES:
        if name.startswith("mask_"):
            add(
                f"mask-config-{name}",
                ["mask", "--rgb", rgb, "--depth", depth, "--camera", camera, "--config", f(name), "--out", out],
                f(name),
            )
        if name.startswith("traits_"):
            add(f"traits-config-{name}", ["traits", metric, "--config", f(name), "--out", f"{out}.csv"], f(name))
        if name.startswith("run_"):
            add(
                f"run-config-{name}",
                ["run", str(folder / "synth_good"), "--config", f(name), "--no-progress", "--out", out],
                f(name),
            )
    # whole captures: a synth tree with a bad camera, a DATR frame folder with a bad cloud
    for name in _CAMERA_NAMES[:12] + _CAMERA_NAMES[15:22]:
        for command in ("run", "reconstruct"):
            argv = [command, str(folder / "trees" / f"camera-{name}"), "--method", "zed-single", "--out", out]
            add(f"{command}-synth-{name}", argv + (["--no-progress"] if command == "run" else []), f"camera-{name}")
    for name in DATR_CLOUD_CASES:
        if name == "nan_coordinates.ply":  # a ZED cloud's NaN points are its invalid ones
            continue
        for command in ("run", "reconstruct"):
            argv = [command, str(folder / "datr" / f"cloud-{name}"), "--method", "zed-single", "--out", out]
            add(f"{command}-datr-{name}", argv + (["--no-progress"] if command == "run" else []), f"cloud-{name}")
    # clouds that hold no tree: refused by the quick look before the expensive steps
    for name in _NOT_A_TREE_NAMES:
        add(f"traits-{name}", ["traits", f(name), "--out", f"{out}.csv"], f(name))
        add(f"scale-recon-{name}", ["scale", f(name), "--reference", cloud, "--out", f"{out}.ply"], f(name))
        add(f"scale-reference-{name}", ["scale", metric, "--reference", f(name), "--out", f"{out}.ply"], f(name))
    # the field sample's millimetre cloud (no unit in its header) declared as metres on the command line
    field_rgb, field_cloud = str(FIELD / "color" / "frame_00001.png"), str(FIELD / "point" / "frame_00001.ply")
    add(
        "mask-field-cloud-unit-m",
        ["mask", "--rgb", field_rgb, "--cloud", field_cloud, "--cloud-unit", "m", "--out", out],
        field_cloud,
    )
    add("traits-field-units-m", ["traits", field_cloud, "--units", "m", "--out", f"{out}.csv"], field_cloud)
    add(
        "scale-field-reference-units-m",
        ["scale", metric, "--reference", field_cloud, "--reference-units", "m", "--out", f"{out}.ply"],
        "--reference-units mm",
    )
    # option values out of range
    for value in ("-1", "nan", "inf", "0"):
        add(
            f"mask-max-depth-{value}",
            ["mask", "--rgb", rgb, "--depth", depth, "--camera", camera, "--max-depth-m", value, "--out", out],
            "--max-depth-m",
        )
    for option, value in (
        ("--random-views", "0"),
        ("--random-views", "-3"),
        ("--scale", "0.0001"),
        ("--scale", "0"),
        ("--scale", "nan"),
        ("--frames", "0"),
        ("--trees", "0"),
        ("--cloud-stride", "0"),
        ("--view-size", "0"),
        ("--disparity-noise", "-1"),
    ):
        add(f"synth{option}={value}", ["synth", option, value, "--out", out], option)
    for option, value in (("--points", "-5"), ("--points", "0"), ("--frames", "0"), ("--trees", "0"), ("--scale", "0")):
        add(
            f"evaluate{option}={value}",
            ["evaluate", "--data", str(folder / "evaluate_data"), option, value, "--out", out],
            option,
        )
    add("evaluate-no-such-data", ["evaluate", "--data", str(folder / "no_such_folder"), "--out", out], "no_such_folder")
    add("evaluate-data-is-a-file", ["evaluate", "--data", f("corrupt.npy"), "--out", out], f("corrupt.npy"))
    # row passes
    for name in ROW_PASS_CASES:
        add(f"row-pass-{name}", ["row", str(folder / "passes" / name), "--out", out], str(folder / "passes" / name))
    for name in ("cam_nan_cx.json", "cam_pose_singular.json"):
        if name in _CAMERA_NAMES:
            add(f"row-pass-camera-{name}", ["row", str(folder / "passes" / f"camera-{name}"), "--out", out], name)
    add("row-pass-no-tree", ["row", str(folder / "synth_pass"), "--out", out], str(folder / "synth_pass"))
    add("row-no-such-pass", ["row", str(folder / "no_such_pass"), "--out", out], "no_such_pass")
    add("row-pass-is-a-file", ["row", f("corrupt.npy"), "--out", out], f("corrupt.npy"))
    add("row-workers-0", ["row", str(folder / "passes" / "missing_depth"), "--workers", "0", "--out", out], "--workers")
    add(
        "row-no-scheduler",
        ["row", str(folder / "synth_pass"), "--scheduler", "tcp://127.0.0.1:9", "--out", out],
        "tcp://127.0.0.1:9",
    )
    # the target: clicks and target.json
    for value in ("abc", "5", "-3,10", "1.5,2", "99999,10"):
        add(
            f"mask-target-px-{value}",
            ["mask", "--rgb", rgb, "--depth", depth, "--camera", camera, "--target-px", value, "--out", out],
            "--target-px" if value != "99999,10" else "(99999, 10)",
        )
    for name, content in (
        ("not-json", "{"),
        ("bad-pixel", '{"target_px": [1]}'),
        ("unknown", '{"frame_x": {"clic": 1}}'),
    ):
        tree = folder / f"synth_target_{name}"
        if files is not None:  # only the names and command lines otherwise: nothing is written
            synth_tree_folder(tree)
            (tree / "target.json").write_text(content)
        add(f"run-target-json-{name}", ["run", str(tree), "--no-progress", "--out", out], str(tree / "target.json"))
    add(
        "run-target-px-for-a-batch",
        ["run", str(folder / "synth_good"), str(folder / "synth_good"), "--target-px", "10,10", "--out", out],
        "--target-px",
    )
    add(
        "row-target-px-no-tree-id",
        ["row", str(folder / "synth_pass"), "--target-px", "10,10", "--out", out],
        "--target-px",
    )
    # output paths
    blocker = str(folder / "good" / "rgb_0000.png")
    for command, argv in (
        ("mask", ["mask", "--rgb", rgb, "--depth", depth, "--camera", camera]),
        ("traits", ["traits", metric]),
        ("scale", ["scale", metric, "--reference", cloud]),
        ("run", ["run", str(folder / "synth_good"), "--no-progress"]),
        ("reconstruct", ["reconstruct", str(folder / "synth_good")]),
        ("synth", ["synth"]),
        ("evaluate", ["evaluate", "--data", str(folder / "evaluate_data")]),
        ("row", ["row", str(folder / "synth_pass")]),
    ):
        suffix = {"traits": ".csv", "scale": ".ply"}.get(command, "")
        add(f"{command}-out-under-a-file", argv + ["--out", f"{blocker}/x{suffix}"], f"{blocker}/x{suffix}")
        if command == "traits":  # the digital twins' folder is checked as --out is, before any tree is measured
            add(
                "traits-export-under-a-file", argv + ["--export", f"{blocker}/x", "--out", f"{out}.csv"], f"{blocker}/x"
            )
            add("traits-export-is-a-file", argv + ["--export", blocker, "--out", f"{out}.csv"], blocker)
        if suffix:
            add(f"{command}-out-is-a-folder", argv + ["--out", str(folder / "good")], str(folder / "good"))
            add(f"{command}-out-bad-suffix", argv + ["--out", f"{out}.docx"], "--out")
        else:
            add(f"{command}-out-is-a-file", argv + ["--out", blocker], blocker)
    return found


_CLOUD_NAMES: tuple[str, ...] = ()
_OTHER_NAMES: tuple[str, ...] = ()
_NOT_A_TREE_NAMES: tuple[str, ...] = ()
_IMAGE_NAMES: tuple[str, ...] = ()
_DEPTH_NAMES: tuple[str, ...] = ()
_CAMERA_NAMES: tuple[str, ...] = ()
_CONFIG_NAMES: tuple[str, ...] = ()


def _names_without_reading() -> None:
    """Fill the name lists from the writers' keys (the writers read the sample data: done once)."""
    global _CLOUD_NAMES, _OTHER_NAMES, _NOT_A_TREE_NAMES, _IMAGE_NAMES, _DEPTH_NAMES, _CAMERA_NAMES, _CONFIG_NAMES
    _CLOUD_NAMES = tuple(_cloud_writers())
    _OTHER_NAMES = tuple(_other_cloud_writers())
    _NOT_A_TREE_NAMES = tuple(_not_a_tree_writers())
    _IMAGE_NAMES = tuple(_image_writers())
    _DEPTH_NAMES = tuple(_depth_writers())
    _CAMERA_NAMES = tuple(_camera_writers())
    _CONFIG_NAMES = tuple(_config_writers())


_names_without_reading()


def write_corpus(folder: Path) -> list[Case]:
    """Write the bad files and the captures built on them into ``folder``; the cases."""
    folder = Path(folder)
    files = write_files(folder)
    synth_tree_folder(folder / "synth_good")
    for name in _CAMERA_NAMES:
        synth_tree_folder(folder / "trees" / f"camera-{name}", camera=files[name])
    for name in DATR_CLOUD_CASES:
        datr_frame_folder(folder / "datr" / f"cloud-{name}", cloud=files[name])
    for name, changes in ROW_PASS_CASES.items():
        row_pass_folder(folder / "passes" / name, **changes)
    for name in ("cam_nan_cx.json", "cam_pose_singular.json"):
        if name in files:
            row_pass_folder(folder / "passes" / f"camera-{name}", camera_1=files[name])
    row_pass_folder(folder / "synth_pass")
    (folder / "evaluate_data").mkdir(exist_ok=True)
    shutil.copytree(SYNTH_TREE, folder / "evaluate_data" / SYNTH_TREE.name)
    return cases(folder, files)


def run_case(case: Case, out: Path) -> tuple[int, str, str, float]:
    """Run one case in this process: (exit status, stdout, stderr, seconds)."""
    import contextlib
    import io
    import time

    from datr_tools.cli import main

    argv = [a.replace("{OUT}", str(out)) for a in case.argv]
    stdout, stderr = io.StringIO(), io.StringIO()
    start = time.monotonic()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        try:
            code = main(argv)
        except SystemExit as exit_:  # argparse's own refusals
            code = exit_.code if isinstance(exit_.code, int) else 2
    return code, stdout.getvalue(), stderr.getvalue(), time.monotonic() - start


def verdict(case: Case, code: int, stderr: str) -> str:
    """``clean``, ``traceback`` (an internal error), ``silent`` (exit 0) or ``unclear`` (another
    status, or a message that does not name the file)."""
    if "Traceback" in stderr or "internal error" in stderr:
        return "traceback"
    if code == 0:
        return "silent"
    command = case.argv[0]
    if code == case.code and f"datr {command}: error: " in stderr and case.names in stderr:
        return "clean"
    return "unclear"


if __name__ == "__main__":
    import collections
    import tempfile

    target = Path(sys.argv[1] if len(sys.argv) > 1 else "bad_inputs")
    corpus = write_corpus(target)
    if "--run" not in sys.argv:
        for case in corpus:
            print(case.name, " ".join(case.argv))
        print(f"{len(corpus)} cases in {target}")
        raise SystemExit(0)
    counts, times = collections.Counter(), collections.defaultdict(list)
    for case in corpus:
        with tempfile.TemporaryDirectory() as scratch:
            code, _, err, seconds = run_case(case, Path(scratch) / "out")
        result = verdict(case, code, err)
        counts[result] += 1
        times[case.argv[0]].append(seconds)
        line = err.strip().splitlines()[-1] if err.strip() else ""
        print(f"{result:9s} {seconds:6.2f}s {code} {case.name}: {line[:220]}", flush=True)
    print(dict(counts), f"of {len(corpus)} cases")
    for command, values in sorted(times.items()):
        print(f"{command}: {len(values)} cases, mean {np.mean(values):.2f} s, max {max(values):.2f} s")
