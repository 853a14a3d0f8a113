"""Where episodes build their object instances."""
from grasping.scene import default_cache_dir


def test_episode_instances_go_to_the_user_cache_never_the_working_directory(monkeypatch, tmp_path):
    monkeypatch.delenv("FLOW6D_OBJECTS", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "xdg" / "flow6d" / "objects"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_cache_dir() == tmp_path / "home" / ".cache" / "flow6d" / "objects"
    monkeypatch.setenv("FLOW6D_OBJECTS", str(tmp_path / "mine"))
    assert default_cache_dir() == tmp_path / "mine"


def test_clutter_adds_rigid_neighbours_and_leaves_the_rest_of_the_episode_as_it_was(tmp_path):
    import dataclasses

    import numpy as np

    from grasping.scene import SceneConfig, build_scene, sweep_rectangle

    plain = SceneConfig(cache_dir=str(tmp_path))
    crowded = dataclasses.replace(plain, clutter=(3, 3))
    with build_scene("drawer", 2, plain) as alone, build_scene("drawer", 2, crowded) as scene:
        # The cabinet, its open joint and the camera come from the episode's stream, not the clutter's.
        np.testing.assert_allclose(scene.world.object_pose(), alone.world.object_pose(), atol=5e-3)
        np.testing.assert_allclose(scene.T_world_cam, alone.T_world_cam, atol=1e-4)  # it looks at the settled box
        assert scene.target_joint == alone.target_joint and not alone.neighbours
        assert 1 <= len(scene.neighbours) <= 3
        assert all(o.instance.category in plain.neighbour_categories for o in scene.neighbours)
        # No neighbour stands where the drawers slide out.
        lo, hi = sweep_rectangle(scene.world)
        for obj in scene.neighbours:
            a, b = scene.world.object_aabb(obj.body)
            assert np.any(a[:2] > hi - 1e-3) or np.any(b[:2] < lo + 1e-3)
        report = scene.neighbour_report()
        assert report["neighbours_off_table"] == 0 and report["neighbours_moved_cm"] < 0.5
        # Knock one off the table and push another: the report says so.
        first, second = scene.neighbours[0].body, scene.neighbours[-1].body
        T = scene.world.object_pose(second)
        T[0, 3] += 0.05
        scene.world.set_object_pose(T, second)
        T = scene.world.object_pose(first)
        T[:3, 3] = [0.0, 2.0, -0.5]
        scene.world.set_object_pose(T, first)
        report = scene.neighbour_report()
        assert report["neighbours_off_table"] == 1
        if second is not first:
            assert abs(report["neighbours_moved_cm"] - 5.0) < 0.5
