"""The project's one colour convention (RGB, 0-255), shared by the notebooks' views
(:mod:`datr_tools.viz`) and the pictures the pipeline writes (:mod:`datr_tools.export`)."""

COLOURS = {
    "trunk": (210, 35, 35),
    "higher_order": (125, 125, 125),
    "cloud": (150, 150, 150),
    "kept": (40, 200, 60),
    "dropped": (220, 40, 220),
    "observed": (40, 110, 220),
    "generated": (245, 145, 20),
    "inferred": (30, 170, 140),
    "ground_truth": (70, 70, 70),
    "trunk_slice": (60, 60, 255),
    "trunk_slice_inlier": (255, 210, 0),
    "trunk_circle": (255, 120, 0),
}
# What each colour means, in the words the notebooks use (legends, captions).
COLOUR_MEANINGS = {
    "trunk": "trunk",
    "higher_order": "side shoots (2nd order and higher)",
    "cloud": "all measured points",
    "kept": "kept by the mask",
    "dropped": "removed by the mask",
    "observed": "measured by the camera",
    "generated": "filled in by the model",
    "inferred": "inferred above the frame (crown prior)",
    "ground_truth": "ground truth",
    "trunk_slice": "trunk slice at 30 cm",
    "trunk_slice_inlier": "slice points on the fitted circle",
    "trunk_circle": "fitted trunk circle",
}


def hex_colour(name: str) -> str:
    """A colour of :data:`COLOURS` as ``#rrggbb`` (what matplotlib takes)."""
    return "#{:02x}{:02x}{:02x}".format(*COLOURS[name])
