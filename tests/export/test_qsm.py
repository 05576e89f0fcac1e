import numpy as np
import pandas as pd
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.export import export_qsm, qsm_cylinders, qsm_mesh
from datr_tools.io.clouds import read_cloud
from datr_tools.skeleton import TreeSkeleton


def _skeleton():
    positions = [[0, 0, 0], [0, 0, 0.5], [0, 0, 1.0], [0.3, 0, 0.5]]
    return TreeSkeleton(
        np.array(positions, float), [0.03, 0.025, 0.02, 0.01], [-1, 0, 1, 1], [0, 0, 0, 1], [0, 0, 0, 1]
    )


def test_cylinder_table_follows_the_edges():
    table = qsm_cylinders(_skeleton())
    assert len(table) == 3
    np.testing.assert_allclose(table["length_m"], [0.5, 0.5, 0.3])
    assert list(table["parent_cylinder_id"]) == [-1, 0, 0]
    branch = table[table["branch_id"] == 1].iloc[0]
    assert branch["start_radius_m"] == branch["end_radius_m"] == 0.01  # a branch starts with its own radius


def test_cylinder_mesh_is_closed_and_has_the_frustum_volumes():
    mesh = qsm_mesh(_skeleton(), sides=64)
    assert mesh.is_watertight
    frustum = lambda r0, r1, h: np.pi * h * (r0**2 + r0 * r1 + r1**2) / 3
    expected = frustum(0.03, 0.025, 0.5) + frustum(0.025, 0.02, 0.5) + frustum(0.01, 0.01, 0.3)
    assert mesh.volume == pytest.approx(expected, rel=0.01)  # signed volumes add up over the closed frustums
    assert np.sum(mesh.face_attributes["branch_id"] == 1) == 4 * 64


def test_export_writes_meshes_and_skeleton_files(tmp_path):
    paths = export_qsm(_skeleton(), tmp_path / "twin")
    assert {"qsm_ply", "qsm_obj", "qsm_glb", "cylinders", "skeleton_json", "skeleton_ply"} <= set(paths)
    ply = read_cloud(paths["qsm_ply"], mesh_points=2000)
    assert ply.units == "m" and ply.points_m[:, 2].max() == pytest.approx(1.0, abs=1e-6)
    glb = read_cloud(paths["qsm_glb"], mesh_points=2000)
    assert glb.points_m[:, 1].max() == pytest.approx(1.0, abs=1e-6)  # glTF: +Y up
    assert TreeSkeleton.load(paths["skeleton_json"]).n_nodes == 4
    text = paths["skeleton_ply"].read_text()
    assert "element edge 3" in text and "property double radius" in text
    assert len(pd.read_csv(paths["cylinders"])) == 3
    with pytest.raises(DatrInputError, match="unknown QSM"):
        export_qsm(_skeleton(), tmp_path, formats=("fbx",))
