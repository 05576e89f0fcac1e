"""Quality flags of measured traits: what a user must know before using a tree's row.

:func:`assess_quality` turns the trunk measurement, the branches and the camera's view into a
:class:`~datr_tools.traits.definitions.TraitQuality`: ``height_truncated`` when the tree reaches
the frame's top edge (height and branch count are then lower bounds), the trunk's estimator,
uncertainty and junction flags, and warnings for implausible values. A tree with warnings gets
the status ``warn: <warnings>``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datr_tools.config import Config
from datr_tools.traits.definitions import TraitQuality
from datr_tools.traits.trunk import TrunkFit
from datr_tools.traits.view import CameraView


@dataclass(frozen=True)
class QualityConfig(Config):
    """When a measured tree gets a warning (:func:`assess_quality`).

    Attributes
    ----------
    top_margin_px : int
        A mask this close to the frame's top edge means the tree is cut by the frame.
    trunk_range_cm : tuple of float
        Plausible trunk diameters.
    crotch_range_deg : tuple of float
        Plausible crotch angles.
    max_trunk_uncertainty_cm : float
        A larger trunk uncertainty is a warning.
    max_estimator_difference_cm : float
        Silhouette and 3-D extent differing by more is a warning.
    """

    top_margin_px: int = 1
    trunk_range_cm: tuple[float, float] = (1.0, 15.0)
    crotch_range_deg: tuple[float, float] = (10.0, 150.0)
    max_trunk_uncertainty_cm: float = 0.5
    max_estimator_difference_cm: float = 0.8


def assess_quality(
    trunk: TrunkFit, branches: tuple, view: CameraView | None, config: QualityConfig = QualityConfig()
) -> TraitQuality:
    """The flags and warnings of a measured tree (see :class:`~datr_tools.traits.definitions.TraitQuality`)."""
    warnings = []
    truncated = None
    if view is not None and view.frame_known:
        truncated = view.top_margin_px() <= config.top_margin_px
        if truncated:
            warnings.append(
                "height_truncated: the tree reaches the frame's top edge (height and branch count are lower bounds)"
            )
    low, high = config.trunk_range_cm
    if not low <= trunk.diameter_cm <= high:
        warnings.append(f"trunk {trunk.diameter_cm:.1f} cm outside {low:g}-{high:g} cm")
    if trunk.uncertainty_cm > config.max_trunk_uncertainty_cm:
        warnings.append(f"trunk uncertainty {trunk.uncertainty_cm:.2f} cm")
    if trunk.interpolated:
        warnings.append("trunk interpolated (junction or swelling at 30 cm)")
    if abs(trunk.silhouette_3d_difference_cm) > config.max_estimator_difference_cm:
        warnings.append(f"trunk silhouette and 3-D extent differ by {trunk.silhouette_3d_difference_cm:+.1f} cm")
    capped = sum(b.basal_diameter_source == "capped" and b.counted for b in branches)
    if capped:
        warnings.append(f"{capped} primary branch(es) measured thicker than the trunk (set to its diameter)")
    low, high = config.crotch_range_deg
    odd = sum(not low <= b.crotch_angle_deg <= high for b in branches if b.counted and np.isfinite(b.crotch_angle_deg))
    if odd:
        warnings.append(f"{odd} crotch angle(s) outside {low:g}-{high:g} deg")
    return TraitQuality(
        height_truncated=truncated,
        trunk_uncertainty_cm=trunk.uncertainty_cm,
        trunk_estimator=trunk.estimator,
        trunk_arc_coverage_deg=trunk.arc_coverage_deg,
        trunk_silhouette_3d_difference_cm=trunk.silhouette_3d_difference_cm,
        trunk_junction_near=trunk.junction_near,
        trunk_interpolated=trunk.interpolated,
        warnings=tuple(warnings),
    )
