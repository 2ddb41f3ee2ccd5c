"""A trained model on disk: ``manifest.json`` plus the encoder, feasibility and transition graphs.

Format ``parl-bundle/2`` adds a fourth graph, ``feasibility_all``: the feasibility of every action
of the schema for each latent in one call, the action side computed at export (the planner
scores all actions of a beam node at once); ``parl-bundle/1`` bundles, without it, still load.
The manifest holds the domain, the action schema, the observation and latent shapes, the graphs'
input and output names, the training config, data hashes, the export's parity figures, and
(optional) ``search``, the search settings chosen on validation tasks, ``supervision``, the
training signals the model saw (DESIGN.md, "Supervision"), and ``input_range``, the values the
model accepts as observations and latents. :func:`load_bundle` reads the manifest through the
Rust core's one loader (every path contained in the bundle directory, size caps, field types)
and fails with a message naming the field; the graphs' signatures are checked against it when
they are opened.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from parl.actions import ActionSchema
from parl.errors import BundleError

FORMAT = "parl-bundle/2"
#: Formats this version reads (1: without the all-actions feasibility graph).
FORMATS = ("parl-bundle/1", FORMAT)
GRAPHS = ("encoder", "feasibility", "transition")
#: Graphs a bundle may have besides :data:`GRAPHS` (format 2).
OPTIONAL_GRAPHS = ("feasibility_all",)

#: How far the latent range an export declares reaches beyond the latents it saw: the observed
#: ``[lo, hi]`` (0 included) scaled by this factor about 0, plus :data:`LATENT_RANGE_MARGIN`.
LATENT_RANGE_SCALE = 4.0
LATENT_RANGE_MARGIN = 1.0


def graph_io(num_objects: int | None) -> dict[str, dict[str, list[str]]]:
    """The input and output names each graph must have (the contract of DESIGN.md)."""
    mask = ["object_mask"] if num_objects else []
    return {
        "encoder": {"inputs": ["observation", *mask], "outputs": ["latent"]},
        "feasibility": {"inputs": ["latent", *mask, "action"], "outputs": ["feasibility"]},
        "transition": {"inputs": ["latent", *mask, "action"], "outputs": ["next_latent"]},
        "feasibility_all": {"inputs": ["latent", *mask], "outputs": ["feasibility"]},
    }


@dataclass(frozen=True)
class Bundle:
    """A validated bundle directory."""

    path: Path
    domain: str
    schema: ActionSchema
    observation_shape: tuple[int, ...]
    latent_shape: tuple[int, ...]
    num_objects: int | None
    manifest: dict[str, Any] = field(repr=False)

    def graph_path(self, name: str) -> Path:
        return self.path / self.manifest["graphs"][name]["file"]

    @property
    def has_all_actions(self) -> bool:
        """Whether the bundle has the all-actions feasibility graph (format 2)."""
        return "feasibility_all" in self.manifest["graphs"]


def write_manifest(
    directory: str | Path,
    *,
    domain: str,
    schema: ActionSchema,
    observation_shape: tuple[int, ...],
    latent_shape: tuple[int, ...],
    num_objects: int | None = None,
    training: dict[str, Any] | None = None,
    data: dict[str, Any] | None = None,
    parity: dict[str, Any] | None = None,
    search: dict[str, Any] | None = None,
    supervision: dict[str, Any] | None = None,
    input_range: dict[str, Any] | None = None,
    all_actions: bool = True,
) -> Path:
    """Write ``manifest.json`` atomically beside the ``.onnx`` files (format 2 with the
    all-actions feasibility graph, format 1 without). ``input_range`` (``{"observation": [lo,
    hi], "latent": [lo, hi]}``, either optional) bounds the inputs the planner accepts (see
    :func:`latent_range`)."""
    directory = Path(directory)
    io = graph_io(num_objects)
    graphs = GRAPHS + (OPTIONAL_GRAPHS if all_actions else ())
    manifest = {
        "format": FORMAT if all_actions else FORMATS[0],
        "domain": domain,
        "schema": schema.to_json(),
        "max_tokens": schema.max_tokens,
        "observation_shape": list(observation_shape),
        "latent_shape": list(latent_shape),
        "num_objects": num_objects,
        "graphs": {g: {"file": f"{g}.onnx", **io[g]} for g in graphs},
        "training": training or {},
        "data": data or {},
        "parity": parity or {},
    }
    if search is not None:
        manifest["search"] = search
    if supervision is not None:
        manifest["supervision"] = supervision
    if input_range is not None:
        manifest["input_range"] = {k: [float(v[0]), float(v[1])] for k, v in input_range.items()}
    return write_json(directory / "manifest.json", manifest)


def latent_range(latents: Any) -> list[float]:
    """The latent range an export declares from the latents it computed: their ``[lo, hi]``
    with 0 included, scaled by :data:`LATENT_RANGE_SCALE` about 0 and widened by
    :data:`LATENT_RANGE_MARGIN`, so that latents the model rolls from real states stay inside."""
    import numpy as np

    values = np.asarray(latents, dtype=np.float64)
    if not np.isfinite(values).all():
        raise BundleError("the encoder gave non-finite latents on the export's held-out samples")
    lo, hi = min(float(values.min()), 0.0), max(float(values.max()), 0.0)
    return [
        LATENT_RANGE_SCALE * lo - LATENT_RANGE_MARGIN,
        LATENT_RANGE_SCALE * hi + LATENT_RANGE_MARGIN,
    ]


def update_manifest(directory: str | Path, **entries: Any) -> Path:
    """Set top-level manifest fields (``search``, ``supervision``) of a bundle (a directory or a
    shipped model's name), atomically."""
    bundle = load_bundle(directory)
    return write_json(bundle.path / "manifest.json", {**bundle.manifest, **entries})


def write_json(path: Path, data: dict[str, Any], indent: int | None = 2) -> Path:
    """Write ``data`` to ``path`` as JSON atomically (a temporary file, then a rename); indented
    unless ``indent`` is None (compact, for files of many records). The file is readable by all,
    as a file written the usual way (a temporary file alone would be private to its owner)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".json")
    umask = os.umask(0)
    os.umask(umask)
    os.fchmod(fd, 0o666 & ~umask)
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=indent, separators=None if indent else (",", ":"))
        f.write("\n")
    os.replace(tmp, path)
    return path


def load_bundle(directory: str | Path) -> Bundle:
    """Read and validate a bundle's manifest and check that its graph files exist, inside the
    bundle directory; ``directory`` may be a shipped model's name. The manifest is read by the
    Rust core's loader (``parl._core.read_manifest``: containment, size caps, field types, each
    error naming its field). The graphs' signatures are checked when they are opened
    (:class:`parl.planning.onnx_model.OnnxModel`, the Rust planner)."""
    from parl import _core
    from parl.models.shipped import resolve_bundle

    directory = resolve_bundle(directory)
    manifest = json.loads(_core.read_manifest(str(directory)))
    path = directory / "manifest.json"
    try:
        schema = ActionSchema.from_json(manifest["schema"])
    except (ValueError, TypeError, KeyError, AttributeError) as exc:  # SchemaError included
        raise BundleError(f"{path}: field 'schema': {exc}") from None
    num_objects = manifest.get("num_objects")
    return Bundle(
        path=directory,
        domain=manifest["domain"],
        schema=schema,
        observation_shape=tuple(manifest["observation_shape"]),
        latent_shape=tuple(manifest["latent_shape"]),
        num_objects=num_objects,
        manifest=manifest,
    )
