"""Export a trained policy to a policy bundle: ``policy.onnx`` plus ``policy.json``.

The graph maps ``observation`` float32 ``[batch, H, W, C]`` and ``tokens`` int64
``[batch, K]`` to ``logits`` float32 ``[batch, num_actions]``; the export is checked against
torch on held-out samples (or random ones) and refused above :data:`PARITY_TOLERANCE`. The
manifest records what the policy reads and emits, its training, its supervision and the parity.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from parl.bundle import write_json
from parl.errors import BundleError
from parl.policies.bc import load_checkpoint, policy_from_checkpoint

FORMAT = "parl-policy/1"
MANIFEST = "policy.json"
GRAPH = "policy.onnx"
#: Largest ONNX-torch difference of the logits, relative to their largest magnitude (at least 1):
#: a fitted policy's logits on random inputs reach hundreds, where float32 rounding alone gives
#: absolute differences above 1e-4.
PARITY_TOLERANCE = 1e-4

#: Supervision of each sample kind (DESIGN.md, "Supervision"): all from the demonstrations; stop
#: labels (``stop_actions``) add (b), the rules queried for infeasible actions.
SUPERVISION = {"low-level": ["a"], "end-to-end": ["a"], "high-level": ["a"]}


def check_parity(got: np.ndarray, want: np.ndarray, graph: Path, what: str) -> tuple[float, float]:
    """The largest ONNX-torch difference of ``got`` and ``want`` (logits) and their largest
    magnitude (at least 1); above :data:`PARITY_TOLERANCE` of that magnitude the exported
    ``graph`` is deleted and a :class:`BundleError` names the ``what`` that differs."""
    parity = float(np.abs(got - want).max())
    scale = max(1.0, float(np.abs(want).max()))
    if parity > PARITY_TOLERANCE * scale:
        graph.unlink()
        raise BundleError(
            f"the exported {what} differs from torch by {parity:.2e} on logits up to {scale:.3g}"
            f" (tolerance {PARITY_TOLERANCE:g} of that)"
        )
    return parity, scale


def _queries_simulator(config: dict[str, Any]) -> bool:
    """Whether a policy's training used (b) labels: stop samples."""
    return bool(config.get("stop_actions"))


def _inputs(cfg: dict[str, Any], n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    h, w = cfg["grid"]
    obs = np.stack([rng.integers(0, s, (n, h, w)) for s in cfg["channel_sizes"]], -1)
    if cfg.get("head") == "agent":  # one agent cell per grid, as every observation has
        kind = obs[..., 0]
        kind[kind == cfg["agent_type"]] = 1
        kind[np.arange(n), rng.integers(0, h, n), rng.integers(0, w, n)] = cfg["agent_type"]
    tokens = rng.integers(0, cfg["vocab_size"], (n, cfg["max_tokens"]))
    return obs.astype(np.float32), tokens.astype(np.int64)


def export_policy(
    checkpoint: str | Path, out_dir: str | Path, extra: dict[str, Any] | None = None
) -> Path:
    """Write the policy bundle of ``checkpoint`` to ``out_dir``; returns the manifest's path."""
    import onnxruntime as ort

    ckpt = load_checkpoint(checkpoint)
    model = policy_from_checkpoint(ckpt)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = ckpt["model_config"]
    obs, tokens = _inputs(cfg, 64, 0)
    tmp = out / f".{GRAPH}.tmp"
    with torch.no_grad():
        torch.onnx.export(
            model,
            (torch.as_tensor(obs[:2]), torch.as_tensor(tokens[:2])),
            str(tmp),
            input_names=["observation", "tokens"],
            output_names=["logits"],
            dynamic_axes={
                "observation": {0: "batch"},
                "tokens": {0: "batch"},
                "logits": {0: "batch"},
            },
            opset_version=17,
            dynamo=False,
        )
        want = model(torch.as_tensor(obs), torch.as_tensor(tokens)).numpy()
    session = ort.InferenceSession(str(tmp), providers=["CPUExecutionProvider"])
    got = session.run(["logits"], {"observation": obs, "tokens": tokens})[0]
    parity, scale = check_parity(got, want, tmp, "policy")
    os.replace(tmp, out / GRAPH)
    from parl.policies.samples import PRIMITIVE_ACTIONS

    manifest = {
        "format": FORMAT,
        "kind": ckpt["kind"],
        "graph": GRAPH,
        "model_config": cfg,
        "vocabulary": ckpt["vocabulary"],
        "observation_shape": [*cfg["grid"], len(cfg["channel_sizes"])],
        "max_tokens": cfg["max_tokens"],
        "actions": list(PRIMITIVE_ACTIONS) if ckpt["kind"] != "high-level" else None,
        "supervision": SUPERVISION[ckpt["kind"]]
        + (["b"] if _queries_simulator(ckpt["config"]) else []),
        "training": training_summary(ckpt),
        "parity_max_abs": parity,
        "parity_logit_scale": scale,
        **(extra or {}),
    }
    return write_json(out / MANIFEST, manifest, indent=1)


def training_summary(ckpt: dict[str, Any]) -> dict[str, Any]:
    """What a policy manifest records of its training run (config, data, epochs, seconds,
    history)."""
    return {
        "config": ckpt["config"],
        "data": ckpt["data"],
        "epochs": ckpt["epoch"],
        "seconds": round(float(ckpt["train_seconds"]), 1),
        "history": ckpt["history"],
    }
