"""``parl eval``: closed-loop success (``run``), feasibility F1 (``f1``), tables (``report``),
search settings (``sweep``) and the causes of wrong choices (``diagnose``).

Search options left out mean the bundle's stored settings; a results directory defaults to one
under ``runs/``, so the committed tables under ``results/`` change only when ``--out`` names them.
Refusals (:class:`parl.errors.ParlError`) are printed as one line by the ``parl`` command.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from parl.eval.tasks import DEFAULT_TASKS, EVAL_SETTINGS, TEST_SEED

eval_app = typer.Typer(
    help="Evaluate BabyAI bundles: success rates in closed loop and feasibility F1.",
    no_args_is_help=True,
)

RESULTS = Path("runs/eval")
"""The default results directory (the committed tables are written only when ``--out`` says)."""

BeamOption = Annotated[int | None, typer.Option(help="beam width [default: the bundle's]")]
HorizonOption = Annotated[
    int | None, typer.Option(help="most abstract actions per plan [default: the bundle's]")
]
ThresholdOption = Annotated[
    float | None, typer.Option(help="accept threshold [default: the bundle's]")
]
ThreadsOption = Annotated[
    int | None, typer.Option(help="inference threads [default: the bundle's, else 1]")
]
DedupeOption = Annotated[
    bool | None,
    typer.Option(
        "--dedupe/--no-dedupe",
        help="merge beam nodes with the same feasibility signature [default: the bundle's]",
    ),
]
DistinctOption = Annotated[
    bool | None,
    typer.Option(
        "--distinct-actions/--no-distinct-actions",
        help="no plan names an abstract action twice [default: the bundle's]",
    ),
]
FloorOption = Annotated[
    float | None,
    typer.Option(
        help="no plan starts with an action scoring below this at the observed state"
        " [default: the bundle's]"
    ),
]
TransitionBatchOption = Annotated[
    int | None,
    typer.Option(
        help="most states per transition call (a snapped transition prefers about 2)"
        " [default: the bundle's]"
    ),
]
OpenLoopOption = Annotated[
    bool,
    typer.Option(
        "--open-loop",
        help="execute the first plan without replanning (the paper's ablation);"
        " writes open-loop-SETTING.json",
    ),
]
RevisitMaskOption = Annotated[
    bool,
    typer.Option(
        help="closed loop: at a state seen before, also mask the actions executed from it before"
    ),
]


def _print_summary(name: str, s: dict[str, Any], mode: str) -> None:
    from parl.eval.intervals import interval_text, rate_text

    t, ref = s["planning_time"], s["reference_time"]
    kinds = ", ".join(f"{k}: {v}" for k, v in s["failure_kinds"].items() if v) or "none"
    line = (
        f"{name} ({mode}): success {rate_text(s['success_rate'])} (95% CI"
        f" {interval_text(s['success_ci'])}, {s['successes']}/{s['tasks']}, paper"
        f" {rate_text(s['paper'])}); failures {kinds}; repeated-action first plans"
        f" {rate_text(s['repeated_action_share'])}, infeasible executed"
        f" {rate_text(s['infeasible_share'])}, unaccepted plans {rate_text(s['unaccepted_share'])};"
        f" planning median {t['median_ms']:.1f} ms, p95 {t['p95_ms']:.1f} ms over {t['count']}"
        " steps"
    )
    step = s.get("step_time", {})
    if step.get("count"):
        line += f"; planning plus execution median {step['median_ms']:.1f} ms"
    if ref["count"]:
        line += (
            f"; reference median {ref['median_ms']:.1f} ms, p95 {ref['p95_ms']:.1f} ms,"
            f" identical {s['reference_identical']}/{s['reference_compared']}"
        )
    typer.echo(line)


@eval_app.command("run")
def run_command(
    bundle: Annotated[
        Path | None, typer.Argument(help="a BabyAI bundle directory (omit with --oracle)")
    ] = None,
    setting: Annotated[
        list[str] | None,
        typer.Option("--setting", "-s", help=f"one of {', '.join(EVAL_SETTINGS)} (repeatable)"),
    ] = None,
    tasks: Annotated[int, typer.Option(help="test tasks per setting")] = DEFAULT_TASKS,
    seed: Annotated[int, typer.Option(help="task i uses seed + i")] = TEST_SEED,
    open_loop: OpenLoopOption = False,
    beam: BeamOption = None,
    horizon: HorizonOption = None,
    threshold: ThresholdOption = None,
    max_batch: Annotated[
        int | None, typer.Option(help="most pairs per feasibility call [default: the bundle's]")
    ] = None,
    transition_batch: TransitionBatchOption = None,
    threads: ThreadsOption = None,
    dedupe: DedupeOption = None,
    distinct_actions: DistinctOption = None,
    first_action_floor: FloorOption = None,
    reference: Annotated[
        bool, typer.Option(help="also run the numpy reference planner and compare plans")
    ] = False,
    reference_tasks: Annotated[
        int | None, typer.Option(help="compare with the reference on the first N tasks only")
    ] = None,
    oracle: Annotated[
        bool, typer.Option(help="plan with the symbolic oracle instead (validates the harness)")
    ] = False,
    envs: Annotated[
        int,
        typer.Option(
            help="environments run side by side, all replanned in one batched call (same episodes)"
        ),
    ] = 1,
    policy: Annotated[
        str | None,
        typer.Option(
            help="execute abstract actions with this learned low-level policy (a policy bundle,"
            " or a shipped model whose bundle ships one) instead of the oracle controller"
        ),
    ] = None,
    revisit_mask: RevisitMaskOption = True,
    out: Annotated[Path, typer.Option(help="results directory")] = RESULTS,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """Success of a bundle on test tasks, with or without replanning; writes JSON, Markdown and
    a chart."""
    from parl.errors import InputError
    from parl.eval.harness import MODES, evaluate_bundle, evaluate_setting
    from parl.eval.report import write_setting, write_summary
    from parl.planning.sources import OracleSource

    names = setting or list(EVAL_SETTINGS)
    executor = None
    if policy is not None:
        from parl.policies.runtime import PolicyExecutor, resolve_policy

        executor = PolicyExecutor(resolve_policy(policy), name=str(policy))
    if oracle:
        results = [
            evaluate_setting(
                name,
                OracleSource(),
                num_tasks=tasks,
                seed=seed,
                source_name="oracle",
                replan=not open_loop,
                progress=progress,
                executor=executor,
                revisit_mask=revisit_mask,
            )
            for name in names
        ]
    elif bundle is None:
        raise InputError("give a bundle directory, or --oracle")
    else:
        search = {
            "beam_width": beam,
            "horizon": horizon,
            "max_batch": max_batch,
            "transition_batch": transition_batch,
            "accept_threshold": threshold,
            "dedupe": dedupe,
            "distinct_actions": distinct_actions,
            "first_action_floor": first_action_floor,
        }
        results = evaluate_bundle(
            bundle,
            names,
            num_tasks=tasks,
            seed=seed,
            search=search,
            threads=threads,
            reference=reference,
            reference_tasks=reference_tasks,
            replan=not open_loop,
            progress=progress,
            envs=envs,
            executor=executor,
            revisit_mask=revisit_mask,
        )
    for r in results:
        path = write_setting(r, out)
        _print_summary(r.setting.name, r.summary(), MODES[r.replan])
        typer.echo(f"  wrote {path}")
    paths = write_summary(out)
    typer.echo("  " + ", ".join(str(p) for p in paths.values()))


@eval_app.command("f1")
def f1_command(
    bundle: Annotated[Path, typer.Argument(help="a bundle directory or a shipped model's name")],
    dataset: Annotated[
        Path, typer.Argument(help="a dataset (or one shard file) of held-out trajectories")
    ],
    name: Annotated[str, typer.Option(help="the row's name (and file f1-NAME.json)")] = "",
    setting: Annotated[
        str | None, typer.Option(help="the evaluated setting the data belongs to (for the table)")
    ] = None,
    part: Annotated[str | None, typer.Option(help="train or test (for the table)")] = None,
    limit: Annotated[int | None, typer.Option(help="at most N trajectories")] = None,
    max_offset: Annotated[int, typer.Option(help="columns k .. k+N")] = 5,
    threshold: Annotated[
        float, typer.Option(help="feasible when the probability is >= this")
    ] = 0.5,
    out: Annotated[
        Path | None, typer.Option(help="results directory to add f1-NAME.json to")
    ] = None,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """Feasibility F1 from s_k along the recorded actions, at offsets k .. k+5."""
    from parl.errors import InputError
    from parl.eval.f1 import bundle_f1
    from parl.eval.report import f1_markdown, write_summary
    from parl.eval.tasks import eval_setting

    if setting is not None:
        eval_setting(setting)
    if part not in (None, "train", "test"):
        raise InputError(f"--part is train or test, not {part!r}")
    label = name or (f"{setting}-{part}" if setting and part else dataset.name)
    table = bundle_f1(
        str(bundle),
        str(dataset),
        name=label,
        limit=limit,
        max_offset=max_offset,
        threshold=threshold,
        progress=progress,
    )
    table.update(setting=setting, part=part)
    typer.echo(f1_markdown(table))
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"f1-{label}.json"
        path.write_text(json.dumps(table, indent=1))
        write_summary(out)
        typer.echo(f"wrote {path}")


@eval_app.command("ranking")
def ranking_command(
    bundle: Annotated[Path, typer.Argument(help="a kitchen bundle or a shipped model's name")],
    dataset: Annotated[Path, typer.Argument(help="a kitchen dataset (or one shard file)")],
    name: Annotated[str, typer.Option(help="the row's name (and file ranking-NAME.json)")] = "",
    limit: Annotated[int | None, typer.Option(help="at most N demonstrations")] = 100,
    max_offset: Annotated[int, typer.Option(help="offsets 0 .. N along the demonstrations")] = 3,
    out: Annotated[
        Path | None, typer.Option(help="directory to write ranking-NAME.json to")
    ] = None,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """How well the model orders all actions: top-k recall, top-1 and AUC against the labels."""
    from parl.eval.ranking import bundle_ranking

    label = name or dataset.name
    table = bundle_ranking(
        str(bundle), str(dataset), name=label, limit=limit, max_offset=max_offset,
        progress=progress,
    )  # fmt: skip
    typer.echo("| offset | states | top-k recall | top-1 | AUC |\n|---|---|---|---|---|")
    for row in [*table["offsets"], {"offset": "all", **table["all"]}]:
        cells = [
            "-" if row[k] is None else f"{row[k]:.3f}" for k in ("top_k_recall", "top_1", "auc")
        ]
        typer.echo(f"| {row['offset']} | {row['states']} | " + " | ".join(cells) + " |")
    if out is not None:
        from parl.eval.report import _write

        out.mkdir(parents=True, exist_ok=True)
        path = _write(out / f"ranking-{label}.json", json.dumps(table, indent=1))
        typer.echo(f"wrote {path}")


@eval_app.command("report")
def report_command(
    out: Annotated[Path, typer.Argument(help="results directory")] = RESULTS,
) -> None:
    """Rebuild summary.json, results.md and success.png from a results directory."""
    from parl.eval.report import write_summary

    for p in write_summary(out).values():
        typer.echo(str(p))


def _numbers(text: str | None, kind: type) -> list | None:
    """``"8,16"`` -> ``[8, 16]``; ``None`` stays ``None`` (the bundle's value)."""
    if text is None:
        return None
    try:
        return [kind(x) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        from parl.errors import InputError

        raise InputError(f"not a comma-separated list of {kind.__name__}s: {text!r}") from exc


@eval_app.command("sweep")
def sweep_command(
    bundle: Annotated[Path, typer.Argument(help="a BabyAI bundle directory")],
    setting: Annotated[str, typer.Option("--setting", "-s", help="the setting to sweep")],
    beams: Annotated[
        str | None, typer.Option(help="beam widths, comma-separated [default: the bundle's]")
    ] = None,
    horizons: Annotated[
        str | None, typer.Option(help="horizons, comma-separated [default: the bundle's]")
    ] = None,
    thresholds: Annotated[
        str | None,
        typer.Option(help="accept thresholds, comma-separated [default: the bundle's]"),
    ] = None,
    floors: Annotated[
        str | None,
        typer.Option(help="first-action floors, comma-separated [default: the bundle's]"),
    ] = None,
    tasks: Annotated[int, typer.Option(help="validation tasks per point")] = 50,
    seed: Annotated[int | None, typer.Option(help="first validation seed")] = None,
    open_loop: OpenLoopOption = False,
    revisit_mask: RevisitMaskOption = True,
    threads: ThreadsOption = None,
    dedupe: DedupeOption = None,
    distinct_actions: DistinctOption = None,
    transition_batch: TransitionBatchOption = None,
    out: Annotated[Path | None, typer.Option(help="JSON file to append the rows to")] = None,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """Success and planning time over a grid of search settings, on validation tasks."""
    from parl.eval.sweep import sweep, sweep_markdown
    from parl.eval.tasks import VALIDATION_SEED

    rows = sweep(
        bundle,
        setting,
        beams=_numbers(beams, int),
        horizons=_numbers(horizons, int),
        thresholds=_numbers(thresholds, float),
        floors=_numbers(floors, float),
        num_tasks=tasks,
        seed=VALIDATION_SEED if seed is None else seed,
        threads=threads,
        dedupe=dedupe,
        distinct_actions=distinct_actions,
        transition_batch=transition_batch,
        replan=not open_loop,
        revisit_mask=revisit_mask,
        progress=progress,
    )
    for r in rows:
        r["bundle"] = str(bundle)
    typer.echo(sweep_markdown(rows))
    if out is not None:
        old = json.loads(out.read_text()) if out.is_file() else []
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(old + rows, indent=1))


@eval_app.command("diagnose")
def diagnose_command(
    bundle: Annotated[Path, typer.Argument(help="a BabyAI bundle directory")],
    setting: Annotated[str, typer.Option("--setting", "-s", help="the setting to diagnose")],
    tasks: Annotated[int, typer.Option(help="validation tasks")] = 40,
    seed: Annotated[int | None, typer.Option(help="first validation seed")] = None,
    beam: BeamOption = None,
    horizon: HorizonOption = None,
    threshold: ThresholdOption = None,
    dedupe: DedupeOption = None,
    threads: ThreadsOption = None,
    out: Annotated[Path | None, typer.Option(help="JSON file for every step's view")] = None,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """Classify the closed loop's wrong choices: search miss, or which model error."""
    from parl.eval.diagnose import diagnose, diagnosis_markdown

    result = diagnose(
        bundle,
        setting,
        num_tasks=tasks,
        seed=seed,
        beam_width=beam,
        horizon=horizon,
        accept_threshold=threshold,
        dedupe=dedupe,
        threads=threads,
        progress=progress,
    )
    typer.echo(diagnosis_markdown(result))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=1))
        typer.echo(f"wrote {out}")


@eval_app.command("kitchen")
def kitchen_command(
    bundle: Annotated[str, typer.Argument(help="kitchen bundle directory or shipped name")],
    column: Annotated[
        list[str],
        typer.Option("--column", "-c", help="Table 2 column(s), e.g. sink-new-environment"),
    ],
    tasks: Annotated[int, typer.Option(help="tasks per column")] = 200,
    seed: Annotated[int | None, typer.Option(help="first seed [default: the test seeds]")] = None,
    validation: Annotated[
        bool, typer.Option(help="run on the validation seeds instead of the test seeds")
    ] = False,
    beam: BeamOption = None,
    horizon: HorizonOption = None,
    threshold: ThresholdOption = None,
    oracle: Annotated[
        bool, typer.Option(help="plan with the symbolic oracle instead (validates the harness)")
    ] = False,
    selector: Annotated[
        str,
        typer.Option(
            help="who grounds each action: 'oracle' (the true scene), 'learned' (the bundle's"
            " selector/) or a selector bundle directory"
        ),
    ] = "oracle",
    out: Annotated[Path, typer.Option(help="results directory")] = Path("runs/eval/kitchen"),
    gifs: Annotated[int, typer.Option(help="write the first N episodes as GIFs")] = 0,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """Closed-loop success on the kitchens' Table 2 columns (replanning after every action)."""
    from parl.eval.kitchen import TEST_SEED as KITCHEN_TEST
    from parl.eval.kitchen import VALIDATION_SEED, evaluate_column, write_record

    first = seed if seed is not None else (VALIDATION_SEED if validation else KITCHEN_TEST)
    given = {"beam_width": beam, "horizon": horizon, "accept_threshold": threshold}
    settings = {k: v for k, v in given.items() if v is not None}
    out.mkdir(parents=True, exist_ok=True)
    for name in column:
        record = evaluate_column(
            bundle, name, tasks, first, oracle, progress, gifs=gifs, gif_dir=out,
            selector=selector, **settings,
        )  # fmt: skip
        typer.echo(write_record(record, out))
