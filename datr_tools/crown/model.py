"""The crown prior's diffusion model: a denoiser over the crown's branch tokens.

The state is one crown (:class:`~datr_tools.crown.tokens.CrownTokens`) as a fixed set of
tokens: the leader above the exit, then ``max_primaries`` slots of primaries lowest first, each
with an existence value (+1 a branch, -1 an empty slot) and its fields, every field standardised
with the training set's mean and deviation. The denoiser is a residual MLP over the flattened
tokens (the slots are ordered by height, so the MLP sees which branch is which and how the
spiral of azimuths goes on), modulated (FiLM) by an embedding of the condition: the global
:meth:`~datr_tools.crown.tokens.SeenTree.condition`, the ``seen_slots`` seen primaries nearest
the exit, and the diffusion time. DDPM training with a cosine schedule and v-prediction;
sampling with DDIM (eta 1: each of the K samples its own crown).

A transformer over the same tokens was the first design; on this machine's 2 shared cores a
step of a 4-layer, width-128 transformer (batch 128, 58 tokens) took 2.0 s against 0.14 s for
this MLP, which leaves no room to train it in the time allowed.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import torch
from torch import nn

from datr_tools.crown.config import CrownModelConfig
from datr_tools.crown.tokens import CONDITION_FIELDS, LEADER_FIELDS, PRIMARY_FIELDS, SEEN_FIELDS, CrownTokens, SeenTree


def cosine_alpha_bar(t: torch.Tensor) -> torch.Tensor:
    """Cumulative signal fraction at time ``t`` in [0, 1] (Nichol & Dhariwal's cosine schedule)."""
    s = 0.008
    return torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2 / math.cos(s / (1 + s) * math.pi / 2) ** 2


def _time_embedding(t: torch.Tensor, size: int = 64) -> torch.Tensor:
    half = size // 2
    frequencies = torch.exp(-math.log(10_000.0) * torch.arange(half, dtype=torch.float32) / half)
    angles = t[:, None].float() * 1000.0 * frequencies[None]
    return torch.cat([torch.sin(angles), torch.cos(angles)], dim=1)


class _Block(nn.Module):
    def __init__(self, width: int):
        super().__init__()
        self.norm = nn.LayerNorm(width, elementwise_affine=False)
        self.film = nn.Linear(width, 2 * width)
        self.mlp = nn.Sequential(nn.Linear(width, 2 * width), nn.SiLU(), nn.Linear(2 * width, width))

    def forward(self, h: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        scale, shift = self.film(context).chunk(2, dim=1)
        return h + self.mlp(self.norm(h) * (1 + scale) + shift)


class CrownDenoiser(nn.Module):
    """v-prediction of the crown state given the noisy state, the condition and the time.

    Buffers hold the standardisation of every field (means and deviations of the training set),
    so that a checkpoint is one state dict.
    """

    condition_mean: torch.Tensor
    condition_std: torch.Tensor
    seen_mean: torch.Tensor
    seen_std: torch.Tensor
    leader_mean: torch.Tensor
    leader_std: torch.Tensor
    primary_mean: torch.Tensor
    primary_std: torch.Tensor

    def __init__(self, config: CrownModelConfig):
        super().__init__()
        self.config = config
        width = config.width
        for name, size in (
            ("condition", len(CONDITION_FIELDS)),
            ("seen", len(SEEN_FIELDS)),
            ("leader", len(LEADER_FIELDS)),
            ("primary", len(PRIMARY_FIELDS)),
        ):
            self.register_buffer(f"{name}_mean", torch.zeros(size))
            self.register_buffer(f"{name}_std", torch.ones(size))
        self.context = nn.Sequential(
            nn.Linear(len(CONDITION_FIELDS) + config.seen_size + 64, width), nn.SiLU(), nn.Linear(width, width)
        )
        self.inp = nn.Linear(config.state_size, width)
        self.blocks = nn.ModuleList(_Block(width) for _ in range(config.blocks))
        head = nn.Linear(width, config.state_size)
        # a zero head starts every prediction at v = 0, the mean of the target
        nn.init.zeros_(head.weight)
        nn.init.zeros_(head.bias)
        self.out = nn.Sequential(nn.LayerNorm(width), head)

    def forward(self, state: torch.Tensor, condition: torch.Tensor, seen: torch.Tensor, t: torch.Tensor):
        """``state`` (B, state_size), ``condition`` (B, C), ``seen`` (B, seen_size), ``t`` (B,) in [0, 1]."""
        context = self.context(torch.cat([condition, seen, _time_embedding(t)], dim=1))
        h = self.inp(state)
        for block in self.blocks:
            h = block(h, context)
        return self.out(h)

    def set_standardisation(self, stats: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
        """Set the means and deviations (``{"condition": (mean, std), ...}``) from the training set."""
        for name, (mean, std) in stats.items():
            getattr(self, f"{name}_mean").copy_(torch.as_tensor(mean, dtype=torch.float32))
            getattr(self, f"{name}_std").copy_(torch.as_tensor(np.maximum(std, 1e-6), dtype=torch.float32))


def _standardise(values: np.ndarray, mean: torch.Tensor, std: torch.Tensor) -> np.ndarray:
    return (np.asarray(values, dtype=np.float64) - mean.numpy()) / std.numpy()


def encode_condition(model: CrownDenoiser, seen: SeenTree) -> tuple[np.ndarray, np.ndarray]:
    """The standardised condition (C,) and seen slots (seen_size,) of a seen tree, float32.

    The slots hold the seen primaries nearest below the exit, highest first, each a presence
    flag (1) then its standardised fields; empty slots are zeros.
    """
    slots = model.config.seen_slots
    condition = _standardise(seen.condition(), model.condition_mean, model.condition_std)
    rows = seen.primaries[::-1][:slots]
    encoded = np.zeros((slots, 1 + len(SEEN_FIELDS)))
    encoded[: len(rows), 0] = 1.0
    encoded[: len(rows), 1:] = _standardise(rows, model.seen_mean, model.seen_std)
    return condition.astype(np.float32), encoded.reshape(-1).astype(np.float32)


def encode_crown(model: CrownDenoiser, tokens: CrownTokens) -> np.ndarray:
    """The standardised state (state_size,) of a crown, float32 (primaries above the slots dropped)."""
    slots = model.config.max_primaries
    leader = _standardise(tokens.leader, model.leader_mean, model.leader_std)
    rows = tokens.primaries[:slots]
    primaries = np.zeros((slots, 1 + len(PRIMARY_FIELDS)))
    primaries[:, 0] = -1.0
    primaries[: len(rows), 0] = 1.0
    primaries[: len(rows), 1:] = _standardise(rows, model.primary_mean, model.primary_std)
    return np.concatenate([leader, primaries.reshape(-1)]).astype(np.float32)


def decode_crown(model: CrownDenoiser, state: np.ndarray) -> CrownTokens:
    """A crown from a (denoised) state: the slots whose existence value is positive, lowest first."""
    n_leader = len(LEADER_FIELDS)
    leader = state[:n_leader] * model.leader_std.numpy() + model.leader_mean.numpy()
    slots = state[n_leader:].reshape(model.config.max_primaries, 1 + len(PRIMARY_FIELDS))
    rows = slots[slots[:, 0] > 0, 1:] * model.primary_std.numpy() + model.primary_mean.numpy()
    rows = rows[np.argsort(rows[:, 0], kind="stable")]
    return CrownTokens(leader=leader.astype(np.float64), primaries=rows.astype(np.float64))


def alpha_bar(t: torch.Tensor) -> torch.Tensor:
    """The schedule's signal fraction, kept off 0 and 1 so that both ends stay invertible."""
    return cosine_alpha_bar(t).clamp(1e-5, 1 - 1e-5)


@torch.no_grad()
def sample_crowns(model: CrownDenoiser, seen: SeenTree, *, samples: int, seed: int = 0) -> list[CrownTokens]:
    """K crowns for one seen tree: DDIM with eta 1 from independent noise (a torch generator of ``seed``).

    Parameters
    ----------
    model : CrownDenoiser
        In eval mode.
    seen : SeenTree
    samples : int
        K.
    seed : int

    Returns
    -------
    list of CrownTokens
        K crowns.
    """
    threads = torch.get_num_threads()
    # a batch of K rows through a small MLP: extra threads only wait on each other (on the shared
    # 2-core machine, 25 steps took 9.6 s with 2 threads and 0.1 s with one)
    torch.set_num_threads(1)
    try:
        return _ddim(model, seen, samples, seed)
    finally:
        torch.set_num_threads(threads)


def _ddim(model: CrownDenoiser, seen: SeenTree, samples: int, seed: int) -> list[CrownTokens]:
    generator = torch.Generator().manual_seed(int(seed))
    condition, seen_slots = (torch.from_numpy(v)[None].repeat(samples, 1) for v in encode_condition(model, seen))
    x = torch.randn(samples, model.config.state_size, generator=generator)
    times = torch.linspace(1.0, 0.0, model.config.sampling_steps + 1)
    for t, s in itertools.pairwise(times):
        ab_t, ab_s = alpha_bar(t), alpha_bar(s) if s > 0 else torch.tensor(1.0)
        v = model(x, condition, seen_slots, t.repeat(samples))
        x0 = ab_t.sqrt() * x - (1 - ab_t).sqrt() * v
        eps = (1 - ab_t).sqrt() * x + ab_t.sqrt() * v
        sigma = ((1 - ab_s) / (1 - ab_t) * (1 - ab_t / ab_s)).clamp(min=0).sqrt()
        noise = torch.randn(x.shape, generator=generator)
        x = ab_s.sqrt() * x0 + (1 - ab_s - sigma**2).clamp(min=0).sqrt() * eps + sigma * noise
    return [decode_crown(model, row) for row in x.numpy()]


MODEL_FILE = "model.pt"
CONFIG_FILE = "config.json"


def save_crown_model(model: CrownDenoiser, folder: str | Path, *, training: dict) -> Path:
    """``model.pt`` (a plain state dict) and ``config.json`` (``model``: its configuration,
    ``training``: how it was trained), atomically; returns the folder."""
    from datr_tools.io.atomic import atomic_path, write_json_atomic

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with atomic_path(folder / MODEL_FILE) as tmp:
        torch.save(model.state_dict(), tmp)
    write_json_atomic(folder / CONFIG_FILE, {"model": model.config.to_dict(), "training": training})
    return folder


def load_crown_model(folder: str | Path) -> CrownDenoiser:
    """A crown model folder (``model.pt`` + ``config.json``), weights loaded with ``weights_only=True``.

    Raises
    ------
    DatrInputError
        When a file is missing or does not fit the configuration.
    """
    from datr_tools.errors import DatrInputError
    from datr_tools.io.json_files import read_json_object

    folder = Path(folder)
    if not (folder / MODEL_FILE).exists() or not (folder / CONFIG_FILE).exists():
        raise DatrInputError(f"not a crown model folder (needs {MODEL_FILE} and {CONFIG_FILE})", folder)
    data = read_json_object(folder / CONFIG_FILE, what="crown model configuration")
    config = CrownModelConfig.from_dict(data.get("model", {}), source=folder / CONFIG_FILE)
    model = CrownDenoiser(config)
    try:
        model.load_state_dict(torch.load(folder / MODEL_FILE, map_location="cpu", weights_only=True))
    except (RuntimeError, ValueError) as error:
        raise DatrInputError(f"the weights do not fit the configuration ({error})", folder / MODEL_FILE) from None
    return model.eval()
