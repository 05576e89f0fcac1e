"""The one error path of ``datr``: bad input exits 2 with ``datr <command>: error: <file>: ...``,
an unexpected error exits 1 with one line and a saved traceback, Ctrl-C exits 130."""

import errno

import pytest

import datr_tools.cli.mask
import datr_tools.cli.run
import datr_tools.cli.scale
import datr_tools.cli.synth
import datr_tools.cli.traits
from datr_tools.cli import main
from datr_tools.errors import DatrInputError


def _raising(error):
    def handler(args):
        raise error

    return handler


def _never(args):
    raise AssertionError("the handler must not run: the output path is checked first")


def test_keyboard_interrupt_keeps_finished_trees(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(datr_tools.cli.run, "run", _raising(KeyboardInterrupt()))
    assert main(["run", "x", "--out", str(tmp_path / "out")]) == 130
    err = capsys.readouterr().err
    assert f"datr run: interrupted; finished trees kept in {tmp_path / 'out'}" in err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err


def test_keyboard_interrupt_of_a_command_without_an_output_folder(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(datr_tools.cli.scale, "run", _raising(KeyboardInterrupt()))
    assert main(["scale", "a.ply", "--reference", "b.ply", "--out", str(tmp_path / "s.ply")]) == 130
    err = capsys.readouterr().err
    assert err.strip() == "datr scale: interrupted"


def test_unexpected_error_is_one_line_and_a_saved_traceback(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(datr_tools.cli.mask, "run_mask", _raising(RuntimeError("boom\nsecond line")))
    out = tmp_path / "out"
    out.mkdir()
    assert main(["mask", "--rgb", "x.png", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and "second line" not in err
    assert err.startswith("datr mask: internal error: RuntimeError: boom\n")
    logs = list(out.glob("datr-mask-error-*.log"))
    assert len(logs) == 1 and str(logs[0]) in err
    text = logs[0].read_text()
    assert "Traceback (most recent call last)" in text and "RuntimeError: boom" in text and "--rgb x.png" in text


def test_unexpected_error_without_an_output_folder_logs_to_the_temp_folder(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    monkeypatch.setattr(datr_tools.cli.traits, "run", _raising(ZeroDivisionError("division by zero")))
    assert main(["traits", "a.ply", "--out", str(tmp_path / "missing" / "t.csv")]) == 1
    err = capsys.readouterr().err
    logs = list(tmp_path.glob("datr-traits-error-*.log"))
    assert len(logs) == 1 and str(logs[0]) in err and "ZeroDivisionError" in logs[0].read_text()


def test_a_full_disk_is_a_message_not_a_traceback(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(
        datr_tools.cli.synth, "run", _raising(OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "f")))
    )
    assert main(["synth", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "datr synth: error: no space left on the device" in err and "Traceback" not in err


def test_input_errors_read_command_error_file_message(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(datr_tools.cli.run, "run", _raising(DatrInputError("cloud is empty", tmp_path / "c.ply")))
    assert main(["run", "x", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == f"datr run: error: {tmp_path / 'c.ply'}: cloud is empty\n"


@pytest.mark.parametrize(
    "command, module, handler, arguments",
    [
        ("mask", datr_tools.cli.mask, "run_mask", ["--rgb", "x.png"]),
        ("run", datr_tools.cli.run, "run", ["x"]),
        ("synth", datr_tools.cli.synth, "run", []),
        ("traits", datr_tools.cli.traits, "run", ["x.ply"]),
        ("scale", datr_tools.cli.scale, "run", ["x.ply", "--reference", "y.ply"]),
    ],
)
@pytest.mark.parametrize("case", ["under_a_file", "file_or_folder"])
def test_output_paths_are_checked_before_any_computation(
    command, module, handler, arguments, case, monkeypatch, tmp_path, capsys
):
    monkeypatch.setattr(module, handler, _never)
    regular = tmp_path / "regular.txt"
    regular.write_text("x")
    file_out = command in ("traits", "scale")
    if case == "under_a_file":
        out = regular / ("t.csv" if command == "traits" else "s.ply" if command == "scale" else "out")
        expected = "which is a regular file, not a folder"
    elif file_out:
        out = tmp_path / "folder.csv"
        out.mkdir()
        expected = "--out is a folder"
    else:
        out = regular
        expected = "--out is a file; it must be a folder"
    assert main([command, *arguments, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"datr {command}: error: {out}: ") and expected in err


def test_output_suffixes_are_checked_before_any_computation(monkeypatch, tmp_path, capsys):
    assert main(["traits", "x.ply", "--out", str(tmp_path / "t.txt")]) == 2
    assert "must name a .xlsx or .csv" in capsys.readouterr().err
    assert main(["scale", "x.ply", "--reference", "y.ply", "--out", str(tmp_path / "s.obj")]) == 2
    assert "--out must end in one of .ply, .xyz, .txt, .npy" in capsys.readouterr().err


def test_a_traits_batch_records_failed_inputs_and_goes_on(monkeypatch, tmp_path, capsys):
    import numpy as np

    import datr_tools.traits.extract
    from datr_tools.export import read_trait_tables

    rng = np.random.default_rng(0)
    for name in ("a", "b"):
        np.save(tmp_path / f"{name}.npy", rng.random((200, 3)) * [0.5, 0.5, 2.0])
    (tmp_path / "c.npy").write_bytes(b"not numpy")

    def extract(points, **kwargs):
        if len(points) == 200 and not hasattr(extract, "called"):
            extract.called = True
            raise RuntimeError("a bug on one tree")
        raise DatrInputError("no trunk found")

    monkeypatch.setattr(datr_tools.traits.extract, "extract_traits", extract)
    out = tmp_path / "t.csv"
    code = main(
        [
            "traits",
            str(tmp_path / "a.npy"),
            str(tmp_path / "b.npy"),
            str(tmp_path / "c.npy"),
            "--units",
            "m",
            "--out",
            str(out),
        ]
    )
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err
    assert f"datr traits: internal error on {tmp_path / 'a.npy'}: RuntimeError: a bug on one tree" in err
    assert f"datr traits: error: {tmp_path / 'b.npy'}: no trunk found (tree b)" in err
    assert f"datr traits: error: {tmp_path / 'c.npy'}: cannot read the NPY file" in err
    status = read_trait_tables(out)["trees"].set_index("tree_id")["status"]
    assert list(status.index) == ["a", "b", "c"]
    assert status["a"].startswith("failed: internal error: RuntimeError") and status["b"].startswith("failed: input: ")
    assert len(list(tmp_path.glob("datr-traits-error-*.log"))) == 1


def test_an_empty_mask_names_the_stage_that_emptied_it(sample_data, tmp_path, capsys):
    frames = sample_data / "synth" / "r2s_4_0001" / "frames"
    code = main(
        [
            "mask",
            "--rgb",
            str(frames / "rgb_0000.png"),
            "--depth",
            str(frames / "depth_0000.png"),
            "--camera",
            str(frames / "camera_0000.json"),
            "--max-depth-m",
            "0.35",
            "--out",
            str(tmp_path / "m"),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(
        f"datr mask: error: {frames / 'rgb_0000.png'}: empty mask: the distance stage left no tree pixel"
    )
    assert not (tmp_path / "m" / "mask.png").exists()
