"""Procedural categories: specs, ids, determinism, URDF structure in PyBullet and yourdfpy,
part boxes against the written meshes, sizes a Panda can handle, caching, and user objects."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet
import pytest
import trimesh
import yourdfpy
from pybullet_utils import bullet_client

from sim.categories import (
    ARTICULATED,
    CATEGORIES,
    RIGID,
    Instance,
    build_instance,
    get_category,
    instance_ids,
    load_user_object,
)
from sim.categories import features as F
from sim.categories import registry
from sim.categories.kinematics import part_poses
from sim.geometry import euler_to_matrix, invert_transform, make_transform, quat_to_matrix, transform_points

TRAIN_ID, TEST_ID = 7, 1_000_007
IDS = (TRAIN_ID, TEST_ID)
TOL = 1e-5  # OBJ files keep 6 decimals (micrometres)

# Rest-state extents (x, y, z) bounds in metres: what a Panda on a table can grasp or operate.
SIZE_BOUNDS = {
    "bottle": ((0.04, 0.07), (0.04, 0.07), (0.15, 0.26)),
    "can": ((0.04, 0.07), (0.04, 0.07), (0.07, 0.16)),
    "mug": ((0.08, 0.14), (0.06, 0.09), (0.07, 0.12)),  # x includes the handle; y is the body
    "bowl": ((0.115, 0.20), (0.115, 0.20), (0.04, 0.10)),
    "box": ((0.05, 0.22), (0.03, 0.07), (0.04, 0.22)),
    "laptop": ((0.15, 0.27), (0.25, 0.35), (0.015, 0.04)),
    "eyeglasses": ((0.005, 0.04), (0.12, 0.15), (0.025, 0.07)),
    "scissors": ((0.12, 0.20), (0.03, 0.09), (0.003, 0.012)),
    "dishwasher": ((0.28, 0.46), (0.28, 0.40), (0.30, 0.45)),
    "drawer": ((0.24, 0.36), (0.28, 0.42), (0.30, 0.45)),
}


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("instances")


@pytest.fixture(scope="module")
def instances(cache) -> dict[tuple[str, int], Instance]:
    return {(c, i): build_instance(c, i, cache) for c in CATEGORIES for i in IDS}


@pytest.fixture(scope="module")
def client():
    c = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    yield c
    c.disconnect()


def random_states(inst: Instance, rng: np.random.Generator, n: int = 3) -> list[np.ndarray]:
    lo, hi = inst.joint_limits[:, 0], inst.joint_limits[:, 1]
    return [np.zeros(inst.num_joints), hi.copy()] + [rng.uniform(lo, hi) for _ in range(n)]


def mesh_files(inst: Instance) -> dict[str, list[Path]]:
    """Every OBJ of each link (visual and collision), from the URDF as yourdfpy reads it."""
    robot = yourdfpy.URDF.load(str(inst.urdf_path), build_scene_graph=False, load_meshes=False).robot
    root = inst.urdf_path.parent
    return {link.name: [root / e.geometry.mesh.filename for e in link.visuals + link.collisions] for link in robot.links}


# Specs and ids ---------------------------------------------------------------------------------


def test_category_specs():
    assert tuple(CATEGORIES) == RIGID + ARTICULATED
    for name in RIGID:
        spec = get_category(name)
        assert spec.num_parts == 1 and not spec.articulated and spec.num_points == 1024 and spec.task == "pick"
    for name in ARTICULATED:
        assert get_category(name).num_points == 2048
    assert [n for n in RIGID if get_category(n).symmetric] == ["bottle", "bowl", "can"]
    assert get_category("mug").symmetric_when_hidden and not get_category("box").symmetric
    tasks = {n: get_category(n).task for n in ARTICULATED}
    assert tasks == {"laptop": "open", "eyeglasses": "pick", "scissors": "pick", "dishwasher": "open", "drawer": "open"}
    trees = {n: [(j.parent, j.child, j.type) for j in get_category(n).joints] for n in ARTICULATED}
    assert trees["eyeglasses"] == [(0, 1, "revolute"), (0, 2, "revolute")]
    assert trees["drawer"] == [(0, k, "prismatic") for k in (1, 2, 3)]
    assert get_category("laptop").joints[0].upper == pytest.approx(2.0)
    assert get_category("dishwasher").joints[0].upper == pytest.approx(1.4)
    with pytest.raises(ValueError, match="unknown category 'sofa'; choose from: bottle"):
        get_category("sofa")


def test_instance_ids_are_disjoint_prefixes():
    train, test = instance_ids("train", 500), instance_ids("test", 500)
    assert train.min() >= 0 and train.max() < 1_000_000 and test.min() >= 1_000_000 and test.max() < 2_000_000
    assert not set(train) & set(test)
    assert np.array_equal(instance_ids("train", 10), train[:10])
    assert len(instance_ids("test", 0)) == 0
    for bad in (("val", 3), ("train", -1), ("test", 1_000_001)):
        with pytest.raises(ValueError):
            instance_ids(*bad)
    for bad_id in (-1, 2_000_000, 1.5, True):
        with pytest.raises(ValueError, match="instance ids"):
            build_instance("mug", bad_id, "/nonexistent")


# Building, caching, determinism --------------------------------------------------------------


def test_every_category_builds_for_both_splits(instances, cache):
    for (category, i), inst in instances.items():
        spec = get_category(category)
        assert inst.urdf_path == cache.resolve() / category / f"{i:07d}" / "model.urdf" and inst.urdf_path.is_file()
        assert inst.part_link_names == spec.part_names and inst.T_link_part.shape == (spec.num_parts, 4, 4)
        assert inst.joint_names == tuple(j.name for j in spec.joints)
        assert inst.joint_axes.shape == inst.joint_origins.shape == (spec.num_joints, 3)
        np.testing.assert_allclose(np.linalg.norm(inst.joint_axes, axis=1), 1.0)
        assert inst.mass > 0
        # The canonical origin is the centre of the rest-state box.
        lo = (inst.part_centers - inst.part_extents / 2).min(axis=0)
        hi = (inst.part_centers + inst.part_extents / 2).max(axis=0)
        np.testing.assert_allclose((lo + hi) / 2, 0.0, atol=1e-8)
        np.testing.assert_allclose(hi - lo, inst.extents, atol=1e-8)


def test_second_build_loads_the_cache(instances, cache):
    inst = instances[("drawer", TRAIN_ID)]
    stamp = inst.urdf_path.stat().st_mtime_ns
    again = build_instance("drawer", TRAIN_ID, cache)
    assert inst.urdf_path.stat().st_mtime_ns == stamp
    assert again.to_dict() == inst.to_dict()


def test_same_id_same_bytes_different_ids_different_shapes(instances, tmp_path):
    for category in CATEGORIES:
        rebuilt = build_instance(category, TEST_ID, tmp_path).urdf_path.parent
        original = instances[(category, TEST_ID)].urdf_path.parent
        files = sorted(p.relative_to(original) for p in original.rglob("*") if p.is_file())
        assert files == sorted(p.relative_to(rebuilt) for p in rebuilt.rglob("*") if p.is_file())
        assert all((original / f).read_bytes() == (rebuilt / f).read_bytes() for f in files), category
        a, b = instances[(category, TRAIN_ID)], instances[(category, TEST_ID)]
        assert not np.allclose(a.part_extents, b.part_extents, atol=1e-3), category


def test_interrupted_build_leaves_nothing(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        path, mass = real(*args, **kwargs)
        raise KeyboardInterrupt  # as if killed after the meshes were written

    real = registry.write_urdf
    monkeypatch.setattr(registry, "write_urdf", broken)
    with pytest.raises(KeyboardInterrupt):
        build_instance("laptop", 3, tmp_path)
    assert list((tmp_path / "laptop").iterdir()) == []
    monkeypatch.setattr(registry, "write_urdf", real)
    inst = build_instance("laptop", 3, tmp_path)
    (inst.urdf_path.parent / "instance.json").write_text("{ damaged")  # a stale or damaged cache entry
    assert build_instance("laptop", 3, tmp_path).to_dict() == inst.to_dict()


# URDF structure and frames ---------------------------------------------------------------------


@pytest.mark.parametrize("category", list(CATEGORIES))
def test_urdf_in_pybullet_and_yourdfpy(category, instances, client):
    inst = instances[(category, TRAIN_ID)]
    spec = get_category(category)
    body = client.loadURDF(str(inst.urdf_path), flags=pybullet.URDF_USE_INERTIA_FROM_FILE | pybullet.URDF_MAINTAIN_LINK_ORDER)
    try:
        assert client.getBodyInfo(body)[0].decode() == inst.part_link_names[0]
        pos, quat = client.getBasePositionAndOrientation(body)
        np.testing.assert_allclose(make_transform(quat_to_matrix(np.asarray(quat)), np.asarray(pos)), np.eye(4), atol=1e-9)
        link_index = {inst.part_link_names[0]: -1}
        bullet_joints = {}
        types = {pybullet.JOINT_REVOLUTE: "revolute", pybullet.JOINT_PRISMATIC: "prismatic"}
        for j in range(client.getNumJoints(body)):
            info = client.getJointInfo(body, j)
            link_index[info[12].decode()] = j
            bullet_joints[info[1].decode()] = j
        assert set(link_index) == set(inst.part_link_names) and set(bullet_joints) == set(inst.joint_names)

        urdf = yourdfpy.URDF.load(str(inst.urdf_path), build_scene_graph=True, load_meshes=False)
        assert urdf.validate(), urdf.errors
        assert urdf.base_link == inst.part_link_names[0]
        for k, joint in enumerate(spec.joints):
            info = client.getJointInfo(body, bullet_joints[joint.name])
            yj = urdf.joint_map[joint.name]
            parent, child = spec.part_names[joint.parent], spec.part_names[joint.child]
            # The same structure in both readers and in the instance record.
            assert types[info[2]] == yj.type == inst.joint_types[k] == joint.type
            assert (yj.parent, yj.child) == (parent, child) and info[12].decode() == child
            assert info[16] == link_index[parent]
            limits = (joint.lower, joint.upper)
            assert (info[8], info[9]) == pytest.approx(limits) and (yj.limit.lower, yj.limit.upper) == pytest.approx(limits)
            assert tuple(inst.joint_limits[k]) == pytest.approx(limits)
            np.testing.assert_allclose(info[13], inst.joint_axes[k], atol=1e-6)
            np.testing.assert_allclose(yj.axis, inst.joint_axes[k], atol=1e-6)

        rng = np.random.default_rng(0)
        for q in random_states(inst, rng):
            expected = part_poses(spec, inst, q)
            for k, name in enumerate(inst.joint_names):
                client.resetJointState(body, bullet_joints[name], float(q[k]))
            urdf.update_cfg(dict(zip(inst.joint_names, q)))
            for p, name in enumerate(inst.part_link_names):
                if p == 0:
                    T_link = np.eye(4)
                else:
                    state = client.getLinkState(body, link_index[name], computeForwardKinematics=True)
                    T_link = make_transform(quat_to_matrix(np.asarray(state[5])), np.asarray(state[4]))
                np.testing.assert_allclose(T_link @ inst.T_link_part[p], expected[p], atol=TOL)
                np.testing.assert_allclose(urdf.get_transform(name, inst.part_link_names[0]) @ inst.T_link_part[p],
                                           expected[p], atol=TOL)
        # At rest the part frames are the boxes' centres with canonical axes.
        np.testing.assert_allclose(part_poses(spec, inst, np.zeros(spec.num_joints)),
                                   make_transform(np.eye(3), inst.part_centers), atol=1e-12)
    finally:
        client.removeBody(body)


@pytest.mark.parametrize("category", list(CATEGORIES))
def test_part_boxes_contain_the_written_meshes(category, instances):
    """Every vertex of every link mesh, posed by yourdfpy's FK, lies in its part's box (label consistency)."""
    spec = get_category(category)
    for i in IDS:
        inst = instances[(category, i)]
        urdf = yourdfpy.URDF.load(str(inst.urdf_path), build_scene_graph=True, load_meshes=False)
        verts = {name: np.concatenate([trimesh.load(f, force="mesh", process=False).vertices for f in files])
                 for name, files in mesh_files(inst).items()}
        for q in random_states(inst, np.random.default_rng(i)):
            urdf.update_cfg(dict(zip(inst.joint_names, q)))
            poses = part_poses(spec, inst, q)
            for p, name in enumerate(inst.part_link_names):
                canonical = transform_points(urdf.get_transform(name, inst.part_link_names[0]), verts[name])
                local = transform_points(invert_transform(poses[p]), canonical)
                assert np.all(np.abs(local) <= inst.part_extents[p] / 2 + TOL), (category, i, name)
                # ... and the box is tight: the mesh reaches every face of it.
                np.testing.assert_allclose(np.abs(local).max(axis=0), inst.part_extents[p] / 2, atol=TOL)


def test_collision_pieces_are_convex(instances):
    for category in CATEGORIES:
        inst = instances[(category, TRAIN_ID)]
        for files in mesh_files(inst).values():
            for f in files[1:]:  # files[0] is the visual mesh
                piece = trimesh.load(f, force="mesh")
                # Convex up to the OBJ's micrometre rounding: the hull PyBullet takes is the piece itself.
                assert piece.is_watertight and piece.convex_hull.volume - piece.volume <= piece.area * 2e-6, f


# Sizes, openings and features -----------------------------------------------------------------


def test_sizes_fit_a_panda(instances):
    for (category, i), inst in instances.items():
        for axis, (lo, hi) in enumerate(SIZE_BOUNDS[category]):
            assert lo <= inst.extents[axis] <= hi, (category, i, "xyz"[axis], inst.extents[axis])
    for i in IDS:
        mug = instances[("mug", i)]
        handle, _ = mug.feature(F.HANDLE)
        assert handle[0, 0] > mug.extents[1] / 2  # the handle sticks out on +x, beyond the body
        box = instances[("box", i)]
        assert 0.03 <= box.extents[1] <= 0.07  # the side the gripper closes across
        bowl = instances[("bowl", i)]
        assert np.all(np.linalg.norm(bowl.feature(F.RIM)[0][:, :2], axis=1) > bowl.extents[0] / 2 - 0.007)


def test_opening_stays_above_the_table(instances):
    """At the joint limits no part dips below the object's rest-state bottom (the table)."""
    for category in ARTICULATED:
        spec = get_category(category)
        for i in IDS:
            inst = instances[(category, i)]
            verts = {name: np.concatenate([trimesh.load(f, force="mesh", process=False).vertices for f in files])
                     for name, files in mesh_files(inst).items()}
            poses = part_poses(spec, inst, inst.joint_limits[:, 1])
            for p, name in enumerate(inst.part_link_names):
                local = verts[name] - inst.T_link_part[p][:3, 3]  # link frame -> part frame (no rotation)
                z = transform_points(poses[p], local)[:, 2]
                assert z.min() >= -inst.extents[2] / 2 - 1e-3, (category, i, name)


def test_features_lie_on_their_parts(instances):
    expected = {
        "bottle": {F.GRASP, F.TOP}, "can": {F.GRASP, F.TOP}, "box": {F.GRASP}, "bowl": {F.RIM},
        "mug": {F.HANDLE, F.RIM, F.HANDLE_BOX_MIN, F.HANDLE_BOX_MAX}, "laptop": {F.HANDLE, F.BASE_FRONT},
        "eyeglasses": {F.GRASP}, "scissors": {F.GRASP, F.HANDLE}, "dishwasher": {F.HANDLE}, "drawer": {F.HANDLE},
    }
    for (category, i), inst in instances.items():
        names = {k for k in inst.features if not k.endswith(F.PART_SUFFIX)}
        assert names == expected[category], category
        for name in names:
            points, parts = inst.feature(name)
            for point, part in zip(points, parts):
                offset = np.abs(point - inst.part_centers[part]) - inst.part_extents[part] / 2
                assert np.all(offset <= 5e-3), (category, name)  # within 5 mm of its part's box
    for i in IDS:
        assert list(instances[("drawer", i)].feature(F.HANDLE)[1]) == [1, 2, 3]
        door, body = instances[("dishwasher", i)], 0
        assert door.feature(F.HANDLE)[0][0, 0] > door.part_centers[body, 0] + door.part_extents[body, 0] / 2


# User objects -----------------------------------------------------------------------------------


def test_user_mesh_with_frame_and_scale(tmp_path):
    canonical = trimesh.creation.box(extents=(0.12, 0.05, 0.08))
    T_file_canon = make_transform(euler_to_matrix(np.array([0.0, 0.0, np.pi / 2])), np.array([30.0, -20.0, 5.0]))
    in_file = canonical.copy()
    in_file.apply_scale(1000.0)  # the file is in millimetres
    in_file.apply_transform(T_file_canon)
    path = tmp_path / "tea.stl"
    in_file.export(path)
    inst = load_user_object("box", path, tmp_path / "cache", object_frame=(30.0, -20.0, 5.0, 0.0, 0.0, np.pi / 2), scale=0.001)
    np.testing.assert_allclose(inst.extents, (0.12, 0.05, 0.08), atol=1e-6)
    assert inst.instance_id >= registry.USER_ID_BASE and inst.part_link_names == ("body",)
    again = load_user_object("box", path, tmp_path / "cache", object_frame=(30.0, -20.0, 5.0, 0.0, 0.0, np.pi / 2), scale=0.001)
    assert again.urdf_path == inst.urdf_path

    # Two separate shells collide as two hulls, not as one hull bridging the gap.
    pair = trimesh.util.concatenate([trimesh.creation.box((0.02, 0.02, 0.02)),
                                     trimesh.creation.box((0.02, 0.02, 0.02), transform=make_transform(np.eye(3), [0.06, 0, 0]))])
    pair.export(tmp_path / "pair.obj")
    two = load_user_object("box", tmp_path / "pair.obj", tmp_path / "cache")
    assert len(mesh_files(two)["body"]) == 1 + 2


def _cup(radius=0.04, wall=0.006, height=0.1, bottom=0.008) -> trimesh.Trimesh:
    """A one-piece open cup (one watertight concave shell), revolved from its wall's profile."""
    profile = np.array([[0.0, 0.0], [radius, 0.0], [radius, height], [radius - wall, height],
                        [radius - wall, bottom], [0.0, bottom]])
    return trimesh.creation.revolve(profile, sections=32)


def _collision_volume(inst: Instance) -> float:
    robot = yourdfpy.URDF.load(str(inst.urdf_path), build_scene_graph=False, load_meshes=False).robot
    files = [inst.urdf_path.parent / e.geometry.mesh.filename for link in robot.links for e in link.collisions]
    return float(sum(trimesh.load(f, force="mesh").volume for f in files))


@pytest.mark.slow
def test_coacd_pieces_keep_a_cups_cavity_open(tmp_path):
    cup = _cup()
    assert cup.is_watertight and not cup.is_convex
    cup.export(tmp_path / "cup.obj")
    hull = load_user_object("mug", tmp_path / "cup.obj", tmp_path / "cache")
    pieces = load_user_object("mug", tmp_path / "cup.obj", tmp_path / "cache", decomposition="coacd")
    assert pieces.instance_id != hull.instance_id
    assert len(mesh_files(pieces)["body"]) > 1 + 3
    # The hull fills the cavity (about three times the wall's volume); CoACD's pieces stay close to the wall.
    assert _collision_volume(hull) > 2.5 * cup.volume
    assert _collision_volume(pieces) < 1.3 * cup.volume
    again = load_user_object("mug", tmp_path / "cup.obj", tmp_path / "other", decomposition="coacd")
    assert _collision_volume(again) == pytest.approx(_collision_volume(pieces), rel=1e-9)  # seeded


def test_coacd_without_its_package_is_a_one_line_error(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "coacd", None)  # import coacd raises ImportError
    _cup().export(tmp_path / "cup.obj")
    with pytest.raises(ValueError, match=r"needs the coacd package: pip install"):
        load_user_object("mug", tmp_path / "cup.obj", tmp_path / "cache", decomposition="coacd")


def test_user_urdf_round_trip(instances, tmp_path):
    original = instances[("laptop", TRAIN_ID)]
    same = load_user_object("laptop", original.urdf_path, tmp_path)
    np.testing.assert_allclose(same.part_extents, original.part_extents, atol=1e-5)
    np.testing.assert_allclose(same.joint_axes, original.joint_axes, atol=1e-9)
    np.testing.assert_allclose(same.joint_origins, original.joint_origins, atol=1e-5)
    # The canonical frame turned 90 degrees in the file: axes and extents turn back.
    turned = load_user_object("laptop", original.urdf_path, tmp_path, object_frame=(0, 0, 0, 0, 0, np.pi / 2))
    R = euler_to_matrix(np.array([0.0, 0.0, np.pi / 2]))
    np.testing.assert_allclose(turned.joint_axes, original.joint_axes @ R, atol=1e-9)  # R^T a, row-wise
    np.testing.assert_allclose(turned.extents, original.extents[[1, 0, 2]], atol=1e-5)
    assert turned.instance_id != same.instance_id


def test_bad_user_objects_raise_one_line_errors(instances, tmp_path):
    laptop = instances[("laptop", TRAIN_ID)].urdf_path
    (tmp_path / "broken.urdf").write_text("<robot name='x'><link name='a'></robot")
    (tmp_path / "nomesh.urdf").write_text(
        "<robot name='x'><link name='a'><visual><geometry><mesh filename='gone.obj'/></geometry></visual></link></robot>")
    (tmp_path / "garbage.obj").write_text("this is not a mesh\n")
    (tmp_path / "notes.txt").write_text("hello")
    trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]).export(tmp_path / "flat.ply")
    trimesh.creation.box((0.05, 0.05, 0.05)).export(tmp_path / "cube.stl")
    cases = [
        (("mug", tmp_path / "missing.obj"), {}, "not found"),
        (("laptop", tmp_path / "broken.urdf"), {}, "cannot parse URDF"),
        (("box", tmp_path / "nomesh.urdf"), {}, "mesh file not found"),
        (("drawer", laptop), {}, "more movable joints|joint structure"),
        (("box", laptop), {}, "more movable joints"),
        (("laptop", tmp_path / "cube.stl"), {}, "articulated"),
        (("mug", tmp_path / "garbage.obj"), {}, "mesh"),
        (("mug", tmp_path / "notes.txt"), {}, "unsupported"),
        (("mug", tmp_path / "flat.ply"), {}, "no volume"),
        (("mug", tmp_path / "cube.stl"), {"scale": "big"}, "scale a number"),
        (("mug", tmp_path / "cube.stl"), {"scale": 0.0}, "scale"),
        (("mug", tmp_path / "cube.stl"), {"scale": -2.0}, "scale"),
        (("mug", tmp_path / "cube.stl"), {"object_frame": (1, 2, 3)}, "frame"),
        (("sofa", tmp_path / "cube.stl"), {}, "unknown category"),
        (("mug", tmp_path / "cube.stl"), {"decomposition": "vhacd"}, "decomposition must be one of"),
    ]
    for (category, path), kwargs, message in cases:
        with pytest.raises(ValueError, match=message) as err:
            load_user_object(category, path, tmp_path / "cache", **kwargs)
        assert "\n" not in str(err.value), str(err.value)
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").rglob("instance.json"))


def test_a_coacd_process_that_dies_is_a_one_line_error(tmp_path, monkeypatch):
    import concurrent.futures
    from concurrent.futures.process import BrokenProcessPool

    pytest.importorskip("coacd")

    class DeadPool:
        def __init__(self, *args, **kwargs):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def submit(self, *args, **kwargs):
            raise BrokenProcessPool("the child exited")

    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", DeadPool)
    _cup().export(tmp_path / "cup.obj")
    with pytest.raises(ValueError, match=r"cup.obj: CoACD's process died on this mesh; use --object-collision hull"):
        load_user_object("mug", tmp_path / "cup.obj", tmp_path / "cache", decomposition="coacd")
