"""A trained model on disk: ``manifest.json`` plus the encoder, feasibility and transition graphs.

Format ``parl-bundle/2`` adds a fourth graph, ``feasibility_all``: the feasibility of every action
of the schema for each latent in one call, the action side computed at export (the planner
scores all actions of a beam node at once); ``parl-bundle/1`` bundles, without it, still load.
The manifest holds the domain, the action schema, the observation and
latent shapes, the graphs' input and output names, the training config, data hashes, the
export's parity figures, and (optional) ``search``, the search settings chosen on validation
tasks, and ``supervision``, the training signals the model saw (DESIGN.md, "Supervision").
:func:`load_bundle` validates the manifest and fails with a message naming the problem; the
graphs' signatures are checked against it when they are opened.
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
    return _write_json(directory / "manifest.json", manifest)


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
    return _write_json(bundle.path / "manifest.json", {**bundle.manifest, **entries})


def _write_json(path: Path, data: dict[str, Any]) -> Path:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".json")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)
    return path


def _require(manifest: dict[str, Any], key: str, path: Path) -> Any:
    if key not in manifest:
        raise BundleError(f"{path} has no {key!r} field; is it a parl bundle manifest?")
    return manifest[key]


def load_bundle(directory: str | Path) -> Bundle:
    """Read and validate a bundle's manifest and check that its graph files exist; ``directory``
    may be a shipped model's name. The graphs' signatures are checked when they are opened
    (:class:`parl.planning.onnx_model.OnnxModel`, the Rust planner)."""
    from parl.models.shipped import resolve_bundle

    directory = resolve_bundle(directory)
    if not directory.is_dir():
        raise BundleError(f"no bundle directory at {directory}")
    path = directory / "manifest.json"
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise BundleError(f"the bundle {directory} has no manifest.json") from exc
    except json.JSONDecodeError as exc:
        raise BundleError(f"{path} is not valid JSON: {exc}") from exc
    fmt = _require(manifest, "format", path)
    if fmt not in FORMATS:
        raise BundleError(f"bundle format {fmt!r}; this version of parl reads {list(FORMATS)}")
    schema = ActionSchema.from_json(_require(manifest, "schema", path))
    num_objects = manifest.get("num_objects")
    expected = graph_io(num_objects)
    graphs = _require(manifest, "graphs", path)
    optional = OPTIONAL_GRAPHS if fmt == FORMAT else ()
    unknown = sorted(set(graphs) - set(GRAPHS) - set(optional)) if isinstance(graphs, dict) else []
    if unknown:
        raise BundleError(f"{path} names graphs a {fmt} bundle has not: {unknown}")
    for g in GRAPHS + tuple(g for g in optional if g in graphs):
        entry = graphs.get(g)
        if entry is None:
            raise BundleError(f"{path} names no {g} graph")
        for key in ("inputs", "outputs"):
            if entry.get(key) != expected[g][key]:
                raise BundleError(
                    f"the manifest lists {g} {key} {entry.get(key)}; a bundle of this kind has"
                    f" {expected[g][key]}"
                )
        if not (directory / entry["file"]).is_file():
            raise BundleError(
                f"the bundle has no {directory / entry['file']} (named in its manifest)"
            )
    for key in ("search", "supervision"):
        if not isinstance(manifest.get(key, {}), dict):
            raise BundleError(f"{path}: field {key!r} must be a JSON object")
    bundle = Bundle(
        path=directory,
        domain=_require(manifest, "domain", path),
        schema=schema,
        observation_shape=tuple(_require(manifest, "observation_shape", path)),
        latent_shape=tuple(_require(manifest, "latent_shape", path)),
        num_objects=num_objects,
        manifest=manifest,
    )
    return bundle
