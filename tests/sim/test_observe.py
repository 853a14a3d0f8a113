"""The one observation pipeline and windowed renders."""
import numpy as np
import pytest

from sim.camera import Camera, CameraConfig, backproject, sample_viewpoint
from sim.categories import build_instance, instance_ids
from sim.masks import MaskErrorConfig
from sim.noise import DepthNoiseConfig
from sim.observe import ObservationConfig, observe_object, visible_fraction
from sim.scene import ClutterConfig, place_objects
from sim.world import World

CLEAN = DepthNoiseConfig(enabled=False)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    cache = tmp_path_factory.mktemp("objects")
    insts = [build_instance(c, int(instance_ids("test", 3)[k]), cache) for k, c in enumerate(["mug", "box", "bowl"])]
    world = World()
    objects = place_objects(world, insts, np.random.default_rng(2), ClutterConfig(toppled_fraction=0.0))
    camera = Camera()
    lo, hi = world.object_aabb(objects[0].body)
    T_world_cam = sample_viewpoint(CameraConfig(), (lo + hi) / 2, np.random.default_rng(0), 0.1)
    yield world, objects, camera, T_world_cam
    world.close()


def test_exact_mask_and_clean_depth_give_the_backprojected_object(scene):
    world, objects, camera, T = scene
    body = objects[0].body
    render = camera.render(world.client, T)
    view = observe_object(render, body.body_id, body.part_links, camera.intrinsics.K, np.random.default_rng(0),
                          ObservationConfig(noise=CLEAN))
    expected, _ = backproject(render.depth, camera.intrinsics.K, render.seg_body == body.body_id)
    assert view.num_points > 200 and view.foreign_fraction == 0.0
    np.testing.assert_array_equal(np.sort(view.points, axis=0), np.sort(expected, axis=0))
    assert (view.part_labels == 0).all()


def test_mask_errors_label_foreign_points(scene):
    world, objects, camera, T = scene
    body = objects[0].body
    render = camera.render(world.client, T)
    cfg = ObservationConfig(noise=CLEAN, mask_errors=MaskErrorConfig(enabled=True, boundary_px_min=3.0,
                                                                      boundary_px_max=4.0))
    view = observe_object(render, body.body_id, body.part_links, camera.intrinsics.K, np.random.default_rng(0), cfg)
    on_object = render.seg_body[view.pixels[:, 0], view.pixels[:, 1]] == body.body_id
    np.testing.assert_array_equal(view.part_labels < 0, ~on_object)
    assert 0.0 < view.foreign_fraction < 0.5


def test_window_render_matches_the_full_frame(scene):
    world, objects, camera, T = scene
    lo, hi = world.object_aabb(objects[0].body)
    window = camera.window_around(T, lo, hi, margin=10)
    assert window is not None
    full, part = camera.render(world.client, T), camera.render(world.client, T, window)
    np.testing.assert_array_equal(full.seg_body[window], part.seg_body[window])
    np.testing.assert_allclose(full.depth[window], part.depth[window], atol=1e-5)
    body = objects[0].body.body_id
    assert (part.seg_body == body).sum() == (full.seg_body == body).sum()  # the whole object is inside
    outside = np.ones(full.depth.shape, bool)
    outside[window] = False
    assert (part.depth[outside] == 0).all() and (part.seg_body[outside] == -1).all()


def test_visible_fraction():
    assert visible_fraction(50, 100) == 0.5 and visible_fraction(0, 0) == 0.0 and visible_fraction(101, 100) == 1.0
