"""Files shipped inside the package (so that an installed wheel works on its defaults).

- ``segmenter/``: the mask segmenter's weights (``segmenter.pt``), configuration, training log and model card.
- ``mmrecon/``: the MM-Recon and ``rgb-only`` checkpoints, the model card and its figures.
- ``crown/``: the crown priors (the nearest-neighbour library ``library.npz``, the diffusion model's
  ``model.pt``), ``config.json``, ``train_log.jsonl`` and ``MODEL_CARD.md``.
- ``seeds/``: the AppleQSM skeletons of five real trees that seed the Real2Sim generator
  (``ATTRIBUTION.md`` says where they come from).
"""

from __future__ import annotations

from pathlib import Path

from datr_tools.errors import DatrInputError

PACKAGED_DATA_DIR = Path(__file__).resolve().parent
"""The folder of the packaged files (inside the installed package)."""


def packaged_path(*parts: str) -> Path:
    """A shipped file or folder, e.g. ``packaged_path("mmrecon", "mm-recon")``.

    Raises
    ------
    DatrInputError
        When it is missing (a broken installation).
    """
    path = PACKAGED_DATA_DIR.joinpath(*parts)
    if not path.exists():
        raise DatrInputError("packaged file not found (reinstall datr-tools)", path)
    return path
