"""Synthetic training data: the sharded writer around `sim.sampling`'s scene samplers.

Work is split into shards of `shard_size` samples. Shard k draws everything from
`make_rng(seed, split, category, k)`, so shards are independent: any worker can make any shard,
a rerun skips the shards already on disk, and the same seed gives the same bytes.
Within a shard, each of `shard_size / views_per_instance` instances (drawn from the split's
instance pool) is loaded once and seen in `views_per_instance` random poses, joint states and
viewpoints, which keeps URDF loading off the per-sample cost.
"""
from __future__ import annotations

import json
import multiprocessing
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

from sim import dataset
from sim.categories import build_instance, instance_ids
from sim.categories.instance import Instance
from sim.sampling import GenerationConfig, RenderedSample, SceneSampler, UserObject, hard_config
from sim.seeding import make_rng

# 1.1: samples record their scene (visib_fract, foreign_fraction, scene_id, object_index,
# num_objects, rest_pose); "hard" scenes.
GENERATOR_VERSION = "1.1"


def resolve_instances(config: GenerationConfig, cache_dir: Path) -> list[int] | Instance:
    """The split's instance-id pool, or the one user-supplied instance."""
    if config.user_object is not None:
        return config.user_object.load(config.category, cache_dir)
    return [int(i) for i in instance_ids(config.split, config.num_instances)]


def shard_samples(
    sampler: SceneSampler, config: GenerationConfig, k: int, cache_dir: Path, keep_images: bool = False,
    on_view: Callable[[SceneSampler, RenderedSample], None] | None = None,
) -> list[RenderedSample]:
    """All samples of shard `k`, deterministic in (seed, split, category, k).

    `on_view(sampler, sample)` is called after each sample while the sampler's world still holds
    that view's scene (the BOP export renders it whole, `sim.bop`); it must not draw from the
    shard's generator, so the samples are the same with or without it.
    """
    rng = make_rng(config.seed, config.split, config.category, k)
    pool = resolve_instances(config, cache_dir)
    # Scene ids count from the shard's first sample index: unique in the dataset, any worker.
    sampler.scene_id = k * config.shard_size
    sampler.cache_dir = str(cache_dir)
    out: list[RenderedSample] = []
    count = config.shard_count(k)
    while len(out) < count:
        instance = pool if isinstance(pool, Instance) else build_instance(
            config.category, pool[int(rng.integers(len(pool)))], cache_dir
        )
        sampler.load(instance)
        for _ in range(min(config.views_per_instance, count - len(out))):
            out.append(sampler.sample(rng, keep_images))
            if on_view is not None:
                on_view(sampler, out[-1])
    return out


# Worker processes -----------------------------------------------------------------------------

_worker_sampler: SceneSampler | None = None


def _worker_init(config: GenerationConfig, parent_pid: int | None = None) -> None:
    global _worker_sampler
    if parent_pid is not None:
        from sim.lifetime import exit_with_parent

        exit_with_parent(parent_pid)  # orphans would render on and write shards no manifest lists
    _worker_sampler = SceneSampler(config)


def _worker_run(job: tuple[GenerationConfig, int, str, str, bool]) -> tuple[int, int, str, list[RenderedSample]]:
    """Render and write shard k; returns (k, samples, the file's sha256, samples with images)."""
    config, k, out_dir, cache_dir, keep_images = job
    assert _worker_sampler is not None
    rendered = shard_samples(_worker_sampler, config, k, Path(cache_dir), keep_images)
    digest = dataset.write_npz_atomic(Path(out_dir) / dataset.shard_name(k),
                                      dataset.stack_samples([r.sample for r in rendered]))
    return k, len(rendered), digest, rendered if keep_images else []


# Output folder --------------------------------------------------------------------------------

# More shards than this is a typo, not a dataset (10^7 shards of 64 samples is tens of TB): refused
# up front rather than discovered after hours, or in a loop over the shard indices.
MAX_SHARDS = 10_000_000


@dataclass(frozen=True)
class ShardRecord:
    count: int
    sha256: str


def _manifest(config: GenerationConfig, shards: dict[int, ShardRecord], complete: bool) -> dict[str, Any]:
    return {
        "format_version": dataset.FORMAT_VERSION,
        "generator_version": GENERATOR_VERSION,
        "config": config.to_json(),
        "seed": config.seed,
        "num_samples": int(sum(r.count for r in shards.values())),
        "complete": complete,
        "shards": [{"index": k, "file": dataset.shard_name(k), "count": r.count, "sha256": r.sha256}
                   for k, r in sorted(shards.items())],
    }


def _shard_files(out_dir: Path) -> dict[int, Path]:
    """Shard files on disk by index, from one directory listing (never a loop over `num`)."""
    found = {}
    for path in out_dir.glob("shard-*.npz"):
        stem = path.name[len("shard-"):-len(".npz")]
        if stem.isdigit():
            found[int(stem)] = path
    return found


def _read_old_manifest(out_dir: Path) -> dict[str, Any] | None:
    if not (out_dir / dataset.MANIFEST).exists():
        return None
    try:
        return dataset.read_manifest(out_dir)
    except json.JSONDecodeError:
        raise ValueError(f"{out_dir / dataset.MANIFEST} is not valid JSON; delete it (the shards are "
                         "verified and kept) or use another --out") from None


def _check_out_dir(out_dir: Path, config: GenerationConfig) -> None:
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=out_dir, prefix=".write-test-", delete=True)
        probe.close()
    except OSError as exc:
        raise ValueError(f"cannot write to --out {out_dir}: {exc.strerror or exc}") from None
    if (out_dir / "flow6d_bop.json").exists():  # sim.bop.BOP_MANIFEST
        raise ValueError(f"{out_dir} holds a BOP export; use another --out, or --format bop to resume it")
    old = _read_old_manifest(out_dir)
    # A manifest of a run that wrote nothing (it failed on a bad user object, say) holds nothing
    # to protect, so it must not block the corrected command.
    if old is not None and (old.get("shards") or _shard_files(out_dir)):
        # Fields added since a dataset was made compare at their defaults (nested ones too).
        defaults = GenerationConfig(category=config.category).to_json()
        if old.get("generator_version") != GENERATOR_VERSION or with_defaults(defaults, old["config"]) != config.to_json():
            raise ValueError(
                f"{out_dir} already holds a dataset made with a different configuration; "
                "use another --out or delete it"
            )


def with_defaults(defaults: dict[str, Any], stored: dict[str, Any]) -> dict[str, Any]:
    """`stored` (a config as an older run wrote it) with the fields it lacks taken from
    `defaults`, at every level of nesting."""
    out = dict(defaults)
    for key, value in stored.items():
        if isinstance(value, dict) and isinstance(defaults.get(key), dict):
            out[key] = with_defaults(defaults[key], value)
        else:
            out[key] = value
    return out


def _check_size(config: GenerationConfig, out_dir: Path) -> None:
    if config.num_shards > MAX_SHARDS:
        raise ValueError(f"--num {config.num} would make {config.num_shards} shards of {config.shard_size}; "
                         f"at most {MAX_SHARDS} are allowed")
    import shutil

    # A lower bound (the points and labels alone), so that it never refuses a dataset that fits.
    need = config.num * config.num_points * 13
    free = shutil.disk_usage(out_dir).free
    if need > free:
        raise ValueError(f"--num {config.num} needs at least {need / 1e9:.3g} GB but {out_dir} has "
                         f"{free / 1e9:.3g} GB free")


def prepare_output(config: GenerationConfig, out_dir: Path, cache_dir: str | os.PathLike | None = None) -> Path:
    """Check `out_dir` and the instances before any work starts; returns the instance cache folder.

    Also removes the temp files of killed runs (in `out_dir` and the instance cache).

    Raises ValueError (one line) for an unwritable or mismatched `out_dir`, an absurd size or a
    bad user object.
    """
    from sim.lifetime import remove_stale_temps

    out = Path(out_dir)
    _check_out_dir(out, config)
    _check_size(config, out)
    remove_partial(out)
    cache = Path(cache_dir) if cache_dir is not None else out / "objects"
    cache.mkdir(parents=True, exist_ok=True)
    for folder in [cache, *(p for p in cache.iterdir() if p.is_dir() and not p.name.startswith("."))]:
        remove_stale_temps(folder)  # `<cache>/<category>/.<id>.tmp-<pid>-*` of killed builds
    resolve_instances(config, cache)  # a bad user object fails here, before any worker starts
    return cache


def existing_shards(out_dir: Path, config: GenerationConfig) -> dict[int, ShardRecord]:
    """Shards already complete on disk, verified; any that fail are deleted, to be written again.

    A shard the manifest lists must match its sha256; one it does not list (the run died between
    writing it and the manifest), or one from a manifest without checksums, must pass the zip
    CRCs and hold the right number of samples.
    """
    import warnings

    old = _read_old_manifest(out_dir) or {}
    listed = {int(r["index"]): r.get("sha256") for r in old.get("shards", [])}
    done = {}
    for k, path in sorted(_shard_files(out_dir).items()):
        if k >= config.num_shards:
            continue
        count = config.shard_count(k)
        problem = dataset.shard_problem(path, count, listed.get(k))
        if problem is not None:
            warnings.warn(f"{path}: {problem}; writing it again", stacklevel=2)
            path.unlink()
            continue
        done[k] = ShardRecord(count, listed.get(k) or dataset.file_sha256(path))
    return done


def generate(
    config: GenerationConfig,
    out_dir: str | os.PathLike,
    workers: int = 1,
    cache_dir: str | os.PathLike | None = None,
    on_sample: Callable[[int, RenderedSample], None] | None = None,
    progress: Callable[[int], None] | None = None,
    ray: str | None = None,
) -> dict[str, Any]:
    """Generate (or finish generating) a dataset in `out_dir`; returns the final manifest.

    Args:
        config: what to generate.
        out_dir: dataset folder; rerunning with the same config resumes, after verifying the
            shards already there against the manifest's checksums.
        workers: processes rendering shards in parallel; they exit when this process dies.
        cache_dir: where instance URDFs and meshes are cached (default `<out_dir>/objects`).
        on_sample: called in this process with (dataset index, sample with images) for every
            newly generated sample, e.g. to write a recording. Images are only kept when set.
        progress: called with the number of samples just completed.
        ray: render the shards as Ray tasks instead (`sim.distributed`: "local" or a cluster's
            address; `workers` is then unused). The shards and manifest are the same bytes.

    Raises:
        ValueError: bad input (see `prepare_output`).
        OSError: a write failed (a full disk); the message names the file.
    """
    out = Path(out_dir)
    cache = prepare_output(config, out, cache_dir)
    done = existing_shards(out, config)
    if progress and done:
        progress(sum(r.count for r in done.values()))
    dataset.write_json_atomic(out / dataset.MANIFEST, _manifest(config, done, complete=False))
    todo = [k for k in range(config.num_shards) if k not in done]
    keep = on_sample is not None
    jobs = [(config, k, str(out), str(cache), keep) for k in todo]

    def finished(results: Iterator[tuple[int, int, str, list[RenderedSample]]]) -> None:
        for k, count, digest, rendered in results:
            done[k] = ShardRecord(count, digest)
            dataset.write_json_atomic(out / dataset.MANIFEST, _manifest(config, done, complete=False))
            if on_sample is not None:
                for i, r in enumerate(rendered):
                    on_sample(k * config.shard_size + i, r)
            if progress:
                progress(count)

    finished(map_shards(jobs, config, workers, _worker_init, _worker_run, _close_worker, ray))
    manifest = _manifest(config, done, complete=True)
    dataset.write_json_atomic(out / dataset.MANIFEST, manifest)
    return manifest


def map_shards(jobs: list, config: GenerationConfig, workers: int, init: Callable[..., None],
               run: Callable[[Any], Any], close: Callable[[], None], ray: str | None = None) -> Iterator[Any]:
    """`run` over `jobs`, in this process (in order), in a pool of `workers` spawned processes (as
    they finish), or as Ray tasks at `ray` (`sim.distributed`; a shard whose worker dies twice is
    an error, and rerunning resumes); each process calls `init(config[, parent_pid])` first, this
    one `close()` after."""
    if ray is not None:
        from sim.distributed import map_in_ray

        yield from map_in_ray(jobs, init, (config,), run, address=ray)
    elif workers <= 1 or len(jobs) <= 1:
        init(config)
        try:
            yield from (run(job) for job in jobs)
        finally:
            close()
    else:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(min(workers, len(jobs)), initializer=init, initargs=(config, os.getpid())) as pool:
            yield from pool.imap_unordered(run, jobs)


def _close_worker() -> None:
    global _worker_sampler
    if _worker_sampler is not None:
        _worker_sampler.close()
        _worker_sampler = None


def remove_partial(out_dir: Path) -> None:
    """Delete the temp files killed runs left (shards themselves are never partial)."""
    from sim.lifetime import remove_stale_temps

    remove_stale_temps(out_dir)


__all__ = [
    "GenerationConfig",
    "hard_config",
    "UserObject",
    "RenderedSample",
    "SceneSampler",
    "generate",
    "shard_samples",
    "existing_shards",
    "prepare_output",
    "remove_partial",
    "MAX_SHARDS",
]
