"""Property-based tests (hypothesis): the readers and the configuration parser refuse anything
they cannot use with a DatrInputError, never another exception."""

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from datr_tools.config import Config, leaf_fields
from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera
from datr_tools.io.clouds import read_cloud
from datr_tools.io.images import read_depth, read_rgb
from datr_tools.io.zed_cloud import read_zed_cloud

SETTINGS = settings(
    max_examples=int(os.environ.get("DATR_HYPOTHESIS_EXAMPLES", "40")),
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


def _only_input_errors(function, *args, **kwargs):
    """Call ``function``; a DatrInputError is fine, any other exception fails the test."""
    with contextlib.suppress(DatrInputError):
        function(*args, **kwargs)


def _file(suffix: str, data: bytes) -> Path:
    folder = Path(tempfile.mkdtemp(prefix="datr_prop_"))
    path = folder / f"f{suffix}"
    path.write_bytes(data)
    return path


@SETTINGS
@given(
    data=st.binary(max_size=4000),
    suffix=st.sampled_from([".ply", ".npy", ".xyz", ".csv", ".pcd", ".las", ".e57", ".obj", ".stl"]),
)
def test_random_bytes_never_raise_anything_but_input_errors(data, suffix):
    path = _file(suffix, data)
    _only_input_errors(read_cloud, path, units="m")
    if suffix == ".ply":
        _only_input_errors(read_zed_cloud, path)


@SETTINGS
@given(
    data=st.binary(max_size=3000),
    prefix=st.sampled_from([b"", b"\x89PNG\r\n\x1a\n", b"\xff\xd8\xff", b"\x93NUMPY\x01\x00"]),
    suffix=st.sampled_from([".png", ".jpg", ".npy"]),
)
def test_random_images_and_depths_never_raise_anything_but_input_errors(data, prefix, suffix):
    path = _file(suffix, prefix + data)
    if suffix != ".npy":
        _only_input_errors(read_rgb, path)
    _only_input_errors(read_depth, path)


_WORDS = st.sampled_from(
    [
        "ply",
        "format",
        "element",
        "property",
        "comment",
        "end_header",
        "vertex",
        "face",
        "list",
        "uchar",
        "int",
        "float",
        "double",
        "x",
        "y",
        "z",
        "ascii",
        "binary_little_endian",
        "binary_big_endian",
        "1.0",
        "units",
        "m",
        "mm",
        "many",
        "-3",
        "0",
        "7",
        "99999999",
        "nan",
    ]
)


@SETTINGS
@given(
    lines=st.lists(st.lists(_WORDS, min_size=1, max_size=5), max_size=12),
    body=st.binary(max_size=600),
    vertices=st.integers(min_value=-2, max_value=60),
    end=st.booleans(),
)
def test_random_ply_headers_never_raise_anything_but_input_errors(lines, body, vertices, end):
    header = [
        "ply",
        "format binary_little_endian 1.0",
        f"element vertex {vertices}",
        "property float x",
        "property float y",
        "property float z",
    ]
    header += [" ".join(words) for words in lines]
    text = "\n".join(header) + ("\nend_header\n" if end else "\n")
    path = _file(".ply", text.encode() + body)
    _only_input_errors(read_cloud, path, units="mm")
    _only_input_errors(read_zed_cloud, path)


_JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**6), 10**6)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)


def _config_types():
    from datr_tools.mask.pipeline import MaskConfig
    from datr_tools.pipeline import PipelineConfig
    from datr_tools.synth.dataset import SynthConfig
    from datr_tools.traits.extract import ExtractionConfig

    return [MaskConfig, PipelineConfig, ExtractionConfig, SynthConfig]


def _field_keys(kind) -> st.SearchStrategy:
    names = [name for name, _, _ in leaf_fields(kind)]
    return st.sampled_from(names)


@SETTINGS
@pytest.mark.parametrize("kind", _config_types(), ids=lambda k: k.__name__)
@given(data=st.data())
def test_random_configuration_dicts_never_raise_anything_but_input_errors(kind, data):
    # random values at real (dotted) keys, and random keys
    values = data.draw(st.dictionaries(_field_keys(kind), _JSON, max_size=4))
    _only_input_errors(kind().with_values, values)
    _only_input_errors(kind.from_dict, data.draw(st.dictionaries(st.text(max_size=10), _JSON, max_size=4)))
    nested = {}
    for key, value in values.items():
        node = nested
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    _only_input_errors(kind.from_dict, nested, source="c.json")


def _nearby(value, factor):
    """A valid value near a default: floats scaled a little (inside any range of the default), others kept."""
    if isinstance(value, float) and math.isfinite(value):
        return value * factor
    if isinstance(value, tuple):
        return tuple(_nearby(v, factor) for v in value)
    return value


@SETTINGS
@pytest.mark.parametrize("kind", _config_types(), ids=lambda k: k.__name__)
@given(data=st.data())
def test_a_valid_configuration_round_trips_through_json(kind, data):
    names = data.draw(st.lists(_field_keys(kind), max_size=5, unique=True))
    factor = data.draw(st.floats(min_value=0.95, max_value=1.0))
    defaults = kind()
    changes = {}
    for name in names:
        value = defaults
        for part in name.split("."):
            value = getattr(value, part)
        changes[name] = _nearby(value, factor)
    try:
        config = defaults.with_values(changes)
    except DatrInputError:  # a check across fields (e.g. a range that must end below another value) refused them
        assume(False)
    text = json.dumps(config.to_dict())
    again = kind.from_dict(json.loads(text))
    assert again == config and isinstance(again, Config)


@SETTINGS
@given(fx=st.floats(), cx=st.floats(), depth_scale=st.floats(), pose=st.lists(st.floats(), min_size=16, max_size=16))
def test_camera_json_values_are_checked(fx, cx, depth_scale, pose):
    data = {
        "fx": fx,
        "fy": 500.0,
        "cx": cx,
        "cy": 200.0,
        "width": 400,
        "height": 300,
        "depth_scale": depth_scale,
        "pose": np.reshape(pose, (4, 4)).tolist(),
    }
    try:
        camera = Camera.from_dict(data, source="camera.json")
    except DatrInputError as error:
        assert "camera.json" in str(error)
        return
    assert camera.fx > 0 and math.isfinite(camera.cx) and camera.depth_scale > 0
    rotation = camera.pose[:3, :3]
    assert np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-3) and np.linalg.det(rotation) > 0
