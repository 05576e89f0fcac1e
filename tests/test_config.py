import dataclasses
import importlib
import json
import pkgutil

import pytest

import datr_tools
from datr_tools.config import Config, leaf_fields, value_from_text
from datr_tools.errors import DatrInputError
from datr_tools.mask.pipeline import MaskConfig
from datr_tools.pipeline import PipelineConfig
from datr_tools.recon.zed_planar import ZedPlanarConfig
from datr_tools.synth.generator import TreeConfig
from datr_tools.traits.extract import ExtractionConfig


def _configuration_classes() -> list[type]:
    found = []
    for module in pkgutil.walk_packages(datr_tools.__path__, "datr_tools."):
        if module.name.endswith("__main__"):
            continue
        for name, value in vars(importlib.import_module(module.name)).items():
            if (
                isinstance(value, type)
                and dataclasses.is_dataclass(value)
                and value.__module__ == module.name
                and name.endswith("Config")
            ):
                found.append(value)
    return found


CONFIGS = _configuration_classes()


def test_every_configuration_dataclass_uses_the_one_mechanism():
    assert len(CONFIGS) >= 30
    assert [c.__name__ for c in CONFIGS if not issubclass(c, Config)] == []
    assert [c.__name__ for c in CONFIGS if not c.__dataclass_params__.frozen] == []


@pytest.mark.parametrize("kind", CONFIGS, ids=lambda c: c.__name__)
def test_round_trip_through_json_and_the_same_strictness(kind):
    config = kind()
    assert kind.from_dict(json.loads(json.dumps(config.to_dict()))) == config
    assert kind.from_dict({}) == config
    with pytest.raises(DatrInputError, match=f"{kind.__name__}: unknown key 'no_such_key'"):
        kind.from_dict({"no_such_key": 1})
    for item in dataclasses.fields(kind)[:1]:
        with pytest.raises(DatrInputError, match=f"{kind.__name__}"):
            kind.from_dict({item.name: object()})


def test_nested_keys_are_named_with_dots_and_types_checked():
    with pytest.raises(DatrInputError, match=r"MaskConfig: unknown key 'sky\.colour_tol'"):
        MaskConfig.from_dict({"sky": {"colour_tol": 1}})
    with pytest.raises(DatrInputError, match=r"MaskConfig 'segment\.threshold' must be a number, got 'x'"):
        MaskConfig.from_dict({"segment": {"threshold": "x"}})
    with pytest.raises(DatrInputError, match=r"'use_prior_mask' must be true or false, got 1"):
        MaskConfig.from_dict({"use_prior_mask": 1})
    with pytest.raises(DatrInputError, match=r"'neighbours\.kmeans_iterations' must be an integer, got 2\.5"):
        MaskConfig.from_dict({"neighbours": {"kmeans_iterations": 2.5}})
    with pytest.raises(DatrInputError, match=r"'sky' must be an object"):
        MaskConfig.from_dict({"sky": 3})
    assert MaskConfig.from_dict({"ground": {"min_height_m": 0}}).ground.min_height_m == 0.0
    assert isinstance(MaskConfig.from_dict({"ground": {"min_height_m": 0}}).ground.min_height_m, float)
    assert MaskConfig.from_dict({"depth_colour_range_m": [1, 4]}).depth_colour_range_m == (1.0, 4.0)
    with pytest.raises(DatrInputError, match="depth_colour_range_m"):
        MaskConfig.from_dict({"depth_colour_range_m": [1, 2, 3]})
    assert TreeConfig.from_dict({"lean_range_deg": [0, 2]}).lean_range_deg == (0.0, 2.0)


def test_dotted_changes_check_like_the_file_does():
    config = ExtractionConfig().with_values({"skeleton.level_width_cm": 3, "traits.min_branch_length_cm": 5.0})
    assert config.skeleton.level_width_cm == 3.0 and config.traits.min_branch_length_cm == 5.0
    assert MaskConfig().with_values({"segment": {"enabled": False}}) == MaskConfig().with_values(
        {"segment.enabled": False}
    )
    with pytest.raises(DatrInputError, match=r"ExtractionConfig: unknown key 'skeleton\.nope'"):
        ExtractionConfig().with_values({"skeleton.nope": 1})
    with pytest.raises(DatrInputError, match=r"'skeleton\.level_width_cm' must be a number"):
        ExtractionConfig().with_values({"skeleton.level_width_cm": "wide"})
    assert ExtractionConfig().with_values({}) == ExtractionConfig()


def test_values_from_command_line_text():
    assert value_from_text("0.5", float, key="k") == 0.5
    assert value_from_text("yes", bool, key="k") is True
    assert value_from_text("3", int, key="k") == 3
    assert value_from_text("3", str, key="k") == "3"
    assert value_from_text("none", float | None, key="k") is None
    assert value_from_text("1.5,2", tuple[float, float], key="k") == (1.5, 2.0)
    assert value_from_text("[1, 2]", tuple[float, float], key="k") == (1.0, 2.0)
    with pytest.raises(DatrInputError, match="'--x' must be an integer, got 'two'"):
        value_from_text("two", int, key="--x")
    with pytest.raises(DatrInputError, match="must be true or false"):
        value_from_text("maybe", bool, key="--x")


def test_leaf_fields_walk_nested_configurations():
    names = [name for name, _, _ in leaf_fields(MaskConfig)]
    assert "neighbours.max_depthless_reach_m" in names and "method" in names and "neighbours" not in names


def test_pipeline_configuration_reads_its_method_configuration():
    config = PipelineConfig(method="zed-planar", recon=ZedPlanarConfig(max_frames=2))
    again = PipelineConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert again == config and again.recon == ZedPlanarConfig(max_frames=2)
    assert PipelineConfig.from_dict({}) == PipelineConfig()
    with pytest.raises(DatrInputError, match=r"PipelineConfig 'method' must be one of"):
        PipelineConfig.from_dict({"method": "magic"})
    with pytest.raises(DatrInputError, match=r"ZedPlanarConfig: unknown key 'samples'"):
        PipelineConfig.from_dict({"method": "zed-planar", "recon": {"samples": 2}})
    with pytest.raises(DatrInputError, match=r"PipelineConfig: unknown key 'masking'"):
        PipelineConfig.from_dict({"masking": {}})
