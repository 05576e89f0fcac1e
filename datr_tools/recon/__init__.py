"""Reconstruction: one interface (:func:`reconstruct`), several methods behind it.

Built-in methods: ``zed-single`` (the masked single-frame ZED cloud), ``zed-planar`` (trajectory
frames fused with their poses) and ``external`` (another tool's reconstruction read from a
folder). A new method is a module that decorates its function with :func:`register_method`;
add the module to ``BACKEND_MODULES`` (keep heavy imports inside the function).
"""

import importlib

from datr_tools.recon.base import (
    DEFAULT_METHOD,
    CrownOption,
    Reconstruction,
    ReconstructionMethod,
    available_methods,
    get_method,
    reconstruct,
    register_method,
)
from datr_tools.recon.capture import FrameFiles, TreeCapture, capture_sources, open_tree_captures

BACKEND_MODULES = (
    "datr_tools.recon.zed_single",
    "datr_tools.recon.zed_planar",
    "datr_tools.recon.external",
    "datr_tools.recon.mmrecon_backend",
)

for _module in BACKEND_MODULES:
    importlib.import_module(_module)

__all__ = [
    "DEFAULT_METHOD",
    "CrownOption",
    "Reconstruction",
    "ReconstructionMethod",
    "available_methods",
    "get_method",
    "reconstruct",
    "register_method",
    "FrameFiles",
    "TreeCapture",
    "capture_sources",
    "open_tree_captures",
    "BACKEND_MODULES",
]
