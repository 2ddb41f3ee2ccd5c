"""The BabyAI grid model (the paper's appendix "Model Architecture for BabyAI").

* :class:`GridEncoder` ``phi``: the 13x13x5 observation (integer indices, see
  :mod:`parl.envs.babyai`) -> a latent map ``[13, 13, C]``. Each channel is embedded (one table per
  channel, summed), then dilated residual 3x3 convolutions give every cell a receptive field over
  the whole grid (reachability through rooms and doors is a global property), at full resolution
  so that doors, keys and walls stay localised.
* :class:`GridTransition` ``T``: K residual FiLM blocks, block ``i`` modulated by the embedding of
  action word ``w_i`` (together with the whole action's embedding, which binds the words); the
  residual form keeps ``T`` close to the identity, so rolled latents stay near ``phi``'s range
  over chains longer than those seen in training.
* :class:`GridFeasibility` ``f``: per-cell keys modulated FiLM-style by the action (per cell:
  "is this the named object, and can it be acted on"), a max pool over cells and a two-layer
  MLP. Per-cell (1x1) work keeps the per-pair cost low: the planner scores thousands of pairs
  per plan, while ``T`` runs only on the beam's survivors.
* Two latent channels are reachability maps (:class:`Flood`): where the agent can walk, and
  which cells it can face, flooded from learned passability and start gates.

Latents are channels-last ``[batch, 13, 13, C]`` (the paper's H x W x C); actions are int64
``[batch, K]`` token ids of the model's schema (0 = ``<pad>``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

import torch
from torch import nn

#: Type index of the agent's cell in the observation (minigrid's ``OBJECT_TO_IDX["agent"]``).
AGENT_TYPE = 10

#: Sizes of the index tables for the five observation channels (type, colour, state, carried
#: type, carried colour); indices outside are clamped.
CHANNEL_SIZES = (16, 8, 4, 16, 8)

#: Smallest facing value the reach gate takes the log of (a cell out of reach scores log 1e-4).
GATE_FLOOR = 1e-4

#: Options earlier versions of :class:`GridModelConfig` had, with the value that switched them off:
#: a checkpoint recording one at that value still loads (the key is dropped); any other value
#: describes a model this code cannot build.
RETIRED_OPTIONS: dict[str, object] = {
    "feasibility_additive": False,
    "transition_norm": False,
    "context_norm": False,
    "categorical_content": False,
}


@dataclass(frozen=True)
class GridModelConfig:
    """Architecture of the grid model (stored in checkpoints; a mismatch is an error)."""

    vocab_size: int = 13  # number of action words, <pad> included
    max_tokens: int = 4  # K: words per action, one FiLM layer each
    channels: int = 32  # C: latent channels per cell
    encoder_dilations: tuple[int, ...] = (1, 2, 4, 8, 1, 2, 4, 8)  # one residual block each
    transition_dilations: tuple[int, ...] = (1, 2, 4, 8)  # one per FiLM block (len = K)
    feasibility_channels: int = 16  # key width per feasibility head
    feasibility_heads: int = 8  # match heads of the feasibility model
    feasibility_keys: bool = True  # project cells to keys per pair (False: match the latent)
    feasibility_conjunctive: bool = False  # a cell's match is the product of its words' matches
    feasibility_reach_gate: bool = False  # a cell's match also times its facing flood channel
    reach_gate_grad: bool = False  # the feasibility loss trains the flood through that gate
    word_dim: int = 32  # word embedding size
    mlp_hidden: int = 64  # hidden units of the feasibility MLP
    flood_steps: int = 40  # propagation steps of the reachability channel (0 = none)
    flood_min: bool = False  # a path's reach is its weakest passability (product: decays)
    content_channels: int = 0  # latent channels that are the cell's own embedding (0 = none)
    content_transition: bool = False  # T rewrites only the content from content and reach
    flood_from_reach: bool = False  # T floods from the previous reach, not a learned start cell
    agent_start: bool = False  # phi floods from the agent's cell, not a learned start cell
    grid: tuple[int, int] = (13, 13)  # observation height and width
    obs_channels: int = 5  # observation channels

    def __post_init__(self) -> None:
        object.__setattr__(self, "encoder_dilations", tuple(self.encoder_dilations))
        object.__setattr__(self, "transition_dilations", tuple(self.transition_dilations))
        object.__setattr__(self, "grid", tuple(self.grid))
        if len(self.transition_dilations) != self.max_tokens:
            raise ValueError("transition_dilations needs one entry per action word (K)")
        if not 0 <= self.content_channels <= self.channels - 2:
            raise ValueError("content_channels must leave room for the 2 flood channels")
        if self.content_transition and not (self.content_channels and self.flood_steps):
            raise ValueError("content_transition needs content_channels and the flood")
        if self.flood_from_reach and not self.flood_steps:
            raise ValueError("flood_from_reach needs the flood (flood_steps > 0)")
        if self.agent_start and not self.flood_steps:
            raise ValueError("agent_start needs the flood (flood_steps > 0)")
        if self.flood_min and not self.flood_steps:
            raise ValueError("flood_min needs the flood (flood_steps > 0)")
        if self.feasibility_conjunctive and self.feasibility_keys:
            raise ValueError(
                "feasibility_conjunctive matches the latent per word: it needs"
                " feasibility_keys = false"
            )
        if self.reach_gate_grad and not self.feasibility_reach_gate:
            raise ValueError("reach_gate_grad needs feasibility_reach_gate")
        if self.feasibility_reach_gate and not (self.feasibility_conjunctive and self.flood_steps):
            raise ValueError(
                "feasibility_reach_gate multiplies the conjunctive match by the flood's facing"
                " channel: it needs feasibility_conjunctive = true and flood_steps > 0"
            )

    @property
    def latent_shape(self) -> tuple[int, int, int]:
        return (*self.grid, self.channels)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> GridModelConfig:
        """A recorded :meth:`to_json`: fields added since take their defaults, and options since
        retired are dropped where they were off; raises ``ValueError`` naming any other key."""
        retired = RETIRED_OPTIONS.items()
        used = [f"{k} = {data[k]!r}" for k, off in retired if data.get(k, off) != off]
        if used:
            raise ValueError(
                f"the model was built with {', '.join(used)}: retired option(s) this version"
                " cannot build; retrain without them"
            )
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known - set(RETIRED_OPTIONS))
        if unknown:
            raise ValueError(f"unknown model config keys: {', '.join(unknown)}")
        return cls(**{k: v for k, v in data.items() if k in known})


class ResBlock(nn.Module):
    """``x + conv1x1(relu(conv3x3_d(relu(x))))``, the 3x3 conv dilated by ``d``."""

    def __init__(self, channels: int, dilation: int) -> None:
        super().__init__()
        self.a = nn.Conv2d(channels, channels, 3, padding=dilation, dilation=dilation)
        self.b = nn.Conv2d(channels, channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.b(torch.relu(self.a(torch.relu(x))))


def cross_max(x: torch.Tensor) -> torch.Tensor:
    """Max over each cell and its four neighbours (``x`` is ``[B, 1, H, W]``)."""
    rows = torch.nn.functional.max_pool2d(x, (3, 1), stride=1, padding=(1, 0))
    cols = torch.nn.functional.max_pool2d(x, (1, 3), stride=1, padding=(0, 1))
    return torch.maximum(rows, cols)


class Flood(nn.Module):
    """Reachability channels from features: a learned passability and start cell, flooded.

    ``passable = sigmoid(w . h)``, ``reach_0 = sigmoid(v . h)``, then ``flood_steps`` times
    ``reach = max(reach, cross_max(reach) * passable)``; returns ``[reach, cross_max(reach)]``
    (the cells the agent can walk to, and the cells it can face). A value-iteration-like
    propagation: a plain CNN needs a grid-sized receptive field and many examples to learn
    reachability through rooms and doors, and it is what feasibility turns on. A given ``start``
    ``[B, 1, H, W]`` replaces ``reach_0`` (the transition's ``flood_from_reach``).

    With ``weakest`` the step is ``reach = max(reach, min(cross_max(reach), passable))``: a cell's
    reach is the best path's weakest passability. The product decays along a path (0.95 per cell
    leaves 0.5 after 13 cells), so far cells read as hardly reachable however open the way is.
    """

    def __init__(self, channels: int, steps: int, weakest: bool = False) -> None:
        super().__init__()
        self.steps, self.weakest = steps, weakest
        self.gates = nn.Conv2d(channels, 2, 1)  # reads ``channels`` features per cell

    def forward(self, h: torch.Tensor, start: torch.Tensor | None = None) -> torch.Tensor:
        gates = torch.sigmoid(self.gates(h))
        passable, reach = gates[:, :1], gates[:, 1:] if start is None else start
        for _ in range(self.steps):
            step = cross_max(reach)
            step = torch.minimum(step, passable) if self.weakest else step * passable
            reach = torch.maximum(reach, step)
        return torch.cat([reach, cross_max(reach)], dim=1)


def with_flood(
    h: torch.Tensor,
    flood: Flood | None,
    gates_from: torch.Tensor | None = None,
    start: torch.Tensor | None = None,
) -> torch.Tensor:
    """Channels-first features -> channels-last latent, the last 2 channels the flood's
    (its gates read ``gates_from``, by default ``h``)."""
    if flood is not None:
        gates = h if gates_from is None else gates_from
        h = torch.cat([h[:, :-2], flood(gates, start)], dim=1)
    return h.permute(0, 2, 3, 1)


class GridEncoder(nn.Module):
    """``phi``: observation float32 ``[B, 13, 13, 5]`` -> latent ``[B, 13, 13, C]``.

    With ``content_channels = k > 0`` the first ``k`` latent channels are the cell's own
    embedding, unmixed with its context, and the flood gates read only them: passability is then
    a function of what a cell holds, which the transition can reproduce anywhere (an opened door
    is passable wherever it is), not of where the cell lies in the training scenes.

    With ``agent_start`` the flood starts at the agent's cell (read from the observation) instead of
    a learned start gate, which an unseen cell can open (the red key, after ``flood_from_reach``).
    """

    def __init__(self, cfg: GridModelConfig) -> None:
        super().__init__()
        c, self.content = cfg.channels, cfg.content_channels
        self.tables = nn.ModuleList(nn.Embedding(n, c) for n in CHANNEL_SIZES[: cfg.obs_channels])
        self.blocks = nn.Sequential(*(ResBlock(c, d) for d in cfg.encoder_dilations))
        self.out = nn.Conv2d(c, c, 1)
        gate_inputs = self.content or c
        self.flood = Flood(gate_inputs, cfg.flood_steps, cfg.flood_min) if cfg.flood_steps else None
        self.agent_start = cfg.agent_start

    def embed(self, idx: torch.Tensor) -> torch.Tensor:
        """Cell values ``[..., channels]`` (int) -> each cell's own embedding ``[..., C]``, the
        sum of one table row per observation channel."""
        return sum(
            table(idx[..., i].clamp(0, table.num_embeddings - 1))
            for i, table in enumerate(self.tables)
        )

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        idx = observation.long()
        x = self.embed(idx).permute(0, 3, 1, 2)
        h = x + self.out(torch.relu(self.blocks(x)))
        start = (idx[..., 0] == AGENT_TYPE).float()[:, None] if self.agent_start else None
        if self.content:
            k = self.content
            return with_flood(torch.cat([x[:, :k], h[:, k:]], 1), self.flood, x[:, :k], start)
        return with_flood(h, self.flood, gates_from=x, start=start)


class ActionWords(nn.Module):
    """Token ids ``[B, K]`` -> per-word conditioning ``[B, K, 2 * word_dim]`` (word, whole)."""

    def __init__(self, cfg: GridModelConfig) -> None:
        super().__init__()
        self.table = nn.Embedding(cfg.vocab_size, cfg.word_dim, padding_idx=0)
        self.position = nn.Parameter(torch.zeros(cfg.max_tokens, cfg.word_dim))

    def forward(self, action: torch.Tensor) -> torch.Tensor:
        words = self.table(action) + self.position
        whole = words.sum(dim=1, keepdim=True).expand_as(words)
        return torch.cat([words, whole], dim=-1)


class GridTransition(nn.Module):
    """``T``: latent ``[B, H, W, C]``, action ``[B, K]`` -> next latent, K residual FiLM blocks.

    Block ``i``: ``x + conv1x1(relu(FiLM_i(conv3x3_d(relu(x)))))``; the two reachability
    channels are then flooded afresh from the new features (an opened door lets the flood through).
    With content channels the flood is the encoder's own (shared gates), reading the predicted
    content channels, which the latent loss ties to ``phi``'s embedding of the next state. With
    ``content_transition`` the blocks read only the content and the two reach channels and
    rewrite only the content (``y + conv1x1(relu(FiLM(conv3x3_d([y, reach]))))``); the context
    channels pass through. An edit then depends on what the cells around hold, not on where
    they lie in the training scenes (a door between two corridor rooms opens like one off the hall).

    With ``flood_from_reach`` the new reach is flooded from the previous one (the agent ends an
    abstract action inside the region it could walk to, and no action here closes a way) through
    the new passability, instead of from a start cell the gates pick out of T's output (a learned
    start gate can fire at an unseen object's own cell and flood it behind locked doors).
    """

    def __init__(self, cfg: GridModelConfig, flood: Flood | None = None) -> None:
        super().__init__()
        c, self.content = cfg.channels, cfg.content_channels
        self.content_only = cfg.content_transition
        inputs, outputs = (self.content + 2, self.content) if self.content_only else (c, c)
        self.words = ActionWords(cfg)
        self.a = nn.ModuleList(
            nn.Conv2d(inputs, c, 3, padding=d, dilation=d) for d in cfg.transition_dilations
        )
        self.film = nn.ModuleList(nn.Linear(2 * cfg.word_dim, 2 * c) for _ in self.a)
        self.b = nn.ModuleList(nn.Conv2d(c, outputs, 1) for _ in self.a)
        if self.content:
            self.flood = flood
        else:
            self.flood = Flood(c, cfg.flood_steps, cfg.flood_min) if cfg.flood_steps else None
        self.from_reach = cfg.flood_from_reach
        self.codebook: torch.Tensor | None = None  # see :meth:`snap_content`
        self.margin = 0.0

    def snap_content(self, encoder: GridEncoder, cells: torch.Tensor, margin: float) -> None:
        """From now on write each cell's predicted content as the nearest of the contents of
        ``cells`` (int ``[N, 5]`` observation values), embedded by ``encoder`` (``phi``), where
        that nearest is closer than ``margin`` (in (0, 1)) times the runner-up.

        An inference-time projection for the content transition: its rolled content then stays
        on the set of real cells' embeddings step after step, instead of drifting off it beyond
        the 3 actions of the training rollouts. A cell between two codes (often one an action is
        changing) keeps T's blend instead of committing to one of them.
        """
        if not 0.0 < margin < 1.0:
            raise ValueError(f"the snapping margin must be in (0, 1), got {margin}")
        if not self.content_only:
            raise ValueError("snap_content needs the content transition (content_transition)")
        self.margin = margin
        with torch.no_grad():
            self.codebook = encoder.embed(cells.long())[:, : self.content].clone()

    def forward(self, latent: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        words = self.words(action)
        x = latent.permute(0, 3, 1, 2)
        k, reach = self.content, x[:, -2:]
        y = x[:, :k] if self.content_only else x  # what the blocks rewrite
        for i, (a, film, b) in enumerate(zip(self.a, self.film, self.b, strict=True)):
            gamma, beta = film(words[:, i])[:, :, None, None].chunk(2, dim=1)
            seen = torch.cat([y, reach], 1) if self.content_only else y
            y = y + b(torch.relu(a(torch.relu(seen)) * (1 + gamma) + beta))
        if self.codebook is not None:
            y = snap(y, self.codebook, self.margin)
        out = torch.cat([y, x[:, k:]], 1) if self.content_only else y
        start = x[:, -2:-1] if self.from_reach else None
        return with_flood(out, self.flood, out[:, :k] if k else None, start)


def snap(content: torch.Tensor, codebook: torch.Tensor, margin: float) -> torch.Tensor:
    """Each cell of ``content [B, k, H, W]`` replaced by its nearest row of ``codebook [N, k]``
    where that row is closer than ``margin`` times the second nearest."""
    k, H, W = content.shape[1:]
    flat = content.permute(0, 2, 3, 1).reshape(-1, k)
    squared = (codebook * codebook).sum(-1) - 2 * flat @ codebook.T + (flat * flat).sum(-1)[:, None]
    two = torch.topk(squared, 2, dim=-1, largest=False)  # d1 < m d2  <=>  d1^2 < m^2 d2^2
    sure = two.values[:, :1] < margin * margin * two.values[:, 1:]
    nearest = torch.where(sure, codebook[two.indices[:, 0]], flat)
    return nearest.reshape(-1, H, W, k).permute(0, 3, 1, 2)


def log_sigmoid(x: torch.Tensor) -> torch.Tensor:
    """``log sigmoid(x)``, written so that its ONNX graph stays finite (the exported LogSigmoid
    underflows to log 0 for very negative x, and -inf times a padding mask of 0 is NaN)."""
    return torch.clamp(x, max=0.0) - torch.log1p(torch.exp(-x.abs()))


class GridFeasibility(nn.Module):
    """``f``: latent ``[B, H, W, C]``, action -> feasibility probability ``[B]``.

    Per cell, ``heads`` keys ``k_h = W_h z_cell`` (a 1x1 convolution, action-independent; with
    ``feasibility_keys = False`` the latent cell itself; either way the exported per-pair graph
    costs a few thousand multiply-adds, see :meth:`logits`: the encoder and transition do the
    per-state work once) are
    modulated feature-wise by the action, FiLM-style (``gamma_h(a) * k_h + beta_h(a)``, summed
    over features: a per-head match score of the cell for the action); the scores are max-pooled
    over cells ("some cell is the named object, and can be acted on") and a two-layer MLP of the
    pooled scores and the action embedding gives the logit. ``gamma, beta`` come from an MLP of
    the K word embeddings. (A stack of K FiLM'd ReLU layers, as the paper describes, settled on
    the base rate here: every cell died under the ReLUs before the action mattered.)

    With ``feasibility_conjunctive`` each word ``w`` of the action has its own linear match
    ``t_hw = gamma_hw . z_cell + beta_hw`` per head, and a cell's score is
    ``sum_w log sigmoid(t_hw)``: the log of a product of per-word probabilities (a noisy AND), so
    a cell scores high for ``(pick-up red key)`` only where it is red *and* a key *and* can be
    picked up, each judged by a term learned from other combinations. The MLP reads only the
    pooled scores, so an action never seen in training is judged by the same rule as the others.

    With ``feasibility_reach_gate`` (on the conjunctive query) each cell's product also has the
    factor ``face(cell)``, the latent's last (flood) channel, detached: every action here acts on
    an object next to a cell the agent can walk to (the labels' rule), so "can it be reached"
    is read from the flood, not learned per word. Only the content match has to generalise to an
    unseen combination (the red key).

    With ``reach_gate_grad`` the gate is not detached (and its floor is soft, ``log(face +
    1e-4)``, so a cell out of reach still passes a gradient): the feasibility labels then train
    the flood's passability, the only signal it gets when no reachability targets are given
    (``reach_weight = 0``). Whether an object can be reached is learned from whether acting on
    it succeeded, and passability stays a function of a cell's own content.
    (The agent's own cell always has ``face = 1``: what it carries stays readable.)
    """

    def __init__(self, cfg: GridModelConfig) -> None:
        super().__init__()
        self.heads, self.width = cfg.feasibility_heads, cfg.feasibility_channels
        hf = self.heads * self.width
        self.words = nn.Embedding(cfg.vocab_size, cfg.word_dim, padding_idx=0)
        e = cfg.max_tokens * cfg.word_dim
        if not cfg.feasibility_keys:
            self.width = cfg.channels
            hf = self.heads * self.width
        self.keys = nn.Linear(cfg.channels, hf) if cfg.feasibility_keys else nn.Identity()
        self.conjunctive = cfg.feasibility_conjunctive
        self.reach_gate = cfg.feasibility_reach_gate
        self.gate_grad = cfg.reach_gate_grad
        if self.conjunctive:  # one match per word: applied to each word's embedding
            self.query: nn.Module = nn.Linear(cfg.word_dim, hf + self.heads)
        else:
            self.query = nn.Sequential(
                nn.Linear(e, cfg.mlp_hidden), nn.ReLU(), nn.Linear(cfg.mlp_hidden, hf + self.heads)
            )
        pooled_inputs = self.heads if self.conjunctive else self.heads + e
        self.mlp = nn.Sequential(
            nn.Linear(pooled_inputs, cfg.mlp_hidden), nn.ReLU(), nn.Linear(cfg.mlp_hidden, 1)
        )

    def project(self, latent: torch.Tensor) -> torch.Tensor:
        """The action-independent part: latent -> keys ``[B, H * W, heads * width]``."""
        return self.keys(latent.flatten(1, 2))

    def _condition(self, action: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Token ids ``[..., K]`` -> the action embedding ``e [..., K * word_dim]`` and its
        FiLM terms ``gamma [..., heads, width]``, ``beta [..., heads]``."""
        e = self.words(action).flatten(-2)
        q = self.query(e)
        hf = self.heads * self.width
        return e, q[..., :hf].unflatten(-1, (self.heads, self.width)), q[..., hf:]

    def _word_terms(self, action: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """The conjunctive query: token ids ``[..., K]`` -> per-word FiLM terms
        ``gamma [..., K * heads, width]``, ``beta [..., K * heads]`` and the mask of real (not
        padding) words ``[..., K * heads]``."""
        q = self.query(self.words(action))  # [..., K, hf + heads]
        hf = self.heads * self.width
        gamma = q[..., :hf].unflatten(-1, (self.heads, self.width)).flatten(-3, -2)
        mask = (action != 0).to(q.dtype)[..., None].expand(*action.shape, self.heads)
        return gamma, q[..., hf:].flatten(-2), mask.flatten(-2)

    def _conjoin(
        self,
        scores: torch.Tensor,
        beta: torch.Tensor,
        mask: torch.Tensor,
        keys: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Per-word matches ``[..., cells, K * heads]`` -> pooled log-product ``[..., heads]``
        (with the reach gate, ``keys [B, cells, C]`` give each cell's facing channel)."""
        x = scores + beta[..., None, :]
        terms = log_sigmoid(x) * mask[..., None, :]
        per_cell = terms.unflatten(-1, (-1, self.heads)).sum(-2)  # [..., cells, heads]
        if self.reach_gate and keys is not None:
            face = self._log_face(keys)  # [B, cells]
            face = face[:, None, :, None] if per_cell.dim() == 4 else face[..., None]
            per_cell = per_cell + face
        return per_cell.amax(dim=-2)

    def _log_face(self, cells: torch.Tensor) -> torch.Tensor:
        """The reach gate's log factor per cell, ``[B, cells]``, from the last (facing) channel
        of ``cells [B, cells, C]``: detached with a hard floor, or with ``reach_gate_grad`` a
        soft floor the gradient passes."""
        if self.gate_grad:
            return (cells[..., -1].clamp(min=0.0) + GATE_FLOOR).log()
        return cells[..., -1].detach().clamp(min=GATE_FLOOR).log()

    def _decide(self, pooled: torch.Tensor, e: torch.Tensor | None) -> torch.Tensor:
        """Logits ``[...]`` from the pooled head scores ``[..., heads]`` (and, unless
        conjunctive, the action embedding ``e``)."""
        inputs = pooled if e is None else torch.cat([pooled, e], dim=-1)
        return self.mlp(inputs).squeeze(-1)

    def head(self, keys: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Logits ``[B]`` from :meth:`project`'s keys, one action ``[B, K]`` per state (the
        exported graph)."""
        if self.conjunctive:
            gamma, beta, mask = self._word_terms(action)
            return self._decide(
                self._conjoin(torch.bmm(keys, gamma.transpose(1, 2)), beta, mask, keys), None
            )
        e, gamma, beta = self._condition(action)
        if isinstance(self.keys, nn.Identity):  # every head matches the whole latent cell
            scores = torch.bmm(keys, gamma.transpose(1, 2))
        else:
            k = keys.reshape(keys.shape[0], keys.shape[1], self.heads, self.width)
            scores = (k * gamma[:, None]).sum(-1)  # [B, cells, heads]
        return self._decide(scores.amax(dim=1) + beta, e)

    def head_many(self, keys: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Logits ``[B, D]`` of ``D`` actions ``[B, D, K]`` per state, equal to :meth:`head` on
        each (state, action) pair but without copying the keys per action (training's dense
        labels score many actions per rolled state)."""
        B, D = actions.shape[:2]
        if self.conjunctive:
            gamma, beta, mask = self._word_terms(actions)  # [B, D, K * heads, width], ...
            scores = torch.bmm(keys, gamma.flatten(1, 2).transpose(1, 2))  # [B, cells, D * ...]
            scores = scores.unflatten(-1, (D, -1)).transpose(1, 2)  # [B, D, cells, K * heads]
            return self._decide(self._conjoin(scores, beta, mask, keys), None)
        e, gamma, beta = self._condition(actions)
        if isinstance(self.keys, nn.Identity):
            scores = torch.bmm(keys, gamma.reshape(B, D * self.heads, self.width).transpose(1, 2))
            pooled = scores.amax(dim=1).view(B, D, self.heads)
        else:
            k = keys.reshape(B, keys.shape[1], self.heads, self.width)
            pooled = torch.einsum("bnhw,bdhw->bdnh", k, gamma).amax(dim=2)
        return self._decide(pooled + beta, e)

    def logits(self, latent: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Logits ``[B]`` of one action per latent (the exported per-pair graph).

        Equal to ``head(project(latent), action)``, but with per-pair keys the projection is
        folded into the action's side: ``(W z + b) . gamma = z . (W^T gamma) + b . gamma``, so a
        pair costs what it costs without keys (one ``C``-wide match per head and cell) instead of
        projecting all 169 cells for every pair.
        """
        if isinstance(self.keys, nn.Identity):
            return self.head(latent.flatten(1, 2), action)
        e, gamma, beta = self._condition(action)
        weight = self.keys.weight.view(self.heads, self.width, -1)  # [heads, width, C]
        folded = torch.einsum("bhw,hwc->bhc", gamma, weight)
        offset = (gamma * self.keys.bias.view(self.heads, self.width)).sum(-1)  # [B, heads]
        scores = torch.bmm(latent.flatten(1, 2), folded.transpose(1, 2))  # [B, cells, heads]
        return self._decide(scores.amax(dim=1) + offset + beta, e)

    def all_logits(self, latent: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Logits ``[B, A]`` of every action of ``actions [A, K]`` in each latent ``[B, H, W, C]``
        (the exported all-actions graph): the action side is computed once for all states, and
        each state's cells are matched against all actions in one product, without a copy of the
        latent per pair."""
        B, A = latent.shape[0], actions.shape[0]
        cells = latent.flatten(1, 2)  # [B, cells, C]
        if self.conjunctive:
            # A word's match does not depend on the action it is in: match each distinct word
            # once, then sum each action's words (a constant count matrix [A, V]).
            rows = actions.tolist()
            words = sorted({w for row in rows for w in row if w != 0})
            counts = torch.tensor(
                [[row.count(w) for w in words] for row in rows], dtype=cells.dtype
            )
            q = self.query(self.words(torch.tensor(words)))  # [V, hf + heads]
            hf = self.heads * self.width
            gamma = q[:, :hf].reshape(len(words) * self.heads, self.width)
            x = cells @ gamma.T + q[:, hf:].reshape(-1)  # [B, cells, V * heads]
            per_word = log_sigmoid(x).unflatten(-1, (len(words), self.heads)).transpose(2, 3)
            per_cell = per_word @ counts.T  # [B, cells, heads, A]
            if self.reach_gate:
                per_cell = per_cell + self._log_face(cells)[:, :, None, None]
            return self._decide(per_cell.amax(dim=1).transpose(1, 2), None)  # [B, A]
        e, gamma, beta = self._condition(actions)  # [A, K * word_dim], [A, heads, width], ...
        if not isinstance(self.keys, nn.Identity):  # fold the key projection into the action side
            weight = self.keys.weight.view(self.heads, self.width, -1)
            beta = beta + (gamma * self.keys.bias.view(self.heads, self.width)).sum(-1)
            gamma = torch.einsum("ahw,hwc->ahc", gamma, weight)
        pooled = (cells @ gamma.flatten(0, 1).T).amax(dim=1).view(B, A, self.heads)
        return self._decide(pooled + beta, e.expand(B, A, -1))

    def all_actions(self, latent: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Probabilities ``[B, A]`` of :meth:`all_logits`."""
        return torch.sigmoid(self.all_logits(latent, actions))

    def forward(self, latent: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logits(latent, action))


class GridModel(nn.Module):
    """The three parts together; ``encoder``, ``transition`` and ``feasibility`` export apart."""

    def __init__(self, cfg: GridModelConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or GridModelConfig()
        self.encoder = GridEncoder(self.cfg)
        self.transition = GridTransition(self.cfg, flood=self.encoder.flood)
        self.feasibility = GridFeasibility(self.cfg)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.encoder(observation)
