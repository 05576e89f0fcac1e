"""Tree traits: the project-wide definitions and their extraction."""

from datr_tools.traits.definitions import (
    BRANCH_VARIABLES,
    TREE_VARIABLES,
    BranchTraits,
    TraitConfig,
    TreeTraits,
    traits_from_skeleton,
)

__all__ = ["BRANCH_VARIABLES", "TREE_VARIABLES", "BranchTraits", "TraitConfig", "TreeTraits", "traits_from_skeleton"]
