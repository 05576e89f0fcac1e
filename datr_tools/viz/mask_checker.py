"""The interactive mask checker: every masking threshold on a slider, each stage's mask on the image.

:func:`stage_overlay` tints one stage's decision onto the frame (kept pixels green, pixels that
stage dropped magenta, everything dropped earlier dimmed: the colours of
:data:`datr_tools.viz.common.COLOURS`); :func:`stage_overlays` tiles all stages.
:func:`cloud_plotter` shows the frame's unprojected depth in the tree frame, kept points green
and dropped points magenta. :class:`MaskChecker` keeps a capture and a
:class:`~datr_tools.mask.pipeline.MaskConfig`; :meth:`MaskChecker.update` re-runs the masking
with one threshold changed (a plain function a test calls without a screen) and
:meth:`MaskChecker.widget` wires it to labelled sliders grouped by stage (:data:`SLIDER_HELP`),
a stage selector, an "updating…" status and the two views (the 3D one live where views are live).
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.frames import Capture
from datr_tools.io.targets import TargetHint, write_target_hint
from datr_tools.mask.pipeline import PRIOR_MASK_STAGES, MaskConfig, MaskedCapture, mask_capture
from datr_tools.viz.common import COLOURS

# The thresholds the checker offers: dotted MaskConfig field -> (minimum, maximum, step).
# distance.max_depth_m at 0 means "automatic" (the central tree's depth plus the margin).
SHARED_SLIDERS = {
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
    "target.position_sigma_m": (0.05, 1.0, 0.05),
    "target.ambiguity_ratio": (0.1, 0.95, 0.05),
}
RULE_SLIDERS = {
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
SLIDERS_BY_METHOD = {
    "learned": {
        **SHARED_SLIDERS,
        "segment.threshold": (0.05, 0.95, 0.05),
        "segment.max_gap_m": (0.0, 0.2, 0.005),
        "ownership.drop_probability": (0.05, 1.0, 0.05),
    },
    "rules": {**SHARED_SLIDERS, **RULE_SLIDERS},
}
# A frame with its own mask (DATR's release form) runs only these stages, whatever the method
PRIOR_MASK_SLIDERS = {
    option: limits
    for option, limits in {**SHARED_SLIDERS, **RULE_SLIDERS}.items()
    if option.split(".")[0] in {stage.config_key for stage in PRIOR_MASK_STAGES if stage.with_prior_mask == "run"}
}
# Each slider in plain words: dotted option -> (label, what moving it does). Shown as the
# slider's label and its tooltip; grouped under the stage it belongs to (STAGE_TITLES).
SLIDER_HELP = {
    "distance.max_depth_m": (
        "farthest kept (m; 0 = automatic)",
        "Everything farther from the camera than this is removed. 0 lets the tool find the tree's distance and add the margin below.",
    ),
    "distance.tree_depth_margin_m": (
        "tree depth behind its trunk (m)",
        "How far behind the tree's main distance its branches may still reach. Smaller removes more of the row behind.",
    ),
    "distance.min_depth_m": (
        "nearest distance kept (m)",
        "Everything nearer than this is removed (false depth right in front of the lens).",
    ),
    "sky.max_sky_probability": (
        "how sure before removing sky (0-1)",
        "A pixel is removed as sky when its sky probability is above this. Lower removes more.",
    ),
    "sky.colour_tolerance_sigma": (
        "sky colour tolerance, no depth",
        "For pixels without depth: how close to the sky's colours counts as sky. Larger removes more.",
    ),
    "sky.colour_tolerance_with_depth_sigma": (
        "sky colour tolerance, with depth",
        "The same for pixels with depth; kept tight because sunlit bark looks sky-coloured.",
    ),
    "sky.seed_min_lightness": (
        "lightness of sure sky (0-100)",
        "Only pixels at least this light seed the sky's colours.",
    ),
    "sky.seed_min_depth_m": (
        "distance of sure sky (m)",
        "Only pixels without depth or at least this far seed the sky's colours.",
    ),
    "ground.min_height_m": (
        "height above the ground removed (m)",
        "Pixels less than this above the fitted ground plane are removed as ground.",
    ),
    "ground.ransac_distance_m": (
        "ground flatness tolerance (m)",
        "How far a point may lie from the ground plane and still be ground while fitting it.",
    ),
    "ground.max_tilt_deg": (
        "largest ground slope (degrees)",
        "A plane tilted more than this from level is not taken as the ground.",
    ),
    "target.position_sigma_m": (
        "how far off centre the tree may stand (m)",
        "Trunks farther than this sideways from where the tree is expected (the middle) score much lower.",
    ),
    "target.ambiguity_ratio": (
        "second trunk counts as a rival at (0-1)",
        "When another trunk scores at least this share of the chosen one, the choice is flagged target_ambiguous.",
    ),
    "segment.threshold": (
        "how sure before keeping a pixel (0-1)",
        "The segmenter keeps a pixel when its probability of being the target is at least this. Lower keeps more.",
    ),
    "ownership.drop_probability": (
        "drop a piece from probability",
        "A piece of the mask that lies apart from the tree in 3-D is dropped when the model's probability that it is another tree's reaches this; 1 keeps every piece.",
    ),
    "segment.max_gap_m": (
        "gap to loose pieces kept (m)",
        "Kept pieces must connect to the trunk across gaps of at most this; farther ones are a neighbour's twigs.",
    ),
    "neighbours.max_depth_step_m": (
        "depth jump between trees (m)",
        "Touching patches belong together only where their depths differ by less than this.",
    ),
    "neighbours.max_occlusion_gap_m": (
        "gap a branch in front may bridge (m)",
        "Patches stay linked across a gap this wide when the gap is in front of them.",
    ),
    "neighbours.max_depthless_reach_m": (
        "reach of pixels without depth (m)",
        "Pixels without depth are kept only this close to kept pixels with depth.",
    ),
    "neighbours.max_lateral_offset_m": (
        "sideways reach from the trunk (m)",
        "Patches no trunk reaches are kept only within this distance sideways of the tree's trunk.",
    ),
    "neighbours.cluster_spacing_m": (
        "patch size (m)",
        "Size of the image patches that are given to one trunk or another.",
    ),
    "neighbours.min_wire_length_m": (
        "shortest trellis wire (m)",
        "Straight thin lines at least this long are removed as wires.",
    ),
    "cleanup.max_edge_bleed_px": (
        "edge halo peeled (sensor pixels)",
        "The stereo camera paints a halo of tree depth around branches; this many layers of it are peeled. 0 keeps the halo.",
    ),
    "cleanup.peel_colour_difference": (
        "colour match of the halo",
        "A boundary pixel is peeled when its colour is this close to the background beside it.",
    ),
    "cleanup.max_gap_m": (
        "gap to loose pieces kept (m)",
        "Loose pieces within this distance of the tree are kept; farther ones are removed.",
    ),
    "cleanup.max_hole_area_cm2": ("holes filled (cm\u00b2)", "Holes in the mask up to this area are filled."),
}
STAGE_TITLES = {
    "distance": "Distance: remove what is too far or too near",
    "sky": "Sky: remove the sky by its colour",
    "ground": "Ground: remove the ground plane",
    "target": "Target: which trunk is the tree (click the trunk in the picture to choose)",
    "neighbours": "Neighbours: give each patch to its own tree",
    "cleanup": "Clean-up: halo, loose pieces and holes",
    "segment": "Segmenter: the learned net keeps the chosen tree's pixels",
    "ownership": "Ownership: pieces apart from the tree in 3-D that look like another tree's go",
}
KEPT_COLOUR = np.array(COLOURS["kept"], dtype=np.float32)
DROPPED_COLOUR = np.array(COLOURS["dropped"], dtype=np.float32)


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

    Pixels kept after ``stage`` are green, pixels that ``stage`` itself dropped magenta, pixels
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
    for stage in (s.name for s in masked.stages):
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


def cloud_plotter(
    masked: MaskedCapture,
    *,
    plotter=None,
    point_size: float = 2.0,
    window_size: tuple[int, int] = (700, 800),
    axes: bool = True,
    text: bool = True,
):
    """A pyvista view of the partial cloud in the tree frame: kept points green, dropped magenta
    (:data:`~datr_tools.viz.common.COLOURS`), with axes in metres and (``text``) the counts.

    Examples
    --------
    A bundled tree in DATR's release form (its own mask, kept; its cloud, the only depth):

    >>> from datr_tools.io.frames import load_capture
    >>> from datr_tools.mask.pipeline import mask_capture
    >>> from datr_tools.sample_data import sample_path
    >>> release = sample_path("synth", "release", "r2s_4_0000")
    >>> capture = load_capture(release / "color" / "frame_0000.png", cloud=release / "point" / "frame_0000.ply")
    >>> masked = mask_capture(capture)
    >>> plotter = cloud_plotter(masked, window_size=(300, 350))
    >>> [type(actor).__name__ for actor in plotter.actors.values()]  # dropped, kept, counts, axes
    ['Actor', 'Actor', 'CornerAnnotation', 'CubeAxesActor']
    >>> print(next(a for a in plotter.actors.values() if type(a).__name__ == "CornerAnnotation").GetText(0))
    green: kept 17583 points
    magenta: removed 23 points
    (metres, z up from the ground)
    >>> plotter.close()
    """
    import pyvista as pv

    from datr_tools.viz.common import add_scale_bar, new_plotter

    if plotter is None:
        plotter = new_plotter(window_size=window_size)
    else:
        plotter.clear()
    points, kept = kept_and_dropped_points(masked)
    for chosen, colour in ((~kept, DROPPED_COLOUR), (kept, KEPT_COLOUR)):
        if chosen.any():
            plotter.add_mesh(pv.PolyData(points[chosen]), color=tuple(int(c) for c in colour), point_size=point_size)
    if text:
        plotter.add_text(
            f"green: kept {int(kept.sum())} points\nmagenta: removed {int((~kept).sum())} points\n(metres, z up from the ground)",
            font_size=9,
            position="lower_left",
        )
    if axes:
        add_scale_bar(plotter)
    plotter.view_xz()
    plotter.reset_camera()
    return plotter


def _png(image: np.ndarray) -> bytes:
    from datr_tools.viz.controls import png_bytes

    return png_bytes(image)


def target_markers(image: np.ndarray, masked: MaskedCapture) -> np.ndarray:
    """``image`` (RGB uint8) with the target stage's trunk candidates marked: a ring on each, a
    filled disc on the chosen one, a cross on each region clicked to drop."""
    import cv2

    out = np.ascontiguousarray(image.copy())
    radius = max(6, int(0.012 * max(out.shape[:2])))
    for index, candidate in enumerate(masked.target.candidates):
        row, col = candidate.anchor_px
        chosen = index == masked.target.index
        colour = (255, 220, 0) if chosen else (0, 200, 255)
        cv2.circle(out, (col, row), radius, colour, -1 if chosen else max(2, radius // 4), cv2.LINE_AA)
    for x, y in masked.config.target.drop_px:
        cv2.drawMarker(out, (x, y), (255, 60, 60), cv2.MARKER_TILTED_CROSS, 2 * radius, max(2, radius // 3))
    return out


class MaskChecker:
    """A capture and a masking configuration, re-masked whenever a threshold changes or the user clicks.

    Parameters
    ----------
    capture : Capture
    config : MaskConfig
    truth : ndarray of bool, shape (H, W), optional
        The true tree mask (synthetic frames): the summary then gives IoU, precision and recall.
    stage : str, optional
        The stage whose overlay is shown first (default: the last).
    window_size : (int, int)
        Size of the rendered cloud view.
    """

    def __init__(
        self,
        capture: Capture,
        *,
        config: MaskConfig = MaskConfig(),
        truth: np.ndarray | None = None,
        stage: str | None = None,
        window_size: tuple[int, int] = (500, 600),
    ):
        self.capture = capture
        self.config = config
        self.truth = None if truth is None else np.asarray(truth, dtype=bool)
        self.window_size = window_size
        self.message = ""
        self.masked = mask_capture(capture, config)
        self.stage = stage or self.masked.stages[-1].name

    @property
    def stages(self) -> tuple[str, ...]:
        return tuple(stage.name for stage in self.masked.stages)

    def _mask_with(self, config: MaskConfig, what: str) -> MaskedCapture:
        """Mask again with ``config``; a configuration the masking cannot work with leaves the
        previous result in place and puts the reason in :attr:`message`."""
        try:
            self.masked = mask_capture(self.capture, config)
        except DatrInputError as error:
            self.message = f"{what}: {error}"
            return self.masked
        self.config, self.message = config, ""
        return self.masked

    def update(self, option: str, value) -> MaskedCapture:
        """Set one threshold (a dotted :class:`MaskConfig` field) and mask again."""
        return self._mask_with(with_option(self.config, option, value), f"{option} = {value}")

    def handle_change(self, option: str, change: dict) -> MaskedCapture:
        """The ipywidgets ``observe`` handler of the slider of ``option`` (``change["new"]`` is the value)."""
        return self.update(option, change["new"])

    def click(self, x: int, y: int, *, drop: bool = False) -> MaskedCapture:
        """What a click on the picture does: the target's trunk is at (x, y) (column, row), or,
        with ``drop``, the region of the mask there is dropped; then mask again."""
        target = self.config.target
        values = (
            {"target.drop_px": (*target.drop_px, (int(x), int(y)))} if drop else {"target.click_px": (int(x), int(y))}
        )
        return self._mask_with(self.config.with_values(values), f"click at ({x}, {y})")

    def clear_clicks(self) -> MaskedCapture:
        """Forget the clicks: the target chosen automatically again."""
        return self._mask_with(self.config.with_values({"target.click_px": None, "target.drop_px": ()}), "clear")

    def target_hint(self) -> TargetHint:
        """The clicks as a capture's ``target.json`` entry (:mod:`datr_tools.io.targets`)."""
        target = self.config.target
        return TargetHint(target_px=target.click_px, drop_px=target.drop_px)

    def save_target(self, folder) -> Path:
        """Write the clicks as ``folder/target.json`` (the capture folder), so that ``datr run``,
        ``datr row`` and a batch mask that capture the same way; returns the file."""
        return write_target_hint(folder, self.target_hint())

    def select_stage(self, change: dict) -> np.ndarray:
        """The ipywidgets handler of the stage selector: show that stage's overlay."""
        self.stage = change["new"]
        return self.overlay()

    def overlay(self) -> np.ndarray:
        """The selected stage's overlay (:func:`stage_overlay`) with the trunk candidates marked."""
        return target_markers(stage_overlay(self.masked, self.stage), self.masked)

    def render_cloud(self) -> np.ndarray:
        """The kept/dropped cloud rendered off screen, RGB uint8 (height, width, 3)."""
        from datr_tools.viz.common import offscreen_plotter, render_and_close

        return render_and_close(cloud_plotter(self.masked, plotter=offscreen_plotter(window_size=self.window_size)))

    def scores(self, stage: str | None = None) -> dict | None:
        """IoU, precision and recall of a stage's mask against the truth (None without one): the
        shown stage's, or ``stage``'s (a name in :attr:`stages`)."""
        if self.truth is None:
            return None
        from datr_tools.evaluate.masks import score_mask

        score = score_mask(self.masked.stage_masks[stage or self.stage], self.truth)
        return {"iou": score.iou, "precision": score.precision, "recall": score.recall}

    def summary_html(self) -> str:
        """The target chosen, the mask's confidence, the scores against the truth, pixel counts and any message, as HTML."""
        return "".join(
            [
                f"<p style='color:#b00'>not applied: {html.escape(self.message)}</p>" if self.message else "",
                _target_html(self.masked),
                _scores_html(self.scores(), self.stage),
                _counts_html(self.masked),
            ]
        )

    def _redraw(self) -> None:
        if self.message:
            self._status.show("not applied", self.message)
        self._show_overlay()
        self._view.refresh()
        self._summary.value = self.summary_html()

    def _on_stage(self, change: dict) -> None:
        self.select_stage(change)
        self._show_overlay()

    def _show_overlay(self) -> None:
        from datr_tools.viz.controls import set_click_image

        png = _png(self.overlay())
        if hasattr(self._overlay, "click"):
            set_click_image(self._overlay, png)
        else:
            self._overlay.value = png

    def refresh(self, option: str, change: dict) -> None:
        """What a slider does: say "updating…", mask again, redraw the overlay, the 3D view and the summary."""
        label = SLIDER_HELP.get(option, (option,))[0]
        with self._status.updating(f"{label} = {change['new']:.3g}", busy=(self._view.box,)):
            self.handle_change(option, change)
            self._redraw()

    def handle_click(self, x: int, y: int, shift: bool = False) -> None:
        """What a click on the picture does (the click image's handler): the trunk of the target
        there, or with Shift (or the "drop" mode) a region to drop; then redraw."""
        drop = shift or self._mode.value == "drop"
        with self._status.updating(f"{'drop' if drop else 'target'} at ({x}, {y})", busy=(self._view.box,)):
            self.click(x, y, drop=drop)
            self._redraw()

    def handle_clear(self, _button=None) -> None:
        """The "automatic" button: forget the clicks and redraw."""
        with self._status.updating("automatic target", busy=(self._view.box,)):
            self.clear_clicks()
            self._redraw()

    def widget(self, options: dict | None = None, *, live: bool | None = None):
        """Sliders for ``options`` (dotted name -> (min, max, step); default: the method's,
        :data:`SLIDERS_BY_METHOD`) grouped by stage, a stage selector, the overlay (click the
        target's trunk to choose the tree; Shift-click, or the "drop" mode, drops a region), the
        3D view (live where views are live) and the summary."""
        import ipywidgets as widgets

        from datr_tools.viz.controls import Status, View3D, click_image, grouped_sliders

        self._status = Status()
        self._overlay = click_image(_png(self.overlay()), self.handle_click) or widgets.Image(
            value=_png(self.overlay()), format="png", layout=widgets.Layout(width="100%")
        )
        self._overlay.add_class("datr-overlay")
        self._view = View3D(
            lambda plotter: cloud_plotter(self.masked, plotter=plotter, window_size=self.window_size, text=False),
            window_size=self.window_size,
            live=live,
            width="38%",
        )
        self._summary = widgets.HTML(self.summary_html(), layout=widgets.Layout(width="22%"))
        self._summary.add_class("datr-summary")
        stages = widgets.ToggleButtons(
            options=list(self.stages),
            value=self.stage,
            description="show stage",
            tooltips=[f"the mask after the {name} stage" for name in self.stages],
        )
        stages.observe(self._on_stage, names="value")
        self.sliders = self._sliders(self.default_sliders() if options is None else options)
        overlay_box = widgets.VBox(
            [self._overlay, self._click_controls(), _legend()], layout=widgets.Layout(width="40%")
        )
        box = widgets.VBox(
            [
                self._status.style,
                grouped_sliders(self.sliders, STAGE_TITLES),
                stages,
                self._status.widget,
                widgets.HBox([overlay_box, self._view.box, self._summary]),
            ]
        )
        box.add_class("datr-mask-checker")
        return box

    def default_sliders(self) -> dict:
        """The sliders of the stages that run on this frame: the method's (:data:`SLIDERS_BY_METHOD`),
        or, for a frame with its own mask, those of the stages it keeps (:data:`PRIOR_MASK_SLIDERS`)."""
        if self.capture.prior_mask is not None and self.config.use_prior_mask:
            return PRIOR_MASK_SLIDERS
        return SLIDERS_BY_METHOD[self.config.method]

    def _sliders(self, options: dict) -> list:
        from datr_tools.viz.controls import labelled_slider

        sliders = []
        for option, (low, high, step) in options.items():
            value = _config_value(self.config, option)
            label, tooltip = SLIDER_HELP.get(option, (option, option))
            sliders.append(
                labelled_slider(
                    option,
                    float(value) if value is not None else 0.0,
                    low,
                    high,
                    step,
                    label=label,
                    tooltip=f"{tooltip} [{option}]",
                    on_change=self.refresh,
                )
            )
        return sliders

    def _click_controls(self):
        """The click mode (target or drop), an "automatic" button and, without a clickable image, x/y boxes."""
        import ipywidgets as widgets

        self._mode = widgets.ToggleButtons(
            options=[("click = the target's trunk", "target"), ("click = drop this region", "drop")],
            value="target",
        )
        automatic = widgets.Button(description="automatic target", tooltip="forget the clicks")
        automatic.on_click(self.handle_clear)
        controls = [self._mode, automatic]
        if not hasattr(self._overlay, "click"):  # no anywidget: type the pixel
            x = widgets.BoundedIntText(
                description="x", min=0, max=self.capture.shape[1] - 1, layout=widgets.Layout(width="9em")
            )
            y = widgets.BoundedIntText(
                description="y", min=0, max=self.capture.shape[0] - 1, layout=widgets.Layout(width="9em")
            )
            apply = widgets.Button(description="apply")
            apply.on_click(lambda _button: self.handle_click(x.value, y.value))
            controls += [x, y, apply]
        return widgets.HBox(controls, layout=widgets.Layout(flex_flow="row wrap"))


def _legend():
    import ipywidgets as widgets

    kept, dropped = (tuple(int(c) for c in colour) for colour in (KEPT_COLOUR, DROPPED_COLOUR))
    return widgets.HTML(
        f"<span style='color:rgb{kept}'>&#9632;</span> kept &nbsp; <span style='color:rgb{dropped}'>&#9632;</span> "
        "removed by this stage &nbsp; dimmed: removed earlier &nbsp; "
        "<span style='color:rgb(255,220,0)'>&#9679;</span> chosen trunk &nbsp; "
        "<span style='color:rgb(0,200,255)'>&#9675;</span> other trunks"
    )


def _target_html(masked: MaskedCapture) -> str:
    choice, confidence = masked.target, masked.confidence
    how = {"click": "your click", "expected position": "where it was expected", "automatic": "automatically"}
    chosen = f"<p>target chosen {how.get(choice.source, choice.source)} among {len(choice.candidates)} trunk(s)"
    if choice.target is not None and np.isfinite(choice.target.depth_m):
        chosen += f", {choice.target.depth_m:.2f} m from the camera"
    doubts = "".join(f"<li>{html.escape(w)}</li>" for w in confidence.warnings())
    verdict = f"<ul style='color:#b00'>{doubts}</ul>" if doubts else "<p style='color:#070'>no doubt about the mask</p>"
    return f"{chosen}</p>{verdict}"


def _scores_html(scores: dict | None, stage: str) -> str:
    if scores is None:
        return ""
    return (
        f"<p>against the truth, after {html.escape(stage)}: IoU {scores['iou']:.3f}, "
        f"precision {scores['precision']:.3f}, recall {scores['recall']:.3f}</p>"
    )


def _counts_html(masked: MaskedCapture) -> str:
    rows = "".join(
        f"<tr><td>{name}</td><td style='text-align:right'>{count}</td></tr>"
        for name, count in masked.pixel_counts.items()
    )
    return f"<p>{len(masked.points_camera_m)} points kept</p><table><tr><th>after stage</th><th>tree pixels</th></tr>{rows}</table>"


def _depth_panel(
    figure, axis, depth_m: np.ndarray, *, max_depth_m: float = 8.0, title: str = "depth from the stereo camera"
):
    from datr_tools.viz.common import DEPTH_CMAP

    shown = np.where(np.isfinite(depth_m) & (depth_m > 0), depth_m, np.nan)
    image = axis.imshow(shown, cmap=DEPTH_CMAP, vmin=0, vmax=max_depth_m)
    axis.set_facecolor("black")
    axis.set_title(f"{title}\n(black: no depth)", fontsize=9)
    figure.colorbar(image, ax=axis, shrink=0.7, label="distance from the camera (m)")


def _pixel_axes(axis) -> None:
    axis.set_xlabel("image column (pixels)", fontsize=8)
    axis.set_ylabel("image row (pixels)", fontsize=8)
    axis.tick_params(labelsize=7)


def capture_figure(capture: Capture, *, truth: np.ndarray | None = None, max_depth_m: float = 8.0):
    """A frame as the camera gives it: the photo, the depth (colour bar in metres) and, when
    given, the ground-truth tree (synthetic frames only).

    Examples
    --------
    A bundled tree's capture view with its true tree (the labels of its frame), then without:

    >>> import matplotlib.pyplot as plt
    >>> from datr_tools.io.frames import load_synth_frame
    >>> from datr_tools.sample_data import sample_path
    >>> from datr_tools.synth.dataset import read_frame
    >>> from datr_tools.synth.scene import LABELS
    >>> tree = sample_path("synth", "r2s_4_0000")
    >>> truth = read_frame(tree / "frames", 0).labels == LABELS["target_tree"]
    >>> figure = capture_figure(load_synth_frame(tree, 0, cloud=False), truth=truth)
    >>> for axis in figure.axes:
    ...     print(axis.get_title().splitlines()[0] if axis.get_title() else axis.get_ylabel())
    photo (RGB)
    depth from the stereo camera
    ground truth: the tree to keep (red)
    distance from the camera (m)
    >>> plt.close(figure)
    >>> figure = capture_figure(load_synth_frame(tree, 0, cloud=False))
    >>> len(figure.axes)  # photo, depth and its colour bar
    3
    >>> plt.close(figure)
    """
    import matplotlib.pyplot as plt

    panels = 3 if truth is not None else 2
    figure, axes = plt.subplots(1, panels, figsize=(4.3 * panels, 6), constrained_layout=True)
    axes[0].imshow(capture.rgb)
    axes[0].set_title("photo (RGB)", fontsize=9)
    _depth_panel(figure, axes[1], capture.depth_m, max_depth_m=max_depth_m)
    if truth is not None:
        axes[2].imshow(np.where(truth[..., None], np.array(COLOURS["trunk"]) / 255, 0.15 * capture.rgb / 255))
        axes[2].set_title("ground truth: the tree to keep (red)", fontsize=9)
    for axis in axes:
        _pixel_axes(axis)
    return figure


def stages_figure(masked: MaskedCapture, *, width_px: int = 240):
    """:func:`stage_overlays` with a legend: what each stage kept (green) and removed (magenta)."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    figure = plt.figure(figsize=(15, 5.4))
    axis = figure.add_axes((0, 0.08, 1, 0.9))
    axis.imshow(stage_overlays(masked, width_px=width_px))
    axis.axis("off")
    figure.legend(
        handles=[
            Patch(color=tuple(KEPT_COLOUR / 255), label="kept after this stage"),
            Patch(color=tuple(DROPPED_COLOUR / 255), label="removed by this stage"),
            Patch(color=(0.25, 0.25, 0.25), label="removed earlier"),
        ],
        loc="lower center",
        ncol=3,
        frameon=False,
    )
    return figure


def inputs_figure(masked: MaskedCapture):
    """The two pictures reconstruction gets: the masked photo and the colourised depth (``jet``
    between the tree's nearest and farthest 1 %, as in DATR's release), with its colour bar in metres.

    Examples
    --------
    A bundled tree in DATR's release form; the colour bar spans the tree's depths (m):

    >>> import matplotlib.pyplot as plt
    >>> import numpy as np
    >>> from datr_tools.io.frames import load_capture
    >>> from datr_tools.mask.pipeline import mask_capture
    >>> from datr_tools.sample_data import sample_path
    >>> release = sample_path("synth", "release", "r2s_4_0000")
    >>> capture = load_capture(release / "color" / "frame_0000.png", cloud=release / "point" / "frame_0000.ply")
    >>> masked = mask_capture(capture)
    >>> figure = inputs_figure(masked)
    >>> [axis.get_title() for axis in figure.axes[:2]], figure.axes[0].images[0].get_array().shape
    (['masked photo', 'colourised depth (near blue, far red)'], (768, 480, 3))
    >>> np.round(figure.axes[2].get_ylim(), 2), np.round(masked.depth_colour_range_m, 2)
    (array([0.92, 1.99]), array([0.92, 1.99]))
    >>> plt.close(figure)
    """
    import matplotlib.pyplot as plt
    from matplotlib import cm, colors

    figure, axes = plt.subplots(1, 2, figsize=(9, 6), constrained_layout=True)
    axes[0].imshow(masked.masked_rgb_white)
    axes[0].set_title("masked photo", fontsize=9)
    axes[1].imshow(masked.depth_colour_rgba)
    near, far = masked.depth_colour_range_m
    axes[1].set_title("colourised depth (near blue, far red)", fontsize=9)
    figure.colorbar(
        cm.ScalarMappable(norm=colors.Normalize(near, far), cmap="jet"),
        ax=axes[1],
        shrink=0.7,
        label="distance from the camera (m)",
    )
    for axis in axes:
        _pixel_axes(axis)
    return figure


def release_figure(capture: Capture, masked: MaskedCapture):
    """DATR's released frame: its masked photo, which pixels have a cloud point, our colourised depth.

    Examples
    --------
    DATR's field frame (sample data): its cloud gives depth to 110875 pixels, drawn white:

    >>> import matplotlib.pyplot as plt
    >>> from datr_tools.io.frames import load_capture
    >>> from datr_tools.mask.pipeline import mask_capture
    >>> from datr_tools.sample_data import sample_path
    >>> field = sample_path("field_tree")
    >>> capture = load_capture(field / "color" / "frame_00001.png", cloud=field / "point" / "frame_00001.ply")
    >>> figure = release_figure(capture, mask_capture(capture))
    >>> [axis.get_title() for axis in figure.axes[:3]]
    ['released photo (masked by DATR)', 'pixels with a cloud point (white)', 'our colourised depth']
    >>> int(figure.axes[1].images[0].get_array().sum())
    110875
    >>> plt.close(figure)
    """
    import matplotlib.pyplot as plt
    from matplotlib import cm, colors

    figure, axes = plt.subplots(1, 3, figsize=(13, 7), constrained_layout=True)
    axes[0].imshow(capture.rgb)
    axes[0].set_title("released photo (masked by DATR)", fontsize=9)
    axes[1].imshow(np.isfinite(capture.depth_m) & (np.nan_to_num(capture.depth_m) > 0), cmap="gray")
    axes[1].set_title("pixels with a cloud point (white)", fontsize=9)
    axes[2].imshow(masked.depth_colour_rgba)
    near, far = masked.depth_colour_range_m
    axes[2].set_title("our colourised depth", fontsize=9)
    figure.colorbar(
        cm.ScalarMappable(norm=colors.Normalize(near, far), cmap="jet"),
        ax=axes[2],
        shrink=0.6,
        label="distance from the camera (m)",
    )
    for axis in axes:
        _pixel_axes(axis)
    return figure
