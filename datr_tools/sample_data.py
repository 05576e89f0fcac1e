"""Where the bundled sample data lies (``sample_data/`` at the repository root).

Set ``DATR_SAMPLE_DATA`` to use another folder of the same layout.
"""

from __future__ import annotations

import os
from pathlib import Path

from datr_tools.errors import DatrInputError


def sample_data_dir() -> Path:
    """The sample data folder; raises a clear error when it is missing."""
    path = Path(os.environ.get("DATR_SAMPLE_DATA", Path(__file__).resolve().parents[1] / "sample_data"))
    if not path.is_dir():
        raise DatrInputError("sample data folder not found (set DATR_SAMPLE_DATA)", path)
    return path


def sample_path(*parts: str) -> Path:
    """A file inside the sample data; a clear error when it is missing.

    Examples
    --------
    >>> sample_path("field_tree", "point", "frame_00001.ply").name
    'frame_00001.ply'
    """
    path = sample_data_dir().joinpath(*parts)
    if not path.exists():
        raise DatrInputError("sample file not found", path)
    return path
