"""Synthetic training data: the sharded writer around `sim.sampling`'s scene samplers.

Work is split into shards of `shard_size` samples. Shard k draws everything from
`make_rng(seed, split, category, k)`, so shards are independent: any worker can make any shard,
a rerun skips the shards already on disk, and the same seed gives the same bytes.
Within a shard, each of `shard_size / views_per_instance` instances (drawn from the split's
instance pool) is loaded once and seen in `views_per_instance` random poses, joint states and
viewpoints, which keeps URDF loading off the per-sample cost.
"""
from __future__ import annotations

import multiprocessing
import os
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator


from sim import dataset
from sim.categories import build_instance, instance_ids, load_user_object
from sim.categories.instance import Instance
from sim.observe import mask_roi, part_segmentation
from sim.sampling import GenerationConfig, RenderedSample, SceneSampler, UserObject, handle_visible, hard_config
from sim.seeding import make_rng

# 1.1: samples record their scene (visib_fract, foreign_fraction, scene_id, object_index,
# num_objects, rest_pose); "hard" scenes.
GENERATOR_VERSION = "1.1"


def resolve_instances(config: GenerationConfig, cache_dir: Path) -> list[int] | Instance:
    """The split's instance-id pool, or the one user-supplied instance."""
    if config.user_object is not None:
        uo = config.user_object
        return load_user_object(config.category, uo.path, cache_dir, object_frame=uo.object_frame, scale=uo.scale)
    return [int(i) for i in instance_ids(config.split, config.num_instances)]


def shard_samples(
    sampler: SceneSampler, config: GenerationConfig, k: int, cache_dir: Path, keep_images: bool = False
) -> list[RenderedSample]:
    """All samples of shard `k`, deterministic in (seed, split, category, k)."""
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
    return out


# Worker processes -----------------------------------------------------------------------------

_worker_sampler: SceneSampler | None = None


def _worker_init(config: GenerationConfig) -> None:
    global _worker_sampler
    _worker_sampler = SceneSampler(config)


def _worker_run(job: tuple[GenerationConfig, int, str, str, bool]) -> tuple[int, int, list[RenderedSample]]:
    config, k, out_dir, cache_dir, keep_images = job
    assert _worker_sampler is not None
    rendered = shard_samples(_worker_sampler, config, k, Path(cache_dir), keep_images)
    dataset.write_npz_atomic(Path(out_dir) / dataset.shard_name(k), dataset.stack_samples([r.sample for r in rendered]))
    return k, len(rendered), rendered if keep_images else []


def _manifest(config: GenerationConfig, shards: dict[int, int], complete: bool) -> dict[str, Any]:
    return {
        "format_version": dataset.FORMAT_VERSION,
        "generator_version": GENERATOR_VERSION,
        "config": config.to_json(),
        "seed": config.seed,
        "num_samples": int(sum(shards.values())),
        "complete": complete,
        "shards": [{"index": k, "file": dataset.shard_name(k), "count": c} for k, c in sorted(shards.items())],
    }


def _check_out_dir(out_dir: Path, config: GenerationConfig) -> None:
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=out_dir, prefix=".write-test-", delete=True)
        probe.close()
    except OSError as exc:
        raise ValueError(f"cannot write to --out {out_dir}: {exc.strerror or exc}") from None
    manifest_path = out_dir / dataset.MANIFEST
    if manifest_path.exists():
        old = dataset.read_manifest(out_dir)
        # Fields added since a dataset was made compare at their defaults.
        defaults = GenerationConfig(category=config.category).to_json()
        if old.get("generator_version") != GENERATOR_VERSION or {**defaults, **old["config"]} != config.to_json():
            raise ValueError(
                f"{out_dir} already holds a dataset made with a different configuration; "
                "use another --out or delete it"
            )


def prepare_output(config: GenerationConfig, out_dir: Path, cache_dir: str | os.PathLike | None = None) -> Path:
    """Check `out_dir` and the instances before any work starts; returns the instance cache folder.

    Raises ValueError (one line) for an unwritable or mismatched `out_dir` or a bad user object.
    """
    out = Path(out_dir)
    _check_out_dir(out, config)
    remove_partial(out)
    cache = Path(cache_dir) if cache_dir is not None else out / "objects"
    cache.mkdir(parents=True, exist_ok=True)
    resolve_instances(config, cache)  # a bad user object fails here, before any worker starts
    return cache


def existing_shards(out_dir: Path, config: GenerationConfig) -> dict[int, int]:
    """Shards already complete on disk (atomic writes: a present file is a whole file)."""
    done = {}
    for k in range(config.num_shards):
        if (out_dir / dataset.shard_name(k)).is_file():
            done[k] = config.shard_count(k)
    return done


def generate(
    config: GenerationConfig,
    out_dir: str | os.PathLike,
    workers: int = 1,
    cache_dir: str | os.PathLike | None = None,
    on_sample: Callable[[int, RenderedSample], None] | None = None,
    progress: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Generate (or finish generating) a dataset in `out_dir`; returns the final manifest.

    Args:
        config: what to generate.
        out_dir: dataset folder; rerunning with the same config resumes.
        workers: processes rendering shards in parallel.
        cache_dir: where instance URDFs and meshes are cached (default `<out_dir>/objects`).
        on_sample: called in this process with (dataset index, sample with images) for every
            newly generated sample, e.g. to write a recording. Images are only kept when set.
        progress: called with the number of samples just completed.
    """
    out = Path(out_dir)
    cache = prepare_output(config, out, cache_dir)
    done = existing_shards(out, config)
    if progress and done:
        progress(sum(done.values()))
    dataset.write_json_atomic(out / dataset.MANIFEST, _manifest(config, done, complete=False))
    todo = [k for k in range(config.num_shards) if k not in done]
    keep = on_sample is not None
    jobs = [(config, k, str(out), str(cache), keep) for k in todo]

    def finished(results: Iterator[tuple[int, int, list[RenderedSample]]]) -> None:
        for k, count, rendered in results:
            done[k] = count
            dataset.write_json_atomic(out / dataset.MANIFEST, _manifest(config, done, complete=False))
            if on_sample is not None:
                for i, r in enumerate(rendered):
                    on_sample(k * config.shard_size + i, r)
            if progress:
                progress(count)

    if workers <= 1 or len(jobs) <= 1:
        _worker_init(config)
        try:
            finished(_worker_run(job) for job in jobs)
        finally:
            _close_worker()
    else:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(min(workers, len(jobs)), initializer=_worker_init, initargs=(config,)) as pool:
            finished(pool.imap_unordered(_worker_run, jobs))
    manifest = _manifest(config, done, complete=True)
    dataset.write_json_atomic(out / dataset.MANIFEST, manifest)
    return manifest


def _close_worker() -> None:
    global _worker_sampler
    if _worker_sampler is not None:
        _worker_sampler.close()
        _worker_sampler = None


def remove_partial(out_dir: Path) -> None:
    """Delete stray temp files a killed run may have left (shards themselves are never partial)."""
    for tmp in Path(out_dir).glob(".*.tmp-*"):
        tmp.unlink(missing_ok=True)


__all__ = [
    "GenerationConfig",
    "hard_config",
    "UserObject",
    "RenderedSample",
    "SceneSampler",
    "generate",
    "shard_samples",
    "handle_visible",
    "part_segmentation",
    "mask_roi",
    "existing_shards",
    "prepare_output",
    "remove_partial",
]
