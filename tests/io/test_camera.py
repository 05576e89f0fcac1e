import json

import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera, zed_x_mini_4mm


def test_unproject_project_roundtrip():
    pose = np.eye(4)
    pose[:3, 3] = [0.5, -2.0, 1.2]
    camera = zed_x_mini_4mm(resolution_scale=0.25, pose=pose)
    depth = np.full(camera.shape, 2.0)
    depth[0, 0] = 0.0
    depth[1, 1] = np.nan
    points, pixels = camera.unproject(depth, world=True)
    assert len(points) == depth.size - 2
    uv, z = camera.project(points)
    np.testing.assert_allclose(uv[:, ::-1], pixels, atol=1e-9)
    np.testing.assert_allclose(z, 2.0)


def test_nominal_zed_portrait_and_scaling():
    camera = zed_x_mini_4mm()
    assert (camera.width, camera.height) == (1200, 1920)
    half = camera.scaled(0.5)
    assert (half.width, half.height) == (600, 960)
    assert half.fx == pytest.approx(camera.fx / 2)


def test_camera_json_roundtrip_and_errors(tmp_path):
    camera = zed_x_mini_4mm(resolution_scale=0.5)
    path = camera.save(tmp_path / "camera.json")
    again = Camera.load(path)
    assert again.to_dict() == camera.to_dict()
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"fx": 1.0, "fy": 1.0}))
    with pytest.raises(DatrInputError, match=r"bad\.json.*lacks cx"):
        Camera.load(bad)
    with pytest.raises(DatrInputError, match="not found"):
        Camera.load(tmp_path / "missing.json")
    with pytest.raises(DatrInputError, match="depth has shape"):
        camera.unproject(np.ones((3, 3)))
