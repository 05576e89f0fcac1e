"""Each masking stage on the small analytic orchard frame (see conftest.py)."""

import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import zed_x_mini_4mm
from datr_tools.mask.cleanup import CleanupConfig, attached_components, clean_up, fill_small_holes, peel_bleeding
from datr_tools.mask.distance import DistanceFilterConfig, central_tree_depth, distance_filter
from datr_tools.mask.ground import GroundFilterConfig, fit_ground_plane, ground_filter, height_above_plane, refit_plane
from datr_tools.mask.kmeans import kmeans
from datr_tools.mask.neighbours import NeighbourFilterConfig, neighbour_filter, wire_mask
from datr_tools.mask.sky import (
    ColourSkyEstimator,
    SkyMaskConfig,
    make_sky_estimator,
    register_sky_estimator,
    sky_estimator_names,
    sky_mask,
)
from datr_tools.mask.target import find_trunks, lowest_structure_choice, trunk_run_bottom

from .orchard_scene import orchard_frame  # noqa: F401  (fixture)

TREE_DEPTH_M = 2.0  # the orchard_frame fixture's geometry (conftest.py)
CAMERA_HEIGHT_M = 1.2


def test_distance_filter_finds_the_tree_and_drops_the_far_row(orchard_frame):
    capture, labels = orchard_frame
    everything = np.ones(capture.shape, bool)
    assert central_tree_depth(capture.depth_m, everything, config=DistanceFilterConfig()) == pytest.approx(
        TREE_DEPTH_M, abs=0.05
    )
    result = distance_filter(capture.depth_m, everything, debug=True)
    assert result.info["max_depth_m"] == pytest.approx(TREE_DEPTH_M + 0.8, abs=0.05)
    assert not result.mask[labels == 4].any()  # the far row at 5.5 m
    assert result.mask[labels == 1].all()
    assert result.mask[~np.isfinite(capture.depth_m)].all()  # invalid depth is left to the sky stage
    assert set(result.debug) == {"in_range", "invalid_depth"}
    strict = distance_filter(
        capture.depth_m, everything, config=DistanceFilterConfig(keep_invalid_depth=False, max_depth_m=2.5)
    )
    assert strict.info["threshold_source"] == "given"
    assert not strict.mask[~np.isfinite(capture.depth_m)].any()


def test_distance_filter_needs_central_depth():
    depth = np.full((20, 30), np.nan, np.float32)
    depth[:, :3] = 2.0
    with pytest.raises(DatrInputError, match="central image columns"):
        distance_filter(depth, np.ones(depth.shape, bool))


def test_sky_estimator_separates_sky_from_bark(orchard_frame):
    capture, labels = orchard_frame
    probability = ColourSkyEstimator(SkyMaskConfig()).sky_probability(capture.rgb, capture.depth_m, capture.camera)
    assert probability.dtype == np.float32 and probability.shape == capture.shape
    assert (probability[labels == 0] > 0.5).mean() > 0.95
    assert (probability[labels == 1] > 0.5).mean() < 0.01


def test_sky_stage_keeps_one_pixel_branches(orchard_frame):
    capture, labels = orchard_frame
    result = sky_mask(capture.rgb, capture.depth_m, capture.camera, np.ones(capture.shape, bool), debug=True)
    from datr_tools.evaluate.masks import thin_structure_mask

    target = labels == 1
    thin = thin_structure_mask(target)
    assert thin.sum() > 100
    assert result.mask[thin].mean() > 0.99
    assert result.mask[labels == 0].mean() < 0.05
    assert result.info["estimator"] == "colour" and "sky_probability" in result.debug


def test_sky_estimators_are_pluggable(orchard_frame):
    capture, _ = orchard_frame

    class TopHalf:
        name = "top_half"

        def __init__(self, config):
            pass

        def sky_probability(self, rgb, depth_m, camera):
            probability = np.zeros(rgb.shape[:2], np.float32)
            probability[: rgb.shape[0] // 2] = 1
            return probability

    register_sky_estimator("top_half", TopHalf)
    assert {"colour", "depth_pro", "top_half"} <= set(sky_estimator_names())
    result = sky_mask(
        capture.rgb,
        capture.depth_m,
        capture.camera,
        np.ones(capture.shape, bool),
        config=SkyMaskConfig(estimator="top_half"),
    )
    assert not result.mask[: capture.shape[0] // 2].any() and result.mask[capture.shape[0] // 2 :].all()
    with pytest.raises(DatrInputError, match="unknown sky estimator 'nope'"):
        make_sky_estimator(SkyMaskConfig(estimator="nope"))


def test_depth_pro_adapter_says_what_it_needs(tmp_path):
    with pytest.raises(DatrInputError, match="depth_pro_checkpoint"):
        make_sky_estimator(SkyMaskConfig(estimator="depth_pro"))
    with pytest.raises(DatrInputError, match="checkpoint not found"):
        make_sky_estimator(SkyMaskConfig(estimator="depth_pro", depth_pro_checkpoint=str(tmp_path / "depth_pro.pt")))
    (tmp_path / "depth_pro.pt").write_bytes(b"")
    try:
        import depth_pro  # noqa: F401
    except ImportError:
        with pytest.raises(DatrInputError, match="needs the depth_pro package"):
            make_sky_estimator(
                SkyMaskConfig(estimator="depth_pro", depth_pro_checkpoint=str(tmp_path / "depth_pro.pt"))
            )


def test_ground_plane_and_filter(orchard_frame):
    capture, labels = orchard_frame
    plane, info = fit_ground_plane(capture.depth_m, capture.camera)
    assert plane is not None and info["up_prior"].startswith("camera -y")
    np.testing.assert_allclose(plane[:3], [0, -1, 0], atol=0.02)
    assert plane[3] == pytest.approx(CAMERA_HEIGHT_M, abs=0.02)
    heights = height_above_plane(capture.depth_m, capture.camera, plane)
    assert np.nanmedian(np.abs(heights[labels == 3])) < 0.02
    result = ground_filter(capture.depth_m, capture.camera, np.ones(capture.shape, bool))
    near_ground = (labels == 3) & (capture.depth_m < TREE_DEPTH_M + 0.8)  # what the distance filter leaves
    assert result.mask[near_ground].mean() < 0.02
    assert result.mask[labels == 1].mean() > 0.95


def test_ground_plane_is_the_same_on_every_run(orchard_frame):
    capture, _ = orchard_frame
    planes = [fit_ground_plane(capture.depth_m, capture.camera)[0] for _ in range(3)]
    assert all(np.array_equal(plane, planes[0]) for plane in planes)


def test_plane_refit_converges_from_nearby_starts_and_ignores_what_stands_on_it():
    rng = np.random.default_rng(0)
    ground = np.column_stack([rng.uniform(-2, 2, 3000), 1.2 + rng.normal(0, 0.005, 3000), rng.uniform(1, 6, 3000)])
    standing = np.column_stack([rng.uniform(-0.1, 0.1, 600), rng.uniform(-0.5, 1.1, 600), rng.uniform(1.9, 2.1, 600)])
    points = np.concatenate([ground, standing])
    truth = np.array([0.0, -1.0, 0.0, 1.2])
    tilted = np.array([0.0, -np.cos(0.02), np.sin(0.02), 1.2])  # a RANSAC draw 1.1 degrees off
    shifted = truth + [0, 0, 0, 0.008]
    (first, inliers), (second, _) = (refit_plane(points, start, 0.03, 10) for start in (tilted, shifted))
    assert np.array_equal(first, second)
    np.testing.assert_allclose(first, truth, atol=2e-3)
    assert 2990 <= inliers <= 3000 + 40  # the ground, and only the foot of what stands on it


def test_ground_filter_without_ground_passes_the_mask():
    camera = zed_x_mini_4mm(resolution_scale=0.1)
    depth = np.full(camera.shape, np.nan, np.float32)
    depth[20:40, 50:70] = 2.0
    mask = np.ones(camera.shape, bool)
    result = ground_filter(depth, camera, mask)
    assert result.info["plane"] is None and result.mask.all()
    assert not ground_filter(depth, camera, mask, config=GroundFilterConfig(enabled=False)).info["enabled"]


def test_neighbour_filter_drops_the_neighbour_tree(orchard_frame):
    capture, labels = orchard_frame
    before = distance_filter(capture.depth_m, np.ones(capture.shape, bool)).mask
    before = ground_filter(capture.depth_m, capture.camera, before & np.isfinite(capture.depth_m)).mask
    target_column, trunks, _, _ = find_trunks(before, capture.camera.fx / TREE_DEPTH_M)
    assert abs(target_column - capture.shape[1] // 2) <= 3 and len(trunks) == 2
    target = lowest_structure_choice(before, capture.depth_m, capture.camera, TREE_DEPTH_M, single_tree=False)
    assert target.target is not None and target.target.column_px == target_column
    result = neighbour_filter(capture.depth_m, capture.camera, before, TREE_DEPTH_M, target, debug=True)
    assert result.mask[labels == 2].mean() < 0.05
    assert result.mask[(labels == 1) & before].mean() > 0.97
    assert {"cluster_labels", "cluster_owner", "cluster_kept", "wires"} <= set(result.debug)
    kept, owner = result.debug["cluster_kept"], result.debug["cluster_owner"]
    assert kept[owner == 1].all() and not kept[owner == 2].any()
    assert result.info["clusters_by_owner"]["target"] > 0 and result.info["clusters_by_owner"]["neighbour"] > 0
    passed = neighbour_filter(
        capture.depth_m, capture.camera, before, TREE_DEPTH_M, target, config=NeighbourFilterConfig(enabled=False)
    )
    assert (passed.mask == before).all() and not passed.info["enabled"]


def test_wires_are_found_but_not_branches():
    mask = np.zeros((120, 200), bool)
    mask[40, 5:195] = True  # a wire across the frame
    mask[60:62, 50:80] = True  # a short horizontal twig
    mask[10:110, 98:110] = True  # a trunk crossing the wire
    wires = wire_mask(mask, 0.01)
    assert wires[40, 10:90].all() and wires[40, 120:190].all()
    assert not wires[60:62].any()
    assert not wires[40, 100:108].any()


def test_kmeans_converges_to_the_blobs():
    rng = np.random.default_rng(0)
    points = np.concatenate([rng.normal(0, 0.1, (100, 2)), rng.normal(5, 0.1, (100, 2))])
    centres, labels = kmeans(points, np.array([[1.0, 1.0], [4.0, 4.0], [100.0, 100.0]]), 5)
    assert len(centres) == 2  # the empty third cluster is dropped
    np.testing.assert_allclose(sorted(centres[:, 0]), [0, 5], atol=0.05)
    assert (labels[:100] == labels[0]).all() and (labels[100:] != labels[0]).all()


def test_cleanup_keeps_thin_branches_attached_and_drops_specks():
    mask = np.zeros((100, 100), bool)
    mask[20:95, 48:53] = True  # trunk
    mask[40, 53:90] = True  # 1 px branch
    mask[60, 20:48] = True
    mask[30, 60:80] = True  # a branch fragment 3 px above the 1 px branch's row: attached
    mask[5:8, 5:8] = True  # a far speck
    mask[70, 50] = False  # a one-pixel stereo hole in the trunk
    kept, info = attached_components(mask, (94, 50), max_gap_px=12, max_rounds=2, seed_box_px=10)
    assert kept[40, 53:90].all() and kept[60, 20:48].all() and kept[30, 60:80].all()
    assert not kept[5:8, 5:8].any()
    assert info["components"] == 3
    assert fill_small_holes(kept, 4)[70, 50]
    rgb = np.zeros((100, 100, 3), np.uint8)
    result = clean_up(
        mask,
        rgb=rgb,
        depth_m=np.full((100, 100), 2.0, np.float32),
        trunk_pixel=(94, 50),
        pixels_per_m=200.0,
        config=CleanupConfig(max_edge_bleed_px=0),
    )
    assert result.mask[40, 53:90].all() and not result.mask[5:8, 5:8].any() and result.mask[70, 50]


def test_attached_components_follow_a_chain_of_fragments_round_by_round():
    mask = np.zeros((60, 200), bool)
    mask[10:58, 10:14] = True  # trunk
    for start in (22, 62, 102, 142):  # fragments 9 px apart, each reached from the last
        mask[30, start : start + 32] = True
    mask[38, 176:184] = True  # reached from the last fragment only (8.9 px)
    tree = mask.copy()
    mask[5:8, 185:190] = True  # a speck 23 px from it
    grown, info = attached_components(mask, (57, 12), max_gap_px=9.0, max_rounds=6, seed_box_px=10)
    assert np.array_equal(grown, tree)
    assert info["growth_rounds"] == 6 and info["kept_components"] == 6
    short, _ = attached_components(mask, (57, 12), max_gap_px=9.0, max_rounds=2, seed_box_px=10)
    assert short[30, 62:94].all() and not short[30, 102:].any()


def test_peeling_removes_bleeding_but_not_a_one_pixel_branch():
    rgb = np.full((40, 40, 3), (150, 190, 235), np.uint8)  # sky
    rgb[:, 19] = (70, 55, 45)  # a 1 px branch
    depth = np.full((40, 40), np.nan, np.float32)
    depth[:, 16:23] = 2.0  # the branch's depth bled 3 px each side
    mask = np.isfinite(depth)
    peeled = peel_bleeding(mask, rgb, depth, 3, 12.0, 1.3)
    assert peeled[:, 19].all()
    assert not peeled[:, 16:19].any() and not peeled[:, 20:23].any()
    near_background = np.where(mask, 2.0, 2.2).astype(np.float32)  # background right behind: no bleeding there
    assert peel_bleeding(mask, rgb, near_background, 3, 12.0, 1.3).sum() == mask.sum()


def test_the_trunks_own_run_ends_at_its_foot_below_a_crossing_branch():
    mask = np.zeros((1920, 1200), bool)
    mask[0:1600, 590:620] = True  # trunk
    mask[1300:1330, 400:900] = True  # a branch crossing it
    vertical_gap = mask.copy()
    vertical_gap[1330:1360, 590:620] = False  # no depth just below the crossing (edge loss)
    mask[1450:1800, 700:715] = True  # a branch drooping beside the trunk, lower than its foot
    vertical_gap[1450:1800, 700:715] = True
    assert trunk_run_bottom(vertical_gap, 605, 900.0) == 1599
    _target, _, lowest, _ = find_trunks(vertical_gap, 900.0)
    assert lowest == 1799  # the whole mask's lowest vertical structure


def test_the_tree_frame_tries_the_trunks_own_foot_when_the_first_seed_gives_no_trunk_axis():
    from datr_tools.mask.tree_frame import tree_frame_transform

    camera = zed_x_mini_4mm(resolution_scale=0.5)
    rng = np.random.default_rng(0)
    down = np.linspace(-0.9, 0.6, 1500)  # camera y points down: the foot at y = 0.6
    trunk = np.stack([rng.uniform(-0.015, 0.015, down.size), down, 1.4 + rng.uniform(0, 0.005, down.size)], axis=1)
    t = np.linspace(0, 1, 200)[:, None]
    joint, bend, tip = np.array([0.0, 0.2, 1.4]), np.array([0.15, 0.35, 1.38]), np.array([0.45, 0.7, 1.38])
    branch = np.concatenate([joint + t * (bend - joint), bend + t * (tip - bend)])  # droops 40 deg, lower than the foot
    points = np.concatenate([trunk, branch])

    def pixel(point):
        ((u, v),) = camera.project(np.array([point]), world=False)[0]
        return int(round(v)), int(round(u))

    _, alone = tree_frame_transform(points, camera, None, trunk_pixel=pixel(tip))
    _, info = tree_frame_transform(
        points, camera, None, trunk_pixel=pixel(tip), second_trunk_pixel=pixel([0.0, 0.6, 1.4])
    )
    assert alone["base_camera_m"][1] > 0.65  # seeded on the branch's tip
    base = np.asarray(info["base_camera_m"])
    assert base[1] == pytest.approx(0.6, abs=0.02) and abs(base[0]) < 0.03
    assert info["up_source"].startswith("trunk axis")


def test_a_branch_hanging_in_front_of_the_foot_does_not_move_the_tree_frame():
    """The image's lowest pixel of the target's column lies on a branch 35 cm nearer the camera
    than the trunk (it hangs in front of the foot and reaches lower in the image): given the
    trunk's depth, the frame's origin stays under the trunk."""
    from datr_tools.mask.tree_frame import tree_frame_transform

    camera = zed_x_mini_4mm(resolution_scale=0.5)
    rng = np.random.default_rng(1)
    ground = np.array([0.0, -1.0, 0.0, 1.0])  # camera y points down: the ground 1 m below the camera
    up = np.linspace(-1.0, 0.0, 2000)  # heights 0 (y = 1) .. 1 m (y = 0)
    trunk = np.stack([rng.uniform(-0.03, 0.03, up.size), 1.0 + up, 1.6 + rng.uniform(0, 0.005, up.size)], axis=1)
    t = np.linspace(0, 1, 3000)[:, None]
    start, low = np.array([0.0, 0.6, 1.55]), np.array([0.02, 0.72, 1.2])  # from 40 cm down to 28 cm, nearer
    branch = start + t * (low - start) + rng.normal(0, 0.005, (t.size, 3))
    points = np.concatenate([trunk, branch])
    ((u, v),) = camera.project(np.array([low]), world=False)[0]
    foot_pixel = int(round(v)), int(round(u))

    _, fooled = tree_frame_transform(points, camera, ground, trunk_pixel=foot_pixel)
    _, info = tree_frame_transform(points, camera, ground, trunk_pixel=foot_pixel, trunk_depth_m=1.6)
    assert fooled["base_camera_m"][2] < 1.45  # seeded on the branch: the origin in front of the trunk
    base = np.asarray(info["base_camera_m"])
    assert base[2] == pytest.approx(1.63, abs=0.02) and abs(base[0]) < 0.02  # the axis behind the front face
    assert info["trunk_radius_m"] == pytest.approx(0.03, abs=0.01)
