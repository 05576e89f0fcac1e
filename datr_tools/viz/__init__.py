"""Views of every stage: matplotlib figures, pyvista scenes and ipywidgets checkers.

The stages never import this package; notebooks, the command line and tests do. Submodules are
imported explicitly (``from datr_tools.viz.common import show_plotter``) so that importing one
view does not pull in the others.
"""
