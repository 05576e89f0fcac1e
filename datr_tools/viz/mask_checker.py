"""The interactive mask checker: every masking threshold on a slider, each stage's mask on the image.

:func:`stage_overlay` tints one stage's decision onto the frame (kept pixels green, pixels that
stage dropped red, everything dropped earlier dimmed); :func:`stage_overlays` tiles all stages.
:func:`cloud_plotter` shows the frame's unprojected depth in the tree frame, kept points green
and dropped points red. :class:`MaskChecker` keeps a capture and a
:class:`~datr_tools.mask.pipeline.MaskConfig`; :meth:`MaskChecker.update` re-runs the masking
with one threshold changed (a plain function a test calls without a screen) and
:meth:`MaskChecker.widget` wires it to ipywidgets sliders, a stage selector and the two views.
"""

from __future__ import annotations

import html

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.frames import Capture
from datr_tools.mask.pipeline import STAGES, MaskConfig, MaskedCapture, mask_capture

# The thresholds the checker offers: dotted MaskConfig field -> (minimum, maximum, step).
# distance.max_depth_m at 0 means "automatic" (the central tree's depth plus the margin).
SLIDERS = {
    "distance.max_depth_m": (0.0, 8.0, 0.1),
    "distance.tree_depth_margin_m": (0.1, 2.0, 0.05),
    "distance.min_depth_m": (0.0, 1.5, 0.05),
    "sky.max_sky_probability": (0.05, 0.95, 0.05),
    "sky.colour_tolerance_sigma": (1.0, 10.0, 0.5),
    "sky.colour_tolerance_with_depth_sigma": (0.5, 8.0, 0.5),
    "sky.seed_min_lightness": (0.0, 95.0, 5.0),
    "sky.seed_min_depth_m": (1.0, 20.0, 0.5),
    "ground.min_height_m": (0.0, 0.3, 0.005),
    "ground.ransac_distance_m": (0.005, 0.1, 0.005),
    "ground.max_tilt_deg": (5.0, 60.0, 1.0),
    "neighbours.max_depth_step_m": (0.01, 0.3, 0.01),
    "neighbours.max_occlusion_gap_m": (0.0, 0.2, 0.01),
    "neighbours.max_depthless_reach_m": (0.0, 0.2, 0.005),
    "neighbours.max_lateral_offset_m": (0.1, 2.0, 0.05),
    "neighbours.cluster_spacing_m": (0.03, 0.3, 0.01),
    "neighbours.min_wire_length_m": (0.2, 2.0, 0.1),
    "cleanup.max_edge_bleed_px": (0.0, 16.0, 1.0),
    "cleanup.peel_colour_difference": (1.0, 40.0, 1.0),
    "cleanup.max_gap_m": (0.0, 0.3, 0.01),
    "cleanup.max_hole_area_cm2": (0.0, 30.0, 0.5),
}
KEPT_COLOUR = np.array([40, 220, 60], dtype=np.float32)
DROPPED_COLOUR = np.array([235, 40, 40], dtype=np.float32)


def _config_value(config: MaskConfig, option: str):
    section, _, field = option.partition(".")
    return getattr(getattr(config, section), field)


def with_option(config: MaskConfig, option: str, value) -> MaskConfig:
    """``config`` with one dotted field set (``"sky.colour_tolerance_sigma"``); 0 max depth = automatic."""
    if option == "distance.max_depth_m" and value is not None and float(value) <= 0:
        value = None
    return config.with_values({option: value})


def stage_overlay(masked: MaskedCapture, stage: str, *, alpha: float = 0.55) -> np.ndarray:
    """The frame with one stage's decision tinted on it, RGB uint8 (H, W, 3).

    Pixels kept after ``stage`` are green, pixels that ``stage`` itself dropped red, pixels
    dropped before it dimmed. ``stage`` is ``"input"`` or a stage name.
    """
    masks = masked.stage_masks
    if stage not in masks:
        raise DatrInputError(f"unknown stage '{stage}'; stages: {', '.join(masks)}")
    names = list(masks)
    before = masks[names[max(names.index(stage) - 1, 0)]]
    after = masks[stage]
    image = masked.capture.rgb.astype(np.float32)
    out = image * 0.35
    out[after] = (1 - alpha) * image[after] + alpha * KEPT_COLOUR
    dropped = before & ~after
    out[dropped] = (1 - alpha) * image[dropped] + alpha * DROPPED_COLOUR
    return np.clip(out, 0, 255).astype(np.uint8)


def stage_overlays(masked: MaskedCapture, *, width_px: int = 240) -> np.ndarray:
    """Every stage's overlay side by side (each ``width_px`` wide), RGB uint8."""
    import cv2

    tiles = []
    for stage in STAGES:
        overlay = stage_overlay(masked, stage)
        scale = width_px / overlay.shape[1]
        tile = cv2.resize(overlay, (width_px, int(round(overlay.shape[0] * scale))), interpolation=cv2.INTER_AREA)
        cv2.putText(tile, stage, (5, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
    return np.hstack(tiles)


def kept_and_dropped_points(masked: MaskedCapture, *, max_points: int = 60000, seed: int = 0):
    """The frame's unprojected depth within the distance threshold, in the tree frame.

    Returns
    -------
    points_tree_m : ndarray, shape (N, 3)
    kept : ndarray of bool, shape (N,)
        True where the final mask keeps the point.
    """
    capture = masked.capture
    considered = masked.stage_masks["distance"]
    points, pixels = capture.camera.unproject(capture.depth_m, considered)
    if len(points) > max_points:
        chosen = np.random.default_rng(seed).choice(len(points), max_points, replace=False)
        points, pixels = points[chosen], pixels[chosen]
    from datr_tools.mask.tree_frame import to_tree_frame

    return to_tree_frame(points, masked.camera_to_tree), masked.mask[pixels[:, 0], pixels[:, 1]]


def cloud_plotter(masked: MaskedCapture, *, plotter=None, point_size: float = 2.0, window_size: tuple[int, int] = (700, 800)):
    """A pyvista view of the partial cloud in the tree frame: kept points green, dropped red."""
    import pyvista as pv

    from datr_tools.viz.common import new_plotter

    if plotter is None:
        plotter = new_plotter(window_size=window_size)
    else:
        plotter.clear()
    points, kept = kept_and_dropped_points(masked)
    for chosen, colour in ((~kept, DROPPED_COLOUR), (kept, KEPT_COLOUR)):
        if chosen.any():
            plotter.add_mesh(pv.PolyData(points[chosen]), color=tuple(int(c) for c in colour), point_size=point_size)
    plotter.add_text(f"kept {int(kept.sum())} / dropped {int((~kept).sum())} points (tree frame, z up)", font_size=9,
                     position="upper_left")
    plotter.view_xz()
    plotter.reset_camera()
    return plotter


def _png(image: np.ndarray) -> bytes:
    import cv2

    ok, data = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return data.tobytes()


class MaskChecker:
    """A capture and a masking configuration, re-masked whenever a threshold changes.

    Parameters
    ----------
    capture : Capture
    config : MaskConfig
    stage : str
        The stage whose overlay is shown first.
    window_size : (int, int)
        Size of the rendered cloud view.
    """

    def __init__(self, capture: Capture, *, config: MaskConfig = MaskConfig(), stage: str = "cleanup",
                 window_size: tuple[int, int] = (500, 600)):
        self.capture = capture
        self.config = config
        self.stage = stage
        self.window_size = window_size
        self.message = ""
        self.masked = mask_capture(capture, config)

    def update(self, option: str, value) -> MaskedCapture:
        """Set one threshold (a dotted :class:`MaskConfig` field) and mask again.

        A value the masking cannot work with leaves the previous result in place and puts the
        reason in :attr:`message`.
        """
        config = with_option(self.config, option, value)
        try:
            self.masked = mask_capture(self.capture, config)
        except DatrInputError as error:
            self.message = f"{option} = {value}: {error}"
            return self.masked
        self.config, self.message = config, ""
        return self.masked

    def handle_change(self, option: str, change: dict) -> MaskedCapture:
        """The ipywidgets ``observe`` handler of the slider of ``option`` (``change["new"]`` is the value)."""
        return self.update(option, change["new"])

    def select_stage(self, change: dict) -> np.ndarray:
        """The ipywidgets handler of the stage selector: show that stage's overlay."""
        self.stage = change["new"]
        return self.overlay()

    def overlay(self) -> np.ndarray:
        """The selected stage's overlay (:func:`stage_overlay`)."""
        return stage_overlay(self.masked, self.stage)

    def render_cloud(self) -> np.ndarray:
        """The kept/dropped cloud rendered off screen, RGB uint8 (height, width, 3)."""
        from datr_tools.viz.common import render_and_close

        return render_and_close(cloud_plotter(self.masked, window_size=self.window_size))

    def summary_html(self) -> str:
        """Pixel counts after each stage, the chosen thresholds and any message, as HTML."""
        counts = self.masked.pixel_counts
        rows = "".join(f"<tr><td>{name}</td><td>{count}</td></tr>" for name, count in counts.items())
        distance = self.masked.stage("distance").info
        message = f"<p style='color:#b00'>{html.escape(self.message)}</p>" if self.message else ""
        return (f"{message}<p>tree depth {distance['tree_depth_m']:.2f} m, kept up to {distance.get('max_depth_m', float('nan')):.2f} m; "
                f"{len(self.masked.points_camera_m)} cloud points</p>"
                f"<table><tr><th>after</th><th>tree pixels</th></tr>{rows}</table>")

    def widget(self, options: dict = SLIDERS):
        """Sliders for ``options`` (dotted name -> (min, max, step)), a stage selector, the overlay and the cloud."""
        import ipywidgets as widgets

        overlay = widgets.Image(value=_png(self.overlay()), format="png", layout=widgets.Layout(width="45%"))
        cloud = widgets.Image(value=_png(self.render_cloud()), format="png", layout=widgets.Layout(width="35%"))
        summary = widgets.HTML(self.summary_html(), layout=widgets.Layout(width="20%"))
        stages = widgets.ToggleButtons(options=list(STAGES), value=self.stage, description="stage")

        def show_stage(change):
            overlay.value = _png(self.select_stage(change))

        stages.observe(show_stage, names="value")
        sliders = []
        for option, (low, high, step) in options.items():
            value = _config_value(self.config, option)
            slider = widgets.FloatSlider(value=float(value) if value is not None else 0.0, min=low, max=high, step=step,
                                         description=option, continuous_update=False, readout_format=".3g",
                                         style={"description_width": "initial"}, layout=widgets.Layout(width="32%"))

            def refresh(change, option=option):
                self.handle_change(option, change)
                overlay.value = _png(self.overlay())
                cloud.value = _png(self.render_cloud())
                summary.value = self.summary_html()

            slider.observe(refresh, names="value")
            sliders.append(slider)
        rows = [widgets.HBox(sliders[i: i + 3]) for i in range(0, len(sliders), 3)]
        return widgets.VBox([*rows, stages, widgets.HBox([overlay, cloud, summary])])
