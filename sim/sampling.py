"""Labelled samples of one category: what a dataset holds and the scenes it is drawn from.

Two kinds of scene (`GenerationConfig.scene`):
- "single": one upright object per view on an empty table, re-posed for every view.
- "hard": 2 to 6 objects of any categories (`sim.scene`: placed without overlap, some toppled,
  settled by physics); the requested category's object is the target and every view of the
  scene yields one sample of it. Views come from a wide camera range and masks carry errors
  (`sim.masks`); see `hard_config`.
Both turn frames into points through the one observation pipeline, `sim.observe.observe_object`.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.camera import Camera, CameraConfig, sample_viewpoint
from sim.categories import CATEGORIES, UserObject, build_instance, get_category, instance_ids
from sim.categories.instance import Instance
from sim.geometry import invert_transform, transform_points
from sim.masks import MaskErrorConfig
from sim.noise import DepthNoiseConfig
from sim.observe import ObjectView, ObservationConfig, observe_object, part_segmentation, visible_fraction
from sim.scene import ClutterConfig, SceneObject, place_objects
from sim.world import ObjectBody, World, WorldConfig

SPLITS = ("train", "test")
SCENES = ("single", "hard")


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
    # Views of one instance ("single") or of one scene ("hard").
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
    # The kind of scene (module docstring) and, for "hard", its objects.
    scene: str = "single"
    mask_errors: MaskErrorConfig = MaskErrorConfig()
    clutter: ClutterConfig = ClutterConfig()
    num_objects: tuple[int, int] = (2, 6)
    # Distractors are drawn from the first `distractor_instances` ids of their category's split.
    distractor_instances: int = 50
    distractor_categories: tuple[str, ...] = tuple(CATEGORIES)
    # Hard scenes: this fraction of views looks at the target from behind a random neighbour
    # (azimuth within `occluding_view_deg` of the neighbour's direction, elevation at most
    # `occluding_view_max_elevation_deg`), so that training sees occlusion often; the rest take
    # the camera's full ranges.
    occluding_view_fraction: float = 0.5
    occluding_view_deg: float = 30.0
    occluding_view_max_elevation_deg: float = 35.0

    def __post_init__(self) -> None:
        get_category(self.category)  # raises on an unknown category
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}. Got {self.split!r}.")
        if self.scene not in SCENES:
            raise ValueError(f"--scene must be one of {SCENES}. Got {self.scene!r}.")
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
        lo, hi = self.num_objects
        if not 1 <= lo <= hi:
            raise ValueError(f"num_objects must be (low, high) with 1 <= low <= high. Got {self.num_objects}.")
        for name in self.distractor_categories:
            get_category(name)
        if self.distractor_instances < 1:
            raise ValueError(f"distractor_instances must be >= 1. Got {self.distractor_instances}.")
        if not 0.0 <= self.occluding_view_fraction <= 1.0:
            raise ValueError(f"occluding_view_fraction must be in [0, 1]. Got {self.occluding_view_fraction}.")

    @property
    def num_points(self) -> int:
        return self.points if self.points is not None else get_category(self.category).num_points

    @property
    def num_shards(self) -> int:
        return -(-self.num // self.shard_size)

    def shard_count(self, k: int) -> int:
        return min(self.shard_size, self.num - k * self.shard_size)

    @property
    def observation(self) -> ObservationConfig:
        return ObservationConfig(noise=self.noise, mask_errors=self.mask_errors)

    def to_json(self) -> dict[str, Any]:
        """The config as plain JSON types (tuples become lists), as stored in the manifest."""
        return json.loads(json.dumps(dataclasses.asdict(self)))


# The "hard" preset: a wide camera range (elevation 5 to 88 deg, distance up to 1.6 m) and the
# mask-error model on; the clutter defaults of `sim.scene.ClutterConfig` (30 % of rigid objects
# toppled) and 2 to 6 objects.
HARD_CAMERA = CameraConfig(min_distance=0.45, max_distance=1.6, min_elevation_deg=5.0, max_elevation_deg=88.0)
HARD_MASK_ERRORS = MaskErrorConfig(enabled=True)


def hard_config(category: str, **overrides: Any) -> GenerationConfig:
    """The documented "hard" preset for `category`; `overrides` set any other field."""
    fields = dict(scene="hard", camera=HARD_CAMERA, mask_errors=HARD_MASK_ERRORS, num_objects=(2, 6))
    fields.update(overrides)
    return GenerationConfig(category=category, **fields)


@dataclass
class RenderedSample:
    """One sample plus the images it came from (kept only when a recording wants them)."""

    sample: dict[str, Any]
    depth_noisy: np.ndarray | None = None
    # (H, W) part index per pixel, -1 off the object.
    part_seg: np.ndarray | None = None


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


@dataclass(frozen=True)
class SceneLabels:
    """What a sample records about the scene around its object (single scenes: the defaults)."""

    scene_id: int
    object_index: int = 0
    num_objects: int = 1
    visib_fract: float = 1.0
    rest_pose: str = "upright"


def sample_labels(world: World, body: ObjectBody, K: np.ndarray, T_world_cam: np.ndarray, view: ObjectView,
                  choice: np.ndarray, scene: SceneLabels) -> dict[str, Any]:
    """The dataset dict (sim.dataset) of `body` seen in `view`, its points resampled by `choice`."""
    inst = body.instance
    T_cam_world = invert_transform(T_world_cam)
    axes, origins, states = world.joint_params(body)
    T_cam_obj = T_cam_world @ world.object_pose(body)
    points, labels = view.points[choice], view.part_labels[choice]
    return {
        "points": points.astype(np.float32),
        "part_labels": labels.astype(np.int8),
        "T_cam_part": T_cam_world @ world.part_poses(body),
        "part_extents": np.asarray(inst.part_extents, dtype=np.float32),
        "joint_type": np.asarray(inst.joint_types, dtype="<U9").reshape(-1),
        "joint_axis": (axes @ T_cam_world[:3, :3].T).reshape(-1, 3),
        "joint_origin": transform_points(T_cam_world, origins).reshape(-1, 3),
        "joint_state": states.astype(np.float64),
        "category": np.asarray(inst.category, dtype="<U16"),
        "instance_id": np.int64(inst.instance_id),
        # Foreign points (label -1) never count towards the handle being seen.
        "handle_visible": np.bool_(handle_visible(inst, T_cam_obj, points[labels >= 0])),
        "intrinsics": np.asarray(K, dtype=np.float64),
        "T_world_cam": np.asarray(T_world_cam, dtype=np.float64),
        "T_cam_obj": T_cam_obj,
        "extents": np.asarray(inst.extents, dtype=np.float32),
        "num_visible": np.int64(view.num_points),
        "visib_fract": np.float32(scene.visib_fract),
        "foreign_fraction": np.float32(np.mean(labels < 0) if len(labels) else 0.0),
        "scene_id": np.int64(scene.scene_id),
        "object_index": np.int64(scene.object_index),
        "num_objects": np.int64(scene.num_objects),
        "rest_pose": np.asarray(scene.rest_pose, dtype="<U11"),
    }


def _never_visible(inst: Instance, cfg: GenerationConfig) -> RuntimeError:
    return RuntimeError(
        f"{inst.category} instance {inst.instance_id}: fewer than {cfg.min_visible_pixels} object pixels "
        f"in {cfg.max_view_attempts} random views; check the camera ranges"
    )


class SceneSampler:
    """Renders labelled samples of one category in a world it owns.

    `load(instance)` sets the instance to sample; `sample(rng)` draws one view (for "hard"
    scenes, the next view of the current scene, building a new scene around the instance every
    `views_per_instance` samples or when the target is hidden).
    """

    def __init__(self, config: GenerationConfig, cache_dir: str | None = None):
        self.config = config
        self.spec = get_category(config.category)
        self.world = World(config.world)
        self.camera = Camera(config.camera)
        self.cache_dir = cache_dir
        self.instance: Instance | None = None
        self._scene: list[SceneObject] = []
        self._scene_views = 0
        self.scene_id = 0

    def close(self) -> None:
        self.world.close()

    def load(self, instance: Instance) -> None:
        self.instance = instance
        if self.config.scene == "single":
            self.world.load_object(instance)
        else:
            self._scene = []  # the next sample builds a scene around it

    def sample(self, rng: np.random.Generator, keep_images: bool = False) -> RenderedSample:
        """One labelled view; raises RuntimeError if the object is never visible enough."""
        if self.config.scene == "single":
            return self._sample_single(rng, keep_images)
        return self._sample_hard(rng, keep_images)

    # Single-object scenes -------------------------------------------------------------------

    def _sample_single(self, rng: np.random.Generator, keep_images: bool) -> RenderedSample:
        cfg, world = self.config, self.world
        body = world.object
        for _ in range(cfg.max_view_attempts):
            world.place_object_randomly(rng, self._joint_states(rng))
            lo, hi = world.object_aabb()
            radius = float(np.linalg.norm(hi - lo)) / 2
            T_world_cam = sample_viewpoint(cfg.camera, (lo + hi) / 2, rng, radius)
            render = self.camera.render(world.client, T_world_cam)
            view = observe_object(render, body.body_id, body.part_links, self.camera.intrinsics.K, rng,
                                  cfg.observation)
            if view.num_points >= cfg.min_visible_pixels:
                break
        else:
            raise _never_visible(body.instance, cfg)
        self.scene_id += 1
        return self._finish(body, T_world_cam, view, render, SceneLabels(self.scene_id - 1), rng, keep_images)

    def _joint_states(self, rng: np.random.Generator) -> np.ndarray | None:
        """Joint states for the next view: None (uniform, the world's rule) or near-closed ones."""
        cfg = self.config
        if self.spec.num_joints == 0 or cfg.closed_fraction == 0.0 or rng.uniform() >= cfg.closed_fraction:
            return None
        limits = self.instance.joint_limits.reshape(-1, 2)
        return limits[:, 0] + (limits[:, 1] - limits[:, 0]) * rng.uniform(0.0, cfg.closed_span, len(limits))

    def _finish(self, body: ObjectBody, T_world_cam: np.ndarray, view: ObjectView, render, scene: SceneLabels,
                rng: np.random.Generator, keep_images: bool) -> RenderedSample:
        n = self.config.num_points
        choice = rng.choice(view.num_points, size=n, replace=view.num_points < n)
        sample = sample_labels(self.world, body, self.camera.intrinsics.K, T_world_cam, view, choice, scene)
        if keep_images:
            return RenderedSample(sample, view.depth, part_segmentation(render, body.body_id, body.part_links))
        return RenderedSample(sample)

    # Cluttered scenes -----------------------------------------------------------------------

    def _distractors(self, rng: np.random.Generator) -> list[Instance]:
        cfg = self.config
        lo, hi = cfg.num_objects
        count = int(rng.integers(lo, hi + 1)) - 1
        out = []
        for _ in range(count):
            category = cfg.distractor_categories[int(rng.integers(len(cfg.distractor_categories)))]
            ids = instance_ids(cfg.split, cfg.distractor_instances)
            out.append(build_instance(category, int(ids[int(rng.integers(len(ids)))]), self.cache_dir))
        return out

    def _new_scene(self, rng: np.random.Generator) -> None:
        cfg = self.config
        # A fresh simulator per scene: settling then depends on the scene's draws alone, never on
        # the scenes this worker built before, so shards are the same bytes on any worker.
        self.world.close()
        self.world = World(cfg.world)
        instances = [self.instance, *self._distractors(rng)]
        states = [self._joint_states(rng)] + [None] * (len(instances) - 1)
        self._scene = place_objects(self.world, instances, rng, cfg.clutter, joint_states=states)
        self._scene_views = 0
        self.scene_id += 1

    def _target(self) -> SceneObject | None:
        first = self._scene[0] if self._scene else None
        return first if first is not None and first.instance is self.instance else None

    def _sample_hard(self, rng: np.random.Generator, keep_images: bool) -> RenderedSample:
        cfg = self.config
        for _ in range(cfg.max_view_attempts):
            if self._target() is None or self._scene_views >= cfg.views_per_instance:
                self._new_scene(rng)
                if self._target() is None:  # the target rolled off the table
                    continue
            world, target = self.world, self._target()
            body = target.body
            lo, hi = world.object_aabb(body)
            radius = float(np.linalg.norm(hi - lo)) / 2
            T_world_cam = sample_viewpoint(self._view_range(target, rng), (lo + hi) / 2, rng, radius)
            # Only the target's surroundings, as far as a mask error can reach, are rendered.
            margin = cfg.mask_errors.max_reach_px + cfg.observation.roi_margin if cfg.mask_errors.enabled else 8
            window = self.camera.window_around(T_world_cam, lo, hi, margin)
            render = self.camera.render(world.client, T_world_cam, window)
            view = observe_object(render, body.body_id, body.part_links, self.camera.intrinsics.K, rng,
                                  cfg.observation)
            if view.num_points < cfg.min_visible_pixels:
                self._scene_views += 1  # a scene whose target keeps hiding is replaced in time
                continue
            alone = self._pixels_alone(body, T_world_cam, self.camera.window_around(T_world_cam, lo, hi, 2))
            labels = SceneLabels(scene_id=self.scene_id - 1, object_index=0, num_objects=len(self._scene),
                                 visib_fract=visible_fraction(int(view.true_mask.sum()), alone),
                                 rest_pose=target.rest_pose)
            self._scene_views += 1
            return self._finish(body, T_world_cam, view, render, labels, rng, keep_images)
        raise _never_visible(self.instance, cfg)

    def _view_range(self, target: SceneObject, rng: np.random.Generator) -> CameraConfig:
        """The camera ranges of the next view: the full azimuth range, or behind a neighbour."""
        cfg = self.config
        others = [o for o in self._scene if o is not target]
        if not others or rng.uniform() >= cfg.occluding_view_fraction:
            return cfg.camera
        other = others[int(rng.integers(len(others)))]
        d = self.world.object_pose(other.body)[:2, 3] - self.world.object_pose(target.body)[:2, 3]
        azimuth = float(np.degrees(np.arctan2(d[1], d[0])))
        top = max(min(cfg.occluding_view_max_elevation_deg, cfg.camera.max_elevation_deg), cfg.camera.min_elevation_deg)
        return dataclasses.replace(cfg.camera, min_azimuth_deg=azimuth - cfg.occluding_view_deg,
                                   max_azimuth_deg=azimuth + cfg.occluding_view_deg, max_elevation_deg=top)

    def _pixels_alone(self, body: ObjectBody, T_world_cam: np.ndarray, window: tuple[slice, slice] | None) -> int:
        """Pixels of `body` in a render with every other object moved out of view."""
        c = self.world.client
        others = [o.body for o in self._scene if o.body is not body]
        saved = [c.getBasePositionAndOrientation(o.body_id) for o in others]
        for k, o in enumerate(others):
            c.resetBasePositionAndOrientation(o.body_id, [0.0, 0.0, -50.0 - 5.0 * k], saved[k][1])
        try:
            render = self.camera.render(c, T_world_cam, window)
        finally:
            for o, (pos, quat) in zip(others, saved):
                c.resetBasePositionAndOrientation(o.body_id, pos, quat)
        return int((render.seg_body == body.body_id).sum())


__all__ = ["GenerationConfig", "UserObject", "RenderedSample", "SceneSampler", "SceneLabels", "SPLITS", "SCENES",
           "HARD_CAMERA", "HARD_MASK_ERRORS", "hard_config", "handle_visible", "sample_labels"]
