"""``run_trees`` keeps trees finished with the same configuration, redoes incomplete ones."""

import json
from types import SimpleNamespace

import pytest

import datr_tools.pipeline as pipeline
from datr_tools.export import TreeRecord, read_trait_tables
from datr_tools.pipeline import COMPLETION_MARKER, PipelineConfig, run_trees
from datr_tools.status import Status
from datr_tools.traits.definitions import TreeTraits


@pytest.fixture
def counted(monkeypatch):
    """run_trees with the stages replaced by a stand-in that counts the trees computed."""
    computed = []

    def run_tree(tree, config):
        computed.append(tree.tree_id)
        return SimpleNamespace(status=Status.ok(), tree_id=tree.tree_id)

    def write_tree_outputs(result, folder):
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "traits.json").write_text(json.dumps({"tree": result.tree_id}))
        return {"traits": folder / "traits.json"}

    def trait_record(outcome):
        return TreeRecord(outcome.tree_id, TreeTraits(4.0, 3, 2.0, (), method="stand-in"), status=outcome.status)

    monkeypatch.setattr(pipeline, "run_tree", run_tree)
    monkeypatch.setattr(pipeline, "write_tree_outputs", write_tree_outputs)
    monkeypatch.setattr(pipeline, "_trait_record", trait_record)
    return computed


def test_a_rerun_keeps_finished_trees_and_redoes_the_rest(counted, sample_data, tmp_path, monkeypatch):
    trees = [str(sample_data / "synth" / name) for name in ("r2s_4_0001", "r2s_4_0002")]
    config = PipelineConfig(method="zed-single")
    first = run_trees(trees, tmp_path, config, progress=False)
    assert counted == ["r2s_4_0001", "r2s_4_0002"] and [str(o.status) for o in first] == ["ok", "ok"]
    marker = json.loads((tmp_path / "r2s_4_0001" / COMPLETION_MARKER).read_text())
    assert marker["status"] == "ok" and marker["source"].endswith("r2s_4_0001")

    counted.clear()
    again = run_trees(trees, tmp_path, config, progress=False)
    assert counted == [] and all("kept" in o.outputs for o in again) and [str(o.status) for o in again] == ["ok", "ok"]
    assert sorted(read_trait_tables(tmp_path / "traits.csv")["trees"]["tree_id"]) == ["r2s_4_0001", "r2s_4_0002"]

    # the same captures named by a relative path are the same captures
    monkeypatch.chdir(sample_data / "synth")
    run_trees(["r2s_4_0001", "./r2s_4_0002"], tmp_path, config, progress=False)
    assert counted == []

    # a tree folder without its marker (a run killed while writing it) is redone
    (tmp_path / "r2s_4_0002" / COMPLETION_MARKER).unlink()
    run_trees(trees, tmp_path, config, progress=False)
    assert counted == ["r2s_4_0002"]

    # another configuration, or resume=False (datr run --force), recomputes
    counted.clear()
    run_trees(trees, tmp_path, config.with_values({"mask.segment.threshold": 0.55}), progress=False)
    assert counted == ["r2s_4_0001", "r2s_4_0002"]
    counted.clear()
    run_trees(trees, tmp_path, config.with_values({"mask.segment.threshold": 0.55}), progress=False, resume=False)
    assert counted == ["r2s_4_0001", "r2s_4_0002"]
    assert not list(tmp_path.glob(".*")), "no temporary or lock files left"
