"""Reading field frames into a :class:`Capture`: the input of the masking stage.

:func:`load_capture` reads a frame's files — RGB and depth (:mod:`datr_tools.io.images`), a ZED
cloud (:mod:`datr_tools.io.zed_cloud`), the camera or intrinsics found for it
(:mod:`datr_tools.io.intrinsics`) — and a frame with no depth image but a ZED cloud uses the
cloud, projected through the camera (nearest point per pixel), as its (sparse) depth.
:func:`load_synth_frame` reads one frame of a ``datr synth`` tree (:mod:`datr_tools.io.synth_layout`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera
from datr_tools.io.images import read_depth, read_rgb
from datr_tools.io.intrinsics import fit_intrinsics_to_mask, lattice_intrinsics, nominal_camera
from datr_tools.io.synth_layout import synth_frame_paths
from datr_tools.io.targets import TargetHint
from datr_tools.io.zed_cloud import cloud_to_depth, read_zed_cloud


@dataclass(frozen=True)
class Capture:
    """One field frame, ready for masking.

    Attributes
    ----------
    rgb : ndarray, shape (H, W, 3), uint8
        Colour image, RGB channel order.
    depth_m : ndarray, shape (H, W), float32
        Depth along the optical axis in metres, NaN where invalid.
    camera : Camera
        Intrinsics (and pose, identity unless the frame came with one) of the RGB image.
    cloud_m : ndarray, shape (N, 3), float64, optional
        The ZED cloud of the frame, camera frame, metres.
    prior_mask : ndarray of bool, shape (H, W), optional
        A mask that came with the frame (the alpha channel of DATR's released RGBA images).
    sources : mapping of str to Path
        The files read (``rgb``, ``depth``, ``camera``, ``cloud``).
    depth_source : str
        ``"depth"`` (a depth image) or ``"cloud"`` (the ZED cloud projected: sparse).
    notes : tuple of str
        Decisions the reader took that a user should know (nominal intrinsics, inferred units).
    target_hint : TargetHint, optional
        Which tree the frame is of, from a ``target.json`` beside it (:mod:`datr_tools.io.targets`).
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    camera: Camera
    cloud_m: np.ndarray | None = None
    prior_mask: np.ndarray | None = None
    sources: Mapping[str, Path] = field(default_factory=dict)
    depth_source: str = "depth"
    notes: tuple[str, ...] = ()
    target_hint: TargetHint | None = None

    def __post_init__(self):
        rgb = _read_only(np.asarray(self.rgb))
        depth = _read_only(np.asarray(self.depth_m, dtype=np.float32))
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise DatrInputError(f"capture rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
        if depth.shape != rgb.shape[:2]:
            raise DatrInputError(f"capture depth has shape {depth.shape}, rgb has {rgb.shape[:2]}")
        if self.camera.shape != rgb.shape[:2]:
            raise DatrInputError(
                f"camera is {self.camera.width}x{self.camera.height}, rgb is {rgb.shape[1]}x{rgb.shape[0]}"
            )
        object.__setattr__(self, "rgb", rgb)
        object.__setattr__(self, "depth_m", depth)
        if self.prior_mask is not None:
            prior = _read_only(np.asarray(self.prior_mask, dtype=bool))
            if prior.shape != rgb.shape[:2]:
                raise DatrInputError(f"capture prior mask has shape {prior.shape}, rgb has {rgb.shape[:2]}")
            object.__setattr__(self, "prior_mask", prior)
        if self.cloud_m is not None:
            object.__setattr__(self, "cloud_m", _read_only(np.asarray(self.cloud_m, dtype=np.float64).reshape(-1, 3)))
        object.__setattr__(self, "sources", {key: Path(value) for key, value in dict(self.sources).items()})
        object.__setattr__(self, "notes", tuple(self.notes))

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape as (rows, columns)."""
        return self.rgb.shape[:2]

    @property
    def valid_depth(self) -> np.ndarray:
        """Boolean (H, W): pixels with a valid depth."""
        return np.isfinite(self.depth_m)


def _read_only(array: np.ndarray) -> np.ndarray:
    array = np.array(array, copy=True)
    array.setflags(write=False)
    return array


def load_capture(
    rgb: str | Path,
    *,
    depth: str | Path | None = None,
    camera: str | Path | None = None,
    cloud: str | Path | None = None,
    cloud_unit: str | None = None,
    intrinsics: str = "auto",
) -> Capture:
    """Read one field frame from its files.

    Parameters
    ----------
    rgb : str or Path
        Colour image (PNG/JPG; RGBA with the tree mask in alpha, as DATR releases them).
    depth : str or Path, optional
        Depth image (see :func:`read_depth`); a 16-bit PNG uses the camera JSON's ``depth_scale``
        (0.001 m without one).
    camera : str or Path, optional
        Camera JSON (``datr synth`` format).
    cloud : str or Path, optional
        ZED cloud PLY, camera frame; stands in for depth when there is no depth image.
    cloud_unit : {"m", "mm"}, optional
        Unit of the cloud (else declared in its header, or inferred: :func:`infer_cloud_unit`).
    intrinsics : {"auto", "nominal", "fit"}
        Without a camera JSON: ``"nominal"`` uses the nominal ZED X Mini 4 mm camera; ``"fit"``
        fits the intrinsics to project the cloud onto the alpha mask (needs both); ``"auto"``
        fits when both exist and uses the nominal camera otherwise.

    Returns
    -------
    Capture
    """
    if intrinsics not in ("auto", "nominal", "fit"):
        raise DatrInputError(f"intrinsics must be auto, nominal or fit, got '{intrinsics}'")
    rgb_path = Path(rgb)
    image, alpha_mask = read_rgb(rgb_path)
    sources: dict[str, Path] = {"rgb": rgb_path}
    notes: list[str] = []
    if alpha_mask is not None:
        notes.append(f"{rgb_path.name}: the alpha channel is used as a prior mask ({int(alpha_mask.sum())} px)")
    zed_cloud = None
    if cloud is not None:
        zed_cloud = read_zed_cloud(cloud, unit=cloud_unit)
        sources["cloud"] = zed_cloud.path
        notes.append(f"{zed_cloud.path.name}: cloud unit {zed_cloud.unit} ({zed_cloud.unit_reason})")
    if camera is not None:
        cam = _camera_file(Path(camera), image.shape[:2], rgb_path)
        sources["camera"] = Path(camera)
    else:
        cam, note = _camera_without_file(rgb_path, image.shape[:2], zed_cloud, alpha_mask, intrinsics)
        notes.append(note)
    depth_m, depth_source, note = _frame_depth(depth, zed_cloud, cam, sources, rgb_path)
    if depth is not None:
        sources["depth"] = Path(depth)
    notes += [note] if note else []
    return Capture(
        rgb=image,
        depth_m=depth_m,
        camera=cam,
        cloud_m=None if zed_cloud is None else zed_cloud.points_m,
        prior_mask=alpha_mask,
        sources=sources,
        depth_source=depth_source,
        notes=tuple(notes),
    )


def _camera_file(path: Path, shape: tuple[int, int], rgb_path: Path) -> Camera:
    """The frame's camera JSON, checked against the image's size."""
    camera = Camera.load(path)
    if camera.shape != shape:
        raise DatrInputError(
            f"camera is {camera.width}x{camera.height} but the RGB image {rgb_path.name} is {shape[1]}x{shape[0]}", path
        )
    return camera


def _camera_without_file(
    rgb_path: Path, shape: tuple[int, int], zed_cloud, alpha_mask: np.ndarray | None, intrinsics: str
) -> tuple[Camera, str]:
    """The camera of a frame without a camera JSON (nominal, or read from the cloud and the alpha
    mask: :mod:`datr_tools.io.intrinsics`) and the note saying which."""
    fit_possible = zed_cloud is not None and alpha_mask is not None
    if intrinsics == "fit" and not fit_possible:
        raise DatrInputError("fitting intrinsics needs a ZED cloud and an RGBA image with an alpha mask", rgb_path)
    camera = nominal_camera(shape[1], shape[0], source=rgb_path)
    if not (intrinsics == "fit" or (intrinsics == "auto" and fit_possible)):
        return camera, (
            f"no camera JSON: nominal ZED X Mini 4 mm intrinsics (f={camera.fx:.1f} px, principal point at the centre)"
        )
    assert zed_cloud is not None and alpha_mask is not None  # fit_possible (checked above)
    fit = lattice_intrinsics(zed_cloud.points_m, alpha_mask, initial=camera)
    how = "read from the cloud's pixel lattice"
    if fit is None or fit.inside_fraction < 0.99:
        fit = fit_intrinsics_to_mask(zed_cloud.points_m, alpha_mask, initial=camera)
        how = "fitted so that the cloud projects onto the alpha mask"
    camera = fit.camera
    return camera, (
        f"no camera JSON: intrinsics {how} "
        f"(fx={camera.fx:.2f}, fy={camera.fy:.2f}, cx={camera.cx:.2f}, cy={camera.cy:.2f} px; "
        f"{100 * fit.inside_fraction:.1f}% of points inside the mask)"
    )


def _frame_depth(depth, zed_cloud, camera: Camera, sources: dict, rgb_path: Path) -> tuple[np.ndarray, str, str]:
    """(depth in metres, ``"depth"`` or ``"cloud"``, a note or "") of a frame: its depth image, else
    its ZED cloud projected through the camera."""
    height, width = camera.shape
    if depth is not None:
        depth_path = Path(depth)
        try:
            depth_m = read_depth(depth_path, depth_scale_m=camera.depth_scale)
        except DatrInputError as error:
            if "depth_scale" in str(error) and "camera" in sources:  # the camera's depth_scale is the likely fault
                raise DatrInputError(
                    f"its depth_scale {camera.depth_scale:g} m per unit does not fit the depth image: {error}",
                    sources["camera"],
                ) from None
            raise
        if depth_m.shape != (height, width):
            raise DatrInputError(
                f"depth is {depth_m.shape[1]}x{depth_m.shape[0]} but the RGB image {rgb_path.name} is {width}x{height}",
                depth_path,
            )
        return depth_m, "depth", ""
    if zed_cloud is not None:
        depth_m = cloud_to_depth(zed_cloud.points_m, camera)
        if not np.isfinite(depth_m).any():
            raise DatrInputError("no cloud point projects into the image: no depth for this frame", zed_cloud.path)
        note = f"no depth image: the ZED cloud projected gives sparse depth ({int(np.isfinite(depth_m).sum())} px)"
        return depth_m, "cloud", note
    raise DatrInputError("a frame needs a depth image or a ZED cloud", rgb_path)


def load_synth_frame(tree_dir: str | Path, frame: int = 0, *, cloud: bool = True) -> Capture:
    """One frame of a ``datr synth`` tree as a Capture (RGB, depth PNG, camera JSON, ZED cloud
    unless ``cloud`` is False); the capture view (frame 0) with the tree folder's ``target.json``."""
    from datr_tools.io.targets import read_target_hint

    paths = synth_frame_paths(tree_dir, frame)
    capture = load_capture(
        paths["rgb"], depth=paths["depth"], camera=paths["camera"], cloud=paths.get("cloud") if cloud else None
    )
    return replace(capture, target_hint=read_target_hint(tree_dir)) if frame == 0 else capture
