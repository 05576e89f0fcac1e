"""Whole orchard rows: a robot pass along a row, the trees found in it, and their traits run on Dask.

:mod:`~datr_tools.row.passes` reads a row pass (frames in time order with their poses),
:mod:`~datr_tools.row.find` finds the trees along it and writes each tree's capture,
:mod:`~datr_tools.row.run` runs the pipeline on every tree as a ``dask.distributed`` task and
writes the row's spreadsheet and picture.
"""
