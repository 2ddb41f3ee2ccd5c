"""The training config: frozen dataclasses, one doc line per field, read from TOML recipes.

A recipe's top-level keys are its config's fields (:class:`RunConfig`, shared, and the domain's:
:class:`TrainConfig` for the BabyAI grid model, :class:`ObjectTrainConfig` for the kitchen object
model); its ``[model]`` table is the architecture (less the two fields the dataset's schema sets)
and a grid recipe's ``[export]`` table how ``parl export`` writes the bundle
(:class:`ExportConfig`).

Defaults follow the paper's table of parameters (Adam, gradient clip 1.0, batch 32, focal loss
with gamma 2, linear warm-up then cosine decay, plans of at most 6 actions) except where the
machine does not allow it: far fewer epochs (validation F1 is measured every epoch) and a larger
learning rate to go with them (1e-3 instead of 1e-4).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

from parl.errors import InputError
from parl.models.grid import GridModelConfig
from parl.models.objects import ObjectModelConfig
from parl.tomlconfig import load_toml_config

#: Model-config fields set from the dataset's schema at train time, not in ``[model]``.
SCHEMA_FIELDS = ("vocab_size", "max_tokens")


@dataclass(frozen=True)
class ExportConfig:
    """How ``parl export`` writes the bundle of a checkpoint, unless its command line overrides."""

    snap_margin: float | None = None  # snap rolled content to real cells (in (0, 1)); None: off

    def __post_init__(self) -> None:
        if self.snap_margin is not None and not 0.0 < self.snap_margin < 1.0:
            raise InputError(f"[export] snap_margin must be in (0, 1), got {self.snap_margin}")


@dataclass(frozen=True)
class RunConfig:
    """What every ``parl train`` recipe has: data, optimisation, loss weights, machine. The
    domain's config adds its ``model`` table (:attr:`model_class`) and its own fields."""

    model_class: ClassVar[type] = GridModelConfig
    kind: ClassVar[str] = "grid"

    architecture: str = "grid"  # the model this recipe trains: "grid" (BabyAI) or "objects"
    name: str = "run"  # run name; checkpoints go to ``out_dir``
    dataset: str = ""  # dataset directory (``parl data collect``), relative to the repo root
    extra_datasets: list[str] = field(default_factory=list)  # trained on too, same schema
    out_dir: str = ""  # where checkpoints go; default ``runs/<name>``
    seed: int = 0  # seeds the model init, the train/validation split and every batch
    val_fraction: float = 0.05  # share of trajectories held out for validation
    max_trajectories: int = 0  # use only the first N trajectories (0 = all)
    vocabulary: list[str] = field(default_factory=list)  # expected schema words ([] = any)
    # optimisation
    epochs: int = 20  # passes over the training trajectories (paper: 2000)
    batch_size: int = 32  # trajectories per step and process
    lr: float = 1e-3  # Adam learning rate after warm-up (paper: 1e-4, over 2000 epochs)
    weight_decay: float = 0.0  # Adam L2 weight decay
    warmup_epochs: float = 1.0  # linear warm-up length (paper: 20 of 2000 epochs)
    min_lr_ratio: float = 0.0  # cosine decay ends at lr * min_lr_ratio
    grad_clip: float = 1.0  # clip the gradient norm to this
    # loss
    max_suffix: int = 6  # roll the transition over at most this many actions (paper: 6)
    latent_weight: float = 1.0  # weight of the latent L2 term
    focal_gamma: float = 2.0  # focal loss gamma (0 = binary cross-entropy)
    dense_actions: int = 8  # extra labelled actions per rolled state (0 = dataset labels only)
    dense_weight: float = 1.0  # weight of the feasibility loss on the extra actions
    # machine
    threads: int = 2  # torch intra-op threads per process
    progress: bool = True  # show a tqdm progress bar

    def __post_init__(self) -> None:
        if self.architecture != self.kind:
            raise InputError(
                f"architecture {self.architecture!r} is not this config's ({self.kind!r})"
            )

    @property
    def run_dir(self) -> Path:
        return Path(self.out_dir or f"runs/{self.name}")

    def to_json(self) -> dict[str, Any]:
        """The config as :meth:`from_dict` reads it back (the model without its schema fields)."""
        out = asdict(self)
        out["model"] = {k: v for k, v in out["model"].items() if k not in SCHEMA_FIELDS}
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Any:
        """A config from top-level keys and its tables (``model``, and ``export`` where the
        config has one); an unknown key anywhere is an :class:`InputError` naming it."""
        data = dict(data)
        names = {f.name for f in fields(cls)}
        tables = {"model": _table(data.pop("model", {}), "[model]", cls.model_class, SCHEMA_FIELDS)}
        if "export" in names:
            tables["export"] = _table(data.pop("export", {}), "[export]", ExportConfig)
        unknown = sorted(set(data) - names)
        if unknown:
            misplaced = [k for k in unknown if k in {f.name for f in fields(cls.model_class)}]
            hint = f" ({', '.join(misplaced)} belong in [model])" if misplaced else ""
            raise InputError(f"unknown training config keys: {', '.join(unknown)}{hint}")
        try:
            built = {"model": cls.model_class(**tables["model"])}
            if "export" in tables:
                built["export"] = ExportConfig(**tables["export"])
            return cls(**data, **built)
        except (TypeError, ValueError) as exc:
            raise InputError(f"bad training config: {exc}") from exc

    @classmethod
    def load(cls, path: str | Path) -> Any:
        """Read a TOML recipe into a config."""
        return load_toml_config(path, cls.from_dict, "training config")


@dataclass(frozen=True)
class TrainConfig(RunConfig):
    """A BabyAI grid-model recipe (:class:`parl.models.grid.GridModelConfig` in ``[model]``)."""

    init_checkpoint: str = ""  # start from these weights (same architecture): fine-tuning
    model: GridModelConfig = field(default_factory=GridModelConfig)  # architecture ([model])
    export: ExportConfig = field(default_factory=ExportConfig)  # bundle settings ([export])
    reach_weight: float = 0.0  # BCE of the flood channels vs true reachability (privileged)


@dataclass(frozen=True)
class ObjectTrainConfig(RunConfig):
    """A kitchen object-model recipe (:class:`parl.models.objects.ObjectModelConfig` in
    ``[model]``)."""

    model_class: ClassVar[type] = ObjectModelConfig
    kind: ClassVar[str] = "objects"

    architecture: str = "objects"  # the model this recipe trains
    model: ObjectModelConfig = field(default_factory=ObjectModelConfig)  # architecture ([model])
    max_scenes: int = 0  # train on the dataset's first N scenes only (0 = all)
    dense_positives: float = 0.5  # share of the extra actions drawn among the feasible ones
    points_jitter: bool = True  # read a random subset of each cloud's points while training
    device: str = "cpu"  # "cpu", or "cuda" (one GPU per process: cuda:LOCAL_RANK, NCCL DDP)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.device not in ("cpu", "cuda"):
            raise InputError(f"device must be 'cpu' or 'cuda', got {self.device!r}")
        if not 0.0 <= self.dense_positives <= 1.0:
            raise InputError(
                f"dense_positives must be a share in [0, 1], got {self.dense_positives}"
            )


#: The recipe class of each architecture.
RECIPES: dict[str, type[RunConfig]] = {"grid": TrainConfig, "objects": ObjectTrainConfig}


def recipe_from_dict(data: dict[str, Any]) -> RunConfig:
    """The config of a recipe, of the class its ``architecture`` names (``grid`` by default)."""
    kind = data.get("architecture", "grid")
    if kind not in RECIPES:
        raise InputError(f"unknown architecture {kind!r}; known: {', '.join(RECIPES)}")
    return RECIPES[kind].from_dict(data)


def load_recipe(path: str | Path) -> RunConfig:
    """Read a TOML recipe of any architecture."""
    return load_toml_config(path, recipe_from_dict, "training config")


def _table(value: Any, where: str, target: type, refused: tuple[str, ...] = ()) -> dict[str, Any]:
    """``value`` checked to be a table of ``target``'s fields, none of them in ``refused``."""
    if not isinstance(value, dict):
        raise InputError(f"{where} must be a table, got {value!r}")
    known = {f.name for f in fields(target)} - set(refused)
    unknown = sorted(set(value) - known)
    if unknown:
        schema = [k for k in unknown if k in refused]
        hint = f" ({', '.join(schema)} come from the dataset's schema)" if schema else ""
        raise InputError(f"unknown {where} keys: {', '.join(unknown)}{hint}")
    return value
