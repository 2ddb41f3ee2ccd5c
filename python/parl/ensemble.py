"""An ensemble of bundles as one bundle: ``parl ensemble MEMBER... --out DIR``.

Models of one recipe trained from different seeds make different mistakes on what training
never showed (the red key's held-out combination: HISTORY rounds 21-26); averaging their
feasibilities keeps what they agree on. The ensemble is an ordinary bundle, so the planner, the
closed loop and the evaluation use it unchanged:

- its latent is the members' latents side by side on the last axis (``[13, 13, 32]`` each gives
  ``[13, 13, 32 K]``); the members must agree on every other axis;
- ``encoder`` runs every member's encoder on the observation and concatenates;
- ``transition`` splits the latent, rolls each member's part with its own transition and
  concatenates again, so the members never see each other's latents;
- ``feasibility`` and ``feasibility_all`` split the latent and take the mean of the members'
  probabilities (their least, tried on the red key, planned worse: HISTORY round 27).

The graphs are composed from the members' ONNX graphs (no checkpoint needed), then checked
against the members run one by one on held-out scenes; the manifest records each member's
training, data and parity, the combination, and the members' common supervision.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import onnx
from onnx import compose, helper

from parl.bundle import Bundle, graph_io, load_bundle, write_manifest
from parl.errors import BundleError, InputError

#: The largest |ensemble - members combined| the export accepts.
TOLERANCE = 1e-5


def _prefix(i: int) -> str:
    return f"m{i}/"


def _members(paths: Sequence[str | Path]) -> list[Bundle]:
    """The member bundles, checked to be combinable (one domain, schema, observation shape,
    supervision, format, and every latent axis but the last)."""
    if len(paths) < 2:
        raise InputError(f"an ensemble needs at least 2 member bundles, got {len(paths)}")
    members = [load_bundle(p) for p in paths]
    first = members[0]
    if first.num_objects:
        raise InputError(
            f"{first.path}: ensembles are built for grid bundles; object bundles (with an object"
            " mask) are not supported"
        )
    for b in members[1:]:
        what = None
        if b.domain != first.domain:
            what = f"domain {b.domain!r}, expected {first.domain!r}"
        elif b.schema.to_json() != first.schema.to_json():
            what = "a different action schema"
        elif b.observation_shape != first.observation_shape:
            what = f"observation shape {list(b.observation_shape)}"
        elif b.latent_shape[:-1] != first.latent_shape[:-1]:
            axes = ", ".join(map(str, first.latent_shape[:-1]))
            what = f"latent shape {list(b.latent_shape)}, expected [{axes}, *]"
        elif b.manifest.get("supervision") != first.manifest.get("supervision"):
            what = "a different supervision"
        elif b.has_all_actions != first.has_all_actions:
            what = "a different bundle format"
        if what:
            raise InputError(f"{b.path}: cannot join {first.path} in an ensemble: it has {what}")
    return members


def _compose(members: list[Bundle], graph: str) -> onnx.ModelProto:
    """One graph of the ensemble from the members' graphs of that name (each read once), at the
    highest opset and IR version among them."""
    io = graph_io(None)[graph]
    concatenated = graph in ("encoder", "transition")  # latents out; the others, probabilities
    sizes = [b.latent_shape[-1] for b in members]
    loaded = [onnx.load(str(b.graph_path(graph))) for b in members]
    opset = max(o.version for m in loaded for o in m.opset_import if o.domain in ("", "ai.onnx"))
    first = loaded[0]
    shared_inputs = {i.name: i for i in first.graph.input}
    nodes: list[onnx.NodeProto] = []
    initializers: list[onnx.TensorProto] = []
    value_info: list[onnx.ValueInfoProto] = []
    outputs: list[str] = []
    if "latent" in shared_inputs:  # the members' parts of the ensemble's latent
        split = helper.make_tensor("split_sizes", onnx.TensorProto.INT64, [len(sizes)], sizes)
        initializers.append(split)
        nodes.append(
            helper.make_node(
                "Split",
                ["latent", "split_sizes"],
                [f"{_prefix(i)}latent" for i in range(len(members))],
                axis=-1,
            )
        )
    for i, (b, member) in enumerate(zip(members, loaded, strict=True)):
        model = compose.add_prefix(member, _prefix(i))
        for inp in model.graph.input:
            name = inp.name[len(_prefix(i)) :]
            if name not in shared_inputs:
                raise BundleError(f"{b.path}: graph {graph} has an unexpected input {name!r}")
            if name != "latent":
                nodes.append(helper.make_node("Identity", [name], [inp.name]))
        nodes.extend(model.graph.node)
        initializers.extend(model.graph.initializer)
        value_info.extend(model.graph.value_info)
        outputs.append(model.graph.output[0].name)
    out = io["outputs"][0]
    out_info = onnx.ValueInfoProto()
    out_info.CopyFrom(first.graph.output[0])
    if concatenated:
        nodes.append(helper.make_node("Concat", outputs, [out], axis=-1))
        out_info.type.tensor_type.shape.dim[-1].dim_value = sum(sizes)
    else:
        nodes.append(helper.make_node("Mean", outputs, [out]))
    inputs = []
    for name in io["inputs"]:
        info = onnx.ValueInfoProto()
        info.CopyFrom(shared_inputs[name])
        if name == "latent":
            info.type.tensor_type.shape.dim[-1].dim_value = sum(sizes)
        inputs.append(info)
    g = helper.make_graph(nodes, f"ensemble_{graph}", inputs, [out_info], initializer=initializers)
    g.value_info.extend(value_info)
    model = helper.make_model(g, opset_imports=[helper.make_opsetid("", opset)])
    model.ir_version = max(m.ir_version for m in loaded)
    onnx.checker.check_model(model)
    return model


def _held_out(members: list[Bundle]) -> np.ndarray:
    """BabyAI scenes never collected, of the first member's training setting."""
    from parl.training.export import held_out_for

    if members[0].domain != "babyai":
        raise InputError(
            f"{members[0].path}: a {members[0].domain!r} bundle's ensemble needs example"
            " observations for its parity check"
        )
    return held_out_for(members[0].manifest.get("data"))


def _parity(members: list[Bundle], ensemble: Bundle, obs: np.ndarray, seed: int) -> dict[str, Any]:
    """The ensemble's graphs against the members run one by one on ``obs``."""
    from parl.planning.onnx_model import OnnxModel

    table = np.asarray(ensemble.schema.token_table, dtype=np.int64)
    actions = table[np.random.default_rng(seed).integers(0, len(table), size=len(obs))]
    parts = [OnnxModel(b) for b in members]
    whole = OnnxModel(ensemble)
    lat = [m.encode(obs) for m in parts]
    joint = np.concatenate(lat, axis=-1)
    expected = {
        "encoder": joint,
        "transition": np.concatenate(
            [m.transition(z, actions) for m, z in zip(parts, lat, strict=True)], axis=-1
        ),
        "feasibility": np.mean(
            [m.feasibility(z, actions) for m, z in zip(parts, lat, strict=True)], axis=0
        ),
    }
    got = {
        "encoder": whole.encode(obs),
        "transition": whole.transition(joint, actions),
        "feasibility": whole.feasibility(joint, actions),
    }
    if ensemble.has_all_actions:
        expected["feasibility_all"] = np.mean(
            [m.feasibility_all(z) for m, z in zip(parts, lat, strict=True)], axis=0
        )
        got["feasibility_all"] = whole.feasibility_all(joint)
    diffs = {k: float(np.abs(got[k] - expected[k]).max()) for k in expected}
    return {"max_abs_diff": diffs, "samples": len(obs), "tolerance": TOLERANCE}


def build_ensemble(
    member_paths: Sequence[str | Path],
    directory: str | Path,
    observations: np.ndarray | None = None,
    seed: int = 0,
) -> Path:
    """Write the ensemble of the bundles ``member_paths`` to ``directory`` and return it.

    The parity check runs on ``observations`` (default: held-out scenes of a BabyAI member's
    training setting) paired with actions drawn with ``seed``.

    Refused (:class:`InputError`) unless the members share domain, schema, observation shape,
    supervision, format and every latent axis but the last. The search settings are left to be
    chosen on validation tasks (``parl eval sweep``, then ``parl bundle --store-search``).
    """
    members = _members(member_paths)
    obs = _held_out(members) if observations is None else np.asarray(observations, np.float32)
    directory = Path(directory)
    if any(directory.resolve() == b.path.resolve() for b in members):
        raise InputError(f"{directory}: the ensemble would overwrite one of its members")
    directory.mkdir(parents=True, exist_ok=True)
    graphs = ["encoder", "feasibility", "transition"]
    if members[0].has_all_actions:
        graphs.append("feasibility_all")
    written = []  # every graph composed and saved before any replaces a file of the directory
    for graph in graphs:
        tmp = directory / f".{graph}.onnx.tmp"
        onnx.save(_compose(members, graph), str(tmp))
        written.append((tmp, directory / f"{graph}.onnx"))
    for tmp, path in written:
        tmp.replace(path)
    ranges = [b.manifest.get("input_range", {}) for b in members]
    input_range = {}
    for key in ("observation", "latent"):
        if all(key in r for r in ranges):
            input_range[key] = [min(r[key][0] for r in ranges), max(r[key][1] for r in ranges)]
    first = members[0]
    fields = {
        "domain": first.domain,
        "schema": first.schema,
        "observation_shape": first.observation_shape,
        "latent_shape": (*first.latent_shape[:-1], sum(b.latent_shape[-1] for b in members)),
        "num_objects": first.num_objects,
        "training": {
            "architecture": "ensemble",
            "combine": "mean",
            "members": [
                {
                    "bundle": str(given),
                    "latent_channels": b.latent_shape[-1],
                    "training": b.manifest.get("training", {}),
                    "data": b.manifest.get("data", {}),
                    "parity": b.manifest.get("parity", {}),
                }
                for given, b in zip(member_paths, members, strict=True)
            ],
        },
        "data": first.manifest.get("data", {}),
        "supervision": first.manifest.get("supervision"),
        "input_range": input_range or None,
        "all_actions": first.has_all_actions,
    }
    write_manifest(directory, **fields)  # without parity yet, so the graphs can be opened
    parity = _parity(members, load_bundle(directory), obs, seed)
    write_manifest(directory, **fields, parity=parity)
    worst = max(parity["max_abs_diff"].values())
    if not worst <= TOLERANCE:
        raise BundleError(
            f"the ensemble disagrees with its members by {worst:.3g} (> {TOLERANCE}):"
            f" {parity['max_abs_diff']}"
        )
    return directory
