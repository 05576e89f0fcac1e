import dataclasses

import numpy as np
import pandas as pd
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.export import TreeRecord, read_trait_tables, write_trait_tables
from datr_tools.traits import BRANCH_VARIABLES, TREE_VARIABLES, BranchTraits, TreeTraits


def _traits(trunk_cm, n_branches, method="test"):
    branches = tuple(BranchTraits(k + 1, 1, 0, 20.0 + k, 15.0, 60.0, 50.0 + 10 * k, True) for k in range(n_branches))
    return TreeTraits(trunk_cm, n_branches, 3.1, branches, method)


@pytest.mark.parametrize("suffix", [".xlsx", ".csv"])
def test_tables_have_the_contract_columns_and_rerun_updates_rows(tmp_path, suffix):
    out = tmp_path / f"traits{suffix}"
    records = [
        TreeRecord("a", _traits(5.0, 3), source_file="a.ply", scale_source="declared mm", units_source="mm (declared)"),
        TreeRecord("b", _traits(4.0, 2), date="2024-03-01"),
    ]
    written = write_trait_tables(records, out, config={"skeleton": {"level_width_cm": 2.0}})
    assert written["trees"] == out and out.exists()
    tables = read_trait_tables(out)
    trees, branches = tables["trees"], tables["branches"]
    assert list(trees.columns[:7]) == [
        "tree_id",
        "status",
        "source_file",
        "date",
        "method",
        "scale_source",
        "scale_factor",
    ]
    for column in ("tree_id", "trunk_diameter_cm", "branch_count", "tree_height_m"):
        assert column in trees.columns
    assert {"tree_id", "branch_id", "order", "length_cm", "basal_diameter_mm", "crotch_angle_deg", "height_cm"} <= set(
        branches.columns
    )
    assert list(trees["tree_id"]) == ["a", "b"] and len(branches) == 5
    assert trees.loc[1, "date"] == "2024-03-01" and trees.loc[0, "scale_factor"] == 1.0
    variables = tables["variables"]
    assert set(TREE_VARIABLES) | set(BRANCH_VARIABLES) <= set(variables["variable"])
    assert variables.set_index("variable").loc["trunk_diameter_cm", "unit"] == "cm"

    # same tree_id again: its row and branches are replaced, the other tree stays, order kept
    write_trait_tables([TreeRecord("a", _traits(6.0, 1, method="other"), scale_factor=2.5)], out)
    again = read_trait_tables(out)
    assert list(again["trees"]["tree_id"]) == ["a", "b"]
    assert again["trees"].loc[0, "trunk_diameter_cm"] == 6.0 and again["trees"].loc[0, "scale_factor"] == 2.5
    assert list(again["branches"]["tree_id"]) == ["a", "b", "b"]  # grouped in the order of the tree table
    methods = again["variables"].set_index("variable").loc["branch_count", "method"]
    assert "other" in methods and "test" in methods
    write_trait_tables([TreeRecord("c", _traits(3.0, 0))], out)
    assert list(read_trait_tables(out)["trees"]["tree_id"]) == ["a", "b", "c"]


def test_xlsx_run_sheet_and_csv_side_files(tmp_path):
    write_trait_tables(
        [TreeRecord("t1", _traits(5.0, 1))], tmp_path / "x.xlsx", config={"k": 1}, run_info={"inputs": "t1.ply"}
    )
    run = pd.read_excel(tmp_path / "x.xlsx", sheet_name="run").set_index("key")["value"]
    assert run["toolkit"] == "datr_tools" and '"k": 1' in run["configuration"] and run["inputs"] == "t1.ply"
    written = write_trait_tables([TreeRecord("t1", _traits(5.0, 1))], tmp_path / "x.csv")
    assert written["branches"].name == "x_branches.csv" and written["run"].name == "x_run.json"
    assert not list(tmp_path.glob(".x*"))  # no temporary files left behind


def test_bad_requests(tmp_path):
    with pytest.raises(DatrInputError, match=r"xlsx or .csv"):
        write_trait_tables([TreeRecord("a", _traits(5.0, 1))], tmp_path / "t.json")
    with pytest.raises(DatrInputError, match="repeated"):
        write_trait_tables([TreeRecord("a", _traits(5.0, 1)), TreeRecord("a", _traits(5.0, 1))], tmp_path / "t.csv")
    with pytest.raises(DatrInputError, match="no trees"):
        write_trait_tables([], tmp_path / "t.csv")
    record = TreeRecord("n", dataclasses.replace(_traits(np.nan, 0)))
    write_trait_tables([record], tmp_path / "nan.csv")
    assert np.isnan(read_trait_tables(tmp_path / "nan.csv")["trees"].loc[0, "trunk_diameter_cm"])
