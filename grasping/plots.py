"""Benchmark charts (`flow6d benchmark --plots DIR`): success rates with Wilson 95 % intervals and
failures stacked by reason, from the summary dict that `grasping.benchmark.summarize` returns.

Files, for estimator E: `benchmark-E.png` (every category side by side) and `C-E.png` per category.
Each bar is 100 % of the category's episodes: successes at the bottom (error bar: Wilson 95 %),
then one segment per failure reason, labelled with its count.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

from grasping.types import Reason

SUCCESS_COLOR = "#3a923a"
# One fixed colour per failure reason, in the Reason enum's order, so charts compare at a glance.
_PALETTE = ("#d62728", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf",
            "#1f77b4", "#aec7e8", "#ffbb78")
REASON_COLORS: dict[str, str] = {
    r.value: _PALETTE[k % len(_PALETTE)] for k, r in enumerate(r for r in Reason if r is not Reason.SUCCESS)
}


def _reason_color(reason: str) -> str:
    return REASON_COLORS.get(reason, "#444444")


def _draw(ax, rows: list[tuple[str, Mapping[str, Any]]], legend: bool) -> None:
    """Stacked outcome bars, one per (category, per-category summary) row, on a matplotlib axis."""
    seen: set[str] = set()
    for x, (name, row) in enumerate(rows):
        n = max(int(row["episodes"]), 1)
        rate = float(row["success_rate"])
        lo, hi = (float(v) for v in row["ci95"])
        ax.bar(x, rate, color=SUCCESS_COLOR, width=0.7, label="success" if "success" not in seen else None)
        seen.add("success")
        ax.errorbar(x, rate, yerr=[[rate - lo], [hi - rate]], color="black", capsize=4, lw=1.2)
        ax.text(x, 2.0, f"{row['successes']}/{row['episodes']}", ha="center", va="bottom", fontsize=7,
                color="white")
        bottom = rate
        for reason, count in sorted(row["failures"].items()):
            h = 100.0 * count / n
            ax.bar(x, h, bottom=bottom, color=_reason_color(reason), width=0.7,
                   label=reason if reason not in seen else None)
            seen.add(reason)
            # Beside the error bar, which runs up the bar's centre line.
            ax.text(x + 0.2, bottom + h / 2, str(count), ha="center", va="center", fontsize=7, color="white")
            bottom += h
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels([name for name, _ in rows], rotation=30 if len(rows) > 4 else 0, ha="right" if len(rows) > 4 else "center")
    ax.set_ylim(0, 105)
    ax.set_ylabel("% of episodes")
    ax.grid(axis="y", alpha=0.3)
    if legend:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)


def _save(fig, path: Path) -> Path:
    """Lay out, write and close a figure; returns its path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_benchmark(summary: Mapping[str, Any], out_dir: str | os.PathLike) -> list[Path]:
    """Write the benchmark's charts as PNG into `out_dir` (created); returns the paths written.

    Args:
        summary: `{"estimator": str, "per_category": {category: {episodes, successes, success_rate,
            ci95, failures}}, "overall": {...}}` as written by `flow6d benchmark --json`.
        out_dir: destination folder.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    estimator = str(summary["estimator"])
    per = summary["per_category"]
    rows = [(c, per[c]) for c in per if per[c]["episodes"]]
    paths = []
    if rows:
        fig, ax = plt.subplots(figsize=(1.0 + 0.65 * len(rows) + 1.6, 3.4), dpi=120)
        _draw(ax, rows, legend=True)
        o = summary.get("overall", {})
        title = f"{estimator}: {o.get('successes', '?')}/{o.get('episodes', '?')} episodes succeed"
        ax.set_title(title, fontsize=9)
        paths.append(_save(fig, out / f"benchmark-{estimator}.png"))
    for c, row in rows:
        fig, ax = plt.subplots(figsize=(3.2, 3.2), dpi=120)
        _draw(ax, [(c, row)], legend=True)
        lo, hi = row["ci95"]
        ax.set_title(f"{c} ({row.get('task', '')}), {estimator}\n{row['success_rate']:.0f} % "
                     f"[{lo:.0f}, {hi:.0f}] of {row['episodes']}", fontsize=8)
        paths.append(_save(fig, out / f"{c}-{estimator}.png"))
    return paths


__all__ = ["plot_benchmark", "REASON_COLORS", "SUCCESS_COLOR"]
