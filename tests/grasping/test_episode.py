"""Closed-loop episodes with the oracle: a pick and an opening succeed, checks reject failures, determinism."""
from __future__ import annotations

import numpy as np
import pytest

from grasping.episode import EpisodeObserver, run_episode
from grasping.estimators import EstimatorError, HiddenObjectError, OracleEstimator, make_estimator, to_world
from grasping.observation import observe
from grasping.scene import build_scene
from grasping.types import Reason


class Recorder(EpisodeObserver):
    """Counts the hook calls, as the rerun recorder will receive them."""

    def __init__(self):
        self.calls: dict[str, int] = {}

    def _count(self, name):
        self.calls[name] = self.calls.get(name, 0) + 1

    def on_observation(self, observation):
        self._count("observation")

    def on_estimate(self, estimate, world_estimate):
        self._count("estimate")

    def on_plan(self, plan):
        self._count("plan")

    def on_phase(self, name, result):
        self._count("phase")

    def on_outcome(self, result):
        self._count("outcome")


def _comparable(result):
    d = result.to_dict()
    d.pop("timings")
    return d


def test_oracle_picks_a_can_and_reports_every_stage():
    observer = Recorder()
    result = run_episode("can", 0, "oracle", observer=observer)
    assert result.success, result.detail
    assert result.reason is Reason.SUCCESS
    assert result.info["hold_min_height"] >= 0.10
    # Re-observed after the pre-grasp and the lift, not just once.
    assert observer.calls["observation"] >= 3 and observer.calls["estimate"] == observer.calls["observation"]
    assert observer.calls["plan"] >= 1 and observer.calls["outcome"] == 1 and observer.calls["phase"] >= 6
    assert {"observe", "estimate", "plan", "total"} <= set(result.timings)


def test_oracle_opens_a_drawer_by_ten_centimetres():
    result = run_episode("drawer", 0, "oracle")
    assert result.success, result.detail
    assert result.info["joint_final"] - result.info["joint_initial"] >= 0.10
    assert result.info["tilt_deg"] < 5.0


def test_same_seed_same_episode():
    a, b = run_episode("box", 3, "oracle"), run_episode("box", 3, "oracle")
    assert _comparable(a) == _comparable(b)


class DropAfterLift(EpisodeObserver):
    """Opens the fingers once the lift is done: the object falls and the pick must fail."""

    def __init__(self):
        self.scene = None

    def on_start(self, scene):
        self.scene = scene

    def on_phase(self, name, result):
        if name == "lift":
            self.scene.robot.open_gripper()


def test_success_check_rejects_a_dropped_object():
    result = run_episode("can", 0, "oracle", observer=DropAfterLift())
    assert not result.success
    assert result.reason is Reason.SLIP


def test_bad_input_ends_with_a_reason_not_an_exception(tmp_path):
    r = run_episode("teapot", 0, "oracle")
    assert r.reason is Reason.BAD_INPUT and "unknown category" in r.detail
    r = run_episode("mug", 0, "flow6d", checkpoint_dir=str(tmp_path))
    assert r.reason is Reason.BAD_INPUT and f"no checkpoint at {tmp_path / 'mug.pt'}" in r.detail
    r = run_episode("mug", 0, "nonsense")
    assert r.reason is Reason.BAD_INPUT and "unknown estimator" in r.detail


class Broken:
    name = "broken"

    def estimate(self, observation):
        raise EstimatorError("no points")


def test_estimator_failure_is_a_reason():
    r = run_episode("can", 1, Broken())
    assert r.reason is Reason.ESTIMATOR_ERROR and "no points" in r.detail


class HiddenAfterFirst:
    """The oracle's first estimate, then the object is hidden from every later view."""

    name = "hidden"

    def __init__(self):
        self.oracle, self.calls = OracleEstimator(), 0

    def estimate(self, observation):
        self.calls += 1
        if self.calls > 1:
            raise HiddenObjectError("only 0 object points visible (need 64)")
        return self.oracle.estimate(observation)


def test_hidden_object_keeps_the_latest_estimate():
    """A later view with the object hidden goes on with the last estimate; a first one cannot."""
    est = HiddenAfterFirst()
    r = run_episode("can", 1, est)
    assert r.success, r.detail
    assert est.calls > 1 and r.info["hidden_observations"] == est.calls - 1
    est.calls = 1  # hidden from the start
    r = run_episode("can", 1, est)
    assert r.reason is Reason.ESTIMATOR_ERROR and "0 object points" in r.detail


def test_unreachable_object_is_no_grasp():
    from grasping import scene as scene_mod

    far = scene_mod.SceneConfig(pick_x_range=(0.62, 0.65))  # 1.1 m from the robot base
    from grasping.episode import EpisodeConfig

    r = run_episode("can", 0, "oracle", config=EpisodeConfig(scene=far))
    assert not r.success and r.reason in (Reason.NO_GRASP, Reason.IK_FAILURE), r.detail


def test_oracle_estimate_round_trips_ground_truth():
    with build_scene("drawer", 2) as scene:
        obs = observe(scene, np.random.default_rng(0))
        # The object's pixels only: the arm is in view of none of them.
        assert obs.num_points > 1000 and np.all(obs.part_labels >= 0)
        est = OracleEstimator().estimate(obs)
        west = to_world(est, obs.T_world_cam)
        np.testing.assert_allclose(west.T_world_part, scene.world.part_poses(), atol=1e-9)
        axes, origins, states = scene.world.joint_params()
        np.testing.assert_allclose(west.joint_axis, axes, atol=1e-9)
        np.testing.assert_allclose(west.joint_origin, origins, atol=1e-9)
        np.testing.assert_allclose(west.joint_state, states)
        assert scene.target_joint is not None
        assert est.diagnostics is None  # no working frame or bins made up for a ground-truth answer


def test_make_estimator_names_the_missing_checkpoint(tmp_path):
    with pytest.raises(ValueError, match="no checkpoint at .*laptop-regression.pt"):
        make_estimator("regression", "laptop", tmp_path)


def test_episode_sampler_steps_reach_flow6d_checkpoints_only():
    from grasping.episode import EpisodeConfig

    assert make_estimator("flow6d", "mug", sampler_steps=(3, 2)).model.sampler_steps == (3, 2)
    assert make_estimator("flow6d", "mug").model.sampler_steps == (10, 10)
    assert make_estimator("regression", "mug", sampler_steps=(3, 2)).model.sampler_steps is None
    with pytest.raises(ValueError, match="sampler_steps must be"):
        EpisodeConfig(sampler_steps=(0, 2))


def test_tracking_estimator_tracks_a_still_object_and_forgets_it_on_reset():
    est = make_estimator("flow6d", "mug", tracking=True)
    with build_scene("mug", 0) as scene:
        rng = np.random.default_rng(0)
        first = est.estimate(observe(scene, rng))
        assert est.tracked_views == 0 and first.hypotheses == 3  # a cold start, the checkpoint's pooling
        views = [observe(scene, rng) for _ in range(2)]  # fresh depth noise, nothing moved
        tracked = [est.estimate(v) for v in views]
        assert est.tracked_views == 2 and all(t.hypotheses == 1 for t in tracked)  # tracked: one resampling
        a, b = (to_world(t, v.T_world_cam) for t, v in zip(tracked, views))
        assert np.linalg.norm(a.T_world_part[0, :3, 3] - b.T_world_part[0, :3, 3]) < 0.01
        est.reset()
        est.estimate(views[0])
        assert est.tracked_views == 0  # no prior after a reset: a cold start


def test_tracking_is_the_default_for_flow6d_only_and_part_of_a_benchmarks_identity():
    import argparse

    from flow6d_cli import tracking_option
    from grasping.benchmark import run_identity
    from grasping.episode import EpisodeConfig
    from grasping.estimators import CheckpointEstimator, TrackingEstimator

    assert EpisodeConfig().tracking and EpisodeConfig().estimator_options()["tracking"] is True
    assert isinstance(make_estimator("flow6d", "mug", tracking=True), TrackingEstimator)
    # The baseline has no prior to track from: it estimates every view from scratch.
    baseline = make_estimator("regression", "mug", tracking=True)
    assert isinstance(baseline, CheckpointEstimator) and not isinstance(baseline, TrackingEstimator)
    ids = [run_identity(["mug"], 5, 0, "flow6d", False, EpisodeConfig(tracking=t), None) for t in (False, True)]
    assert ids[0]["episode_config"] != ids[1]["episode_config"]  # a resumed log never mixes the two
    # No config is the defaults, digested as such: not a log written from scratch.
    assert run_identity(["mug"], 5, 0, "flow6d", False, None, None) == ids[1]
    # The command line: neither flag keeps the default; asked of another estimator, a one-line error.
    assert tracking_option(argparse.Namespace(tracking=None, estimator="oracle")) == {}
    assert tracking_option(argparse.Namespace(tracking=False, estimator="flow6d")) == {"tracking": False}
    with pytest.raises(ValueError, match="--tracking needs --estimator flow6d, not 'oracle'"):
        tracking_option(argparse.Namespace(tracking=True, estimator="oracle"))


@pytest.mark.slow
def test_a_tracking_estimator_reused_across_episodes_starts_each_from_scratch():
    """The benchmark keeps one estimator per category: each episode must reset its tracker, or the
    second run of a seed would start from the first run's last estimate."""
    from grasping.episode import EpisodeConfig

    est = make_estimator("flow6d", "mug", tracking=True)
    runs = [run_episode("mug", 0, est, config=EpisodeConfig(tracking=True)) for _ in range(2)]
    assert runs[0].success, runs[0].detail
    assert 0 < runs[0].info["tracked_views"] < runs[0].info["observations"]
    assert _comparable(runs[0]) == _comparable(runs[1])


@pytest.mark.slow
@pytest.mark.parametrize("category", ["bottle", "bowl", "mug", "scissors", "eyeglasses", "dishwasher"])
def test_oracle_succeeds_on_more_categories(category):
    result = run_episode(category, 0, "oracle")
    assert result.success, result.detail


class PlanLabels(EpisodeObserver):
    def __init__(self):
        self.labels: list[str] = []

    def on_plan(self, plan):
        self.labels.append(plan.candidate.label)


@pytest.mark.slow
def test_a_low_knob_out_of_level_reach_is_opened_by_a_fallback_grasp():
    """Seed 2096445464: the drawer's knob sits where the level grasp is out of the arm's reach and
    the pitched ones hit its front; a fallback turn reaches it."""
    observer = PlanLabels()
    result = run_episode("drawer", 2096445464, "oracle", observer=observer)
    assert result.success, result.detail
    assert observer.labels and all("-alt" in label for label in observer.labels)


@pytest.mark.slow
def test_disturbed_pick_recovers():
    result = run_episode("box", 1, "oracle", disturb=True)
    assert result.success, result.detail
    assert result.info["plans"] >= 2  # it noticed the move and planned again


@pytest.mark.slow
def test_a_pushed_lid_lift_plans_again():
    """Seed 110381971: the laptop slides 3.5 cm while the arm waits at the pre-grasp. Under the
    open tasks' 5 cm the lift stood, went in where the lid had been and the opening ran out of
    reach with the lid 8 deg shut; a push re-plans past the picks' distance and opens it."""
    result = run_episode("laptop", 110381971, "oracle", disturb=True)
    assert result.success, result.detail
    assert result.info["plans"] >= 2
    assert result.info["disturb_shift"] > 0.025


def test_medoid_rejects_one_outlier_view():
    """Of three estimates, a quarter-turn or a 30 cm outlier is never the one planned from."""
    from grasping.episode import medoid_index
    from sim.geometry import axis_angle_to_matrix, make_transform

    a = make_transform(np.eye(3), np.array([0.30, 0.00, 0.10]))
    b = make_transform(axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), 0.02), np.array([0.31, 0.00, 0.10]))
    flip = make_transform(axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), np.pi / 2), np.array([0.30, 0.01, 0.10]))
    far = make_transform(np.eye(3), np.array([0.60, 0.00, 0.10]))
    for outlier in (flip, far):
        for order in ([0, 1, 2], [2, 0, 1], [1, 2, 0]):
            poses = np.stack([a, b, outlier])[order]
            assert order[medoid_index(poses, 0.05)] != 2
    assert medoid_index(a[None], 0.05) == 0


def test_an_observer_group_passes_every_hook_to_each_member_that_has_it():
    from grasping.episode import ObserverGroup, _call

    seen = []

    class Phases:
        def on_phase(self, name, result):
            seen.append(("phases", name))

    class Recorder:
        wants_trace = True

        def on_phase(self, name, result):
            seen.append(("recorder", name))

        def on_outcome(self, result):
            seen.append(("recorder", "outcome"))

    group = ObserverGroup(Phases(), None, Recorder())
    _call(group, "on_phase", "lift", None)
    _call(group, "on_outcome", None)
    _call(group, "on_step", None)  # no member has it: nothing happens
    assert seen == [("phases", "lift"), ("recorder", "lift"), ("recorder", "outcome")]
    assert group.wants_trace and not ObserverGroup(Phases()).wants_trace
    assert getattr(group, "on_step", None) is None and getattr(group, "close", None) is None


def _hand(approach: np.ndarray) -> np.ndarray:
    """A TCP pose whose approach (z) axis is `approach` (3,)."""
    z = approach / np.linalg.norm(approach)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    return T


def test_back_off_from_a_door_opened_downwards_stops_before_the_hand_sinks():
    from grasping.episode import EpisodeConfig, back_off_distance

    cfg = EpisodeConfig()
    # The approach axis of a handle on a door opened 38 deg: into the door, rising; backing out sinks.
    into_door = np.array([np.cos(np.radians(38.0)), 0.0, np.sin(np.radians(38.0))])
    d = back_off_distance(_hand(into_door), True, cfg)
    assert d == pytest.approx(max(cfg.back_off_min, cfg.back_off_descent / np.sin(np.radians(38.0))))
    assert cfg.back_off_min <= d < cfg.back_off_distance
    # Nearly level: backing out descends little, so it goes the full distance.
    assert back_off_distance(_hand(np.array([1.0, 0.0, 0.05])), True, cfg) == pytest.approx(cfg.back_off_distance)
    # Backing out upwards (a top-down grasp), or no lift after it: the full distance.
    assert back_off_distance(_hand(np.array([0.0, 0.0, -1.0])), True, cfg) == cfg.back_off_distance
    assert back_off_distance(_hand(into_door), False, cfg) == cfg.back_off_distance
    with pytest.raises(ValueError, match="back_off_min"):
        EpisodeConfig(back_off_min=0.1, back_off_distance=0.08)


def test_withdrawn_moves_the_hand_level_towards_the_base_and_keeps_its_orientation():
    from grasping.gripper import withdrawn

    T = _hand(np.array([1.0, 0.0, 0.5]))
    T[:3, 3] = [0.3, 0.4, 0.25]
    base = np.eye(4)
    out = withdrawn(T, base, 0.08)
    np.testing.assert_allclose(out[:3, :3], T[:3, :3])
    assert out[2, 3] == T[2, 3]
    np.testing.assert_allclose(out[:2, 3], T[:2, 3] - 0.08 * np.array([0.6, 0.8]), atol=1e-12)
    # Never past the base.
    np.testing.assert_allclose(withdrawn(T, base, 5.0)[:2, 3], [0.0, 0.0], atol=1e-12)
