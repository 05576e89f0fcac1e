"""A tiny synthetic row pass (3 trees, 240x384 px frames) shared by the row tests."""

import pytest


@pytest.fixture(scope="session")
def tiny_row(tmp_path_factory):
    """(folder, row.json) of a 3-tree pass written by ``write_row_pass``."""
    import json

    from datr_tools.synth.row_pass import small_row_pass

    folder = small_row_pass(tmp_path_factory.mktemp("row") / "row_a", 3)
    return folder, json.loads((folder / "row.json").read_text())
