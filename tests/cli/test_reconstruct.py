import json

from datr_tools.cli import main
from datr_tools.io.clouds import read_cloud


def test_reconstruct_command_passes_method_options(tiny_synth_trees, tmp_path):
    tree = tiny_synth_trees[0]
    assert main(["reconstruct", str(tree), "--out", str(tmp_path), "--method", "zed-planar", "--max-frames", "2"]) == 0
    folder = tmp_path / tree.name
    info = json.loads((folder / "reconstruction.json").read_text())
    assert info["method"] == "zed-planar" and info["method_config"]["max_frames"] == 2
    assert len(read_cloud(folder / "reconstruction.ply").points_m) > 100
    assert (folder / "mask" / "mask.png").exists()


def test_an_option_of_another_method_is_refused(tiny_synth_trees, tmp_path, capsys):
    assert (
        main(
            [
                "reconstruct",
                str(tiny_synth_trees[0]),
                "--out",
                str(tmp_path),
                "--method",
                "zed-single",
                "--max-frames",
                "2",
            ]
        )
        == 2
    )
    assert "not an option of method 'zed-single'" in capsys.readouterr().err
    assert (
        main(
            [
                "reconstruct",
                str(tiny_synth_trees[0]),
                "--out",
                str(tmp_path),
                "--method",
                "zed-planar",
                "--max-frames",
                "two",
            ]
        )
        == 2
    )
