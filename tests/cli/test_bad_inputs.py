"""Every bad input of the corpus (``tests/bad_inputs.py``) ends in a clean error: the
documented exit status, ``datr <command>: error: ...`` naming the file, no traceback, in
at most 120 s."""

import pytest

from tests import bad_inputs

CASES = {case.name: case for case in bad_inputs.cases(bad_inputs.REPO / "unused", files=None)}


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bad_inputs")
    return {case.name: case for case in bad_inputs.write_corpus(folder)}


def test_the_corpus_is_large_and_covers_every_command():
    assert len(CASES) >= 150
    assert {case.argv[0] for case in CASES.values()} == {
        "mask",
        "traits",
        "scale",
        "reconstruct",
        "run",
        "synth",
        "evaluate",
        "row",
    }


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_is_a_clean_error(name, corpus, tmp_path):
    case = corpus[name]
    code, _, err, seconds = bad_inputs.run_case(case, tmp_path / "out")
    assert "Traceback" not in err and "internal error" not in err, err
    assert code == case.code, err
    assert f"datr {case.argv[0]}: error: " in err and case.names in err, err
    assert seconds <= 120
