"""BOP export: the generator's scenes written in the BOP format, every object of every view annotated.

`export_bop(config, out_dir)` draws the same shards as `sim.generate.generate` (the same seed gives
the same scenes and views as the npz dataset) and, after each view, renders that view whole:

    OUT/camera.json                      default intrinsics, depth_scale
    OUT/models/obj_{obj_id:06d}.ply      one model per rigid part, mm, its frame at the part's box centre
    OUT/models/models_info.json          diameter, min_x/y/z, size_x/y/z (mm), declared symmetries
    OUT/models/models_flow6d.json        obj_id -> category, instance_id, part, part_name
    OUT/{split}/{scene_id:06d}/          one BOP scene per shard, one image per sample
        scene_camera.json                cam_K, depth_scale, cam_R_w2c, cam_t_w2c (mm)
        scene_gt.json                    per image, per (object, part): cam_R_m2c, cam_t_m2c (mm), obj_id
        scene_gt_info.json               bbox_obj, bbox_visib, px_count_all/valid/visib, visib_fract
        scene_gt_flow6d.json             per entry: category, instance, part, joint states, rest pose
        rgb/ depth/ nocs/ {im_id:06d}.png
        mask/ mask_visib/ {im_id:06d}_{gt_id:06d}.png
    OUT/flow6d_bop.json                  configuration, finished scenes

Every rigid part is its own BOP object (an articulated object gives one gt entry per part, each
with its own pose and model). Depth is the renderer's exact z-depth (no sensor noise; the noise and
mask-error models shape the npz samples' points only). `mask` is a part's silhouette rendered
alone (nothing else in the scene, not even the object's other parts); `mask_visib` its pixels in
the full render; `px_count_all` and `bbox_obj` count the silhouette whole, beyond the image border
too, so `visib_fract` = px_count_visib / px_count_all falls with truncation as in BOP. A scene
folder is written under a temp name and renamed when complete, so an
interrupted export resumes with its finished scenes untouched. Layout and units: docs/bop.md.
"""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from sim.bullet import new_client, pybullet
from sim.camera import Camera, CameraConfig, Intrinsics, backproject
from sim.categories import build_instance, get_category
from sim.categories.instance import Instance
from sim.categories.registry import SPLIT_IDS
from sim.dataset import write_bytes_atomic
from sim.generate import GENERATOR_VERSION, map_shards, resolve_instances, shard_samples, with_defaults
from sim.geometry import invert_transform, make_transform, matrix_to_quat
from sim.observe import visible_fraction
from sim.png import encode_png
from sim.sampling import GenerationConfig, RenderedSample, SceneSampler
from sim.scene import rest_pose_of

BOP_MANIFEST = "flow6d_bop.json"
# 1.0: first BOP export.
BOP_EXPORT_VERSION = "1.0"
# Depth PNG unit in mm (BOP's depth_scale): 0.1 mm steps, up to 6.55 m.
DEPTH_SCALE = 0.1
MODELS_DIR = "models"
# BOP file names hold 6-digit object ids.
MAX_OBJ_ID = 999_999


# Object ids -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class BopObject:
    """What one BOP object id stands for: one rigid part of one instance."""

    obj_id: int
    category: str
    instance_id: int
    part: int
    part_name: str


class ObjectIds:
    """obj_id of every (category, instance_id, part) a configuration can draw, fixed up front.

    Ids are numbered over blocks of instance ids: the target category's pool (or the one user
    object), then each distractor category's pool in the order the configuration lists them, each
    instance's parts in the category's order, starting at 1. Any worker, in any order, gives a part
    the same id, and ids do not depend on which instances a run happens to draw.
    """

    def __init__(self, config: GenerationConfig, user_instance_id: int | None = None):
        blocks: list[tuple[str, int, int]] = []  # (category, first instance id, count)
        lo = SPLIT_IDS[config.split][0]
        if user_instance_id is not None:
            blocks.append((config.category, int(user_instance_id), 1))
        else:
            blocks.append((config.category, lo, config.num_instances))
        if config.scene == "hard":
            for name in config.distractor_categories:
                if name == config.category and user_instance_id is None:
                    blocks[0] = (name, lo, max(config.num_instances, config.distractor_instances))
                else:
                    blocks.append((name, lo, config.distractor_instances))
        self._blocks = []
        offset = 0
        for name, first, count in blocks:
            parts = get_category(name).num_parts
            self._blocks.append((name, first, count, parts, offset))
            offset += count * parts
        if offset > MAX_OBJ_ID:
            raise ValueError(f"the configuration can draw {offset} object parts; BOP object ids allow at most "
                             f"{MAX_OBJ_ID} (lower --instances)")

    def obj_id(self, category: str, instance_id: int, part: int) -> int:
        for name, first, count, parts, offset in self._blocks:
            if name == category and first <= instance_id < first + count and 0 <= part < parts:
                return 1 + offset + (instance_id - first) * parts + part
        raise KeyError(f"{category} instance {instance_id} part {part} is outside this configuration's pools")

    def lookup(self, obj_id: int) -> BopObject:
        for name, first, count, parts, offset in self._blocks:
            if offset < obj_id <= offset + count * parts:
                index, part = divmod(obj_id - 1 - offset, parts)
                return BopObject(obj_id, name, first + index, part, get_category(name).part_names[part])
        raise KeyError(f"obj_id {obj_id} is outside this configuration")


# Models ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PartModel:
    """One part's visual mesh in its BOP model frame (the part's box frame), millimetres.

    Attributes:
        vertices: (V, 3) float64 mm.
        normals: (V, 3) float64 unit vertex normals.
        faces: (F, 3) int64 vertex indices.
        colour: (3,) uint8 the part's colour in the URDF.
    """

    vertices: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    colour: np.ndarray


def part_visuals(instance: Instance) -> list[tuple[Path, np.ndarray]]:
    """(visual mesh path, rgba (4,)) of each part, read from the instance's URDF.

    The visual sits at its link's origin (`sim.categories.urdf` writes it so), in link axes.
    """
    root = ET.parse(instance.urdf_path).getroot()
    links = {link.get("name"): link for link in root.iter("link")}
    out = []
    for name in instance.part_link_names:
        visual = links[name].find("visual")
        mesh = visual.find("geometry/mesh") if visual is not None else None
        if mesh is None:
            raise ValueError(f"{instance.urdf_path}: link {name!r} has no visual mesh to export")
        colour = visual.find("material/color")
        rgba = np.array([float(x) for x in colour.get("rgba").split()]) if colour is not None else np.full(4, 0.7)
        out.append((instance.urdf_path.parent / mesh.get("filename"), rgba))
    return out


@lru_cache(maxsize=64)
def _load_mesh(path: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    import trimesh

    mesh = trimesh.load(path, process=False, force="mesh")
    return (np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64),
            np.asarray(mesh.vertex_normals, dtype=np.float64))


def part_model(instance: Instance, part: int) -> PartModel:
    """Part `part` of `instance` as its BOP model: the rendered visual mesh moved from the link frame
    into the part's box frame (T_link_part) and scaled to mm."""
    path, rgba = part_visuals(instance)[part]
    vertices, faces, normals = _load_mesh(str(path))
    T_part_link = invert_transform(instance.T_link_part[part])
    R, t = T_part_link[:3, :3], T_part_link[:3, 3]
    colour = np.clip(np.round(rgba[:3] * 255), 0, 255).astype(np.uint8)
    return PartModel((vertices @ R.T + t) * 1000.0, normals @ R.T, faces, colour)


def encode_ply(model: PartModel) -> bytes:
    """ASCII PLY with vertex positions (mm), normals and colour, as BOP models are stored."""
    v, n, f = model.vertices, model.normals, model.faces
    r, g, b = (int(c) for c in model.colour)
    lines = ["ply", "format ascii 1.0", "comment flow6d-grasp BOP model, millimetres",
             f"element vertex {len(v)}", *(f"property float {a}" for a in ("x", "y", "z", "nx", "ny", "nz")),
             "property uchar red", "property uchar green", "property uchar blue",
             f"element face {len(f)}", "property list uchar int vertex_indices", "end_header"]
    lines += [f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {q[0]:.6f} {q[1]:.6f} {q[2]:.6f} {r} {g} {b}" for p, q in zip(v, n)]
    lines += [f"3 {a} {b_} {c}" for a, b_, c in f]
    return ("\n".join(lines) + "\n").replace("-0.000000", "0.000000").encode()


def _rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def model_info(model: PartModel, category: str, part: int) -> dict[str, Any]:
    """models_info.json entry: diameter (largest vertex distance), box min and size (mm) and, for a
    rigid category, the symmetries it declares (`sim.categories.spec`): continuous about z, n-fold
    about z, a half turn about x (flip)."""
    from scipy.spatial import ConvexHull
    from scipy.spatial.distance import pdist

    v = model.vertices
    hull = v[ConvexHull(v).vertices]
    lo, hi = v.min(axis=0), v.max(axis=0)
    info: dict[str, Any] = {"diameter": float(pdist(hull).max())}
    for axis, name in enumerate("xyz"):
        info[f"min_{name}"] = float(lo[axis])
        info[f"size_{name}"] = float(hi[axis] - lo[axis])
    spec = get_category(category)
    if spec.articulated or part != 0:
        return info
    rotations = [] if spec.symmetric else [_rotation_z(2 * np.pi * k / spec.discrete_symmetry)
                                           for k in range(1, spec.discrete_symmetry)]
    if spec.flip_symmetric:
        flip = np.diag([1.0, -1.0, -1.0])
        rotations = rotations + [flip] + [R @ flip for R in rotations]
    if spec.symmetric:
        info["symmetries_continuous"] = [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]
    if rotations:
        info["symmetries_discrete"] = [(np.round(make_transform(R, np.zeros(3)), 12) + 0.0).reshape(-1).tolist()
                                       for R in rotations]
    return info


# Rendering a view -----------------------------------------------------------------------------

class SilhouetteRenderer:
    """Renders one part alone: its visual mesh as a body in a bare simulator of its own.

    The sampler's world is never touched (no body moved, none added), so exporting a view cannot
    change what the generator draws next. The camera's frame is padded by half its size on every
    side, so that a silhouette cut by the image border is counted whole, as BOP counts
    `px_count_all` and `bbox_obj`.
    """

    def __init__(self, config: CameraConfig):
        intr = config.intrinsics
        self.pad = (intr.height // 2, intr.width // 2)  # rows, columns on each side
        self.size = (intr.height, intr.width)
        padded = Intrinsics(width=intr.width + 2 * self.pad[1], height=intr.height + 2 * self.pad[0], fx=intr.fx,
                            fy=intr.fy, cx=intr.cx + self.pad[1], cy=intr.cy + self.pad[0])
        self.camera = Camera(dataclasses.replace(config, intrinsics=padded))
        self.client = new_client(False)
        self._shapes: dict[str, int] = {}

    def close(self) -> None:
        self.client.disconnect()

    def mask(self, T_world_cam: np.ndarray, mesh: Path, T_world_link: np.ndarray,
             box: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """(H + 2 pad, W + 2 pad) bool pixels of `mesh` at `T_world_link`, alone; `box` (lo, hi)
        bounds it in the world. Image pixel (r, c) is padded pixel (r + pad rows, c + pad columns)."""
        c = self.client
        key = str(mesh)
        if key not in self._shapes:
            self._shapes[key] = c.createVisualShape(pybullet.GEOM_MESH, fileName=key)
        body = c.createMultiBody(baseMass=0.0, baseVisualShapeIndex=self._shapes[key],
                                 basePosition=T_world_link[:3, 3].tolist(),
                                 baseOrientation=matrix_to_quat(T_world_link[:3, :3]).tolist())
        try:
            window = self.camera.window_around(T_world_cam, box[0], box[1], 2)
            render = self.camera.render(c, T_world_cam, window)
        finally:
            c.removeBody(body)
        return render.seg_body == body

    def crop(self, padded: np.ndarray) -> np.ndarray:
        """The image's own pixels of a padded mask."""
        (r, c), (h, w) = self.pad, self.size
        return padded[r:r + h, c:c + w]


def _bbox(mask: np.ndarray, offset: tuple[int, int] = (0, 0)) -> list[int]:
    """BOP's [x, y, width, height] of a mask's pixels (`misc.calc_2d_bbox`: width = x_max - x_min),
    shifted by `offset` (rows, columns); [-1, -1, -1, -1] when it is empty."""
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        return [-1, -1, -1, -1]
    return [int(cols.min() - offset[1]), int(rows.min() - offset[0]), int(cols.max() - cols.min()),
            int(rows.max() - rows.min())]


def _floats(a: np.ndarray, scale: float = 1.0) -> list[float]:
    return [float(x) + 0.0 for x in (np.asarray(a, dtype=np.float64) * scale).reshape(-1)]


def nocs_encode(points_model_mm: np.ndarray, info: dict[str, Any]) -> np.ndarray:
    """(N, 3) uint8 NOCS colours of model-frame points: p / d + 0.5 scaled to 0..255, d the
    diagonal of the model's box (models_info sizes), so the box fits the unit cube centred at 0.5."""
    diag = float(np.linalg.norm([info["size_x"], info["size_y"], info["size_z"]]))
    return np.clip(np.round((points_model_mm / diag + 0.5) * 255.0), 0, 255).astype(np.uint8)


class SceneWriter:
    """Writes one BOP scene folder (one shard), image by image, then publishes it by a rename."""

    def __init__(self, final_dir: Path, models_dir: Path, ids: ObjectIds, silhouettes: SilhouetteRenderer):
        self.final_dir = final_dir
        self.dir = final_dir.with_name(f".{final_dir.name}.tmp-{os.getpid()}")
        shutil.rmtree(self.dir, ignore_errors=True)
        for sub in ("rgb", "depth", "nocs", "mask", "mask_visib"):
            (self.dir / sub).mkdir(parents=True)
        self.models_dir = models_dir
        self.ids = ids
        self.silhouettes = silhouettes
        self.camera: dict[str, Any] = {}
        self.gt: dict[str, Any] = {}
        self.gt_info: dict[str, Any] = {}
        self.gt_flow6d: dict[str, Any] = {}
        self._infos: dict[int, dict[str, Any]] = {}

    def _model(self, instance: Instance, part: int, obj_id: int) -> dict[str, Any]:
        """The part's models_info entry; its PLY is written once (atomically) for the whole export."""
        if obj_id not in self._infos:
            model = part_model(instance, part)
            path = self.models_dir / f"obj_{obj_id:06d}.ply"
            if not path.exists():
                write_bytes_atomic(path, encode_ply(model))
            self._infos[obj_id] = model_info(model, instance.category, part)
        return self._infos[obj_id]

    def add(self, sampler: SceneSampler, rendered: RenderedSample) -> None:
        """Render the sampler's current view whole and write image `len(self.gt)` of the scene."""
        world, camera = sampler.world, sampler.camera
        T_world_cam = np.asarray(rendered.sample["T_world_cam"], dtype=np.float64)
        T_cam_world = invert_transform(T_world_cam)
        K = camera.intrinsics.K
        frame = camera.render(world.client, T_world_cam, rgb=True)
        im = len(self.gt)
        depth_units = np.round(frame.depth.astype(np.float64) * 1000.0 / DEPTH_SCALE)
        depth_png = np.clip(depth_units, 0, 65535).astype(np.uint16)
        nocs = np.zeros(frame.depth.shape + (3,), dtype=np.uint8)
        gts, infos, extra = [], [], []
        for index, obj in enumerate(world.objects):
            inst = obj.instance
            T_world_link = world.link_poses(obj)
            visuals = part_visuals(inst)
            states = world.joint_states(obj)
            rest = rest_pose_of(world.object_pose(obj))
            for p in range(inst.num_parts):
                obj_id = self.ids.obj_id(inst.category, inst.instance_id, p)
                info = self._model(inst, p, obj_id)
                T_world_part = T_world_link[p] @ inst.T_link_part[p]
                T_cam_part = T_cam_world @ T_world_part
                lo = np.array([info["min_x"], info["min_y"], info["min_z"]]) / 1000.0
                hi = lo + np.array([info["size_x"], info["size_y"], info["size_z"]]) / 1000.0
                corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
                world_corners = corners @ T_world_part[:3, :3].T + T_world_part[:3, 3]
                padded = self.silhouettes.mask(T_world_cam, visuals[p][0], T_world_link[p],
                                               (world_corners.min(axis=0), world_corners.max(axis=0)))
                full = self.silhouettes.crop(padded)
                visib = (frame.seg_body == obj.body_id) & (frame.seg_link == obj.part_links[p])
                k = len(gts)
                for sub, mask in (("mask", full), ("mask_visib", visib)):
                    (self.dir / sub / f"{im:06d}_{k:06d}.png").write_bytes(encode_png(mask.astype(np.uint8) * 255))
                points, pixels = backproject(frame.depth, K, visib)
                if len(points):
                    T_part_cam = invert_transform(T_cam_part)
                    model_mm = (points @ T_part_cam[:3, :3].T + T_part_cam[:3, 3]) * 1000.0
                    nocs[pixels[:, 0], pixels[:, 1]] = nocs_encode(model_mm, info)
                gts.append({"cam_R_m2c": _floats(T_cam_part[:3, :3]), "cam_t_m2c": _floats(T_cam_part[:3, 3], 1000.0),
                            "obj_id": obj_id})
                px_all, px_visib = int(padded.sum()), int(visib.sum())
                # As BOP: the whole silhouette's box and count, even where the image border cuts it;
                # no box for an object that shows no pixel.
                bbox_obj = _bbox(padded, self.silhouettes.pad) if px_visib else [-1, -1, -1, -1]
                infos.append({"bbox_obj": bbox_obj, "bbox_visib": _bbox(visib), "px_count_all": px_all,
                              "px_count_valid": int((full & (depth_png > 0)).sum()), "px_count_visib": px_visib,
                              "visib_fract": visible_fraction(px_visib, px_all)})
                extra.append({"category": inst.category, "instance_id": int(inst.instance_id), "object_index": index,
                              "part": p, "part_name": inst.part_link_names[p], "joint_state": _floats(states),
                              "rest_pose": rest})
        (self.dir / "rgb" / f"{im:06d}.png").write_bytes(encode_png(frame.rgb))
        (self.dir / "depth" / f"{im:06d}.png").write_bytes(encode_png(depth_png))
        (self.dir / "nocs" / f"{im:06d}.png").write_bytes(encode_png(nocs))
        self.camera[str(im)] = {"cam_K": _floats(K), "depth_scale": DEPTH_SCALE,
                                "cam_R_w2c": _floats(T_cam_world[:3, :3]),
                                "cam_t_w2c": _floats(T_cam_world[:3, 3], 1000.0)}
        self.gt[str(im)] = gts
        self.gt_info[str(im)] = infos
        self.gt_flow6d[str(im)] = {"sim_scene_id": int(rendered.sample["scene_id"]), "entries": extra}

    def finish(self) -> None:
        """Write the scene's JSON files and publish the folder under its final name."""
        for name, data in (("scene_camera", self.camera), ("scene_gt", self.gt), ("scene_gt_info", self.gt_info),
                           ("scene_gt_flow6d", self.gt_flow6d)):
            (self.dir / f"{name}.json").write_text(_dumps(data))
        os.replace(self.dir, self.final_dir)


def _dumps(data: dict[str, Any]) -> str:
    """JSON with keys in insertion order (image and object ids in numeric order), one key a line."""
    lines = [f"  {json.dumps(key)}: {json.dumps(value)}" for key, value in data.items()]
    return "{\n" + ",\n".join(lines) + "\n}\n"


# The export -----------------------------------------------------------------------------------

def _scene_dirs(out: Path, config: GenerationConfig) -> Path:
    return out / config.split


def finished_scenes(out: Path, config: GenerationConfig) -> set[int]:
    """Scene indices whose folder is published (folders appear only complete, by rename)."""
    base = _scene_dirs(out, config)
    if not base.is_dir():
        return set()
    return {int(p.name) for p in base.iterdir() if p.is_dir() and p.name.isdigit() and int(p.name) < config.num_shards}


def _manifest(config: GenerationConfig, scenes: set[int], complete: bool) -> dict[str, Any]:
    return {"format": "bop", "bop_export_version": BOP_EXPORT_VERSION, "generator_version": GENERATOR_VERSION,
            "config": config.to_json(), "depth_scale": DEPTH_SCALE, "split_dir": config.split,
            "complete": complete, "scenes": sorted(scenes)}


def check_bop_out(out: Path, config: GenerationConfig) -> None:
    """Raise ValueError (one line) unless `out` is empty, new, or this configuration's export."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder")
    if out.is_dir() and any(out.iterdir()):
        manifest = out / BOP_MANIFEST
        if not manifest.exists():
            raise ValueError(f"--out {out} is not empty and holds no BOP export ({BOP_MANIFEST} is missing); "
                             "use another --out or an empty folder")
        try:
            old = json.loads(manifest.read_text())
        except json.JSONDecodeError:
            raise ValueError(f"{manifest} is not valid JSON; delete the folder or use another --out") from None
        defaults = GenerationConfig(category=config.category).to_json()
        if (old.get("bop_export_version") != BOP_EXPORT_VERSION or old.get("generator_version") != GENERATOR_VERSION
                or with_defaults(defaults, old.get("config", {})) != config.to_json()):
            raise ValueError(f"{out} already holds a BOP export made with a different configuration; "
                             "use another --out or delete it")
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / MODELS_DIR).mkdir(exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot write to --out {out}: {exc.strerror or exc}") from None
    far_units = config.camera.far * 1000.0 / DEPTH_SCALE
    if far_units > 65535:
        raise ValueError(f"the camera's far plane ({config.camera.far} m) does not fit a 16-bit depth PNG at "
                         f"depth_scale {DEPTH_SCALE} mm")


def _object_ids(config: GenerationConfig, cache: Path) -> ObjectIds:
    pool = resolve_instances(config, cache)
    return ObjectIds(config, pool.instance_id if isinstance(pool, Instance) else None)


_worker: tuple[SceneSampler, SilhouetteRenderer] | None = None


def _worker_init(config: GenerationConfig, parent_pid: int | None = None) -> None:
    global _worker
    if parent_pid is not None:
        from sim.lifetime import exit_with_parent

        exit_with_parent(parent_pid)
    _worker = (SceneSampler(config), SilhouetteRenderer(config.camera))


def _worker_close() -> None:
    global _worker
    if _worker is not None:
        _worker[0].close()
        _worker[1].close()
        _worker = None


def _worker_run(job: tuple[GenerationConfig, int, str, str]) -> int:
    config, k, out, cache = job
    assert _worker is not None
    sampler, silhouettes = _worker
    ids = _object_ids(config, Path(cache))
    writer = SceneWriter(_scene_dirs(Path(out), config) / f"{k:06d}", Path(out) / MODELS_DIR, ids, silhouettes)
    try:
        shard_samples(sampler, config, k, Path(cache), on_view=writer.add)
        writer.finish()
    except BaseException:
        shutil.rmtree(writer.dir, ignore_errors=True)
        raise
    return k


def _write_models_index(out: Path, config: GenerationConfig, cache: Path, scenes: set[int]) -> int:
    """models_info.json and models_flow6d.json over every obj_id the finished scenes use."""
    ids = _object_ids(config, cache)
    used: set[int] = set()
    for k in scenes:
        gt = json.loads((_scene_dirs(out, config) / f"{k:06d}" / "scene_gt.json").read_text())
        used.update(int(e["obj_id"]) for entries in gt.values() for e in entries)
    user = resolve_instances(config, cache)
    infos, names = {}, {}
    for obj_id in sorted(used):
        obj = ids.lookup(obj_id)
        is_user = isinstance(user, Instance) and (obj.category, obj.instance_id) == (user.category, user.instance_id)
        inst = user if is_user else build_instance(obj.category, obj.instance_id, cache)
        infos[str(obj_id)] = model_info(part_model(inst, obj.part), obj.category, obj.part)
        names[str(obj_id)] = {"category": obj.category, "instance_id": obj.instance_id, "part": obj.part,
                              "part_name": obj.part_name}
    write_bytes_atomic(out / MODELS_DIR / "models_info.json", _dumps(infos).encode())
    write_bytes_atomic(out / MODELS_DIR / "models_flow6d.json", _dumps(names).encode())
    return len(used)


def prepare_bop(config: GenerationConfig, out: Path, cache_dir: str | os.PathLike | None = None) -> Path:
    """Check `out` and the instances before any work starts, remove dead runs' temp files; returns
    the instance cache folder. Raises ValueError (one line) on bad input."""
    from sim.lifetime import remove_stale_temps

    out = Path(out)
    check_bop_out(out, config)
    cache = Path(cache_dir) if cache_dir is not None else out / "objects"
    cache.mkdir(parents=True, exist_ok=True)
    _object_ids(config, cache)  # a bad user object or too many ids fail here
    base = _scene_dirs(out, config)
    base.mkdir(exist_ok=True)
    remove_stale_temps(base)
    remove_stale_temps(out / MODELS_DIR)
    intr = config.camera.intrinsics
    write_bytes_atomic(out / "camera.json", _dumps({"cx": intr.cx, "cy": intr.cy, "depth_scale": DEPTH_SCALE,
                                                    "fx": intr.fx, "fy": intr.fy, "height": intr.height,
                                                    "width": intr.width}).encode())
    # From here on the folder is this configuration's export, resumable by the same command.
    write_bytes_atomic(out / BOP_MANIFEST, _dumps(_manifest(config, finished_scenes(out, config), False)).encode())
    return cache


def export_bop(config: GenerationConfig, out_dir: str | os.PathLike, workers: int = 1,
               cache_dir: str | os.PathLike | None = None, progress: Callable[[int], None] | None = None,
               ray: str | None = None) -> dict[str, Any]:
    """Write (or finish writing) the BOP export of `config` in `out_dir`; returns the manifest.

    Args:
        config: what to generate (the same configuration as an npz dataset; `num` images).
        out_dir: the export's root; rerunning with the same config resumes, keeping finished scenes.
        workers: processes rendering scenes in parallel.
        cache_dir: instance cache (default `<out_dir>/objects`).
        ray: render the scenes as Ray tasks instead ("local" or a cluster's address).
        progress: called with the number of images just completed.

    Raises:
        ValueError: bad input (a non-empty folder that is no BOP export, a different configuration,
            an unwritable folder, a bad user object).
    """
    out = Path(out_dir)
    cache = prepare_bop(config, out, cache_dir)
    done = finished_scenes(out, config)
    if progress and done:
        progress(sum(config.shard_count(k) for k in done))
    jobs = [(config, k, str(out), str(cache)) for k in range(config.num_shards) if k not in done]

    def finished(results: Iterator[int]) -> None:
        for k in results:
            done.add(k)
            write_bytes_atomic(out / BOP_MANIFEST, _dumps(_manifest(config, done, False)).encode())
            if progress:
                progress(config.shard_count(k))

    finished(map_shards(jobs, config, workers, _worker_init, _worker_run, _worker_close, ray))
    _write_models_index(out, config, cache, done)
    manifest = _manifest(config, done, True)
    write_bytes_atomic(out / BOP_MANIFEST, _dumps(manifest).encode())
    return manifest


__all__ = ["BOP_MANIFEST", "DEPTH_SCALE", "BopObject", "ObjectIds", "PartModel", "SceneWriter", "SilhouetteRenderer",
           "export_bop", "prepare_bop", "part_model", "part_visuals", "model_info", "encode_ply", "nocs_encode",
           "check_bop_out", "finished_scenes"]
