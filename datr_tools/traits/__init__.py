"""Tree traits: the project-wide definitions and their extraction from point clouds."""

from datr_tools.traits.definitions import (
    BRANCH_VARIABLES,
    TREE_VARIABLES,
    BranchTraits,
    TraitConfig,
    TreeTraits,
    traits_from_skeleton,
)
from datr_tools.traits.extract import ExtractionConfig, ExtractionResult, extract_traits, extract_traits_from_file
from datr_tools.traits.trunk import TrunkFit, TrunkFitConfig, fit_trunk_section

__all__ = [
    "BRANCH_VARIABLES",
    "TREE_VARIABLES",
    "BranchTraits",
    "TraitConfig",
    "TreeTraits",
    "traits_from_skeleton",
    "ExtractionConfig",
    "ExtractionResult",
    "extract_traits",
    "extract_traits_from_file",
    "TrunkFit",
    "TrunkFitConfig",
    "fit_trunk_section",
]
