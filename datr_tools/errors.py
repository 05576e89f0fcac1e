"""Errors raised on bad input: each names the file (when there is one) and what is wrong."""

from __future__ import annotations

from pathlib import Path


class DatrInputError(ValueError):
    """Input that DATR Tools cannot use: a missing, unreadable or inconsistent file or array.

    Parameters
    ----------
    message : str
        What is wrong, in words a user can act on.
    path : str or Path, optional
        The file at fault; it is put at the front of the message.
    """

    def __init__(self, message: str, path: str | Path | None = None):
        self.path = None if path is None else Path(path)
        super().__init__(f"{self.path}: {message}" if self.path is not None else message)
