"""``datr mask`` and ``datr mask-eval`` through the command line."""

import json
import shutil

import cv2
import numpy as np
import pytest

from datr_tools.cli import main
from datr_tools.evaluate.masks import ablation_records, ablation_table, run_mask_evaluation, synth_frames
from datr_tools.mask.pipeline import STAGES
from datr_tools.sample_data import sample_path
from tests.mask.orchard_scene import orchard_frame  # noqa: F401  (fixture)


@pytest.fixture
def frame_files(tmp_path, orchard_frame):
    capture, _ = orchard_frame
    cv2.imwrite(str(tmp_path / "rgb.png"), capture.rgb[..., ::-1])
    cv2.imwrite(str(tmp_path / "depth.png"), np.nan_to_num(capture.depth_m * 1000).astype(np.uint16))
    capture.camera.save(tmp_path / "camera.json")
    return tmp_path


def test_datr_mask_rgb_depth_camera(frame_files, capsys):
    out = frame_files / "out"
    code = main(
        [
            "mask",
            "--rgb",
            str(frame_files / "rgb.png"),
            "--depth",
            str(frame_files / "depth.png"),
            "--camera",
            str(frame_files / "camera.json"),
            "--out",
            str(out),
        ]
    )
    assert code == 0
    for name in (
        "mask.png",
        "masked_rgb_white.png",
        "masked_rgba.png",
        "masked_depth_colour.png",
        "partial_cloud_camera.ply",
        "partial_cloud_tree.ply",
        "mask.json",
    ):
        assert (out / name).is_file(), name
    report = json.loads((out / "mask.json").read_text())
    assert list(report["pixel_counts"]) == ["input", *STAGES]
    assert report["config"]["distance"]["tree_depth_margin_m"] == 0.8
    assert "tree pixels:" in capsys.readouterr().out


def test_datr_mask_overrides_and_config_file(frame_files):
    (frame_files / "config.json").write_text(json.dumps({"cleanup": {"max_gap_m": 0.1}}))
    out = frame_files / "out2"
    assert (
        main(
            [
                "mask",
                "--rgb",
                str(frame_files / "rgb.png"),
                "--depth",
                str(frame_files / "depth.png"),
                "--camera",
                str(frame_files / "camera.json"),
                "--config",
                str(frame_files / "config.json"),
                "--max-depth-m",
                "2.5",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    report = json.loads((out / "mask.json").read_text())
    assert report["config"]["cleanup"]["max_gap_m"] == 0.1
    assert report["stages"]["distance"]["max_depth_m"] == 2.5


def test_datr_mask_synth_tree(tmp_path):
    out = tmp_path / "out"
    assert (
        main(["mask", "--synth-tree", str(sample_path("synth", "r2s_4_0002")), "--frame", "1", "--out", str(out)]) == 0
    )
    report = json.loads((out / "mask.json").read_text())
    assert report["sources"]["rgb"].endswith("rgb_0001.png")


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["--out", "x"], "either --rgb"),
        (["--rgb", "RGB", "--out", "x"], "needs --depth or --cloud"),
        (["--rgb", "RGB", "--depth", "missing.png", "--out", "x"], "missing.png: depth file not found"),
        (
            ["--rgb", "RGB", "--depth", "DEPTH", "--config", "nope.json", "--out", "x"],
            "nope.json: configuration file not found",
        ),
        (
            ["--rgb", "RGB", "--depth", "DEPTH", "--sky-estimator", "magic", "--out", "x"],
            "unknown sky estimator 'magic'",
        ),
    ],
)
def test_datr_mask_bad_input(frame_files, capsys, arguments, message):
    arguments = [
        a.replace("RGB", str(frame_files / "rgb.png")).replace("DEPTH", str(frame_files / "depth.png"))
        for a in arguments
    ]
    assert main(["mask", *arguments]) == 2
    assert message in capsys.readouterr().err


def test_ablation_records_and_table():
    frames = list(synth_frames(sample_path("synth"), frames_per_tree=1))[:1]
    records = ablation_records(frames)
    table = ablation_table(records, STAGES)
    cumulative = table[table["ablation"] == "cumulative"]
    assert list(cumulative["stage"]) == ["input", *STAGES]
    assert cumulative["iou"].iloc[-1] > cumulative["iou"].iloc[0]
    assert np.isclose(cumulative["delta_iou"].iloc[1:].sum(), cumulative["iou"].iloc[-1] - cumulative["iou"].iloc[0])
    without = table[table["ablation"] == "without"]
    assert list(without["stage"]) == [s for s in STAGES if s != "target"] and (without["frames"] == 1).all()


def test_datr_mask_eval_on_existing_frames(tmp_path, capsys):
    synth = tmp_path / "synth"
    shutil.copytree(sample_path("synth", "r2s_4_0002"), synth / "r2s_4_0002")
    code = main(
        ["mask-eval", "--synth-dir", str(synth), "--frames", "1", "--no-leave-one-out", "--out", str(tmp_path / "eval")]
    )
    assert code == 0
    assert "| cumulative | + segment |" in capsys.readouterr().out
    summary = json.loads((tmp_path / "eval" / "mask_eval.json").read_text())["summary_full_pipeline"]
    assert summary["frames"] == 1 and 0.5 < summary["iou"] <= 1
    assert (tmp_path / "eval" / "mask_ablation.csv").is_file()


def test_mask_evaluation_generates_frames(tmp_path):
    result = run_mask_evaluation(tmp_path, trees=1, seed=77, frames=1, scale=0.2, leave_one_out=False)
    assert (tmp_path / "synth").is_dir() and result["summary"]["frames"] == 1


def test_target_px_on_the_command_line_masks_the_tree_clicked(tmp_path):
    frames = sample_path("synth", "r2s_4_0001", "frames")
    frame = ["--rgb", str(frames / "rgb_0000.png"), "--depth", str(frames / "depth_0000.png")]
    frame += ["--camera", str(frames / "camera_0000.json")]
    assert main(["mask", *frame, "--out", str(tmp_path / "auto")]) == 0
    auto = json.loads((tmp_path / "auto" / "mask.json").read_text())["target"]
    other = next(c for k, c in enumerate(auto["candidates"]) if k != auto["index"])
    row, column = other["anchor_px"]
    assert main(["mask", *frame, "--target-px", f"{column},{row}", "--out", str(tmp_path / "click")]) == 0
    clicked = json.loads((tmp_path / "click" / "mask.json").read_text())["target"]
    assert clicked["source"] == "click" and clicked["candidates"][clicked["index"]]["column_px"] == column
    mask = cv2.imread(str(tmp_path / "click" / "mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    before = cv2.imread(str(tmp_path / "auto" / "mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    assert mask[row, column] and not before[row, column]  # the clicked tree's trunk is now the mask's
