from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from datr_tools.errors import DatrInputError
from datr_tools.io.clouds import write_cloud, write_mesh
from datr_tools.recon import reconstruct
from datr_tools.recon.external import ExternalConfig


def _tree(tree_id="t1"):
    pose = np.eye(4)
    pose[:3, 3] = [0.0, -2.0, 1.0]  # camera 2 m in front of the tree, 1 m up
    return SimpleNamespace(tree_id=tree_id, camera=SimpleNamespace(pose=pose))


def test_external_cloud_in_world_frame_is_moved_to_the_camera_frame(tmp_path):
    world = np.random.default_rng(0).uniform(-0.5, 0.5, size=(200, 3))
    write_cloud(tmp_path / "t1.ply", world)
    result = reconstruct(_tree(), None, method="external", config=ExternalConfig(folder=str(tmp_path)))
    np.testing.assert_allclose(result.points_m, world - [0.0, -2.0, 1.0])
    assert result.metric and not result.has_mesh


def test_external_mesh_in_millimetres_keeps_its_mesh(tmp_path):
    box = trimesh.creation.box(extents=(100.0, 200.0, 300.0))  # mm
    box.export(tmp_path / "t1.obj")
    config = ExternalConfig(folder=str(tmp_path), frame="camera", units="mm", metric=False, mesh_points=2000)
    result = reconstruct(_tree(), None, method="external", config=config)
    assert result.has_mesh and not result.metric
    np.testing.assert_allclose(np.ptp(result.mesh_vertices_m, axis=0), [0.1, 0.2, 0.3])
    assert len(result.points_m) == 2000 and np.all(np.abs(result.points_m) <= [0.05, 0.1, 0.15] + np.array(1e-9))


def test_external_errors_name_the_folder_and_tree(tmp_path):
    with pytest.raises(DatrInputError, match="no reconstruction for tree 't1'"):
        reconstruct(_tree(), None, method="external", config=ExternalConfig(folder=str(tmp_path)))
    write_mesh(tmp_path / "t1.glb", trimesh.creation.box())
    write_cloud(tmp_path / "t1.ply", np.random.default_rng(1).normal(size=(50, 3)))
    with pytest.raises(DatrInputError, match="several reconstructions"):
        reconstruct(_tree(), None, method="external", config=ExternalConfig(folder=str(tmp_path)))
    with pytest.raises(DatrInputError, match="not found"):
        reconstruct(_tree(), None, method="external", config=ExternalConfig(folder=str(tmp_path / "missing")))
