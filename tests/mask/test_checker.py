"""The mask checker's views and handlers, without a display."""

import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.mask.pipeline import STAGES, MaskConfig
from datr_tools.viz.mask_checker import (
    DROPPED_COLOUR,
    KEPT_COLOUR,
    SLIDERS_BY_METHOD,
    MaskChecker,
    kept_and_dropped_points,
    stage_overlay,
    stage_overlays,
    with_option,
)

from .orchard_scene import orchard_frame  # noqa: F401  (fixture)


@pytest.fixture
def checker(orchard_frame):
    capture, labels = orchard_frame
    return MaskChecker(capture, truth=labels == 1, window_size=(240, 300))


def test_overlay_colours_kept_and_dropped(checker):
    masked = checker.masked
    sky = stage_overlay(masked, "sky")
    dropped_by_sky = masked.stage_masks["distance"] & ~masked.stage_masks["sky"]
    kept = masked.stage_masks["sky"]
    reddish = sky[..., 0].astype(int) - sky[..., 1]
    greenish = sky[..., 1].astype(int) - sky[..., 0]
    assert (reddish[dropped_by_sky] > 40).mean() > 0.95
    assert (greenish[kept] > 0).mean() > 0.9
    tiles = stage_overlays(masked, width_px=60)
    assert tiles.shape[1] == 60 * len(STAGES) and tiles.dtype == np.uint8
    with pytest.raises(DatrInputError, match="unknown stage"):
        stage_overlay(masked, "nope")


def test_kept_and_dropped_cloud(checker):
    points, kept = kept_and_dropped_points(checker.masked)
    assert len(points) == len(kept) and kept.any() and (~kept).any()
    assert kept.sum() == len(checker.masked.points_camera_m)
    image = checker.render_cloud()
    assert image.shape == (300, 240, 3)
    green = np.abs(image.astype(int) - KEPT_COLOUR).sum(axis=-1) < 90
    red = np.abs(image.astype(int) - DROPPED_COLOUR).sum(axis=-1) < 90
    assert green.sum() > 20 and red.sum() > 20


def test_handlers_re_mask_without_a_display(checker):
    before = checker.masked.pixel_counts["distance"]
    checker.handle_change("distance.tree_depth_margin_m", {"new": 0.2})
    assert checker.config.distance.tree_depth_margin_m == 0.2
    assert checker.masked.pixel_counts["distance"] < before
    checker.update("distance.max_depth_m", 0.0)  # 0 = automatic
    assert checker.config.distance.max_depth_m is None
    kept = checker.masked
    checker.update("distance.min_depth_m", 50.0)  # no tree depth left to find: the previous result stays
    assert checker.masked is kept and "min_depth_m" in checker.message
    assert checker.config.distance.min_depth_m != 50.0
    overlay = checker.select_stage({"new": "ground"})
    assert checker.stage == "ground" and overlay.shape == (*checker.capture.shape, 3)
    summary = checker.summary_html()
    assert "tree pixels" in summary and "IoU" in summary and "recall" in summary
    assert set(checker.scores()) == {"iou", "precision", "recall"}
    with pytest.raises(DatrInputError, match="MaskConfig: unknown key"):
        with_option(checker.config, "sky.nope", 1)


@pytest.mark.parametrize("method", sorted(SLIDERS_BY_METHOD))
def test_every_slider_is_a_real_threshold(orchard_frame, method):
    import ipywidgets as widgets

    from datr_tools.viz.mask_checker import SLIDER_HELP

    checker = MaskChecker(orchard_frame[0], config=MaskConfig(method=method), window_size=(240, 300))
    box = checker.widget(live=False)
    sliders = checker.sliders
    assert len(sliders) == len(SLIDERS_BY_METHOD[method]) and all(isinstance(s, widgets.FloatSlider) for s in sliders)
    assert set(SLIDERS_BY_METHOD[method]) <= set(SLIDER_HELP)  # every slider has a human label and a tooltip
    option = "segment.max_gap_m" if method == "learned" else "cleanup.max_gap_m"
    margin = next(s for s in sliders if s.option == option)
    assert margin.description == SLIDER_HELP[option][0] and option in margin.tooltip
    margin.value = 0.1  # fires the handler as a user would
    assert _value(checker.config, option) == 0.1
    stages = next(w for w in box.children if isinstance(w, widgets.ToggleButtons))
    stages.value = "sky"
    assert checker.stage == "sky"


def _value(config, option):
    section, _, field = option.partition(".")
    return getattr(getattr(config, section), field)


def test_a_click_on_another_tree_masks_that_tree_and_a_second_click_drops_a_region(orchard_frame):
    capture, labels = orchard_frame
    checker = MaskChecker(capture, truth=labels == 1, window_size=(240, 300))
    checker.widget(live=False)
    automatic = checker.scores()["iou"]
    assert automatic > 0.5
    neighbour_column = int(np.median(np.nonzero(labels[300] == 2)[0]))
    checker.handle_click(neighbour_column, 300)  # what a click on the picture calls
    assert checker.config.target.click_px == (neighbour_column, 300)
    assert checker.masked.target.source == "click"
    assert (checker.masked.mask & (labels == 2)).sum() > (checker.masked.mask & (labels == 1)).sum()
    assert checker.scores()["iou"] < 0.2  # the truth is still the first tree
    assert checker.target_hint().target_px == (neighbour_column, 300)
    branch = np.argwhere(checker.masked.mask & (labels == 2))[0]
    before = checker.masked.mask.sum()
    checker.click(int(branch[1]), int(branch[0]), drop=True)
    assert checker.config.target.drop_px == ((int(branch[1]), int(branch[0])),)
    assert checker.masked.mask.sum() < before
    checker.handle_clear()
    assert checker.config.target.click_px is None and checker.scores()["iou"] == automatic


def test_the_clicks_are_saved_as_the_captures_target_file(orchard_frame, tmp_path):
    from datr_tools.io.targets import read_target_hint

    checker = MaskChecker(orchard_frame[0], window_size=(240, 300))
    checker.click(100, 300)
    path = checker.save_target(tmp_path)
    assert path.name == "target.json" and read_target_hint(tmp_path).target_px == (100, 300)
