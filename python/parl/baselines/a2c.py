"""A2C baselines (End-to-End A2C, High-Level A2C): stable-baselines3 A2C on a FiLM backbone.

Read top to bottom: config (TOML -> :class:`A2CConfig`) -> ``n_envs`` training envs of a Table 1
column's training split (:mod:`parl.baselines.envs`) -> SB3 ``A2C`` with a ``MultiInputPolicy``
whose features extractor is :class:`FiLMExtractor` (our :class:`parl.policies.film.FiLMPolicy`
up to its head's hidden layer; SB3 puts its own linear actor and critic heads on top, sharing
the extractor) -> ``total_frames`` environment steps -> the SB3 model saved atomically to
``<run_dir>/model.zip`` (and every ``save_every`` frames on the way), with ``train.json``: the
config, frames, wall time, frames/s and the training curve.

A frame is one environment step: one primitive action (End-to-End) or one abstract action
executed by the oracle controller (High-Level; ``train.json`` also counts its low-level steps).
Everything is seeded by ``seed``: the weights, the action sampling and the task stream of each
env (SB3 seeds env ``i`` with ``seed + i``); with one thread a run is reproducible.
"""

from __future__ import annotations

import io
import json
import os
import sys
import time
from collections import deque
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from parl.errors import InputError
from parl.policies.film import FiLMConfig, FiLMPolicy
from parl.tomlconfig import load_toml_config

try:
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
except ImportError as exc:  # pragma: no cover - an install without the training extras
    raise ImportError(
        "the A2C baselines need stable-baselines3: pip install stable-baselines3"
    ) from exc

MODEL_FILE = "model.zip"
TRAIN_FILE = "train.json"

#: ``[model]`` keys an A2C config may set (the env sets the grid, channels and vocabulary).
MODEL_KEYS = ("channels", "dilations", "word_dim", "reduced", "hidden")

#: Index table sizes of the observation channels, by baseline kind.
CHANNEL_SIZES = {"end-to-end": (16, 8, 4), "high-level": FiLMConfig().channel_sizes}


@dataclass(frozen=True)
class A2CConfig:
    """Everything ``parl baselines train-a2c`` needs; every field can be set in the TOML file."""

    name: str = "a2c"  # run name; the model goes to ``out_dir``
    kind: str = "high-level"  # "end-to-end" (primitive actions) or "high-level" (abstract ones)
    setting: str = "key-door"  # Table 1 column whose training split the agent trains on
    out_dir: str = ""  # default ``runs/<name>``
    total_frames: int = 100_000  # environment steps to train for, over all envs
    n_envs: int = 16  # environments stepped side by side (one process)
    n_steps: int = 8  # steps per env per update (rollout length)
    lr: float = 7e-4  # RMSprop learning rate (SB3's A2C default)
    gamma: float = 0.99  # discount
    gae_lambda: float = 1.0  # GAE lambda (1: plain n-step returns, A2C)
    ent_coef: float = 0.01  # entropy bonus
    vf_coef: float = 0.5  # value loss weight
    max_grad_norm: float = 0.5  # gradient norm clip
    seed: int = 0  # seeds the weights, the action sampling and the task streams
    threads: int = 1  # torch intra-op threads
    save_every: int = 0  # also save the model every so many frames (0: only at the end)
    log_every: int = 10_000  # print a progress line every so many frames
    progress: bool = True  # show a tqdm progress bar
    model: dict[str, Any] = field(default_factory=dict)  # [model]: FiLM sizes (:data:`MODEL_KEYS`)

    def __post_init__(self) -> None:
        from parl.baselines.envs import check_kind
        from parl.eval.tasks import eval_setting

        check_kind(self.kind)
        eval_setting(self.setting)
        for name in ("total_frames", "n_envs", "n_steps", "threads", "log_every"):
            if getattr(self, name) < 1:
                raise InputError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.save_every < 0:
            raise InputError(f"save_every must be 0 or positive, got {self.save_every}")
        bad = sorted(set(self.model) - set(MODEL_KEYS))
        if bad:
            raise InputError(
                f"unknown [model] keys: {', '.join(bad)} (expected {list(MODEL_KEYS)})"
            )

    @property
    def run_dir(self) -> Path:
        return Path(self.out_dir or f"runs/{self.name}")

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> A2CConfig:
        """A config from top-level keys and the ``model`` table; an unknown key is an
        :class:`InputError` naming it."""
        unknown = sorted(set(data) - {f.name for f in fields(cls)})
        if unknown:
            raise InputError(f"unknown A2C config keys: {', '.join(unknown)}")
        try:
            return cls(**data)
        except TypeError as exc:
            raise InputError(f"bad A2C config: {exc}") from exc

    @classmethod
    def load(cls, path: str | Path) -> A2CConfig:
        return load_toml_config(path, cls.from_dict, "A2C config")


def film_config(observation_space: spaces.Dict, model: dict[str, Any]) -> FiLMConfig:
    """The backbone for an env's observation space: grid and channels from its observation,
    vocabulary and tokens from its mission, sizes from ``model``."""
    from parl.baselines.samples import MISSION_WORDS

    key = "image" if "image" in observation_space.spaces else "grid"
    h, w, c = observation_space[key].shape
    sizes = CHANNEL_SIZES["end-to-end" if key == "image" else "high-level"]
    if len(sizes) != c:
        raise InputError(f"observation {key!r} has {c} channels; expected {len(sizes)}")
    return replace(
        FiLMConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in model.items()}),
        grid=(h, w),
        channel_sizes=sizes,
        vocab_size=len(MISSION_WORDS),
        max_tokens=observation_space["mission"].shape[0],
        num_actions=1,  # the backbone's own head is unused: SB3 adds the actor and critic
    )


class FiLMExtractor(BaseFeaturesExtractor):
    """SB3 features extractor: ``FiLMPolicy.features(observation, mission tokens)``."""

    def __init__(self, observation_space: spaces.Dict, model: dict[str, Any] | None = None) -> None:
        cfg = film_config(observation_space, model or {})
        super().__init__(observation_space, features_dim=cfg.hidden)
        self.key = "image" if "image" in observation_space.spaces else "grid"
        self.film = FiLMPolicy(cfg)

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.film.features(observations[self.key], observations["mission"])


class Progress(BaseCallback):
    """Counts frames, episodes, successes and low-level steps; logs lines and a tqdm bar."""

    def __init__(self, cfg: A2CConfig, save: Any) -> None:
        super().__init__()
        self.cfg, self.save = cfg, save
        self.start = time.perf_counter()
        self.recent: deque[tuple[bool, float]] = deque(maxlen=100)
        self.episodes = self.successes = self.low_steps = 0
        self.history: list[dict[str, Any]] = []
        self.next_log, self.next_save = cfg.log_every, cfg.save_every or None
        self.bar: Any = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=self.cfg.total_frames, unit="frame", disable=not self.cfg.progress)

    def _on_step(self) -> bool:
        for done, info, reward in zip(
            self.locals["dones"], self.locals["infos"], self.locals["rewards"], strict=True
        ):
            self.low_steps += int(info.get("action_steps", 1))
            if done:
                self.episodes += 1
                self.successes += bool(info.get("success"))
                self.recent.append((bool(info.get("success")), float(reward)))
        frames = self.num_timesteps
        if self.bar is not None:
            self.bar.update(frames - self.bar.n)
        if frames >= self.next_log:
            self.next_log += self.cfg.log_every
            self.history.append(self.record())
            r = self.history[-1]
            print(
                f"{self.cfg.name}: {r['frames']} frames ({r['fps']:.0f}/s), {r['episodes']}"
                f" episodes, success (last 100) {r['recent_success']:.3f}",
                file=sys.stderr,
            )
        if self.next_save is not None and frames >= self.next_save:
            self.next_save += self.cfg.save_every
            self.save()
        return True

    def record(self) -> dict[str, Any]:
        seconds = time.perf_counter() - self.start
        recent = [s for s, _ in self.recent]
        return {
            "frames": int(self.num_timesteps),
            "seconds": round(seconds, 1),
            "fps": self.num_timesteps / max(seconds, 1e-9),
            "episodes": self.episodes,
            "successes": self.successes,
            "low_steps": self.low_steps,
            "recent_success": float(np.mean(recent)) if recent else 0.0,
        }

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def save_model(model: Any, path: Path) -> None:
    """Save an SB3 model to ``path`` atomically (in memory, then a temporary file, renamed)."""
    buffer = io.BytesIO()
    model.save(buffer)
    _write_atomic(path, buffer.getvalue())


def build(cfg: A2CConfig) -> Any:
    """The SB3 ``A2C`` model of ``cfg`` on its ``n_envs`` training envs."""
    from stable_baselines3 import A2C
    from stable_baselines3.common.vec_env import DummyVecEnv

    from parl.baselines.envs import training_env

    venv = DummyVecEnv([lambda: training_env(cfg.kind, cfg.setting)] * cfg.n_envs)
    return A2C(
        "MultiInputPolicy",
        venv,
        learning_rate=cfg.lr,
        n_steps=cfg.n_steps,
        gamma=cfg.gamma,
        gae_lambda=cfg.gae_lambda,
        ent_coef=cfg.ent_coef,
        vf_coef=cfg.vf_coef,
        max_grad_norm=cfg.max_grad_norm,
        policy_kwargs={
            "features_extractor_class": FiLMExtractor,
            "features_extractor_kwargs": {"model": dict(cfg.model)},
            "net_arch": {"pi": [], "vf": []},
        },
        seed=cfg.seed,
        device="cpu",
        verbose=0,
    )


def train(cfg: A2CConfig) -> Path:
    """Train ``cfg`` for ``total_frames`` frames; returns ``<run_dir>/model.zip``."""
    torch.set_num_threads(cfg.threads)
    run_dir = cfg.run_dir
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / MODEL_FILE
    model = build(cfg)
    params = sum(p.numel() for p in model.policy.parameters())
    print(
        f"{cfg.name}: {cfg.kind} A2C on {cfg.setting} (training split), {cfg.total_frames} frames,"
        f" {cfg.n_envs} envs x {cfg.n_steps} steps, {params} parameters",
        file=sys.stderr,
    )
    progress = Progress(cfg, lambda: save_model(model, path))
    model.learn(total_timesteps=cfg.total_frames, callback=progress)
    save_model(model, path)
    final = progress.record()
    report = {
        "config": cfg.to_json(),
        "parameters": params,
        **final,
        "history": [*progress.history, final],
    }
    _write_atomic(run_dir / TRAIN_FILE, (json.dumps(report, indent=1) + "\n").encode())
    print(
        f"{cfg.name}: {final['frames']} frames in {final['seconds']:.0f} s ({final['fps']:.0f}/s),"
        f" {final['episodes']} episodes, {final['successes']} successes; saved {path}",
        file=sys.stderr,
    )
    return path


def load_model(path: str | Path) -> Any:
    """An A2C model saved by :func:`train` (on CPU, without its envs)."""
    from stable_baselines3 import A2C

    from parl.errors import BundleError

    path = Path(path)
    if path.is_dir():
        path = path / MODEL_FILE
    if not path.is_file():
        raise BundleError(f"no A2C model at {path}")
    try:
        return A2C.load(path, device="cpu")
    except Exception as exc:  # noqa: BLE001 - SB3 raises many kinds for a foreign file
        raise BundleError(f"{path} is not a loadable SB3 A2C model: {exc}") from exc
