"""Behaviour cloning of a :class:`FiLMPolicy`: ``parl policy train CONFIG``.

Read top to bottom: config -> samples (by kind, :data:`SAMPLE_KINDS`) -> split by trajectory ->
model -> Adam with linear warm-up and cosine decay, clipped -> epochs of shuffled mini-batches of
cross-entropy -> validation accuracy (overall and per kind) -> atomic checkpoint, resumable after
an interruption at any epoch boundary.

The same loop trains the learned low-level policy and the BC baselines; what differs is the
sample kind and the architecture in ``[model]``.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from tqdm import tqdm

from parl.baselines.samples import end_to_end_samples, high_level_samples
from parl.errors import BundleError, InputError
from parl.policies.film import FiLMConfig, FiLMPolicy
from parl.policies.samples import Samples, low_level_samples, split_by_trajectory
from parl.tomlconfig import load_toml_config

CHECKPOINT_FORMAT = "parl-policy-checkpoint/1"

#: ``[model]`` fields the samples set (observation layout, vocabulary, outputs).
SAMPLE_FIELDS = ("grid", "channel_sizes", "vocab_size", "max_tokens", "num_actions")


#: Sample builders by the config's ``kind``: ``builder(cfg) -> Samples``.
SAMPLE_BUILDERS: dict[str, Callable[[BCConfig], Samples]] = {
    "low-level": lambda c: low_level_samples(
        c.dataset, c.max_trajectories, c.stop_actions, c.seed, c.stop_states
    ),
    "end-to-end": lambda c: end_to_end_samples(c.dataset, c.max_trajectories),
    "high-level": lambda c: high_level_samples(c.dataset, c.max_trajectories),
}
SAMPLE_KINDS = tuple(SAMPLE_BUILDERS)


@dataclass(frozen=True)
class BCConfig:
    """Everything ``parl policy train`` needs; every field can be set in the TOML file."""

    name: str = "policy"  # run name; checkpoints go to ``out_dir``
    kind: str = "low-level"  # which samples (:data:`SAMPLE_KINDS`)
    dataset: str = ""  # dataset directory (``parl data collect``)
    out_dir: str = ""  # default ``runs/<name>``
    seed: int = 0  # seeds the init, the split and every batch
    val_fraction: float = 0.05  # share of trajectories held out for validation
    max_trajectories: int = 0  # use only the first N trajectories (0 = all)
    model: FiLMConfig = field(default_factory=FiLMConfig)  # architecture ([model])
    epochs: int = 3  # passes over the training samples
    batch_size: int = 256  # samples per step
    lr: float = 1e-3  # Adam learning rate after warm-up
    weight_decay: float = 0.0  # Adam L2 weight decay
    warmup_epochs: float = 0.1  # linear warm-up length
    grad_clip: float = 1.0  # clip the gradient norm to this
    stop_actions: int = 0  # low-level only: infeasible actions per labelled state marked done (b)
    stop_states: int = 1  # segment states given those labels: the start, then drawn others
    threads: int = 1  # torch intra-op threads
    progress: bool = True  # show a tqdm progress bar

    @property
    def run_dir(self) -> Path:
        return Path(self.out_dir or f"runs/{self.name}")

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BCConfig:
        """A config from top-level keys and the ``model`` table; an unknown key is an
        :class:`InputError` naming it."""
        data = dict(data)
        model = data.pop("model", {})
        if not isinstance(model, dict):
            raise InputError(f"[model] must be a table, got {model!r}")
        known = {f.name for f in fields(FiLMConfig)} - set(SAMPLE_FIELDS)
        bad = sorted(set(model) - known)
        if bad:
            raise InputError(f"unknown [model] keys: {', '.join(bad)} (expected {sorted(known)})")
        unknown = sorted(set(data) - {f.name for f in fields(cls)})
        if unknown:
            raise InputError(f"unknown policy config keys: {', '.join(unknown)}")
        for name in ("stop_actions", "stop_states"):
            if data.get(name, 0) and data.get("kind", "low-level") != "low-level":
                raise InputError(f"{name} apply to the low-level policy only")
        if not isinstance(data.get("stop_states", 1), int) or data.get("stop_states", 1) < 1:
            raise InputError(
                f"stop_states must be an integer of at least 1, got {data['stop_states']!r}"
            )
        if data.get("kind", "low-level") not in SAMPLE_KINDS:
            raise InputError(f"kind must be one of {', '.join(SAMPLE_KINDS)}, got {data['kind']!r}")
        try:
            return cls(**data, model=FiLMConfig(**model))
        except (TypeError, ValueError) as exc:
            raise InputError(f"bad policy config: {exc}") from exc

    @classmethod
    def load(cls, path: str | Path) -> BCConfig:
        return load_toml_config(path, cls.from_dict, "policy config")


def load_samples(cfg: BCConfig) -> Samples:
    if not cfg.dataset:
        raise InputError("the policy config names no dataset")
    return SAMPLE_BUILDERS[cfg.kind](cfg)


def model_config(cfg: BCConfig, samples: Samples) -> FiLMConfig:
    """The recipe's architecture with the samples' observation layout, vocabulary and outputs."""
    h, w, c = samples.observations.shape[1:]
    sizes = cfg.model.channel_sizes
    if len(sizes) != c:  # one table per channel, sized by the largest value seen (+ margin)
        top = samples.observations.reshape(-1, c).max(0).astype(int)
        sizes = tuple(int(max(4, t + 2)) for t in top)
    return replace(
        cfg.model,
        grid=(h, w),
        channel_sizes=sizes,
        vocab_size=len(samples.vocabulary),
        max_tokens=samples.tokens.shape[1],
        num_actions=samples.num_actions,
    )


def lr_factor(step: int, warmup: int, total: int) -> float:
    """Linear warm-up over ``warmup`` steps, then cosine decay to 0 at ``total``."""
    if step < warmup:
        return (step + 1) / warmup
    progress = min(1.0, (step - warmup) / max(1, total - warmup))
    return 0.5 * (1 + math.cos(math.pi * progress))


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Write ``state`` atomically (temporary file, then rename)."""
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save({"format": CHECKPOINT_FORMAT, **state}, tmp)
    tmp.replace(path)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """A checkpoint of ``parl policy train``; raises :class:`BundleError` otherwise."""
    path = Path(path)
    if not path.is_file():
        raise BundleError(f"no policy checkpoint at {path}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds for foreign files
        raise BundleError(f"{path} is not a readable torch checkpoint: {exc}") from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise BundleError(f"{path} is not a parl policy checkpoint ({CHECKPOINT_FORMAT})")
    return ckpt


def policy_from_checkpoint(ckpt: dict[str, Any]) -> FiLMPolicy:
    model = FiLMPolicy(FiLMConfig.from_json(ckpt["model_config"]))
    model.load_state_dict(ckpt["model"])
    return model.eval()


@torch.no_grad()
def evaluate(model: FiLMPolicy, samples: Samples, rows: np.ndarray) -> dict[str, Any]:
    """Validation loss, accuracy, and accuracy per sample kind over ``rows``."""
    model.eval()
    loss, correct = 0.0, np.zeros(len(rows), bool)
    for lo in range(0, len(rows), 1024):
        r = rows[lo : lo + 1024]
        logits = model(torch.as_tensor(samples.observations[r]), torch.as_tensor(samples.tokens[r]))
        y = torch.as_tensor(samples.targets[r])
        loss += float(F.cross_entropy(logits, y, reduction="sum"))
        correct[lo : lo + len(r)] = (logits.argmax(1) == y).numpy()
    model.train()
    per_kind = {
        k: float(correct[samples.kind[rows] == i].mean())
        for i, k in enumerate(samples.kinds)
        if (samples.kind[rows] == i).any()
    }
    n = max(1, len(rows))
    return {"val_loss": loss / n, "val_accuracy": float(correct.mean()), "per_kind": per_kind}


def fit_epoch(
    model: FiLMPolicy,
    opt: torch.optim.Optimizer,
    sched: torch.optim.lr_scheduler.LRScheduler,
    samples: Samples,
    order: np.ndarray,
    cfg: BCConfig,
    desc: str,
) -> float:
    """One pass of clipped Adam steps of cross-entropy over the rows ``order``, in mini-batches
    of ``cfg.batch_size``; returns the last batch's loss."""
    steps = max(1, len(order) // cfg.batch_size)
    bar = tqdm(range(steps), desc=desc, disable=not cfg.progress, leave=False)
    loss = torch.zeros(())
    for step in bar:
        r = np.sort(order[step * cfg.batch_size : (step + 1) * cfg.batch_size])
        logits = model(torch.as_tensor(samples.observations[r]), torch.as_tensor(samples.tokens[r]))
        loss = F.cross_entropy(logits, torch.as_tensor(samples.targets[r]))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        sched.step()
        if step % 20 == 0:
            bar.set_postfix(loss=f"{loss.item():.4f}")
    return float(loss.item())


def train(cfg: BCConfig, resume: bool = False, stop_after: int | None = None) -> Path:
    """Train ``cfg``; returns ``<run_dir>/last.pt``. ``resume`` continues that checkpoint;
    ``stop_after`` ends this run after so many epochs (the schedule still spans ``cfg.epochs``)."""
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    torch.use_deterministic_algorithms(True)
    run_dir = cfg.run_dir
    run_dir.mkdir(parents=True, exist_ok=True)
    last = run_dir / "last.pt"

    t0 = time.perf_counter()
    samples = load_samples(cfg)
    train_rows, val_rows = split_by_trajectory(samples, cfg.val_fraction, cfg.seed)
    mcfg = model_config(cfg, samples)
    model = FiLMPolicy(mcfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = max(1, len(train_rows) // cfg.batch_size)
    total = cfg.epochs * steps_per_epoch
    warmup = max(1, int(cfg.warmup_epochs * steps_per_epoch))
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(s, warmup, total))

    start, history, elapsed = 0, [], 0.0
    if resume and last.exists():
        ckpt = load_checkpoint(last)
        if ckpt["model_config"] != mcfg.to_json():
            raise BundleError(f"{last} is from another architecture than this config")
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        start, history = int(ckpt["epoch"]), list(ckpt["history"])
        elapsed = float(ckpt["train_seconds"])
    print(
        f"{cfg.name}: {len(train_rows)} train / {len(val_rows)} val samples"
        f" (loaded in {time.perf_counter() - t0:.1f} s),"
        f" {sum(p.numel() for p in model.parameters())} parameters, epochs {start}..{cfg.epochs}",
        file=sys.stderr,
    )
    end = cfg.epochs if stop_after is None else min(cfg.epochs, start + stop_after)
    for epoch in range(start, end):
        t_epoch = time.perf_counter()
        order = np.random.default_rng([cfg.seed, epoch]).permutation(train_rows)
        loss = fit_epoch(model, opt, sched, samples, order, cfg, f"epoch {epoch + 1}/{cfg.epochs}")
        elapsed += time.perf_counter() - t_epoch
        val = evaluate(model, samples, val_rows)
        record = {"epoch": epoch + 1, "train_loss": loss, "seconds": elapsed, **val}
        history.append(record)
        kinds = " ".join(f"{k} {v:.4f}" for k, v in val["per_kind"].items())
        print(
            f"epoch {epoch + 1}: train {record['train_loss']:.4f} val {val['val_loss']:.4f}"
            f" accuracy {val['val_accuracy']:.4f} ({kinds}) ({elapsed:.0f} s)",
            file=sys.stderr,
        )
        save_checkpoint(
            last,
            {
                "kind": cfg.kind,
                "model_config": mcfg.to_json(),
                "vocabulary": samples.vocabulary,
                "config": cfg.to_json(),
                "data": samples.info,
                "epoch": epoch + 1,
                "model": model.state_dict(),
                "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict(),
                "history": history,
                "train_seconds": elapsed,
            },
        )
    return last
