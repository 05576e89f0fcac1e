"""The target stage: trunk candidates in the ground band, posts told from trunks, clicks, ambiguity."""

import dataclasses

import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.io.frames import Capture
from datr_tools.io.targets import TargetHint
from datr_tools.mask.ground import fit_ground_plane
from datr_tools.mask.pipeline import MaskConfig, mask_capture, with_target_hint
from datr_tools.mask.target import (
    CLICKED,
    TargetConfig,
    expected_from_capture_view,
    find_target,
    post_likeness,
)

from .orchard_scene import TREE_DEPTH_M, orchard_frame  # noqa: F401  (fixture)

POST_OFFSET_PX = -55  # sideways of the target trunk: 0.5 m at 2 m on this 0.2-scale frame


def _with_post(capture: Capture, labels: np.ndarray) -> tuple[Capture, np.ndarray]:
    """The frame with a 10 cm trellis post standing on the ground at the tree's depth."""
    camera = capture.camera
    column = camera.width // 2 + POST_OFFSET_PX
    half = int(round(0.05 * camera.fx / TREE_DEPTH_M))
    base = int(round(camera.cy + 1.2 * camera.fy / TREE_DEPTH_M))
    depth, rgb, labels = capture.depth_m.copy(), capture.rgb.copy(), labels.copy()
    depth[5:base, column - half : column + half + 1] = TREE_DEPTH_M - 0.05
    rgb[5:base, column - half : column + half + 1] = (120, 100, 70)
    labels[5:base, column - half : column + half + 1] = 5
    return Capture(rgb=rgb, depth_m=depth, camera=camera), labels


@pytest.fixture
def frame_with_post(orchard_frame):
    return _with_post(*orchard_frame)


def _choice(capture, config: TargetConfig | None = None):
    plane, _ = fit_ground_plane(capture.depth_m, capture.camera)
    assert plane is not None
    return find_target(capture.depth_m, capture.camera, plane, config=config or TargetConfig())


def test_the_target_trunk_is_chosen_and_the_post_is_told_from_it(frame_with_post):
    capture, labels = frame_with_post
    choice = _choice(capture)
    middle = capture.camera.width // 2
    columns = [c.column_px for c in choice.candidates]
    assert any(abs(c - middle) <= 3 for c in columns) and any(abs(c - middle - POST_OFFSET_PX) <= 3 for c in columns)
    assert abs(choice.target.column_px - middle) <= 3 and not choice.ambiguous
    post = next(c for c in choice.candidates if abs(c.column_px - middle - POST_OFFSET_PX) <= 3)
    assert post.post_likeness > 0.5 > choice.target.post_likeness
    assert post.width_m == pytest.approx(0.10, abs=0.02) and post.axis_wander_m < 0.01
    assert choice.target.width_m == pytest.approx(0.06, abs=0.02)  # the drawn trunk is 6 cm
    assert labels[choice.target.anchor_px] == 1


def test_a_post_nearer_the_middle_than_the_tree_is_still_not_the_target(frame_with_post):
    capture, _ = frame_with_post
    # expect the target right at the post: position alone would pick it
    post_column = capture.camera.width // 2 + POST_OFFSET_PX
    choice = _choice(capture, TargetConfig(expected_px=(post_column, 300)))
    assert abs(choice.target.column_px - capture.camera.width // 2) <= 3
    assert choice.source == "expected position"


def test_a_click_chooses_the_tree_under_it(frame_with_post):
    capture, labels = frame_with_post
    neighbour_column = int(np.median(np.nonzero(labels[300] == 2)[0]))
    choice = _choice(capture, TargetConfig(click_px=(neighbour_column + 2, 200)))
    assert choice.source == CLICKED and abs(choice.target.column_px - neighbour_column) <= 3
    with pytest.raises(DatrInputError, match="outside"):
        _choice(capture, TargetConfig(click_px=(5000, 10)))


def test_two_trunks_equally_near_the_middle_are_ambiguous(orchard_frame):
    capture, labels = orchard_frame
    # a twin of the target 70 px (0.7 m) to its left, the target expected halfway between them
    shift = 70
    tree = np.zeros(labels.shape, bool)
    tree[:, shift:] = labels[:, :-shift] == 1
    source = np.roll(tree, -shift, axis=1)
    depth, rgb = capture.depth_m.copy(), capture.rgb.copy()
    depth[np.roll(tree, -2 * shift, axis=1)], rgb[np.roll(tree, -2 * shift, axis=1)] = depth[source], rgb[source]
    twins = Capture(rgb=rgb, depth_m=depth, camera=capture.camera)
    halfway = capture.camera.width // 2 - shift // 2
    config = TargetConfig(expected_px=(halfway, 300))
    choice = _choice(twins, config)
    assert choice.ambiguous and any(r.startswith("a second trunk") for r in choice.reasons)
    masked = mask_capture(twins, MaskConfig(method="rules", target=config))
    assert any(w.startswith("target_ambiguous:") for w in masked.confidence.warnings())
    assert not _choice(twins).ambiguous  # expected in the middle: the target stands there


def _with_hanging_branch(capture: Capture) -> Capture:
    """The frame with a 3 cm branch that leaves the target's trunk 45 cm up and comes down towards
    the camera, 30 cm above the ground, out of the frame's bottom edge: in the image it crosses the
    ground band over the trunk's foot and joins the trunk."""
    camera = capture.camera
    depth, rgb = capture.depth_m.copy(), capture.rgb.copy()
    column = camera.width // 2
    for z in np.linspace(TREE_DEPTH_M - 0.03, 0.9, 400):
        height_m = 0.3 + 0.15 * max(0.0, (z - TREE_DEPTH_M + 0.3) / 0.3)  # from the trunk at 45 cm down to 30 cm
        row = int(round(camera.cy + (1.2 - height_m) * camera.fy / z))
        col = int(round(column + 0.25 * (TREE_DEPTH_M - z) * camera.fx / z))
        half = max(1, int(round(0.015 * camera.fx / z)))
        if 0 <= row < camera.height:
            depth[max(0, row - half) : row + half + 1, col - half : col + half + 1] = z
            rgb[max(0, row - half) : row + half + 1, col - half : col + half + 1] = (110, 90, 70)
    return Capture(rgb=rgb, depth_m=depth, camera=camera)


def test_a_branch_hanging_in_front_of_the_foot_does_not_become_the_trunk(orchard_frame):
    """The branch joins the trunk in the band; the candidate is the part standing up through the
    band at the trunk's depth (r2s_83000_0003: the candidate took the branch's depth and foot, was
    not followed up, and a neighbour at the frame's edge became the target)."""
    capture, _ = orchard_frame
    hanging = _with_hanging_branch(capture)
    plane, _ = fit_ground_plane(capture.depth_m, capture.camera)
    clean = find_target(capture.depth_m, capture.camera, plane, config=TargetConfig()).target
    target = find_target(hanging.depth_m, hanging.camera, plane, config=TargetConfig()).target
    assert abs(target.column_px - capture.camera.width // 2) <= 3
    assert target.depth_m == pytest.approx(TREE_DEPTH_M, abs=0.05)
    assert target.foot_row_px == pytest.approx(clean.foot_row_px, abs=2)
    assert target.followed_m == pytest.approx(clean.followed_m, abs=0.05)


def test_post_likeness_from_shape_and_from_width():
    from datr_tools.mask.target import TrunkCandidate

    unmeasured = TrunkCandidate(10, 20, 5, 20, (12, 10), 2.0, 0.05)
    assert post_likeness(unmeasured) < 0.01  # no profile, a trunk's width
    assert post_likeness(dataclasses.replace(unmeasured, width_m=0.12)) > 0.99  # wider than any trunk
    straight = dataclasses.replace(unmeasured, width_spread=0.02, axis_wander_m=0.002, followed_m=1.0)
    assert post_likeness(straight) > 0.6
    assert post_likeness(dataclasses.replace(straight, width_spread=0.4)) < 0.1
    assert post_likeness(dataclasses.replace(unmeasured, width_m=0.12), max_trunk_width_m=0.2) < 0.01


def test_a_target_hint_fills_what_the_configuration_leaves_open():
    hint = TargetHint(target_px=(10, 20), drop_px=((1, 2),), expected_px=(30, 40))
    config = with_target_hint(MaskConfig(), hint)
    assert config.target.click_px == (10, 20) and config.target.drop_px == ((1, 2),)
    assert config.target.expected_px == (30, 40)
    own = MaskConfig().with_values({"target.click_px": (5, 5)})
    assert with_target_hint(own, hint).target.click_px == (5, 5)  # the command line wins
    assert with_target_hint(MaskConfig(), None) == MaskConfig()


def test_a_trajectory_frame_expects_the_target_where_the_capture_view_saw_it(orchard_frame):
    capture, _ = orchard_frame
    camera = capture.camera
    pose = np.eye(4)
    pose[:3, :3] = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]])  # camera z along world y, world z up
    view = Capture(rgb=capture.rgb, depth_m=capture.depth_m, camera=dataclasses.replace(camera, pose=pose))
    moved = pose.copy()
    moved[0, 3] = 0.2  # the robot drove 20 cm along the row
    frame = Capture(rgb=capture.rgb, depth_m=capture.depth_m, camera=dataclasses.replace(camera, pose=moved))
    x, _y = expected_from_capture_view(view, frame)
    assert x == pytest.approx((camera.width - 1) / 2 - 0.2 * camera.fx / TREE_DEPTH_M, abs=3)
