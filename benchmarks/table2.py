"""Table 2 of the paper (the kitchens) and the F1 table's kitchen rows, from ``results/kitchen``.

    python benchmarks/table2.py [results/kitchen]

Reads the column files that ``parl eval kitchen ... --out results/kitchen/ours`` and ``parl
baselines eval-gcbc ... --out results/kitchen/gcbc`` wrote, and the F1 files of ``parl eval f1
... --out results/kitchen/f1``; writes ``table2.md``, ``table2.json`` and ``table2.png`` beside
them: success with its 95% Wilson interval and the number of test tasks per column, the paper's
figure, each row's supervision, and the F1 rows (k .. k+5). A missing file prints "not run".
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from parl.eval.kitchen import COLUMNS, record_summary
from parl.eval.report import read_setting

#: (label, results directory, the paper's figure): ours with the oracle selector (the env grounds
#: each action in the true scene) and with the learned one (the paper's 3-D low-level policy).
ROWS = (
    ("Goal-Conditioned BC", "gcbc", "paper_gcbc"),
    ("Ours, oracle selector", "ours", "paper"),
    ("Ours, learned selector", "ours-learned-selector", "paper"),
)
#: (setting, generalisation, test file, train file): one training set serves both All-Objects
#: splits (the paper's training side of both), so the two rows share their train F1.
F1_ROWS = (
    ("All-Objects", "New Env.", "all-objects-new-environment", "all-objects-new-environment"),
    ("Sink", "New Env.", "sink-new-environment", "sink-new-environment"),
    ("All-Objects", "New Concept Comb.", "all-objects-novel-combination",
     "all-objects-new-environment"),
)  # fmt: skip
SUPERVISION = (
    "Supervision: GC-BC (a) demonstrations; ours (a) demonstrations and failure trajectories and"
    " (b) the simulator's outcome of every action in each visited state; the learned selector (a),"
    " its targets read off the demonstrations' clouds. No colour, category or location labels."
)


def _read(path: Path) -> dict[str, Any] | None:
    return read_setting(path) if path.exists() else None


def _column(path: Path) -> dict[str, Any] | None:
    """A column's record with its summary recomputed from the episodes."""
    record = _read(path)
    return None if record is None else {**record, "summary": record_summary(record)}


def build(root: Path) -> dict[str, Any]:
    rows = []
    for label, directory, paper_key in ROWS:
        cells = []
        for name, col in COLUMNS.items():
            record = _column(root / directory / f"{name}.json.xz")
            s = record["summary"] if record else None
            cells.append(
                {
                    "column": name,
                    "paper": getattr(col, paper_key),
                    "success_rate": s["success_rate"] if s else None,
                    "interval": s["interval"] if s else None,
                    "tasks": s["tasks"] if s else 0,
                    "supervision": (record.get("supervision") or {}).get("label")
                    if record
                    else None,
                    "plan_ms_median": s.get("plan_ms_median") if s else None,
                    "infeasible_share": s.get("infeasible_share") if s else None,
                    "regrounded_share": s.get("regrounded_share") if s else None,
                }
            )
        rows.append({"label": label, "cells": cells})
    f1 = []
    for setting, generalisation, name, train_name in F1_ROWS:
        train = _read(root / "f1" / f"f1-{train_name}-train.json")
        test = _read(root / "f1" / f"f1-{name}-test.json")
        f1.append(
            {
                "setting": setting,
                "generalisation": generalisation,
                "train": train["average_f1"] if train else None,
                "test": test["average_f1"] if test else None,
                "offsets": [o["f1"] for o in test["offsets"]] if test else [],
                "threshold": test["threshold"] if test else None,
                "trajectories": test["trajectories"] if test else 0,
            }
        )
    return {"rows": rows, "f1": f1}


def _pct(v: float | None) -> str:
    return "–" if v is None else f"{100 * v:.2f}"


def markdown(table: dict[str, Any]) -> str:
    names = list(COLUMNS)
    out = [
        "# Table 2: success in the PyBullet kitchens (replanning after every action)",
        "",
        "| | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for row in table["rows"]:
        cells = []
        for c in row["cells"]:
            if c["success_rate"] is None:
                cells.append(f"not run (paper {c['paper']:.2f})")
            else:
                lo, hi = c["interval"]
                cells.append(
                    f"**{c['success_rate']:.3f}** [{lo:.3f}, {hi:.3f}], n={c['tasks']}"
                    f" (paper {c['paper']:.2f})"
                )
        out.append(f"| {row['label']} | " + " | ".join(cells) + " |")
    out += ["", SUPERVISION, "", "Executed steps: the share infeasible / the share a learned"]
    out += ["selector ran on another object or location than the plan named:", ""]
    out += ["| | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for row in table["rows"]:
        shares = [
            "–" if c["infeasible_share"] is None
            else f"{c['infeasible_share']:.3f} / {c['regrounded_share'] or 0.0:.3f}"
            for c in row["cells"]
        ]  # fmt: skip
        out.append(f"| {row['label']} | " + " | ".join(shares) + " |")
    out += ["", "## Feasibility F1 (kitchen rows; executed actions, k .. k+5)", ""]
    out += ["| Setting | Generalisation | Train | Test | k | k+1 | k+2 | k+3 | k+4 | k+5 |"]
    out += ["|---|---|---|---|---|---|---|---|---|---|"]
    for r in table["f1"]:
        offs = [_pct(v) for v in r["offsets"]] + ["–"] * (6 - len(r["offsets"]))
        out.append(
            f"| {r['setting']} | {r['generalisation']} | {_pct(r['train'])} | {_pct(r['test'])}"
            f" | " + " | ".join(offs[:6]) + " |"
        )
    return "\n".join(out) + "\n"


def chart(table: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = list(COLUMNS)
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for i, row in enumerate(table["rows"]):
        vals = [c["success_rate"] or 0.0 for c in row["cells"]]
        err = [
            [v - (c["interval"] or [v, v])[0] for v, c in zip(vals, row["cells"], strict=True)],
            [(c["interval"] or [v, v])[1] - v for v, c in zip(vals, row["cells"], strict=True)],
        ]
        width = 0.8 / len(table["rows"])
        at = x + (i - (len(table["rows"]) - 1) / 2) * width
        ax.bar(at, vals, width * 0.95, yerr=err, capsize=3, label=row["label"])
        ax.scatter(at, [c["paper"] for c in row["cells"]], marker="_",
                   s=200, color="black", zorder=3)  # fmt: skip
    ax.set_xticks(x, [n.replace("-", " ") for n in names], fontsize=8)
    ax.set_ylim(0, 1)
    ax.set_ylabel("success (95% Wilson)")
    ax.set_title("Kitchen Table 2 (black ticks: the paper)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", nargs="?", default="results/kitchen", type=Path)
    args = parser.parse_args()
    table = build(args.root)
    from parl.bundle import write_json

    write_json(args.root / "table2.json", table)
    (args.root / "table2.md").write_text(markdown(table))
    chart(table, args.root / "table2.png")
    print(markdown(table))


if __name__ == "__main__":
    main()
