"""Tracking: the continuous stage from a prior, and the policy that falls back to a cold start."""
import numpy as np
import pytest

from perception import checkpoint as ckpt_io
from perception.estimator import Flow6DEstimator
from perception.tracking import ObjectTracker, TrackingConfig, track
from sim.geometry import axis_angle_to_matrix, make_transform


def test_refine_is_deterministic_and_keeps_the_estimate_contract(trained_ckpt, samples):
    est = Flow6DEstimator.from_checkpoint(trained_ckpt)
    s = samples[0]
    prior = s["T_cam_part"][0]
    a = est.refine(s["points"], s["T_world_cam"], prior, start_step=9, seed=3)
    b = est.refine(s["points"], s["T_world_cam"], prior, start_step=9, seed=3)
    np.testing.assert_array_equal(a.R, b.R)
    np.testing.assert_array_equal(a.t, b.t)
    assert a.R.shape == (1, 1, 3, 3) and a.hypotheses == 1 and a.diagnostics.top_bins is None
    np.testing.assert_allclose(a.R[0, 0] @ a.R[0, 0].T, np.eye(3), atol=1e-9)
    # Batched rows equal their single-cloud runs.
    both = est.refine([samples[0]["points"], samples[1]["points"]], np.stack([samples[0]["T_world_cam"], samples[1]["T_world_cam"]]),
                      np.stack([prior, samples[1]["T_cam_part"][0]]), start_step=9, seed=3)
    np.testing.assert_allclose(both.R[0], a.R[0], atol=1e-5)
    with pytest.raises(ValueError, match="start_step must be in 0..9"):
        est.refine(s["points"], s["T_world_cam"], prior, start_step=10)
    with pytest.raises(ValueError, match="T_cam_prior must be finite"):
        est.refine(s["points"], s["T_world_cam"], np.full((4, 4), np.nan), start_step=9)
    # Fewer cold-start sampler steps leave a refinement on its own grid as it was.
    est.set_sampler_steps(3, 2)
    c = est.refine(s["points"], s["T_world_cam"], prior, start_step=9, seed=3, steps=10)
    np.testing.assert_array_equal(a.R, c.R)
    with pytest.raises(ValueError, match="start_step must be in 0..1"):
        est.refine(s["points"], s["T_world_cam"], prior, start_step=9)


# Both refinements, late (from the prior as the flow's state) and anchored (at the prior's bins).
REFINEMENTS = {
    "late": lambda est, s, prior: est.refine(s["points"], s["T_world_cam"], prior, start_step=9, seed=1),
    "anchor": lambda est, s, prior: est.estimate_from_prior(s["points"], s["T_world_cam"], prior, seed=1,
                                                            hypotheses=2, steps=3),
}


@pytest.mark.parametrize("mode", sorted(REFINEMENTS))
def test_a_refinement_of_a_symmetric_object_does_not_depend_on_which_member_the_prior_is(mode):
    # The prior enters as the canonical member of its symmetry family (what training anchors are)
    # and the refinement comes back in the prior's member: a prior spun about a bottle's axis gives
    # the same refinement, spun the same way.
    from assets import CHECKPOINT_DIR
    from perception.synthetic import make_samples

    est = Flow6DEstimator.from_checkpoint(CHECKPOINT_DIR / "bottle.pt")
    s = make_samples(1, seed=4, category="bottle", num_points=1024)[0]
    prior = np.asarray(s["T_cam_part"][0], dtype=np.float64)
    spun = prior.copy()
    spun[:3, :3] = prior[:3, :3] @ axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), np.radians(70.0))
    a, b = (REFINEMENTS[mode](est, s, p) for p in (prior, spun))
    np.testing.assert_allclose(b.R[0, 0], a.R[0, 0] @ prior[:3, :3].T @ spun[:3, :3], atol=1e-5)
    np.testing.assert_allclose(b.t, a.t, atol=1e-6)
    # In the prior's member: the refinement is a small correction of it, not a jump to another member.
    assert np.degrees(np.arccos(np.clip((np.trace(spun[:3, :3].T @ b.R[0, 0]) - 1) / 2, -1, 1))) < 10


def test_refine_refuses_a_regression_checkpoint(samples, tmp_path):
    from perception.train import train
    from tests.perception.conftest import tiny_train

    out = tmp_path / "reg.pt"
    train(tiny_train(out, model="regression", max_steps=1), samples=samples)
    est = Flow6DEstimator(ckpt_io.load(out).model)
    with pytest.raises(ValueError, match="needs a Flow6D checkpoint"):
        est.refine(samples[0]["points"], samples[0]["T_world_cam"], np.eye(4), start_step=9)
    with pytest.raises(ValueError, match="needs a Flow6D checkpoint"):
        est.estimate_from_prior(samples[0]["points"], samples[0]["T_world_cam"], np.eye(4))


def test_estimate_from_prior_anchors_the_continuous_stage_at_the_priors_bins(trained_ckpt, samples):
    from perception.evaluate import true_bins

    est = Flow6DEstimator.from_checkpoint(trained_ckpt)
    s = samples[0]
    prior = np.asarray(s["T_cam_part"][0], dtype=np.float64)
    a = est.estimate_from_prior(s["points"], s["T_world_cam"], prior, seed=3, hypotheses=2, steps=3)
    b = est.estimate_from_prior(s["points"], s["T_world_cam"], prior, seed=3, hypotheses=2, steps=3)
    np.testing.assert_array_equal(a.R, b.R)
    np.testing.assert_array_equal(a.t, b.t)
    assert a.R.shape == (1, 1, 3, 3) and a.hypotheses == 2
    assert a.timings_ms["encoder"] == 0.0  # no discrete stage, so no encoder pass for it
    d = a.diagnostics
    prior_bins = true_bins(est.bins, d.frame, d.R_work_cam, d.centroid, prior[None], np.array([est.symmetry]))
    np.testing.assert_array_equal(d.anchor_bins, prior_bins)
    # In the angles only: the DFM still runs and gives the translation's bins.
    r = est.estimate_from_prior(s["points"], s["T_world_cam"], prior, seed=3, hypotheses=1, dims="rotation", dfm_steps=2)
    assert r.timings_ms["encoder"] > 0.0
    d = r.diagnostics
    prior_bins = true_bins(est.bins, d.frame, d.R_work_cam, d.centroid, prior[None], np.array([est.symmetry]))
    np.testing.assert_array_equal(d.anchor_bins[:, :3], prior_bins[:, :3])
    # A prior elsewhere anchors elsewhere: the result follows the prior, not a DFM draw.
    far = prior.copy()
    far[:3, :3] = axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), np.radians(90.0)) @ prior[:3, :3]
    f = est.estimate_from_prior(s["points"], s["T_world_cam"], far, seed=3, hypotheses=1, steps=3)
    assert not np.array_equal(f.diagnostics.anchor_bins, a.diagnostics.anchor_bins)
    with pytest.raises(ValueError, match="dims must be one of"):
        est.estimate_from_prior(s["points"], s["T_world_cam"], prior, dims="yaw")
    with pytest.raises(ValueError, match="T_cam_prior must be finite"):
        est.estimate_from_prior(s["points"], s["T_world_cam"], np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match="hypotheses must be >= 1"):
        est.estimate_from_prior(s["points"], s["T_world_cam"], prior, hypotheses=0)


class ScriptedEstimator:
    """Stands in for a Flow6DEstimator: `refine` moves each prior by a scripted offset (metres,
    along camera x); `estimate` returns the identity rotation at a fixed point. Records its calls."""

    symmetry = 1

    def __init__(self, refine_offsets):
        self.refine_offsets = list(refine_offsets)
        self.calls: list[tuple[str, int]] = []
        self._real = None

    def _estimate(self, R, t):
        from perception.estimator import EstimateDiagnostics, PoseEstimate

        B = len(R)
        return PoseEstimate(R=R[:, None], t=t[:, None], extents=np.full((B, 1, 3), getattr(self, "extents", 1.0)),
                            joint_type=(), joint_axis=np.zeros((B, 0, 3)),
                            joint_origin=np.zeros((B, 0, 3)), joint_state=np.zeros((B, 0)), timings_ms={"total": 1.0},
                            diagnostics=EstimateDiagnostics(frame="gravity", centroid=np.zeros((B, 3)),
                                                            R_work_cam=np.broadcast_to(np.eye(3), (B, 3, 3)).copy()))

    def refine(self, points, T_world_cam, T_cam_prior, start_step, seed=None, steps=None):
        if start_step is not None:  # called as itself, not for `estimate_from_prior`
            self.calls.append(("refine", len(points)))
        offsets = np.array([self.refine_offsets.pop(0) for _ in points])
        t = T_cam_prior[:, :3, 3] + offsets[:, None] * np.array([1.0, 0.0, 0.0])
        return self._estimate(T_cam_prior[:, :3, :3].copy(), t)

    tracking_prior_dims = "rotation"  # the checkpoint's

    def estimate_from_prior(self, points, T_world_cam, T_cam_prior, seed=None, hypotheses=None, dims="pose",
                            dfm_steps=None, steps=None, return_trace=False):
        self.calls.append(("from_prior", len(points)))
        self.dims = dims
        self.tracked_hypotheses = hypotheses
        return self.refine(points, T_world_cam, T_cam_prior, None, seed, steps)

    def estimate(self, points, T_world_cam=None, seed=None, hypotheses=None, return_trace=False):
        self.calls.append(("estimate", len(points)))
        self.hypotheses = hypotheses
        return self._estimate(np.broadcast_to(np.eye(3), (len(points), 3, 3)).copy(),
                              np.tile([0.0, 0.0, 0.7], (len(points), 1)))


def _clouds(n):
    return [np.random.default_rng(i).normal(size=(64, 3)) * 0.05 + [0, 0, 0.7] for i in range(n)]


def test_track_keeps_small_corrections_and_cold_starts_the_rest_in_input_order():
    est = ScriptedEstimator(refine_offsets=[0.005, 0.08])  # the second prior is 8 cm off: refused
    Tw = np.eye(4)
    priors = np.stack([make_transform(axis_angle_to_matrix([0, 0, 1.0], 0.3), [0.1, 0.0, 0.6]),
                       make_transform(np.eye(3), [-0.1, 0.0, 0.6]),
                       np.full((4, 4), np.nan)])  # no prior: cold
    out = track(est, _clouds(3), Tw, priors, TrackingConfig(max_translation_m=0.02, prior_weight=0.0),  # type: ignore[arg-type]
                hypotheses=2)
    assert out.tracked.tolist() == [True, False, False]
    assert est.calls == [("from_prior", 2), ("estimate", 2)]
    assert est.hypotheses == 2 and est.tracked_hypotheses == 1  # the cold starts' pooling, the tracked views' own
    np.testing.assert_allclose(out.correction_m[:2], [0.005, 0.08])
    assert np.isnan(out.correction_m[2])
    np.testing.assert_allclose(out.estimate.t[0, 0], [0.105, 0.0, 0.6])  # refined prior kept
    np.testing.assert_allclose(out.estimate.t[1, 0], [0.0, 0.0, 0.7])  # cold
    np.testing.assert_allclose(out.estimate.t[2, 0], [0.0, 0.0, 0.7])
    np.testing.assert_allclose(out.estimate.R[0, 0], priors[0, :3, :3])


def test_the_anchor_mode_takes_the_prior_dims_of_the_checkpoint_unless_the_config_names_them():
    from perception.config import PRIOR_DIM_NAMES
    from perception.estimator import PRIOR_DIMS

    assert set(PRIOR_DIMS) == set(PRIOR_DIM_NAMES)  # one list of names, one mask per name
    prior = make_transform(np.eye(3), [0.0, 0.0, 0.6])[None]
    for checkpoint_dims, config_dims, used in [("rotation", None, "rotation"), ("pose", None, "pose"),
                                               ("pose", "rotation", "rotation"), ("rotation", "pose", "pose")]:
        est = ScriptedEstimator(refine_offsets=[0.0])
        est.tracking_prior_dims = checkpoint_dims
        track(est, _clouds(1), np.eye(4), prior, TrackingConfig(prior_dims=config_dims))  # type: ignore[arg-type]
        assert est.dims == used, (checkpoint_dims, config_dims)


def test_the_late_mode_refines_from_the_prior_as_the_flows_state():
    est = ScriptedEstimator(refine_offsets=[0.003])
    out = track(est, _clouds(1), np.eye(4), make_transform(np.eye(3), [0.0, 0.0, 0.6])[None],  # type: ignore[arg-type]
                TrackingConfig(mode="late", prior_weight=0.0))
    assert out.tracked.tolist() == [True] and est.calls == [("refine", 1)]
    np.testing.assert_allclose(out.estimate.t[0, 0], [0.003, 0.0, 0.6])


def test_a_prior_whose_box_misses_the_cloud_is_refused_however_small_the_correction():
    est = ScriptedEstimator(refine_offsets=[0.0, 0.0])
    est.extents = 0.1  # 10 cm boxes
    cloud = np.random.default_rng(0).uniform(-0.04, 0.04, (200, 3)) + [0.0, 0.0, 0.7]
    priors = np.stack([make_transform(np.eye(3), [0.0, 0.0, 0.7]),     # on the cloud
                       make_transform(np.eye(3), [0.09, 0.0, 0.7])])   # 9 cm off: the object moved
    out = track(est, [cloud, cloud], np.eye(4), priors)  # type: ignore[arg-type]
    assert out.tracked.tolist() == [True, False]
    assert out.inside[0] == 1.0 and out.inside[1] < 0.2
    np.testing.assert_allclose(out.correction_m, [0.0, 0.0])


def test_the_box_scale_grows_each_part_box_with_its_size():
    # A box estimated too small for its cloud (a cabinet's depth 3 to 6 cm short): scaled by 1.3
    # its 10 cm box reaches the cloud's 12 cm, where the 1 cm margin alone does not.
    est = ScriptedEstimator(refine_offsets=[0.0, 0.0])
    est.extents = 0.1
    cloud = np.random.default_rng(1).uniform(-0.065, 0.065, (400, 3)) + [0.0, 0.0, 0.7]
    prior = make_transform(np.eye(3), [0.0, 0.0, 0.7])[None]
    default = track(est, [cloud], np.eye(4), prior)  # type: ignore[arg-type]
    scaled = track(est, [cloud], np.eye(4), prior, TrackingConfig(box_scale=1.3))  # type: ignore[arg-type]
    assert default.inside[0] < 0.8 and not default.tracked[0]
    assert scaled.inside[0] > 0.95 and scaled.tracked[0]


def test_object_tracker_cold_starts_then_tracks_in_the_world_frame():
    est = ScriptedEstimator(refine_offsets=[0.0, 0.0])
    tracker = ObjectTracker(est)  # type: ignore[arg-type]
    T_world_cam = make_transform(np.eye(3), [0.0, 0.0, 0.1])
    first = tracker.update(_clouds(1)[0], T_world_cam)
    assert not first.tracked[0] and est.calls == [("estimate", 1)]
    np.testing.assert_allclose(tracker.T_world_obj[:3, 3], [0.0, 0.0, 0.8])
    moved = make_transform(np.eye(3), [0.05, 0.0, 0.1])  # the camera moved 5 cm: the prior follows in its frame
    second = tracker.update(_clouds(1)[0] - [0.05, 0.0, 0.0], moved)  # and so does the static object's cloud
    assert second.tracked[0] and est.calls[-1] == ("from_prior", 1)
    np.testing.assert_allclose(second.estimate.t[0, 0], [-0.05, 0.0, 0.7])
    np.testing.assert_allclose(tracker.T_world_obj[:3, 3], [0.0, 0.0, 0.8])
    tracker.reset()
    tracker.update(_clouds(1)[0], moved)
    assert est.calls[-1] == ("estimate", 1)


def test_object_tracker_cold_starts_when_the_cloud_moved_without_the_camera():
    est = ScriptedEstimator(refine_offsets=[0.0])
    tracker = ObjectTracker(est)  # type: ignore[arg-type]
    cloud = _clouds(1)[0]
    tracker.update(cloud, np.eye(4))
    tracker.update(cloud + [0.004, 0.0, 0.0], np.eye(4))  # 4 mm: tracked
    assert est.calls[-1] == ("from_prior", 1)
    pushed = tracker.update(cloud + [0.05, 0.0, 0.0], np.eye(4))  # the object was pushed 5 cm
    assert not pushed.tracked[0] and est.calls[-1] == ("estimate", 1)


def test_the_kept_pose_is_the_weighted_mean_of_prior_and_refinement_with_parts_moved_rigidly():
    from perception.tracking import _pull_towards

    est = ScriptedEstimator([])
    refined = est._estimate(np.eye(3)[None].copy(), np.array([[0.0, 0.0, 0.7]]))
    # Give it a child part 10 cm along x and a joint there, and the root a turn of 0.2 rad about z.
    R_root = axis_angle_to_matrix([0, 0, 1.0], 0.2)
    refined.R = np.stack([R_root, R_root])[None]
    refined.t = np.array([[[0.0, 0.0, 0.7], [0.1, 0.0, 0.7]]])
    refined.joint_axis, refined.joint_origin = np.array([[[0.0, 1.0, 0.0]]]), np.array([[[0.1, 0.0, 0.7]]])
    T_before = refined.T_cam_part[0].copy()
    prior = make_transform(np.eye(3), [0.02, 0.0, 0.7])[None]
    _pull_towards(refined, prior, 0.5)
    np.testing.assert_allclose(refined.t[0, 0], [0.01, 0.0, 0.7], atol=1e-12)
    np.testing.assert_allclose(refined.R[0, 0], axis_angle_to_matrix([0, 0, 1.0], 0.1), atol=1e-12)  # halfway
    # The child keeps its pose relative to the root, and the joint moves with them.
    T_after = refined.T_cam_part[0]
    np.testing.assert_allclose(np.linalg.inv(T_after[0]) @ T_after[1], np.linalg.inv(T_before[0]) @ T_before[1], atol=1e-12)
    C = T_after[0] @ np.linalg.inv(T_before[0])
    np.testing.assert_allclose(refined.joint_origin[0, 0], (C @ [0.1, 0.0, 0.7, 1.0])[:3], atol=1e-12)
    np.testing.assert_allclose(refined.joint_axis[0, 0], C[:3, :3] @ [0.0, 1.0, 0.0], atol=1e-12)


def test_tracking_config_is_checked():
    with pytest.raises(ValueError, match="start_step"):
        TrackingConfig(start_step=-1, mode="late")
    with pytest.raises(ValueError, match="start_step must be in 0..flow_steps - 1. Got 3 of 3"):
        TrackingConfig(start_step=3, flow_steps=3, mode="late")
    TrackingConfig(start_step=3, flow_steps=3, mode="anchor")  # the late mode's grid: not the anchor mode's
    with pytest.raises(ValueError, match="mode must be"):
        TrackingConfig(mode="warm")
    with pytest.raises(ValueError, match="prior_dims must be None or one of"):
        TrackingConfig(prior_dims="yaw")
    with pytest.raises(ValueError, match="step counts must be >= 1"):
        TrackingConfig(dfm_steps=0)
    with pytest.raises(ValueError, match="min_inside"):
        TrackingConfig(min_inside=1.5)
    with pytest.raises(ValueError, match="box_scale > 0"):
        TrackingConfig(box_scale=0.0)
    with pytest.raises(ValueError, match="prior_weight"):
        TrackingConfig(prior_weight=1.0)
    with pytest.raises(ValueError, match="refusal bounds"):
        TrackingConfig(max_rotation_deg=0.0)


def test_the_agreement_tests_look_at_a_strided_sample_of_a_large_cloud():
    from perception.tracking import every_nth

    p = np.arange(30.0).reshape(10, 3)
    assert len(every_nth(p, 10)) == 10 and len(every_nth(p, 50)) == 10
    np.testing.assert_array_equal(every_nth(p, 4), p[::2])  # every 2nd row: 5 rows, about the limit
    big = np.random.default_rng(0).normal(size=(100_000, 3))
    sample = every_nth(big, 4096)
    assert 4096 <= len(sample) <= 2 * 4096
    np.testing.assert_allclose(np.median(sample, axis=0), np.median(big, axis=0), atol=0.05)
    with pytest.raises(ValueError, match="test_points must be >= 1"):
        TrackingConfig(test_points=0)
