import pytest

from datr_tools.errors import DatrInputError
from datr_tools.io.json_files import read_json_object


def test_reads_an_object(tmp_path):
    path = tmp_path / "a.json"
    path.write_text('{"fx": 1}')
    assert read_json_object(path, what="camera") == {"fx": 1}


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, r"a\.json: camera file not found"),
        ("{", r"a\.json: cannot read camera JSON"),
        ("[1]", r"a\.json: camera JSON must be an object"),
    ],
)
def test_every_failure_names_the_file(tmp_path, content, message):
    path = tmp_path / "a.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(DatrInputError, match=message):
        read_json_object(path, what="camera")
