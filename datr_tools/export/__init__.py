"""Exports: trait spreadsheets and the digital twin (cylinder model and skeleton files)."""

from datr_tools.export.qsm import export_qsm, qsm_cylinders, qsm_mesh, write_skeleton_ply
from datr_tools.export.tables import TreeRecord, read_trait_tables, write_trait_tables

__all__ = [
    "TreeRecord",
    "export_qsm",
    "qsm_cylinders",
    "qsm_mesh",
    "read_trait_tables",
    "write_skeleton_ply",
    "write_trait_tables",
]
