import numpy as np

from datr_tools.synth.scene import LABELS
from datr_tools.viz.synth import LABEL_COLOURS, FrameBrowser, depth_image, label_image


def test_label_and_depth_images():
    labels = np.array([[LABELS["sky"], LABELS["target_tree"]], [LABELS["wire"], 200]], np.uint8)
    rgb = label_image(labels)
    assert tuple(rgb[0, 1]) == LABEL_COLOURS["target_tree"] and tuple(rgb[1, 1]) == (0, 0, 0)
    depth = depth_image(np.array([[0.0, 1.0], [8.0, np.nan]], np.float32))
    assert depth.dtype == np.uint8 and tuple(depth[0, 0]) == (0, 0, 0) and tuple(depth[1, 1]) == (0, 0, 0)
    assert not np.array_equal(depth[0, 1], depth[1, 0])


def test_frame_browser_handler_returns_each_layer(sample_data):
    tree_dir = sorted(p for p in (sample_data / "synth").iterdir() if p.is_dir())[0]
    browser = FrameBrowser(tree_dir)
    assert browser.n_frames >= 2
    rgb = browser.update(1, "rgb")
    assert browser.update(1, "all").shape == (rgb.shape[0], 3 * rgb.shape[1], 3)
    assert not np.array_equal(rgb, browser.update(0, "rgb"))  # another frame of the pass
    assert browser.png(0, "labels")[:8] == b"\x89PNG\r\n\x1a\n"
