"""The training config: one dataclass, one doc line per field, loaded from TOML (``training/``).

Defaults follow the paper's table of parameters (Adam, gradient clip 1.0, batch 32, focal loss
with gamma 2, linear warm-up then cosine decay, plans of at most 6 actions) except where the
machine does not allow it: far fewer epochs (validation F1 is measured every epoch) and a larger
learning rate to go with them (1e-3 instead of 1e-4).
"""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from parl.errors import InputError


@dataclass
class TrainConfig:
    """Everything ``parl train`` needs; every field can be set in the TOML file."""

    name: str = "run"  # run name; checkpoints go to ``out_dir``
    dataset: str = ""  # dataset directory (``parl data collect``), relative to the repo root
    extra_datasets: list[str] = field(default_factory=list)  # trained on too (e.g. on-policy)
    init_checkpoint: str = ""  # start from these weights (same architecture): fine-tuning
    out_dir: str = ""  # where checkpoints go; default ``runs/<name>``
    seed: int = 0  # seeds the model init, the train/validation split and every batch
    val_fraction: float = 0.05  # share of trajectories held out for validation
    max_trajectories: int = 0  # use only the first N trajectories (0 = all)
    vocabulary: list[str] = field(default_factory=list)  # expected schema words ([] = any)
    # model
    channels: int = 32  # latent channels C of the 13x13xC map
    feasibility_channels: int = 16  # key width per feasibility head
    feasibility_heads: int = 8  # match heads of the feasibility model
    feasibility_keys: bool = True  # per-pair key projection (False: heads match the latent)
    feasibility_additive: bool = False  # match scores linear in the words; MLP of scores only
    feasibility_conjunctive: bool = False  # a cell's match: product of per-word matches (AND)
    feasibility_reach_gate: bool = False  # ... times the flood's facing channel (conjunctive)
    encoder_dilations: list[int] = field(default_factory=lambda: [1, 2, 4, 8, 1, 2, 4, 8])  # phi
    transition_dilations: list[int] = field(default_factory=lambda: [1, 2, 4, 8])  # T, one per word
    word_dim: int = 32  # action word embedding size
    mlp_hidden: int = 64  # hidden units of the feasibility MLP
    # optimisation
    epochs: int = 20  # passes over the training trajectories (paper: 2000)
    batch_size: int = 32  # trajectories per step and process
    lr: float = 1e-3  # Adam learning rate after warm-up (paper: 1e-4, over 2000 epochs)
    weight_decay: float = 0.0  # Adam L2 weight decay
    warmup_epochs: float = 1.0  # linear warm-up length (paper: 20 of 2000 epochs)
    min_lr_ratio: float = 0.0  # cosine decay ends at lr * min_lr_ratio
    grad_clip: float = 1.0  # clip the gradient norm to this
    # loss
    max_suffix: int = 6  # roll the transition over at most this many actions (paper: 6)
    latent_weight: float = 1.0  # weight of the latent L2 term
    rollout_noise: float = 0.0  # Gaussian noise x content RMS on each rolled latent (robust T)
    target_grad: bool = False  # let the L2 term's gradient reach phi(s') too (collapse-prone)
    focal_gamma: float = 2.0  # focal loss gamma (0 = binary cross-entropy)
    dense_actions: int = 8  # extra labelled actions per rolled state (0 = dataset labels only)
    dense_weight: float = 1.0  # weight of the feasibility loss on the extra actions
    reach_weight: float = 0.0  # BCE of the latent's 2 flood channels vs true reachability
    flood_steps: int = 40  # propagation steps of the model's reachability channels (0 = none)
    content_channels: int = 0  # latent channels holding each cell's own embedding (flood gates)
    content_transition: bool = False  # the transition rewrites only the content channels
    transition_norm: bool = False  # the transition's blocks normalise each cell's input
    context_norm: bool = False  # phi's context channels normalised per cell (bounds the latent)
    categorical_content: bool = False  # T predicts each cell's next indices (content transition)
    category_weight: float = 1.0  # weight of the cross-entropy of those against the next state
    flood_from_reach: bool = False  # T floods from the previous reach (no learned start cell)
    agent_start: bool = False  # phi floods from the agent's cell (no learned start cell)
    # machine
    threads: int = 2  # torch intra-op threads per process
    progress: bool = True  # show a tqdm progress bar

    @property
    def run_dir(self) -> Path:
        return Path(self.out_dir or f"runs/{self.name}")

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(f"unknown training config keys: {', '.join(unknown)}")
        return cls(**data)

    @classmethod
    def load(cls, path: str | Path) -> TrainConfig:
        """Read a TOML file (flat keys, or grouped under any tables) into a config."""
        path = Path(path)
        try:
            raw = tomllib.loads(path.read_text())
        except FileNotFoundError as exc:
            raise InputError(f"no training config at {path}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"{path} is not valid TOML: {exc}") from exc
        flat: dict[str, Any] = {}
        for key, value in raw.items():
            if isinstance(value, dict):
                flat.update(value)
            else:
                flat[key] = value
        return cls.from_dict(flat)
