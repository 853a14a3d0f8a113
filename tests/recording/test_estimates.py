"""`log_estimate` and `flow6d evaluate --record`, read back with rerun's own reader."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from perception.bins import PoseBins
from perception.estimator import STAGES, Flow6DEstimator
from perception.model import Flow6D
from recording import (NullRecorder, Recorder, colors, log_estimate, paths, read_component, read_recording, root_errors,
                       true_bins)
from tests.perception.conftest import tiny_flow6d
from tests.perception.synthetic import make_samples

NUM_SAMPLES = 2
NUM_POINTS = 300


@pytest.fixture(scope="module")
def estimator() -> Flow6DEstimator:
    # Untrained and tiny: the recording only needs the shapes of a real estimate and trace.
    torch.manual_seed(0)
    bins = PoseBins.create(60, [-0.05] * 3, [0.05] * 3)
    return Flow6DEstimator(Flow6D(tiny_flow6d(), bins))


@pytest.fixture(scope="module")
def samples() -> list[dict]:
    return make_samples(NUM_SAMPLES, seed=0, category="mug", num_points=NUM_POINTS)


@pytest.fixture(scope="module")
def recorded(estimator, samples, tmp_path_factory):
    torch.set_num_threads(1)
    pose = estimator.estimate([s["points"] for s in samples], T_world_cam=np.stack([s["T_world_cam"] for s in samples]),
                              return_trace=True)
    rrd = tmp_path_factory.mktemp("est") / "estimates.rrd"
    with Recorder(rrd, recording_id="test-estimates") as rec:
        for i, sample in enumerate(samples):
            log_estimate(rec, pose, i, sample=sample, part_names=("body",), item=i)
    return rrd, pose, read_recording(rrd)


def test_trace_shapes_are_what_the_logger_expects(recorded):
    _, pose, _ = recorded
    tr = pose.diagnostics.trace
    assert tr is not None and tr.cfm_states is not None
    S, K, N = tr.dfm_probs.shape[1], tr.bin_centers.shape[1], pose.diagnostics.top_probs.shape[-1]
    assert tr.dfm_probs.shape == (NUM_SAMPLES, S, 6, K)
    assert tr.cfm_states.shape[0] == NUM_SAMPLES and tr.cfm_states.shape[2] == 6
    assert pose.diagnostics.top_bins.shape == pose.diagnostics.top_probs.shape == (NUM_SAMPLES, 6, N)


def test_every_entity_with_its_row_count(recorded):
    _, pose, s = recorded
    steps, cfm_len = pose.diagnostics.trace.dfm_probs.shape[1], pose.diagnostics.trace.cfm_states.shape[1]
    per_sample = [paths.EST_BOXES, paths.ESTIMATOR_TOPN, paths.ESTIMATOR_SUMMARY, paths.ESTIMATOR_ERROR_ROT,
                  paths.ESTIMATOR_ERROR_TRANS, paths.GT_BOXES, paths.POINTS, paths.CAMERA, paths.SAMPLE_INFO]
    per_sample += [paths.timing(stage) for stage in STAGES]
    for entity in per_sample:
        assert entity in s, f"{entity} missing from {sorted(s.entities)}"
        assert s[entity].times(paths.SAMPLE) == list(range(NUM_SAMPLES)), entity
    # steps rows per dimension and sample, each stamped with its step, its sample and its estimate;
    # the samples' flows run back to back, so no sample overwrites another's step.
    per_step = [i for i in range(NUM_SAMPLES) for _ in range(steps)]
    for dim in paths.POSE_DIMS:
        for entity in (s[paths.dfm_dim(dim)], s[paths.dfm_truth(dim)]):
            assert entity.num_rows == NUM_SAMPLES * steps
            assert entity.times(paths.DFM_STEP) == list(range(NUM_SAMPLES * steps))
            assert entity.times(paths.SAMPLE) == entity.times(paths.ESTIMATE) == per_step
    residual = s[paths.ESTIMATOR_CFM_RESIDUAL]
    assert residual.times(paths.CFM_STEP) == list(range(NUM_SAMPLES * cfm_len))
    assert residual.times(paths.ESTIMATE) == [i for i in range(NUM_SAMPLES) for _ in range(cfm_len)]
    # The step timelines are switched off after each trace: nothing else carries a stale step.
    for entity in per_sample:
        assert not s[entity].timelines & {paths.DFM_STEP, paths.CFM_STEP}, entity
    # The estimate's own rows carry its number; the next sample's ground truth does not.
    assert s[paths.EST_BOXES].times(paths.ESTIMATE) == list(range(NUM_SAMPLES))
    assert paths.ESTIMATE not in s[paths.GT_BOXES].timelines | s[paths.SAMPLE_INFO].timelines
    assert paths.EST_JOINTS not in s  # a rigid category has no joints to draw


def test_logged_values_match_the_estimate(recorded, samples):
    rrd, pose, _ = recorded
    K = pose.diagnostics.trace.bin_centers.shape[1]
    steps = pose.diagnostics.trace.dfm_probs.shape[1]
    for d, dim in enumerate(paths.POSE_DIMS):
        values = read_component(rrd, paths.dfm_dim(dim), "BarChart:values")
        got = np.stack([np.asarray(v[0]["buffer"]) for v in values]).reshape(NUM_SAMPLES, steps, K)
        np.testing.assert_allclose(got, pose.diagnostics.trace.dfm_probs[:, :, d], atol=1e-6)
    # Bars sit at the bin centres, degrees for angles and centimetres for translations.
    x = np.asarray(read_component(rrd, paths.dfm_dim("rz"), "BarChart:abscissa")[0][0]["buffer"])
    np.testing.assert_allclose(x, np.degrees(pose.diagnostics.trace.bin_centers[2]), atol=1e-4)
    x = np.asarray(read_component(rrd, paths.dfm_dim("tx"), "BarChart:abscissa")[0][0]["buffer"])
    np.testing.assert_allclose(x, 100 * pose.diagnostics.trace.bin_centers[3], atol=1e-4)

    residual = np.stack(read_component(rrd, paths.ESTIMATOR_CFM_RESIDUAL, "Scalars:scalars"))
    np.testing.assert_allclose(residual, pose.diagnostics.trace.cfm_states.reshape(-1, 6), atol=1e-6)

    topn = read_component(rrd, paths.ESTIMATOR_TOPN, "BarChart:values")
    for i, (tensor,) in enumerate(topn):
        assert tensor["shape"] == [6 * pose.diagnostics.top_probs.shape[-1]]
        np.testing.assert_allclose(tensor["buffer"], pose.diagnostics.top_probs[i].reshape(-1), atol=1e-6)

    centers = read_component(rrd, paths.EST_BOXES, "Boxes3D:centers")
    box_colors = read_component(rrd, paths.EST_BOXES, "Boxes3D:colors")
    trans = read_component(rrd, paths.ESTIMATOR_ERROR_TRANS, "Scalars:scalars")
    for i, sample in enumerate(samples):
        t_world = sample["T_world_cam"] @ np.append(pose.t[i, 0], 1.0)
        np.testing.assert_allclose(centers[i][0], t_world[:3], atol=1e-5)
        t_gt = sample["T_cam_part"][0, :3, 3]
        np.testing.assert_allclose(trans[i], 100 * np.linalg.norm(pose.t[i, 0] - t_gt), rtol=1e-6)
        assert 0 <= root_errors(pose, sample, item=i)[0] <= 180
    # Estimated boxes are drawn in the estimate colour, never the ground-truth one.
    est_rgba = int(np.asarray(box_colors[0]).reshape(-1)[0])
    assert est_rgba >> 8 == (colors.EST[0] << 16 | colors.EST[1] << 8 | colors.EST[2])
    assert colors.EST != colors.GT

    summary = read_component(rrd, paths.ESTIMATOR_SUMMARY, "TextDocument:text")[1][0]
    assert "top-5 bins" in summary and "root error" in summary and "true bin" in summary
    assert f"dfm_step {steps}..{2 * steps - 1}" in summary and summary.startswith("**estimate 1 of sample 1**")


def test_true_bins_are_marked_at_every_step(recorded, samples):
    rrd, pose, _ = recorded
    bins = pose.diagnostics.trace.bins
    steps = pose.diagnostics.trace.dfm_probs.shape[1]
    for i, sample in enumerate(samples):
        expected = true_bins(pose, sample, item=i)
        # Translation bins checked from first principles: the true root position, in the working
        # frame relative to the cloud centroid, lies inside its bin.
        t_work = pose.diagnostics.R_work_cam[i] @ (sample["T_cam_part"][0, :3, 3] - pose.diagnostics.centroid[i])
        centres = pose.diagnostics.trace.bin_centers[3:, expected[3:]].diagonal()
        assert np.all(np.abs(centres - t_work) <= np.asarray(bins.width[3:]) / 2 + 1e-9)
        for d, dim in enumerate(paths.POSE_DIMS):
            x = read_component(rrd, paths.dfm_truth(dim), "BarChart:abscissa")[i * steps:(i + 1) * steps]
            heights = read_component(rrd, paths.dfm_truth(dim), "BarChart:values")[i * steps:(i + 1) * steps]
            scale = np.degrees(1.0) if d < 3 else 100.0
            for k in range(steps):
                np.testing.assert_allclose(np.asarray(x[k][0]["buffer"]), [scale * pose.diagnostics.trace.bin_centers[d, expected[d]]],
                                           atol=1e-4)
                # As tall as the step's highest bar: on the plot's scale at every step.
                np.testing.assert_allclose(heights[k][0]["buffer"], [pose.diagnostics.trace.dfm_probs[i, k, d].max()], atol=1e-6)
    packed = int(np.asarray(read_component(rrd, paths.dfm_truth("rx"), "BarChart:color")[0]).reshape(-1)[0])
    assert packed >> 8 == (colors.GT[0] << 16 | colors.GT[1] << 8 | colors.GT[2])


def test_blueprint_shows_the_estimator(recorded):
    _, _, s = recorded
    for view in [("BarChart", paths.dfm_dim(d)) for d in paths.POSE_DIMS] + [
        ("BarChart", paths.ESTIMATOR_TOPN), ("TimeSeries", paths.ESTIMATOR_CFM_RESIDUAL),
        ("TimeSeries", paths.TIMINGS), ("TimeSeries", paths.ESTIMATOR_ERROR), ("TextDocument", paths.ESTIMATOR_SUMMARY),
    ]:
        assert view in s.views, view


def test_without_trace_or_sample_only_boxes_and_timings(estimator, samples, tmp_path):
    pose = estimator.estimate(samples[0]["points"], T_world_cam=samples[0]["T_world_cam"], stage1_only=True)
    traced = estimator.estimate(samples[0]["points"], T_world_cam=samples[0]["T_world_cam"], stage1_only=True,
                                return_trace=True)
    rrd = tmp_path / "plain.rrd"
    with Recorder(rrd) as rec:
        log_estimate(rec, pose, 0)
        log_estimate(rec, traced, 1)  # stage 1 only: bins but no CFM trajectory
    s = read_recording(rrd)
    assert s[paths.EST_BOXES].times(paths.SAMPLE) == [0, 1]
    assert s[paths.timing("total")].num_rows == 2
    assert s[paths.dfm_dim("rx")].times(paths.SAMPLE) == [1] * traced.diagnostics.trace.dfm_probs.shape[1]
    for absent in (paths.ESTIMATOR_CFM_RESIDUAL, paths.GT_BOXES, paths.ESTIMATOR_ERROR_ROT):
        assert absent not in s, absent


def test_flows_of_other_lengths_follow_each_other_on_the_step_timelines(estimator, samples, tmp_path):
    # A tracker's cold start traces the checkpoint's steps, a tracked view its own fewer ones.
    s0 = samples[0]
    cold = estimator.estimate(s0["points"], T_world_cam=s0["T_world_cam"], return_trace=True)
    tracked = estimator.estimate_from_prior(s0["points"], s0["T_world_cam"], s0["T_cam_part"][0], hypotheses=1,
                                            dims="rotation", dfm_steps=3, steps=3, return_trace=True)
    S, S_cfm = cold.diagnostics.trace.dfm_probs.shape[1], cold.diagnostics.trace.cfm_states.shape[1]
    assert tracked.diagnostics.trace.dfm_probs.shape[1] == 3 < S
    rrd = tmp_path / "lengths.rrd"
    with Recorder(rrd) as rec:
        nxt = log_estimate(rec, cold, None, number=0, first_steps=(0, 0))
        assert nxt == (S, S_cfm)
        nxt = log_estimate(rec, tracked, None, number=1, first_steps=nxt)
        assert nxt == (S + 3, S_cfm + 4)  # the CFM trace holds its start state and 3 steps
        assert log_estimate(rec, cold, None, number=2, first_steps=nxt) == (2 * S + 3, 2 * S_cfm + 4)
    s = read_recording(rrd)
    rx = s[paths.dfm_dim("rx")]
    assert rx.times(paths.DFM_STEP) == list(range(2 * S + 3))
    assert rx.times(paths.ESTIMATE) == [0] * S + [1] * 3 + [2] * S
    assert s[paths.ESTIMATOR_CFM_RESIDUAL].times(paths.CFM_STEP) == list(range(2 * S_cfm + 4))


def test_estimated_joints_are_drawn_in_the_world(estimator, samples, tmp_path):
    pose = estimator.estimate(samples[0]["points"], T_world_cam=samples[0]["T_world_cam"])
    axis = np.array([[[0.0, 0.0, 2.0], [1.0, 0.0, 0.0]]])
    jointed = dataclasses.replace(pose, joint_type=("revolute", "prismatic"), joint_axis=axis,
                                  joint_origin=np.zeros((1, 2, 3)), joint_state=np.array([[0.5, 0.02]]))
    T_world_cam = samples[0]["T_world_cam"]
    rrd = tmp_path / "joints.rrd"
    with Recorder(rrd) as rec:
        log_estimate(rec, jointed, 3, T_world_cam=T_world_cam)
    s = read_recording(rrd)
    assert s[paths.EST_JOINTS].instances("Arrows3D:vectors") == [2]
    vectors = read_component(rrd, paths.EST_JOINTS, "Arrows3D:vectors")[0]
    np.testing.assert_allclose(vectors[0], 0.1 * T_world_cam[:3, 2], atol=1e-6)
    assert list(read_component(rrd, paths.EST_JOINTS, "Arrows3D:labels")[0]) == ["revolute 0.500", "prismatic 0.020"]


def test_articulated_estimate_with_its_ground_truth(tmp_path):
    # A real (untrained) articulated model: the joint fields come straight from the estimator.
    from tests.recording.synthetic import make_sample as make_laptop

    config = dataclasses.replace(tiny_flow6d(), category="laptop", num_parts=2, num_joints=1)
    est = Flow6DEstimator(Flow6D(config, PoseBins.create(60, [-0.05] * 3, [0.05] * 3)))
    sample = make_laptop(np.random.default_rng(0))
    pose = est.estimate(sample["points"], T_world_cam=sample["T_world_cam"], return_trace=True)
    rrd = tmp_path / "laptop.rrd"
    with Recorder(rrd) as rec:
        log_estimate(rec, pose, 0, sample=sample, part_names=("base", "lid"))
    s = read_recording(rrd)
    assert s[paths.EST_BOXES].instances("Boxes3D:half_sizes") == [2]
    assert s[paths.GT_BOXES].instances("Boxes3D:half_sizes") == [2]
    assert s[paths.EST_JOINTS].instances("Arrows3D:vectors") == [1]
    assert s[paths.GT_JOINTS].instances("Arrows3D:vectors") == [1]
    assert read_component(rrd, paths.EST_JOINTS, "Arrows3D:labels")[0][0].startswith("revolute ")


def test_null_recorder_and_bad_arguments(estimator, samples, tmp_path):
    pose = estimator.estimate(samples[0]["points"], T_world_cam=samples[0]["T_world_cam"])
    log_estimate(NullRecorder(), pose, 0, sample=samples[0], item=5)  # off: not even checked
    with Recorder(tmp_path / "bad.rrd") as rec:
        with pytest.raises(ValueError, match="item must be in 0..0"):
            log_estimate(rec, pose, 0, item=1)
        with pytest.raises(ValueError, match="need 1 part names"):
            log_estimate(rec, pose, 0, part_names=("a", "b"))


def test_evaluate_record_end_to_end(tmp_path, monkeypatch, capsys):
    from flow6d_cli.main import main

    data, ckpt = tmp_path / "d", tmp_path / "m.pt"
    assert main(["generate", "--category", "mug", "--num", "4", "--shard-size", "4", "--instances", "1",
                 "--out", str(data)]) == 0
    # A small network keeps the three evaluations below to a few seconds on a shared CPU.
    small = ["flow6d.dfm.hidden=32", "flow6d.cfm.hidden=32", "flow6d.encoder.sa1_centroids=32",
             "flow6d.encoder.sa1_mlp=[16,16]", "flow6d.encoder.sa2_centroids=8", "flow6d.encoder.sa2_mlp=[32]",
             "flow6d.encoder.global_mlp=[32]"]
    assert main(["train", "--category", "mug", "--data", str(data), "--out", str(ckpt), "--debug", "--no-progress",
                 "--batch-size", "4", *[a for kv in small for a in ("--set", kv)]]) == 0
    base = ["evaluate", "--checkpoint", str(ckpt), "--data", str(data), "--threads", "1"]
    assert main(base + ["--json", str(tmp_path / "plain.json")]) == 0
    rrd = tmp_path / "eval.rrd"
    assert main(base + ["--json", str(tmp_path / "rec.json"), "--record", str(rrd), "--record-samples", "3"]) == 0

    # Recording changes no reported number (latency is wall time, so it is left out).
    plain, recorded = (json.loads((tmp_path / f).read_text()) for f in ("plain.json", "rec.json"))
    plain.pop("latency_ms"), recorded.pop("latency_ms")
    assert plain == recorded

    s = read_recording(rrd)
    for entity in (paths.POINTS, paths.GT_BOXES, paths.EST_BOXES, paths.ESTIMATOR_TOPN, paths.ESTIMATOR_ERROR_ROT,
                   paths.timing("dfm")):
        assert s[entity].times(paths.SAMPLE) == [0, 1, 2], entity
    # Three samples' flows back to back on the step timelines, each marked with its true bins.
    steps = s[paths.dfm_dim("rx")].times(paths.DFM_STEP)
    assert steps == list(range(len(steps))) and len(steps) % 3 == 0
    assert s[paths.dfm_truth("rx")].times(paths.DFM_STEP) == steps
    assert sorted(set(s[paths.dfm_dim("rx")].times(paths.ESTIMATE))) == [0, 1, 2]
    cfm = s[paths.ESTIMATOR_CFM_RESIDUAL].times(paths.CFM_STEP)
    assert cfm == list(range(len(cfm))) and len(cfm) % 3 == 0
    assert s[paths.EST_BOXES].instances("Boxes3D:half_sizes") == [1, 1, 1]

    # Bad flags fail in one line before any evaluation: a negative count, a viewer with no display.
    capsys.readouterr()
    assert main(base + ["--record-samples", "-1", "--record", str(rrd)]) == 2
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(base + ["--spawn"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert "--record-samples must be >= 0" in err[0] and "cannot spawn a rerun viewer" in err[1]
