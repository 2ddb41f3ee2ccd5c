"""A FiLM policy network: an integer grid observation and a token sequence -> action logits.

The one backbone of the learned low-level policy and of the BabyAI baselines (the paper's
"FiLM method to fuse state and language information"):

* each observation channel is embedded (one table per channel, summed), so a cell's type, colour
  and state are categorical, as in the grid model;
* the tokens (an abstract action's words, or an instruction's) are embedded and concatenated
  position by position into one condition vector;
* residual 3x3 convolutions, dilated so that every cell sees the whole grid (a path through rooms
  is a global property), each followed by a FiLM modulation from the condition;
* a head to the action logits, plus an optional value head (actor-critic). ``head = "flatten"``:
  a 1x1 reduction, flattened, and a two-layer MLP (the baselines' FiLM network).
  ``head = "agent"`` (:class:`AgentHead`, the low-level policy's): learned goal and passability
  maps from the features, a goal map propagated through passable cells (max over neighbours,
  decayed per step: a learned distance field, as in value-iteration networks), read at the
  agent's cell and at the cells in front, right, behind and left of it, with the features of
  the agent's and the front cell; what to do next is then a local decision, wherever the agent
  and its target are.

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
    head: str = "flatten"  # "flatten" (MLP over every cell) or "agent" (read around the agent)
    goal_maps: int = 4  # agent head: propagated goal maps
    propagation_steps: int = 40  # agent head: propagation steps (paths up to this long)
    decay: float = 0.9  # agent head: a goal map's factor per step away from the goal
    agent_type: int = 10  # agent head: the type index of the agent's cell (channel 0)

    def __post_init__(self) -> None:
        for name in ("grid", "channel_sizes", "dilations"):
            object.__setattr__(self, name, tuple(int(v) for v in getattr(self, name)))
        if len(self.grid) != 2 or min(self.grid) < 1:
            raise ValueError(f"grid must be (height, width), got {self.grid}")
        if not self.channel_sizes or min(self.channel_sizes) < 1:
            raise ValueError(f"channel_sizes must be positive, got {self.channel_sizes}")
        if self.head not in ("flatten", "agent"):
            raise ValueError(f"head must be 'flatten' or 'agent', got {self.head!r}")
        if self.head == "agent" and len(self.channel_sizes) < 3:
            raise ValueError("the agent head reads the agent's direction from channel 2")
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
        if cfg.head == "agent":
            self.agent_head = AgentHead(cfg, cond)
        else:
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
        if self.cfg.head == "agent":
            return self.agent_head(x, idx, cond)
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


def shift(x: torch.Tensor, dx: int, dy: int) -> torch.Tensor:
    """``out[..., i, j] = x[..., i + dx, j + dy]`` over the last two axes, zero off the grid."""
    h, w = x.shape[-2:]
    padded = torch.nn.functional.pad(x, (1, 1, 1, 1))
    return padded[..., 1 + dx : 1 + dx + h, 1 + dy : 1 + dy + w]


#: minigrid's direction vectors (``DIR_TO_VEC``) over the observation's ``[x, y]`` axes: right,
#: down, left, up; turning right adds 1 to the direction.
DIRECTIONS = ((1, 0), (0, 1), (-1, 0), (0, -1))


class AgentHead(nn.Module):
    """The agent-centred head: propagated goal maps and features read around the agent."""

    def __init__(self, cfg: FiLMConfig, cond_dim: int) -> None:
        super().__init__()
        self.cfg = cfg
        m = cfg.goal_maps
        self.maps = nn.Conv2d(cfg.channels, 2 * m, 1)  # goal and passability logits
        inputs = 5 * m + 2 * cfg.channels + cond_dim
        self.body = nn.Sequential(nn.Linear(inputs, cfg.hidden), nn.ReLU())

    def forward(self, x: torch.Tensor, idx: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        cfg = self.cfg
        goal, passable = torch.sigmoid(self.maps(x)).chunk(2, dim=1)  # [B, M, H, W] each
        v = goal
        pool = torch.nn.functional.max_pool2d
        for _ in range(cfg.propagation_steps):  # the max over a cell and its 4 neighbours
            near = torch.maximum(pool(v, (3, 1), 1, (1, 0)), pool(v, (1, 3), 1, (0, 1)))
            v = torch.maximum(v, cfg.decay * passable * near)
        agent = (idx[..., 0] == cfg.agent_type).to(x.dtype)[:, None]  # [B, 1, H, W]
        heading = torch.stack(
            [(agent[:, 0] * (idx[..., 2] == d).to(x.dtype)).sum((1, 2)) for d in range(4)], 1
        )  # [B, 4] one-hot of the agent's direction
        at = [(agent * shift(v, dx, dy)).sum((2, 3)) for dx, dy in DIRECTIONS]  # 4 x [B, M]
        ahead = [(agent * shift(x, dx, dy)).sum((2, 3)) for dx, dy in DIRECTIONS]  # 4 x [B, C]
        # relative to the heading: front, right, back, left = directions d, d+1, d+2, d+3
        rel = [sum(heading[:, d : d + 1] * at[(d + j) % 4] for d in range(4)) for j in range(4)]
        front = sum(heading[:, d : d + 1] * ahead[d] for d in range(4))
        here = (agent * x).sum((2, 3))
        own = (agent * v).sum((2, 3))
        return self.body(torch.cat([*rel, own, front, here, cond], 1))
