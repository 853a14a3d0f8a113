"""Success-rate benchmark: N seeded episodes per category, in worker processes, one log line a trial.

Episode `i` of category `c` under benchmark seed `S` runs with episode seed
`derive_seed("benchmark", S, c, i) % 2**31`, so a trial's outcome depends only on (S, c, i) and
the estimator, never on the worker that ran it or the order trials finished in.

Faults: a worker process that dies (the OOM killer, a crash, kill -9) costs its trial one
attempt; the trial is retried in a fresh process and recorded as `worker_died` after
`MAX_ATTEMPTS` deaths, so the benchmark always finishes. Trials are appended to the log as they
finish; rerunning the same benchmark resumes from it, and a log of another configuration is
refused (docs/faults.md).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Callable, Iterable, Iterator, Sequence

from grasping.types import EpisodeResult, Reason
from grasping.workers import map_in_workers
from sim.dataset import write_bytes_atomic
from sim.lifetime import release_freed_heap
from sim.seeding import derive_seed

# The episode machinery (torch, pybullet, the planner) is imported where it is used: a worker
# process spends seconds importing it, which a worker given a stand-in episode need not.
if TYPE_CHECKING:
    from grasping.episode import EpisodeConfig
    from grasping.estimators import Estimator
    from grasping.planner import PlannerFactory

EstimatorFactory = Callable[[str], "Estimator"]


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


def paired_sign_test(gained: int, lost: int) -> float:
    """Two-sided exact p-value that two modes run on the same seeded trials succeed equally often.

    Only the trials whose outcome differs count (McNemar's exact test): `gained` succeed in the
    second mode alone, `lost` in the first alone. Under equal rates each such trial goes either
    way with probability 1/2, so p = P(a split at least this uneven) of Binomial(gained + lost, 1/2),
    capped at 1; 1.0 when no outcome differs.
    """
    if gained < 0 or lost < 0:
        raise ValueError(f"need gained, lost >= 0. Got {gained}, {lost}.")
    n, low = gained + lost, min(gained, lost)
    tail = sum(math.comb(n, i) for i in range(low + 1)) / 2.0 ** n
    return min(1.0, 2.0 * tail)


def episode_seed(seed: int, category: str, index: int) -> int:
    return derive_seed("benchmark", int(seed), category, int(index)) % 2**31


def parse_categories(text: str) -> list[str]:
    """"all" or a comma-separated list; raises ValueError naming unknown categories."""
    from sim.categories import CATEGORIES, get_category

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

# `run_episode`'s signature: (category, seed, estimator, disturb=..., config=..., checkpoint_dir=...).
EpisodeFn = Callable[..., EpisodeResult]

_job: dict[str, Any] = {}

# A trial whose worker process dies this many times is recorded as `worker_died`.
MAX_ATTEMPTS = 2


def _init(estimator: str | None, factory: EstimatorFactory | None, checkpoint_dir: str | None, disturb: bool,
          config: EpisodeConfig | None, episode_fn: EpisodeFn | None = None,
          planner: PlannerFactory | None = None) -> None:
    custom = episode_fn is not None
    if episode_fn is None:
        import torch

        from grasping.episode import EPISODE_THREADS, run_episode

        torch.set_num_threads(EPISODE_THREADS)  # one process per core; and `flow6d episode` replays a trial
        episode_fn = run_episode
    _job.update(estimator=estimator, factory=factory, checkpoint_dir=checkpoint_dir, disturb=disturb,
                config=config, cache={}, episode_fn=episode_fn, custom=custom, planner=planner)


def _estimator_for(category: str) -> Estimator | str:
    """One estimator per category per worker (loading a checkpoint once); the name if it fails.

    A stand-in episode function without a factory gets the estimator's name.
    """
    cache = _job["cache"]
    if _job["custom"] and _job["factory"] is None:
        return _job["estimator"] or "oracle"
    if category not in cache:
        from grasping.estimators import make_estimator

        try:
            if _job["factory"] is not None:
                cache[category] = _job["factory"](category)
            else:
                from grasping.episode import EpisodeConfig

                config = _job["config"] or EpisodeConfig()  # the episode's defaults, tracking included
                cache[category] = make_estimator(_job["estimator"], category, _job["checkpoint_dir"],
                                                 **config.estimator_options())
        except (ValueError, FileNotFoundError):
            cache[category] = _job["estimator"] or "oracle"  # run_episode turns it into BAD_INPUT
    return cache[category]


def _line(trial: Trial, result: EpisodeResult) -> dict[str, Any]:
    return {"category": trial.category, "index": trial.index, **result.to_dict()}


def run_trial(trial: Trial) -> dict[str, Any]:
    """One episode as a JSON-ready log line."""
    est = _estimator_for(trial.category)
    try:
        # A planner is passed only when one was given, so a stand-in episode_fn need not take it.
        extra = {"planner": _job["planner"]} if _job.get("planner") is not None else {}
        result = _job["episode_fn"](trial.category, trial.seed, est, disturb=_job["disturb"], config=_job["config"],
                                    checkpoint_dir=_job["checkpoint_dir"], **extra)
    except Exception as exc:  # the benchmark outlives any one episode's bug, and says so
        result = EpisodeResult(False, Reason.BAD_INPUT, trial.seed, detail=f"crashed: {type(exc).__name__}: {exc}")
    release_freed_heap()  # the episode's simulator is gone: keep RSS flat over many trials
    return _line(trial, result)


def _died(trial: Trial, note: str) -> dict[str, Any]:
    return _line(trial, EpisodeResult(False, Reason.WORKER_DIED, trial.seed, detail=note.replace("job", "trial")))


def run_trials(todo: Sequence[Trial], estimator: str | None = "oracle", factory: EstimatorFactory | None = None,
               workers: int = 1, disturb: bool = False, config: EpisodeConfig | None = None,
               checkpoint_dir: str | None = None, episode_fn: EpisodeFn | None = None,
               planner: PlannerFactory | None = None, ray: str | None = None) -> Iterator[dict[str, Any]]:
    """Yield one log line per trial as trials finish (any order).

    With `workers` > 1 every trial yields a line even when the process running it dies (see
    `grasping.workers`); with one worker the trials run in this process, so a crash of the process
    ends the benchmark, and rerunning it resumes from the log. With `ray` (an address, or "local")
    the trials are Ray tasks (`sim.distributed`), with the same death rule as the workers.
    """
    args = (estimator, factory, checkpoint_dir, disturb, config, episode_fn, planner)
    if ray is not None:
        from sim.distributed import map_in_ray

        yield from map_in_ray(todo, _init, args, run_trial, _died, ray, MAX_ATTEMPTS)
        return
    if workers <= 1 or len(todo) <= 1:
        _init(*args)
        for t in todo:
            yield run_trial(t)
        return
    yield from map_in_workers(todo, workers, _init, args, run_trial, _died, MAX_ATTEMPTS)


def summarize(lines: Iterable[dict[str, Any]], categories: Sequence[str], estimator: str) -> dict[str, Any]:
    """The benchmark JSON: per-category counts, rates (percent), Wilson 95% intervals, failures."""
    from sim.categories import get_category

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
        crowded = [r for r in rows if r.get("info", {}).get("neighbours")]
        if crowded:  # episodes amid clutter: what became of the neighbours
            per[c]["neighbours"] = {
                "episodes": len(crowded),
                "successes_with_one_off_table": sum(1 for r in crowded if r["success"]
                                                    and r["info"].get("neighbours_off_table", 0) > 0),
                "episodes_with_one_off_table": sum(1 for r in crowded if r["info"].get("neighbours_off_table", 0) > 0),
                "successes_with_one_moved_2cm": sum(1 for r in crowded if r["success"]
                                                    and r["info"].get("neighbours_moved_cm", 0.0) > 2.0)}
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


def run_identity(categories: Sequence[str], episodes: int, seed: int, estimator: str, disturb: bool,
                 config: EpisodeConfig | None, checkpoint_dir: str | None) -> dict[str, Any]:
    """What a log line must match to be reused on resume: everything that decides the trials' set
    and outcomes (the episode config as a digest: it is large and only equality matters; None
    stands for the defaults, digested as they are now, so a log written under other defaults is
    not resumed as if they were the same)."""
    from grasping.episode import EpisodeConfig

    text = json.dumps(dataclasses.asdict(config or EpisodeConfig()), sort_keys=True, default=str)
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    return {"categories": list(categories), "episodes": int(episodes), "seed": int(seed), "estimator": estimator,
            "disturb": bool(disturb), "checkpoints": checkpoint_dir,
            "episode_config": digest}


def read_log(path: str | os.PathLike, identity: dict[str, Any],
             key: Callable[[dict[str, Any]], Any] = lambda line: (line["category"], int(line["index"]))
             ) -> dict[Any, dict[str, Any]]:
    """Finished trials of a benchmark log, keyed by `key(line)` ((category, index) by default); {}
    when there is no log.

    A last line cut short by a kill (no newline at its end) is dropped from the file, so that the
    resumed run appends after whole lines only.

    Raises:
        ValueError: a line that is not JSON, or one written by a run of another configuration.
    """
    path = Path(path)
    if not path.is_file():
        return {}
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if end < len(data):
        with open(path, "r+b") as f:
            f.truncate(end)
    done: dict[tuple[str, int], dict[str, Any]] = {}
    for n, raw in enumerate(data[:end].splitlines(), 1):
        if not raw.strip():
            continue
        try:
            line = json.loads(raw)
        except json.JSONDecodeError:
            raise ValueError(f"{path} line {n} is not JSON; delete the log to start over.") from None
        theirs = line.get("run") if isinstance(line, dict) else None
        if theirs != identity:
            diff = ("no run identity (an older log)" if not isinstance(theirs, dict) else ", ".join(
                f"{k} {theirs.get(k)!r} vs {v!r}" for k, v in identity.items() if theirs.get(k) != v))
            raise ValueError(f"{path} holds trials of another benchmark configuration ({diff}); "
                             "use another --log or delete it.")
        done.setdefault(key(line), line)
    return done


def append_line(f: IO[str], line: dict[str, Any], path: Path) -> None:
    """Append one JSON line to the open log `f` (at `path`), flushed and fsynced."""
    try:
        f.write(json.dumps(line, sort_keys=True) + "\n")
        f.flush()
        os.fsync(f.fileno())  # a finished trial survives a crash (of the machine, too) once it is logged
    except OSError as exc:  # a full disk: the trials logged so far resume; say which file
        raise OSError(exc.errno, f"cannot write {path}: {exc.strerror or exc}") from None


def log_lines(new_lines: Iterable[dict[str, Any]], path: Path | None,
              progress: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Append each of `new_lines` to the JSONL log at `path` as it comes (fsynced; no log when
    None), report it to `progress`, and return them in the order they came."""
    out: list[dict[str, Any]] = []
    log: IO[str] | None = None
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        log = open(path, "a")
    try:
        for line in new_lines:
            if log is not None:
                append_line(log, line, path)
            out.append(line)
            if progress is not None:
                progress(line)
    finally:
        if log is not None:
            log.close()
    return out


def benchmark(categories: Sequence[str], episodes: int, seed: int, estimator: str = "oracle",
              factory: EstimatorFactory | None = None, workers: int = 1, disturb: bool = False,
              log_path: str | os.PathLike | None = None, config: EpisodeConfig | None = None,
              checkpoint_dir: str | None = None, progress: Callable[[dict[str, Any]], None] | None = None,
              episode_fn: EpisodeFn | None = None, planner: PlannerFactory | None = None,
              ray: str | None = None) -> dict[str, Any]:
    """Run (or resume) the benchmark and return its summary.

    Each trial is appended to the log as it finishes (flushed and fsynced); a rerun with the same
    arguments and log reads the finished trials back and runs only the others, and returns the
    summary an uninterrupted run returns (it holds counts only, no times). When all trials are
    in, the log is rewritten in (category, index) order.

    Args:
        categories: category names.
        episodes: episodes per category.
        seed: benchmark seed (see the module docstring).
        estimator: the estimator's name (also recorded in the summary).
        factory: `category -> Estimator`, used instead of `make_estimator(estimator, ...)`; it
            must be picklable (a module-level function) when workers > 1.
        workers: processes.
        disturb: displace objects mid-episode.
        log_path: JSON-lines file, one trial per line; resumed from when it exists.
        progress: called with each finished line (read-back ones first).
        episode_fn: replaces `run_episode` (same signature; picklable when workers > 1), e.g. a
            cheap stand-in in tests; without a factory it gets the estimator's name.
        planner: the planner factory every episode uses (default `GraspPlanner`); picklable
            (a module-level class or function) when workers > 1.
        ray: run the trials as Ray tasks ("local" or a cluster's address; `sim.distributed`)
            instead of in `workers` processes; the log and summary are the same.

    Raises:
        ValueError: bad counts, or a log written by a benchmark of another configuration.
    """
    if episodes < 1:
        raise ValueError(f"--episodes must be at least 1. Got {episodes}.")
    if workers < 1:
        raise ValueError(f"--workers must be at least 1. Got {workers}.")
    planned = trials(categories, episodes, seed)
    identity = run_identity(categories, episodes, seed, estimator, disturb, config, checkpoint_dir)
    path = None if log_path is None else Path(log_path)
    done = {} if path is None else read_log(path, identity)
    lines = [done[(t.category, t.index)] for t in planned if (t.category, t.index) in done]
    if progress is not None:
        for line in lines:
            progress(line)
    todo = [t for t in planned if (t.category, t.index) not in done]
    new = ({"estimator": estimator, "run": identity, **line}
           for line in run_trials(todo, estimator, factory, workers, disturb, config, checkpoint_dir, episode_fn, planner,
                                  ray))
    lines += log_lines(new, path, progress)
    order = {c: k for k, c in enumerate(categories)}
    lines.sort(key=lambda r: (order[r["category"]], r["index"]))
    if path is not None:
        write_bytes_atomic(path, "".join(json.dumps(line, sort_keys=True) + "\n" for line in lines).encode())
    summary = summarize(lines, categories, estimator)
    from grasping.episode import EpisodeConfig

    options = (config or EpisodeConfig()).estimator_options()
    summary["config"] = {"episodes": episodes, "seed": seed, "disturb": disturb, "categories": list(categories),
                         "hypotheses": options["hypotheses"], "sampler_steps": options["sampler_steps"],
                         "tracking": options["tracking"] and estimator == "flow6d"}
    return summary


__all__ = ["benchmark", "summarize", "wilson_interval", "paired_sign_test", "episode_seed", "parse_categories", "trials", "run_trials",
           "read_log", "append_line", "run_identity", "MAX_ATTEMPTS"]
