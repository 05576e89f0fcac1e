import json

import cv2
import numpy as np
import open3d as o3d
import pytest
import trimesh

from datr_tools.cli import main
from datr_tools.io.camera import Camera
from datr_tools.skeleton import TreeSkeleton
from datr_tools.skeleton.mesh import section_diameter
from datr_tools.synth.dataset import VAL_SEED_BASE, SynthConfig, read_frame, render_view_set, robot_cameras, tree_seeds
from datr_tools.synth.generator import generate_tree
from datr_tools.synth.render import render
from datr_tools.synth.scene import LABELS, SceneConfig, build_orchard_scene
from datr_tools.synth.stereo import StereoConfig, depth_sigma_m, simulate_stereo
from datr_tools.synth.views import CaptureConfig

SCALE = 0.2  # 240 x 384 frames keep these tests fast
RUN = ["synth", "--trees", "1", "--seed", "31", "--frames", "2", "--scale", str(SCALE), "--cloud-stride", "2"]


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    assert main([*RUN, "--out", str(out)]) == 0
    (tree_dir,) = [p for p in out.iterdir() if p.is_dir()]
    return out, tree_dir


def test_layout_and_file_formats(written):
    out, tree_dir = written
    assert (out / "config.json").exists()
    for name in ("tree.ply", "skeleton.json", "traits.json", "manifest.json"):
        assert (tree_dir / name).exists()
    traits = json.loads((tree_dir / "traits.json").read_text())
    assert {"trunk_diameter_cm", "branch_count", "tree_height_m"} <= set(traits) and traits["method"] == "ground_truth"
    manifest = json.loads((tree_dir / "manifest.json").read_text())
    assert manifest["tree_id"] == tree_dir.name and manifest["frames"] == 2 and manifest["labels"] == LABELS
    assert manifest["seed"] == tree_seeds(1, 31)[0][1]
    for index in ("0000", "0001"):
        camera = json.loads((tree_dir / "frames" / f"camera_{index}.json").read_text())
        assert {"fx", "fy", "cx", "cy", "width", "height", "baseline_m", "depth_scale", "pose"} <= set(camera)
        assert np.asarray(camera["pose"]).shape == (4, 4) and (camera["width"], camera["height"]) == (240, 384)
        depth = cv2.imread(str(tree_dir / "frames" / f"depth_{index}.png"), cv2.IMREAD_UNCHANGED)
        labels = cv2.imread(str(tree_dir / "frames" / f"labels_{index}.png"), cv2.IMREAD_UNCHANGED)
        rgb = cv2.imread(str(tree_dir / "frames" / f"rgb_{index}.png"), cv2.IMREAD_UNCHANGED)
        assert depth.dtype == np.uint16 and depth.shape == (384, 240) and (depth == 0).any() and (depth > 0).any()
        assert labels.dtype == np.uint8 and set(np.unique(labels)) <= set(LABELS.values()) and (labels == 1).any()
        assert rgb.dtype == np.uint8 and rgb.shape == (384, 240, 3)
        cloud = o3d.io.read_point_cloud(str(tree_dir / "frames" / f"cloud_{index}.ply"))
        points = np.asarray(cloud.points)
        assert len(points) > 1000 and np.all(points[:, 2] > 0) and np.max(points[:, 2]) <= 8.0 + 1e-3  # metres
    # The trajectory frame is two frames (the default stride) before the capture view in the pass:
    # 2 x 2 mph / 15 fps = 11.9 cm back along the row.
    step = (
        Camera.load(tree_dir / "frames" / "camera_0001.json").pose[:3, 3]
        - Camera.load(tree_dir / "frames" / "camera_0000.json").pose[:3, 3]
    )
    assert np.allclose(step, [-2 * 2 * 0.44704 / 15, 0, 0])


def test_trunk_diameter_matches_a_section_of_tree_ply(written):
    _, tree_dir = written
    mesh = trimesh.load(tree_dir / "tree.ply", process=False)
    skeleton = TreeSkeleton.load(tree_dir / "skeleton.json")
    trunk = skeleton.positions_m[skeleton.branch_nodes(0)]
    centre = [np.interp(0.3, trunk[:, 2], trunk[:, k]) for k in range(2)]
    diameter_cm = 100 * section_diameter(mesh, height_m=0.3, centre_xy=centre, search_radius_m=0.08)
    assert diameter_cm == pytest.approx(
        json.loads((tree_dir / "traits.json").read_text())["trunk_diameter_cm"], abs=0.1
    )


def test_tree_depth_lies_on_the_mesh_within_the_noise_model(written):
    _, tree_dir = written
    mesh = trimesh.load(tree_dir / "tree.ply", process=False)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)), o3d.core.Tensor(np.asarray(mesh.faces, np.uint32))
    )
    reach = int(np.ceil(StereoConfig().fattening_px * SCALE)) + 1
    for index in (0, 1):
        frame = read_frame(tree_dir / "frames", index)
        tree = (frame.labels == LABELS["target_tree"]) & (frame.depth_m > 0)
        # Away from edges (fattening reach): no flying pixel or stray patch, which the model puts
        # on thin structures only, so the depth is the surface's within the noise.
        others = (
            cv2.dilate(
                (frame.labels != LABELS["target_tree"]).astype(np.uint8), np.ones((2 * reach + 1,) * 2, np.uint8)
            )
            > 0
        )
        foot = int(np.ceil(StereoConfig().foot_reach_px * SCALE)) + 1  # where the trunk's foot may carry a stray patch
        feet = (
            cv2.dilate((frame.labels == LABELS["ground"]).astype(np.uint8), np.ones((2 * foot + 1,) * 2, np.uint8)) > 0
        )
        for pixels_used in (tree & ~others & ~feet,):
            assert pixels_used.sum() > 200
            points, pixels = frame.camera.unproject(frame.depth_m, pixels_used, world=True)
            distance = scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()
            sigma = depth_sigma_m(frame.depth_m[pixels[:, 0], pixels[:, 1]], frame.camera)
            assert np.mean(distance <= 3 * sigma + 0.001) >= 0.95  # + 1 mm: the PNG's millimetre steps


@pytest.fixture(scope="module")
def rendered():
    tree = generate_tree(41)
    scene = build_orchard_scene(tree, SceneConfig(sky="clear"), seed=41)
    config = SynthConfig(capture=CaptureConfig(resolution_scale=SCALE))
    camera = robot_cameras(tree, config, seed=41)[0]
    return tree, scene, render(scene, camera, sensor_seed=1)


def test_labels_agree_with_geometry(rendered):
    tree, _scene, view = rendered
    labels, depth, camera = view.labels, view.depth_m, view.camera
    assert {LABELS[k] for k in ("sky", "target_tree", "neighbour_tree", "ground", "back_row_tree")} <= set(
        np.unique(labels)
    )
    # The target tree alone, cast independently: labelled pixels are exactly its first hits.
    alone = o3d.t.geometry.RaycastingScene()
    alone.add_triangles(
        o3d.core.Tensor(tree.mesh.vertices.astype(np.float32)), o3d.core.Tensor(tree.mesh.faces.astype(np.uint32))
    )
    rays = camera.pixel_rays().reshape(-1, 3) @ camera.pose[:3, :3].T
    origins = np.broadcast_to(camera.pose[:3, 3], rays.shape)
    t_alone = (
        alone.cast_rays(o3d.core.Tensor(np.concatenate([origins, rays], 1).astype(np.float32)))["t_hit"]
        .numpy()
        .reshape(camera.shape)
    )
    target = labels == LABELS["target_tree"]
    assert np.allclose(depth[target], t_alone[target], atol=1e-4)
    hidden = np.isfinite(t_alone) & ~target
    assert np.all(depth[hidden] < t_alone[hidden])  # something nearer hides the tree there
    # Ground pixels lie on z = 0, sky pixels hit nothing, wires at their heights.
    points, pixels = camera.unproject(depth, world=True)
    label_of = labels[pixels[:, 0], pixels[:, 1]]
    assert np.allclose(points[label_of == LABELS["ground"], 2], 0.0, atol=1e-3)
    assert np.all(depth[labels == LABELS["sky"]] == 0)
    wire_z = points[label_of == LABELS["wire"], 2]
    if len(wire_z):
        assert np.min(np.abs(wire_z[:, None] - np.array(SceneConfig().wire_heights_m)[None]), axis=1).max() < 0.01


def test_rendered_depth_error_follows_sigma_z(rendered):
    _, _, view = rendered
    stereo = simulate_stereo(view.depth_m, view.camera, seed=3, labels=view.labels)
    clean = (
        (view.depth_m > 0) & (stereo.depth_m > 0) & ~stereo.fattened & ~stereo.spurious & ~stereo.flying & ~stereo.stray
    )
    z, error = view.depth_m[clean], (stereo.depth_m - view.depth_m)[clean]
    checked = 0
    for low, high in ((1.5, 2.5), (2.5, 4.0), (4.0, 6.0)):
        band = (z >= low) & (z < high)
        if band.sum() < 500:
            continue
        expected = np.sqrt(np.mean(depth_sigma_m(z[band], view.camera) ** 2))
        assert np.std(error[band]) == pytest.approx(expected, rel=0.2), (low, high)
        checked += 1
    assert checked >= 2


def test_same_seed_writes_the_same_files(written, tmp_path):
    _, tree_dir = written
    assert main([*RUN, "--out", str(tmp_path)]) == 0
    again = tmp_path / tree_dir.name
    for name in (
        "frames/rgb_0001.png",
        "frames/depth_0001.png",
        "frames/labels_0000.png",
        "traits.json",
        "skeleton.json",
    ):
        assert (again / name).read_bytes() == (tree_dir / name).read_bytes(), name


def test_validation_split_is_frozen_and_disjoint_from_training():
    val = tree_seeds(30, 0, split="val")
    assert val == tree_seeds(30, 12345, split="val")
    assert [s for _, s in val] == [VAL_SEED_BASE + i for i in range(30)] and val[0][0] == "r2s_val_00"
    train = {s for seed in range(20) for _, s in tree_seeds(20, seed)}
    assert len(train) == 400 and max(train) < VAL_SEED_BASE


def test_zero123pp_view_set_layout():
    tree = generate_tree(43)
    views = render_view_set(tree, "zero123pp", seed=43, size_px=48)
    assert len(views) == 7
    centre = (tree.mesh.bounds[0] + tree.mesh.bounds[1]) / 2
    elevations, azimuths = [], []
    for view in views:
        assert (view.labels == 1).any() and set(np.unique(view.labels)) <= {0, 1}
        offset = view.camera.pose[:3, 3] - centre
        elevations.append(np.degrees(np.arcsin(offset[2] / np.linalg.norm(offset))))
        azimuths.append(np.degrees(np.arctan2(offset[0], -offset[1])) % 360)
    assert np.allclose(elevations[1:], [20, -10, 20, -10, 20, -10], atol=1e-6)
    assert np.allclose(np.diff(azimuths[1:]), 60, atol=1e-6) and azimuths[1] == pytest.approx(30)
    assert len(render_view_set(tree, "random", seed=43, size_px=32, n_random=5)) == 5


def test_bad_arguments_exit_with_a_message(tmp_path, capsys):
    assert main(["synth", "--trees", "1", "--frames", "0", "--out", str(tmp_path)]) == 2
    assert "frames must be at least 1" in capsys.readouterr().err
    assert main(["synth", "--split", "val", "--trees", "31", "--out", str(tmp_path)]) == 2
    assert main(["synth", "--trees", "1", "--view-sets", "360", "--out", str(tmp_path)]) == 2


def test_second_validation_split_is_frozen_and_apart_from_the_first():
    first, second = tree_seeds(30, 0, split="val"), tree_seeds(30, 7, split="val2")
    assert second == tree_seeds(30, 0, split="val2") and second[0][0] == "r2s_val2_00"
    assert not {s for _, s in first} & {s for _, s in second}


def test_the_first_split_is_made_with_the_first_engine(tmp_path):
    from dataclasses import replace

    from datr_tools.synth.dataset import synthesize

    config = replace(SynthConfig(shadows=False), capture=replace(SynthConfig().capture, resolution_scale=0.1))
    (_tree_dir,) = synthesize(tmp_path, 1, 0, config, split="val")
    written = json.loads((tmp_path / "config.json").read_text())
    assert written["capture"]["intrinsics"] == "nominal" and written["stereo"]["stray_fraction"] == 0
    assert written["tree"]["young_fraction"] == 0


def test_release_form_is_read_back_like_a_field_frame(tmp_path):
    """datr synth --release-form: the masked RGBA and the ZED cloud (mm, camera frame) of the capture
    view, whose intrinsics the reader recovers exactly from the cloud's pixel lattice."""
    from datr_tools.io.frames import load_capture
    from datr_tools.recon import open_tree_captures

    assert (
        main(
            [
                "synth",
                "--trees",
                "1",
                "--seed",
                "5",
                "--scale",
                "0.25",
                "--release-form",
                "--no-shadows",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    (release,) = (tmp_path / "release").iterdir()
    truth = Camera.load(tmp_path / release.name / "frames" / "camera_0000.json")
    assert (release / "color" / "frame_0000.png").exists() and (release / "masked_depth_colormap").is_dir()
    header = (release / "point" / "frame_0000.ply").read_bytes()[:400]
    assert b"property double x" in header and b"units" not in header
    capture = load_capture(release / "color" / "frame_0000.png", cloud=release / "point" / "frame_0000.ply")
    assert any("inferred mm" in note for note in capture.notes) and any(
        "pixel lattice" in note for note in capture.notes
    )
    for name in ("fx", "fy", "cx", "cy"):
        assert getattr(capture.camera, name) == pytest.approx(getattr(truth, name), abs=1e-6)
    labels = cv2.imread(str(tmp_path / release.name / "frames" / "labels_0000.png"), cv2.IMREAD_UNCHANGED)
    tree = labels == LABELS["target_tree"]
    assert (capture.prior_mask & ~tree).sum() == 0 and capture.prior_mask.sum() > 0.8 * tree.sum()
    assert np.isfinite(capture.depth_m[capture.prior_mask]).mean() < 1.0  # edges without depth, as in the field
    (opened,) = open_tree_captures(release)
    assert opened.tree_id == release.name == "r2s_5_0000"
    assert json.loads((tmp_path / release.name / "manifest.json").read_text())["release"] == "release/r2s_5_0000"


def test_a_given_skeleton_is_filmed_with_its_own_truth(tmp_path, capsys):
    from datr_tools.data import packaged_path
    from datr_tools.synth.seeds import load_seed_skeleton
    from datr_tools.traits.definitions import traits_from_skeleton

    seed_file = packaged_path("seeds", "tree5.json")
    out = tmp_path / "given"
    assert main(["synth", "--from-skeleton", str(seed_file), "--scale", "0.1", "--no-shadows", "--out", str(out)]) == 0
    tree = out / "tree5"
    manifest = json.loads((tree / "manifest.json").read_text())
    assert manifest["mode"] == "skeleton" and manifest["source"] == "tree5.json"
    truth = traits_from_skeleton(load_seed_skeleton(seed_file))
    assert json.loads((tree / "traits.json").read_text())["branch_count"] == truth.branch_count
    assert np.allclose(TreeSkeleton.load(tree / "skeleton.json").positions_m, load_seed_skeleton(seed_file).positions_m)
    labels = cv2.imread(str(tree / "frames" / "labels_0000.png"), cv2.IMREAD_UNCHANGED)
    assert (labels == LABELS["target_tree"]).sum() > 100  # the camera films it like any tree


def test_a_given_skeleton_that_is_not_one_is_refused_by_name(tmp_path, capsys):
    bad = tmp_path / "notes.json"
    bad.write_text('{"trunk_points": []}')
    assert main(["synth", "--from-skeleton", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "notes.json" in capsys.readouterr().err
    twice = [str(bad), str(tmp_path / "other" / "notes.json")]
    assert main(["synth", "--from-skeleton", *twice, "--out", str(tmp_path / "o")]) == 2
    assert "two skeleton files" in capsys.readouterr().err
