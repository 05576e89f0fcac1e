"""Remake the README's and the docs' home-page picture from a current run.

    python scripts/make_pictures.py [--out RUN_FOLDER]

Runs ``datr run sample_data/field_tree`` (the default method) into RUN_FOLDER (a temporary
folder by default) and writes its ``summary.png`` as ``docs/pipeline_field_tree.jpg``, so the
picture always shows what the current code writes. Run it after any change to what the
pipeline measures or draws; the commit then carries the new picture.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def main() -> None:
    import cv2

    from datr_tools.cli import main as datr

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="run folder (default: a temporary one)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        run = args.out or Path(scratch) / "run"
        code = datr(["run", str(REPO / "sample_data" / "field_tree"), "--out", str(run), "--no-progress"])
        if code:
            raise SystemExit(f"datr run failed (exit {code})")
        summary = cv2.imread(str(run / "field_tree" / "summary.png"))
        target = REPO / "docs" / "pipeline_field_tree.jpg"
        cv2.imwrite(str(target), summary, [cv2.IMWRITE_JPEG_QUALITY, 88])
        print(f"written: {target} ({summary.shape[1]}x{summary.shape[0]})")


if __name__ == "__main__":
    main()
