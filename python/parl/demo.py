"""``parl demo``: plan a Key-Door test scene with the packaged bundle and record the episode.

Generates a Key-Door task of the longer-steps test split (the goal needs at least 5 abstract
actions), plans with the Rust planner, executes in closed loop with the oracle controller
(replanning after every abstract action), prints each plan with its scores, and writes a GIF of
the episode with the current abstract action drawn on each frame.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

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


def run_demo(
    bundle: str | Path | None = None,
    out: str | Path = "parl-demo.gif",
    seed: int = TEST_SEED,
    beam_width: int = 8,
    horizon: int = 8,
    threshold: float = 0.99,
    tile_size: int = 24,
    echo=print,
) -> tuple[Episode, Path]:
    """Run one closed-loop Key-Door episode and write its GIF; returns the episode and path."""
    import parl
    from parl.bundle import load_bundle
    from parl.eval.frames import FrameRecorder, write_gif
    from parl.eval.harness import check_bundle
    from parl.eval.tasks import eval_setting
    from parl.models.shipped import DEFAULT_MODEL, resolve_bundle
    from parl.planner import SearchSettings
    from parl.planning.closed_loop import run_episode
    from parl.planning.sources import BundleSource

    path = resolve_bundle(DEFAULT_MODEL if bundle is None else bundle)
    check_bundle(load_bundle(path))
    settings = SearchSettings(beam_width=beam_width, horizon=horizon, accept_threshold=threshold)
    source = BundleSource(parl.load(path, settings=settings), settings)
    env = FrameRecorder(eval_setting("key-door").make_env(render_mode="rgb_array"), tile_size)
    env.caption = ["Key-Door test task", "planning..."]
    steps: list[Step] = []

    def on_step(step: Step, proposal: Proposal) -> None:
        mission = env.unwrapped.mission
        if not steps:
            echo(f"Key-Door test task (seed {seed}): {mission!r}")
        steps.append(step)
        echo("\n".join(_plan_lines(len(steps), proposal)))
        env.caption = [
            f"{mission}   [plan {len(steps)}, step {len(env.frames) - 1}]",
            f"now: {step.action}  (feasibility {proposal.scores[0]:.2f})",
        ]

    episode = run_episode(env, seed, source, on_step=on_step)
    verdict = "success" if episode.success else f"failure ({episode.failure}, {episode.end})"
    env.caption = [env.unwrapped.mission, f"{verdict} after {episode.steps} steps"]
    env.snapshot()
    echo(f"{verdict}: {episode.steps} low-level steps, {len(episode.trace)} plans")
    gif = write_gif(env.frames, out)
    echo(f"wrote {gif} ({len(env.frames)} frames)")
    return episode, gif


def demo_command(
    out: Annotated[Path, typer.Option(help="the GIF to write")] = Path("parl-demo.gif"),
    bundle: Annotated[
        Path | None, typer.Option(help="a BabyAI bundle (default: the packaged Key-Door one)")
    ] = None,
    seed: Annotated[int, typer.Option(help="the test task's seed")] = TEST_SEED,
    beam: Annotated[int, typer.Option(help="beam width")] = 8,
    horizon: Annotated[int, typer.Option(help="most abstract actions per plan")] = 8,
    threshold: Annotated[float, typer.Option(help="accept threshold")] = 0.99,
) -> None:
    """Plan a Key-Door test scene in closed loop, print the plans, write a GIF of the episode."""
    run_demo(bundle, out, seed, beam, horizon, threshold, echo=typer.echo)
