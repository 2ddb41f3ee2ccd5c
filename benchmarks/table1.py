"""Table 1 of the paper, complete, from the row directories under ``results/babyai``.

    python benchmarks/table1.py [results/babyai]

Every row reads the ``summary.json`` that ``parl eval run ... --out DIR`` (our rows) or
``parl baselines eval ... --out DIR`` (the baselines) wrote, and the script writes
``table1.md``, ``table1.json`` and ``table1.png`` beside them: success with its 95% Wilson
interval and the number of test tasks per column, the paper's figure, and each row's supervision.
Where a row's bundles can be opened, their declared supervision must match the row's (a mismatch
is an error, not a relabelled row). A row whose directory is missing prints "not run".
"""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from parl.bundle import load_bundle
from parl.errors import ParlError
from parl.eval.tasks import EVAL_SETTINGS

SUPERVISION = (
    "Supervision: (a) segmented demonstrations and failure trajectories; (b) simulator-queried"
    " labels (every action's outcome from visited states; for the low-level policy, done for"
    " actions the rules find infeasible at the demonstrations' states); (c) privileged reachability"
    " targets (ablation only); reward: the environment's sparse reward on training tasks (A2C)."
)


@dataclass(frozen=True)
class Row:
    """One row: its label, its directory under the root, the mode it reads, its supervision."""

    label: str
    directory: str
    mode: str  # "settings" (with replanning / closed loop) or "open_loop"
    supervision: str
    paper: tuple[float | None, ...] | None = None  # per column, in EVAL_SETTINGS order
    check: str | None = None  # the label the row's bundles must declare (None: not checked)
    revisit_mask: bool | None = True  # our loop's revisit masks (open loop: off; None: baseline)
    paper_row: str = ""  # the paper's row its figures are from, where not the same label


HIGH_LOW = Row(
    "Ours (high + low)", "high-low", "settings", "(a)+(b)", (0.45, 0.39, 0.52, 0.27), "(a)+(b)"
)
HIGH_ONLY = Row(
    "Ours (high only)", "headline", "settings", "(a)+(b)", (0.87, 0.89, 0.94, 0.91), "(a)+(b)"
)


def baseline(label: str, name: str, supervision: str, paper: tuple[float, ...]) -> Row:
    """A baseline's row (``baselines/<name>``): its own loop, no revisit masks to check."""
    return Row(label, f"baselines/{name}", "settings", supervision, paper, revisit_mask=None)


def without_revisit_masks(row: Row, directory: str) -> Row:
    """``row`` measured without revisit masks, in ``directory``, against the same paper figures."""
    label = f"{row.label}, without revisit masks"
    return replace(row, label=label, directory=directory, revisit_mask=False, paper_row=row.label)


ROWS = (
    baseline("End-to-End BC", "end-to-end-bc", "(a)", (0.0,) * 4),
    baseline("End-to-End A2C", "end-to-end-a2c", "reward", (0.0,) * 4),
    HIGH_LOW,
    baseline("High-Level BC", "high-level-bc", "(a)", (0.0,) * 4),
    baseline("High-Level A2C", "high-level-a2c", "reward", (0.27, 0.0, 0.44, 0.0)),
    HIGH_ONLY,
    Row(
        "Ours (high only), without replanning",
        "headline",
        "open_loop",
        "(a)+(b)",
        (None, 0.65, None, None),
        "(a)+(b)",
        revisit_mask=False,
    ),
    without_revisit_masks(HIGH_LOW, "high-low-without-revisit-masks"),
    without_revisit_masks(HIGH_ONLY, "without-revisit-masks"),
    Row("Ours (high only), demonstrations only", "demonstrations-only", "settings", "(a)"),
    Row(
        "Ours (high only), demonstrations only, without replanning",
        "demonstrations-only",
        "open_loop",
        "(a)",
        revisit_mask=False,
    ),
    Row(
        "Ablation: reachability targets",
        "reach-targets",
        "settings",
        "(a)+(b)+(c)",
        None,
        "(a)+(b)+(c)",
    ),
    Row(
        "Ablation: reachability targets, without replanning",
        "reach-targets",
        "open_loop",
        "(a)+(b)+(c)",
        None,
        "(a)+(b)+(c)",
        revisit_mask=False,
    ),
)

#: The rows drawn in the chart (the paper's six).
CHARTED = ROWS[:6]


def _entries(root: Path, row: Row) -> list[dict[str, Any] | None]:
    path = root / row.directory / "summary.json"
    if not path.is_file():
        return [None] * len(EVAL_SETTINGS)
    found = json.loads(path.read_text()).get(row.mode, {})
    entries = [found.get(name) for name in EVAL_SETTINGS]
    for e in entries:
        if row.revisit_mask is None or e is None:
            continue
        if bool(e.get("revisit_mask", False)) != row.revisit_mask:
            raise SystemExit(
                f"{row.label}: {path} has revisit_mask = {e.get('revisit_mask', False)},"
                f" the row expects {row.revisit_mask}"
            )
    if row.check is not None:
        for e in entries:
            source = (e or {}).get("source", "")
            if not source.startswith("bundle "):
                continue
            try:
                declared = load_bundle(source.removeprefix("bundle ")).manifest.get(
                    "supervision", {}
                )
            except ParlError:
                continue  # a bundle that lives elsewhere (runs/ of another machine)
            label = declared.get("label")
            if label is not None and label != row.check:
                raise SystemExit(f"{row.label}: {source} declares {label}, not {row.check}")
    return entries


def _cell(entry: dict[str, Any] | None) -> str:
    if entry is None:
        return "not run"
    lo, hi = entry["success_ci"]
    return f"{entry['success_rate']:.3f} [{lo:.3f}, {hi:.3f}] (n={entry['tasks']})"


def build(root: Path) -> dict[str, Any]:
    """The table as data: every row's cells, the paper's figures, and each row's extras."""
    rows = []
    for row in ROWS:
        entries = _entries(root, row)
        rows.append(
            {
                "label": row.label,
                "directory": row.directory,
                "mode": row.mode,
                "supervision": row.supervision,
                "paper": list(row.paper) if row.paper else None,
                "paper_row": row.paper_row or row.label,
                "cells": {
                    name: None
                    if e is None
                    else {
                        "success_rate": e["success_rate"],
                        "success_ci": e["success_ci"],
                        "successes": e["successes"],
                        "tasks": e["tasks"],
                        **{
                            k: e[k]
                            for k in ("repeated_action_share", "infeasible_share", "failure_kinds")
                            if k in e
                        },
                        **(
                            {"step_median_ms": e["step_time"]["median_ms"]}
                            if e.get("step_time", {}).get("count")
                            else {}
                        ),
                    }
                    for name, e in zip(EVAL_SETTINGS, entries, strict=True)
                },
            }
        )
    return {"columns": {n: s.title for n, s in EVAL_SETTINGS.items()}, "rows": rows}


def markdown(table: dict[str, Any]) -> str:
    names = list(table["columns"])
    head = "| Row | Supervision | " + " | ".join(table["columns"].values()) + " |"
    lines = [head, "|" + "---|" * (2 + len(names))]
    for row in table["rows"]:
        cells = [_cell(row["cells"][n]) for n in names]
        lines.append(f"| {row['label']} | {row['supervision']} | " + " | ".join(cells) + " |")
        if row["paper"]:
            paper = ["" if p is None else f"{p:.2f}" for p in row["paper"]]
            lines.append(f"| *paper: {row['paper_row']}* | | " + " | ".join(paper) + " |")
    return "\n".join(
        [
            "# Table 1 (BabyAI)",
            "",
            "Success [95% Wilson interval] (number of test tasks), each row under its paper"
            " figure's row in italics. High-only rows execute abstract actions with the oracle"
            " controller; high + low with the learned low-level policy. Our closed loop: a failed"
            " action is masked at the next root, and so are the actions executed before from a"
            " state the episode comes back to (revisit masks), except in the rows without"
            " them. " + SUPERVISION,
            "",
            *lines,
            "",
        ]
    )


def chart(table: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from parl.eval.report import save_chart

    names = list(table["columns"])
    rows = [r for r in table["rows"] if r["label"] in {c.label for c in CHARTED}]
    width = 0.8 / len(rows)
    fig, ax = plt.subplots(figsize=(10, 4))
    x = np.arange(len(names))
    for i, row in enumerate(rows):
        rates = [row["cells"][n]["success_rate"] if row["cells"][n] else 0.0 for n in names]
        err = [
            [r - row["cells"][n]["success_ci"][0], row["cells"][n]["success_ci"][1] - r]
            if row["cells"][n]
            else [0.0, 0.0]
            for n, r in zip(names, rates, strict=True)
        ]
        pos = x - 0.4 + width * (i + 0.5)
        ax.bar(pos, rates, width, yerr=np.array(err).T, capsize=2, label=row["label"])
        if row["paper"]:
            ax.scatter(pos, row["paper"], marker="_", color="black", s=80, zorder=3)
    ax.set_xticks(x, [table["columns"][n] for n in names], fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success (95% Wilson interval); black: paper")
    ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.12))
    fig.tight_layout()
    save_chart(fig, path)
    plt.close(fig)


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path, nargs="?", default=Path("results/babyai"))
    args = parser.parse_args()
    table = build(args.root)
    text = markdown(table)
    _write(args.root / "table1.md", text)
    _write(args.root / "table1.json", json.dumps(table, indent=1) + "\n")
    chart(table, args.root / "table1.png")
    print(text)


if __name__ == "__main__":
    main()
