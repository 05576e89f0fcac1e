"""Which tree is the target: trunk candidates in the ground band, scored, with a word when unsure.

A raw frame holds the target, its neighbours in the row, trellis posts and the rows behind. Every
structure standing on the ground crosses the band ``band_m`` above the ground plane; there the
stage finds the **candidates** (:func:`find_candidates`): connected vertical structures of that
band with depth in ``depth_range_m``, split where the depth jumps (a trunk in front of another).
Each candidate is measured at its own depth (:func:`measure_candidate`): its width in the band,
and, followed up the image, how its width changes with height and how straight its axis is.

A trellis post is a straight cylinder: its width stays what it is in the band (a trunk tapers,
swells at a graft union and widens where branches leave), its axis does not wander, and it is
wider than young trunks. :func:`post_likeness` turns those measurements into a number in [0, 1].
The target is the candidate with the best score (:func:`choose_target`): how trunk-like it is
times how near it stands to where the target is expected (the middle column of a capture view,
or a position the caller knows: a click, a row position). When the runner-up scores within
``ambiguity_ratio`` of the best, the choice is ``ambiguous`` and says so.

A click (``click_px``) decides: the candidate nearest the click's column at its depth, or, when
none stands within ``click_reach_m``, a candidate made at the click.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from datr_tools.config import Config, check_range
from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera
from datr_tools.mask.ground import height_above_plane
from datr_tools.mask.stage import StageResult

AUTOMATIC = "automatic"
CLICKED = "click"
EXPECTED = "expected position"
NO_CANDIDATE = "no trunk in the ground band"


@dataclass(frozen=True)
class LowestStructureConfig(Config):
    """The target without a ground plane (a frame with its own mask, a frame that shows no ground):
    the peak of the column profile of the lowest part of the mask's vertical structures.

    Attributes
    ----------
    rows_fraction : float
        Trunks are looked for in the lowest part of the mask (this fraction of its height).
    min_peak_fraction : float
        A column-profile peak is a trunk when it reaches this fraction of the highest peak.
    smoothing_m : float
        Width (metres at the tree's depth) of the window that smooths the column profile.
    min_run_m : float
        Only vertical runs of the mask at least this long can be trunks.
    max_gap_m : float
        Gaps bridged along a trunk's vertical run (:func:`trunk_run_bottom`).
    """

    rows_fraction: float = 0.2
    min_peak_fraction: float = 0.3
    smoothing_m: float = 0.08
    min_run_m: float = 0.15
    max_gap_m: float = 0.05


@dataclass(frozen=True)
class TargetConfig(Config):
    """How the target tree is found.

    Attributes
    ----------
    band_m : (float, float)
        Heights above the ground plane (metres) where trunks are looked for.
    depth_range_m : (float, float)
        Depths (metres) a trunk of the row in front of the camera can have.
    min_band_fraction : float
        A candidate spans at least this fraction of the band's height.
    min_width_m, max_width_m : float
        Candidates narrower (a stake, a weed) or wider (a wall) than this are not structures of
        interest.
    depth_step_m : float
        Neighbouring pixels whose depths differ by more than this belong to different structures.
    profile_heights_m : (float, float)
        The candidate is followed up the image from the band's top to this range of heights to
        measure its width profile and straightness.
    profile_step_m : float
        Height step of the width profile.
    depth_tolerance_m : float
        Pixels within this of the candidate's depth belong to it when following it up.
    expected_column_fraction : float
        Where the target is expected without other knowledge: this fraction of the image width
        (0.5: the middle column, the robot abeam of the tree).
    position_sigma_m : float
        How far (sideways, metres at the candidate's depth) the target may stand from where it
        is expected before its score halves about twice (a Gaussian's sigma).
    ambiguity_ratio : float
        The choice is ambiguous when the runner-up's score is at least this fraction of the best.
    click_px : (int, int) or None
        A user's click on the target's trunk, (x, y) = (column, row) in image pixels.
    click_reach_m : float
        A candidate within this sideways distance of a click is the clicked tree.
    max_trunk_width_m : float
        A candidate wider than this in the band is a post whatever its shape (young tall-spindle
        trunks are 2.5-6 cm, trellis posts 8-15 cm; raise it for older orchards).
    drop_px : tuple of (int, int)
        Clicks on regions of the mask to drop, (x, y) pixels (:func:`datr_tools.mask.cleanup.drop_regions`).
    expected_px : (int, int) or None
        Where the target's trunk is expected, (x, y) pixels (a row pass's finding); it replaces
        ``expected_column_fraction``.
    lowest : LowestStructureConfig
        The target of a frame without a ground plane.
    """

    band_m: tuple[float, float] = (0.12, 0.45)
    depth_range_m: tuple[float, float] = (0.5, 2.6)
    min_band_fraction: float = 0.5
    min_width_m: float = 0.008
    max_width_m: float = 0.3
    depth_step_m: float = 0.05
    profile_heights_m: tuple[float, float] = (0.45, 1.5)
    profile_step_m: float = 0.05
    depth_tolerance_m: float = 0.12
    expected_column_fraction: float = 0.5
    position_sigma_m: float = 0.25
    ambiguity_ratio: float = 0.5
    click_px: tuple[int, int] | None = None
    click_reach_m: float = 0.15
    max_trunk_width_m: float = 0.085
    drop_px: tuple[tuple[int, int], ...] = ()
    expected_px: tuple[int, int] | None = None
    lowest: LowestStructureConfig = field(default_factory=LowestStructureConfig)

    def __post_init__(self):
        for name in ("band_m", "depth_range_m", "profile_heights_m"):
            low, high = getattr(self, name)
            if not 0 <= low < high:
                raise DatrInputError(f"TargetConfig '{name}' must be (low, high) with 0 <= low < high")
        check_range(self, "min_band_fraction", low=0, high=1, low_open=True)
        check_range(self, "min_width_m", low=0)
        check_range(self, "max_width_m", low=0, low_open=True)
        check_range(self, "depth_step_m", low=0, low_open=True)
        check_range(self, "profile_step_m", low=0, low_open=True)
        check_range(self, "depth_tolerance_m", low=0, low_open=True)
        check_range(self, "expected_column_fraction", low=0, high=1)
        check_range(self, "position_sigma_m", low=0, low_open=True)
        check_range(self, "ambiguity_ratio", low=0, high=1, low_open=True)
        check_range(self, "click_reach_m", low=0, low_open=True)
        check_range(self, "max_trunk_width_m", low=0, low_open=True)
        for name, point in (
            ("click_px", self.click_px),
            ("expected_px", self.expected_px),
            *(("drop_px", p) for p in self.drop_px),
        ):
            if point is not None and (len(point) != 2 or any(int(v) != v or v < 0 for v in point)):
                raise DatrInputError(f"TargetConfig '{name}' must be (x, y) non-negative pixels, got {point}")


@dataclass(frozen=True)
class TrunkCandidate:
    """A structure standing on the ground: a trunk, a post, a neighbour's trunk.

    Attributes
    ----------
    column_px : int
        Its middle column in the band.
    base_row_px, top_row_px : int
        The band's lowest and highest rows on it (about ``band_m`` above the ground).
    foot_row_px : int
        The lowest row of the structure itself, where it meets the ground.
    anchor_px : (int, int)
        (row, column) of its axis halfway up the band: where the segmenter is told the target stands.
    depth_m : float
        Median depth of its band pixels.
    width_m : float
        Median width of its rows in the band (metres at its depth; stereo edge loss makes it read
        a few millimetres less than the silhouette).
    width_ratio : float
        Median width between ``profile_heights_m`` over its width in the band (a post: about 1;
        a tapering trunk less, a branching one more).
    width_spread : float
        Relative spread (interquartile range over median) of those widths.
    axis_wander_m : float
        Standard deviation of its axis' sideways position up the profile (a post: about 0).
    followed_m : float
        How far above the band it could be followed.
    post_likeness : float
        In [0, 1] (:func:`post_likeness`).
    score : float
        Trunk-likeness times nearness to where the target is expected (:func:`choose_target`).
    """

    column_px: int
    base_row_px: int
    top_row_px: int
    foot_row_px: int
    anchor_px: tuple[int, int]
    depth_m: float
    width_m: float
    width_ratio: float = float("nan")
    width_spread: float = float("nan")
    axis_wander_m: float = float("nan")
    followed_m: float = 0.0
    post_likeness: float = 0.0
    score: float = 0.0

    def to_dict(self) -> dict:
        return {
            "column_px": self.column_px,
            "base_row_px": self.base_row_px,
            "top_row_px": self.top_row_px,
            "foot_row_px": self.foot_row_px,
            "anchor_px": list(self.anchor_px),
            "depth_m": round(self.depth_m, 4),
            "width_m": round(self.width_m, 4),
            "width_ratio": _rounded(self.width_ratio),
            "width_spread": _rounded(self.width_spread),
            "axis_wander_m": _rounded(self.axis_wander_m),
            "followed_m": round(self.followed_m, 3),
            "post_likeness": round(self.post_likeness, 3),
            "score": round(self.score, 4),
        }


def _rounded(value: float) -> float | None:
    return round(float(value), 4) if np.isfinite(value) else None


@dataclass(frozen=True)
class TargetChoice:
    """The stage's decision: every candidate, the chosen one, how it was chosen and how sure.

    Attributes
    ----------
    candidates : tuple of TrunkCandidate
        Left to right.
    index : int or None
        The chosen candidate (None: no candidate, the frame has no trunk in the ground band).
    source : str
        ``"automatic"``, ``"click"`` or ``"expected position"``.
    ambiguous : bool
        The runner-up scored within ``ambiguity_ratio`` of the chosen one.
    reasons : tuple of str
        Why the choice is unsure (empty when it is not).
    run_bottom_px : int or None
        On a frame with one tree (its own mask), the bottom of the target trunk's own vertical
        run (:func:`trunk_run_bottom`): a second guess at its foot for the tree frame.
    """

    candidates: tuple[TrunkCandidate, ...]
    index: int | None
    source: str
    ambiguous: bool = False
    reasons: tuple[str, ...] = field(default_factory=tuple)
    run_bottom_px: int | None = None

    @property
    def target(self) -> TrunkCandidate | None:
        return None if self.index is None else self.candidates[self.index]

    def to_dict(self) -> dict:
        return {
            "index": self.index,
            "source": self.source,
            "ambiguous": self.ambiguous,
            "reasons": list(self.reasons),
            "run_bottom_px": self.run_bottom_px,
            "candidates": [candidate.to_dict() for candidate in self.candidates],
        }


def band_pixels(
    depth_m: np.ndarray, camera: Camera, plane: np.ndarray, *, config: TargetConfig = TargetConfig()
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of the ground band (bool, shape (H, W)) and every pixel's height above the plane (m, NaN without depth)."""
    heights = height_above_plane(depth_m, camera, plane)
    low, high = config.band_m
    near, far = config.depth_range_m
    with np.errstate(invalid="ignore"):
        band = (depth_m >= near) & (depth_m <= far) & (heights >= low) & (heights <= high)
    return band, heights


def _split_at_depth_jumps(band: np.ndarray, depth_m: np.ndarray, step_m: float) -> np.ndarray:
    """The band without the farther pixel of every horizontally adjacent pair whose depths differ by more than
    ``step_m`` (a trunk in front of another stays whole, the one behind loses its edge column)."""
    depth = np.where(band, depth_m, np.nan)
    with np.errstate(invalid="ignore"):
        left, right = depth[:, :-1], depth[:, 1:]
        jump = np.abs(right - left) > step_m
    edge = np.zeros(band.shape, bool)
    edge[:, 1:] |= jump & (right > left)
    edge[:, :-1] |= jump & (left > right)
    return band & ~edge


def _band_height_px(config: TargetConfig, camera: Camera, depth_m: float) -> float:
    """Height in pixels of the ground band on a vertical structure at ``depth_m``."""
    return (config.band_m[1] - config.band_m[0]) * camera.fy / depth_m


def find_candidates(
    depth_m: np.ndarray, camera: Camera, plane: np.ndarray, *, config: TargetConfig = TargetConfig()
) -> list[TrunkCandidate]:
    """Structures standing on the ground: vertical runs through the ground band (see the module notes).

    Parameters
    ----------
    depth_m : ndarray, shape (H, W), float
        Metric depth, NaN where invalid.
    camera : Camera
    plane : ndarray, shape (4,)
        The ground plane in the camera frame (upward unit normal).

    Returns
    -------
    list of TrunkCandidate
        Left to right, measured in the band only (:func:`measure_candidate` adds the profile).
    """
    import cv2

    band, heights = band_pixels(depth_m, camera, plane, config=config)
    split = _split_at_depth_jumps(band, depth_m, config.depth_step_m)
    # the shortest vertical run kept: a fraction of the band on a trunk at the far end of the range
    shortest = max(3, int(0.5 * config.min_band_fraction * _band_height_px(config, camera, config.depth_range_m[1])))
    line = np.ones((shortest | 1, 1), np.uint8)  # odd: an even kernel's opening shifts by a pixel
    vertical = cv2.morphologyEx(split.astype(np.uint8), cv2.MORPH_OPEN, line)
    count, labels = cv2.connectedComponents(vertical, connectivity=8)
    rows, cols = np.nonzero(labels)
    order = np.argsort(labels[rows, cols], kind="stable")
    pieces = np.split(order, np.cumsum(np.bincount(labels[rows, cols], minlength=count)[1:])[:-1])
    groups = _stacked_groups([(rows[p], cols[p]) for p in pieces], depth_m, camera, config)
    candidates = [_group_candidate(r, c, depth_m, heights, camera, config) for r, c in groups]
    return sorted((c for c in candidates if c is not None), key=lambda c: c.column_px)


def _stacked_groups(
    pieces: list[tuple[np.ndarray, np.ndarray]], depth_m: np.ndarray, camera: Camera, config: TargetConfig
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Join pieces one above the other at one depth whose columns overlap (a trunk the branch in
    front of it cuts in two): (rows, columns) of each group."""
    spans = [(np.median(depth_m[r, c]), c.min(), c.max()) for r, c in pieces]
    parent = list(range(len(pieces)))

    def root(k: int) -> int:
        while parent[k] != k:
            k = parent[k]
        return k

    for i, (depth_i, low_i, high_i) in enumerate(spans):
        for j in range(i):
            depth_j, low_j, high_j = spans[j]
            if abs(depth_i - depth_j) <= config.depth_step_m and low_i <= high_j and low_j <= high_i:
                parent[root(i)] = root(j)
    groups: dict[int, list[int]] = {}
    for k in range(len(pieces)):
        groups.setdefault(root(k), []).append(k)
    return [
        (np.concatenate([pieces[k][0] for k in ks]), np.concatenate([pieces[k][1] for k in ks]))
        for ks in groups.values()
    ]


def _standing_part(
    rows: np.ndarray, cols: np.ndarray, depth_m: np.ndarray, heights_m: np.ndarray, config: TargetConfig
) -> tuple[np.ndarray, np.ndarray]:
    """The pixels of a group at the depth of its part that stands up through the band.

    A branch hanging down from the trunk and coming towards the camera crosses the band at a
    nearly constant height, and in the image it joins the trunk it hangs from; a trunk spans the
    band's heights at one depth, and a trunk is wider than a twig behind it. Of the group's depth
    bins (``depth_step_m`` wide) the one with the most pixels times the range of heights they
    span gives the depth. When the median depth of the whole group lies within
    ``depth_tolerance_m`` of it, the group is one structure and is returned whole; otherwise its
    pixels within ``depth_tolerance_m`` of that depth are (rows, columns)."""
    depth = depth_m[rows, cols]
    bins = np.floor((depth - depth.min()) / config.depth_step_m).astype(int)
    standing_mass = np.zeros(bins.max() + 1)
    for k in np.unique(bins):
        in_bin = heights_m[rows[bins == k], cols[bins == k]]
        if len(in_bin) >= 5:
            standing_mass[k] = len(in_bin) * (np.percentile(in_bin, 95) - np.percentile(in_bin, 5))
    standing = float(np.median(depth[bins == int(np.argmax(standing_mass))]))
    if abs(float(np.median(depth)) - standing) <= config.depth_tolerance_m:
        return rows, cols
    keep = np.abs(depth - standing) <= config.depth_tolerance_m
    return rows[keep], cols[keep]


def _group_candidate(
    rows: np.ndarray, cols: np.ndarray, depth_m: np.ndarray, heights_m: np.ndarray, camera: Camera, config: TargetConfig
) -> TrunkCandidate | None:
    """The candidate of one group: from its standing part (:func:`_standing_part`), or from all of
    it when that part is too short a run to be one (a thin trunk whose depth scatters)."""
    standing_rows, standing_cols = _standing_part(rows, cols, depth_m, heights_m, config)
    candidate = _band_candidate(standing_rows, standing_cols, depth_m, camera, config)
    if candidate is None and len(standing_rows) < len(rows):
        return _band_candidate(rows, cols, depth_m, camera, config)
    return candidate


def _band_candidate(
    rows: np.ndarray, cols: np.ndarray, depth_m: np.ndarray, camera: Camera, config: TargetConfig
) -> TrunkCandidate | None:
    """A candidate from the pixels of one structure in the band, or None when it spans too little
    of the band or is too narrow or wide."""
    depth = float(np.median(depth_m[rows, cols]))
    top, bottom = int(rows.min()), int(rows.max())
    if bottom - top + 1 < config.min_band_fraction * _band_height_px(config, camera, depth):
        return None
    per_row = np.bincount(rows - top)
    occupied = np.flatnonzero(per_row > 0)
    width = float(np.median(per_row[occupied])) * depth / camera.fx
    if not config.min_width_m <= width <= config.max_width_m:
        return None
    centres = np.bincount(rows - top, weights=cols)[occupied] / per_row[occupied]
    middle_row = (top + bottom) // 2
    return TrunkCandidate(
        column_px=int(round(np.median(centres))),
        base_row_px=bottom,
        top_row_px=top,
        foot_row_px=bottom,
        anchor_px=(middle_row, int(round(np.interp(middle_row - top, occupied, centres)))),
        depth_m=depth,
        width_m=width,
    )


def _run_around(row: np.ndarray, centre: int, reach: int) -> tuple[int, int] | None:
    """(first, last) column of the run of True in ``row`` that holds ``centre`` or, failing
    that, its nearest True pixel within ``reach``; None when there is none."""
    low, high = max(0, centre - reach), min(len(row), centre + reach + 1)
    hits = np.flatnonzero(row[low:high])
    if hits.size == 0:
        return None
    start = low + int(hits[np.argmin(np.abs(hits + low - centre))])
    gaps = np.flatnonzero(~row)
    left = gaps[gaps < start]
    right = gaps[gaps > start]
    return (int(left[-1]) + 1 if left.size else 0), (int(right[0]) - 1 if right.size else len(row) - 1)


def follow_up(
    candidate: TrunkCandidate, depth_m: np.ndarray, heights_m: np.ndarray, camera: Camera, config: TargetConfig
) -> np.ndarray:
    """Follow a candidate up the image from the top of the band.

    Row by row, the run of pixels at the candidate's depth (within ``depth_tolerance_m``; holes of
    a few pixels closed) that holds its axis; the axis moves to the run's middle. It stops after
    a gap of 5 cm without such a run or above ``profile_heights_m[1]``.

    Returns
    -------
    ndarray, shape (N, 3)
        Height above the ground (m), width (m) and axis column (px) of each row followed.
    """
    import cv2

    metres_per_px = candidate.depth_m / camera.fx
    with np.errstate(invalid="ignore"):
        near = np.abs(depth_m - candidate.depth_m) <= config.depth_tolerance_m
    hole = max(1, int(round(0.004 / metres_per_px)))
    near = cv2.morphologyEx(near.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((1, 2 * hole + 1), np.uint8)).astype(bool)
    centre, missed, rows = candidate.anchor_px[1], 0, []
    max_missed = max(2, int(round(0.05 / metres_per_px)))
    reach = max(2, int(round(candidate.width_m / metres_per_px)))
    for row in range(candidate.top_row_px, -1, -1):
        run = _run_around(near[row], centre, reach)
        if run is None:
            missed += 1
            if missed > max_missed:
                break
            continue
        missed = 0
        height = float(np.nanmedian(heights_m[row, run[0] : run[1] + 1]))
        if height > config.profile_heights_m[1]:
            break
        centre = (run[0] + run[1]) // 2
        rows.append((height, (run[1] - run[0] + 1) * metres_per_px, centre))
    return np.array(rows, dtype=np.float64).reshape(-1, 3)


def foot_row(candidate: TrunkCandidate, heights_m: np.ndarray, *, min_height_m: float = 0.03) -> int:
    """The lowest row of a candidate: down its axis from the band while its pixels stand at least
    ``min_height_m`` above the ground (the ground stage's threshold); rows without depth are passed."""
    column = candidate.column_px
    below = heights_m[candidate.base_row_px :, column]
    on_ground = np.flatnonzero(below < min_height_m)  # NaN (no depth) compares False: passed
    return candidate.base_row_px + (int(on_ground[0]) - 1 if on_ground.size else len(below) - 1)


def measure_candidate(
    candidate: TrunkCandidate, depth_m: np.ndarray, heights_m: np.ndarray, camera: Camera, *, config: TargetConfig
) -> TrunkCandidate:
    """The candidate with its profile measured: width ratio and spread, axis wander, height followed."""
    candidate = replace(candidate, foot_row_px=foot_row(candidate, heights_m))
    profile = follow_up(candidate, depth_m, heights_m, camera, config)
    low = config.profile_heights_m[0]
    upper = profile[profile[:, 0] >= low] if len(profile) else profile
    followed = float(profile[:, 0].max() - config.band_m[1]) if len(profile) else 0.0
    if len(upper) < 5:
        return replace(candidate, followed_m=max(followed, 0.0))
    widths = upper[:, 1]
    quartiles = np.percentile(widths, [25, 50, 75])
    lateral_m = upper[:, 2] * candidate.depth_m / camera.fx
    trend = np.polyval(np.polyfit(upper[:, 0], lateral_m, 1), upper[:, 0])
    return replace(
        candidate,
        width_ratio=float(quartiles[1] / candidate.width_m),
        width_spread=float((quartiles[2] - quartiles[0]) / quartiles[1]),
        axis_wander_m=float(np.std(lateral_m - trend)),
        followed_m=max(followed, 0.0),
    )


# A trellis post's width varies by under a tenth of itself up the profile, its axis by under a
# centimetre, it is wider than most trunks and it stands taller than the profile; a trunk tapers,
# swells and branches (each threshold a soft step of the given width; measured on the data
# engine's posts and trunks, docs/masking.md "Target choice").
POST_MAX_WIDTH_SPREAD, POST_WIDTH_SPREAD_STEP = 0.10, 0.02
POST_MAX_AXIS_WANDER_M, POST_AXIS_WANDER_STEP_M = 0.02, 0.005
POST_MIN_WIDTH_M, POST_WIDTH_STEP_M = 0.06, 0.01
POST_MIN_FOLLOWED_M = 0.5
# A candidate followed less than this above the band is a low branch or a weed, not a trunk.
TRUNK_MIN_FOLLOWED_M = 0.25
# Candidates nearer than this (sideways and in depth) are parts of one structure when judging ambiguity.
SAME_STRUCTURE_M = 0.15


def _soft_step(value: float, threshold: float, width: float) -> float:
    """Near 1 well above ``threshold``, near 0 well below (a logistic step ``width`` wide)."""
    return float(1.0 / (1.0 + np.exp(-(value - threshold) / width)))


def post_likeness(candidate: TrunkCandidate, *, max_trunk_width_m: float = 0.085) -> float:
    """How much a measured candidate looks like a trellis post rather than a trunk, in [0, 1].

    Uniform width, a straight axis and a tall straight run make a post (width above
    ``POST_MIN_WIDTH_M`` adds to it); so does a width in the band beyond ``max_trunk_width_m``
    (metres) whatever its shape (a post half hidden behind branches). A candidate whose profile
    could not be measured scores by its width alone.
    """
    too_wide = (
        _soft_step(candidate.width_m, max_trunk_width_m, POST_WIDTH_STEP_M / 2)
        if np.isfinite(candidate.width_m)
        else 0.0
    )
    if not np.isfinite(candidate.width_spread) or candidate.followed_m < POST_MIN_FOLLOWED_M:
        return too_wide
    uniform = _soft_step(-candidate.width_spread, -POST_MAX_WIDTH_SPREAD, POST_WIDTH_SPREAD_STEP)
    straight = _soft_step(-candidate.axis_wander_m, -POST_MAX_AXIS_WANDER_M, POST_AXIS_WANDER_STEP_M)
    wide = _soft_step(candidate.width_m, POST_MIN_WIDTH_M, POST_WIDTH_STEP_M)
    shaped = uniform * straight * (0.5 + 0.5 * wide)
    return 1.0 - (1.0 - shaped) * (1.0 - too_wide)


def trunk_likeness(candidate: TrunkCandidate) -> float:
    """How much a measured candidate looks like a trunk, in [0, 1]: not a post, and followed up
    at least ``TRUNK_MIN_FOLLOWED_M`` (a low branch or a weed in the band is not)."""
    return (1.0 - candidate.post_likeness) * min(1.0, candidate.followed_m / TRUNK_MIN_FOLLOWED_M)


def expected_column(camera: Camera, config: TargetConfig) -> float:
    """The column (px) where the target is expected: ``expected_px``, else ``expected_column_fraction``."""
    if config.expected_px is not None:
        return float(config.expected_px[0])
    return config.expected_column_fraction * (camera.width - 1)


def _position_weight(candidate: TrunkCandidate, column_px: float, camera: Camera, sigma_m: float) -> float:
    offset_m = (candidate.column_px - column_px) * candidate.depth_m / camera.fx
    return float(np.exp(-0.5 * (offset_m / sigma_m) ** 2))


def _distinct(a: TrunkCandidate, b: TrunkCandidate, camera: Camera) -> bool:
    sideways_m = abs(a.column_px - b.column_px) * min(a.depth_m, b.depth_m) / camera.fx
    return sideways_m > SAME_STRUCTURE_M or abs(a.depth_m - b.depth_m) > SAME_STRUCTURE_M


def choose_target(
    candidates: list[TrunkCandidate], depth_m: np.ndarray, camera: Camera, *, config: TargetConfig = TargetConfig()
) -> TargetChoice:
    """Score measured candidates and choose the target (see the module notes).

    Parameters
    ----------
    candidates : list of TrunkCandidate
        Measured (:func:`measure_candidate`), left to right.
    depth_m : ndarray, shape (H, W), float
        Metric depth, NaN where invalid (the depth of a click that finds no candidate).
    camera : Camera

    Returns
    -------
    TargetChoice
        With each candidate's ``post_likeness`` and ``score`` filled in.
    """
    if config.click_px is not None:
        return _clicked(candidates, depth_m, camera, config)
    column = expected_column(camera, config)
    scored = []
    for candidate in candidates:
        likeness = post_likeness(candidate, max_trunk_width_m=config.max_trunk_width_m)
        with_likeness = replace(candidate, post_likeness=likeness)
        weight = _position_weight(with_likeness, column, camera, config.position_sigma_m)
        scored.append(replace(with_likeness, score=trunk_likeness(with_likeness) * weight))
    source = EXPECTED if config.expected_px is not None else AUTOMATIC
    if not scored:
        return TargetChoice((), None, source, ambiguous=False, reasons=(NO_CANDIDATE,))
    best = int(np.argmax([c.score for c in scored]))
    return TargetChoice(tuple(scored), best, source, *_doubts(scored, best, camera, config))


def _doubts(
    scored: list[TrunkCandidate], best: int, camera: Camera, config: TargetConfig
) -> tuple[bool, tuple[str, ...]]:
    """(ambiguous, reasons) of a choice."""
    chosen = scored[best]
    rivals = [c for k, c in enumerate(scored) if k != best and _distinct(c, chosen, camera)]
    reasons = []
    runner_up = max(rivals, key=lambda c: c.score, default=None)
    ambiguous = runner_up is not None and runner_up.score >= config.ambiguity_ratio * chosen.score
    if ambiguous and runner_up is not None:
        sideways_cm = (runner_up.column_px - chosen.column_px) * chosen.depth_m / camera.fx * 100
        reasons.append(
            f"a second trunk {sideways_cm:+.0f} cm sideways scores {runner_up.score / chosen.score:.2f} of the chosen"
        )
    if chosen.post_likeness >= 0.5:
        reasons.append(f"the chosen trunk looks like a post ({chosen.post_likeness:.2f})")
    if chosen.score < 0.1:
        reasons.append(f"the chosen trunk is far from where the target was expected (score {chosen.score:.2f})")
    return ambiguous, tuple(reasons)


def _clicked(
    candidates: list[TrunkCandidate], depth_m: np.ndarray, camera: Camera, config: TargetConfig
) -> TargetChoice:
    """The candidate a click designates, or a candidate made at the click."""
    assert config.click_px is not None
    x, y = config.click_px
    if not (0 <= x < camera.width and 0 <= y < camera.height):
        raise DatrInputError(f"the click ({x}, {y}) lies outside the {camera.width}x{camera.height} image")
    if candidates:
        sideways = [abs(c.column_px - x) * c.depth_m / camera.fx for c in candidates]
        nearest = int(np.argmin(sideways))
        if sideways[nearest] <= config.click_reach_m:
            return TargetChoice(tuple(candidates), nearest, CLICKED)
    return TargetChoice((*candidates, candidate_at(x, y, depth_m, camera)), len(candidates), CLICKED)


# A click's depth: the nearest structure in a window this wide around it.
CLICK_WINDOW_M = 0.03


def candidate_at(x: int, y: int, depth_m: np.ndarray, camera: Camera) -> TrunkCandidate:
    """A candidate standing where the user clicked (no trunk was found there): its depth is the
    nearest structure's within ``CLICK_WINDOW_M`` of the click (NaN without depth there); its
    width is not measured, and the segmenter is told the target stands at the click."""
    valid = depth_m[np.isfinite(depth_m)]
    reach = max(2, int(round(CLICK_WINDOW_M * camera.fx / (np.median(valid) if valid.size else 1.5))))
    window = depth_m[max(0, y - reach) : y + reach + 1, max(0, x - reach) : x + reach + 1]
    window = window[np.isfinite(window)]
    depth = float(np.median(window[window <= window.min() + 0.05])) if window.size else float("nan")
    return TrunkCandidate(
        column_px=int(x),
        base_row_px=int(y),
        top_row_px=int(y),
        foot_row_px=int(y),
        anchor_px=(int(y), int(x)),
        depth_m=depth,
        width_m=float("nan"),
    )


def find_trunks(
    mask: np.ndarray, pixels_per_m: float, *, config: LowestStructureConfig = LowestStructureConfig()
) -> tuple[int, list[int], int, int]:
    """Trunk columns: peaks of the column profile of the lowest part of the mask's vertical structures.

    Only vertical runs at least ``min_run_m`` long count (the mask opened with a vertical
    line — for finding trunks only, the mask itself is not opened), so specks of ground or
    horizontal branches near the bottom cannot pose as trunks.

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)
    pixels_per_m : float
        Image scale at the tree's distance.

    Returns
    -------
    target_column : int
        Column of the target trunk (the peak nearest the image centre).
    trunk_columns : list of int
        Columns of every trunk found (target included).
    lowest_row : int
        The lowest row of the mask's vertical structures (near the trunk base).
    band_top : int
        The top row of the band where the trunks were found (their bases lie within it).
    """
    import cv2
    from scipy import ndimage, signal

    run = max(3, int(round(config.min_run_m * pixels_per_m)))
    vertical = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((run, 1), np.uint8)).astype(bool)
    if vertical.any():
        mask = vertical
    rows = np.nonzero(mask.any(axis=1))[0]
    if rows.size == 0:
        return mask.shape[1] // 2, [mask.shape[1] // 2], mask.shape[0] - 1, mask.shape[0] - 1
    top, bottom = rows[0], rows[-1]
    band_top = int(bottom - config.rows_fraction * (bottom - top + 1))
    profile = mask[band_top : bottom + 1].sum(axis=0).astype(np.float64)
    window = max(3, int(round(config.smoothing_m * pixels_per_m)))
    profile = ndimage.uniform_filter1d(profile, window)
    peaks, _ = signal.find_peaks(profile, height=config.min_peak_fraction * profile.max(), distance=window)
    if peaks.size == 0:
        peaks = np.array([int(np.argmax(profile))])
    target = int(peaks[np.argmin(np.abs(peaks - (mask.shape[1] - 1) / 2))])
    return target, [int(p) for p in peaks], int(bottom), band_top


def trunk_run_bottom(
    mask: np.ndarray, column: int, pixels_per_m: float, *, config: LowestStructureConfig = LowestStructureConfig()
) -> int:
    """Lowest row of the trunk's own vertical run at ``column``: the foot as the image shows it
    when a branch drooping in front of the trunk reaches lower in the image than the foot.

    The longest run of rows holding vertical structure (as in :func:`find_trunks`) within the
    smoothing window of ``column``, gaps up to ``max_gap_m`` bridged, followed down in the
    mask itself (the vertical opening cuts a trunk where a branch crosses it) over half that width.
    """
    import cv2

    run = max(3, int(round(config.min_run_m * pixels_per_m)))
    window = max(3, int(round(config.smoothing_m * pixels_per_m)))
    gap = max(1, int(round(config.max_gap_m * pixels_per_m)))
    vertical = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((run, 1), np.uint8)).astype(bool)
    labels, lengths = _row_runs(vertical, column, window, gap)
    if lengths.size == 0:
        return mask.shape[0] - 1
    bottom = int(np.nonzero(labels == int(np.argmax(lengths)) + 1)[0][-1])
    unopened, _ = _row_runs(mask, column, window // 2, gap)
    return int(np.nonzero(unopened == unopened[bottom])[0][-1]) if unopened[bottom] else bottom


def _row_runs(mask: np.ndarray, column: int, width_px: int, max_gap_px: int) -> tuple[np.ndarray, np.ndarray]:
    """Runs of rows holding ``mask`` pixels in the band of columns ``column`` ± ``width_px``, gaps
    up to ``max_gap_px`` rows bridged: (label per row, 0 outside runs; length of each run)."""
    from scipy import ndimage

    occupied = mask[:, max(0, column - width_px) : column + width_px + 1].any(axis=1)
    bridged = ndimage.binary_closing(np.pad(occupied, max_gap_px), np.ones(max_gap_px + 1, bool))[
        max_gap_px:-max_gap_px
    ]
    labels, _ = ndimage.label(bridged)
    return labels, np.bincount(labels)[1:]


def lowest_structure_choice(
    mask: np.ndarray,
    depth_m: np.ndarray,
    camera: Camera,
    tree_depth_m: float,
    *,
    single_tree: bool,
    config: TargetConfig = TargetConfig(),
) -> TargetChoice:
    """The target of a frame without a ground plane: trunks are the column-profile peaks of the
    lowest vertical structures with depth (:func:`find_trunks`), the target the peak nearest the
    middle column (or a click); on a frame with one tree, ``run_bottom_px`` is its trunk's own
    vertical run's bottom.
    """
    structure = mask & np.isfinite(depth_m)
    pixels_per_m = camera.fx / tree_depth_m
    target, columns, lowest, band_top = find_trunks(structure, pixels_per_m, config=config.lowest)
    middle = (band_top + lowest) // 2
    candidates = [
        TrunkCandidate(
            column_px=column,
            base_row_px=lowest,
            top_row_px=band_top,
            foot_row_px=lowest,
            anchor_px=(middle, column),
            depth_m=tree_depth_m,
            width_m=float("nan"),
        )
        for column in columns
    ]
    if config.click_px is not None:
        choice = _clicked(candidates, depth_m, camera, config)
    else:
        choice = TargetChoice(tuple(candidates), columns.index(target), AUTOMATIC)
    if not single_tree:
        return choice
    assert choice.target is not None
    run_bottom = trunk_run_bottom(structure, choice.target.column_px, pixels_per_m, config=config.lowest)
    return replace(choice, run_bottom_px=run_bottom)


def find_target(
    depth_m: np.ndarray, camera: Camera, plane: np.ndarray, *, config: TargetConfig = TargetConfig()
) -> TargetChoice:
    """Candidates of a raw frame with a ground plane, measured, scored and chosen from.

    Parameters
    ----------
    depth_m : ndarray, shape (H, W), float
        Metric depth, NaN where invalid.
    camera : Camera
    plane : ndarray, shape (4,)
        The ground plane (camera frame, upward unit normal).

    Returns
    -------
    TargetChoice
    """
    _, heights = band_pixels(depth_m, camera, plane, config=config)
    candidates = [
        measure_candidate(candidate, depth_m, heights, camera, config=config)
        for candidate in find_candidates(depth_m, camera, plane, config=config)
    ]
    return choose_target(candidates, depth_m, camera, config=config)


def target_stage(frame, mask: np.ndarray, config: TargetConfig) -> StageResult:
    """The masking stage (:class:`~datr_tools.mask.context.MaskStage` contract): the target chosen
    from the ground band when the ground stage found a plane, else from the lowest structure.

    It removes no pixel. ``products``: ``target`` (the :class:`TargetChoice`), ``drop_px`` (the
    user's clicks on regions to drop, for the stage that makes the mask) and, when the target's
    depth is measured, ``tree_depth_m`` (the trunk's depth, for the stages after it).
    """
    plane = frame.measured.get("ground_plane")
    choice = None if plane is None else find_target(frame.depth_m, frame.camera, plane, config=config)
    if choice is None or choice.target is None:
        fallback = lowest_structure_choice(
            mask, frame.depth_m, frame.camera, frame.tree_depth_m, single_tree=frame.prior, config=config
        )
        reasons = choice.reasons if choice is not None else ()
        choice = replace(fallback, reasons=(*reasons, *fallback.reasons))
    products: dict = {"target": choice, "drop_px": config.drop_px}
    assert choice.target is not None
    if np.isfinite(choice.target.depth_m):
        products["tree_depth_m"] = choice.target.depth_m
    debug = None
    if frame.debug:
        where = band_pixels(frame.depth_m, frame.camera, plane, config=config)[0] if plane is not None else mask
        debug = {"trunk_search_region": where & np.isfinite(frame.depth_m)}
    return StageResult("target", mask, choice.to_dict(), debug, products)


def expected_from_capture_view(view, frame) -> tuple[int, int] | None:
    """Where a trajectory frame should see the target: the capture view's target stands on its
    middle column at the central tree's depth (:func:`~datr_tools.mask.distance.central_tree_depth`);
    that point, seen through both cameras' poses, in ``frame`` ((x, y) pixels), or None when it
    falls outside the frame or the capture view shows no depth in its middle.

    Parameters
    ----------
    view, frame : Capture
        The capture view and another frame of the same pass, both with camera poses (world frame).
    """
    from datr_tools.io.camera import transform_points
    from datr_tools.mask.distance import DistanceFilterConfig, central_tree_depth

    try:
        depth = central_tree_depth(view.depth_m, np.ones(view.shape, bool), config=DistanceFilterConfig())
    except DatrInputError:
        return None
    camera = view.camera
    ray = np.array([(camera.width - 1) / 2 - camera.cx, (camera.height - 1) / 2 - camera.cy, camera.fx]) / camera.fx
    world = transform_points(camera.pose, (ray * depth)[None])
    uv, z = frame.camera.project(world, world=True)
    x, y = int(round(uv[0, 0])), int(round(uv[0, 1]))
    inside = z[0] > 0 and 0 <= x < frame.camera.width and 0 <= y < frame.camera.height
    return (x, y) if inside else None


def with_trajectory_hint(frame, view):
    """A trajectory frame (Capture) told where to expect the target (:func:`expected_from_capture_view`),
    unless it already carries a hint."""
    from datr_tools.io.targets import TargetHint

    if frame.target_hint is not None:
        return frame
    expected = expected_from_capture_view(view, frame)
    return frame if expected is None else replace(frame, target_hint=TargetHint(expected_px=expected))
