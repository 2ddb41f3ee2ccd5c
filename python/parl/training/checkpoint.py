"""Checkpoints (the grid model's, and by ``architecture`` the object model's): what they hold,
and reading them back with clear errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from parl.actions import ActionSchema
from parl.errors import BundleError
from parl.models.grid import GridModel, GridModelConfig

FORMAT = "parl-checkpoint/1"
ARCHITECTURE = "grid"
#: What each architecture name means, for error messages.
ARCHITECTURES = {
    "grid": "the BabyAI grid model",
    "objects": "the kitchen object model",
    "selector": "the kitchen's learned selector",
}

#: Training options earlier versions had, with the value that switched them off: a run recorded
#: with one on cannot be resumed identically (its weights still load and export).
RETIRED_TRAINING_OPTIONS: dict[str, object] = {"rollout_noise": 0.0, "target_grad": False}


class CheckpointError(BundleError):
    """A training checkpoint that is missing, foreign, or from another architecture."""


def save_checkpoint(path: Path, state: dict[str, Any], architecture: str = ARCHITECTURE) -> None:
    """Write ``state`` atomically (temporary file, then rename)."""
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save({"format": FORMAT, "architecture": architecture, **state}, tmp)
    tmp.replace(path)


def load_checkpoint(path: str | Path, architecture: str | None = ARCHITECTURE) -> dict[str, Any]:
    """Read a checkpoint of ``architecture`` (``None``: of any known one) written by ``parl
    train``; raises :class:`CheckpointError`."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds for foreign files
        raise CheckpointError(f"{path} is not a readable torch checkpoint: {exc}") from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        found = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(
            f"{path} is not a parl checkpoint: expected {FORMAT!r}, found {found!r}"
        )
    found = ckpt.get("architecture")
    if architecture is None and found in ARCHITECTURES:
        return ckpt
    if found != architecture:
        expected = (
            " or ".join(f"{a!r} ({what})" for a, what in ARCHITECTURES.items())
            if architecture is None
            else f"{architecture!r} ({ARCHITECTURES.get(architecture, 'a parl model')})"
        )
        raise CheckpointError(f"{path} holds a {found!r} model; expected architecture {expected}")
    return ckpt


def checkpoint_architecture(path: str | Path) -> str:
    """The architecture a checkpoint holds (``grid`` or ``objects``)."""
    return str(load_checkpoint(path, None)["architecture"])


def model_from_checkpoint(
    ckpt: dict[str, Any], where: str = "checkpoint"
) -> tuple[GridModel, ActionSchema]:
    """The model and its schema; a state dict that does not fit the config is an error."""
    if "model_config" not in ckpt:
        raise CheckpointError(f"{where}: no model config")
    cfg = read_model_config(ckpt["model_config"], where)
    try:
        schema = ActionSchema.from_json(ckpt["schema"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{where}: bad schema: {exc}") from exc
    model = GridModel(cfg)
    check_state_dict(model, ckpt.get("model", {}), where)
    model.load_state_dict(ckpt["model"])
    if cfg.vocab_size != len(schema.vocabulary):
        raise CheckpointError(
            f"{where}: model has {cfg.vocab_size} words, its schema {len(schema.vocabulary)}"
        )
    return model, schema


def read_model_config(recorded: Any, where: str) -> GridModelConfig:
    """A checkpoint's model config (:meth:`GridModelConfig.from_json`); raises
    :class:`CheckpointError` naming a retired option it used, or what else is wrong."""
    if not isinstance(recorded, dict):
        raise CheckpointError(f"{where}: bad model config: {recorded!r}")
    try:
        return GridModelConfig.from_json(recorded)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{where}: bad model config: {exc}") from exc


def check_training_options(ckpt: dict[str, Any], where: str) -> None:
    """Raise :class:`CheckpointError` if the run was trained with a retired training option on
    (resuming it would silently train another way)."""
    recorded = ckpt.get("config") or {}
    used = [
        f"{k} = {recorded[k]!r}"
        for k, off in RETIRED_TRAINING_OPTIONS.items()
        if recorded.get(k, off) != off
    ]
    if used:
        raise CheckpointError(
            f"{where} was trained with {', '.join(used)}: retired option(s) this version cannot"
            " train with, so the run cannot be resumed (its weights still load and export)"
        )


def check_state_dict(model: torch.nn.Module, state: dict[str, Any], where: str) -> None:
    """Raise :class:`CheckpointError` naming expected vs found tensors when they differ."""
    expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    found = {k: tuple(getattr(v, "shape", ())) for k, v in state.items()}
    if expected == found:
        return
    missing = [k for k in expected if k not in found]
    extra = [k for k in found if k not in expected]
    shapes = [
        f"{k}: expected {list(expected[k])}, found {list(found[k])}"
        for k in expected
        if k in found and expected[k] != found[k]
    ]
    parts = []
    if missing:
        parts.append(f"missing {len(missing)} tensors (e.g. {', '.join(missing[:3])})")
    if extra:
        parts.append(f"unexpected {len(extra)} tensors (e.g. {', '.join(extra[:3])})")
    if shapes:
        parts.append("shape mismatch: " + "; ".join(shapes[:3]))
    raise CheckpointError(
        f"{where} is from another architecture than {model.__class__.__name__}"
        f" {getattr(model, 'cfg', '')}: " + "; ".join(parts)
    )
