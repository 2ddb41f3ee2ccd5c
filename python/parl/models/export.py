"""Export torch encoder / feasibility / transition modules to a parl bundle, checking parity.

The all-actions feasibility graph (format 2) is built from the feasibility module: its own
``all_actions(latent, [object_mask,] table)`` where it has one (the grid and object models compute
the action side once),
else the per-pair module applied to every (latent, action) pair inside the graph. Each graph gets
the contract's input and output names and a dynamic batch axis. After export the ONNX graphs are
run on held-out inputs and compared with torch; the largest absolute difference of each graph
goes in the manifest, and the export fails above ``tolerance``. The manifest's ``input_range``
declares the observation range the caller gives and a latent range widened from the held-out
latents (:func:`parl.bundle.latent_range`).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from parl.actions import ActionSchema
from parl.bundle import graph_io, latent_range, load_bundle, write_manifest
from parl.errors import BundleError
from parl.supervision import declare


class AllActions(torch.nn.Module):
    """``latent [n, ...]`` (and ``object_mask [n, N]``) -> the feasibility of every action of
    ``table [A, K]``, ``[n, A]``."""

    def __init__(self, feasibility: torch.nn.Module, table: np.ndarray) -> None:
        super().__init__()
        self.feasibility = feasibility
        self.register_buffer("table", torch.as_tensor(np.asarray(table, np.int64)))

    def forward(self, latent: torch.Tensor, *mask: torch.Tensor) -> torch.Tensor:
        every = getattr(self.feasibility, "all_actions", None)
        if every is not None:
            return every(latent, *mask, self.table)
        n, a = latent.shape[0], self.table.shape[0]
        pairs = latent.repeat_interleave(a, dim=0)
        masks = [m.repeat_interleave(a, dim=0) for m in mask]
        out = self.feasibility(pairs, *masks, self.table.repeat(n, 1))
        return out.reshape(n, a)


def _export(module: torch.nn.Module, args: tuple, path: Path, inputs: list[str], output: str):
    dynamic = {name: {0: "batch"} for name in [*inputs, output]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module,
            args,
            str(path),
            input_names=inputs,
            output_names=[output],
            dynamic_axes=dynamic,
            opset_version=17,
            dynamo=False,
        )


def export_bundle(
    directory: str | Path,
    *,
    encoder: torch.nn.Module,
    feasibility: torch.nn.Module,
    transition: torch.nn.Module,
    schema: ActionSchema,
    observation_shape: tuple[int, ...],
    example_observations: np.ndarray,
    domain: str,
    num_objects: int | None = None,
    example_masks: np.ndarray | None = None,
    training: dict[str, Any] | None = None,
    data: dict[str, Any] | None = None,
    tolerance: float = 1e-4,
    seed: int = 0,
    observation_range: tuple[float, float] | None = None,
) -> Path:
    """Write ``directory`` as a bundle of the three modules and return its path.

    ``example_observations`` (at least 2, so that no dimension is frozen at 1) are the held-out
    states the parity check runs on; each is paired with random actions of the schema.
    ``observation_range`` (``(lo, hi)``, from the observation encoding) is the range every
    observation value must lie in; without it the planner only requires finite values of bounded
    magnitude.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    if len(example_observations) < 2:
        raise BundleError("export needs at least 2 example observations")
    io = graph_io(num_objects)
    for m in (encoder, feasibility, transition):
        m.eval()
    rng = np.random.default_rng(seed)
    obs = torch.as_tensor(np.asarray(example_observations, dtype=np.float32))
    masks = None if example_masks is None else torch.as_tensor(np.asarray(example_masks, bool))
    extra = () if masks is None else (masks,)
    table = np.asarray(schema.token_table, dtype=np.int64)
    actions = torch.as_tensor(table[rng.integers(0, len(table), size=len(obs))])
    with torch.no_grad():
        latents = encoder(obs, *extra)
        feas = feasibility(latents, *extra, actions)
        nxt = transition(latents, *extra, actions)
    latent_shape = tuple(latents.shape[1:])
    input_range = {"latent": latent_range(latents.numpy())}
    if observation_range is not None:
        lo, hi = (float(v) for v in observation_range)
        if not lo <= hi:
            raise BundleError(f"observation_range {observation_range} has lo > hi")
        input_range["observation"] = [lo, hi]

    _export(encoder, (obs, *extra), directory / "encoder.onnx", io["encoder"]["inputs"], "latent")
    pair_args = (latents, *extra, actions)
    _export(
        feasibility,
        pair_args,
        directory / "feasibility.onnx",
        io["feasibility"]["inputs"],
        "feasibility",
    )
    _export(
        transition,
        pair_args,
        directory / "transition.onnx",
        io["transition"]["inputs"],
        "next_latent",
    )
    every = AllActions(feasibility, table).eval()
    with torch.no_grad():
        feas_all = every(latents, *extra)
        n, a = len(latents), len(table)
        per_pair = feasibility(
            latents.repeat_interleave(a, 0),
            *(m.repeat_interleave(a, 0) for m in extra),
            torch.as_tensor(table).repeat(n, 1),
        ).reshape(n, a)
    own = hasattr(feasibility, "all_actions")  # else the graph is the per-pair module itself
    if own and not torch.allclose(feas_all, per_pair, atol=tolerance, rtol=0):
        raise BundleError(
            "the feasibility module's all_actions disagrees with its per-pair scores by"
            f" {float((feas_all - per_pair).abs().max()):.3g}"
        )
    _export(
        every,
        (latents, *extra),
        directory / "feasibility_all.onnx",
        io["feasibility_all"]["inputs"],
        "feasibility",
    )

    fields = {
        "domain": domain,
        "schema": schema,
        "observation_shape": tuple(observation_shape),
        "latent_shape": latent_shape,
        "num_objects": num_objects,
        "training": training,
        "data": data,
        "input_range": input_range,
    }
    if training and "config" in training:
        fields["supervision"] = declare(training["config"])
    write_manifest(directory, **fields)  # without parity yet, so the graphs can be opened
    from parl.planning.onnx_model import OnnxModel

    model = OnnxModel(load_bundle(directory))
    m = None if masks is None else masks.numpy()
    lat_onnx = model.encode(obs.numpy(), m)
    diffs = {
        "encoder": float(np.abs(lat_onnx - latents.numpy()).max()),
        "feasibility": float(
            np.abs(
                model.feasibility(latents.numpy(), actions.numpy(), m) - feas.numpy().reshape(-1)
            ).max()
        ),
        "transition": float(
            np.abs(model.transition(latents.numpy(), actions.numpy(), m) - nxt.numpy()).max()
        ),
        "feasibility_all": float(
            np.abs(model.feasibility_all(latents.numpy(), m) - per_pair.numpy()).max()
        ),
    }
    broken = sorted(k for k, v in diffs.items() if not np.isfinite(v))
    if broken:  # not written: JSON has no NaN, and the bundle must not look checked
        raise BundleError(
            f"ONNX and torch disagree: the {', '.join(broken)} graph gave non-finite outputs"
            f" on the held-out samples (max |onnx - torch|: {diffs})"
        )
    parity = {"max_abs_diff": diffs, "samples": len(obs), "tolerance": tolerance}
    write_manifest(directory, **fields, parity=parity)
    worst = max(diffs.values())
    if not worst <= tolerance:
        raise BundleError(f"ONNX and torch disagree by {worst:.3g} (> {tolerance}): {diffs}")
    return directory
