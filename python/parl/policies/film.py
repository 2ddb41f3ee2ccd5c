"""A FiLM policy network: an integer grid observation and a token sequence -> action logits.

The one backbone of the learned low-level policy and of the BabyAI baselines (the paper's
"FiLM method to fuse state and language information"):

* each observation channel is embedded (one table per channel, summed), so a cell's type, colour
  and state are categorical, as in the grid model;
* the tokens (an abstract action's words, or an instruction's) are embedded and concatenated
  position by position into one condition vector;
* residual 3x3 convolutions, dilated so that every cell sees the whole grid (a path through rooms
  is a global property), each followed by a FiLM modulation from the condition;
* a 1x1 reduction, flattened (where things are matters for navigation), and a two-layer head to
  the action logits, plus an optional value head (actor-critic).

Observations are channels-last integer grids ``[batch, H, W, obs_channels]`` (values outside a
channel's table are clamped); tokens are int64 ``[batch, max_tokens]`` (0 = padding).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn


@dataclass(frozen=True)
class FiLMConfig:
    """Architecture of a :class:`FiLMPolicy` (stored with its checkpoints and ONNX exports)."""

    grid: tuple[int, int] = (13, 13)  # observation height and width
    channel_sizes: tuple[int, ...] = (16, 8, 4, 16, 8)  # index table size per observation channel
    vocab_size: int = 13  # token vocabulary, padding included
    max_tokens: int = 4  # tokens per condition
    num_actions: int = 7  # output logits (minigrid: the 7 primitive actions)
    channels: int = 32  # feature channels per cell
    dilations: tuple[int, ...] = (1, 2, 4, 8)  # one FiLM-modulated residual block each
    word_dim: int = 32  # token embedding size
    reduced: int = 8  # channels per cell kept before flattening
    hidden: int = 128  # hidden units of the head
    value_head: bool = False  # also predict a state value (actor-critic)

    def __post_init__(self) -> None:
        for name in ("grid", "channel_sizes", "dilations"):
            object.__setattr__(self, name, tuple(int(v) for v in getattr(self, name)))
        if len(self.grid) != 2 or min(self.grid) < 1:
            raise ValueError(f"grid must be (height, width), got {self.grid}")
        if not self.channel_sizes or min(self.channel_sizes) < 1:
            raise ValueError(f"channel_sizes must be positive, got {self.channel_sizes}")
        for name in ("vocab_size", "max_tokens", "num_actions", "channels", "word_dim"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")

    @property
    def obs_channels(self) -> int:
        return len(self.channel_sizes)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> FiLMConfig:
        return cls(**data)


class FiLMBlock(nn.Module):
    """``x + relu(FiLM(conv(x)))``: a dilated 3x3 convolution modulated by the condition."""

    def __init__(self, channels: int, dilation: int, cond_dim: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(channels, channels, 3, padding=dilation, dilation=dilation)
        self.film = nn.Linear(cond_dim, 2 * channels)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        gamma, beta = self.film(cond).chunk(2, dim=-1)
        h = self.conv(x) * (1 + gamma[:, :, None, None]) + beta[:, :, None, None]
        return x + torch.relu(h)


class FiLMPolicy(nn.Module):
    """``forward(observation, tokens) -> logits`` (and the value, with ``value_head``)."""

    def __init__(self, cfg: FiLMConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.tables = nn.ModuleList(nn.Embedding(n, cfg.channels) for n in cfg.channel_sizes)
        self.register_buffer(
            "limits", torch.tensor([n - 1 for n in cfg.channel_sizes]), persistent=False
        )
        self.words = nn.Embedding(cfg.vocab_size, cfg.word_dim, padding_idx=0)
        cond = cfg.word_dim * cfg.max_tokens
        self.condition = nn.Sequential(nn.Linear(cond, cond), nn.ReLU())
        self.blocks = nn.ModuleList(FiLMBlock(cfg.channels, d, cond) for d in cfg.dilations)
        self.reduce = nn.Conv2d(cfg.channels, cfg.reduced, 1)
        flat = cfg.reduced * cfg.grid[0] * cfg.grid[1]
        self.body = nn.Sequential(nn.Linear(flat, cfg.hidden), nn.ReLU())
        self.logits = nn.Linear(cfg.hidden, cfg.num_actions)
        self.value = nn.Linear(cfg.hidden, 1) if cfg.value_head else None

    def features(self, observation: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        """The head's input ``[batch, hidden]``."""
        idx = observation.long().clamp(min=0).minimum(self.limits)
        x = sum(table(idx[..., c]) for c, table in enumerate(self.tables))
        x = x.permute(0, 3, 1, 2)  # [B, C, H, W]
        cond = self.condition(self.words(tokens.long()).flatten(1))
        for block in self.blocks:
            x = block(x, cond)
        return self.body(torch.relu(self.reduce(x)).flatten(1))

    def forward(self, observation: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        return self.logits(self.features(observation, tokens))

    def logits_and_value(
        self, observation: torch.Tensor, tokens: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if self.value is None:
            raise ValueError("this FiLMPolicy has no value head (FiLMConfig.value_head)")
        h = self.features(observation, tokens)
        return self.logits(h), self.value(h).squeeze(-1)
