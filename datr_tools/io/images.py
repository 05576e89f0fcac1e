"""Reading images: RGB (with an optional alpha mask) and metric depth, sizes read from headers.

- RGB: 8- or 16-bit PNG/JPG, grey, RGB or RGBA. In DATR's released frames the alpha channel is
  the tree mask (255 = tree); an alpha channel that is not fully opaque is returned as a mask.
- Depth: 16-bit PNG (``depth_scale`` metres per unit, 0.001 by default, i.e. millimetres), float
  NPY in metres, EXR (float metres) when the installed OpenCV can read EXR. 0, NaN, inf and
  negative values are invalid; in memory depth is float32 metres with NaN for invalid pixels (so
  that no comparison ever mistakes an invalid pixel for a near one).

An image's size is read from its header before decoding (a huge file is refused first), and the
C decoders' messages on stderr are caught and put in the error that names the file.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datr_tools.errors import DatrInputError

RGB_SUFFIXES = (".png", ".jpg", ".jpeg")


DEPTH_SUFFIXES = (".png", ".npy", ".exr")


# The median depth (metres) a ZED depth image or cloud of a tree can have: the camera measures 0.1-15 m.
ZED_MEDIAN_DEPTH_M = (0.05, 50.0)


def existing_file(path: str | Path, what: str) -> Path:
    """``path`` when it is a file; a clear error naming it when it is missing or a folder."""
    path = Path(path)
    if path.is_dir():
        raise DatrInputError(f"is a folder, not a {what} file", path)
    if not path.is_file():
        raise DatrInputError(f"{what} file not found", path)
    return path


# Images larger than this are refused before decoding (a 24000x24000 PNG takes 3.4 GB and
# 80 s to decode); the ZED X Mini's frames are 2.3 megapixels.
MAX_IMAGE_PIXELS = 100_000_000


def image_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from an image file's header without decoding it (PNG, JPEG), or None."""
    import struct

    with open(path, "rb") as handle:
        head = handle.read(32)
        if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
            return struct.unpack(">II", head[16:24])
        if head[:2] != b"\xff\xd8":
            return None
        handle.seek(2)
        for _ in range(1000):  # JPEG: walk the segments to the first start-of-frame marker
            marker = handle.read(4)
            if len(marker) < 4 or marker[0] != 0xFF:
                return None
            length = struct.unpack(">H", marker[2:4])[0]
            if 0xC0 <= marker[1] <= 0xCF and marker[1] not in (0xC4, 0xC8, 0xCC):
                frame = handle.read(5)
                if len(frame) < 5:
                    return None
                height, width = struct.unpack(">HH", frame[1:5])
                return width, height
            handle.seek(length - 2, 1)
    return None


def _imread(path: Path, what: str) -> np.ndarray:
    import cv2

    try:
        size = image_size(path)
    except OSError as error:
        raise DatrInputError(f"cannot read the {what} image ({error})", path) from None
    if size is not None and size[0] * size[1] > MAX_IMAGE_PIXELS:
        raise DatrInputError(
            f"the {what} image is {size[0]}x{size[1]} px ({size[0] * size[1] / 1e6:.0f} megapixels), "
            f"more than the {MAX_IMAGE_PIXELS / 1e6:.0f} megapixels accepted",
            path,
        )
    if size is not None and 0 in size:
        raise DatrInputError(f"the {what} image header declares a size of {size[0]}x{size[1]} px", path)
    decoder_error = ""
    with _captured_stderr() as captured:
        try:
            image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        except cv2.error as error:
            image, decoder_error = None, str(error)
    if image is None:
        said = "; ".join(line.strip() for line in [*captured.text.splitlines(), decoder_error] if line.strip())
        raise DatrInputError(
            f"cannot read the {what} image ({said[:300] or 'not an image OpenCV can decode'})", path
        ) from None
    if captured.text:  # a decoder's warnings about an image it did decode still reach stderr
        sys.stderr.write(captured.text)
    return image


@dataclass
class _Captured:
    text: str = ""


_STDERR_LOCK = threading.Lock()


@contextlib.contextmanager
def _captured_stderr() -> Iterator[_Captured]:
    """Catch what C libraries write to the process's standard error (``libpng error: ...``)
    inside the block; the text is in the yielded object's ``text`` afterwards."""
    captured = _Captured()
    sys.stderr.flush()
    with _STDERR_LOCK, tempfile.TemporaryFile() as capture:
        saved = os.dup(2)
        os.dup2(capture.fileno(), 2)
        try:
            yield captured
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            capture.seek(0)
            captured.text = capture.read().decode("utf-8", "replace")


def read_rgb(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a colour image and its alpha mask.

    Parameters
    ----------
    path : str or Path
        PNG or JPG; grey, RGB or RGBA; 8 or 16 bit.

    Returns
    -------
    rgb : ndarray, shape (H, W, 3), uint8
        RGB channel order.
    alpha_mask : ndarray of bool, shape (H, W), or None
        ``alpha > 127`` when the image has an alpha channel that is not fully opaque, else None.
    """
    path = existing_file(path, "RGB")
    if path.suffix.lower() not in RGB_SUFFIXES:
        raise DatrInputError(f"RGB must be one of {', '.join(RGB_SUFFIXES)}, got '{path.suffix}'", path)
    image = _imread(path, "RGB")
    if image.dtype == np.uint16:
        image = (image // 257).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise DatrInputError(f"RGB must be 8- or 16-bit, got {image.dtype}", path)
    if image.ndim == 2:
        image = image[:, :, None]
    channels = image.shape[2]
    alpha_mask = None
    if channels == 4:
        alpha = image[:, :, 3]
        if alpha.min() < 255:
            alpha_mask = alpha > 127
        bgr = image[:, :, :3]
    elif channels == 3:
        bgr = image
    elif channels == 1:
        bgr = np.repeat(image, 3, axis=2)
    else:
        raise DatrInputError(f"RGB has {channels} channels; expected 1, 3 or 4", path)
    return np.ascontiguousarray(bgr[:, :, ::-1]), alpha_mask


def read_depth(path: str | Path, *, depth_scale_m: float = 0.001) -> np.ndarray:
    """Read a depth image as float32 metres with NaN for invalid pixels.

    Parameters
    ----------
    path : str or Path
        ``.png`` (16-bit unsigned integers), ``.npy`` (floating point, metres) or ``.exr``
        (floating point, metres; needs an OpenCV build with OpenEXR).
    depth_scale_m : float
        Metres per unit of a PNG (0.001: millimetres). Ignored for NPY and EXR, which are metres.

    Returns
    -------
    depth_m : ndarray, shape (H, W), float32
        0, NaN, inf and negative values become NaN.

    Raises
    ------
    DatrInputError
        Missing or unreadable file, an unknown format or unit (8-bit PNG, integer NPY), a
        multi-channel image, or no valid pixel at all.
    """
    path = existing_file(path, "depth")
    suffix = path.suffix.lower()
    if suffix == ".png":
        raw = _imread(path, "depth")
        if raw.dtype != np.uint16:
            raise DatrInputError(
                f"depth PNG must be 16-bit (units of {depth_scale_m} m); got {raw.dtype}, whose unit is unknown", path
            )
        depth = raw.astype(np.float32) * np.float32(depth_scale_m)
    elif suffix == ".npy":
        try:
            raw = np.load(path, allow_pickle=False)
        except Exception as error:  # a corrupt header, a truncated or empty body, pickled objects
            raise DatrInputError(f"cannot read the depth NPY ({type(error).__name__}: {error})", path) from None
        if not isinstance(raw, np.ndarray):
            raise DatrInputError("the depth NPY holds an archive, not one array", path)
        if not np.issubdtype(raw.dtype, np.floating):
            raise DatrInputError(f"depth NPY must hold floating-point metres; {raw.dtype} has an unknown unit", path)
        depth = raw.astype(np.float32)
    elif suffix == ".exr":
        import cv2

        if not cv2.haveImageReader(str(path)):
            raise DatrInputError(
                "this OpenCV build cannot read EXR (no OpenEXR); save depth as 16-bit PNG (mm) or float32 NPY (m)", path
            )
        depth = _imread(path, "depth").astype(np.float32)
    else:
        raise DatrInputError(
            f"depth must be one of {', '.join(DEPTH_SUFFIXES)}, got '{path.suffix}' (unknown unit)", path
        )
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[:, :, 0]
    if depth.ndim != 2:
        raise DatrInputError(f"depth must be a single-channel image, got shape {depth.shape}", path)
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.float32(np.nan)).astype(np.float32)
    if not np.isfinite(depth).any():
        raise DatrInputError("depth has no valid pixel (all 0, NaN or inf)", path)
    median = float(np.nanmedian(depth))
    low, high = ZED_MEDIAN_DEPTH_M
    if not low <= median <= high:
        cause = (
            f"is the camera's depth_scale ({depth_scale_m:g} m per unit) right? 16-bit millimetre PNGs take 0.001"
            if suffix == ".png"
            else "depth NPY and EXR files must hold metres (this one is likely in "
            + ("millimetres)" if median > high else "another unit)")
        )
        raise DatrInputError(
            f"median depth {median:.3g} m is implausible for a ZED frame ({low:g}-{high:g} m): {cause}", path
        )
    return depth
