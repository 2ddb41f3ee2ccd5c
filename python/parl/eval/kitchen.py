"""Closed-loop evaluation in the PyBullet kitchens: the columns of the paper's Table 2.

An episode: reset a test scene of the column's split, then up to 5 times (the env's limit) plan
from the current point clouds to the goal, execute the plan's first action, and replan; the
actions that failed since the last success (the scene is unchanged since) are excluded from the
next plan's first step. The "selector" executes the plan's first action: the oracle one
grounds its words in the true scene (which object to grasp, where to put it); a learned one
(:mod:`parl.policies.selector`) picks the slot from the clouds, and the env executes the
action's verb on that slot. Success is the env's: an action matching the goal succeeded.

Seeds: test tasks from :data:`TEST_SEED`, validation tasks (where search settings are chosen)
from :data:`VALIDATION_SEED`; data collection draws its scenes from another random stream, so
these scenes are never trained on.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from parl.errors import InputError
from parl.eval.intervals import wilson

TEST_SEED = 3_000_000
VALIDATION_SEED = 3_100_000


@dataclass(frozen=True)
class KitchenColumn:
    """A column of Table 2: a setting tested on a split, with the paper's figures."""

    name: str
    setting: str
    split: str
    paper: float
    paper_gcbc: float

    def make_env(self, **kwargs: Any):
        from parl.envs.kitchen import make
        from parl.envs.kitchen.scene import split_options

        return make(self.setting, **split_options(self.split, "test"), **kwargs)


COLUMNS = {
    c.name: c
    for c in (
        KitchenColumn("all-objects-new-environment", "all-objects", "new-environment", 0.86, 0.82),
        KitchenColumn("sink-new-environment", "sink", "new-environment", 0.61, 0.39),
        KitchenColumn(
            "all-objects-novel-combination", "all-objects", "novel-combination", 0.57, 0.14
        ),
    )  # fmt: skip
}


def column(name: str) -> KitchenColumn:
    if name not in COLUMNS:
        raise InputError(f"unknown Table 2 column {name!r}; known: {', '.join(COLUMNS)}")
    return COLUMNS[name]


@dataclass
class KitchenStep:
    """One executed abstract action and the plan it came from."""

    action: str
    feasible: bool
    plan: list[str]
    score: float
    plan_ms: float
    reason: str = ""
    executed: str = ""  # the action a learned selector's slot made of it ("" for the oracle)


@dataclass
class KitchenEpisode:
    """One test task, as run."""

    seed: int
    mission: str
    goal: str
    optimal: list[str]
    success: bool = False
    outcome: str = ""  # "success", "no plan", "out of steps"
    steps: list[KitchenStep] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> KitchenEpisode:
        steps = [KitchenStep(**s) for s in data.get("steps", [])]
        return cls(**{**data, "steps": steps})


#: A policy of the loop: (observation, goal sentence, actions to exclude) -> the plan's actions
#: (first executed), its score, and how long it took in ms.
Proposer = Callable[[dict[str, np.ndarray], str, list[Any]], tuple[list[Any], float]]
#: A learned selector: (observation, abstract action) -> the slot to act on.
Selector = Callable[[dict[str, np.ndarray], Any], int]


def learned_selector(selector: Any) -> Selector:
    """A loaded selector bundle (:func:`parl.policies.selector_bundle.load_selector`) as the
    loop's selector."""
    return lambda obs, action: selector.select(obs["points"], obs["object_mask"], action)


def run_episode(
    env,
    propose: Proposer,
    seed: int,
    frames: list[np.ndarray] | None = None,
    select: Selector | None = None,
) -> KitchenEpisode:
    """Plan, act, replan until the goal succeeds, no plan is found, or the env's steps run out;
    each first action is executed on the slot ``select`` picks (the oracle's grounding when
    None). With ``frames``, a captioned picture of the scene is appended before every action
    and at the end (the plan drawn over the scene, for an episode GIF)."""
    from parl.envs.kitchen import SCHEMA

    obs, info = env.reset(seed=seed)
    ep = KitchenEpisode(seed, info["mission"], info["goal"], list(info["plan"]))
    exclude: list[Any] = []
    while True:
        t0 = time.perf_counter()
        actions, score = propose(obs, info["mission"], exclude)
        ms = 1000 * (time.perf_counter() - t0)
        first = actions[0] if actions else None
        slot = None if select is None or first is None else select(obs, first)
        if frames is not None:
            plan = " ".join(str(a) for a in actions) if actions else "no plan"
            shown = slot if slot is not None or first is None else env.world.slot_of(first)
            frames.append(_picture(env, info["mission"], f"plan ({score:.2f}): {plan}", shown))
        if first is None:
            ep.outcome = "no plan"
            return ep
        obs, reward, done, truncated, info = env.step_selected(SCHEMA.action_index[first], slot)
        ep.steps.append(
            KitchenStep(str(first), bool(info["feasible"]), [str(a) for a in actions],
                        round(float(score), 4), round(ms, 1), str(info.get("reason") or ""),
                        "" if select is None else info["executed"])
        )  # fmt: skip
        # a failed action leaves the scene as it was: every action that failed since the last
        # success would fail again, so all of them are excluded from the next first step
        exclude = [] if info["feasible"] else [*exclude, first]
        if done or truncated:
            ep.success, ep.outcome = (True, "success") if done else (False, "out of steps")
            if frames is not None:
                frames.append(_picture(env, info["mission"], f"{ep.outcome} after {first}"))
            return ep


def _picture(env, mission: str, line: str, slot: int | None = None) -> np.ndarray:
    """The scene with the acted-on ``slot`` outlined, captioned with the mission and ``line``."""
    from parl.eval.frames import captioned

    return captioned(env.picture(480, 360, slot), [mission, line])


def planner_proposer(planner, **settings: Any) -> Proposer:
    """The learned planner as the loop's proposer (the bundle's stored search settings unless
    ``settings`` override them)."""

    def propose(obs, goal, exclude):
        mask = obs["object_mask"].astype(bool)
        plan = planner.plan(obs["points"], goal, mask=mask, exclude=exclude, **settings)
        return (list(plan.actions), plan.score) if plan.found else ([], 0.0)

    return propose


def oracle_proposer(env) -> Proposer:
    """The symbolic planner over the true scene (checks the harness: it should always succeed)."""
    from parl.envs.kitchen import shortest_plan

    def propose(obs, goal, exclude):
        plan = shortest_plan(env.world, env.goal, max_depth=4)
        return (list(plan), 1.0) if plan else ([], 0.0)

    return propose


def summarise(episodes: list[KitchenEpisode], paper: float | None = None) -> dict[str, Any]:
    """Success rate with its 95% Wilson interval, outcomes, steps and planning times."""
    n = len(episodes)
    wins = sum(e.success for e in episodes)
    ms = [s.plan_ms for e in episodes for s in e.steps]
    executed = [s for e in episodes for s in e.steps]
    return {
        "tasks": n,
        "successes": wins,
        "success_rate": wins / n if n else None,
        "interval": list(wilson(wins, n)) if n else None,
        "paper": paper,
        "outcomes": dict(Counter(e.outcome for e in episodes)),
        "mean_steps_success": (
            float(np.mean([len(e.steps) for e in episodes if e.success])) if wins else None
        ),
        "optimal_steps_success": (
            float(np.mean([len(e.optimal) for e in episodes if e.success])) if wins else None
        ),
        "infeasible_share": (
            sum(not s.feasible for s in executed) / len(executed) if executed else None
        ),
        # a learned selector's steps that acted on another object or location than named
        "regrounded_share": (
            sum(bool(s.executed) and s.executed != s.action for s in executed) / len(executed)
            if executed
            else None
        ),
        "plan_ms_median": float(np.median(ms)) if ms else None,
        "plan_ms_p90": float(np.percentile(ms, 90)) if ms else None,
    }


def run_column(
    name: str,
    make_proposer: Callable[[Any], Proposer],
    num_tasks: int,
    seed: int,
    progress: bool = True,
    camera: dict[str, Any] | None = None,
    gifs: int = 0,
    gif_dir: Path = Path("."),
    select: Selector | None = None,
) -> list[KitchenEpisode]:
    """``num_tasks`` episodes of a Table 2 column (seeds ``seed, seed + 1, ...``), each planned
    by the proposer ``make_proposer(env)`` returns and executed by ``select`` (the oracle when
    None); the first ``gifs`` episodes are also written as GIFs to ``gif_dir``."""
    from tqdm import tqdm

    env = column(name).make_env(**(camera or {}))
    propose = make_proposer(env)
    episodes: list[KitchenEpisode] = []
    bar = tqdm(range(seed, seed + num_tasks), desc=name, disable=not progress, leave=False)
    try:
        for s in bar:
            frames: list[np.ndarray] | None = [] if gifs and s - seed < gifs else None
            episodes.append(run_episode(env, propose, s, frames, select))
            if frames:
                from parl.eval.frames import write_gif

                write_gif(frames, gif_dir / f"{name}-episode-{s}.gif", fps=1.0, hold=2)
            bar.set_postfix(success=f"{sum(e.success for e in episodes)}/{len(episodes)}")
    finally:
        env.close()
    return episodes


def column_record(
    name: str,
    planner: str,
    seed: int,
    episodes: list[KitchenEpisode],
    paper: float | None = None,
    selector: str = "oracle",
) -> dict[str, Any]:
    """What a results file holds for one column: its summary (against ``paper``, by default the
    paper's figure for ours) and every episode."""
    col = column(name)
    return {
        "column": name,
        "setting": col.setting,
        "split": col.split,
        "planner": planner,
        "selector": selector,
        "seed": seed,
        "summary": summarise(episodes, col.paper if paper is None else paper),
        "episodes": [e.to_json() for e in episodes],
    }


def evaluate_column(
    bundle: Any,
    name: str,
    num_tasks: int = 200,
    seed: int = TEST_SEED,
    oracle: bool = False,
    progress: bool = True,
    camera: dict[str, Any] | None = None,
    gifs: int = 0,
    gif_dir: Path = Path("."),
    selector: str = "oracle",
    **settings: Any,
) -> dict[str, Any]:
    """A column run with the bundle's planner (or the symbolic ``oracle``): its record.
    ``selector``: "oracle", "learned" (the bundle's ``selector/``) or a selector bundle."""
    from parl.planner import load
    from parl.policies.selector_bundle import load_selector

    select = None
    if selector != "oracle":
        select = learned_selector(load_selector(bundle if selector == "learned" else selector))
    planner = None if oracle else load(bundle)
    if planner is None:
        episodes = run_column(
            name, oracle_proposer, num_tasks, seed, progress, camera, select=select
        )
        return column_record(name, "oracle", seed, episodes, selector=selector)
    propose = planner_proposer(planner, **settings)
    episodes = run_column(
        name, lambda env: propose, num_tasks, seed, progress, camera, gifs, gif_dir, select
    )
    record = column_record(name, str(bundle), seed, episodes, selector=selector)
    record["search"] = planner.settings.as_dict()
    record["supervision"] = planner.bundle.manifest.get("supervision")
    return record


def record_summary(record: dict[str, Any]) -> dict[str, Any]:
    """A results file's summary recomputed from its episodes (files of earlier versions too)."""
    episodes = [KitchenEpisode.from_json(e) for e in record["episodes"]]
    return summarise(episodes, record["summary"].get("paper"))


def write_record(record: dict[str, Any], out: Path, label: str = "") -> str:
    """Write a column's record to ``out/<column>.json.xz`` and return its summary line."""
    from parl.eval.intervals import interval_text, rate_text
    from parl.eval.report import write_compressed

    s, name = record["summary"], record["column"]
    out.mkdir(parents=True, exist_ok=True)
    write_compressed(out / f"{name}.json.xz", record)
    median = "" if s["plan_ms_median"] is None else f", plan median {s['plan_ms_median']:.0f} ms"
    return (
        f"{name}: {label}success {rate_text(s['success_rate'])} [{interval_text(s['interval'])}]"
        f" ({s['successes']}/{s['tasks']}; paper {s['paper']}), outcomes {s['outcomes']}{median};"
        f" wrote {out / f'{name}.json.xz'}"
    )
