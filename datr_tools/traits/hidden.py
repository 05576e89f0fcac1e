"""Primaries a cloud seen from one side cannot show, for clouds that come without a camera.

A cloud seen from one side (one pass of a mobile laser scanner, another project's single-view
reconstruction) lacks the primaries that leave the trunk away from the viewer: their bases lie
behind the trunk, and what shows of them is reached through a neighbouring primary, which the
skeleton then carries them on. On 30 of the data engine's trees (``real2sim``, seeds 7000-7029)
seen from one side at 2 m, without a camera, the extraction counts 0.876 of the true primaries,
with a standard deviation of 0.071 from tree to tree; sampled all round, 0.977
(``python benchmarks/eval_traits.py --trees 30 --mode real2sim --variants single_side,complete``).

Such a cloud shows itself by its trunk: the circles of the trunk's diameter profile cover much
less than a ring of it. There the whole tree's ``branch_count`` is estimated as the count
measured over the share a one-sided view finds; ``branch_count_seen`` keeps what was measured,
``branch_count_sd`` the tree-to-tree spread of that share, and the status says so. With a camera
the view's own models take over (the crown prior estimates what a cut frame and the view
missed), so nothing is estimated here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from datr_tools.config import Config, check_range
from datr_tools.traits.definitions import TreeTraits, WholeTree
from datr_tools.traits.trunk import TrunkFit


@dataclass(frozen=True)
class HiddenBranchConfig(Config):
    """How the primaries a one-sided cloud hides are estimated (see the module notes).

    Attributes
    ----------
    estimate : bool
        Estimate them (False: ``branch_count`` is the count measured, whatever the cloud).
    found_share : float
        Share of a tree's primaries a one-sided view's extraction counts ...
    found_share_sd : float
        ... and its standard deviation from tree to tree.
    max_one_sided_arc_deg : float
        A cloud whose trunk circles cover less than this arc around the trunk (the median over
        the diameter profile's heights) was seen from one side.
    """

    estimate: bool = True
    found_share: float = 0.876
    found_share_sd: float = 0.071
    max_one_sided_arc_deg: float = 270.0

    def __post_init__(self):
        check_range(self, "found_share", low=0, high=1, low_open=True)
        check_range(self, "found_share_sd", low=0)
        check_range(self, "max_one_sided_arc_deg", low=0, high=360)


def trunk_arc_deg(trunk: TrunkFit) -> float:
    """How far round the trunk the cloud reaches (deg): the median arc that the circles of the
    trunk's diameter profile cover around their centres (NaN where no height gave a circle)."""
    arcs = np.array([p.arc_coverage_deg for p in trunk.profile], dtype=float)
    arcs = arcs[np.isfinite(arcs) & (arcs > 0)]
    return float(np.median(arcs)) if arcs.size else float("nan")


def with_hidden_primaries(traits: TreeTraits, trunk: TrunkFit, config: HiddenBranchConfig) -> TreeTraits:
    """``traits`` with ``branch_count`` the whole tree's estimate when the cloud was seen from one
    side (a new object; unchanged otherwise, or when ``config.estimate`` is off).

    The estimate is the count measured over ``config.found_share``, rounded; its standard deviation
    (``whole.branch_count_sd``) follows from ``found_share_sd``; ``whole.branch_count_seen``
    keeps the count measured, and the status warns how many primaries were added."""
    arc = trunk_arc_deg(trunk)
    if not config.estimate or not np.isfinite(arc) or arc >= config.max_one_sided_arc_deg:
        return traits
    seen = int(traits.branch_count)
    estimate = int(round(seen / config.found_share))
    sd = seen * config.found_share_sd / config.found_share**2
    whole = WholeTree(
        tree_height_seen_m=traits.tree_height_m,
        branch_count_seen=seen,
        tree_height_sd_m=float("nan"),
        branch_count_sd=float(sd),
        crown_inferred=False,
    )
    warning = (
        f"branch_count estimated: the trunk is seen from one side ({arc:.0f} deg of it), so {estimate - seen} "
        f"primaries it hides are added to the {seen} measured (branch_count_seen), +- {sd:.1f}"
    )
    quality = traits.quality
    if quality is not None:
        quality = dataclasses.replace(quality, warnings=(*quality.warnings, warning))
    return dataclasses.replace(traits, branch_count=estimate, whole=whole, quality=quality)
