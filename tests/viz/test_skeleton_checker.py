import numpy as np
import pytest
import trimesh

from datr_tools.synth.generator import generate_tree
from datr_tools.viz.skeleton_checker import SLIDERS, TRUNK_COLOUR, SkeletonChecker, branch_colours


@pytest.fixture(scope="module")
def checker():
    tree = generate_tree(9)
    points = np.asarray(trimesh.sample.sample_surface(tree.mesh, 12000, seed=0)[0])
    return SkeletonChecker(points, window_size=(300, 400))


def test_branch_colours_are_distinct_and_the_trunk_is_red():
    colours = branch_colours(range(12))
    assert colours[0] == TRUNK_COLOUR
    assert len({colours[b] for b in range(1, 12)}) == 11


def test_render_shows_the_trunk_and_the_slice(checker):
    image = checker.render()
    assert image.shape == (400, 300, 3) and image.dtype == np.uint8
    r, g, b = (image[..., k].astype(int) for k in range(3))
    red = (r > 100) & (r > 2 * g) & (r > 2 * b)  # the trunk tube, shaded
    yellow = (image[..., 0] > 200) & (image[..., 1] > 170) & (image[..., 2] < 60)
    assert red.sum() > 100 and yellow.sum() > 0
    assert checker.png()[:4] == b"\x89PNG"


def test_handlers_re_run_the_extraction_without_a_display(checker):
    before = checker.result.traits.branch_count
    result = checker.handle_change("traits.min_branch_length_cm", {"new": 30.0})
    assert checker.config.traits.min_branch_length_cm == 30.0
    assert result.traits.branch_count < before
    assert "primary branches" in checker.summary_html()
    kept = checker.result
    checker.update("trunk.slice_thickness_cm", 0.0001)  # no point left in a slice: the previous result stays
    assert checker.result is kept and "slice_thickness_cm" in checker.message
    assert checker.config.trunk.slice_thickness_cm != 0.0001
    checker.update("traits.min_branch_length_cm", 10.0)
    assert checker.result.traits.branch_count == before and checker.message == ""


def test_widget_has_a_slider_per_threshold(checker):
    import ipywidgets as widgets

    from datr_tools.viz.skeleton_checker import SLIDER_HELP

    checker.widget(live=False)
    sliders = checker.sliders
    assert len(sliders) == len(SLIDERS) and all(isinstance(s, widgets.FloatSlider) for s in sliders)
    assert set(SLIDER_HELP) == set(SLIDERS)
    level = next(s for s in sliders if s.option == "traits.min_branch_length_cm")
    assert level.description == SLIDER_HELP["traits.min_branch_length_cm"][0]
    level.value = 20.0  # fires the handler as a user would
    assert checker.config.traits.min_branch_length_cm == 20.0
    checker.update("traits.min_branch_length_cm", 10.0)


def test_a_slider_says_updating_then_redraws_the_view(checker):
    from datr_tools.viz.controls import READY, UPDATING

    checker.widget(live=False)
    shown = []
    checker._status.widget.observe(lambda change: shown.append(checker._status.state), names="value")
    before = checker._view.widget.value
    level = next(s for s in checker.sliders if s.option == "skeleton.level_width_cm")
    level.value = 4.0
    assert shown == [UPDATING, READY]
    assert checker._view.widget.value != before  # the rendered skeleton changed
    assert checker.config.skeleton.level_width_cm == 4.0
    checker.update("skeleton.level_width_cm", 2.0)


def test_quality_notes_are_plain_words(checker):
    from datr_tools.viz.skeleton_checker import quality_notes

    notes = quality_notes(checker.result)
    html = checker.summary_html()
    assert ("no quality warnings" in html) == (not notes)
    for note in notes:
        assert note.split(":")[0][:20] in html
