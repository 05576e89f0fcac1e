"""Opening a row pass: its frames in time order, and clear errors for a broken one."""

import json
import shutil

import pytest

from datr_tools.errors import DatrInputError
from datr_tools.row.passes import open_row_pass


def test_a_synthetic_pass_opens_with_its_frames_and_moving_cameras(tiny_row):
    folder, _ = tiny_row
    row_pass = open_row_pass(folder / "pass")
    assert row_pass.name == "row_a"  # the parent's name for a folder called pass
    assert list(row_pass.frames) == sorted(row_pass.frames) and len(row_pass.frames) >= 10
    centres = row_pass.camera_centres_m()
    assert (centres[1:, 0] > centres[:-1, 0]).all()  # driving along +x


@pytest.fixture
def pass_copy(tiny_row, tmp_path):
    folder, _ = tiny_row
    copy = tmp_path / "broken"
    shutil.copytree(folder / "pass", copy)
    return copy


def test_a_frame_without_its_depth_is_refused_naming_the_file(pass_copy):
    (pass_copy / "frames" / "depth_0003.png").unlink()
    with pytest.raises(DatrInputError, match="frame 3 has no depth file") as error:
        open_row_pass(pass_copy)
    assert "depth_0003.png" in str(error.value)


def test_cameras_that_do_not_move_are_refused(pass_copy):
    first = json.loads((pass_copy / "frames" / "camera_0000.json").read_text())
    for camera in (pass_copy / "frames").glob("camera_*.json"):
        camera.write_text(json.dumps(first))
    with pytest.raises(DatrInputError, match="do not move along the row"):
        open_row_pass(pass_copy)


def test_a_folder_that_is_no_pass_is_refused(pass_copy, tmp_path):
    with pytest.raises(DatrInputError, match="no frames/ folder"):
        open_row_pass(tmp_path)
    with pytest.raises(DatrInputError, match="row pass not found"):
        open_row_pass(tmp_path / "missing")
    (pass_copy / "pass.json").write_text(json.dumps({"format": "something else"}))
    with pytest.raises(DatrInputError, match="'format' must be"):
        open_row_pass(pass_copy)
