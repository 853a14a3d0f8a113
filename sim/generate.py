"""Synthetic training data: render random scenes of one category and write dataset shards.

Work is split into shards of `shard_size` samples. Shard k draws everything from
`make_rng(seed, split, category, k)`, so shards are independent: any worker can make any shard,
a rerun skips the shards already on disk, and the same seed gives the same bytes.
Within a shard, each of `shard_size / views_per_instance` instances (drawn from the split's
instance pool) is loaded once and seen in `views_per_instance` random poses, joint states and
viewpoints, which keeps URDF loading off the per-sample cost.
"""
from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from sim import dataset
from sim.camera import Camera, CameraConfig, RenderResult, backproject, sample_viewpoint
from sim.categories import build_instance, get_category, instance_ids, load_user_object
from sim.categories.instance import Instance
from sim.geometry import invert_transform, transform_points
from sim.noise import DepthNoiseConfig, apply_depth_noise
from sim.seeding import make_rng
from sim.world import World, WorldConfig

GENERATOR_VERSION = "1.0"
SPLITS = ("train", "test")


@dataclass(frozen=True)
class UserObject:
    """A user's URDF or mesh standing in for instances of a category."""

    path: str
    object_frame: tuple[float, float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    scale: float = 1.0


@dataclass(frozen=True)
class GenerationConfig:
    """Everything that determines a dataset; stored in its manifest."""

    category: str
    split: str = "train"
    num: int = 1000
    seed: int = 0
    # Points per sample; None takes the category's default (1024 rigid, 2048 articulated).
    points: int | None = None
    shard_size: int = 64
    views_per_instance: int = 8
    # Size of the split's instance pool the shards draw from.
    num_instances: int = 400
    # Views with fewer valid object pixels than this are redrawn.
    min_visible_pixels: int = 200
    max_view_attempts: int = 20
    # Articulated: this fraction of samples has every joint within the lowest `closed_span` of its
    # range (closed or nearly: how open tasks start); the rest are uniform over the whole range.
    # Uniform states alone rarely show a closed cabinet, whose box shape hides which face is front.
    closed_fraction: float = 0.0
    closed_span: float = 0.1
    noise: DepthNoiseConfig = DepthNoiseConfig()
    camera: CameraConfig = CameraConfig()
    world: WorldConfig = WorldConfig()
    user_object: UserObject | None = None

    def __post_init__(self) -> None:
        get_category(self.category)  # raises on an unknown category
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}. Got {self.split!r}.")
        if self.num < 1:
            raise ValueError(f"--num must be at least 1. Got {self.num}.")
        if self.points is not None and self.points < 32:
            raise ValueError(f"--points must be at least 32. Got {self.points}.")
        if self.shard_size < 1 or self.views_per_instance < 1 or self.num_instances < 1:
            raise ValueError(
                "shard_size, views_per_instance and num_instances must be >= 1. "
                f"Got {self.shard_size}, {self.views_per_instance}, {self.num_instances}."
            )
        if not (0.0 <= self.closed_fraction <= 1.0 and 0.0 < self.closed_span <= 1.0):
            raise ValueError(f"--closed-fraction must be in [0, 1] and closed_span in (0, 1]. "
                             f"Got {self.closed_fraction}, {self.closed_span}.")

    @property
    def num_points(self) -> int:
        return self.points if self.points is not None else get_category(self.category).num_points

    @property
    def num_shards(self) -> int:
        return -(-self.num // self.shard_size)

    def shard_count(self, k: int) -> int:
        return min(self.shard_size, self.num - k * self.shard_size)

    def to_json(self) -> dict[str, Any]:
        """The config as plain JSON types (tuples become lists), as stored in the manifest."""
        return json.loads(json.dumps(dataclasses.asdict(self)))


@dataclass
class RenderedSample:
    """One sample plus the images it came from (kept only when a recording wants them)."""

    sample: dict[str, Any]
    depth_noisy: np.ndarray | None = None
    # (H, W) part index per pixel, -1 off the object.
    part_seg: np.ndarray | None = None


class SceneSampler:
    """Renders labelled samples of one instance at a time in a world it owns."""

    def __init__(self, config: GenerationConfig):
        self.config = config
        self.spec = get_category(config.category)
        self.world = World(config.world)
        self.camera = Camera(config.camera)

    def close(self) -> None:
        self.world.close()

    def load(self, instance: Instance) -> None:
        self.world.load_object(instance)

    def sample(self, rng: np.random.Generator, keep_images: bool = False) -> RenderedSample:
        """Random pose, joint states and viewpoint for the loaded instance; raises if never visible."""
        cfg = self.config
        for _ in range(cfg.max_view_attempts):
            self.world.place_object_randomly(rng, self._joint_states(rng))
            lo, hi = self.world.object_aabb()
            radius = float(np.linalg.norm(hi - lo)) / 2
            T_world_cam = sample_viewpoint(cfg.camera, (lo + hi) / 2, rng, radius)
            render = self.camera.render(self.world.client, T_world_cam)
            mask = render.seg_body == self.world.object.body_id
            roi = mask_roi(mask)
            if roi is None:
                continue
            # Only the object's region becomes points, so only it gets the (per-pixel) noise model.
            depth_roi = apply_depth_noise(render.depth[roi], cfg.noise, rng)
            offset = np.array([roi[0].start, roi[1].start])
            K_roi = self.camera.intrinsics.K.copy()
            K_roi[0, 2] -= offset[1]
            K_roi[1, 2] -= offset[0]
            points, pixels = backproject(depth_roi, K_roi, mask[roi])
            pixels += offset
            if len(points) >= cfg.min_visible_pixels:
                break
        else:
            inst = self.world.object.instance
            raise RuntimeError(
                f"{inst.category} instance {inst.instance_id}: fewer than {cfg.min_visible_pixels} object pixels "
                f"in {cfg.max_view_attempts} random views; check the camera ranges"
            )
        # Link index -> part index as a lookup table (link -1, the base, sits at slot 0).
        part_links = np.asarray(self.world.object.part_links)
        lookup = np.zeros(part_links.max() + 2, dtype=np.int8)
        lookup[part_links + 1] = np.arange(len(part_links))
        labels = lookup[render.seg_link[pixels[:, 0], pixels[:, 1]] + 1]
        n = cfg.num_points
        choice = rng.choice(len(points), size=n, replace=len(points) < n)
        sample = self._labels(T_world_cam, points[choice], labels[choice], len(points))
        if keep_images:
            obj = self.world.object
            depth = render.depth.copy()
            depth[roi] = depth_roi
            return RenderedSample(sample, depth, part_segmentation(render, obj.body_id, obj.part_links))
        return RenderedSample(sample)

    def _joint_states(self, rng: np.random.Generator) -> np.ndarray | None:
        """Joint states for the next view: None (uniform, the world's rule) or near-closed ones."""
        cfg = self.config
        if self.spec.num_joints == 0 or cfg.closed_fraction == 0.0 or rng.uniform() >= cfg.closed_fraction:
            return None
        limits = self.world.object.instance.joint_limits.reshape(-1, 2)
        return limits[:, 0] + (limits[:, 1] - limits[:, 0]) * rng.uniform(0.0, cfg.closed_span, len(limits))

    def _labels(self, T_world_cam: np.ndarray, points: np.ndarray, labels: np.ndarray, visible: int) -> dict[str, Any]:
        world = self.world
        inst = world.object.instance
        T_cam_world = invert_transform(T_world_cam)
        axes, origins, states = world.joint_params()
        T_cam_obj = T_cam_world @ world.object_pose()
        return {
            "points": points.astype(np.float32),
            "part_labels": labels.astype(np.int8),
            "T_cam_part": T_cam_world @ world.part_poses(),
            "part_extents": np.asarray(inst.part_extents, dtype=np.float32),
            "joint_type": np.asarray(inst.joint_types, dtype="<U9").reshape(-1),
            "joint_axis": (axes @ T_cam_world[:3, :3].T).reshape(-1, 3),
            "joint_origin": transform_points(T_cam_world, origins).reshape(-1, 3),
            "joint_state": states.astype(np.float64),
            "category": np.asarray(inst.category, dtype="<U16"),
            "instance_id": np.int64(inst.instance_id),
            "handle_visible": np.bool_(handle_visible(inst, T_cam_obj, points)),
            "intrinsics": self.camera.intrinsics.K,
            "T_world_cam": np.asarray(T_world_cam, dtype=np.float64),
            "T_cam_obj": T_cam_obj,
            "extents": np.asarray(inst.extents, dtype=np.float32),
            "num_visible": np.int64(visible),
        }


def mask_roi(mask: np.ndarray, margin: int = 3) -> tuple[slice, slice] | None:
    """Row and column slices of the bounding box of `mask` (H, W) grown by `margin` pixels.

    The margin keeps the pixels just outside the object, which edge dropout needs to see the
    depth jump at the silhouette. None when the mask is empty.
    """
    rows = np.flatnonzero(mask.any(axis=1))
    if len(rows) == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    h, w = mask.shape
    return (slice(max(rows[0] - margin, 0), min(rows[-1] + margin + 1, h)),
            slice(max(cols[0] - margin, 0), min(cols[-1] + margin + 1, w)))


def part_segmentation(render: RenderResult, body_id: int, part_links: tuple[int, ...]) -> np.ndarray:
    """(H, W) int32 part index per pixel of the object `body_id`, -1 elsewhere."""
    seg = np.full(render.seg_body.shape, -1, dtype=np.int32)
    on_object = render.seg_body == body_id
    for p, link in enumerate(part_links):
        seg[on_object & (render.seg_link == link)] = p
    return seg


def handle_visible(instance: Instance, T_cam_obj: np.ndarray, points: np.ndarray, min_points: int = 10) -> bool:
    """Whether a category's asymmetric feature (the mug handle) is in view.

    True for categories that have no such feature. For the mug: at least `min_points` observed
    points fall inside the handle's canonical box (`features["handle_box_min"/"handle_box_max"]`).
    """
    feats = instance.features
    if "handle_box_min" not in feats:
        return True
    canonical = transform_points(invert_transform(T_cam_obj), points)
    lo, hi = np.asarray(feats["handle_box_min"]), np.asarray(feats["handle_box_max"])
    inside = np.all((canonical >= lo) & (canonical <= hi), axis=1)
    return bool(inside.sum() >= min_points)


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
    old = _read_old_manifest(out_dir)
    # A manifest of a run that wrote nothing (it failed on a bad user object, say) holds nothing
    # to protect, so it must not block the corrected command.
    if old is not None and (old.get("shards") or _shard_files(out_dir)):
        # Fields added since a dataset was made compare at their defaults.
        defaults = GenerationConfig(category=config.category).to_json()
        if {**defaults, **old["config"]} != config.to_json():
            raise ValueError(
                f"{out_dir} already holds a dataset made with a different configuration; "
                "use another --out or delete it"
            )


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

    if workers <= 1 or len(jobs) <= 1:
        _worker_init(config)
        try:
            finished(_worker_run(job) for job in jobs)
        finally:
            _close_worker()
    else:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(min(workers, len(jobs)), initializer=_worker_init, initargs=(config, os.getpid())) as pool:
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
    """Delete the temp files killed runs left (shards themselves are never partial)."""
    from sim.lifetime import remove_stale_temps

    remove_stale_temps(out_dir)


__all__ = [
    "GenerationConfig",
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
    "MAX_SHARDS",
]
