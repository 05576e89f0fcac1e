"""The crown denoiser's configuration (:class:`CrownModelConfig`), apart from the network so that
the command line can read it without importing torch."""

from __future__ import annotations

from dataclasses import dataclass

from datr_tools.config import Config, check_range
from datr_tools.crown.tokens import LEADER_FIELDS, PRIMARY_FIELDS, SEEN_FIELDS


@dataclass(frozen=True)
class CrownModelConfig(Config):
    """Size and schedule of the crown denoiser (saved beside its weights).

    Attributes
    ----------
    max_primaries : int
        Primary slots above the exit (more primaries are dropped from the top).
    seen_slots : int
        Seen primaries the model reads, the nearest below the exit first.
    width, blocks : int
        Hidden width and residual blocks of the MLP.
    diffusion_steps : int
        Steps of the training schedule.
    sampling_steps : int
        DDIM steps when sampling.
    """

    max_primaries: int = 32
    seen_slots: int = 16
    width: int = 192
    blocks: int = 4
    diffusion_steps: int = 1000
    sampling_steps: int = 25

    def __post_init__(self):
        for name in ("max_primaries", "seen_slots", "width", "blocks", "diffusion_steps", "sampling_steps"):
            check_range(self, name, low=1)

    @property
    def state_size(self) -> int:
        return len(LEADER_FIELDS) + self.max_primaries * (1 + len(PRIMARY_FIELDS))

    @property
    def seen_size(self) -> int:
        return self.seen_slots * (1 + len(SEEN_FIELDS))
