import numpy as np
import pandas as pd
import pytest

from datr_tools.evaluate.report import summarise, write_report

SUMMARY_COLUMNS = [
    "method",
    "cd_l2_m",
    "cd_l2_std_m",
    "jsd",
    "fscore_1cm",
    "trunk_mae_cm",
    "trunk_mae_std_cm",
    "trunk_mae_p75_cm",
    "trunk_mape_pct",
    "branch_mae",
    "branch_mae_std",
    "branch_mae_p75",
    "branch_mape_pct",
    "seconds_per_tree",
]


def _per_tree():
    rows = []
    for tree, (gt_trunk, gt_count) in enumerate([(5.0, 20), (4.0, 30)]):
        common = {
            "tree_id": f"t{tree}",
            "gt_trunk_diameter_cm": gt_trunk,
            "gt_branch_count": gt_count,
            "gt_tree_height_m": 3.0,
            "error": "",
            "fscore_2cm": 0.5,
            "gt_uncovered_5cm": 0.1,
            "cd_l2_sq_m2": 1e-4,
        }
        rows.append(
            {
                **common,
                "method": "gt",
                "status": "ok",
                "cd_l2_m": 0.010,
                "jsd": 0.01,
                "fscore_1cm": 0.9,
                "trunk_diameter_cm": gt_trunk + 0.1,
                "branch_count": gt_count - 1,
                "tree_height_m": 3.0,
                "seconds_total": 1.0,
            }
        )
        rows.append(
            {
                **common,
                "method": "zed-single",
                "status": "ok",
                "cd_l2_m": 0.020 + 0.01 * tree,
                "jsd": 0.2,
                "fscore_1cm": 0.4,
                "trunk_diameter_cm": gt_trunk + 1.0 if tree == 0 else np.nan,
                "branch_count": gt_count - 4,
                "tree_height_m": 2.9,
                "seconds_total": 3.0,
            }
        )
    return pd.DataFrame(rows)


def test_summary_has_the_contract_columns_and_the_right_numbers():
    summary = summarise(_per_tree())
    assert list(summary["method"]) == ["gt", "zed-single"]
    assert set(SUMMARY_COLUMNS) <= set(summary.columns)
    zed = summary.set_index("method").loc["zed-single"]
    assert zed["cd_l2_m"] == pytest.approx(0.025)
    assert zed["cd_l2_std_m"] == pytest.approx(0.005)
    assert zed["trunk_mae_cm"] == pytest.approx(1.0)  # one tree failed, left out of the errors
    assert zed["trunk_n_failed"] == 1
    assert zed["branch_mae"] == pytest.approx(4.0)
    assert zed["branch_mape_pct"] == pytest.approx((20 + 100 * 4 / 30) / 2)
    assert summary.set_index("method").loc["gt", "trunk_mae_cm"] == pytest.approx(0.1)


def test_report_lays_out_tables_with_published_rows(tmp_path):
    per_tree = _per_tree()
    per_tree.loc[3, ["status", "error"]] = ["failed", "trait extraction: no trunk"]
    path = write_report(summarise(per_tree), per_tree, tmp_path, data_description="seed 1")
    text = path.read_text()
    for heading in ("Table I", "Table II", "Table III"):
        assert heading in text
    assert "DATR (MM-Recon) *(published)*" in text and "0.0246" in text  # Table I, published
    assert "**zed-single** (ours)" in text
    assert "no trunk" in text  # the failure is listed
    assert (tmp_path / "figures" / "bar_cd_l2_m.png").stat().st_size > 1000
