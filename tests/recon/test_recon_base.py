from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.recon import Reconstruction, available_methods, get_method, reconstruct, register_method
from datr_tools.recon.base import _REGISTRY


def test_builtin_methods_are_registered_with_configs():
    methods = available_methods()
    assert {"zed-single", "zed-planar", "external"} <= set(methods)
    for entry in methods.values():
        entry.config_type()  # every configuration has defaults
        assert entry.description


def test_unknown_method_names_the_available_ones():
    with pytest.raises(DatrInputError, match="zed-single"):
        get_method("no-such-method")


@dataclass(frozen=True)
class _ShiftConfig(Config):
    shift_m: float = 0.5


def test_a_registered_method_is_called_with_its_config_and_timed():
    @register_method("test-shift", config_type=_ShiftConfig, description="the partial cloud shifted along x")
    def shift(tree, masked, *, config, debug=False):
        return Reconstruction(masked.points_camera_m + [config.shift_m, 0, 0], method="ignored", debug={"seen": True})

    try:
        masked = SimpleNamespace(points_camera_m=np.zeros((5, 3)))
        result = reconstruct(None, masked, method="test-shift", config=_ShiftConfig(2.0))
        assert result.method == "test-shift" and result.config == {"shift_m": 2.0}
        np.testing.assert_allclose(result.points_m[:, 0], 2.0)
        assert result.seconds >= 0 and result.debug == {}  # debug kept only when asked
        assert reconstruct(None, masked, method="test-shift", debug=True).debug == {"seen": True}
        with pytest.raises(DatrInputError, match="_ShiftConfig"):
            reconstruct(None, masked, method="test-shift", config=object())
    finally:
        _REGISTRY.pop("test-shift")


def test_reconstruction_rejects_empty_or_broken_clouds():
    with pytest.raises(DatrInputError, match="empty"):
        Reconstruction(np.zeros((0, 3)), method="m")
    with pytest.raises(DatrInputError, match="non-finite"):
        Reconstruction(np.array([[0.0, np.nan, 1.0]]), method="m")
    with pytest.raises(DatrInputError, match="together"):
        Reconstruction(np.zeros((3, 3)), method="m", mesh_vertices_m=np.zeros((3, 3)))
    points = np.ones((4, 3))
    reconstruction = Reconstruction(points, method="m")
    points[:] = 5  # the input stays the caller's
    assert not reconstruction.points_m.flags.writeable and reconstruction.points_m.max() == 1.0
