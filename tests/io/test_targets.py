"""target.json: a capture's click, drops and expected position, read and written."""

import json

import pytest

from datr_tools.errors import DatrInputError
from datr_tools.io.targets import TargetHint, parse_pixel, read_target_hint, write_target_hint


def test_a_hint_round_trips_through_its_file(tmp_path):
    hint = TargetHint(target_px=(600, 1500), drop_px=((100, 200), (110, 210)), expected_px=(590, 1490))
    path = write_target_hint(tmp_path, hint)
    read = read_target_hint(tmp_path)
    assert read == TargetHint(hint.target_px, hint.drop_px, hint.expected_px, source=path)
    assert json.loads(path.read_text()) == {
        "target_px": [600, 1500],
        "drop_px": [[100, 200], [110, 210]],
        "expected_px": [590, 1490],
    }


def test_a_folder_of_several_frames_keys_its_entries_by_frame(tmp_path):
    write_target_hint(tmp_path, TargetHint(target_px=(1, 2)), frame="frame_00001")
    write_target_hint(tmp_path, TargetHint(target_px=(3, 4)), frame="frame_00002")
    assert read_target_hint(tmp_path, frame="frame_00002").target_px == (3, 4)
    assert read_target_hint(tmp_path, frame="frame_00009") is None
    assert read_target_hint(tmp_path / "missing") is None


@pytest.mark.parametrize(
    "content, message",
    [
        ('{"target_px": [1]}', "two pixel coordinates"),
        ('{"target_px": [1.5, 2]}', "whole pixels"),
        ('{"target_px": [-1, 2]}', "non-negative"),
        ('{"click": [1, 2]}', "unknown key"),  # a typo in one capture's entry
        ('{"frame_2": {"target_px": [1, 2]}}', None),  # another frame's entry: none for this one
        ('{"frame_1": {"clack": [1, 2]}}', "unknown key"),
        ('{"drop_px": [1, 2]}', "two pixel coordinates"),
    ],
)
def test_bad_target_files_are_refused_naming_the_file(tmp_path, content, message):
    (tmp_path / "target.json").write_text(content)
    if message is None:
        assert read_target_hint(tmp_path, frame="frame_1") is None
        return
    with pytest.raises(DatrInputError, match=message) as error:
        read_target_hint(tmp_path, frame="frame_1")
    assert "target.json" in str(error.value)


def test_pixels_parse_from_text_or_lists():
    assert parse_pixel("600, 1500", "--target-px") == (600, 1500)
    assert parse_pixel([3, 4], "x") == (3, 4)
    with pytest.raises(DatrInputError, match="--target-px"):
        parse_pixel("600", "--target-px")
