"""A JupyterLab server and a headless Chromium for the browser tests.

:func:`start_lab` starts ``jupyter lab`` on 127.0.0.1 on a free port with a random token, in a
folder of its own (a copy of the notebooks: the real ones are never autosaved into), with
settings that keep the test deterministic (every cell in the page, no news pop-up);
:meth:`Lab.stop` ends it with every kernel it started. :func:`start_browser` opens Debian's
chromium through its chromedriver. :class:`NotebookPage` drives one notebook through the
JupyterLab application object (``--LabApp.expose_app_in_browser``): run all cells, wait, read
the outputs from the notebook model.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
# A cell's call that shows a 3D view (a checker's widget counts apart: CHECKER_WIDGET)
VIEW_CALL = r"\b(?:show_plotter|show_3d)\("
CHECKER_WIDGET = r"\b\w*[cC]hecker\b[^\n]*\.widget\("
CHROMIUM = os.environ.get("DATR_CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("DATR_CHROMEDRIVER", "/usr/bin/chromedriver")

# JupyterLab user settings for the test (JUPYTERLAB_SETTINGS_DIR): render every cell (no
# windowing, so that every output stays in the page), no news or update pop-ups, no autosave.
LAB_SETTINGS = {
    "@jupyterlab/notebook-extension/tracker.jupyterlab-settings": {"windowingMode": "none", "recordTiming": True},
    "@jupyterlab/apputils-extension/notification.jupyterlab-settings": {"fetchNews": "false", "checkForUpdates": False},
    "@jupyterlab/docmanager-extension/plugin.jupyterlab-settings": {"autosave": False},
}
# The environment variables that would make the notebooks' views static: the test wants what a
# participant gets in JupyterLab (make test exports PYVISTA_OFF_SCREEN and MPLBACKEND=Agg).
STATIC_SWITCHES = ("PYVISTA_OFF_SCREEN", "DATR_STATIC_VIEWS", "MPLBACKEND")


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@dataclass
class Lab:
    """A running JupyterLab: its process, URL, token and folder."""

    process: subprocess.Popen
    port: int
    token: str
    root: Path
    log_path: Path
    stopped: bool = field(default=False)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def api(self, path: str, method: str = "GET"):
        request = urllib.request.Request(
            f"{self.url}{path}", method=method, headers={"Authorization": f"token {self.token}"}
        )
        with urllib.request.urlopen(request, timeout=10) as response:
            body = response.read()
        return json.loads(body) if body else None

    def shutdown_kernels(self) -> None:
        for session in self.api("/api/sessions"):
            self.api(f"/api/sessions/{session['id']}", method="DELETE")

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def stop(self) -> None:
        """End the server and everything it started (kernels, their trame servers): the process group."""
        if self.stopped:
            return
        self.stopped = True
        if self.process.poll() is None:
            try:
                os.killpg(self.process.pid, signal.SIGTERM)
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(timeout=10)
            except ProcessLookupError:
                pass
        with contextlib.suppress(ProcessLookupError, PermissionError):  # kernels that outlived the server in its group
            os.killpg(self.process.pid, signal.SIGKILL)


def lab_environment(extra_pythonpath: tuple[str, ...] = ()) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in STATIC_SWITCHES}
    env["PYTHONPATH"] = os.pathsep.join([*extra_pythonpath, str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])
    env.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    return env


def start_lab(folder: Path, notebooks: list[Path], *, timeout_s: float = 120) -> Lab:
    """Copy ``notebooks`` into ``folder/notebooks`` and serve ``folder`` with JupyterLab."""
    (folder / "notebooks").mkdir(parents=True, exist_ok=True)
    for notebook in notebooks:
        shutil.copy2(notebook, folder / "notebooks" / notebook.name)
    settings = folder / ".lab-settings"
    for name, values in LAB_SETTINGS.items():
        (settings / name).parent.mkdir(parents=True, exist_ok=True)
        (settings / name).write_text(json.dumps(values))
    env = lab_environment()
    env.update(
        JUPYTERLAB_SETTINGS_DIR=str(settings),
        JUPYTERLAB_WORKSPACES_DIR=str(folder / ".lab-workspaces"),
        JUPYTER_RUNTIME_DIR=str(folder / ".jupyter-runtime"),
        DATR_OUTPUTS=str(folder / "notebooks" / "outputs"),
    )
    port, token = free_port(), secrets.token_hex(16)
    log_path = folder / "jupyterlab.log"
    command = [
        sys.executable,
        "-m",
        "jupyterlab",
        "--no-browser",
        "--ip=127.0.0.1",
        f"--port={port}",
        "--port-retries=0",
        f"--IdentityProvider.token={token}",
        f"--ServerApp.root_dir={folder}",
        "--LabApp.expose_app_in_browser=True",
        "--allow-root",
    ]
    with open(log_path, "wb") as log:
        process = subprocess.Popen(
            command, cwd=folder, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )
    lab = Lab(process, port, token, folder, log_path)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            lab.stop()
            raise RuntimeError(f"JupyterLab exited with {process.returncode}:\n{lab.log()[-3000:]}")
        try:
            lab.api("/api/status")
            return lab
        except OSError:
            time.sleep(0.5)
    lab.stop()
    raise RuntimeError(f"JupyterLab did not answer within {timeout_s:.0f} s:\n{lab.log()[-3000:]}")


def start_browser(width: int = 1400, height: int = 1600):
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    for path in (CHROMIUM, CHROMEDRIVER):
        if not Path(path).exists():
            raise RuntimeError(
                f"{path} is missing: the set-up (scripts/setup.sh) installs Debian's chromium and chromium-driver"
            )
    options = Options()
    options.binary_location = CHROMIUM
    for argument in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        f"--window-size={width},{height}",
        "--hide-scrollbars",
        "--force-device-scale-factor=1",
    ):
        options.add_argument(argument)
    return webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)


# JavaScript run in the page: the notebook's state from JupyterLab's own model.
_STATE_JS = """
const app = window.jupyterapp;
const panel = app && app.shell.currentWidget;
if (!panel || !panel.content || !panel.sessionContext) { return null; }
const cells = panel.content.widgets.map((cell, index) => {
  const model = cell.model;
  if (model.type !== 'code') { return {index, type: model.type}; }
  const timing = model.getMetadata('execution') || {};
  const began = Date.parse(timing['iopub.execute_input'] || ''), ended = Date.parse(timing['shell.execute_reply'] || '');
  return {index, type: 'code', count: model.executionCount, prompt: cell.promptNode ? cell.promptNode.textContent : '',
          outputs: model.outputs.toJSON(), source: model.sharedModel.getSource().slice(0, 200),
          seconds: Number.isFinite(began) && Number.isFinite(ended) ? (ended - began) / 1000 : null};
});
return {status: panel.sessionContext.kernelDisplayStatus, path: panel.context.path, cells};
"""


class NotebookPage:
    """One notebook open in JupyterLab in the browser."""

    def __init__(self, driver, lab: Lab, name: str):
        self.driver, self.lab, self.name = driver, lab, name

    def open(self, timeout_s: float = 120) -> None:
        self.driver.get(f"{self.lab.url}/lab/tree/notebooks/{self.name}?token={self.lab.token}")
        self.wait(
            lambda: (s := self.state()) is not None and s["path"].endswith(self.name) and s["status"] == "idle",
            timeout_s,
            "the notebook to open with an idle kernel",
        )

    def state(self):
        return self.driver.execute_script(_STATE_JS)

    def run_all(self, timeout_s: float) -> float:
        """Run every cell (Run > Run All Cells); seconds until the last one finished."""
        start = time.monotonic()
        self.driver.execute_script("window.jupyterapp.commands.execute('notebook:run-all-cells');")

        def finished():
            state = self.state()
            code = [c for c in state["cells"] if c["type"] == "code"]
            errors = [c for c in code if any(o.get("output_type") == "error" for o in c["outputs"])]
            # a cell that raised stops the run: the rest stay unexecuted
            return state["status"] == "idle" and (
                errors or all(c["count"] is not None and "*" not in c["prompt"] for c in code)
            )

        self.wait(finished, timeout_s, "every cell to finish")
        return time.monotonic() - start

    def problems(self) -> list[str]:
        """Error outputs and stderr with an error or a warning, as ``cell N: text``."""
        found = []
        for cell in self.state()["cells"]:
            for output in cell.get("outputs", []):
                if output.get("output_type") == "error":
                    found.append(f"cell {cell['index']}: {output.get('ename')}: {output.get('evalue')}")
                elif output.get("output_type") == "stream" and output.get("name") == "stderr":
                    text = "".join(output.get("text", ""))
                    if any(word in text for word in ("Error", "Traceback", "Warning", "warn")):
                        found.append(f"cell {cell['index']} (stderr): {text[:400]}")
        return found

    def cell_seconds(self) -> dict[int, float]:
        """Seconds each code cell took (JupyterLab's recorded timing), by cell index."""
        return {c["index"]: round(c["seconds"], 1) for c in self.state()["cells"] if c.get("seconds") is not None}

    def close(self) -> None:
        self.driver.execute_script("window.jupyterapp.commands.execute('application:close-all');")

    @staticmethod
    def wait(condition, timeout_s: float, what: str, poll_s: float = 1.0):
        deadline = time.monotonic() + timeout_s
        last_error = None
        while time.monotonic() < deadline:
            try:
                value = condition()
                if value:
                    return value
            except Exception as error:  # the page may be between states
                last_error = error
            time.sleep(poll_s)
        raise TimeoutError(
            f"waited {timeout_s:.0f} s for {what}" + (f" (last error: {last_error})" if last_error else "")
        )
