"""A tree's status: how far its values can be used, and why.

Every tree row of a spreadsheet carries one: ``ok``; ``warn: <reason>; <reason>`` (measured,
read the warnings first); or ``failed: <stage>: <reason>`` (nothing measured). :class:`Status`
holds the level, the stage and the reasons, and writes (``str``) and reads (:meth:`Status.parse`)
exactly those strings, so that code decides on levels, not on string prefixes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Level = Literal["ok", "warn", "failed"]
LEVELS: tuple[Level, ...] = ("ok", "warn", "failed")
REASON_SEPARATOR = "; "


@dataclass(frozen=True)
class Status:
    """A tree's status.

    Attributes
    ----------
    level : {"ok", "warn", "failed"}
    reasons : tuple of str
        The warnings (``warn``) or the one reason of the failure (``failed``).
    stage : str
        The stage that failed (``failed`` only): ``mask``, ``recon``, ``scale``, ``traits``, ``input``...

    Examples
    --------
    >>> str(Status.ok().warned("height_truncated"))
    'warn: height_truncated'
    >>> Status.parse("failed: traits: no trunk").stage
    'traits'
    """

    level: Level = "ok"
    reasons: tuple[str, ...] = ()
    stage: str = ""

    def __post_init__(self):
        if self.level not in LEVELS:
            raise ValueError(f"status level must be one of {', '.join(LEVELS)}, got {self.level!r}")
        if self.level == "ok" and self.reasons:
            raise ValueError("an ok status has no reasons")

    @classmethod
    def ok(cls) -> Status:
        return cls()

    @classmethod
    def failure(cls, stage: str, reason: str) -> Status:
        """A failed tree: the stage and why."""
        return cls("failed", (str(reason),), stage)

    @property
    def is_ok(self) -> bool:
        return self.level == "ok"

    @property
    def is_warning(self) -> bool:
        return self.level == "warn"

    @property
    def failed(self) -> bool:
        return self.level == "failed"

    @property
    def measured(self) -> bool:
        """The tree's values were measured (``ok`` or ``warn``)."""
        return self.level != "failed"

    def warned(self, *reasons: str) -> Status:
        """This status with more warnings (a failed one stays as it is; empty reasons are ignored)."""
        reasons = tuple(reason for reason in reasons if reason)
        if self.failed or not reasons:
            return self
        return Status("warn", (*self.reasons, *reasons))

    def __str__(self) -> str:
        if self.level == "ok":
            return "ok"
        if self.level == "warn":
            return "warn: " + REASON_SEPARATOR.join(self.reasons)
        return f"failed: {self.stage}: {REASON_SEPARATOR.join(self.reasons)}"

    @classmethod
    def parse(cls, text: str) -> Status:
        """The status a table cell holds (anything not ``ok`` or ``warn: ...`` is a failure; a
        failure without a stage is ``failed: input: <text>``)."""
        text = str(text).strip()
        if text == "ok":
            return cls.ok()
        if text.startswith("warn: "):
            return cls("warn", tuple(text.removeprefix("warn: ").split(REASON_SEPARATOR)))
        body = text.removeprefix("failed: ")
        stage, separator, reason = body.partition(": ")
        return cls.failure(stage, reason) if separator else cls.failure("input", body)
