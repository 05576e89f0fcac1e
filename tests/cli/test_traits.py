import json

import numpy as np
import pytest
import trimesh

from datr_tools.cli import main
from datr_tools.export import read_trait_tables
from datr_tools.io.clouds import write_cloud
from datr_tools.synth.generator import generate_tree


@pytest.fixture(scope="module")
def tree_file(tmp_path_factory):
    tree = generate_tree(8)
    folder = tmp_path_factory.mktemp("trees")
    points = np.asarray(trimesh.sample.sample_surface(tree.mesh, 20000, seed=0)[0])
    np.save(folder / "tree8.npy", points * 100)  # centimetres, no unit in the file
    write_cloud(folder / "metric.ply", points)  # states "units m"
    return tree, folder


def test_datr_traits_writes_and_updates_the_spreadsheet(tree_file, tmp_path, capsys):
    tree, folder = tree_file
    out = tmp_path / "traits.xlsx"
    assert (
        main(
            [
                "traits",
                str(folder / "tree8.npy"),
                "--units",
                "cm",
                "--out",
                str(out),
                "--tree-id",
                "T8",
                "--export",
                str(tmp_path / "twin"),
            ]
        )
        == 0
    )
    assert "T8: trunk" in capsys.readouterr().out
    tables = read_trait_tables(out)
    row = tables["trees"].set_index("tree_id").loc["T8"]
    assert row["trunk_diameter_cm"] == pytest.approx(tree.traits.trunk_diameter_cm, abs=0.1)
    assert abs(row["branch_count"] - tree.traits.branch_count) <= 2
    assert row["tree_height_m"] == pytest.approx(tree.traits.tree_height_m, abs=0.03)
    assert "declared" in row["scale_source"] and row["scale_factor"] == 1.0
    assert set(tables) == {"trees", "branches", "variables", "run"}
    assert (tmp_path / "twin" / "T8" / "qsm.glb").exists() and (tmp_path / "twin" / "T8" / "skeleton.ply").exists()

    # again with another tree, a scale sidecar and a broken input: rows are added, the batch goes on
    (folder / "metric.ply.scale.json").write_text(json.dumps({"scale": 0.42, "source": "height ratio"}))
    (folder / "broken.ply").write_text("not a ply\n")
    code = main(["traits", str(folder / "metric.ply"), str(folder / "broken.ply"), "--out", str(out)])
    assert code == 2 and "broken.ply" in capsys.readouterr().err
    trees = read_trait_tables(out)["trees"].set_index("tree_id")
    assert list(trees.index) == ["T8", "metric", "broken"]  # the broken input keeps a row saying why
    assert trees.loc["broken", "status"].startswith("failed: input: ") and "broken.ply" in trees.loc["broken", "status"]
    assert trees.loc["metric", "scale_factor"] == 0.42 and trees.loc["metric", "scale_source"].startswith(
        "scale retrieval"
    )
    assert main(["traits", str(folder / "tree8.npy"), "--units", "cm", "--out", str(out), "--tree-id", "T8"]) == 0
    assert list(read_trait_tables(out)["trees"]["tree_id"]) == ["T8", "metric", "broken"]


def test_datr_traits_argument_errors(tree_file, tmp_path, capsys):
    _, folder = tree_file
    assert (
        main(
            [
                "traits",
                str(folder / "tree8.npy"),
                str(folder / "metric.ply"),
                "--tree-id",
                "X",
                "--out",
                str(tmp_path / "t.csv"),
            ]
        )
        == 2
    )
    assert "single INPUT" in capsys.readouterr().err
    assert main(["traits", str(folder / "tree8.npy"), "--out", str(tmp_path / "t.csv")]) == 2
    assert "units" in capsys.readouterr().err


def test_every_output_path_is_checked_before_any_tree_is_measured(tree_file, tmp_path, capsys):
    _, folder = tree_file
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    out = tmp_path / "t.csv"
    argv = ["traits", str(folder / "metric.ply"), "--out", str(out), "--export", str(blocker / "twins")]
    assert main(argv) == 2
    assert "--export lies under" in capsys.readouterr().err and not out.exists()  # refused before measuring


def test_a_cloud_that_holds_no_tree_is_refused_naming_its_file(tmp_path, capsys):
    noise = tmp_path / "noise.ply"
    write_cloud(noise, np.random.default_rng(0).uniform(0, 2, (20000, 3)))
    assert main(["traits", str(noise), "--out", str(tmp_path / "t.csv")]) == 2
    assert f"datr traits: error: {noise}: no tree" in capsys.readouterr().err


def test_datr_traits_on_the_field_cloud_with_a_written_negative_axis(sample_data, tmp_path, capsys):
    cloud = str(sample_data / "field_tree" / "point" / "frame_00001.ply")
    assert main(["traits", cloud, "--units", "mm", "--up", "-y", "--out", str(tmp_path / "t.csv")]) == 0
    assert "(silhouette)" in capsys.readouterr().out  # the release layout's colour frame gave the mask
    row = read_trait_tables(tmp_path / "t.csv")["trees"].iloc[0]
    assert row["status"].startswith("warn: height_truncated") and row["height_truncated"] == True  # noqa: E712
    assert main(["traits", cloud, "--units", "mm", "--up", "+y", "--out", str(tmp_path / "u.csv")]) == 2
    assert "stands the tree on its head" in capsys.readouterr().err


def test_option_values_starting_with_a_dash_are_joined():
    from datr_tools.cli import join_negative_values

    assert join_negative_values(["traits", "a.ply", "--up", "-y", "--out", "t.csv"]) == [
        "traits",
        "a.ply",
        "--up=-y",
        "--out",
        "t.csv",
    ]
    assert join_negative_values(["scale", "r.ply", "--reference-up", "-z", "--up", "+y"]) == [
        "scale",
        "r.ply",
        "--reference-up=-z",
        "--up",
        "+y",
    ]
    assert join_negative_values(["traits", "--up", "--out"]) == ["traits", "--up", "--out"]
