"""The documentation site builds with no warning (`make docs` = `mkdocs build --strict`)."""

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_docs_site_builds_strictly(tmp_path):
    site = tmp_path / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}  # Material's end-of-life banner, not a build warning
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        check=False,
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert result.returncode == 0, f"mkdocs build --strict failed:\n{result.stdout}\n{result.stderr}"
    assert (site / "index.html").is_file()
    mask_page = site / "api" / "mask" / "index.html"
    assert mask_page.is_file()
    html = mask_page.read_text(encoding="utf-8")
    # the API page documents the functions with their docstrings
    assert 'id="datr_tools.mask.pipeline.mask_capture"' in html
    assert "The learned segmenter: the target tree" in html
