"""The data engine's random streams, named in one registry so that no two purposes draw the same numbers.

A stream is ``numpy.random.default_rng([seed, STREAMS[name]])`` (``[seed, id, frame]`` for a
per-frame stream): a tree seed with a stream id, so that the scene layout, the stereo noise and
the image noise of one tree are independent. The tree generator's own draws use the tree seed
alone (``default_rng(seed)``, whose entropy ``[seed]`` no named stream shares), so trees are the
same as in every earlier engine.

Until 2026-12-24 the engine numbered its streams by hand and three pairs collided (the stereo
model's edge draws used the scene layout's id 7 with the same tree seed on the capture view, its
strays the tree-only scene's 11, the release mask the row scene's 17), and per-frame streams were
``seed + 1000 * frame`` (stereo) and ``seed + frame`` (image noise, whose frame 0 repeated the
tree generator's stream). That numbering is kept as ``"legacy"`` for the frozen validation splits
(``val``, ``val2``), so that their frames stay what every earlier figure measured.
"""

from __future__ import annotations

import numpy as np

from datr_tools.errors import DatrInputError

STREAMS: dict[str, int] = {
    "capture_camera": 3,
    "stereo_noise": 5,
    "scene_layout": 7,
    "tree_only_scene": 11,
    "training_views": 13,
    "row_scene": 17,
    "row_positions": 23,
    "tree_realism": 29,
    "stereo_realism": 31,
    "stereo_strays": 37,
    "release_mask": 41,
    "sensor_noise": 43,
    "crown_training": 47,
    "crown_noise": 53,
}
LEGACY_IDS: dict[str, int] = {"stereo_realism": 7, "stereo_strays": 11, "release_mask": 17}
# How the legacy numbering told frames apart: the seed moved by this much per frame.
LEGACY_FRAME_STEP = {"stereo_noise": 1000, "stereo_realism": 1000, "stereo_strays": 1000, "sensor_noise": 1}
NUMBERINGS = ("named", "legacy")


def stream(name: str, seed: int, *, frame: int | None = None, numbering: str = "named") -> np.random.Generator:
    """The random generator of one named purpose.

    Parameters
    ----------
    name : str
        A key of :data:`STREAMS`.
    seed : int
        The tree (or scene, pass) seed, non-negative.
    frame : int, optional
        Frame index, for the streams drawn once per frame (stereo, image noise).
    numbering : {"named", "legacy"}
        ``"legacy"`` reproduces the engine's numbering before the registry (see the module notes).

    Returns
    -------
    numpy.random.Generator

    Examples
    --------
    >>> a = stream("scene_layout", 7).random()
    >>> b = stream("stereo_realism", 7, frame=0).random()
    >>> a != b
    True
    """
    if name not in STREAMS:
        raise DatrInputError(f"unknown random stream {name!r}: choose from {', '.join(sorted(STREAMS))}")
    if numbering not in NUMBERINGS:
        raise DatrInputError(f"random stream numbering must be one of {', '.join(NUMBERINGS)}, got {numbering!r}")
    seed = int(seed)
    if numbering == "legacy":
        moved = seed + LEGACY_FRAME_STEP.get(name, 0) * (frame or 0)
        if name == "sensor_noise":
            return np.random.default_rng(moved)
        return np.random.default_rng([moved, LEGACY_IDS.get(name, STREAMS[name])])
    entropy = [seed, STREAMS[name]] if frame is None else [seed, STREAMS[name], int(frame)]
    return np.random.default_rng(entropy)
