"""Two synthetic samples written to an .rrd and read back with rerun's own reader."""
from __future__ import annotations

import numpy as np
import pytest

from recording import Recorder, log_sample, paths, read_component, read_entities, read_recording
from sim.geometry import matrix_to_quat, transform_points

from tests.recording.synthetic import HEIGHT, WIDTH, make_images, make_sample

NUM_SAMPLES = 2
NUM_POINTS = 300
NUM_PARTS = 2
NUM_JOINTS = 1


@pytest.fixture(scope="module")
def two_samples(tmp_path_factory):
    samples = [make_sample(np.random.default_rng(i), NUM_POINTS) for i in range(NUM_SAMPLES)]
    rrd = tmp_path_factory.mktemp("rec") / "nested" / "samples.rrd"
    with Recorder(rrd, recording_id="test-samples", name="two samples", kind="generate") as rec:
        for i, sample in enumerate(samples):
            depth, seg = make_images(np.random.default_rng(100 + i))
            log_sample(rec, sample, depth, seg, index=i, part_names=("base", "lid"))
    return rrd, samples


def test_expected_entities_and_row_counts(two_samples):
    rrd, _ = two_samples
    rows = read_entities(rrd)
    expected = [
        paths.WORLD, paths.CAMERA, paths.CAMERA_DEPTH, paths.CAMERA_SEGMENTATION,
        paths.POINTS, paths.GT_BOXES, paths.GT_JOINTS, paths.SAMPLE_INFO,
    ]
    for path in expected:
        assert rows.get(path) == NUM_SAMPLES, (path, rows)
    assert set(rows) == set(expected), "log_sample wrote entities nobody expects"


def test_one_row_per_sample_on_the_sample_timeline(two_samples):
    rrd, _ = two_samples
    summary = read_recording(rrd)
    assert summary.recording_id == "test-samples"
    for path in (paths.POINTS, paths.GT_BOXES, paths.GT_JOINTS, paths.CAMERA_DEPTH):
        assert summary[path].times(paths.SAMPLE) == list(range(NUM_SAMPLES))


def test_instance_counts_per_sample(two_samples):
    rrd, _ = two_samples
    s = read_recording(rrd)
    assert s[paths.POINTS].instances("Points3D:positions") == [NUM_POINTS] * NUM_SAMPLES
    assert s[paths.POINTS].instances("Points3D:class_ids") == [NUM_POINTS] * NUM_SAMPLES
    assert s[paths.GT_BOXES].instances("Boxes3D:centers") == [NUM_PARTS] * NUM_SAMPLES
    assert s[paths.GT_BOXES].instances("Boxes3D:labels") == [NUM_PARTS] * NUM_SAMPLES
    assert s[paths.GT_JOINTS].instances("Arrows3D:vectors") == [NUM_JOINTS] * NUM_SAMPLES
    assert s[paths.CAMERA].instances("Pinhole:image_from_camera") == [1] * NUM_SAMPLES
    assert s[paths.CAMERA].instances("Transform3D:translation") == [1] * NUM_SAMPLES
    # One context per sample: background plus one class per part, ids shifted by one.
    contexts = read_component(rrd, paths.WORLD, "AnnotationContext:context")
    for (context,) in contexts:
        infos = {c["class_id"]: c["class_description"]["info"]["label"] for c in context}
        assert infos == {0: "background", 1: "base", 2: "lid"}


def test_geometry_is_logged_in_the_world_frame(two_samples):
    rrd, samples = two_samples
    positions = read_component(rrd, paths.POINTS, "Points3D:positions")
    centers = read_component(rrd, paths.GT_BOXES, "Boxes3D:centers")
    quats = read_component(rrd, paths.GT_BOXES, "Boxes3D:quaternions")
    half_sizes = read_component(rrd, paths.GT_BOXES, "Boxes3D:half_sizes")
    vectors = read_component(rrd, paths.GT_JOINTS, "Arrows3D:vectors")
    class_ids = read_component(rrd, paths.POINTS, "Points3D:class_ids")
    for i, sample in enumerate(samples):
        T = sample["T_world_cam"]
        T_world_part = T @ sample["T_cam_part"]
        np.testing.assert_allclose(positions[i], transform_points(T, sample["points"]), atol=1e-5)
        np.testing.assert_array_equal(class_ids[i], sample["part_labels"] + 1)  # 0 is background
        np.testing.assert_allclose(centers[i], T_world_part[:, :3, 3], atol=1e-5)
        np.testing.assert_allclose(half_sizes[i], sample["part_extents"] / 2, atol=1e-6)
        # q and -q are the same rotation.
        q_ref = matrix_to_quat(T_world_part[:, :3, :3])
        assert np.all(np.abs(np.abs(np.sum(quats[i] * q_ref, axis=-1)) - 1) < 1e-5)
        # Arrows are 10 cm along the world-frame joint axis.
        np.testing.assert_allclose(np.linalg.norm(vectors[i], axis=-1), 0.1, atol=1e-6)
        axis_world = T[:3, :3] @ sample["joint_axis"][0]
        np.testing.assert_allclose(vectors[i][0] / 0.1, axis_world, atol=1e-5)


def test_camera_and_images(two_samples):
    rrd, samples = two_samples
    K = read_component(rrd, paths.CAMERA, "Pinhole:image_from_camera")
    res = read_component(rrd, paths.CAMERA, "Pinhole:resolution")
    # rerun stores the 3x3 matrix column-major.
    np.testing.assert_allclose(np.asarray(K[0]).reshape(3, 3).T, samples[0]["intrinsics"])
    np.testing.assert_allclose(np.asarray(res[0]).reshape(2), [WIDTH, HEIGHT])
    formats = read_component(rrd, paths.CAMERA_DEPTH, "DepthImage:format")
    assert (formats[0][0]["width"], formats[0][0]["height"]) == (WIDTH, HEIGHT)


def test_a_dataset_recording_opens_on_its_own_layout(two_samples):
    rrd, _ = two_samples
    views = read_recording(rrd).views
    assert ("3D", paths.WORLD) in views and ("TextDocument", paths.SAMPLE_INFO) in views
    assert [origin for kind, origin in views if kind == "2D"] == [paths.CAMERA, paths.CAMERA]
    assert not {kind for kind, _ in views} & {"BarChart", "TimeSeries", "TextLog"}  # no estimator, no episode


def test_rigid_sample_clears_joint_arrows(tmp_path, sample_factory):
    # A rigid sample after an articulated one must not leave the previous joint arrows on screen.
    rigid = dict(sample_factory(0), joint_type=np.array([], dtype=str), joint_axis=np.zeros((0, 3)),
                 joint_origin=np.zeros((0, 3)), joint_state=np.zeros(0))
    rrd = tmp_path / "mixed.rrd"
    with Recorder(rrd) as rec:
        log_sample(rec, sample_factory(1), index=0)
        log_sample(rec, rigid, index=1)
    s = read_recording(rrd)
    assert s[paths.GT_JOINTS].instances("Arrows3D:vectors") == [1, 0]
    # Without images only the pinhole is logged; its size comes from the principal point.
    assert paths.CAMERA_DEPTH not in s
    res = read_component(rrd, paths.CAMERA, "Pinhole:resolution")
    np.testing.assert_allclose(np.asarray(res[0]).reshape(2), [WIDTH, HEIGHT])


def test_wrong_number_of_part_names_is_an_error(tmp_path, sample_factory):
    with Recorder(tmp_path / "x.rrd") as rec, pytest.raises(ValueError, match="need 2 part names"):
        log_sample(rec, sample_factory(0), index=0, part_names=("only one",))
