"""The selector bundle: ``selector.onnx`` plus ``selector.json``, and running it without torch.

The graph maps ``observation`` float32 ``[batch, 11, 512, 6]``, ``object_mask`` bool ``[batch,
11]`` and ``action`` int64 ``[batch, K]`` (the schema's word ids) to ``logits`` float32 ``[batch,
11]``. The export is checked against torch on rendered held-out scenes and refused as a policy's
is (:func:`parl.policies.export.check_parity`). A shipped kitchen model carries its selector in
``selector/``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from parl.errors import BundleError, InputError

FORMAT = "parl-selector/1"
MANIFEST = "selector.json"
GRAPH = "selector.onnx"
INPUTS = ("observation", "object_mask", "action")


def export_selector(checkpoint: str | Path, out_dir: str | Path) -> Path:
    """Write the selector bundle of ``checkpoint`` to ``out_dir``; returns the manifest's path."""
    import onnxruntime as ort
    import torch

    from parl.actions import ActionSchema
    from parl.bundle import write_json
    from parl.policies.export import check_parity, training_summary
    from parl.policies.selector import load_selector_checkpoint, selector_from_checkpoint
    from parl.training.objects_export import held_out_scenes

    ckpt = load_selector_checkpoint(checkpoint)
    model = selector_from_checkpoint(ckpt)
    points, masks = held_out_scenes("sink")
    rng = np.random.default_rng(0)
    table = np.asarray(ActionSchema.from_json(ckpt["schema"]).token_table, np.int64)
    actions = table[rng.integers(0, len(table), len(points))]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f".{GRAPH}.tmp"
    example = (torch.as_tensor(points), torch.as_tensor(masks), torch.as_tensor(actions))
    with torch.no_grad():
        torch.onnx.export(
            model, tuple(t[:2] for t in example), str(tmp),
            input_names=list(INPUTS), output_names=["logits"],
            dynamic_axes={name: {0: "batch"} for name in (*INPUTS, "logits")},
            opset_version=17, dynamo=False,
        )  # fmt: skip
        want = model(*example).numpy()
    session = ort.InferenceSession(str(tmp), providers=["CPUExecutionProvider"])
    got = session.run(["logits"], dict(zip(INPUTS, (points, masks, actions), strict=True)))[0]
    present = masks.astype(bool)
    parity, scale = check_parity(got[present], want[present], tmp, "selector")
    os.replace(tmp, out / GRAPH)
    manifest = {
        "format": FORMAT,
        "graph": GRAPH,
        "model_config": ckpt["model_config"],
        "schema": ckpt["schema"],
        "observation_shape": list(points.shape[1:]),
        "supervision": ["a"],
        "supervision_note": (
            "targets read off the demonstrations' clouds: the object a step moved, and the"
            " location its cloud ended nearest"
        ),
        "training": training_summary(ckpt),
        "parity_max_abs": parity,
        "parity_logit_scale": scale,
    }
    return write_json(out / MANIFEST, manifest, indent=1)


@dataclass(frozen=True)
class OnnxSelector:
    """A loaded selector bundle: :meth:`select` the slot an action acts on."""

    path: Path
    manifest: dict[str, Any]
    session: Any
    schema: Any  # the ActionSchema whose word ids the graph reads

    def logits(self, points: np.ndarray, mask: np.ndarray, action: Any) -> np.ndarray:
        """Slot logits ``[11]`` of one observation for one abstract action."""
        points = np.asarray(points, np.float32)
        shape = tuple(self.manifest["observation_shape"])
        if points.shape != shape:
            raise InputError(f"the selector reads clouds of shape {shape}, got {points.shape}")
        mask = np.asarray(mask).astype(bool)
        if mask.shape != shape[:1] or not mask.any():
            raise InputError(f"the object mask must be {shape[0]} flags with one set")
        if action not in self.schema.action_index:
            raise InputError(f"{action} is not an action of the selector's schema")
        tokens = np.asarray([self.schema.tokens(action)], np.int64)
        feeds = dict(zip(INPUTS, (points[None], mask[None], tokens), strict=True))
        return self.session.run(["logits"], feeds)[0][0]

    def select(self, points: np.ndarray, mask: np.ndarray, action: Any) -> int:
        """The best-scored slot among those the action's verb can act on."""
        from parl.policies.selector import candidate_slots

        logits = self.logits(points, mask, action)
        allowed = candidate_slots(np.asarray(action.verb == "pick"), len(logits))
        return int(np.argmax(np.where(allowed, logits, -np.inf)))


def load_selector(path: str | Path) -> OnnxSelector:
    """A selector bundle directory, or a kitchen model (directory or shipped name) holding one in
    ``selector/``."""

    from parl.actions import ActionSchema
    from parl.models.shipped import resolve_bundle
    from parl.policies.runtime import single_thread_session

    root = resolve_bundle(path)
    if (root / "selector" / MANIFEST).is_file():
        root = root / "selector"
    manifest_path = root / MANIFEST
    if not manifest_path.is_file():
        raise BundleError(f"no selector bundle at {path} (expected {MANIFEST})")
    try:
        manifest = json.loads(manifest_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise BundleError(f"{manifest_path} is not readable JSON: {exc}") from exc
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise BundleError(f"{manifest_path} is not a {FORMAT} manifest")
    if manifest.get("graph") != GRAPH:
        raise BundleError(f"{manifest_path}: the graph must be {GRAPH}")
    try:
        schema = ActionSchema.from_json(manifest["schema"])
    except (KeyError, TypeError, ValueError) as exc:
        raise BundleError(f"{manifest_path}: no readable action schema ({exc})") from exc
    graph = root / GRAPH
    if graph.is_symlink() or not graph.is_file():
        raise BundleError(f"{root}: {GRAPH} is missing (or a link)")
    session = single_thread_session(graph)
    return OnnxSelector(root, manifest, session, schema)
