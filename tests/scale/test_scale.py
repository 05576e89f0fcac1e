import json

import numpy as np
import pytest
import trimesh

from datr_tools.cli import main
from datr_tools.errors import DatrInputError
from datr_tools.io.clouds import read_cloud
from datr_tools.scale import NoTreeError, ScaleConfig, apply_scale, retrieve_scale
from datr_tools.synth.generator import generate_tree

Z_UP_TO_CAMERA = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # y down
Z_UP_TO_Y_UP = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])


@pytest.fixture(scope="module")
def tree():
    return generate_tree(6)


def _front_half(tree, n=16000, seed=0):
    """The half of the tree's surface facing a camera on +x, with 3 mm of noise: a stand-in for a ZED cloud."""
    points, faces = trimesh.sample.sample_surface(tree.mesh, n, seed=seed)
    front = tree.mesh.face_normals[faces][:, 0] > 0
    return points[front] + np.random.default_rng(seed).normal(0, 0.003, (int(front.sum()), 3))


def test_a_known_scale_is_recovered_within_two_percent(tree):
    reference = _front_half(tree) @ Z_UP_TO_CAMERA.T + [0.2, 1.1, 1.6]
    true_scale = 0.37
    reconstruction = (
        np.asarray(trimesh.sample.sample_surface(tree.mesh, 10000, seed=1)[0]) / true_scale @ Z_UP_TO_Y_UP.T
    )
    result = retrieve_scale(reconstruction, reference)
    assert result.s == result.scale == pytest.approx(true_scale, rel=0.02)
    assert result.h_reference_m == pytest.approx(tree.traits.tree_height_m, rel=0.02)
    assert result.h_reconstruction_m == pytest.approx(tree.traits.tree_height_m / true_scale, rel=0.02)
    assert "-y" in result.reference_up_source and "+y" in result.reconstruction_up_source
    assert not result.reference_ground and "H_ref" in result.source


def test_ground_in_the_reference_is_the_base(tree):
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 120), np.linspace(-1, 1, 120), [-0.002]), axis=-1).reshape(-1, 3)
    reference = np.concatenate([_front_half(tree), grid])
    result = retrieve_scale(np.asarray(trimesh.sample.sample_surface(tree.mesh, 10000, seed=2)[0]) * 10, reference)
    assert result.reference_ground
    assert result.scale == pytest.approx(0.1, rel=0.02)


def test_a_plane_or_random_points_are_refused_naming_which_cloud(tree):
    reference = _front_half(tree)
    reconstruction = np.asarray(trimesh.sample.sample_surface(tree.mesh, 10000, seed=3)[0]) * 4
    square = np.random.default_rng(0).uniform(-1, 1, (20000, 2))
    with pytest.raises(NoTreeError, match="plane") as refused:
        retrieve_scale(np.column_stack([square, np.zeros(len(square))]), reference)
    assert refused.value.role == "reconstruction"
    with pytest.raises(NoTreeError, match="scattered") as refused:
        retrieve_scale(reconstruction, np.random.default_rng(1).uniform(0, 2, (50000, 3)))
    assert refused.value.role == "reference"


def test_apply_scale_to_points_and_meshes():
    box = trimesh.creation.box(extents=(1, 2, 3))
    scaled = apply_scale(box, 0.5)
    assert np.allclose(scaled.extents, [0.5, 1, 1.5]) and np.allclose(box.extents, [1, 2, 3])
    np.testing.assert_allclose(apply_scale(np.ones((2, 3)), 2.0), 2 * np.ones((2, 3)))
    with pytest.raises(DatrInputError, match="positive"):
        apply_scale(np.ones((2, 3)), 0.0)
    with pytest.raises(DatrInputError, match="percentile"):
        ScaleConfig(low_percentile=50, high_percentile=10)


def test_datr_scale_command(tree, tmp_path, capsys):
    reference = tmp_path / "zed.npy"
    np.save(reference, 1000 * (_front_half(tree) @ Z_UP_TO_CAMERA.T + [0.2, 1.1, 1.6]))
    mesh = tree.mesh.copy()
    mesh.apply_scale(1 / 0.4)
    mesh.apply_transform(np.block([[Z_UP_TO_Y_UP, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]))
    recon = tmp_path / "recon.obj"
    mesh.export(recon)  # no unit stated: the scale absorbs it
    out = tmp_path / "scaled.glb"
    assert main(["scale", str(recon), "--reference", str(reference), "--reference-units", "mm", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert float(printed.split("s = ")[1].split()[0]) == pytest.approx(0.4, rel=0.02)
    saved = json.loads((tmp_path / "scaled.glb.scale.json").read_text())
    assert saved["scale"] == pytest.approx(0.4, rel=0.02) and saved["reference_units"] == "mm"
    scaled = read_cloud(out, mesh_points=5000).points_m
    assert np.ptp(scaled[:, 1]) == pytest.approx(tree.traits.tree_height_m, rel=0.02)
    # a cloud output, and a reference without units
    assert (
        main(
            [
                "scale",
                str(recon),
                "--reference",
                str(reference),
                "--reference-units",
                "mm",
                "--out",
                str(tmp_path / "s.ply"),
            ]
        )
        == 0
    )
    assert np.ptp(read_cloud(tmp_path / "s.ply").points_m[:, 1]) == pytest.approx(tree.traits.tree_height_m, rel=0.02)
    assert main(["scale", str(recon), "--reference", str(reference), "--out", str(tmp_path / "x.ply")]) == 2
    assert "zed.npy" in capsys.readouterr().err
