"""A tree's Status: levels, reasons, and the table strings it writes and reads."""

import pytest

from datr_tools.status import Status


@pytest.mark.parametrize(
    "status, text",
    [
        (Status.ok(), "ok"),
        (Status.ok().warned("height_truncated"), "warn: height_truncated"),
        (Status.ok().warned("a", "b"), "warn: a; b"),
        (Status.failure("traits", "no trunk"), "failed: traits: no trunk"),
    ],
)
def test_a_status_writes_and_reads_its_table_string(status, text):
    assert str(status) == text
    assert Status.parse(text) == status


def test_warnings_add_up_and_a_failure_stays_a_failure():
    warned = Status.ok().warned("mask_uncertain: x").warned("height_truncated", "")
    assert warned.is_warning and warned.reasons == ("mask_uncertain: x", "height_truncated") and warned.measured
    failed = Status.failure("mask", "empty")
    assert failed.warned("later") is failed and failed.failed and not failed.measured
    assert Status.ok().warned() == Status.ok()


def test_a_failure_without_a_stage_reads_as_an_input_failure():
    assert Status.parse("failed: nonsense") == Status.failure("input", "nonsense")


def test_an_ok_status_has_no_reasons():
    with pytest.raises(ValueError, match="no reasons"):
        Status("ok", ("x",))
