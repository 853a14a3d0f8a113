"""Dataset generation: label consistency for every category, determinism, resume, bad input."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sim import dataset
from sim.categories import ARTICULATED, CATEGORIES, RIGID, get_category
from sim.generate import GenerationConfig, generate
from sim.geometry import invert_transform, transform_points
from sim.noise import DepthNoiseConfig

ALL = RIGID + ARTICULATED


def small_config(category, split="train", num=4, seed=0, noise=False, **kw):
    return GenerationConfig(
        category=category, split=split, num=num, seed=seed, shard_size=4, views_per_instance=2,
        num_instances=3, noise=DepthNoiseConfig(enabled=noise), **kw,
    )


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("objects")


@pytest.mark.parametrize("split", ["train", "test"])
@pytest.mark.parametrize("category", ALL)
def test_labels_consistent_with_part_boxes(category, split, tmp_path, cache_dir):
    """Noise off: every part's points, mapped into its ground-truth part frame, lie in its box."""
    generate(small_config(category, split, num=4, points=512), tmp_path, cache_dir=cache_dir)
    ds = dataset.load(tmp_path)
    spec = get_category(category)
    assert len(ds) == 4
    for sample in ds:
        assert sample["points"].shape == (512, 3) and sample["points"].dtype == np.float32
        assert sample["T_cam_part"].shape == (spec.num_parts, 4, 4)
        assert sample["joint_axis"].shape == (spec.num_joints, 3)
        assert sample["category"] == category
        ids_ok = sample["instance_id"] < 1_000_000 if split == "train" else sample["instance_id"] >= 1_000_000
        assert ids_ok
        for p in range(spec.num_parts):
            pts = sample["points"][sample["part_labels"] == p].astype(np.float64)
            if len(pts) == 0:
                continue
            local = transform_points(invert_transform(sample["T_cam_part"][p]), pts)
            half = sample["part_extents"][p] / 2 + 0.005
            outside = np.any(np.abs(local) > half, axis=1)
            assert outside.mean() == 0.0, f"{category} part {p}: {outside.sum()} points outside its box"
        # joints: axes are unit vectors and revolute states lie within limits
        if spec.num_joints:
            np.testing.assert_allclose(np.linalg.norm(sample["joint_axis"], axis=1), 1.0, atol=1e-9)
            for j, js in enumerate(spec.joints):
                assert js.lower - 1e-6 <= sample["joint_state"][j] <= js.upper + 1e-6


def test_same_seed_same_bytes_and_other_seed_differs(tmp_path, cache_dir):
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        generate(small_config("laptop", num=4, seed=seed, noise=True), tmp_path / name, cache_dir=cache_dir)
    shard = dataset.shard_name(0)
    a, b, c = ((tmp_path / n / shard).read_bytes() for n in "abc")
    assert a == b and a != c
    manifest = json.loads((tmp_path / "a" / dataset.MANIFEST).read_text())
    assert manifest["complete"] and manifest["seed"] == 5 and manifest["config"]["category"] == "laptop"


def test_workers_give_the_same_data(tmp_path, cache_dir):
    generate(small_config("can", num=8), tmp_path / "one", cache_dir=cache_dir)
    generate(small_config("can", num=8), tmp_path / "two", workers=2, cache_dir=cache_dir)
    for k in range(2):
        name = dataset.shard_name(k)
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()


def test_resume_after_killed_run(tmp_path):
    out = tmp_path / "data"
    cmd = [sys.executable, "-m", "flow6d_cli.main", "generate", "--category", "box", "--num", "40",
           "--shard-size", "4", "--instances", "2", "--noise", "off", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(out.glob("shard-*.npz"))) < 2:
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    first = {p.name: p.read_bytes() for p in out.glob("shard-*.npz")}
    assert 2 <= len(first) < 10, "the run should have been killed part-way"
    assert json.loads((out / dataset.MANIFEST).read_text())["complete"] is False
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    ds = dataset.load(out)
    assert len(ds) == 40 and ds.manifest["complete"]
    for name, data in first.items():  # finished shards were skipped, not rewritten differently
        assert (out / name).read_bytes() == data
    assert not list(out.glob(".*.tmp-*"))


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "flow6d_cli.main", "generate", *args],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--category", "teapot", "--num", "2"], "unknown category"),
        (["--category", "mug", "--num", "0"], "--num must be at least 1"),
        (["--category", "mug", "--num", "2", "--points", "8"], "--points must be at least 32"),
    ],
)
def test_bad_input_one_line_error(tmp_path, args, message):
    result = run_cli(*args, "--out", str(tmp_path / "d"))
    assert result.returncode != 0
    lines = [l for l in result.stderr.strip().splitlines() if l]
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert not list((tmp_path / "d").glob("shard-*")) if (tmp_path / "d").exists() else True


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere; covered by the read-only file case")
def test_unwritable_out_dir(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    result = run_cli("--category", "mug", "--num", "2", "--out", str(ro / "d"))
    assert result.returncode != 0 and "cannot write to --out" in result.stderr


def test_out_is_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    result = run_cli("--category", "mug", "--num", "2", "--out", str(f))
    assert result.returncode != 0 and "cannot write to --out" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_broken_user_urdf(tmp_path):
    bad = tmp_path / "broken.urdf"
    bad.write_text("<robot name='x'><link name='a'><visual><geometry><mesh filename='nope.obj'/></geometry>")
    result = run_cli("--category", "mug", "--num", "2", "--object", str(bad), "--out", str(tmp_path / "d"))
    assert result.returncode != 0
    assert len(result.stderr.strip().splitlines()) == 1 and "broken.urdf" in result.stderr
    assert not list((tmp_path / "d").glob("shard-*"))


def test_user_mesh_becomes_an_instance(tmp_path):
    import trimesh

    mesh = trimesh.creation.cylinder(radius=30.0, height=110.0)  # millimetres, z up
    path = tmp_path / "bottle.stl"
    mesh.export(path)
    result = run_cli("--category", "bottle", "--num", "4", "--object", str(path), "--object-scale", "0.001",
                     "--noise", "off", "--shard-size", "4", "--out", str(tmp_path / "d"))
    assert result.returncode == 0, result.stderr
    sample = dataset.load(tmp_path / "d")[0]
    np.testing.assert_allclose(sample["part_extents"][0], [0.06, 0.06, 0.11], atol=2e-3)
    local = transform_points(invert_transform(sample["T_cam_part"][0]), sample["points"].astype(float))
    assert np.all(np.abs(local) <= sample["part_extents"][0] / 2 + 0.005)


def test_config_mismatch_on_resume_is_refused(tmp_path, cache_dir):
    generate(small_config("bowl", num=4), tmp_path, cache_dir=cache_dir)
    with pytest.raises(ValueError, match="different configuration"):
        generate(small_config("bowl", num=4, seed=9), tmp_path, cache_dir=cache_dir)


def test_every_category_is_declared_once():
    assert set(CATEGORIES) == set(ALL) and len(ALL) == 10


@pytest.mark.parametrize("category", ["drawer", "laptop"])
def test_closed_fraction_one_gives_near_closed_joints(category, tmp_path, cache_dir):
    """closed_fraction = 1: every joint within the lowest closed_span of its range (per instance)."""
    from sim.categories import build_instance

    generate(small_config(category, num=4, points=256, closed_fraction=1.0), tmp_path, cache_dir=cache_dir)
    for sample in dataset.load(tmp_path):
        limits = build_instance(category, int(sample["instance_id"]), cache_dir).joint_limits.reshape(-1, 2)
        frac = (sample["joint_state"] - limits[:, 0]) / (limits[:, 1] - limits[:, 0])
        assert np.all(frac >= -1e-6) and np.all(frac <= 0.1 + 1e-6), frac


def test_closed_fraction_zero_keeps_old_datasets_resumable(tmp_path, cache_dir):
    """A manifest written before the field existed resumes with its default (0)."""
    generate(small_config("drawer", num=4, points=256), tmp_path, cache_dir=cache_dir)
    manifest = tmp_path / dataset.MANIFEST
    data = json.loads(manifest.read_text())
    for key in ("closed_fraction", "closed_span"):
        del data["config"][key]
    manifest.write_text(json.dumps(data))
    generate(small_config("drawer", num=4, points=256), tmp_path, cache_dir=cache_dir)  # no error
    with pytest.raises(ValueError, match="different configuration"):
        generate(small_config("drawer", num=4, points=256, closed_fraction=0.5), tmp_path, cache_dir=cache_dir)


def test_closed_fraction_out_of_range():
    with pytest.raises(ValueError, match="closed-fraction"):
        small_config("drawer", closed_fraction=1.5)


def hard_small(category="can", **kw):
    from sim.sampling import hard_config

    fields = dict(split="test", num=8, seed=4, shard_size=4, views_per_instance=2, num_instances=3,
                  distractor_instances=2, distractor_categories=("can", "box", "mug"), num_objects=(3, 4))
    fields.update(kw)
    return hard_config(category, **fields)


@pytest.mark.slow
def test_hard_scenes_are_deterministic_across_workers_and_label_their_scene(tmp_path, cache_dir):
    generate(hard_small(), tmp_path / "one", workers=1, cache_dir=cache_dir)
    generate(hard_small(), tmp_path / "two", workers=2, cache_dir=cache_dir)
    for name in (dataset.shard_name(0), dataset.shard_name(1)):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()
    ds = dataset.load(tmp_path / "one")
    visib, foreign = ds.column("visib_fract"), ds.column("foreign_fraction")
    assert ((visib > 0) & (visib <= 1)).all() and ((foreign >= 0) & (foreign < 1)).all()
    assert set(ds.column("rest_pose").tolist()) <= {"upright", "tilted", "side", "upside_down"}
    assert (ds.column("num_objects") >= 2).all() and (ds.column("object_index") == 0).all()
    scenes = ds.column("scene_id")
    assert len(set(scenes[:4].tolist()) & set(scenes[4:].tolist())) == 0  # ids unique across shards
    for sample in ds:
        # Points labelled as the object's lie in its box; foreign ones (-1) are the mask's errors.
        own = sample["points"][sample["part_labels"] >= 0].astype(np.float64)
        local = transform_points(invert_transform(sample["T_cam_part"][0]), own)
        inside = np.all(np.abs(local) <= sample["part_extents"][0] / 2 + 0.02, axis=1)
        assert inside.mean() > 0.98


def test_single_scenes_record_a_whole_visible_upright_object(tmp_path, cache_dir):
    generate(small_config("box", num=4), tmp_path, cache_dir=cache_dir)
    ds = dataset.load(tmp_path)
    assert (ds.column("visib_fract") == 1.0).all() and (ds.column("foreign_fraction") == 0.0).all()
    assert ds.column("rest_pose").tolist() == ["upright"] * 4
    assert sorted(ds.column("scene_id").tolist()) == [0, 1, 2, 3]


def test_hard_only_flags_are_refused_for_single_scenes(tmp_path):
    out = subprocess.run([sys.executable, "-m", "flow6d_cli.main", "generate", "--category", "can", "--num", "4",
                          "--out", str(tmp_path / "x"), "--objects", "2", "3"], capture_output=True, text=True)
    assert out.returncode != 0 and "--scene hard only" in out.stderr and "Traceback" not in out.stderr


def test_a_dataset_from_before_a_nested_field_was_added_still_resumes(tmp_path):
    from sim.generate import with_defaults

    config = GenerationConfig(category="can", num=2, seed=1, shard_size=2, views_per_instance=2, num_instances=1,
                              noise=DepthNoiseConfig(enabled=False))
    generate(config, tmp_path / "d", cache_dir=tmp_path / "objects")
    manifest = json.loads((tmp_path / "d" / "manifest.json").read_text())
    del manifest["config"]["clutter"]["keep_inside"]  # as a run before the field existed wrote it
    (tmp_path / "d" / "manifest.json").write_text(json.dumps(manifest))
    again = generate(config, tmp_path / "d", cache_dir=tmp_path / "objects")  # not "a different configuration"
    assert again["num_samples"] == 2
    assert with_defaults({"a": {"x": 1, "y": 2}, "b": 3}, {"a": {"x": 5}}) == {"a": {"x": 5, "y": 2}, "b": 3}
