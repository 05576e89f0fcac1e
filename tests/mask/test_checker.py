"""The mask checker's views and handlers, without a display."""

import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.mask.pipeline import STAGES
from datr_tools.viz.mask_checker import (
    DROPPED_COLOUR,
    KEPT_COLOUR,
    SLIDERS,
    MaskChecker,
    kept_and_dropped_points,
    stage_overlay,
    stage_overlays,
    with_option,
)

from .orchard_scene import orchard_frame  # noqa: F401  (fixture)


@pytest.fixture
def checker(orchard_frame):
    capture, _ = orchard_frame
    return MaskChecker(capture, window_size=(240, 300))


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
    assert "tree pixels" in checker.summary_html()
    with pytest.raises(DatrInputError, match="MaskConfig: unknown key"):
        with_option(checker.config, "sky.nope", 1)


def test_every_slider_is_a_real_threshold(checker):
    import ipywidgets as widgets

    from datr_tools.viz.mask_checker import SLIDER_HELP

    box = checker.widget(live=False)
    sliders = checker.sliders
    assert len(sliders) == len(SLIDERS) and all(isinstance(s, widgets.FloatSlider) for s in sliders)
    assert set(SLIDER_HELP) == set(SLIDERS)  # every slider has a human label and a tooltip
    margin = next(s for s in sliders if s.option == "cleanup.max_gap_m")
    assert margin.description == SLIDER_HELP["cleanup.max_gap_m"][0] and "cleanup.max_gap_m" in margin.tooltip
    margin.value = 0.1  # fires the handler as a user would
    assert checker.config.cleanup.max_gap_m == 0.1
    stages = next(w for w in box.children if isinstance(w, widgets.ToggleButtons))
    stages.value = "sky"
    assert checker.stage == "sky"
