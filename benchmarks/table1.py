"""Table 1 ("high only") from the results directories of each supervision row.

Each row directory holds what ``parl eval run ... --out DIR`` (and ``--open-loop``) wrote, with
its ``summary.json``; this script reads them and writes ``table1.md`` beside them: success with
95% Wilson intervals per setting, with and without replanning, against the paper, each row
labelled with the supervision of its bundles (from their manifests).

    python benchmarks/table1.py results/babyai "headline=(a)+(b)" "reach-targets=(a)+(b)+(c)"

Each row is ``DIR=SUPERVISION``; where a row's bundles can be opened, their declared supervision
must match (a mismatch is an error, not a relabelled row).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from parl.bundle import load_bundle
from parl.errors import ParlError
from parl.eval.tasks import EVAL_SETTINGS

MODES = {"settings": "with replanning", "open_loop": "without replanning"}


def _cell(entry: dict | None) -> str:
    if entry is None:
        return "not run"
    lo, hi = entry["success_ci"]
    return f"{entry['success_rate']:.3f} [{lo:.3f}, {hi:.3f}] (n={entry['tasks']})"


def _check_supervision(row: str, label: str, entries: list[dict]) -> None:
    """Refuse a row whose bundles (where they can be opened) declare another supervision."""
    for e in entries:
        path = e.get("source", "").removeprefix("bundle ")
        try:
            declared = load_bundle(path).manifest.get("supervision", {}).get("label")
        except ParlError:
            continue  # a bundle that lives elsewhere (runs/ of another machine)
        if declared is not None and declared != label:
            raise SystemExit(f"row {row}: {path} declares supervision {declared}, not {label}")


def _extra(entry: dict | None) -> str:
    if entry is None:
        return ""
    t = entry["planning_time"]["median_ms"]
    return (
        f"repeat {entry['repeated_action_share']:.3f}, infeasible {entry['infeasible_share']:.3f},"
        f" median {t:.1f} ms"
    )


def table(root: Path, rows: list[str]) -> str:
    names = list(EVAL_SETTINGS)
    head = "| Row | Supervision | Mode | " + " | ".join(EVAL_SETTINGS[n].title for n in names)
    lines = [head + " |", "|" + "---|" * (3 + len(names))]
    for mode, label in MODES.items():
        paper = [
            EVAL_SETTINGS[n].paper if mode == "settings" else EVAL_SETTINGS[n].paper_open_loop
            for n in names
        ]
        cells = ["" if p is None else f"{p:.2f}" for p in paper]
        lines.append(f"| Paper (Ours, high only) | (a) | {label} | " + " | ".join(cells) + " |")
    details = []
    for spec in rows:
        row, _, sup = spec.partition("=")
        summary = json.loads((root / row / "summary.json").read_text())
        for mode, label in MODES.items():
            found = summary.get(mode, {})
            entries = [found.get(n) for n in names]
            _check_supervision(row, sup, [e for e in entries if e])
            lines.append(
                f"| {row} | {sup} | {label} | " + " | ".join(_cell(e) for e in entries) + " |"
            )
            details += [
                f"- {row}, {label}, {n}: {_extra(e)}"
                for n, e in zip(names, entries, strict=True)
                if e
            ]
    return "\n".join(
        [
            "# Table 1, high only (oracle controller)",
            "",
            "Success [95% Wilson interval] (number of test tasks). Supervision: (a) segmented"
            " demonstrations and failure trajectories; (b) simulator-queried outcomes of actions"
            " from visited states; (c) privileged reachability targets (ablation only).",
            "",
            *lines,
            "",
            "Per cell: share of first plans repeating an action, share of executed actions that"
            " were infeasible, planning median:",
            "",
            *details,
            "",
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path, help="the directory holding the row directories")
    parser.add_argument("rows", nargs="+", help="DIR=SUPERVISION per row, in table order")
    args = parser.parse_args()
    text = table(args.root, args.rows)
    out = args.root / "table1.md"
    tmp = out.with_name(".table1.md.tmp")
    tmp.write_text(text)
    os.replace(tmp, out)
    print(text)


if __name__ == "__main__":
    main()
