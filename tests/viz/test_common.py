"""Live or static 3D views, the colour convention and the notebooks' output files, without a screen."""

import sys

import numpy as np
import pytest

from datr_tools.viz import common


@pytest.fixture
def in_kernel(monkeypatch):
    """As inside a Jupyter kernel with a front end (what JupyterLab starts), nothing forcing static views."""
    monkeypatch.delenv("PYVISTA_OFF_SCREEN", raising=False)
    monkeypatch.delenv("DATR_STATIC_VIEWS", raising=False)
    monkeypatch.setattr(common, "in_jupyter_kernel", lambda: True)
    monkeypatch.setenv(
        "JPY_SESSION_NAME", "notebooks/00_synthetic_orchard.ipynb"
    )  # what jupyter_server gives its kernels


def test_views_are_static_without_a_front_end(monkeypatch):
    monkeypatch.setenv("PYVISTA_OFF_SCREEN", "true")
    assert common.view_mode()[0] == "static" and "PYVISTA_OFF_SCREEN" in common.view_mode()[1]
    monkeypatch.delenv("PYVISTA_OFF_SCREEN")
    monkeypatch.delenv("DATR_STATIC_VIEWS", raising=False)
    assert not common.in_jupyter_kernel()  # pytest is plain Python
    assert common.view_mode() == ("static", "not running in a Jupyter kernel")
    plotter = common.new_plotter(window_size=(120, 90))
    assert plotter.off_screen and not plotter.notebook
    plotter.add_mesh(__import__("pyvista").Sphere(), color=common.COLOURS["trunk"])
    picture = common.show_plotter(plotter)
    assert picture.size == (120, 90)
    red = np.asarray(picture)[..., 0].astype(int) - np.asarray(picture)[..., 1]
    assert (red > 100).sum() > 100  # the sphere is drawn, in the trunk's red


def test_a_kernel_nobody_watches_gets_pictures(in_kernel, monkeypatch):
    monkeypatch.delenv("JPY_SESSION_NAME")  # as under nbmake / nbclient
    monkeypatch.delenv("DATR_LIVE_VIEWS", raising=False)
    assert common.notebook_front_end() is None
    mode, why = common.view_mode()
    assert mode == "static" and "no notebook front end" in why
    assert not common.new_plotter().notebook
    monkeypatch.setenv("DATR_LIVE_VIEWS", "1")
    assert common.notebook_front_end() == "declared by DATR_LIVE_VIEWS"


def test_views_are_live_in_a_kernel_with_trame(in_kernel):
    if not common.trame_available():
        pytest.fail('trame is not installed: the set-up installs "pyvista[jupyter]" (environment.txt)')
    assert common.view_mode() == ("live", "trame view in Jupyter server: drag to turn, scroll to zoom")
    plotter = common.new_plotter(window_size=(120, 90))
    assert plotter.notebook  # pyvista's notebook mode: the trame backend draws it live
    plotter.close()
    assert not common.new_plotter(notebook=False).notebook
    assert not common.offscreen_plotter().notebook


def test_views_fall_back_to_pictures_when_trame_does_not_import(in_kernel, monkeypatch):
    monkeypatch.setitem(sys.modules, "trame_pyvista.jupyter", None)  # import raises ImportError
    assert not common.trame_available()
    mode, why = common.view_mode()
    assert mode == "static" and "pyvista[jupyter]" in why
    assert not common.new_plotter().notebook
    monkeypatch.setenv("DATR_STATIC_VIEWS", "1")
    assert common.view_mode() == ("static", "DATR_STATIC_VIEWS is set")
    assert "static pictures" in common.describe_views()


def test_one_colour_convention():
    from datr_tools.viz import mask_checker, skeleton_checker, synth

    assert skeleton_checker.TRUNK_COLOUR == common.COLOURS["trunk"] == synth.LABEL_COLOURS["target_tree"]
    assert tuple(mask_checker.KEPT_COLOUR) == common.COLOURS["kept"]
    assert tuple(mask_checker.DROPPED_COLOUR) == common.COLOURS["dropped"]
    palette = common.branch_palette(range(13))
    assert palette[0] == common.COLOURS["trunk"]
    others = {palette[b] for b in range(1, 13)}
    assert len(others) == 12 and not others & set(common.COLOURS.values())
    assert set(common.COLOUR_MEANINGS) == set(common.COLOURS)
    assert common.colour("kept", unit=True) == tuple(c / 255 for c in common.COLOURS["kept"])


def test_outputs_dir_and_link(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    folder = common.outputs_dir("traits")
    assert folder == (tmp_path / "outputs" / "traits").resolve() and folder.is_dir()
    monkeypatch.setenv("DATR_OUTPUTS", str(tmp_path / "elsewhere"))
    assert common.outputs_dir() == (tmp_path / "elsewhere").resolve()
    (folder / "t.xlsx").write_bytes(b"x")
    assert str(folder / "t.xlsx") in common.file_link(folder / "t.xlsx", "the spreadsheet")
    monkeypatch.setattr(common, "in_jupyter_kernel", lambda: True)
    link = common.file_link(folder / "t.xlsx", "the spreadsheet")
    assert 'href="outputs/traits/t.xlsx"' in link.data and "the spreadsheet" in link.data
