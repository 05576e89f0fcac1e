"""DDPM noise schedule (cosine), the forward process q(x_t | x_0) and deterministic DDIM sampling."""

from __future__ import annotations

import math

import torch


def cosine_alpha_bar(steps: int) -> torch.Tensor:
    """Cumulative signal level alpha_bar_t for t = 0..steps-1 (Nichol & Dhariwal 2021)."""
    s = 0.008
    t = torch.arange(steps + 1, dtype=torch.float64) / steps
    f = torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2
    alpha_bar = (f / f[0])[1:]
    return alpha_bar.clamp(1e-5, 1.0).float()


def q_sample(x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor, alpha_bar: torch.Tensor) -> torch.Tensor:
    """x_t = sqrt(alpha_bar_t) x_0 + sqrt(1 - alpha_bar_t) eps (equation 1)."""
    a = alpha_bar[t].unsqueeze(-1)
    return a.sqrt() * x0 + (1 - a).sqrt() * noise


@torch.no_grad()
def ddim_sample(
    eps_fn,
    shape: tuple[int, ...],
    alpha_bar: torch.Tensor,
    steps: int,
    *,
    generator: torch.Generator | None = None,
    device: str | torch.device = "cpu",
) -> torch.Tensor:
    """Deterministic DDIM (eta = 0) from pure noise in ``steps`` steps.

    ``eps_fn(x_t, t)`` returns the predicted noise; ``t`` is a (rows,) long tensor.
    """
    total = len(alpha_bar)
    times = torch.linspace(total - 1, 0, steps, dtype=torch.float64).round().long().tolist()
    x = torch.randn(shape, generator=generator, device=device)
    for i, t in enumerate(times):
        a_t = alpha_bar[t]
        a_prev = alpha_bar[times[i + 1]] if i + 1 < len(times) else torch.tensor(1.0)
        eps = eps_fn(x, torch.full((shape[0],), t, dtype=torch.long, device=device)).float()
        x0 = ((x - (1 - a_t).sqrt() * eps) / a_t.sqrt()).clamp(-6, 6)
        x = a_prev.sqrt() * x0 + (1 - a_prev).sqrt() * eps
    return x
