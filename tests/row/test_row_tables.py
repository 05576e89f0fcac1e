"""The row table's cross-check of the measured trunk, its summary sheet and the row picture."""

import json

import numpy as np
import pandas as pd

from datr_tools.row.find import TreeFindingConfig
from datr_tools.row.run import _with_trunk_check, row_figure, row_summary, trunk_offset_m


def test_the_measured_trunk_base_is_put_back_in_the_world_and_compared(tmp_path):
    pose = np.eye(4)
    pose[:3, 3] = [10.0, -1.4, 1.2]  # camera-to-world
    camera_to_tree = np.eye(4)
    camera_to_tree[:3, 3] = [-0.3, 1.2, -1.4]  # the tree frame's origin at (0.3, -1.2, 1.4) in the camera
    (tmp_path / "reconstruction.json").write_text(
        json.dumps({"camera_to_tree": camera_to_tree.tolist(), "camera_pose": pose.tolist()})
    )
    base_xy = np.array([10.3, -2.6])
    assert np.isclose(trunk_offset_m(tmp_path, base_xy), 0.0)
    assert np.isclose(trunk_offset_m(tmp_path, base_xy + [0.3, 0.4]), 0.5)
    assert np.isnan(trunk_offset_m(tmp_path / "missing", base_xy))


def test_a_trunk_measured_away_from_the_row_trunk_warns_and_nothing_else_changes():
    finding = TreeFindingConfig(max_trunk_offset_m=0.15)
    assert _with_trunk_check("ok", 0.51, finding).startswith(
        "warn: trunk_mismatch: the measured trunk base stands 0.51 m"
    )
    assert _with_trunk_check("warn: height_truncated: x", 0.51, finding).startswith("warn: height_truncated: x; trunk_")
    assert _with_trunk_check("ok", 0.05, finding) == "ok"
    assert _with_trunk_check("ok", float("nan"), finding) == "ok"
    assert _with_trunk_check("failed: mask: empty", 0.9, finding) == "failed: mask: empty"


def _table():
    return pd.DataFrame(
        {
            "tree_id": ["p_t000", "p_t001", "p_t002", "p_t003"],
            "position_m": [0.1, 1.0, 2.1, 3.0],
            "status": ["cut: start of the pass", "ok", "warn: trunk_mismatch: far", "failed: mask: empty"],
            "trunk_diameter_cm": [np.nan, 4.0, 6.0, np.nan],
            "trunk_diameter_uncertainty_cm": [np.nan, 0.2, 0.3, np.nan],
            "tree_height_m": [np.nan, 2.0, 2.5, np.nan],
            "branch_count": [np.nan, 10, 14, np.nan],
            "height_truncated": [np.nan, False, True, np.nan],
        }
    )


def test_the_summary_counts_each_status_and_describes_the_measured_trees():
    summary = row_summary(_table()).set_index("quantity")["value"]
    assert summary["trees found"] == 4 and summary["measured: ok"] == 1 and summary["measured: with warnings"] == 1
    assert summary["failed"] == 1 and summary["cut by the pass (not measured)"] == 1
    assert summary["measured with trunk_mismatch (traits suspect)"] == 1
    assert summary["trunk_diameter_cm mean"] == 5.0 and summary["trunk_diameter_cm max"] == 6.0
    assert np.isclose(summary["trunk spacing mean"], 2.9 / 3)


def test_the_row_picture_has_the_trunks_and_three_traits_along_the_row():
    import matplotlib.pyplot as plt

    figure = row_figure(_table())
    assert len(figure.axes) == 4
    assert figure.axes[-1].get_xlabel().startswith("position along the row")
    plt.close(figure)
