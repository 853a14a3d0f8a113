"""BOP export, read back independently of the writer: JSON parsed here, PNGs decoded by Pillow,
models loaded by trimesh; depth reprojected with the written intrinsics onto the posed models."""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from flow6d_cli.main import main
from sim.bop import export_bop
from sim.noise import DepthNoiseConfig
from sim.sampling import GenerationConfig, hard_config

SPLIT = "train"


def hard_small(**kw):
    """Laptop (two parts) among two rigid distractors, 2 images in 1 scene."""
    fields = dict(num=2, seed=5, shard_size=2, views_per_instance=2, num_instances=2, distractor_instances=1,
                  distractor_categories=("can", "mug"), num_objects=(3, 3))
    fields.update(kw)
    return hard_config("laptop", **fields)


def single_small(**kw):
    fields = dict(num=2, seed=7, shard_size=1, views_per_instance=1, num_instances=2,
                  noise=DepthNoiseConfig(enabled=False))
    fields.update(kw)
    return GenerationConfig(category="can", **fields)


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("objects")


@pytest.fixture(scope="module")
def hard_export(tmp_path_factory, cache_dir):
    out = tmp_path_factory.mktemp("bop-hard")
    export_bop(hard_small(), out, cache_dir=cache_dir)
    return out


@pytest.fixture(scope="module")
def single_export(tmp_path_factory, cache_dir):
    out = tmp_path_factory.mktemp("bop-single")
    export_bop(single_small(), out, cache_dir=cache_dir)
    return out


def read_json(path):
    return json.loads(Path(path).read_text())


def read_png(path):
    return np.asarray(Image.open(path))


def images(out):
    """(scene dir, image id, camera, gt list, gt_info list, flow6d list) for every image of an export."""
    for scene in sorted((out / SPLIT).iterdir()):
        cams, gts = read_json(scene / "scene_camera.json"), read_json(scene / "scene_gt.json")
        infos, extra = read_json(scene / "scene_gt_info.json"), read_json(scene / "scene_gt_flow6d.json")
        for im in sorted(gts, key=int):
            yield scene, int(im), cams[im], gts[im], infos[im], extra[im]["entries"]


def model_mesh(out, obj_id):
    return trimesh.load(out / "models" / f"obj_{obj_id:06d}.ply", process=False)


def lift(depth_mm, K, mask, most=600):
    """Camera-frame points (mm) of (at most `most`, evenly spread) pixels in `mask`, from the
    written intrinsics."""
    rows, cols = np.nonzero(mask & (depth_mm > 0))
    keep = np.unique(np.linspace(0, len(rows) - 1, min(len(rows), most)).astype(int)) if len(rows) else []
    rows, cols = rows[keep], cols[keep]
    z = depth_mm[rows, cols]
    return np.stack([(cols - K[0, 2]) * z / K[0, 0], (rows - K[1, 2]) * z / K[1, 1], z], axis=-1), rows, cols


def pose(gt):
    return np.asarray(gt["cam_R_m2c"]).reshape(3, 3), np.asarray(gt["cam_t_m2c"])


@pytest.mark.parametrize("which", ["hard_export", "single_export"])
def test_visible_depth_lies_on_the_posed_models(which, request):
    """Every visible depth pixel, reprojected with cam_K and depth_scale and moved into the model
    frame by the written pose, lies within 1 mm of the model's surface."""
    out = request.getfixturevalue(which)
    checked = 0
    for scene, im, cam, gts, infos, _ in images(out):
        K = np.asarray(cam["cam_K"]).reshape(3, 3)
        depth_mm = read_png(scene / "depth" / f"{im:06d}.png").astype(np.float64) * cam["depth_scale"]
        for k, gt in enumerate(gts):
            visib = read_png(scene / "mask_visib" / f"{im:06d}_{k:06d}.png") > 0
            points, _, _ = lift(depth_mm, K, visib)
            if len(points) == 0:
                continue
            R, t = pose(gt)
            in_model = (points - t) @ R  # R^T (p - t), row-wise
            _, distance, _ = trimesh.proximity.closest_point(model_mesh(out, gt["obj_id"]), in_model)
            assert distance.max() < 1.0, (scene.name, im, k, distance.max())
            checked += len(points)
    assert checked > 500


def test_masks_agree_with_depth_and_gt_info(hard_export):
    """mask_visib within mask, on valid depth, disjoint between entries; counts, boxes and
    visib_fract as BOP defines them; occluded pixels show something nearer than the object."""
    occluded_seen = 0
    truncated_or_whole = {"whole": 0, "cut": 0}
    for scene, im, cam, gts, infos, _ in images(hard_export):
        depth = read_png(scene / "depth" / f"{im:06d}.png")
        assert depth.dtype == np.uint16 and depth.shape == (480, 640)
        rgb = read_png(scene / "rgb" / f"{im:06d}.png")
        assert rgb.shape == (480, 640, 3) and rgb.std() > 0
        taken = np.zeros(depth.shape, dtype=bool)
        K = np.asarray(cam["cam_K"]).reshape(3, 3)
        for k, (gt, info) in enumerate(zip(gts, infos)):
            full = read_png(scene / "mask" / f"{im:06d}_{k:06d}.png") > 0
            visib = read_png(scene / "mask_visib" / f"{im:06d}_{k:06d}.png") > 0
            assert not (visib & ~full).any()
            assert (depth[visib] > 0).all()
            assert not (taken & visib).any()
            taken |= visib
            assert info["px_count_visib"] == visib.sum() and info["px_count_all"] >= full.sum()
            assert info["px_count_valid"] == (full & (depth > 0)).sum()
            assert 0.0 <= info["visib_fract"] <= 1.0
            if visib.any():  # BOP's boxes: (x, y) top left, width = x_max - x_min
                assert info["visib_fract"] == pytest.approx(visib.sum() / info["px_count_all"])
                rows, cols = np.nonzero(visib)
                assert info["bbox_visib"] == [cols.min(), rows.min(), np.ptp(cols), np.ptp(rows)]
                x, y, w, h = info["bbox_obj"]
                if x > 0 and y > 0 and x + w < 639 and y + h < 479:  # not cut by the border
                    rows, cols = np.nonzero(full)
                    assert info["bbox_obj"] == [cols.min(), rows.min(), np.ptp(cols), np.ptp(rows)]
                    assert info["px_count_all"] == full.sum()
                    truncated_or_whole["whole"] += 1
                else:
                    truncated_or_whole["cut"] += 1
            # Occluded pixels: the ray meets the posed model behind what the depth image shows.
            hidden = full & ~visib
            rows, cols = np.nonzero(hidden)
            if len(rows) == 0:
                continue
            pick = np.linspace(0, len(rows) - 1, min(len(rows), 40)).astype(int)
            rays = np.stack([(cols[pick] - K[0, 2]) / K[0, 0], (rows[pick] - K[1, 2]) / K[1, 1],
                             np.ones(len(pick))], axis=-1)
            R, t = pose(gt)
            mesh = model_mesh(hard_export, gt["obj_id"])
            origins = np.repeat((-t @ R)[None], len(pick), axis=0)  # camera centre in the model frame
            hits, ray_ids, _ = mesh.ray.intersects_location(origins, rays @ R, multiple_hits=False)
            z_model = (hits @ R.T + t)[:, 2]
            z_image = depth[rows[pick][ray_ids], cols[pick][ray_ids]] * cam["depth_scale"]
            shown = z_image > 0
            assert (z_image[shown] < z_model[shown] + 1.0).all()
            occluded_seen += int(shown.sum())
    assert occluded_seen > 0  # the hard scene has occlusion to check
    assert truncated_or_whole["whole"] > 0


def test_nocs_maps_hold_the_model_coordinates(hard_export):
    """NOCS colour = model-frame point / box diagonal + 0.5 (8 bit): decoded, it matches the depth
    reprojected into the model frame within a quantization step, and lies on the model."""
    models = read_json(hard_export / "models" / "models_info.json")
    checked = 0
    for scene, im, cam, gts, _, _ in images(hard_export):
        K = np.asarray(cam["cam_K"]).reshape(3, 3)
        depth_mm = read_png(scene / "depth" / f"{im:06d}.png").astype(np.float64) * cam["depth_scale"]
        nocs = read_png(scene / "nocs" / f"{im:06d}.png").astype(np.float64)
        for k, gt in enumerate(gts):
            visib = read_png(scene / "mask_visib" / f"{im:06d}_{k:06d}.png") > 0
            points, rows, cols = lift(depth_mm, K, visib)
            if len(points) == 0:
                continue
            info = models[str(gt["obj_id"])]
            diag = np.linalg.norm([info["size_x"], info["size_y"], info["size_z"]])
            decoded = (nocs[rows, cols] / 255.0 - 0.5) * diag
            R, t = pose(gt)
            step = diag / 255.0
            assert np.abs(decoded - (points - t) @ R).max() < step / 2 + 0.5
            _, distance, _ = trimesh.proximity.closest_point(model_mesh(hard_export, gt["obj_id"]), decoded)
            assert distance.max() < step
            checked += len(points)
    assert checked > 500


def test_articulated_parts_are_objects_of_their_own(hard_export):
    """The laptop gives one gt entry per part with its own model; the parts' relative rotation is
    the lid hinge turned by the recorded joint state."""
    names = read_json(hard_export / "models" / "models_flow6d.json")
    found = 0
    for _, _, _, gts, _, extra in images(hard_export):
        assert len(gts) == len(extra)
        laptop = [(gt, e) for gt, e in zip(gts, extra) if e["category"] == "laptop" and e["object_index"] == 0]
        assert [e["part_name"] for _, e in laptop] == ["base", "lid"]
        (base, b), (lid, l) = laptop
        assert base["obj_id"] != lid["obj_id"]
        assert names[str(lid["obj_id"])] == {"category": "laptop", "instance_id": l["instance_id"], "part": 1,
                                             "part_name": "lid"}
        relative = pose(base)[0].T @ pose(lid)[0]
        angle = np.degrees(np.arccos(np.clip((np.trace(relative) - 1) / 2, -1, 1)))
        assert angle == pytest.approx(np.degrees(abs(l["joint_state"][0])), abs=0.05)
        assert len({e["object_index"] for e in extra}) == 3  # every object of the scene is annotated
        found += 1
    assert found == 2


def test_models_are_in_mm_with_their_info(single_export):
    info = read_json(single_export / "models" / "models_info.json")
    cams = read_json(single_export / "camera.json")
    assert cams["depth_scale"] == 0.1 and (cams["width"], cams["height"]) == (640, 480)
    for obj_id, entry in info.items():
        mesh = model_mesh(single_export, int(obj_id))
        lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
        np.testing.assert_allclose([entry["min_x"], entry["min_y"], entry["min_z"]], lo, atol=1e-3)
        np.testing.assert_allclose([entry["size_x"], entry["size_y"], entry["size_z"]], hi - lo, atol=1e-3)
        assert 30.0 < entry["diameter"] <= np.linalg.norm(hi - lo) + 1e-3  # a can is centimetres, in mm
        np.testing.assert_allclose((lo + hi) / 2, 0.0, atol=0.5)  # model origin at its box centre
        assert entry["symmetries_continuous"] == [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]


def _files(root):
    return {p.relative_to(root): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_same_bytes_and_resume_keeps_finished_scenes(tmp_path, single_export, cache_dir):
    again = tmp_path / "again"
    shutil.copytree(single_export, again)
    shutil.rmtree(again / SPLIT / "000001")
    (again / SPLIT / ".000000.tmp-999999999").mkdir()  # a dead run's partial scene
    kept = {p: p.stat().st_mtime_ns for p in (again / SPLIT / "000000").rglob("*")}
    export_bop(single_small(), again, cache_dir=cache_dir)
    assert {p: p.stat().st_mtime_ns for p in (again / SPLIT / "000000").rglob("*")} == kept
    assert not (again / SPLIT / ".000000.tmp-999999999").exists()
    assert _files(again) == _files(single_export)
    fresh = tmp_path / "fresh"
    export_bop(single_small(), fresh, cache_dir=cache_dir)
    assert _files(fresh) == _files(single_export)


def test_bad_output_folders_get_one_line_errors(tmp_path, single_export, capsys):
    other = tmp_path / "npz"
    other.mkdir()
    (other / "manifest.json").write_text("{}")
    args = ["generate", "--format", "bop", "--category", "can", "--num", "2", "--out"]
    assert main(args + [str(other)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "holds no BOP export" in err
    assert main(args + [str(single_export), "--seed", "8"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "different configuration" in err
    assert main(["generate", "--category", "can", "--num", "2", "--out", str(single_export)]) == 2
    assert "holds a BOP export" in capsys.readouterr().err
