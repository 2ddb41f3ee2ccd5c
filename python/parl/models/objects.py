"""The object model for point-cloud domains (the kitchens): object tokens, transition, feasibility.

After the appendix's "Model Architecture for Kitchen-Worlds", shaped to be fast on a CPU:

* **State abstraction** ``phi``: each of the N segmented clouds (``[M, 6]``, xyz + rgb) is encoded
  on its own by a PointNet (a shared per-point MLP over the points relative to the cloud's centre,
  max-pooled, joined with the centre and the extent) into an object token; ``encoder_layers`` of
  self-attention over the tokens of one state let each token see the others (where an object
  stands relative to the furniture). The latent is the ``[N, D]`` token set with its mask.
* **Transition** ``T``: a transformer over the object tokens and the action's K word tokens (word
  embedding + word-position embedding + type embedding); its residual stream at the object
  positions, normalised as the encoder's tokens are, is the next latent.
* **Feasibility** ``f``: a query token made from the action's words alone attends to the object
  tokens through ``feasibility_layers`` cross-attention blocks; an MLP on it gives the logit. The
  object side (keys, values) is computed once per state and the action side once per action, so
  :meth:`ObjectFeasibility.all_actions` scores every action of a state in one pass (the bundle's
  all-actions graph) with no per-pair transformer.

Every residual branch starts with a small gain (LayerScale), and the clouds are standardised
(:data:`LOCAL_SCALE` ...): without both, the tokens of one state start almost identical (cosine
0.99) and the attention learns to tell them apart only slowly.

No slot index reaches the model: tokens carry no position embedding, so the model is equivariant
to the order of the slots and nothing tells it which cloud is which location; colours, categories
and locations are grounded from the clouds alone. Padded slots are masked out of every attention
(with a large finite negative, so that an all-masked row stays finite) and zeroed in the latent.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn

from parl.errors import InputError

#: Added to the attention scores of masked keys (finite, so an all-masked row cannot give NaN).
MASKED = -1e9
#: Input standardisation of a cloud (the kitchen's frame: counters along x, tops near z = 1 m):
#: points relative to the cloud's centre in decimetres, so that a 5 cm object's shape reaches the
#: point MLP at the scale of its colours; colours centred on grey; the centre about the kitchen's
#: middle and the extent, both in half-metres and fifths of a metre.
LOCAL_SCALE = 10.0
COLOUR_SCALE = 4.0
CENTRE = (0.0, -0.3, 1.0)
CENTRE_SCALE = 2.0
EXTENT_SCALE = 5.0
#: Initial gain of every residual branch (LayerScale): blocks start close to the identity, so the
#: object tokens keep the differences between the clouds that the attention must learn to use.
RESIDUAL_GAIN = 0.1


@dataclass(frozen=True)
class ObjectModelConfig:
    """The object model's architecture (``[model]`` of a kitchen training recipe)."""

    vocab_size: int = 0  # words of the action schema, <pad> included (set from the dataset)
    max_tokens: int = 4  # K, words per action (set from the dataset)
    num_slots: int = 11  # N, clouds per state
    num_points: int = 512  # M, points per cloud in the observation
    encoder_points: int = 128  # points of each cloud the encoder reads (the first ones)
    point_widths: tuple[int, ...] = (64, 128)  # widths of the shared per-point MLP
    dim: int = 128  # D, width of object, word and query tokens
    heads: int = 4  # attention heads everywhere
    mlp_ratio: int = 2  # hidden width of every token MLP, in multiples of D
    encoder_layers: int = 2  # self-attention layers over one state's object tokens
    transition_layers: int = 2  # layers of the transition transformer
    feasibility_layers: int = 2  # cross-attention blocks of the feasibility query

    def __post_init__(self) -> None:
        object.__setattr__(self, "point_widths", tuple(int(w) for w in self.point_widths))
        if self.dim % self.heads:
            raise InputError(f"dim {self.dim} is not a multiple of heads {self.heads}")
        if not 1 <= self.encoder_points <= self.num_points:
            raise InputError(
                f"encoder_points must be in 1..{self.num_points}, got {self.encoder_points}"
            )
        if not self.point_widths or min(self.point_widths) < 1:
            raise InputError(f"point_widths must be positive widths, got {self.point_widths}")
        if min(self.encoder_layers, self.transition_layers, self.feasibility_layers) < 0:
            raise InputError("layer counts must be >= 0")
        if self.feasibility_layers < 1:
            raise InputError("feasibility_layers must be >= 1 (the query reads the objects)")

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["point_widths"] = list(self.point_widths)
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> ObjectModelConfig:
        return cls(**data)


def _mlp(width: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(width, hidden), nn.GELU(), nn.Linear(hidden, width))


class Attention(nn.Module):
    """Multi-head attention of queries ``[B, Q, D]`` over keys/values ``[B, S, D]`` with a key
    mask ``[B, S]`` (True = attend); written out so that it exports to plain ONNX ops."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.heads, self.head_dim = heads, dim // heads
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.out = nn.Linear(dim, dim)

    def split(self, x: torch.Tensor) -> torch.Tensor:
        b, n, _ = x.shape
        return x.reshape(b, n, self.heads, self.head_dim).transpose(1, 2)

    def keys_values(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        k, v = self.kv(x).chunk(2, dim=-1)
        return self.split(k), self.split(v)

    def attend(
        self, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, mask: torch.Tensor
    ) -> torch.Tensor:
        """Projected queries ``[B, Q, D]`` over split keys and values ``[B, H, S, d]``."""
        b, n, d = q.shape
        q = self.split(q)
        scores = q @ k.transpose(-1, -2) * self.head_dim**-0.5
        scores = scores.masked_fill(~mask[:, None, None, :], MASKED)
        out = scores.softmax(dim=-1) @ v
        return self.out(out.transpose(1, 2).reshape(b, n, d))

    def forward(self, x: torch.Tensor, context: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        k, v = self.keys_values(context)
        return self.attend(self.q(x), k, v, mask)


class Block(nn.Module):
    """A pre-norm transformer block: self-attention of ``x``, or with ``cross`` attention of
    ``x`` over a ``context``."""

    def __init__(self, dim: int, heads: int, mlp_ratio: int, cross: bool = False) -> None:
        super().__init__()
        self.norm_x, self.norm_mlp = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.norm_c = nn.LayerNorm(dim) if cross else None
        self.attn = Attention(dim, heads)
        self.mlp = _mlp(dim, mlp_ratio * dim)
        self.gain_attn = nn.Parameter(torch.full((dim,), RESIDUAL_GAIN))
        self.gain_mlp = nn.Parameter(torch.full((dim,), RESIDUAL_GAIN))

    def forward(
        self, x: torch.Tensor, mask: torch.Tensor, context: torch.Tensor | None = None
    ) -> torch.Tensor:
        h = self.norm_x(x)
        c = h if self.norm_c is None or context is None else self.norm_c(context)
        x = x + self.gain_attn * self.attn(h, c, mask)
        return x + self.gain_mlp * self.mlp(self.norm_mlp(x))


class PointEncoder(nn.Module):
    """One cloud ``[..., M, 6]`` -> one token ``[..., D]`` (PointNet over centred points)."""

    def __init__(self, cfg: ObjectModelConfig) -> None:
        super().__init__()
        widths = cfg.point_widths
        layers: list[nn.Module] = [nn.Linear(6, widths[0]), nn.LayerNorm(widths[0])]
        for a, b in zip(widths[:-1], widths[1:], strict=True):
            layers += [nn.GELU(), nn.Linear(a, b)]
        self.points = nn.Sequential(*layers)  # no activation before the max-pool
        self.token = nn.Sequential(
            nn.Linear(widths[-1] + 6, cfg.dim), nn.GELU(), nn.Linear(cfg.dim, cfg.dim)
        )
        self.register_buffer("centre", torch.tensor(CENTRE), persistent=False)

    def forward(self, cloud: torch.Tensor) -> torch.Tensor:
        xyz, rgb = cloud[..., :3], cloud[..., 3:]
        centre = xyz.mean(dim=-2, keepdim=True)
        extent = xyz.amax(dim=-2) - xyz.amin(dim=-2)
        local = (xyz - centre) * LOCAL_SCALE
        pooled = self.points(torch.cat([local, (rgb - 0.5) * COLOUR_SCALE], -1)).amax(dim=-2)
        where = (centre.squeeze(-2) - self.centre) * CENTRE_SCALE
        return self.token(torch.cat([pooled, where, extent * EXTENT_SCALE], dim=-1))


class ObjectEncoder(nn.Module):
    """``phi``: observation ``[B, N, M, 6]`` and mask ``[B, N]`` -> latent ``[B, N, D]``."""

    def __init__(self, cfg: ObjectModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.point = PointEncoder(cfg)
        self.blocks = nn.ModuleList(
            Block(cfg.dim, cfg.heads, cfg.mlp_ratio) for _ in range(cfg.encoder_layers)
        )
        # no learned scale: the latent keeps unit scale, so the L2 term cannot shrink it away
        self.norm = nn.LayerNorm(cfg.dim, elementwise_affine=False)

    def forward(self, observation: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        mask = mask.bool()
        clouds = observation[:, :, : self.cfg.encoder_points]
        if self.training:  # the same tokens, computed for the present slots only
            tokens = clouds.new_zeros(*mask.shape, self.cfg.dim)
            tokens[mask] = self.point(clouds[mask])
        else:
            tokens = self.point(clouds)
        for block in self.blocks:
            tokens = block(tokens, mask)
        return self.norm(tokens) * mask.unsqueeze(-1)


class WordTokens(nn.Module):
    """Action ids ``[B, K]`` -> word tokens ``[B, K, D]`` (embedding + word position + type)."""

    def __init__(self, cfg: ObjectModelConfig) -> None:
        super().__init__()
        self.words = nn.Embedding(cfg.vocab_size, cfg.dim, padding_idx=0)
        self.position = nn.Parameter(torch.zeros(cfg.max_tokens, cfg.dim))
        nn.init.normal_(self.position, std=0.02)

    def forward(self, action: torch.Tensor) -> torch.Tensor:
        return self.words(action) + self.position


class ObjectTransition(nn.Module):
    """``T``: latent ``[B, N, D]``, mask, action ``[B, K]`` -> next latent ``[B, N, D]``."""

    def __init__(self, cfg: ObjectModelConfig) -> None:
        super().__init__()
        self.words = WordTokens(cfg)
        self.kind = nn.Parameter(torch.zeros(2, cfg.dim))  # type embeddings: object, word
        nn.init.normal_(self.kind, std=0.02)
        self.blocks = nn.ModuleList(
            Block(cfg.dim, cfg.heads, cfg.mlp_ratio) for _ in range(cfg.transition_layers)
        )
        self.norm = nn.LayerNorm(cfg.dim, elementwise_affine=False)  # the encoder's latent scale
        self.num_slots = cfg.num_slots

    def forward(self, latent: torch.Tensor, mask: torch.Tensor, action: torch.Tensor):
        mask = mask.bool()
        x = torch.cat([latent + self.kind[0], self.words(action) + self.kind[1]], dim=1)
        keys = torch.cat([mask, action != 0], dim=1)
        for block in self.blocks:
            x = block(x, keys)
        return self.norm(x[:, : self.num_slots]) * mask.unsqueeze(-1)


class ObjectFeasibility(nn.Module):
    """``f``: latent, mask, action ``[B, K]`` -> probability ``[B]``; :meth:`all_actions` scores a
    table of actions ``[A, K]`` for every latent at once, ``[B, A]``."""

    def __init__(self, cfg: ObjectModelConfig) -> None:
        super().__init__()
        self.words = WordTokens(cfg)
        self.query = nn.Sequential(
            nn.Linear(cfg.max_tokens * cfg.dim, cfg.dim), nn.GELU(), nn.Linear(cfg.dim, cfg.dim)
        )
        self.blocks = nn.ModuleList(
            Block(cfg.dim, cfg.heads, cfg.mlp_ratio, cross=True)
            for _ in range(cfg.feasibility_layers)
        )
        self.head = nn.Sequential(
            nn.LayerNorm(cfg.dim), nn.Linear(cfg.dim, cfg.dim), nn.GELU(), nn.Linear(cfg.dim, 1)
        )

    def queries(self, action: torch.Tensor) -> torch.Tensor:
        """The action side: ids ``[..., K]`` -> query tokens ``[..., D]``."""
        return self.query(self.words(action).flatten(-2))

    def logits(self, latent: torch.Tensor, mask: torch.Tensor, query: torch.Tensor):
        """Queries ``[B, Q, D]`` over each latent's objects -> logits ``[B, Q]``."""
        mask = mask.bool()
        for block in self.blocks:
            query = block(query, mask, context=latent)
        return self.head(query).squeeze(-1)

    def forward(self, latent: torch.Tensor, mask: torch.Tensor, action: torch.Tensor):
        return torch.sigmoid(self.logits(latent, mask, self.queries(action)[:, None]))[:, 0]

    def all_actions(self, latent: torch.Tensor, mask: torch.Tensor, table: torch.Tensor):
        query = self.queries(table)[None].expand(latent.shape[0], -1, -1)
        return torch.sigmoid(self.logits(latent, mask, query))


class ObjectModel(nn.Module):
    """The three parts, built from one config."""

    def __init__(self, cfg: ObjectModelConfig) -> None:
        super().__init__()
        if cfg.vocab_size < 2:
            raise InputError("the object model needs the schema's vocabulary size (>= 2)")
        self.cfg = cfg
        self.encoder = ObjectEncoder(cfg)
        self.transition = ObjectTransition(cfg)
        self.feasibility = ObjectFeasibility(cfg)
