import json

import numpy as np
import pytest
import trimesh

from datr_tools.data import PACKAGED_DATA_DIR
from datr_tools.errors import DatrInputError
from datr_tools.skeleton.mesh import section_diameter, tube_mesh
from datr_tools.synth.seeds import load_seed_skeleton, read_seed
from datr_tools.traits import traits_from_skeleton
from datr_tools.traits.definitions import trunk_diameter_at


@pytest.fixture(scope="module")
def seed_skeleton():
    return load_seed_skeleton(PACKAGED_DATA_DIR / "seeds" / "tree2.json")


def test_seed_skeleton_is_metric_and_rooted(seed_skeleton):
    raw = json.loads((PACKAGED_DATA_DIR / "seeds" / "tree2.json").read_text())
    assert np.allclose(seed_skeleton.positions_m[0], 0.0)
    assert seed_skeleton.positions_m[:, 2].max() == pytest.approx(np.max(np.asarray(raw["trunk_points"])[:, 2]) / 100)
    assert len(np.unique(seed_skeleton.branch_ids)) == len(raw["branch_points"]) + 1
    assert seed_skeleton.radii_m[0] == pytest.approx(raw["trunk_radius"] / 100)
    # Each branch hangs from the trunk node nearest its first point.
    trunk = seed_skeleton.positions_m[seed_skeleton.branch_nodes(0)]
    for b in (1, 7, len(raw["branch_points"])):
        first = np.asarray(raw["branch_points"][b - 1][0]) / 100
        assert seed_skeleton.parent_branch(b) == 0
        assert seed_skeleton.attachment_node(b) == int(np.argmin(np.linalg.norm(trunk - first, axis=1)))
    traits = traits_from_skeleton(seed_skeleton)
    assert 2.5 < traits.tree_height_m < 3.5 and 4.0 < traits.trunk_diameter_cm < 6.0


def test_bad_seed_names_the_file(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text(json.dumps({"trunk_radius": 2.0, "trunk_points": [[0, 0, 0]]}))
    with pytest.raises(DatrInputError, match=r"broken.json.*lacks"):
        read_seed(path)


def test_tube_mesh_is_closed_per_branch_and_matches_radii(seed_skeleton):
    mesh = tube_mesh(seed_skeleton)
    n_branches = len(np.unique(seed_skeleton.branch_ids))
    tubes = trimesh.Trimesh(mesh.vertices, mesh.faces).split(only_watertight=False)
    assert len(tubes) == n_branches and all(t.is_watertight and t.volume > 0 for t in tubes)
    assert set(np.unique(mesh.face_attributes["branch_id"])) == set(np.unique(seed_skeleton.branch_ids))
    # A horizontal trunk section clear of branches has the skeleton's diameter (the seeds have
    # branches from 15 cm up, so take the clear height nearest 30 cm).
    traits = traits_from_skeleton(seed_skeleton)
    trunk = seed_skeleton.positions_m[seed_skeleton.branch_nodes(0)]
    branch_points = seed_skeleton.positions_m[seed_skeleton.branch_ids > 0]
    near_trunk = np.min(np.linalg.norm(branch_points[:, None] - trunk[None], axis=2), axis=1) < 0.08
    branch_z = branch_points[near_trunk, 2]
    heights = np.arange(0.2, 2.0, 0.005)
    clear = heights[[np.all(np.abs(branch_z - h) > 0.035) for h in heights]]
    height = float(clear[np.argmin(np.abs(clear - 0.3))])
    centre = [np.interp(height, trunk[:, 2], trunk[:, k]) for k in range(2)]
    diameter = section_diameter(mesh, height_m=height, centre_xy=centre, search_radius_m=0.05)
    # A horizontal cut through a trunk tilted by t is an ellipse of area pi r^2 / cos t, and
    # the 48-gon rings hold 0.3 % less area than their circles.
    k = int(np.searchsorted(trunk[:, 2], height))
    axis = trunk[k + 1] - trunk[k - 1]
    tilt_cos = axis[2] / np.linalg.norm(axis)
    assert diameter == pytest.approx(trunk_diameter_at(seed_skeleton, height) / np.sqrt(tilt_cos), abs=2e-4)
    # The leader's dome reaches the skeleton's surface height.
    assert mesh.vertices[:, 2].max() == pytest.approx(traits.tree_height_m, abs=0.01)
