"""Multi-object scenes: placement without overlap, settling, rest-pose classification."""
import numpy as np
import pytest

from sim.categories import build_instance, instance_ids
from sim.geometry import make_transform
from sim.scene import ClutterConfig, footprint_radius, place_around, place_objects, random_rotation, rest_pose_of
from sim.world import World


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("objects")


def _rot_x(deg):
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


@pytest.mark.parametrize("deg, kind", [(0, "upright"), (15, "upright"), (45, "tilted"), (90, "side"),
                                       (100, "side"), (135, "tilted"), (175, "upside_down"), (180, "upside_down")])
def test_rest_pose_from_the_up_axis(deg, kind):
    assert rest_pose_of(make_transform(_rot_x(deg), np.zeros(3))) == kind


def test_random_rotations_are_rotations_and_cover_all_tilts():
    rng = np.random.default_rng(0)
    R = np.stack([random_rotation(rng) for _ in range(2000)])
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    # Uniform on SO(3): the up axis's z component is uniform on [-1, 1].
    z = R[:, 2, 2]
    assert abs(z.mean()) < 0.05 and abs(np.mean(z < -0.5) - 0.25) < 0.04


def _instances(cache_dir, categories):
    return [build_instance(c, int(instance_ids("train", 5)[k]), cache_dir) for k, c in enumerate(categories)]


def test_objects_settle_on_the_table_without_overlap(cache_dir):
    insts = _instances(cache_dir, ["can", "box", "mug", "bottle", "laptop"])
    with World() as world:
        objects = place_objects(world, insts, np.random.default_rng(3), ClutterConfig(toppled_fraction=0.5))
        assert objects[0].instance is insts[0]  # the target is always placed
        assert len(world.objects) == len(objects) >= 3
        for obj in objects:
            # Above the table top and not sunk into it (AABBs of rotated links are loose: ask the contacts).
            contacts = world.client.getClosestPoints(obj.body.body_id, world.table_id, 0.05)
            assert world.object_pose(obj.body)[2, 3] > 0.0
            assert all(c[8] > -0.005 for c in contacts)
            v, w = world.client.getBaseVelocity(obj.body.body_id)
            assert np.linalg.norm(v) < 0.05
            assert obj.rest_pose == rest_pose_of(world.object_pose(obj.body))
            if obj.instance.category == "laptop":
                assert not obj.toppled  # articulated objects always stand
        # Footprints do not interpenetrate: centres at least the smaller object's radius apart.
        centres = [world.object_pose(o.body)[:2, 3] for o in objects]
        for i in range(len(objects)):
            for j in range(i + 1, len(objects)):
                r = min(footprint_radius(objects[i].instance, False), footprint_radius(objects[j].instance, False))
                assert np.linalg.norm(centres[i] - centres[j]) > r


def test_toppled_cans_lie_down_and_standing_cans_stand(cache_dir):
    insts = _instances(cache_dir, ["can", "can", "can"])
    with World() as world:
        lying = place_objects(world, insts, np.random.default_rng(1), ClutterConfig(toppled_fraction=1.0))
        # A random drop may land a can on its base; most lie down.
        assert all(o.toppled for o in lying) and sum(o.rest_pose != "upright" for o in lying) >= 2
        world.clear_objects()
        standing = place_objects(world, insts, np.random.default_rng(1), ClutterConfig(toppled_fraction=0.0))
        assert [o.rest_pose for o in standing] == ["upright"] * len(standing) and len(standing) == 3


def test_same_seed_same_scene(cache_dir):
    insts = _instances(cache_dir, ["can", "bowl", "box"])
    poses = []
    for _ in range(2):
        with World() as world:
            objs = place_objects(world, insts, np.random.default_rng(7), ClutterConfig(toppled_fraction=0.5))
            poses.append(np.stack([world.object_pose(o.body) for o in objs]))
    np.testing.assert_array_equal(poses[0], poses[1])


def test_neighbours_crowd_a_placed_object_and_keep_off_its_sweep(cache_dir):
    insts = _instances(cache_dir, ["box", "can", "mug", "bottle", "bowl"])
    keep_out = [(np.array([-0.30, -0.05]), np.array([-0.10, 0.05]))]  # e.g. where a door folds down
    config = ClutterConfig(toppled_fraction=0.0)
    with World() as world:
        target = world.load_object(insts[0])
        world.rest_on_table(np.zeros(2), 0.0)
        T_target = world.object_pose()
        neighbours = place_around(world, target, insts[1:], np.random.default_rng(0), config, keep_out)
        assert len(neighbours) >= 3 and world.object is target
        np.testing.assert_allclose(world.object_pose(), T_target, atol=5e-3)  # the target stays put (it settles 2 mm)
        t_lo, t_hi = world.object_aabb(target)
        near = 0
        for obj in neighbours:
            lo, hi = world.object_aabb(obj.body)
            for a, b in [(t_lo[:2], t_hi[:2]), *keep_out]:  # no footprint overlaps the target's or the sweep
                assert np.any(lo[:2] > b - 1e-3) or np.any(hi[:2] < a + 1e-3)
            gap = np.linalg.norm(np.maximum(np.maximum(t_lo[:2] - hi[:2], lo[:2] - t_hi[:2]), 0.0))
            near += gap < config.gap + config.max_neighbour_gap
        assert near >= 2  # packed around it, not scattered over the region
    with World() as world:  # the same draws give the same neighbours
        target = world.load_object(insts[0])
        world.rest_on_table(np.zeros(2), 0.0)
        again = place_around(world, target, insts[1:], np.random.default_rng(0), config, keep_out)
        assert [o.instance.category for o in again] == [o.instance.category for o in neighbours]


def test_keep_inside_holds_neighbours_packed_around_the_first_object_inside_the_region():
    from sim.scene import _free_spot

    loose = ClutterConfig(x_range=(-0.05, 0.20), y_range=(-0.2, 0.2))
    tight = ClutterConfig(x_range=(-0.05, 0.20), y_range=(-0.2, 0.2), keep_inside=True)
    first = [(np.array([0.18, 0.18]), 0.04)]  # the first object near a corner

    def spots(cfg):
        out = [_free_spot(0.03, first, np.random.default_rng(seed), cfg) for seed in range(200)]
        return np.array([xy for xy in out if xy is not None])

    def inside(xy, cfg):
        return (cfg.x_range[0] <= xy[:, 0]) & (xy[:, 0] <= cfg.x_range[1]) & (cfg.y_range[0] <= xy[:, 1]) & (
            xy[:, 1] <= cfg.y_range[1])

    assert not inside(spots(loose), loose).all()  # packing reaches past the edge by default
    held = spots(tight)
    assert len(held) > 150 and inside(held, tight).all()
    # Still packed close: most neighbours stand within a neighbour's distance of the first object.
    near = np.linalg.norm(held - first[0][0], axis=1) <= 0.04 + 0.03 + tight.gap + tight.max_neighbour_gap + 1e-9
    assert near.mean() > 0.5
