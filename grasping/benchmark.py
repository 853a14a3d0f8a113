"""Success-rate benchmark: N seeded episodes per category, in worker processes, one log line a trial.

Episode `i` of category `c` under benchmark seed `S` runs with episode seed
`derive_seed("benchmark", S, c, i) % 2**31`, so a trial's outcome depends only on (S, c, i) and
the estimator, never on the worker that ran it or the order trials finished in.
"""
from __future__ import annotations

import json
import math
import multiprocessing
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

from grasping.episode import EpisodeConfig, run_episode
from grasping.estimators import Estimator, make_estimator
from grasping.planner import PlannerFactory
from grasping.types import EpisodeResult, Reason
from sim.categories import CATEGORIES, get_category
from sim.seeding import derive_seed

EstimatorFactory = Callable[[str], Estimator]


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95% Wilson score interval of a binomial proportion, in percent; (0, 100) for n = 0."""
    if n <= 0:
        return 0.0, 100.0
    if not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n. Got {successes}, {n}.")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # Rounded: at p = 0 or 1 the exact bound is 0 or 100, which float arithmetic misses by 1e-14.
    return round(100 * max(0.0, centre - half), 6), round(100 * min(1.0, centre + half), 6)


def episode_seed(seed: int, category: str, index: int) -> int:
    return derive_seed("benchmark", int(seed), category, int(index)) % 2**31


def parse_categories(text: str) -> list[str]:
    """"all" or a comma-separated list; raises ValueError naming unknown categories."""
    if text.strip() == "all":
        return list(CATEGORIES)
    names = [c.strip() for c in text.split(",") if c.strip()]
    if not names:
        raise ValueError("--categories needs 'all' or a comma-separated list of categories.")
    for name in names:
        get_category(name)
    return names


@dataclass(frozen=True)
class Trial:
    category: str
    index: int
    seed: int


def trials(categories: Sequence[str], episodes: int, seed: int) -> list[Trial]:
    return [Trial(c, i, episode_seed(seed, c, i)) for c in categories for i in range(episodes)]


# Worker side ----------------------------------------------------------------------------------

_job: dict[str, Any] = {}


def _init(estimator: str | None, factory: EstimatorFactory | None, checkpoint_dir: str | None, disturb: bool,
          config: EpisodeConfig | None, planner: PlannerFactory | None = None) -> None:
    import torch

    torch.set_num_threads(1)  # one process per core: intra-op threads would fight over them
    _job.update(estimator=estimator, factory=factory, checkpoint_dir=checkpoint_dir, disturb=disturb,
                config=config, planner=planner, cache={})


def _estimator_for(category: str) -> Estimator | str:
    """One estimator per category per worker (loading a checkpoint once); the name if it fails."""
    cache = _job["cache"]
    if category not in cache:
        try:
            if _job["factory"] is not None:
                cache[category] = _job["factory"](category)
            else:
                config = _job["config"]
                cache[category] = make_estimator(_job["estimator"], category, _job["checkpoint_dir"],
                                                 hypotheses=None if config is None else config.hypotheses)
        except (ValueError, FileNotFoundError):
            cache[category] = _job["estimator"] or "oracle"  # run_episode turns it into BAD_INPUT
    return cache[category]


def run_trial(trial: Trial) -> dict[str, Any]:
    """One episode as a JSON-ready log line."""
    est = _estimator_for(trial.category)
    try:
        result = run_episode(trial.category, trial.seed, est, disturb=_job["disturb"], config=_job["config"],
                             checkpoint_dir=_job["checkpoint_dir"], planner=_job.get("planner"))
    except Exception as exc:  # the benchmark outlives any one episode's bug, and says so
        result = EpisodeResult(False, Reason.BAD_INPUT, trial.seed, detail=f"crashed: {type(exc).__name__}: {exc}")
    line = {"category": trial.category, "index": trial.index, **result.to_dict()}
    return line


# Driver ---------------------------------------------------------------------------------------


def run_trials(todo: Sequence[Trial], estimator: str | None = "oracle", factory: EstimatorFactory | None = None,
               workers: int = 1, disturb: bool = False, config: EpisodeConfig | None = None,
               checkpoint_dir: str | None = None, planner: PlannerFactory | None = None) -> Iterator[dict[str, Any]]:
    """Yield one log line per trial as trials finish (any order)."""
    args = (estimator, factory, checkpoint_dir, disturb, config, planner)
    if workers <= 1 or len(todo) <= 1:
        _init(*args)
        for t in todo:
            yield run_trial(t)
        return
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(min(workers, len(todo)), initializer=_init, initargs=args) as pool:
        yield from pool.imap_unordered(run_trial, todo)


def summarize(lines: Iterable[dict[str, Any]], categories: Sequence[str], estimator: str) -> dict[str, Any]:
    """The benchmark JSON: per-category counts, rates (percent), Wilson 95% intervals, failures."""
    per: dict[str, dict[str, Any]] = {}
    by_cat: dict[str, list[dict[str, Any]]] = {c: [] for c in categories}
    for line in lines:
        by_cat.setdefault(line["category"], []).append(line)
    total_n = total_s = 0
    for c, rows in by_cat.items():
        n = len(rows)
        s = sum(1 for r in rows if r["success"])
        failures: dict[str, int] = {}
        for r in rows:
            if not r["success"]:
                failures[r["reason"]] = failures.get(r["reason"], 0) + 1
        lo, hi = wilson_interval(s, n)
        per[c] = {"episodes": n, "successes": s, "success_rate": 100.0 * s / n if n else 0.0,
                  "ci95": [lo, hi], "failures": dict(sorted(failures.items())),
                  "task": get_category(c).task}
        total_n += n
        total_s += s
    lo, hi = wilson_interval(total_s, total_n)
    overall = {"episodes": total_n, "successes": total_s,
               "success_rate": 100.0 * total_s / total_n if total_n else 0.0, "ci95": [lo, hi]}
    for task in ("pick", "open"):
        rates = [per[c]["success_rate"] for c in per if per[c]["task"] == task and per[c]["episodes"]]
        if rates:
            overall[f"{task}_mean_success_rate"] = sum(rates) / len(rates)
    return {"estimator": estimator, "per_category": per, "overall": overall}


def benchmark(categories: Sequence[str], episodes: int, seed: int, estimator: str = "oracle",
              factory: EstimatorFactory | None = None, workers: int = 1, disturb: bool = False,
              log_path: str | os.PathLike | None = None, config: EpisodeConfig | None = None,
              checkpoint_dir: str | None = None, progress: Callable[[dict[str, Any]], None] | None = None,
              planner: PlannerFactory | None = None) -> dict[str, Any]:
    """Run the benchmark and return its summary; the log (if any) gets one sorted line per trial.

    Args:
        categories: category names.
        episodes: episodes per category.
        seed: benchmark seed (see the module docstring).
        estimator: the estimator's name (also recorded in the summary).
        factory: `category -> Estimator`, used instead of `make_estimator(estimator, ...)`; it
            must be picklable (a module-level function) when workers > 1.
        workers: processes.
        disturb: displace objects mid-episode.
        log_path: JSON-lines file, one trial per line, in (category, index) order.
        progress: called with each finished line.
        planner: the planner factory every episode uses (default `GraspPlanner`); picklable
            (a module-level class or function) when workers > 1.
    """
    if episodes < 1:
        raise ValueError(f"--episodes must be at least 1. Got {episodes}.")
    if workers < 1:
        raise ValueError(f"--workers must be at least 1. Got {workers}.")
    todo = trials(categories, episodes, seed)
    lines = []
    for line in run_trials(todo, estimator, factory, workers, disturb, config, checkpoint_dir, planner):
        lines.append(line)
        if progress is not None:
            progress(line)
    order = {c: k for k, c in enumerate(categories)}
    lines.sort(key=lambda r: (order[r["category"]], r["index"]))
    if log_path is not None:
        path = Path(log_path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "w") as f:
            for line in lines:
                f.write(json.dumps({"estimator": estimator, **line}, sort_keys=True) + "\n")
    summary = summarize(lines, categories, estimator)
    summary["config"] = {"episodes": episodes, "seed": seed, "disturb": disturb, "categories": list(categories),
                         "hypotheses": None if config is None else config.hypotheses}
    return summary


__all__ = ["benchmark", "summarize", "wilson_interval", "episode_seed", "parse_categories", "trials", "run_trials"]
