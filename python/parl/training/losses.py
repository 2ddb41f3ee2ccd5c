"""Loss and schedule pieces every trainer shares: focal loss, warm-up + cosine, F1."""

from __future__ import annotations

import math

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
