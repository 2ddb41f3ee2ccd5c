"""Success of a baseline on the test tasks of Table 1's columns, and its results files.

Each task is the episode of seed ``TEST_SEED + i`` (``parl.eval.tasks.task_seeds``), the tasks
our rows are measured on, in the baseline's env (:func:`parl.baselines.envs.evaluation_env`):
200 low-level steps at most, and 40 abstract actions for a high-level baseline. Actions are
greedy (the most likely one): a BC baseline runs its ONNX export
(:func:`parl.policies.runtime.load_policy`), an A2C baseline its SB3 model (deterministic
``predict``). Nothing is masked: an abstract action the oracle controller cannot execute leaves
the state as it was, and the policy chooses again.

An episode is a :class:`parl.planning.closed_loop.Episode`, as for our rows: an end-to-end one has
an empty trace, a high-level one a :class:`Step` per abstract action (``plan = [action]``, the
policy's probability as its score). Results go to ``<out>/success-<setting>.json.xz``
(:func:`parl.eval.report.write_setting`, every episode) and :func:`write_summary` rebuilds
``summary.json`` and ``results.md`` of one baseline (success, 95% Wilson interval, the paper's
figure) and :func:`write_table` the four baselines side by side.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from parl.baselines.envs import BaselineEnv, HighLevelEnv, evaluation_env
from parl.errors import BundleError, InputError
from parl.eval.harness import SettingResult, summarise
from parl.eval.intervals import interval_text, rate_text
from parl.eval.tasks import DEFAULT_TASKS, EVAL_SETTINGS, TEST_SEED, eval_setting, task_seeds
from parl.planning.closed_loop import Episode, Step, failure_kind


@dataclass(frozen=True)
class Baseline:
    """One row of the paper's Table 1 among the baselines."""

    name: str  # results directory name, e.g. "high-level-a2c"
    kind: str  # "end-to-end" or "high-level"
    method: str  # "bc" (an ONNX policy bundle) or "a2c" (an SB3 model)
    title: str  # the row's name in the paper
    paper: dict[str, float]  # the paper's success rate per column


_ZERO = dict.fromkeys(EVAL_SETTINGS, 0.0)
_HIGH_LEVEL_A2C = {"key-door": 0.27, "all-objects": 0.0, "two-corridors": 0.44}

BASELINES: dict[str, Baseline] = {
    b.name: b
    for b in (
        Baseline("end-to-end-bc", "end-to-end", "bc", "End-to-End BC", dict(_ZERO)),
        Baseline("end-to-end-a2c", "end-to-end", "a2c", "End-to-End A2C", dict(_ZERO)),
        Baseline("high-level-bc", "high-level", "bc", "High-Level BC", dict(_ZERO)),
        Baseline("high-level-a2c", "high-level", "a2c", "High-Level A2C", _ZERO | _HIGH_LEVEL_A2C),
    )
}


def baseline(name: str) -> Baseline:
    if name not in BASELINES:
        raise InputError(f"unknown baseline {name!r}; known: {', '.join(BASELINES)}")
    return BASELINES[name]


#: ``actor(observations) -> (actions, their probabilities)``: a batch of observation dicts
#: (each entry ``[B, ...]``) to ``int64 [B]`` and ``float [B]``.
Actor = Callable[[dict[str, np.ndarray]], tuple[np.ndarray, np.ndarray]]


def _softmax(logits: np.ndarray) -> np.ndarray:
    z = np.exp(logits - logits.max(-1, keepdims=True))
    return z / z.sum(-1, keepdims=True)


def _greedy(probs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    actions = probs.argmax(-1)
    return actions, probs[np.arange(len(probs)), actions]


def bc_actor(path: str | Path, kind: str) -> Actor:
    """The greedy actor of a BC policy bundle of ``kind`` (checked against the baseline envs)."""
    from parl.baselines.samples import MISSION_TOKENS, MISSION_WORDS, VIEW_SHAPE
    from parl.envs.babyai import OBS_SHAPE
    from parl.policies.runtime import load_policy

    policy = load_policy(path)
    if policy.kind != kind:
        raise BundleError(f"{path} is a {policy.kind!r} policy, not {kind!r}")
    shape = VIEW_SHAPE if kind == "end-to-end" else OBS_SHAPE
    if policy.observation_shape != tuple(shape):
        raise BundleError(
            f"{path} reads observations {list(policy.observation_shape)}; expected {list(shape)}"
        )
    if policy.vocabulary != list(MISSION_WORDS) or policy.max_tokens != MISSION_TOKENS:
        raise BundleError(f"{path} reads another instruction vocabulary than the baselines'")
    key = "image" if kind == "end-to-end" else "grid"

    def act(obs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        logits = policy.logits(obs[key], obs["mission"].astype(np.int64))
        return _greedy(_softmax(logits.astype(np.float64)))

    return act


def a2c_actor(path: str | Path, kind: str) -> Actor:
    """The greedy actor of an A2C model saved by :func:`parl.baselines.a2c.train` (the mode of
    its action distribution, what SB3's ``predict(deterministic=True)`` takes)."""
    import torch

    from parl.baselines.a2c import load_model

    model = load_model(path)
    key = "image" if kind == "end-to-end" else "grid"
    if key not in model.observation_space.spaces:
        raise BundleError(
            f"{path} is not a {kind} A2C model (it observes {model.observation_space})"
        )

    def act(obs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        with torch.no_grad():
            tensor, _ = model.policy.obs_to_tensor(obs)
            probs = model.policy.get_distribution(tensor).distribution.probs.numpy()
        return _greedy(probs)

    return act


def actor_for(b: Baseline, path: str | Path) -> Actor:
    return (bc_actor if b.method == "bc" else a2c_actor)(path, b.kind)


class _Running:
    """One episode in progress in one env: reset to its task, stepped with the chosen actions."""

    def __init__(self, env: BaselineEnv, seed: int) -> None:
        from parl.envs.babyai import goal_action, shortest_plan

        self.env, self.u = env, env.u
        self.obs, info = env.reset(options={"task_seed": seed})
        self.truth = goal_action(self.u)
        self.episode = Episode(seed, info["mission"], str(self.truth), int(info["plan_length"]))
        self.high = isinstance(env, HighLevelEnv)
        plan = shortest_plan(self.u, self.truth) if self.high else None
        self.distance = None if plan is None else len(plan)

    def step(self, action: int, prob: float, seconds: float) -> bool:
        """Execute ``action``; returns whether the episode is over (then :attr:`episode` is)."""
        from parl.envs.babyai import shortest_plan

        self.obs, _, terminated, truncated, info = self.env.step(action)
        if self.high:
            plan = shortest_plan(self.u, self.truth)
            after = None if plan is None else len(plan)
            progress = None not in (after, self.distance) and after < self.distance  # type: ignore[operator]
            self.episode.trace.append(
                Step(
                    [info["action"]],
                    [prob],
                    True,
                    seconds,
                    action=info["action"],
                    feasible=bool(info["feasible"]),
                    reason=info["reason"],
                    low_steps=int(info["action_steps"]),
                    progress=bool(info["feasible"]) and progress,
                    cut_off=bool(info["cut_off"]),
                )
            )
            self.distance = after
        if not (terminated or truncated):
            return False
        e = self.episode
        e.steps, e.success = int(self.u.step_count), bool(info["success"])
        if e.success:
            e.end = "success"
        elif self.u.step_count >= self.env.max_steps:
            e.end = "step limit"
        else:
            e.end = "action limit"
        e.failure = failure_kind(e)
        return True


def run_episodes(
    envs: list[BaselineEnv],
    seeds: list[int],
    act: Actor,
    on_episode: Callable[[Episode], None] | None = None,
) -> list[Episode]:
    """The greedy episodes of ``seeds`` (in that order), ``len(envs)`` side by side: every step
    asks the actor once for all running episodes. Each episode is the one an env on its own
    gives (the policy sees one observation at a time)."""
    if not envs:
        raise InputError("run_episodes needs at least one env")
    queue = list(enumerate(seeds))[::-1]
    done: dict[int, Episode] = {}
    running: dict[int, tuple[int, _Running]] = {}

    def start(slot: int) -> None:
        if queue:
            index, seed = queue.pop()
            running[slot] = (index, _Running(envs[slot], seed))

    for slot in range(min(len(envs), len(seeds))):
        start(slot)
    while running:
        slots = sorted(running)
        batch = {
            k: np.stack([running[s][1].obs[k] for s in slots]) for k in running[slots[0]][1].obs
        }
        t0 = time.perf_counter()
        actions, probs = act(batch)
        seconds = (time.perf_counter() - t0) / len(slots)
        for slot, a, p in zip(slots, actions, probs, strict=True):
            index, ep = running[slot]
            if ep.step(int(a), float(p), seconds):
                done[index] = ep.episode
                del running[slot]
                if on_episode is not None:
                    on_episode(ep.episode)
                start(slot)
    return [done[i] for i in range(len(seeds))]


def evaluate(
    name: str,
    path: str | Path,
    setting: str,
    *,
    num_tasks: int = DEFAULT_TASKS,
    seed: int = TEST_SEED,
    envs: int = 16,
    progress: bool = True,
    threads: int = 1,
) -> SettingResult:
    """Baseline ``name`` (its model at ``path``) on ``num_tasks`` test tasks of ``setting``,
    ``envs`` episodes side by side; ``threads``: torch's intra-op threads (an A2C model; a BC
    bundle runs onnxruntime on one)."""
    import torch

    torch.set_num_threads(threads)
    b = baseline(name)
    if isinstance(envs, bool) or not isinstance(envs, int) or envs < 1:
        raise InputError(f"envs must be an integer of at least 1, got {envs!r}")
    spec = replace(eval_setting(setting), paper=b.paper[setting], paper_open_loop=None)
    seeds = task_seeds(num_tasks, seed)
    if b.method == "bc":
        from parl.eval.tasks import check_disjoint
        from parl.policies.runtime import load_policy

        check_disjoint(load_policy(path).manifest, seeds)
    act = actor_for(b, path)
    pool = [evaluation_env(b.kind, setting) for _ in range(min(envs, len(seeds)))]
    start = time.perf_counter()
    bar = tqdm(total=len(seeds), desc=f"{name} {setting}", unit="task", disable=not progress)
    wins = [0, 0]

    def tick(episode: Episode) -> None:
        wins[0] += 1
        wins[1] += episode.success
        bar.update()
        bar.set_postfix(success=f"{wins[1] / wins[0]:.3f}")

    episodes = run_episodes(pool, seeds, act, tick)
    bar.close()
    return SettingResult(
        spec, episodes, f"{name} {path}", {}, seed, time.perf_counter() - start, True
    )


def _rows(out: Path) -> list[dict[str, Any]]:
    """The results files of ``out`` in Table 1's order, summaries recomputed from the episodes
    against the paper figure each file records (the baseline's, not our row's)."""
    from parl.eval.report import read_setting

    order = list(EVAL_SETTINGS)
    rows = []
    for path in sorted(out.glob("success-*.json.xz")):
        r = read_setting(path)
        episodes = [Episode.from_json(e) for e in r["episodes"]]
        rows.append({**r, "summary": summarise(episodes, r["summary"].get("paper"))})
    return sorted(rows, key=lambda r: order.index(r["setting"]) if r["setting"] in order else 99)


def _write(path: Path, text: str) -> Path:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return path


def write_results(result: SettingResult, out_dir: str | Path) -> dict[str, Path]:
    """Write ``success-<setting>.json.xz`` of ``result`` and rebuild the baseline's summary."""
    from parl.eval.report import write_setting

    path = write_setting(result, out_dir)
    return {"setting": path, **write_summary(out_dir)}


def _training(out: Path, setting: str) -> dict[str, Any] | None:
    """Frames, wall seconds and frames/s of an A2C run, from the ``train-<setting>.json`` its
    ``train.json`` was copied to beside the results (None where there is none)."""
    path = out / f"train-{setting}.json"
    if not path.is_file():
        return None
    t = json.loads(path.read_text())
    return {k: t[k] for k in ("frames", "seconds", "fps", "episodes", "successes")}


def write_summary(out_dir: str | Path) -> dict[str, Path]:
    """Rebuild ``summary.json`` and ``results.md`` of the baseline whose directory is
    ``out_dir`` (named after it, e.g. ``results/babyai/baselines/high-level-a2c``)."""
    out = Path(out_dir)
    rows = _rows(out)
    names = {r["source"].split()[0] for r in rows}
    name = names.pop() if len(names) == 1 else out.name
    title = BASELINES[name].title if name in BASELINES else name
    summary = {
        "baseline": name,
        "settings": {
            r["setting"]: {
                "source": r["source"],
                "seed": r["seed"],
                "seconds": round(float(r["seconds"]), 1),
                **{
                    k: r["summary"][k]
                    for k in ("tasks", "successes", "success_rate", "success_ci", "paper")
                },
                "failure_kinds": r["summary"]["failure_kinds"],
                "mean_steps_success": r["summary"]["mean_steps_success"],
                "training": _training(out, r["setting"]),
            }
            for r in rows
        },
    }
    md = [
        f"# {title} on BabyAI",
        "",
        "Success over the test tasks (seeds from 1,000,000), greedy actions, at most 200"
        " low-level steps (and 40 abstract actions for a high-level policy); 95% CI: the Wilson"
        " interval. Paper: its Table 1.",
        "",
        "| Setting | Tasks | Successes | Success | 95% CI | Paper | Failures | Training | Model |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s = r["summary"]
        kinds = ", ".join(f"{k} {v}" for k, v in s["failure_kinds"].items() if v) or "–"
        t = _training(out, r["setting"])
        trained = f"{t['frames']:,} frames, {t['seconds']:,.0f} s" if t else "see its config"
        md.append(
            f"| {r['title']} | {s['tasks']} | {s['successes']} | **{rate_text(s['success_rate'])}**"
            f" | {interval_text(s['success_ci'])} | {rate_text(s['paper'])} | {kinds}"
            f" | {trained} | {r['source']} |"
        )
    return {
        "summary": _write(out / "summary.json", json.dumps(summary, indent=1) + "\n"),
        "markdown": _write(out / "results.md", "\n".join(md) + "\n"),
    }


def write_table(root: str | Path) -> Path:
    """``<root>/results.md``: every baseline under ``root`` against the paper, Table 1's form."""
    root = Path(root)
    cols = list(EVAL_SETTINGS)
    head = "| Baseline | " + " | ".join(EVAL_SETTINGS[c].title for c in cols) + " |"
    md = [
        "# BabyAI baselines (Table 1)",
        "",
        "Success rate over the test tasks with its 95% Wilson interval, and the paper's figure."
        " Each baseline's directory holds its results.md, summary.json and every episode.",
        "",
        head,
        "|" + "---|" * (len(cols) + 1),
    ]
    for name, b in BASELINES.items():
        if not (root / name).is_dir():
            continue
        by = {r["setting"]: r["summary"] for r in _rows(root / name)}
        cells = []
        for c in cols:
            s = by.get(c)
            cells.append(
                "–"
                if s is None
                else f"{rate_text(s['success_rate'])} ({interval_text(s['success_ci'])}),"
                f" n={s['tasks']}; paper {rate_text(b.paper[c])}"
            )
        md.append(f"| {b.title} | " + " | ".join(cells) + " |")
    return _write(root / "results.md", "\n".join(md) + "\n")
