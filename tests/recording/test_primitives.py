"""Each generic logging helper, written once and read back: entities, rows, instances, values."""
from __future__ import annotations

import numpy as np
import pytest

import recording as rec_api
from recording import Recorder, paths, read_component, read_recording
from sim.geometry import axis_angle_to_matrix, make_transform

STEPS, K = 4, 10


def _poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(n, 3))
    return make_transform(
        axis_angle_to_matrix(axes / np.linalg.norm(axes, axis=-1, keepdims=True), rng.uniform(-3, 3, n)),
        rng.normal(size=(n, 3)),
    )


@pytest.fixture(scope="module")
def everything(tmp_path_factory):
    """One recording exercising every helper at control step 0 (and flow steps inside it)."""
    rrd = tmp_path_factory.mktemp("prim") / "all.rrd"
    rng = np.random.default_rng(0)
    data = {
        "T_part": _poses(1)[0],
        "box_T": _poses(3, 1),
        "box_ext": rng.uniform(0.05, 0.2, (3, 3)),
        "frames": _poses(4, 2),
        "grasps": _poses(3, 3),
        "probs": rng.dirichlet(np.ones(K), (STEPS, 6)),
        "residual": rng.normal(size=(5, 6)),
        "verts": rng.normal(size=(8, 3)),
        "faces": np.array([[0, 1, 2], [2, 3, 0], [4, 5, 6]]),
    }
    with Recorder(rrd, recording_id="prim") as r:
        rec_api.log_mesh(r, paths.object_part(1), data["verts"], data["faces"], color=(200, 0, 0), static=True)
        r.set_control_step(0, sim_time=0.0)
        rec_api.log_transform(r, paths.object_part(1), data["T_part"])
        rec_api.log_boxes(r, paths.EST_BOXES, data["box_T"], data["box_ext"], color=(255, 0, 0), labels=["a", "b", "c"])
        rec_api.log_axes(r, paths.EST_JOINTS, np.zeros((2, 3)), np.array([[0, 0, 3.0], [2.0, 0, 0]]), length=0.2)
        rec_api.log_pose_frames(r, paths.GRASP_CANDIDATES, data["frames"], length=0.05, labels=list("wxyz"))
        rec_api.log_grippers(r, paths.GRASP_CHOSEN, data["grasps"], np.array([0.02, 0.04, 0.08]))
        rec_api.log_line_strips(r, paths.PLAN_PATH, rng.normal(size=(7, 3)))
        rec_api.log_scalar(r, paths.timing("encoder"), 1.5)
        rec_api.log_text(r, paths.EPISODE_PHASE, "approach", level="INFO")
        rec_api.log_bar_chart(r, paths.ESTIMATOR_TOPN, np.array([0.5, 0.3, 0.2]))
        rec_api.log_bin_distributions(r, paths.ESTIMATOR_DFM, data["probs"])
        rec_api.log_scalar_trajectory(r, paths.ESTIMATOR_CFM_RESIDUAL, data["residual"])
        r.set_control_step(1, sim_time=0.25)
        rec_api.log_scalar(r, paths.timing("encoder"), 1.7)
        rec_api.log_scalar(r, paths.benchmark_success_rate("mug"), np.array([0.5]))
        rec_api.log_text(r, paths.EPISODE_OUTCOME, "success")
    return rrd, data, read_recording(rrd)


def test_rows_and_instances(everything):
    _, _, s = everything
    assert s[paths.object_part(1)].instances("Transform3D:translation") == [1]
    assert s[paths.EST_BOXES].instances("Boxes3D:centers") == [3]
    assert s[paths.EST_BOXES].instances("Boxes3D:labels") == [3]
    assert s[paths.EST_JOINTS].instances("Arrows3D:vectors") == [2]
    assert s[paths.GRASP_CANDIDATES].instances("Arrows3D:vectors") == [12]  # a triad per frame
    assert s[paths.GRASP_CANDIDATES].instances("Arrows3D:colors") == [12]
    assert s[paths.GRASP_CHOSEN].instances("LineStrips3D:strips") == [6]  # U and stem per gripper
    assert s[paths.PLAN_PATH].instances("LineStrips3D:strips") == [1]
    assert s[paths.timing("encoder")].num_rows == 2
    assert s[paths.EPISODE_PHASE].instances("TextLog:text") == [1]
    assert s[paths.ESTIMATOR_TOPN].num_rows == 1


def test_static_mesh(everything):
    _, data, s = everything
    mesh = s[paths.object_part(1)]
    assert len(mesh.static_rows) == 1
    assert mesh.static_rows[0].instances["Mesh3D:vertex_positions"] == len(data["verts"])
    assert mesh.static_rows[0].instances["Mesh3D:triangle_indices"] == len(data["faces"])


def test_timelines(everything):
    _, _, s = everything
    assert s[paths.timing("encoder")].times(paths.CONTROL_STEP) == [0, 1]
    assert s[paths.timing("encoder")].times(paths.SIM_TIME) == [0, 250_000_000]  # nanoseconds
    assert s[paths.EPISODE_OUTCOME].times(paths.CONTROL_STEP) == [1]


def test_bin_distributions_one_row_per_step_and_dim(everything):
    rrd, data, s = everything
    for d, dim in enumerate(paths.POSE_DIMS):
        entity = s[paths.dfm_dim(dim)]
        assert entity.times(paths.DFM_STEP) == list(range(STEPS))
        assert entity.times(paths.CONTROL_STEP) == [0] * STEPS  # still stamped with the outer time
        values = read_component(rrd, paths.dfm_dim(dim), "BarChart:values")
        for step, (tensor,) in enumerate(values):
            assert tensor["shape"] == [K]
            np.testing.assert_allclose(tensor["buffer"], data["probs"][step, d])
    # The step timelines are switched off afterwards: later logs do not carry them.
    assert s[paths.EPISODE_OUTCOME].timelines.isdisjoint({paths.DFM_STEP, paths.CFM_STEP})


def test_scalar_trajectory(everything):
    rrd, data, s = everything
    assert s[paths.ESTIMATOR_CFM_RESIDUAL].times(paths.CFM_STEP) == list(range(5))
    values = read_component(rrd, paths.ESTIMATOR_CFM_RESIDUAL, "Scalars:scalars")
    np.testing.assert_allclose(np.stack(values), data["residual"])
    assert read_component(rrd, paths.benchmark_success_rate("mug"), "Scalars:scalars")[0].tolist() == [0.5]


def test_arrow_values(everything):
    rrd, data, _ = everything
    joints = read_component(rrd, paths.EST_JOINTS, "Arrows3D:vectors")[0]
    np.testing.assert_allclose(joints, [[0, 0, 0.2], [0.2, 0, 0]], atol=1e-6)
    frames = read_component(rrd, paths.GRASP_CANDIDATES, "Arrows3D:vectors")[0].reshape(4, 3, 3)
    origins = read_component(rrd, paths.GRASP_CANDIDATES, "Arrows3D:origins")[0].reshape(4, 3, 3)
    T = data["frames"]
    np.testing.assert_allclose(frames, 0.05 * np.swapaxes(T[:, :3, :3], 1, 2), atol=1e-6)
    np.testing.assert_allclose(origins, np.repeat(T[:, None, :3, 3], 3, axis=1), atol=1e-5)


def test_gripper_outline_width(everything):
    rrd, data, _ = everything
    strips = read_component(rrd, paths.GRASP_CHOSEN, "LineStrips3D:strips")[0]
    for b, width in enumerate([0.02, 0.04, 0.08]):
        u = np.asarray(strips[2 * b])
        assert u.shape == (4, 3)
        # The fingertips straddle the TCP at the requested opening.
        np.testing.assert_allclose(np.linalg.norm(u[0] - u[3]), width, atol=1e-6)
        np.testing.assert_allclose((u[0] + u[3]) / 2, data["grasps"][b, :3, 3], atol=1e-5)


def test_images(tmp_path):
    rrd = tmp_path / "img.rrd"
    depth = np.full((6, 8), 1.25, dtype=np.float32)
    depth[0, 0], depth[0, 1] = np.nan, -1.0
    seg = np.full((6, 8), -1)
    seg[2:, :] = 0
    seg[4:, 4:] = 1
    with Recorder(rrd) as r:
        rec_api.log_depth(r, paths.CAMERA_DEPTH, depth)
        rec_api.log_segmentation(r, paths.CAMERA_SEGMENTATION, seg)
    (buffer,) = read_component(rrd, paths.CAMERA_DEPTH, "DepthImage:buffer")[0]
    logged = np.asarray(buffer, dtype=np.uint8).view(np.float32).reshape(6, 8)
    assert logged[0, 0] == 0 and logged[0, 1] == 0  # invalid depth is "no measurement"
    assert np.all(logged.flat[2:] == np.float32(1.25))
    (buffer,) = read_component(rrd, paths.CAMERA_SEGMENTATION, "SegmentationImage:buffer")[0]
    ids = np.asarray(buffer, dtype=np.uint8).view(np.uint16).reshape(6, 8)
    np.testing.assert_array_equal(ids, np.where(seg >= 0, seg + 1, 0))


@pytest.mark.parametrize(
    "call",
    [
        lambda r: rec_api.log_boxes(r, "b", np.zeros((2, 3, 3)), np.ones((2, 3))),
        lambda r: rec_api.log_boxes(r, "b", _poses(2), np.ones((3, 3))),
        lambda r: rec_api.log_boxes(r, "b", _poses(2), np.ones((2, 3)), labels=["one"]),
        lambda r: rec_api.log_points(r, "p", np.zeros((5, 2))),
        lambda r: rec_api.log_mesh(r, "m", np.zeros((3, 3)), np.zeros((1, 4))),
        lambda r: rec_api.log_bin_distributions(r, paths.ESTIMATOR_DFM, np.zeros((2, 5, 10))),
        lambda r: rec_api.log_depth(r, "d", np.zeros((2, 2, 2))),
    ],
)
def test_bad_shapes_are_errors(tmp_path, call):
    with Recorder(tmp_path / "bad.rrd") as r, pytest.raises(ValueError, match="Got"):
        call(r)
