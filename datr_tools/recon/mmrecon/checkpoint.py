"""MM-Recon checkpoints: a folder with ``model.pt`` (a plain state dict) and ``config.json``."""

from __future__ import annotations

from pathlib import Path

import torch

from datr_tools.errors import DatrInputError
from datr_tools.io.atomic import atomic_path, write_json_atomic
from datr_tools.recon.mmrecon.config import MMReconConfig
from datr_tools.recon.mmrecon.model import MMRecon


def save_model(model: MMRecon, folder: Path) -> None:
    """``model.pt`` (plain state dict) and ``config.json``, atomically."""
    folder.mkdir(parents=True, exist_ok=True)
    with atomic_path(folder / "model.pt") as tmp:
        torch.save(model.state_dict(), tmp)
    write_json_atomic(folder / "config.json", model.config.to_dict())


def load_model(folder: str | Path, *, device: str = "cpu") -> MMRecon:
    """Load a checkpoint folder (or a ``model.pt`` with ``config.json`` beside it) with ``weights_only=True``."""
    folder = Path(folder)
    weights = folder if folder.suffix == ".pt" else folder / "model.pt"
    config_path = weights.parent / "config.json"
    if not weights.exists() or not config_path.exists():
        raise DatrInputError("not an MM-Recon checkpoint (needs model.pt and config.json)", folder)
    model = MMRecon(MMReconConfig.load(config_path))
    try:
        state = torch.load(weights, map_location=device, weights_only=True)
        model.load_state_dict(state)
    except (RuntimeError, OSError, ValueError) as error:
        raise DatrInputError(f"cannot load MM-Recon weights ({error})", weights) from None
    return model.to(device).eval()
