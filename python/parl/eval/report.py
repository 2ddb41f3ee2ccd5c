"""Results files: one JSON per evaluated setting, plus a Markdown summary and a bar chart.

A results directory accumulates ``success-<setting>.json`` (every episode) and
``f1-<name>.json`` files; :func:`write_summary` rebuilds ``summary.json``, ``results.md`` and
``success.png`` (ours against the paper's Table 1) from whatever is there, so settings evaluated
with different bundles, at different times, end up in one table.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from parl.eval.harness import SettingResult
from parl.eval.tasks import EVAL_SETTINGS
from parl.planner import SearchSettings
from parl.planning.closed_loop import FAILURE_KINDS

TARGET = 0.95


def _write(path: Path, text: str) -> Path:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def write_setting(result: SettingResult, out_dir: str | Path) -> Path:
    """Write ``success-<setting>.json`` with every episode; returns its path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return _write(
        out / f"success-{result.setting.name}.json", json.dumps(result.to_json(), indent=1)
    )


def load_results(out_dir: str | Path) -> list[dict[str, Any]]:
    """The setting results in ``out_dir``, in Table 1's order."""
    order = list(EVAL_SETTINGS)
    found = [json.loads(p.read_text()) for p in Path(out_dir).glob("success-*.json")]
    return sorted(found, key=lambda r: order.index(r["setting"]) if r["setting"] in order else 99)


def _fmt(value: float | None, digits: int = 1) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def success_table(results: list[dict[str, Any]]) -> str:
    """The Markdown table of success rates, failure kinds and planning times."""
    head = (
        "| Setting | Tasks | Success | Paper | "
        + " | ".join(k.capitalize() for k in FAILURE_KINDS)
        + " | Replans (mean) | Plan ms median / p95 | Reference ms median / p95"
        " | Identical plans | Search | Planner |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in results:
        s, q = r["summary"], r.get("search", {})
        t, ref = s["planning_time"], s["reference_time"]
        search = (
            f"beam {q['beam_width']}, horizon {q['horizon']}, threshold {q['accept_threshold']}"
            + (", dedupe" if q.get("dedupe") else "")
            + (f", {q['threads']} threads" if q.get("threads", 1) > 1 else "")
            + (
                f", transition batch {q['transition_batch']}"
                if q.get("transition_batch", SearchSettings.transition_batch)
                != SearchSettings.transition_batch
                else ""
            )
            if "beam_width" in q
            else r["source"]
        )
        identical = (
            f"{s['reference_identical']}/{s['reference_compared']}"
            if s["reference_compared"]
            else "–"
        )
        lines.append(
            f"| {r['title']} | {s['tasks']} | **{s['success_rate']:.2f}** | {s['paper']:.2f} | "
            + " | ".join(str(s["failure_kinds"][k]) for k in FAILURE_KINDS)
            + f" | {s['mean_replans']:.1f} | {_fmt(t['median_ms'])} / {_fmt(t['p95_ms'])}"
            f" | {_fmt(ref['median_ms'])} / {_fmt(ref['p95_ms'])} | {identical} | {search}"
            f" | {r['source']} |"
        )
    return "\n".join(lines)


def _pct(value: float | None) -> str:
    return _fmt(None if value is None else 100 * value, 2)


def f1_markdown(table: dict[str, Any]) -> str:
    """One F1 table (the form of the paper's Table 3) in Markdown, in percent."""
    offsets = table["offsets"]
    cols = " | ".join(f"k+{o['offset']}" if o["offset"] else "k" for o in offsets)
    head = f"| Data | Avg. | {cols} |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    cells = " | ".join(_pct(o["f1"]) for o in offsets)
    lines.append(f"| {table['name']} | {_pct(table['average_f1'])} | {cells} |")
    other = " | ".join(_pct(o["f1_infeasible"]) for o in offsets)
    lines.append(
        f"| F1 of the infeasible class | {_pct(table['all']['f1_infeasible'])} | {other} |"
    )
    support = " | ".join(f"{o['positives']}+/{o['negatives']}-" for o in offsets)
    lines.append(f"| labels (feasible+/infeasible-) | | {support} |")
    return "\n".join(lines)


def f1_paper_table(tables: list[dict[str, Any]]) -> str:
    """Rows per setting as in the paper's Table 3: train average, test average, test k..k+5.

    Tables carry ``setting`` and ``part`` (``train``/``test``); others are left out.
    """
    by = {(t.get("setting"), t.get("part")): t for t in tables}
    order = [s for s in EVAL_SETTINGS if (s, "train") in by or (s, "test") in by]
    if not order:
        return ""
    width = max(len(t["offsets"]) for t in tables)
    cols = " | ".join("$k$" if i == 0 else f"$k+{i}$" for i in range(width))
    head = f"| Setting | Generalisation | Train Avg. | Test Avg. | {cols} |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for s in order:
        train, test = by.get((s, "train")), by.get((s, "test"))
        cells = [_pct(o["f1"]) for o in test["offsets"]] if test else []
        cells += ["–"] * (width - len(cells))
        spec = EVAL_SETTINGS[s]
        lines.append(
            f"| {spec.setting} | {spec.split} | {_pct(train['average_f1']) if train else '–'}"
            f" | {_pct(test['average_f1']) if test else '–'} | {' | '.join(cells)} |"
        )
    return "\n".join(lines)


def plot_success(results: list[dict[str, Any]], path: Path) -> Path:
    """A bar chart of our success rates against the paper's, with the 0.95 target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = [r["title"].replace(" (", "\n(") for r in results]
    ours = [r["summary"]["success_rate"] for r in results]
    paper = [r["summary"]["paper"] for r in results]
    x = np.arange(len(results))
    fig, ax = plt.subplots(figsize=(max(5, 2.2 * len(results)), 4))
    ax.bar(x - 0.2, paper, 0.4, label="PARL paper (high only)", color="#9bb7d4")
    bars = ax.bar(x + 0.2, ours, 0.4, label="parl (Rust planner + oracle)", color="#1f5a96")
    ax.bar_label(bars, fmt="%.2f", fontsize=8)
    ax.axhline(TARGET, color="#c0392b", linestyle="--", linewidth=1, label=f"target {TARGET}")
    ax.set_xticks(x, names, fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.set_title("BabyAI high-level success (100 test tasks each)")
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_summary(out_dir: str | Path) -> dict[str, Path]:
    """Rebuild ``summary.json``, ``results.md`` and ``success.png`` from ``out_dir``."""
    out = Path(out_dir)
    results = load_results(out)
    f1 = [json.loads(p.read_text()) for p in sorted(out.glob("f1-*.json"))]
    summary = {
        "settings": {
            r["setting"]: {"search": r.get("search"), "source": r["source"], **r["summary"]}
            for r in results
        },
        "f1": f1,
    }
    paths = {"summary": _write(out / "summary.json", json.dumps(summary, indent=1))}
    md = ["# BabyAI results", ""]
    if results:
        md += [
            "High-level success over test tasks (oracle controller, replanning after every"
            " abstract action, a failed action masked at the next root), against the paper's"
            f' Table 1 "Ours (high only)"; target {TARGET}. Planning times are per replanning'
            " step (Rust: the search's own total, encoding included; reference: the numpy"
            " planner over onnxruntime on the same state, encoding included).",
            "",
            success_table(results),
            "",
            "![success rates](success.png)",
            "",
        ]
        paths["chart"] = plot_success(results, out / "success.png")
    if f1:
        md += [
            "## Feasibility F1 (percent)",
            "",
            "From each state s_k of a trajectory the latent is rolled along the recorded actions;"
            " column k+i scores a_{k+i} (feasible is the positive class, threshold"
            f" {f1[0].get('threshold', 0.5)}). Avg. pools all columns.",
            "",
        ]
        paper = f1_paper_table(f1)
        if paper:
            md += [paper, "", "Per dataset, with the label counts:", ""]
        for t in f1:
            md += [f1_markdown(t), ""]
    paths["markdown"] = _write(out / "results.md", "\n".join(md))
    return paths
