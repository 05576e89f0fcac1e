"""Views of the data engine: frames (RGB, depth, labels), a tree with its skeleton, the orchard in 3D.

Everything returns an image, a figure or a plotter; :class:`FrameBrowser` wraps a tree folder
in ipywidgets controls whose handler (:meth:`FrameBrowser.update`) is a plain function.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datr_tools.synth.scene import LABELS
from datr_tools.viz.common import COLOURS, DEPTH_CMAP

# One colour per label value (RGB uint8), in LABELS order; the measured tree in the trunk's red
# of the colour convention (datr_tools.viz.common.COLOURS).
LABEL_COLOURS = {
    "sky": (135, 190, 235),
    "target_tree": COLOURS["trunk"],
    "neighbour_tree": (60, 160, 60),
    "ground": (150, 110, 60),
    "post": (250, 200, 30),
    "wire": (255, 255, 255),
    "back_row_tree": (40, 110, 200),
}


def label_image(labels: np.ndarray) -> np.ndarray:
    """Labels (H, W) uint8 -> RGB (H, W, 3) uint8 with :data:`LABEL_COLOURS`; unknown values black."""
    palette = np.zeros((256, 3), np.uint8)
    for name, value in LABELS.items():
        palette[value] = LABEL_COLOURS[name]
    return palette[np.asarray(labels, dtype=np.uint8)]


def depth_image(depth_m: np.ndarray, *, max_depth_m: float = 8.0, colormap: str = DEPTH_CMAP) -> np.ndarray:
    """Metric depth (H, W) -> RGB (H, W, 3) uint8; near blue to far red, invalid (0) black."""
    import matplotlib

    depth_m = np.asarray(depth_m, dtype=np.float32)
    valid = np.isfinite(depth_m) & (depth_m > 0)
    rgb = (matplotlib.colormaps[colormap](np.clip(depth_m / max_depth_m, 0, 1))[..., :3] * 255).astype(np.uint8)
    rgb[~valid] = 0
    return rgb


def frame_panel(rgb: np.ndarray, depth_m: np.ndarray, labels: np.ndarray, *, max_depth_m: float = 8.0) -> np.ndarray:
    """RGB, colourised depth and labels side by side, one RGB uint8 image."""
    return np.concatenate(
        [np.asarray(rgb, np.uint8), depth_image(depth_m, max_depth_m=max_depth_m), label_image(labels)], axis=1
    )


def frame_figure(rgb: np.ndarray, depth_m: np.ndarray, labels: np.ndarray, *, max_depth_m: float = 8.0):
    """A matplotlib figure: RGB, depth (with a colour bar in metres) and labels (with a legend).

    Examples
    --------
    A bundled tree's capture view; the legend names the labels present in the frame:

    >>> import matplotlib.pyplot as plt
    >>> from datr_tools.sample_data import sample_path
    >>> from datr_tools.synth.dataset import read_frame
    >>> frame = read_frame(sample_path("synth", "r2s_4_0000", "frames"), 0)
    >>> figure = frame_figure(frame.rgb, frame.depth_m, frame.labels)
    >>> [axis.get_title() for axis in figure.axes[:3]], figure.axes[3].get_ylabel()  # the colour bar
    (['RGB', 'ZED depth (black: invalid)', 'labels'], 'depth (m)')
    >>> [text.get_text() for text in figure.axes[2].get_legend().get_texts()]
    ['0 sky', '1 target_tree', '2 neighbour_tree', '3 ground', '4 post', '5 wire', '6 back_row_tree']
    >>> plt.close(figure)
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    figure, axes = plt.subplots(1, 3, figsize=(12, 6.5), constrained_layout=True)
    axes[0].imshow(rgb)
    axes[0].set_title("RGB")
    shown = np.where(depth_m > 0, depth_m, np.nan)
    image = axes[1].imshow(shown, cmap=DEPTH_CMAP, vmin=0, vmax=max_depth_m)
    axes[1].set_title("ZED depth (black: invalid)")
    axes[1].set_facecolor("black")
    figure.colorbar(image, ax=axes[1], shrink=0.6, label="depth (m)")
    axes[2].imshow(label_image(labels))
    axes[2].set_title("labels")
    present = set(np.unique(labels).tolist())
    handles = [
        Patch(color=np.array(LABEL_COLOURS[n]) / 255, label=f"{v} {n}")  # type: ignore[arg-type]  # matplotlib's stub omits arrays
        for n, v in LABELS.items()
        if v in present
    ]
    axes[2].legend(handles=handles, loc="lower left", fontsize=8, framealpha=0.8)
    for axis in axes:
        axis.set_xticks([])
        axis.set_yticks([])
    return figure


def tree_plotter(tree, *, show_mesh: bool = True, window_size=(700, 900)):
    """A pyvista plotter with the tree mesh and its skeleton in the colour convention of every
    view (:data:`~datr_tools.viz.common.COLOURS`): trunk red, each primary branch its own colour,
    higher orders grey; axes in metres.

    Examples
    --------
    Notebook 00's tree: one line per branch (54), the mesh and the axes, framed to its height:

    >>> import numpy as np
    >>> from datr_tools.synth.generator import generate_tree
    >>> tree = generate_tree(2024)
    >>> plotter = tree_plotter(tree, window_size=(300, 400))
    >>> type(plotter).__name__, len(np.unique(tree.skeleton.branch_ids)), len(plotter.actors)
    ('Plotter', 54, 56)
    >>> round(plotter.bounds[5], 2), round(tree.traits.tree_height_m, 2)  # top of the view, the tree's height
    (3.43, 3.43)
    >>> plotter.close()
    >>> len(tree_plotter(tree, show_mesh=False).actors)
    55
    """
    import pyvista as pv

    from datr_tools.viz.common import COLOURS, add_scale_bar, branch_palette, new_plotter

    plotter = new_plotter(window_size=window_size)
    skeleton = tree.skeleton
    palette = branch_palette(np.unique(skeleton.branch_ids))
    for branch in np.unique(skeleton.branch_ids):
        line = skeleton.branch_polyline(int(branch))
        if len(line) < 2:
            continue
        order = skeleton.branch_order(int(branch))
        colour = palette[int(branch)] if order <= 1 else COLOURS["higher_order"]
        width = 5 if order == 0 else 3 if order == 1 else 2
        plotter.add_mesh(pv.lines_from_points(line), color=colour, line_width=width)
    if show_mesh:
        plotter.add_mesh(pv.wrap(tree.mesh), color="tan", opacity=0.35)
    add_scale_bar(plotter)
    height = float(tree.traits.tree_height_m)
    plotter.camera_position = [(0.0, -1.9 * height, 0.5 * height), (0.0, 0.0, 0.5 * height), (0.0, 0.0, 1.0)]
    return plotter


def scene_plotter(scene, camera=None, *, window_size=(1000, 700), max_faces: int = 400_000):
    """A pyvista plotter of an :class:`~datr_tools.synth.scene.OrchardScene`, coloured by label,
    with the camera's position and viewing direction when given.

    Examples
    --------
    The orchard built around notebook 00's tree with its capture camera: one mesh per label
    present (the sky has no faces), the legend, and the camera's sphere and arrow:

    >>> from datr_tools.synth.generator import generate_tree
    >>> from datr_tools.synth.scene import build_orchard_scene
    >>> from datr_tools.synth.views import capture_camera
    >>> scene = build_orchard_scene(generate_tree(2024), seed=2024)
    >>> plotter = scene_plotter(scene, capture_camera(seed=2024), window_size=(300, 200))
    >>> legend = plotter.legend
    >>> [legend.GetEntryString(k) for k in range(legend.GetNumberOfEntries())]
    ['target_tree', 'neighbour_tree', 'ground', 'post', 'wire', 'back_row_tree']
    >>> len(plotter.actors)
    9
    >>> plotter.close()
    """
    import pyvista as pv

    from datr_tools.viz.common import new_plotter

    plotter = new_plotter(window_size=window_size)
    for name, value in LABELS.items():
        faces = scene.faces[scene.face_labels == value]
        if len(faces) == 0:
            continue
        if len(faces) > max_faces:  # thin out the far rows for a light view
            faces = faces[:: int(np.ceil(len(faces) / max_faces))]
        cells = np.column_stack([np.full(len(faces), 3), faces]).ravel()
        mesh = pv.PolyData(scene.vertices, faces=cells)
        plotter.add_mesh(mesh, color=np.array(LABEL_COLOURS[name]) / 255, label=name)
    plotter.add_legend(bcolor="white", size=(0.18, 0.22), face="rectangle")  # type: ignore[call-arg]  # pyvista wraps the method
    if camera is not None:
        origin = camera.pose[:3, 3]
        plotter.add_mesh(pv.Sphere(radius=0.08, center=origin), color="black")
        plotter.add_mesh(pv.Arrow(start=origin, direction=camera.pose[:3, 2], scale=1.0), color="black")
    plotter.camera_position = [(-6.0, -9.0, 5.0), (0.0, 1.5, 1.0), (0.0, 0.0, 1.0)]
    return plotter


class FrameBrowser:
    """Browse the frames of a ``datr synth`` tree folder: frame index and layer.

    ``update(index, layer)`` returns the image to show (a plain function a test can call);
    :meth:`widget` wires it to an ipywidgets slider and toggle.

    Examples
    --------
    A bundled tree's two frames; ``"all"`` puts RGB, depth and labels side by side:

    >>> import numpy as np
    >>> from datr_tools.sample_data import sample_path
    >>> browser = FrameBrowser(sample_path("synth", "r2s_4_0000"))
    >>> browser.n_frames, browser.update(0, "rgb").shape, browser.update(1, "all").shape
    (2, (768, 480, 3), (768, 1440, 3))
    >>> bool(np.array_equal(browser.update(0, "rgb"), browser.update(1, "rgb")))  # another frame of the pass
    False
    >>> browser.png(0, "labels")[1:4]  # what the image widget shows
    b'PNG'
    """

    LAYERS = ("rgb", "depth", "labels", "all")

    def __init__(self, tree_dir: str | Path):
        from datr_tools.synth.dataset import read_frame, read_manifest

        self.tree_dir = Path(tree_dir)
        self.manifest = read_manifest(self.tree_dir)
        self._read = read_frame

    @property
    def n_frames(self) -> int:
        return int(self.manifest["frames"])

    def update(self, index: int = 0, layer: str = "all") -> np.ndarray:
        """The chosen layer of frame ``index`` as an RGB uint8 image."""
        frame = self._read(self.tree_dir / "frames", index)
        images = {"rgb": frame.rgb, "depth": depth_image(frame.depth_m), "labels": label_image(frame.labels)}
        return frame_panel(frame.rgb, frame.depth_m, frame.labels) if layer == "all" else images[layer]

    def png(self, index: int = 0, layer: str = "all") -> bytes:
        """:meth:`update` encoded as PNG bytes (what the image widget shows)."""
        import cv2

        _ok, data = cv2.imencode(".png", cv2.cvtColor(self.update(index, layer), cv2.COLOR_RGB2BGR))
        return data.tobytes()

    def widget(self):
        """A frame slider and a layer toggle over an image widget."""
        import ipywidgets as widgets

        image = widgets.Image(value=self.png(0, "all"), format="png", layout=widgets.Layout(width="100%"))
        slider = widgets.IntSlider(value=0, min=0, max=self.n_frames - 1, description="frame")
        layer = widgets.ToggleButtons(options=self.LAYERS, value="all", description="layer")

        def refresh(_=None):
            image.value = self.png(slider.value, layer.value)

        slider.observe(refresh, names="value")
        layer.observe(refresh, names="value")
        return widgets.VBox([widgets.HBox([slider, layer]), image])
