"""Episode recordings: a short oracle episode through `flow6d episode --record`, read back with rerun's reader."""
from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from recording import colors, episode_observer, paths, read_component, read_recording
from recording.episodes import DEFAULT_POSE_EVERY, EpisodeRecorder, part_image
from recording.urdf_meshes import load_link_meshes
from sim.camera import backproject
from tests.recording.test_recorder import _count_calls

# The fastest successful oracle pick (tests/grasping/test_episode.py runs it for determinism).
CATEGORY, SEED = "box", 3
HOOKS = ("on_start", "on_observation", "on_estimate", "on_plan", "on_plan_failure", "on_phase", "on_outcome")
DT_NS = 1e9 / 240.0  # sim.world's physics step


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    """One episode through the CLI, with every hook call counted on the way."""
    from flow6d_cli.main import main

    calls: Counter = Counter()
    rrd = tmp_path_factory.mktemp("episode") / "box.rrd"
    with pytest.MonkeyPatch.context() as mp:
        for hook in HOOKS:
            original = getattr(EpisodeRecorder, hook)

            def counted(self, *args, _hook=hook, _original=original):
                calls[_hook] += 1
                return _original(self, *args)

            mp.setattr(EpisodeRecorder, hook, counted)
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            code = main(["episode", "--category", CATEGORY, "--seed", str(SEED), "--record", str(rrd)])
    assert code == 0, out.getvalue()
    assert f"recording: {rrd}" in out.getvalue()
    # The phases print as they run, one line per phase the recorder saw.
    printed = [line for line in out.getvalue().splitlines() if line.startswith("  ") and line.split()[0] in
               ("open", "pregrasp", "approach", "close", "lift", "hold", "transfer", "release", "retreat")]
    assert len(printed) == calls["on_phase"] >= 4, out.getvalue()
    return rrd, read_recording(rrd), calls


def test_every_stage_is_in_the_recording(episode):
    _, s, calls = episode
    per_observation = [paths.CAMERA_DEPTH, paths.CAMERA_SEGMENTATION, paths.POINTS, paths.GT_BOXES]
    for entity in per_observation:
        assert entity in s, f"{entity} missing from {sorted(s.entities)}"
        assert s[entity].num_rows == calls["on_observation"], entity
    assert calls["on_observation"] >= 3  # re-observed after the pre-grasp and after the lift
    assert s[paths.EST_BOXES].num_rows == calls["on_estimate"] == calls["on_observation"]
    for entity in (paths.GRASP_CANDIDATES, paths.PLAN_PATH, paths.EPISODE_PLAN):
        assert s[entity].num_rows == calls["on_plan"] >= 1, entity
    assert s[paths.GRASP_CHOSEN].num_rows == 2 * calls["on_plan"]  # the gripper outline and its frame
    assert s[paths.EPISODE_PHASE].num_rows == calls["on_phase"] >= 6  # open ... lift, hold
    assert s[paths.EPISODE_OUTCOME].num_rows == calls["on_outcome"] == 1
    assert calls["on_plan_failure"] == 0 and paths.GRASP_REJECTED not in s  # a successful pick
    assert s[paths.CAMERA].num_rows == 1 and s[paths.WORLD].num_rows == 1
    # A rigid object has no joints to draw.
    assert paths.GT_JOINTS not in s and paths.EST_JOINTS not in s and paths.EPISODE_JOINT_STATE not in s
    # Every row of the episode sits on the control-step timeline, none on the dataset's.
    for entity, summary in s.entities.items():
        if summary.rows:
            assert paths.CONTROL_STEP in summary.timelines and paths.SIM_TIME in summary.timelines, entity
            assert paths.SAMPLE not in summary.timelines, entity


def test_robot_links_move_every_few_steps(episode):
    _, s, _ = episode
    links = list(load_link_meshes(_panda_urdf()))
    assert len(links) == 11  # link0..link7, hand, two fingers
    steps = s[paths.robot_link(links[0])].times(paths.CONTROL_STEP)
    last = steps[-1]
    assert last > 1000  # an 8 s pick is about 2000 control steps at 240 Hz
    # Every pose_every-th step, plus the end of each phase; each step at most once.
    assert set(range(0, last + 1, DEFAULT_POSE_EVERY)) <= set(steps)
    assert steps == sorted(set(steps)) and len(steps) < last / DEFAULT_POSE_EVERY + 20
    for link in links:
        entity = s[paths.robot_link(link)]
        assert entity.times(paths.CONTROL_STEP) == steps, link
        assert entity.instances("Transform3D:translation") == [1] * len(steps)
        assert len(entity.static_rows) == 1 and "Mesh3D:vertex_positions" in entity.components, link
    sim_ns = s[paths.robot_link(links[0])].times(paths.SIM_TIME)
    np.testing.assert_allclose(sim_ns, np.array(steps) * DT_NS, atol=1e3)
    # The object moves with the same clock, its mesh logged once.
    part = s[paths.object_part(0)]
    assert part.times(paths.CONTROL_STEP) == steps and len(part.static_rows) == 1
    assert s[paths.EPISODE_GRIPPER_WIDTH].times(paths.CONTROL_STEP) == steps


def test_logged_values(episode):
    rrd, s, _ = episode
    table = s[paths.TABLE]
    assert table.num_rows == 0 and table.static_rows[0].instances["Boxes3D:half_sizes"] == 1
    # The picked object ends high above the table, the hand closed on it.
    heights = np.concatenate(read_component(rrd, paths.EPISODE_OBJECT_HEIGHT, "Scalars:scalars"))
    assert heights[0] < 1.0 and heights.max() > 10.0
    assert read_component(rrd, paths.EPISODE_SUCCESS, "Scalars:scalars")[0][0] == 1.0
    outcome = read_component(rrd, paths.EPISODE_OUTCOME, "TextLog:text")[0][0]
    assert outcome.startswith("success: held")
    phases = [t[0].split(":")[0] for t in read_component(rrd, paths.EPISODE_PHASE, "TextLog:text")]
    assert phases[0] == "open" and phases[-2:] == ["lift", "hold"]
    # Ground truth green, estimate orange; the oracle's estimate is the ground truth.
    gt = read_component(rrd, paths.GT_BOXES, "Boxes3D:centers")
    est = read_component(rrd, paths.EST_BOXES, "Boxes3D:centers")
    np.testing.assert_allclose(np.concatenate(gt), np.concatenate(est), atol=1e-5)
    # Every estimate is scored against the simulator's truth: the oracle's errors are zero.
    for entity in (paths.ESTIMATOR_ERROR_ROT, paths.ESTIMATOR_ERROR_TRANS):
        errors = np.concatenate(read_component(rrd, entity, "Scalars:scalars"))
        assert len(errors) == len(est) and np.abs(errors).max() < 1e-3, entity
    assert s[paths.EST_BOXES].times(paths.ESTIMATE) == list(range(len(est)))
    for entity, rgb in ((paths.GT_BOXES, colors.GT), (paths.EST_BOXES, colors.EST)):
        packed = int(np.asarray(read_component(rrd, entity, "Boxes3D:colors")[0]).reshape(-1)[0])
        assert packed >> 8 == (rgb[0] << 16 | rgb[1] << 8 | rgb[2]), entity
    # Candidates: two strips (the U and the stem) per gripper; the chosen one among them.
    assert s[paths.GRASP_CANDIDATES].instances("LineStrips3D:strips")[0] >= 2
    assert s[paths.GRASP_CHOSEN].instances("LineStrips3D:strips") == [2]
    assert s[paths.GRASP_CHOSEN].instances("Arrows3D:vectors") == [3]
    path = read_component(rrd, paths.PLAN_PATH, "LineStrips3D:strips")[0][0]
    assert len(path) >= 4  # now, pre-grasp, grasp, lift
    # The observed points are coloured by part through the annotation context: the box's one part is id 1.
    ids = read_component(rrd, paths.POINTS, "Points3D:class_ids")
    assert all(len(i) == n and set(np.unique(i)) == {1} for i, n in zip(ids, s[paths.POINTS].instances("Points3D:positions")))
    # The segmentation shows the object where the depth image has it.
    (buffer,) = read_component(rrd, paths.CAMERA_SEGMENTATION, "SegmentationImage:buffer")[0]
    ids = np.asarray(buffer, dtype=np.uint8).view(np.uint16)
    assert 100 < np.count_nonzero(ids == 1) < ids.size / 2
    assert read_component(rrd, paths.CAMERA_DEPTH, "DepthImage:meter")[0][0] == 1000.0


def test_blueprint_starts_on_the_control_step(episode):
    _, s, _ = episode
    for view in (("3D", paths.WORLD), ("TimeSeries", paths.EPISODE_STATE), ("TextDocument", paths.EPISODE_INFO),
                 ("TextLog", paths.EPISODE_ROOT)):
        assert view in s.views, view


def test_part_image_restores_the_pixels():
    from grasping.observation import Observation

    rng = np.random.default_rng(0)
    K = np.array([[300.0, 0.0, 32.0], [0.0, 300.0, 24.0], [0.0, 0.0, 1.0]])
    depth = rng.uniform(0.4, 0.9, (48, 64))
    labels = np.full((48, 64), -1)
    labels[10:30, 5:40], labels[30:40, 20:60] = 0, 1
    depth[12, 12] = 0.0  # a dropout inside the object
    points, pixels = backproject(depth, K, labels >= 0)
    obs = Observation(depth=depth, intrinsics=K, T_world_cam=np.eye(4), points=points, mask=labels >= 0,
                      part_labels=labels[pixels[:, 0], pixels[:, 1]])
    expected = labels.copy()
    expected[12, 12] = -1
    np.testing.assert_array_equal(part_image(obs), expected)


def test_recording_off_costs_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    observer = episode_observer()
    assert not observer.enabled
    # No per-step hook at all: the controller installs no step callback (grasping.episode).
    assert getattr(observer, "on_step", None) is None
    for hook in HOOKS:
        fn = getattr(observer, hook)
        args = (None, None) if hook in ("on_estimate", "on_phase", "on_plan_failure") else (None,)
        assert _count_calls(lambda: fn(*args)) == (0, 0), hook
    observer.close()
    assert list(tmp_path.iterdir()) == []


def test_unrecorded_episode_never_imports_rerun():
    # A fresh interpreter (this session has rerun loaded already), in the working folder the
    # other episodes use, so it finds the same object cache.
    repo = Path(__file__).resolve().parents[2]
    code = ("import sys; from flow6d_cli.main import main; "
            f"code = main(['episode', '--category', '{CATEGORY}', '--seed', '{SEED}']); "
            "print('rerun loaded:', 'rerun' in sys.modules, 'recording loaded:', 'recording' in sys.modules); "
            "sys.exit(code)")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(repo), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "success" in done.stdout
    assert "rerun loaded: False recording loaded: False" in done.stdout


def test_bad_arguments():
    with pytest.raises(ValueError, match="pose_every must be >= 1"):
        episode_observer(pose_every=0)
    with pytest.raises(ValueError, match="robot_meshes must be one of"):
        episode_observer(robot_meshes="boxes")


def test_outcome_without_a_scene(tmp_path):
    # Bad input ends the episode before any scene exists: the outcome alone is recorded.
    from grasping.episode import run_episode

    rrd = tmp_path / "bad.rrd"
    with episode_observer(rrd) as observer:
        result = run_episode("no-such-category", 0, observer=observer)
    assert result.reason.value == "bad_input"
    s = read_recording(rrd)
    assert s[paths.EPISODE_OUTCOME].num_rows == 1 and paths.robot_link("panda_link0") not in s
    assert read_component(rrd, paths.EPISODE_SUCCESS, "Scalars:scalars")[0][0] == 0.0


def test_failed_planning_shows_why_and_the_rejected_candidates(tmp_path):
    # A robot 2 m behind the object reaches none of its grasps: planning fails on the first try.
    from grasping.episode import EpisodeConfig, run_episode
    from grasping.scene import SceneConfig

    config = EpisodeConfig(scene=SceneConfig(robot_base=(-2.0, 0.0, 0.0)))
    rrd = tmp_path / "unreachable.rrd"
    with episode_observer(rrd, robot_meshes="none") as observer:
        result = run_episode(CATEGORY, SEED, "oracle", observer=observer, config=config)
    assert result.reason.value == "no_reachable_grasp", result.detail
    s = read_recording(rrd)
    (line,) = read_component(rrd, paths.EPISODE_PLAN, "TextLog:text")
    assert line[0].startswith("plan 1 failed (no_reachable_grasp): none of ") and "candidates rejected" in line[0]
    assert read_component(rrd, paths.EPISODE_PLAN, "TextLog:level")[0][0] == "ERROR"
    # The rejected candidates (two strips per gripper, in red) at the step planning failed, the
    # failure line beside them; no chosen grasp was ever drawn.
    rejected = s[paths.GRASP_REJECTED]
    assert rejected.num_rows == 1 and rejected.instances("LineStrips3D:strips")[0] >= 2
    assert rejected.times(paths.CONTROL_STEP) == s[paths.EPISODE_PLAN].times(paths.CONTROL_STEP)
    packed = int(np.asarray(read_component(rrd, paths.GRASP_REJECTED, "LineStrips3D:colors")[0]).reshape(-1)[0])
    assert packed >> 8 == (colors.GRASP_REJECTED[0] << 16 | colors.GRASP_REJECTED[1] << 8 | colors.GRASP_REJECTED[2])
    assert "LineStrips3D:strips" not in s[paths.GRASP_CHOSEN].components
    assert read_component(rrd, paths.EPISODE_OUTCOME, "TextLog:text")[0][0].startswith("failure (no_reachable_grasp)")


def test_opening_a_drawer_records_its_joints(tmp_path):
    from grasping.episode import run_episode

    rrd = tmp_path / "drawer.rrd"
    with episode_observer(rrd, robot_meshes="collision") as observer:
        result = run_episode("drawer", 0, "oracle", observer=observer)
    assert result.success, result.detail
    s = read_recording(rrd)
    observations = s[paths.POINTS].num_rows
    assert observations > 3  # re-estimated between the actuation segments
    # A drawer has four parts and three prismatic joints.
    assert s[paths.GT_BOXES].instances("Boxes3D:half_sizes") == [4] * observations
    assert s[paths.EST_JOINTS].instances("Arrows3D:vectors") == [3] * observations
    assert s[paths.GT_JOINTS].instances("Arrows3D:vectors") == [3] * observations
    assert max(s[paths.POINTS].instances("Points3D:positions")) <= 10_000
    for entity, rgb in ((paths.GT_JOINTS, colors.GT_JOINT), (paths.EST_JOINTS, colors.EST_JOINT)):
        packed = np.asarray(read_component(rrd, entity, "Arrows3D:colors")[0]).reshape(-1)
        assert {int(c) >> 8 for c in packed} == {rgb[0] << 16 | rgb[1] << 8 | rgb[2]}, entity
    assert colors.GT_JOINT != colors.EST_JOINT
    states = np.stack(read_component(rrd, paths.EPISODE_JOINT_STATE, "Scalars:scalars"))
    assert states.shape[1] == 3 and (states[-1] - states[0]).max() >= 0.10
    # The planned path runs on along the drawer's slide after the grasp.
    path = read_component(rrd, paths.PLAN_PATH, "LineStrips3D:strips")[0][0]
    assert len(path) > 5


def _panda_urdf() -> str:
    from grasping.robot import panda_urdf_path

    return panda_urdf_path()


def test_preview_is_drawn_from_the_recording(episode, tmp_path):
    from tools.render_preview import main

    rrd, _, _ = episode
    png = tmp_path / "episode.png"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main([str(rrd), "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert 30_000 < png.stat().st_size < 300_000  # the README image budget
    with contextlib.redirect_stderr(io.StringIO()):
        assert main([str(tmp_path / "missing.rrd"), "--out", str(png)]) == 2


@pytest.mark.slow
def test_flow6d_episode_records_estimator_internals(tmp_path):
    """With the shipped can checkpoint, tracked as episodes are by default, every re-estimate's
    DFM and CFM traces (a cold start's 10 steps, a tracked view's 3), apart and scored."""
    from assets import CHECKPOINT_DIR
    from flow6d_cli.main import main
    from perception.estimator import STAGES

    if not (CHECKPOINT_DIR / "can.pt").is_file():
        pytest.skip("no shipped can checkpoint")
    rrd = tmp_path / "can.rrd"
    with contextlib.redirect_stdout(io.StringIO()) as out:
        code = main(["episode", "--category", "can", "--seed", "0", "--estimator", "flow6d", "--record", str(rrd)])
    assert code == 0, out.getvalue()
    s = read_recording(rrd)
    estimates = s[paths.EST_BOXES].num_rows
    assert estimates >= 3 and s[paths.EST_BOXES].times(paths.ESTIMATE) == list(range(estimates))
    # Each estimate's flow on its own stretch of the step timelines, one after the other, the true
    # bin marked at every step: the first estimate (a cold start) takes 10 DFM steps, a tracked
    # view 3.
    lengths = []
    for dim in paths.POSE_DIMS:
        for entity in (s[paths.dfm_dim(dim)], s[paths.dfm_truth(dim)]):
            steps = entity.times(paths.DFM_STEP)
            assert steps == list(range(len(steps))), dim
            owners = entity.times(paths.ESTIMATE)
            assert owners == sorted(owners) and sorted(set(owners)) == list(range(estimates)), dim
            lengths.append([owners.count(n) for n in range(estimates)])
    assert all(ls == lengths[0] for ls in lengths) and lengths[0][0] == 10 and 3 in lengths[0], lengths[0]
    cfm = s[paths.ESTIMATOR_CFM_RESIDUAL]
    assert cfm.times(paths.CFM_STEP) == list(range(cfm.num_rows))
    owners = cfm.times(paths.ESTIMATE)
    assert owners == sorted(owners) and sorted(set(owners)) == list(range(estimates))
    for entity in [paths.ESTIMATOR_TOPN, paths.ESTIMATOR_SUMMARY, paths.ESTIMATOR_ERROR_ROT] + [
            paths.timing(stage) for stage in STAGES]:
        assert s[entity].times(paths.ESTIMATE) == list(range(estimates)), entity
    # Scored against the simulator's truth: the shipped model finds the can on the table (later
    # estimates see it partly hidden by the hand, and may be off by centimetres).
    rot = np.concatenate(read_component(rrd, paths.ESTIMATOR_ERROR_ROT, "Scalars:scalars"))
    trans = np.concatenate(read_component(rrd, paths.ESTIMATOR_ERROR_TRANS, "Scalars:scalars"))
    assert len(rot) == len(trans) == estimates and rot[0] < 10.0 and trans[0] < 2.0, (rot, trans)
    summary = read_component(rrd, paths.ESTIMATOR_SUMMARY, "TextDocument:text")[0][0]
    assert "true bin (rank in top-N)" in summary and "dfm_step 0.." in summary
