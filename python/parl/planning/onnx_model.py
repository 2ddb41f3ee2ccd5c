"""A bundle's graphs in onnxruntime (Python), for the reference planner and for checks.

Opening validates every graph's input and output names, dtypes and non-batch dimensions against
the manifest, as the Rust core does.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import onnxruntime as ort

from parl.errors import BundleError, InputError

if TYPE_CHECKING:
    from parl.bundle import Bundle

_DTYPES = {"tensor(float)": "float32", "tensor(int64)": "int64", "tensor(bool)": "bool"}


class OnnxModel:
    """Encoder, feasibility and transition sessions of one bundle (and the all-actions
    feasibility graph where the bundle has one)."""

    def __init__(self, bundle: Bundle, threads: int = 1) -> None:
        self.bundle = bundle
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self.sessions: dict[str, ort.InferenceSession] = {}
        names = ("encoder", "feasibility", "transition")
        for name in names + (("feasibility_all",) if bundle.has_all_actions else ()):
            path = bundle.graph_path(name)
            try:
                self.sessions[name] = ort.InferenceSession(
                    str(path), options, providers=["CPUExecutionProvider"]
                )
            except Exception as exc:  # onnxruntime raises several unrelated classes
                raise BundleError(f"cannot load {path}: {exc}") from exc
        self._check()

    def _check(self) -> None:
        b = self.bundle
        k = b.schema.max_tokens
        mask = [("object_mask", "bool", [b.num_objects])] if b.num_objects else []
        lat = ("latent", "float32", list(b.latent_shape))
        signatures = {
            "encoder": (
                [("observation", "float32", list(b.observation_shape)), *mask],
                [("latent", "float32", list(b.latent_shape))],
            ),
            "feasibility": (
                [lat, *mask, ("action", "int64", [k])],
                [("feasibility", "float32", [])],
            ),
            "transition": (
                [lat, *mask, ("action", "int64", [k])],
                [("next_latent", "float32", list(b.latent_shape))],
            ),
            "feasibility_all": (
                [lat, *mask],
                [("feasibility", "float32", [len(b.schema.actions)])],
            ),
        }
        for name, (inputs, outputs) in signatures.items():
            if name not in self.sessions:
                continue
            session = self.sessions[name]
            file = b.manifest["graphs"][name]["file"]
            actual = {i.name: i for i in session.get_inputs()}
            if set(actual) != {n for n, _, _ in inputs}:
                raise BundleError(
                    f"{file}: the graph takes inputs {sorted(actual)} but the manifest says"
                    f" {[n for n, _, _ in inputs]}"
                )
            outs = {o.name: o for o in session.get_outputs()}
            for io_name, dtype, shape in inputs + outputs:
                arg = actual.get(io_name) or outs.get(io_name)
                if arg is None:
                    raise BundleError(f"{file}: the graph has no output {io_name!r}")
                got = _DTYPES.get(arg.type, arg.type)
                if got != dtype:
                    raise BundleError(f"{file}: {io_name!r} is {got}, expected {dtype}")
                inner = list(arg.shape[1:])
                if not shape and inner == [1]:
                    inner = []
                fits = len(inner) == len(shape) and all(
                    not isinstance(d, int) or d < 0 or d == s
                    for d, s in zip(inner, shape, strict=True)
                )
                if not fits:
                    raise BundleError(
                        f"{file}: {io_name!r} has shape {arg.shape} but the manifest implies"
                        f" [batch, {', '.join(map(str, shape))}]"
                    )

    def _mask_feed(self, masks: np.ndarray | None, n: int) -> dict[str, np.ndarray]:
        if not self.bundle.num_objects:
            return {}
        if masks is None or masks.shape != (n, self.bundle.num_objects):
            raise InputError(
                f"an object model needs masks of shape ({n}, {self.bundle.num_objects})"
            )
        return {"object_mask": np.ascontiguousarray(masks, dtype=bool)}

    def encode(self, observations: np.ndarray, masks: np.ndarray | None = None) -> np.ndarray:
        """``[n, *observation_shape]`` -> ``[n, *latent_shape]``."""
        feed = {"observation": np.ascontiguousarray(observations, dtype=np.float32)}
        feed.update(self._mask_feed(masks, len(observations)))
        return self.sessions["encoder"].run(["latent"], feed)[0]

    def feasibility(
        self, latents: np.ndarray, actions: np.ndarray, masks: np.ndarray | None = None
    ) -> np.ndarray:
        """``n`` pairs -> ``[n]`` probabilities."""
        feed = {"latent": latents, "action": actions, **self._mask_feed(masks, len(latents))}
        return self.sessions["feasibility"].run(["feasibility"], feed)[0].reshape(len(latents))

    def feasibility_all(self, latents: np.ndarray, masks: np.ndarray | None = None) -> np.ndarray:
        """``[n, *latent_shape]`` -> ``[n, num_actions]`` probabilities of every action (the
        all-actions graph; the per-pair graph on every pair where the bundle has none)."""
        latents = np.ascontiguousarray(latents, dtype=np.float32)
        if "feasibility_all" in self.sessions:
            feed = {"latent": latents, **self._mask_feed(masks, len(latents))}
            return self.sessions["feasibility_all"].run(["feasibility"], feed)[0]
        table = np.asarray(self.bundle.schema.token_table, np.int64)
        n, a = len(latents), len(table)
        m = None if masks is None else np.repeat(masks, a, axis=0)
        pairs = np.repeat(latents, a, axis=0)
        return self.feasibility(pairs, np.tile(table, (n, 1)), m).reshape(n, a)

    def transition(
        self, latents: np.ndarray, actions: np.ndarray, masks: np.ndarray | None = None
    ) -> np.ndarray:
        """``n`` pairs -> ``[n, *latent_shape]`` next latents."""
        feed = {"latent": latents, "action": actions, **self._mask_feed(masks, len(latents))}
        return self.sessions["transition"].run(["next_latent"], feed)[0]
