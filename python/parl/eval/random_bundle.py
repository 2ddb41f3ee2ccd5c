"""A randomly initialised bundle of the BabyAI shape, for tests and development without a model.

``make_random_bundle(out)`` exports a tiny CNN encoder (13x13x5 -> 8x7x7) and FiLM-style
feasibility and transition graphs over :data:`parl.envs.babyai.SCHEMA`. Needs torch.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def make_random_bundle(out: str | Path, seed: int = 0, domain: str = "babyai") -> Path:
    """Write a random BabyAI-shaped bundle to ``out`` and return its path."""
    import torch
    from torch import nn

    from parl.envs.babyai import OBS_SHAPE, SCHEMA
    from parl.models.export import export_bundle

    torch.manual_seed(seed)
    vocab, channels = len(SCHEMA.vocabulary), 8

    class Encoder(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.conv = nn.Conv2d(OBS_SHAPE[2], channels, 3, stride=2, padding=1)

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            return torch.tanh(self.conv(obs.permute(0, 3, 1, 2) / 5.0))

    class Film(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.embed = nn.Embedding(vocab, 16, padding_idx=0)
            self.film = nn.Linear(16, 2 * channels)
            self.conv = nn.Conv2d(channels, channels, 3, padding=1)

        def forward(self, latent: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
            gamma, beta = self.film(self.embed(action).sum(1))[:, :, None, None].chunk(2, dim=1)
            return torch.tanh(latent + self.conv(latent) * (1 + gamma) + beta)

    class Feasibility(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.film, self.head = Film(), nn.Linear(channels, 1)

        def forward(self, latent: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
            h = self.film(latent, action).mean(dim=(2, 3))
            return torch.sigmoid(4.0 * self.head(h)).squeeze(-1)

    rng = np.random.default_rng(seed)
    obs = rng.integers(0, 6, size=(4, *OBS_SHAPE)).astype(np.float32)
    return export_bundle(
        Path(out),
        encoder=Encoder(),
        feasibility=Feasibility(),
        transition=Film(),
        schema=SCHEMA,
        observation_shape=OBS_SHAPE,
        example_observations=obs,
        domain=domain,
        training={"note": "random initialisation (development bundle)", "seed": seed},
    )
