"""Reading field frames: RGB/RGBA, depth formats, cameras, ZED clouds and their clear errors."""

import cv2
import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera, zed_x_mini_4mm
from datr_tools.io.frames import Capture, load_capture, load_synth_frame
from datr_tools.io.images import read_depth, read_rgb
from datr_tools.io.intrinsics import fit_intrinsics_to_mask, lattice_intrinsics, nominal_camera
from datr_tools.io.zed_cloud import cloud_to_depth, infer_cloud_unit, read_zed_cloud

CAMERA = zed_x_mini_4mm(portrait=True, resolution_scale=0.1)  # 120 x 192


def _write_ply(path, points, *, comment=None):
    header = "ply\nformat ascii 1.0\n" + (f"comment {comment}\n" if comment else "")
    header += f"element vertex {len(points)}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    path.write_text(header + "\n".join(" ".join(f"{v:.6f}" for v in p) for p in points) + "\n")
    return path


def _blob_cloud(camera, depth_m=1.5, n=4000, seed=0):
    """Points on a fronto-parallel patch that projects onto the image's centre region."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(camera.width * 0.3, camera.width * 0.7, n)
    v = rng.uniform(camera.height * 0.2, camera.height * 0.9, n)
    z = np.full(n, depth_m) + rng.normal(0, 0.01, n)
    return np.stack([(u - camera.cx) / camera.fx * z, (v - camera.cy) / camera.fy * z, z], axis=1)


@pytest.fixture
def frame_files(tmp_path):
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 255, (CAMERA.height, CAMERA.width, 3), dtype=np.uint8)
    depth_mm = rng.integers(800, 3000, CAMERA.shape).astype(np.uint16)
    depth_mm[:10] = 0
    cv2.imwrite(str(tmp_path / "rgb.png"), rgb[..., ::-1])
    cv2.imwrite(str(tmp_path / "depth.png"), depth_mm)
    CAMERA.save(tmp_path / "camera.json")
    return tmp_path, rgb, depth_mm


def test_rgb_channels_and_alpha_mask(tmp_path):
    bgra = np.zeros((8, 6, 4), np.uint8)
    bgra[..., 0], bgra[..., 2] = 10, 200  # blue 10, red 200 in OpenCV order
    bgra[2:5, 1:3, 3] = 255
    cv2.imwrite(str(tmp_path / "a.png"), bgra)
    rgb, alpha = read_rgb(tmp_path / "a.png")
    assert rgb.shape == (8, 6, 3) and rgb[0, 0].tolist() == [200, 0, 10]
    assert alpha.sum() == 6 and alpha[3, 2] and not alpha[0, 0]
    bgra[..., 3] = 255
    cv2.imwrite(str(tmp_path / "opaque.png"), bgra)
    assert read_rgb(tmp_path / "opaque.png")[1] is None
    cv2.imwrite(str(tmp_path / "grey.jpg"), np.full((8, 6), 90, np.uint8))
    grey, _ = read_rgb(tmp_path / "grey.jpg")
    assert grey.shape == (8, 6, 3) and abs(int(grey[0, 0, 0]) - 90) <= 2


def test_depth_png_npy_and_invalid_values(tmp_path, frame_files):
    folder, _, depth_mm = frame_files
    depth = read_depth(folder / "depth.png")
    assert depth.dtype == np.float32
    assert np.isnan(depth[:10]).all()
    np.testing.assert_allclose(depth[10:], depth_mm[10:] / 1000.0, rtol=1e-6)
    assert read_depth(folder / "depth.png", depth_scale_m=0.0001)[20, 5] == pytest.approx(depth_mm[20, 5] * 1e-4)
    metres = np.array([[1.0, 0.0, np.nan], [np.inf, -2.0, 2.5]], np.float32)
    np.save(tmp_path / "d.npy", metres)
    loaded = read_depth(tmp_path / "d.npy")
    assert np.isfinite(loaded).tolist() == [[True, False, False], [False, False, True]]
    assert loaded[1, 2] == pytest.approx(2.5)


def test_exr_depth_reads_or_says_why(tmp_path):
    path = tmp_path / "d.exr"
    depth = np.full((4, 5), 1.25, np.float32)
    if cv2.haveImageWriter(str(path)):
        cv2.imwrite(str(path), depth)
        np.testing.assert_allclose(read_depth(path), depth)
    else:
        path.write_bytes(b"\x76\x2f\x31\x01 not really")
        with pytest.raises(DatrInputError, match=r"d\.exr.*cannot read EXR"):
            read_depth(path)


@pytest.mark.parametrize(
    "name, content, message",
    [
        ("missing.png", None, "depth file not found"),
        ("eight_bit.png", "uint8", "unknown"),
        ("ints.npy", "int", "unknown unit"),
        ("zeros.png", "zeros", "no valid pixel"),
        ("broken.png", "garbage", "cannot read"),
        ("depth.tiff", "tiff", "unknown unit"),
    ],
)
def test_bad_depth_files_name_the_file(tmp_path, name, content, message):
    path = tmp_path / name
    if content == "uint8":
        cv2.imwrite(str(path), np.full((4, 4), 9, np.uint8))
    elif content == "int":
        np.save(path, np.ones((4, 4), np.int32))
    elif content == "zeros":
        cv2.imwrite(str(path), np.zeros((4, 4), np.uint16))
    elif content in ("garbage", "tiff"):
        path.write_bytes(b"not an image at all")
    with pytest.raises(DatrInputError, match=message) as error:
        read_depth(path)
    assert name in str(error.value)


def test_a_corrupt_png_says_what_the_decoder_said_and_prints_nothing_else(tmp_path, capfd):
    import cv2

    good = tmp_path / "good.png"
    cv2.imwrite(str(good), np.random.default_rng(0).integers(0, 255, (40, 40, 3), dtype=np.uint8))
    data = bytearray(good.read_bytes())
    for k in range(60, len(data) - 20):  # signature and header kept, the rest scrambled
        data[k] ^= 0x5A
    corrupt = tmp_path / "corrupt.png"
    corrupt.write_bytes(bytes(data))
    with pytest.raises(DatrInputError, match=r"corrupt\.png: cannot read the RGB image \(libpng error"):
        read_rgb(corrupt)
    assert capfd.readouterr().err == ""
    assert read_rgb(good)[0].shape == (40, 40, 3)


def test_unreadable_rgb_names_the_file(tmp_path):
    (tmp_path / "bad.png").write_bytes(b"\x89PNG broken")
    with pytest.raises(DatrInputError, match=r"bad\.png.*cannot read the RGB"):
        read_rgb(tmp_path / "bad.png")
    with pytest.raises(DatrInputError, match=r"nothing\.png.*not found"):
        read_rgb(tmp_path / "nothing.png")


def test_load_capture_with_depth_and_camera(frame_files):
    folder, rgb, depth_mm = frame_files
    capture = load_capture(folder / "rgb.png", depth=folder / "depth.png", camera=folder / "camera.json")
    assert capture.rgb.tolist() == rgb.tolist()
    assert capture.camera.to_dict() == Camera.load(folder / "camera.json").to_dict()
    assert capture.depth_source == "depth" and capture.prior_mask is None
    assert capture.depth_m[50, 50] == pytest.approx(depth_mm[50, 50] / 1000)
    assert not capture.rgb.flags.writeable and not capture.depth_m.flags.writeable
    assert set(capture.sources) == {"rgb", "depth", "camera"}


def test_depth_png_uses_the_camera_depth_scale(tmp_path, frame_files):
    folder, _, depth_mm = frame_files
    from dataclasses import replace

    replace(CAMERA, depth_scale=0.0005).save(tmp_path / "half_mm.json")
    capture = load_capture(folder / "rgb.png", depth=folder / "depth.png", camera=tmp_path / "half_mm.json")
    assert capture.depth_m[50, 50] == pytest.approx(depth_mm[50, 50] * 0.0005)


def test_size_mismatch_names_the_depth_file(tmp_path, frame_files):
    folder, _, _ = frame_files
    cv2.imwrite(str(tmp_path / "small_depth.png"), np.full((10, 10), 1000, np.uint16))
    with pytest.raises(DatrInputError, match=r"small_depth\.png.*10x10.*120x192"):
        load_capture(folder / "rgb.png", depth=tmp_path / "small_depth.png", camera=folder / "camera.json")


def test_camera_size_mismatch_names_the_camera(tmp_path, frame_files):
    folder, _, _ = frame_files
    zed_x_mini_4mm(resolution_scale=0.2).save(tmp_path / "other.json")
    with pytest.raises(DatrInputError, match=r"other\.json.*240x384"):
        load_capture(folder / "rgb.png", depth=folder / "depth.png", camera=tmp_path / "other.json")


def test_missing_intrinsics_for_a_non_zed_size(tmp_path):
    cv2.imwrite(str(tmp_path / "square.png"), np.zeros((50, 50, 3), np.uint8))
    cv2.imwrite(str(tmp_path / "depth.png"), np.full((50, 50), 1000, np.uint16))
    with pytest.raises(DatrInputError, match=r"square\.png.*no camera intrinsics.*50x50"):
        load_capture(tmp_path / "square.png", depth=tmp_path / "depth.png")


def test_nominal_intrinsics_when_no_camera(frame_files):
    folder, _, _ = frame_files
    capture = load_capture(folder / "rgb.png", depth=folder / "depth.png")
    assert capture.camera.fx == pytest.approx(CAMERA.fx) and capture.camera.cx == pytest.approx(CAMERA.cx)
    assert any("nominal ZED X Mini" in note for note in capture.notes)
    landscape = nominal_camera(960, 600)
    assert landscape.width == 960 and landscape.fx == pytest.approx(1333.33 / 2, rel=1e-3)


def test_missing_depth_and_cloud(frame_files):
    folder, _, _ = frame_files
    with pytest.raises(DatrInputError, match=r"rgb\.png.*depth image or a ZED cloud"):
        load_capture(folder / "rgb.png", camera=folder / "camera.json")


def test_cloud_units_declared_inferred_or_refused(tmp_path):
    points_m = _blob_cloud(CAMERA)
    metres = read_zed_cloud(_write_ply(tmp_path / "m.ply", points_m))
    assert metres.unit == "m" and "inferred" in metres.unit_reason
    millimetres = read_zed_cloud(_write_ply(tmp_path / "mm.ply", points_m * 1000))
    assert millimetres.unit == "mm"
    np.testing.assert_allclose(millimetres.points_m, metres.points_m, atol=1e-6)
    declared = read_zed_cloud(_write_ply(tmp_path / "h.ply", points_m * 1000, comment="unit mm"))
    assert declared.unit == "mm" and declared.unit_reason == "declared in the PLY header"
    # a declared unit that makes the depths implausible (1.5 mm, or 1,500 m) is refused with the likely unit
    with pytest.raises(DatrInputError, match=r"m\.ply: median depth 0\.0015 m with the unit mm .*likely in m"):
        read_zed_cloud(tmp_path / "m.ply", unit="mm")
    with pytest.raises(DatrInputError, match=r"mm\.ply: median depth 1\.5e\+03 m with the unit m .*likely in mm"):
        read_zed_cloud(tmp_path / "mm.ply", unit="m")
    with pytest.raises(DatrInputError, match=r"odd\.ply.*cannot tell the cloud's unit"):
        read_zed_cloud(_write_ply(tmp_path / "odd.ply", points_m * 40))
    with pytest.raises(DatrInputError, match=r"feet\.ply.*unknown unit 'ft'"):
        read_zed_cloud(_write_ply(tmp_path / "feet.ply", points_m, comment="unit ft"))
    with pytest.raises(DatrInputError, match="unknown cloud unit"):
        read_zed_cloud(tmp_path / "m.ply", unit="inch")
    assert infer_cloud_unit(np.array([[0, 0, 2.0]]))[0] == "m"


def test_unreadable_cloud_names_the_file(tmp_path):
    (tmp_path / "junk.ply").write_text("this is not a ply")
    with pytest.raises(DatrInputError, match=r"junk\.ply.*not a PLY"):
        read_zed_cloud(tmp_path / "junk.ply")


def test_cloud_stands_in_for_depth(tmp_path, frame_files):
    folder, _, _ = frame_files
    points = _blob_cloud(CAMERA, depth_m=1.5)
    _write_ply(tmp_path / "cloud.ply", points * 1000)
    capture = load_capture(folder / "rgb.png", camera=folder / "camera.json", cloud=tmp_path / "cloud.ply")
    assert capture.depth_source == "cloud"
    valid = np.isfinite(capture.depth_m)
    assert 0.1 < valid.mean() < 0.16  # 4000 points on the middle 40 % x 70 % of the image
    rows, cols = np.nonzero(valid)
    assert cols.min() >= 0.3 * CAMERA.width - 1 and rows.max() <= 0.9 * CAMERA.height + 1
    assert np.nanmedian(capture.depth_m) == pytest.approx(1.5, abs=0.01)
    assert any("cloud unit mm" in note for note in capture.notes)


def test_cloud_outside_the_view_is_refused(tmp_path, frame_files):
    folder, _, _ = frame_files
    behind = _blob_cloud(CAMERA) + np.array([50.0, 0, 0])
    _write_ply(tmp_path / "away.ply", behind)
    with pytest.raises(DatrInputError, match=r"away\.ply.*no cloud point projects"):
        load_capture(folder / "rgb.png", camera=folder / "camera.json", cloud=tmp_path / "away.ply")


def test_cloud_to_depth_keeps_the_nearest_point():
    camera = CAMERA
    ray = np.array([(10 - camera.cx) / camera.fx, (20 - camera.cy) / camera.fy, 1.0])
    depth = cloud_to_depth(np.stack([ray * 2.0, ray * 1.2, ray * 3.0]), camera)
    assert depth[20, 10] == pytest.approx(1.2)
    assert np.isfinite(depth).sum() == 1


def _lattice_cloud(camera: Camera, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A depth map back-projected at some pixels of ``camera`` (as a ZED writes its cloud) and its mask."""
    rng = np.random.default_rng(seed)
    mask = np.zeros(camera.shape, bool)
    mask[40:150, 30:60] = True
    mask[60:70, 60:100] = True
    depth = np.where(mask, np.round(rng.uniform(1300, 1500, camera.shape)) / 1000, np.nan)  # whole millimetres
    points, _ = camera.unproject(depth, mask)
    return points, mask


def test_intrinsics_read_off_the_pixel_lattice():
    true_camera = Camera(fx=131.3, fy=127.9, cx=79.37, cy=61.81, width=120, height=192)
    points, mask = _lattice_cloud(true_camera)
    fit = lattice_intrinsics(points, mask)
    assert fit.inside_fraction == 1.0 and fit.mask_coverage == 1.0
    for name in ("fx", "fy", "cx", "cy"):
        assert getattr(fit.camera, name) == pytest.approx(getattr(true_camera, name), abs=1e-6), name
    jittered = points + np.random.default_rng(1).normal(0, 1e-4, points.shape)  # not a depth map any more
    assert lattice_intrinsics(jittered, mask) is None


def test_view_of_a_lattice_cloud_in_any_axis_orientation():
    from datr_tools.traits.view import view_from_cloud

    camera = Camera(fx=131.3, fy=127.9, cx=79.37, cy=61.81, width=120, height=192)
    points, mask = _lattice_cloud(camera)
    view = view_from_cloud(points, mask=mask)
    assert view.mask_kind == "segmentation" and view.frame_known and view.camera.fx == pytest.approx(131.3)
    upside_down = points * [1, -1, -1]  # turned 180 degrees about x
    rebuilt = view_from_cloud(upside_down)
    assert rebuilt.mask_kind == "valid_depth" and not rebuilt.frame_known
    assert rebuilt.mask.sum() == mask.sum() and rebuilt.camera.fy == pytest.approx(127.9)
    np.testing.assert_allclose(rebuilt.camera_to_points[:3, :3], np.diag([1.0, -1.0, -1.0]))
    assert view_from_cloud(points + np.random.default_rng(2).normal(0, 1e-4, points.shape)) is None


def test_intrinsics_fitted_from_cloud_and_mask(tmp_path):
    true_camera = Camera(fx=130.0, fy=128.0, cx=75.0, cy=70.0, width=120, height=192)
    near, far = _blob_cloud(true_camera, depth_m=1.2, n=8000), _blob_cloud(true_camera, depth_m=2.0, n=8000, seed=1)
    points = np.concatenate([near[near[:, 0] < 0], far[far[:, 1] > 0.2]])  # an L-shaped object
    mask = np.isfinite(cloud_to_depth(points, true_camera))
    fit = fit_intrinsics_to_mask(points, mask, initial=CAMERA, working_scale=1.0)
    assert fit.inside_fraction > 0.98
    assert fit.camera.fx == pytest.approx(130, rel=0.03) and fit.camera.cx == pytest.approx(75, abs=3)
    assert fit.camera.cy == pytest.approx(70, abs=3)


def test_datr_release_frame(sample_data):
    """DATR's RGBA + ZED cloud (mm, camera frame), no depth, no camera."""
    capture = load_capture(
        sample_data / "field_tree/color/frame_00001.png", cloud=sample_data / "field_tree/point/frame_00001.ply"
    )
    assert capture.depth_source == "cloud" and capture.prior_mask is not None
    assert capture.camera.shape == (1920, 1200)
    # the intrinsics read off the cloud's pixel lattice put every point on the alpha mask, one per pixel
    valid = np.isfinite(capture.depth_m)
    assert (valid & capture.prior_mask).sum() == valid.sum() == len(capture.cloud_m)
    assert (capture.camera.fx, capture.camera.fy) == pytest.approx((1262.2804, 1262.2804), abs=1e-3)
    assert (capture.camera.cx, capture.camera.cy) == pytest.approx((941.1611, 582.8265), abs=1e-3)
    assert 0.9 < np.nanmedian(capture.depth_m) < 2.0
    assert any("pixel lattice" in note for note in capture.notes) and any(
        "inferred mm" in note for note in capture.notes
    )
    nominal = load_capture(
        sample_data / "field_tree/color/frame_00001.png",
        cloud=sample_data / "field_tree/point/frame_00001.ply",
        intrinsics="nominal",
    )
    nominal_valid = np.isfinite(nominal.depth_m)
    assert (nominal_valid & nominal.prior_mask).sum() / nominal_valid.sum() < 0.8


def test_capture_checks_shapes():
    with pytest.raises(DatrInputError, match="depth has shape"):
        Capture(rgb=np.zeros((192, 120, 3), np.uint8), depth_m=np.ones((10, 10)), camera=CAMERA)
    with pytest.raises(DatrInputError, match="camera is"):
        Capture(rgb=np.zeros((10, 10, 3), np.uint8), depth_m=np.ones((10, 10)), camera=CAMERA)


def test_synth_frame_layout(tmp_path, frame_files):
    folder, _, _ = frame_files
    frames = tmp_path / "tree_0001" / "frames"
    frames.mkdir(parents=True)
    for kind, suffix in (("rgb", "png"), ("depth", "png"), ("camera", "json")):
        (frames / f"{kind}_0003.{suffix}").write_bytes((folder / f"{kind}.{suffix}").read_bytes())
    capture = load_synth_frame(tmp_path / "tree_0001", 3)
    assert capture.sources["depth"].name == "depth_0003.png"
    with pytest.raises(DatrInputError, match="frame 0 has no rgb"):
        load_synth_frame(tmp_path / "tree_0001", 0)
