import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera
from datr_tools.skeleton import TreeSkeleton
from datr_tools.traits.trunk import TrunkFitConfig, fit_trunk_section
from datr_tools.traits.view import CameraView

RADIUS = 0.025
DISTANCE = 1.4  # camera on -y, looking along +y at the trunk (x right, z up in the tree frame)


def _trunk_skeleton(height=1.0, branch_at=None):
    """A vertical trunk; ``branch_at`` (a height or a tuple of heights, m): 30 cm branches leaving there towards +x."""
    z = np.linspace(0, height, 51)
    positions = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1)
    radii, parents, ids = np.full(len(z), 0.02), np.arange(-1, len(z) - 1), np.zeros(len(z))
    for number, at in enumerate(np.atleast_1d(branch_at if branch_at is not None else []), start=1):
        attach = int(np.argmin(np.abs(z - at)))
        s = np.linspace(0.02, 0.3, 15)
        branch = np.stack([s, np.zeros_like(s), at + 0.3 * s], axis=1)
        parents = np.concatenate([parents, [attach], len(positions) + np.arange(len(s) - 1)])
        positions = np.vstack([positions, branch])
        radii = np.concatenate([radii, np.full(len(s), 0.008)])
        ids = np.concatenate([ids, np.full(len(s), number)])
    orders = (ids > 0).astype(int)
    return TreeSkeleton(positions, radii, parents, ids, orders)


def _cylinder(arc_deg=360.0, n=6000, seed=0, depth_noise=0.0, squash=1.0, radius=RADIUS):
    """Points on a vertical trunk between 0.1 and 0.6 m, over ``arc_deg`` facing a camera on -y.

    ``squash`` < 1 and ``depth_noise`` (m) model stereo depth: the visible side flattened and
    noisy along the viewing direction (y), its silhouette (x) unchanged.
    """
    rng = np.random.default_rng(seed)
    angle = np.radians(rng.uniform(-arc_deg / 2, arc_deg / 2, n))
    y = -radius * np.cos(angle) * squash + rng.normal(0, depth_noise, n)
    return np.stack([radius * np.sin(angle), y, rng.uniform(0.1, 0.6, n)], axis=1)


def _view(radius_of_height=lambda z: RADIUS, edge_px=0):
    """The camera's view of the trunk: its silhouette (pixel centres whose ray passes within the
    radius of the axis) and the front surface's depth, ``edge_px`` pixels of each edge without depth."""
    camera = Camera(fx=1262.0, fy=1262.0, cx=600.0, cy=700.0, width=1200, height=1920)  # a full-resolution frame
    # camera frame: x right = tree x, y down = -tree z, z forward = tree y; camera at (0, -D, 0.3)
    camera_to_tree = np.array([[1.0, 0, 0, 0], [0, 0, 1, -DISTANCE], [0, -1, 0, 0.3], [0, 0, 0, 1]])
    rays = camera.pixel_rays()  # z = 1
    tree_z = 0.3 - rays[..., 1] * DISTANCE  # height where the ray crosses the axis plane
    offset = np.abs(rays[..., 0]) * DISTANCE / np.sqrt(1 + rays[..., 0] ** 2)
    radius = np.vectorize(radius_of_height)(tree_z)
    mask = (offset <= radius) & (tree_z >= 0) & (tree_z <= 1.0)
    depth = np.where(mask, DISTANCE - np.sqrt(np.maximum(radius**2 - offset**2, 0)), np.nan).astype(np.float32)
    if edge_px:
        from scipy.ndimage import binary_erosion

        depth[mask & ~binary_erosion(mask, iterations=edge_px)] = np.nan
    return CameraView(mask, camera, depth, camera_to_tree)


def test_full_ring_and_a_clean_half_arc_give_the_diameter_by_circle():
    skeleton = _trunk_skeleton()
    for arc in (360, 180, 140):
        fit = fit_trunk_section(_cylinder(arc), skeleton, height_m=0.3)
        assert fit.diameter_cm == pytest.approx(200 * RADIUS, abs=0.005), arc
        assert fit.estimator == "circle" and not fit.interpolated
    assert fit.arc_coverage_deg == pytest.approx(140, abs=3)
    np.testing.assert_allclose(fit.centre_m, [0, 0, 0.3], atol=1e-3)
    assert np.linalg.norm(fit.circle_points_m() - [0, 0, 0.3], axis=1) == pytest.approx(RADIUS, abs=1e-4)
    heights = [p.height_cm for p in fit.profile]
    assert heights[0] == 10 and heights[-1] == 50 and fit.to_dict()["profile"][0]["height_cm"] == 10


def test_a_flattened_noisy_arc_falls_back_on_its_extent():
    points = _cylinder(180, depth_noise=0.003, squash=0.5)
    fit = fit_trunk_section(points, _trunk_skeleton(), height_m=0.3)
    assert fit.estimator == "extent"
    assert fit.diameter_cm == pytest.approx(200 * RADIUS, rel=0.05)
    assert np.isfinite(fit.uncertainty_cm) and fit.uncertainty_cm > 0


def test_the_silhouette_measures_a_noisy_one_sided_trunk():
    points = _cylinder(180, depth_noise=0.006, squash=0.4)
    view = _view()
    no_edge_loss = TrunkFitConfig(sensor_edge_loss_px=0.0)  # these points keep their edges
    fit = fit_trunk_section(points, _trunk_skeleton(), height_m=0.3, view=view, config=no_edge_loss)
    assert fit.estimator == "silhouette"
    pixel_cm = 100 * DISTANCE / 1262.0
    assert fit.diameter_cm == pytest.approx(200 * RADIUS, abs=pixel_cm)
    assert fit.uncertainty_cm < 0.2
    without = fit_trunk_section(points, _trunk_skeleton(), height_m=0.3)
    assert abs(without.diameter_cm - 200 * RADIUS) > abs(fit.diameter_cm - 200 * RADIUS)


def test_a_valid_depth_mask_reads_short_by_the_edge_loss_and_is_corrected():
    view = _view(edge_px=3)
    only_depth = CameraView(
        np.isfinite(view.depth_m), view.camera, view.depth_m, view.camera_to_points, mask_kind="valid_depth"
    )
    fit = fit_trunk_section(
        _cylinder(180), _trunk_skeleton(), height_m=0.3, view=only_depth, config=TrunkFitConfig(sensor_edge_loss_px=3.0)
    )
    assert fit.diameter_cm == pytest.approx(200 * RADIUS, abs=0.15)
    profile = fit.profile[0]
    assert profile.edge_loss_px == pytest.approx(0.0, abs=0.5)  # the mask is the valid depth: nothing left to lose


def test_a_junction_at_the_height_is_avoided_and_flagged():
    swollen = lambda z: RADIUS * (1.4 if abs(z - 0.3) < 0.03 else 1.0)  # a branch base seen in front
    points = _cylinder(180)
    fit = fit_trunk_section(points, _trunk_skeleton(branch_at=0.3), height_m=0.3, view=_view(swollen))
    assert fit.junction_near and fit.interpolated
    assert "interpolated" in fit.method
    assert fit.diameter_cm == pytest.approx(200 * RADIUS, abs=0.15)
    assert {p.spoiled for p in fit.profile if abs(p.height_cm - 30) <= 2} == {"junction"}


def test_clean_heights_between_two_branches_are_kept():
    # branches at 30 and 40 cm, each widening the silhouette only where it leaves
    bulges = lambda z: RADIUS * (1.3 if min(abs(z - 0.3), abs(z - 0.4)) < 0.025 else 1.0)
    fit = fit_trunk_section(_cylinder(180), _trunk_skeleton(branch_at=(0.3, 0.4)), height_m=0.3, view=_view(bulges))
    between = {p.height_cm: p.spoiled for p in fit.profile if 34 <= p.height_cm <= 36}
    assert between == {34.0: "", 36.0: ""}  # near both branches, but the trunk's own width there
    assert fit.diameter_cm == pytest.approx(200 * RADIUS, abs=0.1)


def test_the_trunk_is_not_read_below_a_graft_union_when_a_clean_height_lies_above_it():
    """The only clean heights: the rootstock below a graft union, and the scion between two branches above it."""

    def profile(z):
        if z < 0.19:
            return 1.17 * RADIUS  # the rootstock, thicker than the scion
        if z < 0.26:
            return 1.35 * RADIUS  # the graft union's bulge
        junction = min(abs(z - at) for at in (0.3, 0.4, 0.48)) < 0.025
        return RADIUS * (1.3 if junction else 1.0)

    skeleton = _trunk_skeleton(branch_at=(0.3, 0.4, 0.48))  # every height from 23 cm up lies near a branch
    fit = fit_trunk_section(_cylinder(180), skeleton, height_m=0.3, view=_view(profile))
    assert fit.interpolated and fit.junction_near
    assert fit.diameter_cm == pytest.approx(200 * RADIUS, abs=0.1)  # the scion's, not the rootstock's 5.85 cm
    spoiled = {p.height_cm: p.spoiled for p in fit.profile}
    assert "graft union" in spoiled.values() and all(spoiled[h] for h in range(10, 26, 2))
    assert spoiled[34] == spoiled[36] == ""
    assert "at 34-" in fit.method  # read from the scion's clean heights only


def test_a_swelling_without_a_junction_is_set_aside():
    knot = lambda z: RADIUS * (1.35 if abs(z - 0.3) < 0.015 else 1.0)
    fit = fit_trunk_section(_cylinder(180), _trunk_skeleton(), height_m=0.3, view=_view(knot))
    assert any(p.spoiled == "swelling" for p in fit.profile)
    assert fit.diameter_cm == pytest.approx(200 * RADIUS, abs=0.15)


def test_a_branch_across_the_trunk_is_set_aside_not_measured_by_the_points_it_leaves():
    across = lambda z: RADIUS * (2.0 if abs(z - 0.3) < 0.06 else 1.0)  # the mask widened by a branch in front
    points = _cylinder(180, n=60000)
    hidden = (np.abs(points[:, 2] - 0.3) < 0.06) & (points[:, 0] > RADIUS / 2)  # the branch hides a side of the trunk
    fit = fit_trunk_section(points[~hidden], _trunk_skeleton(), height_m=0.3, view=_view(across))
    near = [p for p in fit.profile if abs(p.height_cm - 30) <= 4]
    assert {p.spoiled for p in near} == {"branch across"} and fit.interpolated
    assert fit.diameter_cm == pytest.approx(200 * RADIUS, abs=0.15)


def test_ellipse_model_and_errors():
    fit = fit_trunk_section(_cylinder(360), _trunk_skeleton(), height_m=0.3, config=TrunkFitConfig(model="ellipse"))
    assert fit.diameter_cm == pytest.approx(200 * RADIUS, abs=0.01)
    with pytest.raises(DatrInputError, match="lower than 30 cm"):
        fit_trunk_section(_cylinder(360), _trunk_skeleton(height=0.2), height_m=0.3)
    with pytest.raises(DatrInputError, match="no height"):
        fit_trunk_section(_cylinder(360) + [0.5, 0, 0], _trunk_skeleton(), height_m=0.3)
    with pytest.raises(DatrInputError, match="circle"):
        TrunkFitConfig(model="spline")
    with pytest.raises(DatrInputError, match="profile"):
        TrunkFitConfig(profile_from_cm=50, profile_to_cm=10)
