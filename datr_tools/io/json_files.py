"""Reading the project's JSON files (cameras, skeletons, seeds, manifests, configurations)."""

from __future__ import annotations

import json
from pathlib import Path

from datr_tools.errors import DatrInputError


def read_json_object(path: str | Path, *, what: str, missing: str | None = None) -> dict:
    """Read a JSON file that must hold one object; every failure names the file.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file is, for the messages (``"camera"`` gives "camera file not found",
        "cannot read camera JSON (...)", "camera JSON must be an object").
    missing : str, optional
        The message when the file does not exist, instead of "<what> file not found".
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatrInputError(missing or f"{what} file not found", path) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise DatrInputError(f"cannot read {what} JSON ({error})", path) from None
    if not isinstance(data, dict):
        raise DatrInputError(f"{what} JSON must be an object", path)
    return data
