import numpy as np
import pytest
import trimesh

from datr_tools.errors import DatrInputError
from datr_tools.io.clouds import check_ply_body, read_cloud, read_mesh, write_cloud, write_mesh


@pytest.fixture
def points():
    rng = np.random.default_rng(0)
    return rng.uniform(-1, 1, (500, 3)) * [0.2, 0.3, 1.5]


def _ply(path, points, comment=None):
    header = "ply\nformat ascii 1.0\n" + (f"comment {comment}\n" if comment else "")
    header += f"element vertex {len(points)}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    path.write_text(header + "\n".join(" ".join(f"{v:.6f}" for v in p) for p in points) + "\n")
    return path


def test_ply_units_from_header_comment_and_declared(tmp_path, points):
    cloud = read_cloud(_ply(tmp_path / "mm.ply", points * 1000, "units mm"))
    np.testing.assert_allclose(cloud.points_m, points, atol=1e-6)
    assert (cloud.units, cloud.units_source) == ("mm", "PLY header comment")
    declared = read_cloud(_ply(tmp_path / "plain.ply", points * 100), units="centimetres")
    np.testing.assert_allclose(declared.points_m, points, atol=1e-6)
    assert declared.units_source == "declared"
    overridden = read_cloud(tmp_path / "mm.ply", units="m")
    assert "overrides mm" in overridden.units_source


def test_a_file_without_units_needs_them_declared(tmp_path, points):
    with pytest.raises(DatrInputError, match="does not state its units") as error:
        read_cloud(_ply(tmp_path / "plain.ply", points))
    assert "plain.ply" in str(error.value)
    np.save(tmp_path / "cloud.npy", points)
    with pytest.raises(DatrInputError, match="units"):
        read_cloud(tmp_path / "cloud.npy")
    np.testing.assert_allclose(read_cloud(tmp_path / "cloud.npy", units="m").points_m, points)
    with pytest.raises(DatrInputError, match="unknown unit"):
        read_cloud(tmp_path / "cloud.npy", units="inch")


def test_text_pcd_las_and_e57(tmp_path, points):
    import laspy
    import open3d as o3d
    import pye57

    (tmp_path / "c.xyz").write_text("# units: cm\n" + "\n".join(" ".join(f"{v:.4f}" for v in p) for p in points * 100))
    np.testing.assert_allclose(read_cloud(tmp_path / "c.xyz").points_m, points, atol=1e-6)

    o3d.io.write_point_cloud(str(tmp_path / "c.pcd"), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)))
    np.testing.assert_allclose(read_cloud(tmp_path / "c.pcd", units="m").points_m, points, atol=1e-6)

    header = laspy.LasHeader(point_format=3, version="1.4")
    header.scales, header.offsets = [1e-4] * 3, [0, 0, 0]
    header.vlrs.append(laspy.vlrs.known.WktCoordinateSystemVlr('LOCAL_CS["tree",UNIT["metre",1]]'))
    las = laspy.LasData(header)
    las.x, las.y, las.z = points.T
    las.write(tmp_path / "c.laz")
    cloud = read_cloud(tmp_path / "c.laz")
    np.testing.assert_allclose(cloud.points_m, points, atol=1e-4)
    assert cloud.units_source == "LAS coordinate system"

    e57 = pye57.E57(str(tmp_path / "c.e57"), mode="w")
    e57.write_scan_raw({"cartesianX": points[:, 0], "cartesianY": points[:, 1], "cartesianZ": points[:, 2]})
    e57.close()
    cloud = read_cloud(tmp_path / "c.e57")
    np.testing.assert_allclose(cloud.points_m, points, atol=1e-5)
    assert cloud.units == "m" and "E57" in cloud.units_source


def test_meshes_are_sampled_on_their_surface(tmp_path):
    box = trimesh.creation.box(extents=(0.1, 0.2, 1.0))
    write_mesh(tmp_path / "box.glb", box)
    cloud = read_cloud(tmp_path / "box.glb", mesh_points=2000)
    assert cloud.from_mesh and cloud.units == "m" and len(cloud.points_m) == 2000
    assert np.allclose(np.abs(cloud.points_m).max(axis=0), [0.05, 0.1, 0.5], atol=1e-6)
    # the points lie on the surface: one coordinate at a face in every point
    on_face = np.isclose(np.abs(cloud.points_m), [0.05, 0.1, 0.5], atol=1e-6).any(axis=1)
    assert on_face.all()
    write_mesh(tmp_path / "box.ply", box)
    assert read_cloud(tmp_path / "box.ply", mesh_points=100).from_mesh
    assert read_cloud(tmp_path / "box.ply", mesh_points=100).units_source == "PLY header comment"
    scaled = box.copy()
    scaled.apply_scale(1000)
    scaled.export(tmp_path / "box.stl")
    np.testing.assert_allclose(
        np.abs(read_cloud(tmp_path / "box.stl", units="mm", mesh_points=500).points_m).max(axis=0),
        [0.05, 0.1, 0.5],
        atol=1e-6,
    )
    write_mesh(tmp_path / "box.obj", box)
    assert read_cloud(tmp_path / "box.obj", mesh_points=100).units == "m"
    assert len(read_mesh(tmp_path / "box.obj").faces) == 12


def test_write_cloud_round_trip_keeps_metres(tmp_path, points):
    colors = np.tile([0.2, 0.4, 0.6], (len(points), 1))
    for name in ("c.ply", "c.xyz", "c.npy"):
        path = write_cloud(tmp_path / name, points, colors=colors if name == "c.ply" else None)
        cloud = read_cloud(path, units="m" if name == "c.npy" else None)
        np.testing.assert_allclose(cloud.points_m, points, atol=1e-6)
    assert np.allclose(read_cloud(tmp_path / "c.ply").colors, colors, atol=1 / 255)
    with pytest.raises(DatrInputError, match="cannot write"):
        write_cloud(tmp_path / "c.las", points)


def test_bad_inputs_name_the_file(tmp_path, points):
    with pytest.raises(DatrInputError, match="file not found"):
        read_cloud(tmp_path / "missing.ply", units="m")
    (tmp_path / "c.dat").write_text("1 2 3\n")
    with pytest.raises(DatrInputError, match="unsupported file type"):
        read_cloud(tmp_path / "c.dat", units="m")
    with pytest.raises(DatrInputError, match="empty or too small"):
        read_cloud(_ply(tmp_path / "few.ply", points[:3], "units m"))
    line = np.outer(np.linspace(0, 1, 50), [0, 0, 1])
    with pytest.raises(DatrInputError, match="degenerate") as error:
        read_cloud(_ply(tmp_path / "line.ply", line, "units m"))
    assert "line.ply" in str(error.value)
    (tmp_path / "bad.txt").write_text("1 2\n3 4\n")
    with pytest.raises(DatrInputError, match="3 columns"):
        read_cloud(tmp_path / "bad.txt", units="m")


def test_a_truncated_ply_is_refused_not_read_as_zero_points(tmp_path):
    import open3d as o3d

    points = np.random.default_rng(0).uniform(0.5, 2.0, (1000, 3))
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    for binary in (True, False):
        path = tmp_path / f"tree_{binary}.ply"
        o3d.io.write_point_cloud(str(path), cloud, write_ascii=not binary)
        np.testing.assert_allclose(read_cloud(path, units="m").points_m, points, atol=1e-4)  # ASCII: 6 digits
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
        with pytest.raises(DatrInputError, match=r"truncated PLY: the header declares 1000 vertices") as caught:
            read_cloud(path, units="m")
        assert path.name in str(caught.value)


def test_a_truncated_zed_cloud_is_refused(tmp_path):
    import open3d as o3d

    from datr_tools.io.zed_cloud import read_zed_cloud

    points = np.random.default_rng(0).uniform(500, 2000, (400, 3))
    path = tmp_path / "frame.ply"
    o3d.io.write_point_cloud(str(path), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)))
    assert len(read_zed_cloud(path, unit="mm").points_m) == 400
    path.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(DatrInputError, match="truncated PLY"):
        read_zed_cloud(path, unit="mm")


def test_body_check_passes_a_vertex_element_with_a_list_property(tmp_path):
    # a list property makes the row size variable: the body's size cannot be checked, and is not
    path = tmp_path / "listed.ply"
    header = (
        "ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
        "property float z\nproperty list uchar int neighbours\nend_header\n"
    )
    row = np.array([0, 0, 1], "<f4").tobytes() + bytes([1]) + np.array([1], "<i4").tobytes()
    path.write_bytes(header.encode() + row + row)
    check_ply_body(path)


def test_point_labels_are_written_and_read_back_with_their_names(tmp_path, points):
    from datr_tools.io.clouds import read_point_labels

    labels = np.arange(len(points)) % 3
    path = write_cloud(
        tmp_path / "labelled.ply", points, labels=labels, label_names=("observed", "completed", "inferred")
    )
    back, names = read_point_labels(path)
    assert np.array_equal(back, labels) and names == ("observed", "completed", "inferred")
    assert np.allclose(read_cloud(path).points_m, points)  # readers that ignore the label still read the points
    with pytest.raises(DatrInputError, match="label"):
        read_point_labels(write_cloud(tmp_path / "plain.ply", points))
