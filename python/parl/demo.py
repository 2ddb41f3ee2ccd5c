"""``parl demo``: plan a test scene with a shipped model and record the episode.

A kitchen model (``kitchen/sink``, ``kitchen/all-objects``) runs one Table 2 test task in the
PyBullet kitchen (:func:`run_kitchen_demo`): each frame shows the current plan and outlines the
object or location its first action acts on. A BabyAI model:

Generates a test task of the model's setting (Key-Door by default: its goal needs at least 5
abstract actions), plans with the Rust planner at the search settings the bundle stores,
executes in closed loop with the oracle controller, or with the learned low-level policy the
model ships (``--learned-policy``) or another policy bundle (``--policy``), replanning after
every abstract action; prints each plan with its scores, and writes a GIF of the episode with the
current abstract action drawn on each frame.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from parl.bundle import Bundle, load_bundle
from parl.errors import InputError
from parl.eval.tasks import TEST_SEED
from parl.planning.closed_loop import Episode, Step
from parl.planning.sources import Proposal


def _plan_lines(step_no: int, proposal: Proposal) -> list[str]:
    head = (
        f"plan {step_no}: score {proposal.score:.3f}"
        f" ({'accepted' if proposal.accepted else 'below threshold'},"
        f" {1000 * proposal.seconds:.1f} ms)"
    )
    rows = [
        f"  {i}. {a}  feasibility {s:.3f}"
        for i, (a, s) in enumerate(zip(proposal.actions, proposal.scores, strict=True), 1)
    ]
    return [head, *rows]


def demo_setting(model: str | Path, bundle: Bundle) -> str:
    """The evaluation setting to demo a model on: a shipped model's own (``babyai/<setting>``),
    else the one its training data was collected for (the red key withheld: the red-key split)."""
    from parl.eval.tasks import EVAL_SETTINGS

    name = str(model)
    if name.startswith("babyai/") and name[len("babyai/") :] in EVAL_SETTINGS:
        return name[len("babyai/") :]
    collection = bundle.manifest.get("data", {}).get("collection", {})
    setting = collection.get("setting", "key-door")
    withheld = collection.get("options", {}).get("withhold", [])
    if setting == "all-objects" and withheld:
        return "all-objects-red-key"
    return setting if setting in EVAL_SETTINGS else "key-door"


def run_demo(
    model: str | Path | None = None,
    out: str | Path = "parl-demo.gif",
    seed: int | None = None,
    setting: str | None = None,
    tile_size: int = 24,
    echo=print,
    policy: str | Path | None = None,
    revisit_mask: bool | None = None,
    **overrides: Any,
) -> tuple[Episode, Path]:
    """Run one closed-loop episode of ``model`` (a shipped name or a bundle directory; default
    :data:`DEFAULT_MODEL`) on a test task of ``setting`` and write its GIF; keyword
    ``overrides`` change single search settings; ``policy`` (a policy bundle, or a model name
    whose bundle ships one) executes the abstract actions instead of the oracle controller;
    ``revisit_mask`` (BabyAI only; ``None``: on): see :mod:`parl.planning.closed_loop`. Returns
    the episode and the GIF's path."""
    from dataclasses import replace

    import parl
    from parl.eval.frames import FrameRecorder, write_gif
    from parl.eval.harness import check_bundle
    from parl.eval.tasks import eval_setting
    from parl.models.shipped import DEFAULT_MODEL, resolve_bundle
    from parl.planning.closed_loop import run_episode
    from parl.planning.sources import BundleSource

    model = DEFAULT_MODEL if model is None else model
    path = resolve_bundle(model)
    bundle = load_bundle(path)
    if bundle.manifest.get("domain") == "kitchen":
        if revisit_mask:
            raise InputError("revisit masks are a BabyAI closed-loop option, not the kitchen's")
        return run_kitchen_demo(model, out, seed, setting, echo, learned=policy is not None)
    check_bundle(bundle)
    seed = TEST_SEED if seed is None else seed
    column = eval_setting(setting or demo_setting(model, bundle))
    planner = parl.load(path)
    source = BundleSource(planner, replace(planner.settings, **overrides))
    env = FrameRecorder(column.make_env(render_mode="rgb_array"), tile_size)
    env.caption = [f"{column.title} test task", "planning..."]
    steps: list[Step] = []

    echo(f"high level: the planner {model}")  # another setting's tasks are allowed: say whose

    def on_step(step: Step, proposal: Proposal) -> None:
        mission = env.unwrapped.mission
        if not steps:
            echo(f"{column.title} test task (seed {seed}): {mission!r}")
        steps.append(step)
        echo("\n".join(_plan_lines(len(steps), proposal)))
        env.caption = [
            f"{mission}   [plan {len(steps)}, step {len(env.frames) - 1}]",
            f"now: {step.action}  (feasibility {proposal.scores[0]:.2f})",
        ]

    executor = None
    if policy is not None:
        from parl.policies.runtime import PolicyExecutor, resolve_policy

        executor = PolicyExecutor(resolve_policy(policy), name=str(policy))
        echo(f"low level: the learned policy {executor.policy.path}")
    revisit = revisit_mask is not False
    episode = run_episode(
        env, seed, source, on_step=on_step, executor=executor, revisit_mask=revisit
    )
    verdict = "success" if episode.success else f"failure ({episode.failure}, {episode.end})"
    env.caption = [env.unwrapped.mission, f"{verdict} after {episode.steps} steps"]
    env.snapshot()
    echo(f"{verdict}: {episode.steps} low-level steps, {len(episode.trace)} plans")
    gif = write_gif(env.frames, out)
    echo(f"wrote {gif} ({len(env.frames)} frames)")
    return episode, gif


#: The Table 2 column a shipped kitchen model demos on by default.
KITCHEN_COLUMNS = {"kitchen/sink": "sink-new-environment"}


def run_kitchen_demo(
    model: str | Path,
    out: str | Path = "parl-demo.gif",
    seed: int | None = None,
    column: str | None = None,
    echo=print,
    learned: bool = False,
) -> tuple[Any, Path]:
    """One closed-loop episode of a kitchen ``model`` on a test task of ``column`` (a Sink
    task by default), executed by the model's learned selector when ``learned`` (else the
    oracle's grounding), written as a GIF; returns the episode and the GIF's path."""
    import parl
    from parl.eval import kitchen
    from parl.eval.frames import write_gif
    from parl.policies.selector_bundle import load_selector

    col = kitchen.column(column or KITCHEN_COLUMNS.get(str(model), "sink-new-environment"))
    seed = kitchen.TEST_SEED if seed is None else seed
    select = kitchen.learned_selector(load_selector(model)) if learned else None
    env = col.make_env()
    frames: list[Any] = []
    try:
        propose = kitchen.planner_proposer(parl.load(model))
        episode = kitchen.run_episode(env, propose, seed, frames, select)
    finally:
        env.close()
    echo(f"{col.name} test task (seed {seed}): {episode.mission!r}")
    for i, step in enumerate(episode.steps, 1):
        done = f" (as {step.executed})" if step.executed and step.executed != step.action else ""
        verdict = "ok" if step.feasible else f"failed: {step.reason}"
        echo(f"plan {i} ({step.score:.3f}, {step.plan_ms:.0f} ms): {' '.join(step.plan)}")
        echo(f"  executed {step.action}{done}: {verdict}")
    echo(f"{episode.outcome} after {len(episode.steps)} actions")
    gif = write_gif(frames, out, fps=1.0, hold=2)
    echo(f"wrote {gif} ({len(frames)} frames)")
    return episode, gif


def demo_command(
    out: Annotated[Path, typer.Option(help="the GIF to write")] = Path("parl-demo.gif"),
    model: Annotated[
        str,
        typer.Option(
            "--model",
            "--bundle",
            help="a shipped model (babyai/key-door, babyai/all-objects, babyai/two-corridors,"
            " babyai/all-objects-red-key, kitchen/sink, kitchen/all-objects) or a bundle"
            " directory",
        ),
    ] = "babyai/key-door",
    setting: Annotated[
        str | None,
        typer.Option(help="the test setting, or a kitchen's Table 2 column (default: the model's)"),
    ] = None,
    seed: Annotated[
        int | None, typer.Option(help="the test task's seed [default: the domain's first]")
    ] = None,
    beam: Annotated[int | None, typer.Option(help="beam width (default: stored)")] = None,
    threshold: Annotated[
        float | None, typer.Option(help="accept threshold (default: stored)")
    ] = None,
    learned_policy: Annotated[
        bool,
        typer.Option(
            "--learned-policy",
            help="execute abstract actions with the model's shipped low-level policy (a"
            " kitchen model: its learned selector)",
        ),
    ] = False,
    policy: Annotated[
        Path | None, typer.Option(help="execute abstract actions with this policy bundle")
    ] = None,
    revisit_mask: Annotated[
        bool | None,
        typer.Option(
            "--revisit-mask/--no-revisit-mask",
            help="BabyAI: at a state seen before, mask the actions executed from it before"
            " [default: on]",
        ),
    ] = None,
) -> None:
    """Plan a test scene in closed loop, print the plans, write a GIF of the episode."""
    overrides: dict[str, Any] = {}
    if beam is not None:
        overrides["beam_width"] = beam
    if threshold is not None:
        overrides["accept_threshold"] = threshold
    chosen = policy if policy is not None else (model if learned_policy else None)
    run_demo(
        model, out, seed, setting, echo=typer.echo, policy=chosen, revisit_mask=revisit_mask,
        **overrides,
    )  # fmt: skip
