"""Results files: one JSON per evaluated setting and mode, plus a Markdown summary and a chart.

A results directory accumulates ``success-<setting>.json.xz`` (closed loop, every episode,
xz-compressed: 500 episodes' traces are megabytes of repetitive JSON),
``open-loop-<setting>.json.xz`` (without replanning) and ``f1-<name>.json`` files;
:func:`write_summary` rebuilds ``summary.json``, ``results.md`` and ``success.png`` (ours against
the paper's Table 1, with 95% Wilson intervals) from whatever is there, so settings evaluated with
different bundles, at different times, end up in one table. Summaries are recomputed from the
stored episodes, so every table has the same columns whichever version wrote the file.
"""

from __future__ import annotations

import gzip
import json
import lzma
import os
from pathlib import Path
from typing import Any

from parl.eval.harness import MODES, SettingResult, summarise
from parl.eval.intervals import interval_text, rate_text
from parl.eval.tasks import EVAL_SETTINGS
from parl.planner import SearchSettings
from parl.planning.closed_loop import FAILURE_KINDS, Episode

TARGET = 0.95
PREFIX = {"closed loop": "success", "open loop": "open-loop"}
"""Results file name prefix by mode."""


def _write(path: Path, data: str | bytes) -> Path:
    """Write ``data`` to ``path`` atomically (a temporary file, then a rename)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    os.replace(tmp, path)
    return path


def write_setting(result: SettingResult, out_dir: str | Path) -> Path:
    """Write ``success-<setting>.json.xz`` (open loop: ``open-loop-<setting>.json.xz``) with every
    episode, atomically (the same results give the same bytes); returns its path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{PREFIX[MODES[result.replan]]}-{result.setting.name}.json.xz"
    return write_compressed(path, result.to_json())


def write_compressed(path: Path, record: dict[str, Any]) -> Path:
    """Write ``record`` as xz-compressed compact JSON to ``path``, atomically and byte-stable."""
    data = lzma.compress(json.dumps(record).encode(), preset=9 | lzma.PRESET_EXTREME)
    return _write(path, data)


def read_setting(path: str | Path) -> dict[str, Any]:
    """One results file: ``.json.xz``, or ``.json.gz`` / plain ``.json`` of older runs."""
    path = Path(path)
    raw = path.read_bytes()
    unpack = {".xz": lzma.decompress, ".gz": gzip.decompress}.get(path.suffix)
    return json.loads(unpack(raw) if unpack else raw)


def load_results(out_dir: str | Path, mode: str = MODES[True]) -> list[dict[str, Any]]:
    """The results of one mode in ``out_dir``, in Table 1's order, summaries recomputed."""
    order = list(EVAL_SETTINGS)
    found = []
    paths = sorted(Path(out_dir).glob(f"{PREFIX[mode]}-*.json*"))
    for path in paths:
        stem = path.name.split(".json")[0]
        newer = [p for p in paths if p.name.split(".json")[0] == stem and p.name > path.name]
        if path.suffix != ".xz" and newer:
            continue  # an older format of a file written again (.json < .json.gz < .json.xz)
        r = read_setting(path)
        spec = EVAL_SETTINGS.get(r["setting"])
        paper = r["summary"].get("paper")
        if spec is not None:
            paper = spec.paper_for(mode == MODES[True], r.get("controller", "oracle"))
        episodes = [Episode.from_json(e) for e in r["episodes"]]
        found.append({**r, "mode": mode, "summary": summarise(episodes, paper)})
    return sorted(found, key=lambda r: order.index(r["setting"]) if r["setting"] in order else 99)


def _fmt(value: float | None, digits: int = 1) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _search(r: dict[str, Any]) -> str:
    q = r.get("search", {})
    if "beam_width" not in q:
        return r["source"]
    default_batch = SearchSettings.transition_batch
    return (
        f"beam {q['beam_width']}, horizon {q['horizon']}, threshold {q['accept_threshold']}"
        + (", dedupe" if q.get("dedupe") else "")
        + (", distinct actions" if q.get("distinct_actions") else "")
        + (f", first-action floor {q['first_action_floor']}" if q.get("first_action_floor") else "")
        + (f", {q['threads']} threads" if q.get("threads", 1) > 1 else "")
        + (
            f", transition batch {q['transition_batch']}"
            if q.get("transition_batch", default_batch) != default_batch
            else ""
        )
    )


def success_table(results: list[dict[str, Any]]) -> str:
    """The Markdown table of success rates (95% Wilson intervals), failure kinds, the shares of
    repeated-action first plans, infeasible executed actions and unaccepted plans, and times."""
    head = (
        "| Setting | Tasks | Success | 95% CI | Paper | "
        + " | ".join(k.capitalize() for k in FAILURE_KINDS)
        + " | Repeated-action first plans | Infeasible executed | Unaccepted plans"
        " | Replans (mean) | Plan ms median / p95 | Reference ms median / p95"
        " | Identical plans | Search | Planner |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in results:
        s = r["summary"]
        t, ref = s["planning_time"], s["reference_time"]
        identical = (
            f"{s['reference_identical']}/{s['reference_compared']}"
            if s["reference_compared"]
            else "–"
        )
        lines.append(
            f"| {r['title']} | {s['tasks']} | **{rate_text(s['success_rate'])}**"
            f" | {interval_text(s['success_ci'])} | {rate_text(s['paper'])} | "
            + " | ".join(str(s["failure_kinds"][k]) for k in FAILURE_KINDS)
            + f" | {rate_text(s['repeated_action_share'])} | {rate_text(s['infeasible_share'])}"
            f" | {rate_text(s['unaccepted_share'])}"
            f" | {s['mean_replans']:.1f} | {_fmt(t['median_ms'])} / {_fmt(t['p95_ms'])}"
            f" | {_fmt(ref['median_ms'])} / {_fmt(ref['p95_ms'])} | {identical} | {_search(r)}"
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


def plot_success(
    results: list[dict[str, Any]], path: Path, open_loop: list[dict[str, Any]] | None = None
) -> Path:
    """Bars of our success rates (with replanning, and without where evaluated) against the
    paper's, with 95% Wilson intervals as error bars and the 0.95 target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = [
        s for s in EVAL_SETTINGS if any(r["setting"] == s for r in results + (open_loop or []))
    ]
    by_mode = {"closed": {r["setting"]: r for r in results}}
    by_mode["open"] = {r["setting"]: r for r in open_loop or []}
    series = [("closed", "parl, replanning", "#1f5a96")]
    if by_mode["open"]:
        series.append(("open", "parl, no replanning", "#e08a2c"))
    width = 0.8 / (1 + len(series))
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(5, 2.4 * len(names)), 4))
    high_low = any(r.get("controller", "oracle") != "oracle" for r in results)
    controller = "policy" if high_low else "oracle"
    paper = [EVAL_SETTINGS[n].paper_for(True, controller) for n in names]
    row = "high + low" if high_low else "high only"
    ax.bar(x - 0.4 + width / 2, paper, width, label=f"PARL paper ({row})", color="#9bb7d4")
    for i, (mode, label, colour) in enumerate(series, 1):
        rows = [by_mode[mode].get(n) for n in names]
        rate = [r["summary"]["success_rate"] if r else np.nan for r in rows]
        ci = [r["summary"]["success_ci"] if r else (np.nan, np.nan) for r in rows]
        err = np.array([[p - lo, hi - p] for p, (lo, hi) in zip(rate, ci, strict=True)]).T
        bars = ax.bar(x - 0.4 + (i + 0.5) * width, rate, width, yerr=err, capsize=3,
                      label=label, color=colour)  # fmt: skip
        ax.bar_label(bars, [f"{v:.3f}" if v == v else "" for v in rate], fontsize=7, padding=2)
    ax.axhline(TARGET, color="#c0392b", linestyle="--", linewidth=1, label=f"target {TARGET}")
    ax.set_xticks(x, [EVAL_SETTINGS[n].title.replace(" (", "\n(") for n in names], fontsize=8)
    ax.set_ylim(0, 1.08)
    ax.set_ylabel("success rate (95% Wilson interval)")
    counts = sorted({r["summary"]["tasks"] for r in results + (open_loop or [])})
    tasks = f"{counts[0]} test tasks each" if len(counts) == 1 else "test tasks"
    ax.set_title(f"BabyAI high-level success ({tasks})")
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    save_chart(fig, Path(path))
    plt.close(fig)
    return path


def save_chart(fig: Any, path: Path) -> None:
    """Write ``fig`` as a 64-colour PNG, atomically: a bar chart has few colours, and the
    palette image is a third of the full-colour one (results/ stays small)."""
    import io

    from PIL import Image

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120)
    image = Image.open(buffer).convert("RGB").quantize(colors=64)
    tmp = path.with_name(f".{path.name}.tmp")
    image.save(tmp, format="PNG", optimize=True)
    tmp.replace(path)


def _entry(r: dict[str, Any]) -> dict[str, Any]:
    return {
        "search": r.get("search"),
        "source": r["source"],
        "controller": r.get("controller", "oracle"),
        "revisit_mask": r.get("revisit_mask", False),
        **r["summary"],
    }


def write_summary(out_dir: str | Path) -> dict[str, Path]:
    """Rebuild ``summary.json``, ``results.md`` and ``success.png`` from ``out_dir``."""
    out = Path(out_dir)
    results = load_results(out)
    open_loop = load_results(out, MODES[False])
    f1 = [json.loads(p.read_text()) for p in sorted(out.glob("f1-*.json"))]
    summary = {
        "settings": {r["setting"]: _entry(r) for r in results},
        "open_loop": {r["setting"]: _entry(r) for r in open_loop},
        "f1": f1,
    }
    paths = {"summary": _write(out / "summary.json", json.dumps(summary, indent=1))}
    md = ["# BabyAI results" if results or open_loop else "# Feasibility F1", ""]
    if results:
        controllers = sorted({r.get("controller", "oracle") for r in results})
        executed_by = (
            "oracle controller"
            if controllers == ["oracle"]
            else f"abstract actions executed by {', '.join(controllers)}"
        )
        row = "Ours (high only)" if controllers == ["oracle"] else "Ours (high + low)"
        target = f"; target {TARGET}." if controllers == ["oracle"] else "."
        flags = {bool(r.get("revisit_mask")) for r in results}
        if flags == {True}:
            revisits = ", and at a revisited state the actions executed from it before"
        elif flags == {False}:
            revisits = ", no revisit masks"
        else:
            revisits = ", revisit masks in some settings only (each file's revisit_mask)"
        md += [
            f"Success over test tasks ({executed_by}, replanning after every"
            f" abstract action, a failed action masked at the next root{revisits}, a plan below"
            f' the accept threshold executed anyway), against the paper\'s Table 1 "{row}"{target}'
            " 95% CI: the Wilson interval. Shares:"
            " first plans repeating an abstract action, executed actions the environment could"
            " not execute, plans scoring below the accept threshold. Planning times are per"
            " replanning step (Rust: the search's own total, encoding included; reference: the"
            " numpy planner over onnxruntime on the same state, encoding included).",
            "",
            success_table(results),
            "",
        ]
    if open_loop:
        md += [
            "## Without replanning",
            "",
            "The first plan executed open loop with the oracle controller, action after action;"
            " the episode ends when the plan ends, an action fails, or the mission is done. Paper:"
            " its no-replanning ablation, where it reports one.",
            "",
            success_table(open_loop),
            "",
        ]
    if results or open_loop:
        md += ["![success rates](success.png)", ""]
        paths["chart"] = plot_success(results, out / "success.png", open_loop)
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
