"""Every notebook as a workshop participant runs it: JupyterLab in headless Chromium, Run All Cells.

For each notebook the test asserts that no cell fails or writes an error or a warning, that
every 3D view is a live trame view (dragging it turns the tree: its pixels change), and that
moving a slider of each checker says "updating…" and then changes the picture it shows. The run
time of each notebook (Run All Cells until the last cell is done) is recorded, printed at the end
of the session and written to ``notebooks/outputs/browser_run_times.json``. With
``DATR_SAVE_SCREENSHOTS=1`` the key views are saved into ``docs/images/notebooks/``.

The server runs on 127.0.0.1, on a free port with a random token, on a copy of the notebooks
(JupyterLab never writes into the real ones); the module's fixture stops it, kernels included,
whatever the outcome.
"""

from __future__ import annotations

import io
import json
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest

from .lab import REPO, NotebookPage, start_browser, start_lab

NOTEBOOKS = sorted((REPO / "notebooks").glob("*.ipynb"))
SCREENSHOTS = REPO / "docs" / "images" / "notebooks"
RUN_TIMES: dict[str, dict] = {}
NOTEBOOK_TIMEOUT_S = 300

# The slider each checker's test moves, the key that moves it by one step, and the picture that
# must change: the mask checker's stage overlay, the skeleton checker's 3D view.
CHECKER_SLIDERS = {
    "datr-mask-checker": ("datr-option-segment-threshold", "ARROW_LEFT", ".datr-overlay"),
    "datr-skeleton-checker": ("datr-option-skeleton-level-width-cm", "ARROW_RIGHT", ".datr-view3d"),
}
SCREENSHOT_NAMES = {"datr-mask-checker": "mask_checker", "datr-skeleton-checker": "skeleton_checker"}


def expected_3d_views(notebook: Path) -> int:
    """3D views the notebook shows: one per ``show_plotter(`` call and one per checker widget."""
    cells = json.loads(notebook.read_text())["cells"]
    count = 0
    for cell in cells:
        if cell["cell_type"] != "code":
            continue
        source = "".join(cell["source"])
        count += len(re.findall(r"\bshow_plotter\(", source))
        count += len(re.findall(r"\b\w*[cC]hecker\b[^\n]*\.widget\(", source))
    return count


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)


def changed_fraction(before: bytes, after: bytes) -> float:
    """Share of pixels that differ by more than 24 levels in some channel."""
    a, b = _pixels(before), _pixels(after)
    if a.shape != b.shape:
        return 1.0
    return float((np.abs(a - b).max(axis=-1) > 24).mean())


def _centre(driver, element) -> None:
    driver.execute_script("arguments[0].scrollIntoView({block: 'center', inline: 'nearest'});", element)
    time.sleep(0.3)


def _has_picture(png: bytes) -> bool:
    """Something is drawn inside the element (its centre is not one flat colour)."""
    pixels = _pixels(png)
    h, w = pixels.shape[:2]
    centre = pixels[h // 8 : h - h // 8, w // 8 : w - w // 8]
    background = np.median(centre.reshape(-1, 3), axis=0)
    return float((np.abs(centre - background).max(axis=-1) > 40).mean()) > 0.005


def _settled(element, label: str, timeout_s: float = 60) -> bytes:
    """The element's picture once it shows something and two shots a second apart agree."""
    previous = None

    def steady():
        nonlocal previous
        png = element.screenshot_as_png
        same = previous is not None and changed_fraction(previous, png) == 0.0
        previous = png
        return png if same and _has_picture(png) else None

    return NotebookPage.wait(steady, timeout_s, f"{label} to show a steady picture")


def assert_live(driver, view, label: str) -> bytes:
    """Drag across a trame view and wait for its pixels to change; returns the picture before."""
    from selenium.webdriver.common.action_chains import ActionChains

    _centre(driver, view)
    before = _settled(view, label)
    width = view.size["width"]
    ActionChains(driver).move_to_element(view).click_and_hold().move_by_offset(width // 6, 10).move_by_offset(
        width // 6, 10
    ).release().perform()
    NotebookPage.wait(
        lambda: changed_fraction(before, view.screenshot_as_png) > 0.01,
        30,
        f"{label} to turn when dragged (a live view)",
        poll_s=0.5,
    )
    return before


def assert_slider_updates(driver, checker, css_class: str) -> None:
    """Move the checker's test slider one step; it must say "updating…" and then change its picture."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    option, key, picture_css = CHECKER_SLIDERS[css_class]
    slider = checker.find_element(By.CSS_SELECTOR, f".{option}")
    picture = checker.find_element(By.CSS_SELECTOR, picture_css)
    status = checker.find_element(By.CSS_SELECTOR, ".datr-status")
    _centre(driver, picture)
    before = _settled(picture, f"{css_class}'s picture")
    _centre(driver, slider)
    handle = slider.find_element(By.CSS_SELECTOR, ".noUi-handle")
    handle.click()
    handle.send_keys(getattr(Keys, key))
    states = []

    def done():
        state = status.find_element(By.CSS_SELECTOR, "[data-state]").get_attribute("data-state")
        states.append(state)
        return "updating\u2026" in states and state != "updating\u2026"

    NotebookPage.wait(done, 120, f"{css_class} to recompute after its slider moved", poll_s=0.2)
    assert states[-1] == "up to date", f"{css_class}: {status.text}"
    _centre(driver, picture)
    NotebookPage.wait(
        lambda: changed_fraction(before, picture.screenshot_as_png) > 0.001,
        30,
        f"{css_class}'s picture to change after the slider moved",
        poll_s=0.5,
    )


def save_screenshot(driver, element, name: str) -> None:
    """The element as ``docs/images/notebooks/<name>.png`` (the window grown to hold it whole)."""
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    size = driver.get_window_size()
    height = int(element.size["height"]) + 200
    if height > size["height"]:
        driver.set_window_size(size["width"], min(height, 4000))
        time.sleep(1.0)
    driver.execute_script("arguments[0].scrollIntoView({block: 'start'});", element)
    time.sleep(1.5)
    (SCREENSHOTS / f"{name}.png").write_bytes(element.screenshot_as_png)
    driver.set_window_size(size["width"], size["height"])
    time.sleep(0.5)


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    server = start_lab(tmp_path_factory.mktemp("jupyterlab"), NOTEBOOKS)
    try:
        yield server
    finally:
        server.stop()
        times = REPO / "notebooks" / "outputs" / "browser_run_times.json"
        times.parent.mkdir(parents=True, exist_ok=True)
        times.write_text(json.dumps({"cpu_count": os.cpu_count(), "notebooks": RUN_TIMES}, indent=2))


@pytest.fixture(scope="module")
def browser():
    driver = start_browser()
    try:
        yield driver
    finally:
        driver.quit()


def test_the_server_is_local_and_needs_its_token(lab):
    import urllib.error
    import urllib.request

    assert lab.url.startswith("http://127.0.0.1:")
    with pytest.raises(urllib.error.HTTPError) as refused:
        urllib.request.urlopen(f"{lab.url}/api/sessions", timeout=10)
    assert refused.value.code == 403
    refused.value.close()
    assert lab.api("/api/sessions") == []


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_live_in_jupyterlab(notebook, lab, browser):
    from selenium.webdriver.common.by import By

    page = NotebookPage(browser, lab, notebook.name)
    load_before = os.getloadavg()[0]  # other jobs on the machine slow the notebooks down: recorded with the times
    opened = time.monotonic()
    page.open()
    open_s = time.monotonic() - opened
    try:
        run_s = page.run_all(NOTEBOOK_TIMEOUT_S)
        RUN_TIMES[notebook.name] = {
            "open_s": round(open_s, 1),
            "run_all_s": round(run_s, 1),
            "cells_s": page.cell_seconds(),
            "load_avg_1min_before_after": [round(load_before, 2), round(os.getloadavg()[0], 2)],
        }
        problems = page.problems()
        assert not problems, "\n".join(problems)
        save = os.environ.get("DATR_SAVE_SCREENSHOTS", "") not in ("", "0")

        checkers = {css: browser.find_elements(By.CSS_SELECTOR, f".{css}") for css in CHECKER_SLIDERS}
        views = browser.find_elements(By.CSS_SELECTOR, "iframe.pyvista")
        static = browser.find_elements(By.CSS_SELECTOR, ".datr-static")
        assert not static, f"{len(static)} checker view(s) are static pictures in JupyterLab"
        assert len(views) == expected_3d_views(notebook), (
            f"{len(views)} live 3D views, the notebook shows {expected_3d_views(notebook)}"
        )
        for k, view in enumerate(views):
            before = assert_live(browser, view, f"3D view {k + 1} of {len(views)}")
            if save:
                SCREENSHOTS.mkdir(parents=True, exist_ok=True)
                (SCREENSHOTS / f"{notebook.stem}_3d_{k + 1}.png").write_bytes(before)
        for css, found in checkers.items():
            for checker in found:
                if save:
                    save_screenshot(browser, checker, f"{notebook.stem}_{SCREENSHOT_NAMES[css]}")
                assert_slider_updates(browser, checker, css)
        RUN_TIMES[notebook.name].update(
            views=len(views),
            checkers=sum(len(f) for f in checkers.values()),
            checks_s=round(time.monotonic() - opened - open_s - run_s, 1),
        )
    finally:
        try:
            lab.shutdown_kernels()
            page.close()
        except Exception:
            pass
