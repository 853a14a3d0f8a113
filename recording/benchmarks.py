"""Benchmark success rates as scalar series, one per category, on the `episode` timeline."""
from __future__ import annotations

from collections import defaultdict
from typing import Any, Iterable, Mapping

from recording import paths
from recording.charts import log_scalar
from recording.recorder import RecorderLike


def log_benchmark_trials(rec: RecorderLike, trials: Iterable[Mapping[str, Any]]) -> None:
    """Log each category's running success rate (percent) after each of its trials.

    Args:
        rec: the recorder; nothing happens when it is disabled.
        trials: benchmark log lines (dicts with `category`, `index`, `success`) in any order;
            they are replayed per category in index order, so the curve does not depend on which
            worker finished first.
    """
    if not rec.enabled:
        return
    by_category: dict[str, list[Mapping[str, Any]]] = defaultdict(list)
    for t in trials:
        by_category[str(t["category"])].append(t)
    for category, rows in by_category.items():
        successes = 0
        for n, t in enumerate(sorted(rows, key=lambda r: int(r["index"])), start=1):
            successes += bool(t["success"])
            rec.set_time(paths.EPISODE, sequence=int(t["index"]))
            log_scalar(rec, paths.benchmark_success_rate(category), 100.0 * successes / n)
