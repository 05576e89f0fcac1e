"""Writers of one trait table in several processes take turns: no row is lost, no temp file stays."""

import multiprocessing

import pytest

from datr_tools.export import TreeRecord, read_trait_tables, write_trait_tables
from datr_tools.io.atomic import stale_temp_files
from datr_tools.traits.definitions import TreeTraits


def _record(tree_id: str) -> TreeRecord:
    return TreeRecord(tree_id, TreeTraits(4.0, 3, 2.0, (), method="test"), status="ok", source_file=f"{tree_id}.ply")


def _writer(path: str, prefix: str, n: int, start) -> None:
    start.wait()
    for k in range(n):
        write_trait_tables([_record(f"{prefix}{k:02d}")], path, run_info={"writer": prefix})


@pytest.mark.parametrize("name", ["traits.csv", "traits.xlsx"])
def test_two_processes_writing_one_table_keep_every_row(tmp_path, name):
    path = tmp_path / name
    context = multiprocessing.get_context("fork")
    start = context.Barrier(2)
    writers = [context.Process(target=_writer, args=(str(path), prefix, 12, start)) for prefix in ("a", "b")]
    for writer in writers:
        writer.start()
    for writer in writers:
        writer.join(timeout=240)
        assert writer.exitcode == 0
    trees = read_trait_tables(path)["trees"]
    assert sorted(trees["tree_id"]) == sorted([f"a{k:02d}" for k in range(12)] + [f"b{k:02d}" for k in range(12)])
    assert stale_temp_files(path) == []


def test_temp_files_of_a_killed_write_are_removed_by_the_next_write(tmp_path):
    path = tmp_path / "traits.xlsx"
    write_trait_tables([_record("t1")], path)
    stale = tmp_path / ".traits.abcd_123.xlsx"
    stale.write_bytes(b"half a spreadsheet")
    other = tmp_path / ".other.abcd_123.xlsx"  # another file's temp: not ours to remove
    other.write_bytes(b"x")
    assert stale_temp_files(path) == [stale]
    write_trait_tables([_record("t2")], path)
    assert not stale.exists() and other.exists()
    assert list(read_trait_tables(path)["trees"]["tree_id"]) == ["t1", "t2"]


def test_a_workbook_write_leaves_the_csv_table_s_files_beside_it_alone(tmp_path):
    """traits.xlsx and traits.csv share a stem but not a lock: the workbook's writer must not take a
    CSV writer's temporary branch table or run record for a killed write's (a row run lost a tree so)."""
    csv_branches = tmp_path / ".traits_branches.abcd_123.csv"
    csv_run = tmp_path / ".traits_run.abcd_123.json"
    for busy in (csv_branches, csv_run):
        busy.write_bytes(b"being written under traits.csv's lock")
    write_trait_tables([_record("t1")], tmp_path / "traits.xlsx")
    assert csv_branches.exists() and csv_run.exists()
    write_trait_tables([_record("t1")], tmp_path / "traits.csv")  # the CSV table's own writer does clean them
    assert not csv_branches.exists() and not csv_run.exists()
