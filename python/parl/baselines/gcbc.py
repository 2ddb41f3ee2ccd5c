"""Goal-Conditioned BC for the kitchens (the paper's Table 2 baseline, appendix "Goal-Conditioned
Behavior Cloning for Kitchen-Worlds").

The model sees the current point clouds and the goal action and predicts the next abstract action
word by word. It uses the object model's cloud encoding and word tokens
(:mod:`parl.models.objects`): an encoder over the object tokens and the goal's K word tokens,
then a decoder whose query at word position ``k`` is made from the words before it and attends
to the encoder's tokens, giving a distribution over the vocabulary (autoregressive decoding).
At test time every schema action is scored by the sum of its words' log-probabilities (exact
constrained decoding), and the best one not excluded is executed; the loop replans after every
action, as ours does.

Training data: the demonstrations of the object model's dataset with hindsight relabelling: from
state ``s_i`` of a successful trajectory, the goal is a later action ``a_j`` (``j >= i``) and the
target ``a_i``. Failure trajectories are not imitated. Supervision (a) only.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from parl.actions import ActionSchema
from parl.errors import InputError
from parl.models.objects import Block, ObjectEncoder, ObjectModelConfig, WordTokens
from parl.tomlconfig import load_toml_config

ARCHITECTURE = "gcbc"


@dataclass(frozen=True)
class GCBCConfig:
    """A GC-BC recipe (``parl baselines train-gcbc CONFIG``)."""

    name: str = "gcbc"  # run name; checkpoints go to ``out_dir``
    dataset: str = ""  # a kitchen dataset (``parl data collect-kitchen``)
    extra_datasets: list[str] = field(default_factory=list)  # trained on too
    max_scenes: int = 0  # the first N scenes of each dataset only (0 = all)
    out_dir: str = ""  # default ``runs/<name>``
    seed: int = 0  # seeds the init and every batch
    steps: int = 2000  # optimiser steps
    batch_size: int = 32  # (state, goal, next action) samples per step
    lr: float = 1e-3  # Adam learning rate after warm-up
    warmup_steps: int = 100  # linear warm-up
    grad_clip: float = 1.0  # clip the gradient norm to this
    checkpoint_every: int = 250  # steps between checkpoints (resumable)
    threads: int = 2  # torch threads
    progress: bool = True  # show a tqdm progress bar
    model: ObjectModelConfig = field(default_factory=ObjectModelConfig)  # encoder ([model])

    @property
    def run_dir(self) -> Path:
        return Path(self.out_dir or f"runs/{self.name}")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GCBCConfig:
        data = dict(data)
        model = data.pop("model", {})
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(f"unknown GC-BC config keys: {', '.join(unknown)}")
        if not isinstance(model, dict):
            raise InputError("[model] must be a table")
        try:
            return cls(**data, model=ObjectModelConfig(**model))
        except (TypeError, ValueError) as exc:
            raise InputError(f"bad GC-BC config: {exc}") from exc

    @classmethod
    def load(cls, path: str | Path) -> GCBCConfig:
        return load_toml_config(path, cls.from_dict, "GC-BC config")


class GCBCModel(nn.Module):
    """Point clouds + goal words -> log-probabilities of candidate next actions."""

    def __init__(self, cfg: ObjectModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.objects = ObjectEncoder(cfg)
        self.goal = WordTokens(cfg)
        self.kind = nn.Parameter(torch.zeros(2, cfg.dim))  # object, goal word
        nn.init.normal_(self.kind, std=0.02)
        self.memory = nn.ModuleList(
            Block(cfg.dim, cfg.heads, cfg.mlp_ratio) for _ in range(cfg.transition_layers)
        )
        self.prefix = WordTokens(cfg)
        self.position = nn.Parameter(torch.zeros(cfg.max_tokens, cfg.dim))
        nn.init.normal_(self.position, std=0.02)
        self.query = nn.Linear(cfg.max_tokens * cfg.dim, cfg.dim)
        self.decoder = nn.ModuleList(
            Block(cfg.dim, cfg.heads, cfg.mlp_ratio, cross=True)
            for _ in range(cfg.feasibility_layers)
        )
        self.out = nn.Sequential(nn.LayerNorm(cfg.dim), nn.Linear(cfg.dim, cfg.vocab_size))

    def encode(self, obs: torch.Tensor, mask: torch.Tensor, goal: torch.Tensor):
        """Encoder tokens ``[B, N + K, D]`` and their key mask."""
        tokens = self.objects(obs, mask)
        x = torch.cat([tokens + self.kind[0], self.goal(goal) + self.kind[1]], dim=1)
        keys = torch.cat([mask.bool(), goal != 0], dim=1)
        for block in self.memory:
            x = block(x, keys)
        return x, keys

    def log_probs(self, memory: torch.Tensor, keys: torch.Tensor, actions: torch.Tensor):
        """``actions [B, A, K]`` -> the log-probability of each, ``[B, A]``: word ``k`` given the
        words before it (later ones hidden by the <pad> id 0)."""
        B, A, K = actions.shape
        causal = torch.tril(torch.ones(K, K, dtype=torch.bool), diagonal=-1)  # [k, j]: j < k
        prefixes = actions[:, :, None, :] * causal  # [B, A, K, K], word k's visible prefix
        q = self.query(self.prefix(prefixes).flatten(-2)) + self.position  # [B, A, K, D]
        q = q.reshape(B, A * K, -1)
        for block in self.decoder:
            q = block(q, keys, context=memory)
        logp = self.out(q).log_softmax(-1).reshape(B, A, K, -1)
        picked = logp.gather(-1, actions[..., None]).squeeze(-1)  # [B, A, K]
        return (picked * (actions != 0)).sum(-1)


@dataclass
class Relabelled:
    """Hindsight samples: state index, goal action row, target action row."""

    states: np.ndarray
    goals: np.ndarray
    targets: np.ndarray


def relabel(data) -> Relabelled:
    """Every (state ``s_i``, goal ``a_j``, target ``a_i``), ``i <= j``, of the successful
    trajectories of a :class:`parl.training.objects.KitchenData`."""
    states, goals, targets = [], [], []
    for r in np.flatnonzero(data.main):
        s0, a0, n = int(data.s0[r]), int(data.a0[r]), int(data.n[r])
        for i in range(n):
            for j in range(i, n):
                states.append(s0 + i)
                goals.append(a0 + j)
                targets.append(a0 + i)
    return Relabelled(np.asarray(states), np.asarray(goals), np.asarray(targets))


def train_gcbc(cfg: GCBCConfig, resume: bool = False) -> Path:
    """Train GC-BC; checkpoints ``<run_dir>/last.pt`` every ``checkpoint_every`` steps."""
    from dataclasses import replace

    from parl.training.checkpoint import load_checkpoint, save_checkpoint
    from parl.training.losses import lr_factor
    from parl.training.objects import load_kitchen_datasets

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    if not cfg.dataset:
        raise InputError("the GC-BC config names no dataset")
    data = load_kitchen_datasets(cfg.dataset, cfg.extra_datasets, cfg.max_scenes)
    samples = relabel(data)
    mcfg = replace(
        cfg.model,
        vocab_size=len(data.schema.vocabulary),
        max_tokens=data.schema.max_tokens,
        num_slots=data.states.shape[1],
        num_points=data.states.shape[2],
    )
    model = GCBCModel(mcfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, cfg.warmup_steps, cfg.steps, 0.0)
    )
    run = cfg.run_dir
    run.mkdir(parents=True, exist_ok=True)
    last = run / "last.pt"
    step, history, elapsed = 0, [], 0.0
    if resume and last.exists():
        ckpt = load_checkpoint(last, ARCHITECTURE)
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        step, history, elapsed = ckpt["step"], ckpt["history"], ckpt["train_seconds"]
    print(
        f"{cfg.name}: {len(samples.states)} relabelled samples from {int(data.main.sum())}"
        f" demonstrations, {sum(p.numel() for p in model.parameters())} parameters",
        file=sys.stderr,
    )

    def save(step: int) -> None:
        state = {
            "model_config": mcfg.to_json(),
            "schema": data.schema.to_json(),
            "config": {**asdict(cfg), "model": mcfg.to_json()},
            "data": {"path": cfg.dataset, "collection": data.collection,
                     "samples": len(samples.states)},
            "model": model.state_dict(),
            "optimizer": opt.state_dict(),
            "scheduler": sched.state_dict(),
            "step": step,
            "history": history,
            "train_seconds": elapsed,
        }  # fmt: skip
        save_checkpoint(last, state, ARCHITECTURE)

    bar = tqdm(range(step, cfg.steps), desc=cfg.name, disable=not cfg.progress, leave=False)
    t0 = time.perf_counter()
    for step in bar:
        rng = np.random.default_rng([cfg.seed, step])
        pick = rng.integers(0, len(samples.states), cfg.batch_size)
        points = rng.choice(data.states.shape[2], mcfg.encoder_points, replace=False)
        s = samples.states[pick]
        obs = torch.as_tensor(data.states[s][:, :, points].astype(np.float32))
        mask = torch.as_tensor(data.masks[s])
        goal = torch.as_tensor(data.actions[samples.goals[pick]])
        target = torch.as_tensor(data.actions[samples.targets[pick]])[:, None]
        memory, keys = model.encode(obs, mask, goal)
        loss = -model.log_probs(memory, keys, target).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        sched.step()
        if step % 10 == 0:
            bar.set_postfix(loss=f"{loss.item():.3f}")
        if (step + 1) % cfg.checkpoint_every == 0 or step + 1 == cfg.steps:
            elapsed += time.perf_counter() - t0
            t0 = time.perf_counter()
            history.append({"step": step + 1, "loss": float(loss.item()), "seconds": elapsed})
            save(step + 1)
    return last


class GCBCPolicy:
    """A trained GC-BC checkpoint as the kitchen loop's proposer."""

    def __init__(self, checkpoint: str | Path, threads: int = 1) -> None:
        from parl.training.checkpoint import load_checkpoint

        torch.set_num_threads(threads)
        ckpt = load_checkpoint(checkpoint, ARCHITECTURE)
        self.schema = ActionSchema.from_json(ckpt["schema"])
        self.model = GCBCModel(ObjectModelConfig.from_json(ckpt["model_config"])).eval()
        self.model.load_state_dict(ckpt["model"])
        self.table = torch.as_tensor(np.asarray(self.schema.token_table, np.int64))
        self.steps = ckpt["step"]

    @torch.no_grad()
    def __call__(self, obs: dict[str, np.ndarray], goal: str, exclude: list[Any]):
        from parl.planner import resolve_goal

        pattern = resolve_goal(goal, self.schema)
        goal_ids = torch.as_tensor([self.schema.tokens(pattern)])
        points = torch.as_tensor(obs["points"][None].astype(np.float32))
        mask = torch.as_tensor(obs["object_mask"][None].astype(bool))
        memory, keys = self.model.encode(points, mask, goal_ids)
        logp = self.model.log_probs(memory, keys, self.table[None])[0]
        for a in exclude:
            logp[self.schema.action_index[a]] = -torch.inf
        best = int(logp.argmax())
        return [self.schema.actions[best]], float(logp[best].exp())
