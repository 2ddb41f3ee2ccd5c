"""Loss and schedule pieces every trainer shares: focal loss, the batch loss, warm-up + cosine,
F1, batches as tensors."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F


def focal_loss(logits: torch.Tensor, target: torch.Tensor, gamma: float) -> torch.Tensor:
    """Element-wise focal loss (binary cross-entropy when ``gamma == 0``)."""
    bce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    if gamma == 0:
        return bce
    p = torch.sigmoid(logits)
    pt = p * target + (1 - p) * (1 - target)
    return (1 - pt).pow(gamma) * bce


def lr_factor(step: int, warmup: int, total: int, min_ratio: float) -> float:
    """Linear warm-up over ``warmup`` steps, then cosine decay to ``min_ratio`` at ``total``."""
    if step < warmup:
        return (step + 1) / warmup
    progress = min(1.0, (step - warmup) / max(1, total - warmup))
    return min_ratio + (1 - min_ratio) * 0.5 * (1 + math.cos(math.pi * progress))


def f1(tp: float, fp: float, fn: float) -> float:
    """F1 from counts (0 when there is nothing to find and nothing was found)."""
    return 2 * tp / max(1.0, 2 * tp + fp + fn)


def combine(out: dict[str, torch.Tensor], cfg: Any) -> torch.Tensor:
    """The training loss of one batch from a rollout's sums and counts (each term a mean over its
    valid entries); the dense and reach terms count where the rollout computed them."""
    loss = cfg.latent_weight * out["latent_sum"] / out["latent_count"].clamp(min=1)
    loss = loss + out["feas_sum"] / out["feas_count"].clamp(min=1)
    if "dense_sum" in out:
        loss = loss + cfg.dense_weight * out["dense_sum"] / out["dense_count"].clamp(min=1)
    if "reach_sum" in out:
        loss = loss + cfg.reach_weight * out["reach_sum"] / out["reach_count"].clamp(min=1)
    return loss


def to_tensors(batch: Any, device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
    """A batch dataclass of numpy arrays as a dict of tensors on ``device`` (what the rollouts
    take)."""
    return {k: torch.as_tensor(np.ascontiguousarray(v)).to(device) for k, v in vars(batch).items()}
