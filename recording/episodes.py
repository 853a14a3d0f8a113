"""Record a grasp episode: `episode_observer(save=...)` implements the episode loop's observer hooks.

What goes where (entity paths in `recording.paths`), on the `control_step` and `sim_time` timelines:
- on start: the table (a solid box), the Panda's link meshes and the object's part meshes (static,
  in their link frames), the camera pinhole, the part names and colours, a scene document;
- every `pose_every` control steps and at every phase end: one transform per robot
  link and object part, the gripper width, the object's height above the table, its joint states;
- per observation: depth under the pinhole, the part segmentation, the object points coloured by
  part, the ground-truth part boxes and joint axes;
- per estimate: the estimated boxes and joint axes, the root's errors against the simulator's
  truth and, when the estimate carries a trace, the estimator's internals with the true bins
  marked (`log_estimate`; estimate n of the episode is n on the `estimate` timeline);
- per plan: the candidate grasps the plan carries (grey) and the chosen one (gold, with its frame),
  the planned TCP path (open tasks: on along the planned opening motion);
- when planning fails: the reason as a plan line, the rejected candidates the failure carries (red)
  in place of the candidates, and no chosen grasp or path;
- per phase: a text line; at the end: the outcome as text and as a 0/1 scalar, and a summary.

The grasping package knows nothing of rerun: the episode loop calls these hooks by name.
"""
from __future__ import annotations

from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np

from recording import colors, paths
from recording.camera import log_depth, log_part_annotations, log_pinhole, log_segmentation, part_class_ids
from recording.charts import log_document, log_scalar, log_text
from recording.estimates import log_estimate
from recording.geometry3d import log_axes, log_boxes, log_clear, log_grippers, log_line_strips, log_mesh, log_points
from recording.geometry3d import log_pose_frames, log_transform
from recording.recorder import NullRecorder, Recorder, RecorderLike, open_recorder
from recording.samples import JOINT_ARROW_LENGTH
from recording.urdf_meshes import GEOMETRY_KINDS, load_link_meshes
from sim.geometry import invert_transform, make_transform, matrix_to_quat, quat_to_matrix

if TYPE_CHECKING:  # grasping pulls in torch and the IK chain; `import recording` must stay light
    from grasping.control import Controller, MotionResult
    from grasping.estimators import ObjectEstimate
    from grasping.observation import Observation
    from grasping.plan_types import Candidate, GraspPlan, PlanFailure
    from grasping.scene import EpisodeScene
    from grasping.types import EpisodeResult
    from perception.estimator import PoseEstimate

DEFAULT_POSE_EVERY = 8  # control steps (1/30 s at 240 Hz): smooth playback, small files
# Observed points drawn per frame. Float positions barely compress, and a cabinet that fills the
# image gives 100k points (1.4 MB a frame); the depth image under the pinhole still shows every pixel.
DEFAULT_MAX_POINTS = 10_000
ROBOT_MESHES = GEOMETRY_KINDS + ("none",)


class EpisodeRecorder:
    """The episode observer that writes a rerun recording (see the module docstring).

    Build it with `episode_observer`; pass it as `run_episode(..., observer=...)`; `close()` it
    (or use it as a context manager) to finish the file.

    Args:
        rec: where the data goes; a disabled recorder makes every hook return at once and removes
            the per-step hook, so the controller does not even call back.
        pose_every: log robot and object poses every this many control steps.
        max_points: draw at most this many observed points per frame (an even stride through
            them; 0 draws all).
        robot_meshes: "visual" (pybullet_data's Panda visual meshes, about 100k triangles, logged
            once), "collision" (coarse hulls, 3k triangles) or "none" (transforms only).
        name: a title for the summary document, e.g. "can seed 0 [oracle]".
    """

    def __init__(self, rec: RecorderLike, *, pose_every: int = DEFAULT_POSE_EVERY,
                 max_points: int = DEFAULT_MAX_POINTS, robot_meshes: str = "visual",
                 name: str | None = None) -> None:
        if pose_every < 1:
            raise ValueError(f"pose_every must be >= 1. Got {pose_every}.")
        if max_points < 0:
            raise ValueError(f"max_points must be >= 0. Got {max_points}.")
        if robot_meshes not in ROBOT_MESHES:
            raise ValueError(f"robot_meshes must be one of {ROBOT_MESHES}. Got {robot_meshes!r}.")
        self.rec = rec
        self.enabled = bool(rec.enabled)
        # Read by `grasping.episode.run_episode`: a live recording wants the estimator's internals.
        self.wants_trace = self.enabled
        self.pose_every = int(pose_every)
        self.max_points = int(max_points)
        self.robot_meshes = robot_meshes
        self.name = name
        if not self.enabled:
            # The episode loop installs a step callback only when the observer has an `on_step`.
            self.on_step = None  # type: ignore[assignment]
        self._scene: EpisodeScene | None = None
        self._step = 0
        self._time = 0.0
        self._posed_step = -1
        self._T_world_cam: np.ndarray | None = None
        self._observation: Observation | None = None
        self._estimate: ObjectEstimate | None = None
        self._plans = 0
        self._phases = 0
        self._estimates = 0
        self._next_steps = (0, 0)  # where the next estimate's DFM and CFM flows start (dfm_step, cfm_step)
        self._robot_links: list[tuple[str, int]] = []
        self._scene_doc = ""

    # --- hooks -----------------------------------------------------------------------------
    def on_start(self, scene: EpisodeScene) -> None:
        """Static geometry, the camera and the scene at control step 0."""
        if not self.enabled:
            return
        rec = self.rec
        self._scene = scene
        self._stamp()
        part_names = list(scene.spec.part_names)
        log_part_annotations(rec, paths.WORLD, part_names)
        size = np.asarray(scene.world.config.table_size, dtype=np.float64)
        # The table top is the world's z = 0 plane.
        log_boxes(rec, paths.TABLE, make_transform(np.eye(3), np.array([0.0, 0.0, -size[2] / 2]))[None], size[None],
                  color=colors.TABLE, solid=True, static=True)
        self._log_robot_meshes(scene)
        for p, (link, mesh) in enumerate(self._object_meshes(scene)):
            if mesh is not None:
                log_mesh(rec, paths.object_part(p), mesh.vertices, mesh.faces, normals=mesh.normals,
                         vertex_colors=mesh.colors, static=True)
        intr = scene.camera.intrinsics
        log_pinhole(rec, paths.CAMERA, intr.K, scene.T_world_cam, (intr.width, intr.height))
        self._scene_doc = _describe_scene(scene, self.name)
        log_document(rec, paths.EPISODE_INFO, self._scene_doc)
        self._log_poses()

    def on_observation(self, observation: Observation) -> None:
        """Depth, segmentation, labelled points and the ground truth of this frame."""
        if not self.enabled:
            return
        rec = self.rec
        self._stamp()
        self._observation = observation
        self._T_world_cam = np.asarray(observation.T_world_cam, dtype=np.float64)
        log_depth(rec, paths.CAMERA_DEPTH, observation.depth, millimetres=True)
        n = observation.num_points
        keep = slice(None, None, -(-n // self.max_points) if self.max_points and n > self.max_points else 1)
        points = observation.points_world()[keep]
        if observation.part_labels is not None:
            log_segmentation(rec, paths.CAMERA_SEGMENTATION, part_image(observation))
            log_points(rec, paths.POINTS, points, class_ids=part_class_ids(observation.part_labels[keep]))
        else:
            log_points(rec, paths.POINTS, points, color=colors.part_color(0))
        truth = observation.truth
        if truth is not None:
            names = self._part_names(len(truth.T_world_part))
            log_boxes(rec, paths.GT_BOXES, truth.T_world_part, truth.extents, color=colors.GT, labels=names)
            if len(truth.joint_type):
                log_axes(rec, paths.GT_JOINTS, truth.joint_origin, truth.joint_axis, length=JOINT_ARROW_LENGTH,
                         color=colors.GT_JOINT,
                         labels=[f"{t} {s:.3f}" for t, s in zip(truth.joint_type, truth.joint_state)])

    def on_estimate(self, estimate: PoseEstimate, world_estimate: ObjectEstimate) -> None:
        """Estimated boxes and joints in the world; the estimator's internals when traced."""
        if not self.enabled:
            return
        self._stamp()
        self._estimate = world_estimate
        T_world_cam = self._T_world_cam if self._T_world_cam is not None else np.eye(4)
        # A tracker's cold starts and tracked views trace flows of other lengths: each estimate's
        # steps follow the last one's.
        self._next_steps = log_estimate(self.rec, estimate, None, T_world_cam=T_world_cam,
                                        part_names=self._part_names(world_estimate.num_parts), truth=self._truth(),
                                        number=self._estimates, first_steps=self._next_steps)
        self._estimates += 1

    def on_plan(self, plan: GraspPlan) -> None:
        """Candidates, the chosen grasp and the planned TCP path."""
        if not self.enabled:
            return
        rec = self.rec
        self._stamp()
        self._plans += 1
        c = plan.candidate
        candidates = _carried(plan)
        if candidates is not None:
            T = np.stack([k.T_world_tcp for k in candidates]) if candidates else np.zeros((0, 4, 4))
            log_grippers(rec, paths.GRASP_CANDIDATES, T, np.array([k.width for k in candidates]),
                         color=colors.GRASP_CANDIDATE, radius=0.001)
        log_grippers(rec, paths.GRASP_CHOSEN, c.T_world_tcp[None], np.array([c.width]), color=colors.GRASP_CHOSEN,
                     radius=0.003)
        log_pose_frames(rec, paths.GRASP_CHOSEN, c.T_world_tcp[None], length=0.05, labels=[c.label])
        path = self._plan_path(plan)
        log_line_strips(rec, paths.PLAN_PATH, path, color=colors.PLAN)
        names = " > ".join(p.name for p in plan.plan.phases)
        count = "" if candidates is None else f" of {len(candidates)} candidates"
        log_text(rec, paths.EPISODE_PLAN, f"plan {self._plans}: grasp {c.label} (part {c.part}, score {c.score:.2f}, "
                                          f"width {c.width * 1000:.0f} mm){count}; {names}", level="INFO")

    def on_plan_failure(self, failure: PlanFailure, excluded: tuple[str, ...]) -> None:
        """Why planning failed, and the candidates it rejected, at the moment it gave up."""
        if not self.enabled:
            return
        rec = self.rec
        self._stamp()
        # The last plan's grasp and path are no longer what the robot is doing.
        for path in (paths.GRASP_CANDIDATES, paths.GRASP_CHOSEN, paths.PLAN_PATH):
            log_clear(rec, path)
        candidates = _carried(failure)
        if candidates:
            log_grippers(rec, paths.GRASP_REJECTED, np.stack([k.T_world_tcp for k in candidates]),
                         np.array([k.width for k in candidates]), color=colors.GRASP_REJECTED, radius=0.0015)
        reason = getattr(failure.reason, "value", failure.reason)
        count = "candidates unknown" if candidates is None else f"{len(candidates)} candidates rejected"
        before = f"; excluded after failing before: {', '.join(excluded)}" if excluded else ""
        log_text(rec, paths.EPISODE_PLAN, f"plan {self._plans + 1} failed ({reason}): {failure.detail}; {count}{before}",
                 level="ERROR")

    def on_step(self, controller: Controller) -> None:
        """Every control step: keep the time; every `pose_every` steps log the poses."""
        self._step = int(controller.steps)
        self._time = float(controller.time)
        if self._step % self.pose_every == 0:
            self._stamp()
            self._log_poses()

    def on_phase(self, name: str, result: MotionResult) -> None:
        """One line per executed phase; the poses exactly at its end."""
        if not self.enabled:
            return
        self._stamp()
        self._phases += 1
        self._log_poses()
        how = f"{result.duration:.2f} s, width {result.width * 1000:.0f} mm"
        if result.ok:
            log_text(self.rec, paths.EPISODE_PHASE, f"{name}: done ({how})", level="INFO")
        else:
            reason = getattr(result.reason, "value", result.reason)
            log_text(self.rec, paths.EPISODE_PHASE, f"{name}: {reason}: {result.detail} ({how})", level="WARN")

    def on_outcome(self, result: EpisodeResult) -> None:
        """The outcome as text and a 0/1 scalar; the summary document with timings."""
        if not self.enabled:
            return
        # The scene is closed by now (the simulator is gone): log from the result alone.
        self._stamp()
        reason = getattr(result.reason, "value", result.reason)
        text = f"success: {result.detail}" if result.success else f"failure ({reason}): {result.detail}"
        log_text(self.rec, paths.EPISODE_OUTCOME, text, level="INFO" if result.success else "ERROR")
        log_scalar(self.rec, paths.EPISODE_SUCCESS, 1.0 if result.success else 0.0)
        summary = self._scene_doc + _describe_outcome(result, self._plans, self._phases)
        log_document(self.rec, paths.EPISODE_INFO, summary)
        self.rec.flush()

    # --- life cycle -------------------------------------------------------------------------
    def close(self) -> None:
        """Finish the recording (the .rrd is complete afterwards); idempotent."""
        self.rec.close()

    def __enter__(self) -> EpisodeRecorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # --- helpers ----------------------------------------------------------------------------
    def _stamp(self) -> None:
        self.rec.set_control_step(self._step, self._time)

    def _part_names(self, count: int) -> list[str]:
        names = list(self._scene.spec.part_names) if self._scene is not None else []
        return names if len(names) == count else [f"part {p}" for p in range(count)]

    def _truth(self) -> dict[str, Any] | None:
        """The simulator's truth of the latest observation in its camera frame, as a dataset sample has it."""
        scene, obs = self._scene, self._observation
        if scene is None or obs is None or obs.truth is None or self._T_world_cam is None:
            return None
        from sim.sampling import handle_visible

        T_cam_world = invert_transform(self._T_world_cam)
        # Nothing moved since the observation: the estimate follows it without a physics step.
        T_cam_obj = T_cam_world @ scene.world.object_pose()
        return {"T_cam_part": T_cam_world @ np.asarray(obs.truth.T_world_part, dtype=np.float64),
                "category": scene.spec.name,
                "handle_visible": handle_visible(scene.instance, T_cam_obj, np.asarray(obs.points))}

    def _log_robot_meshes(self, scene: EpisodeScene) -> None:
        robot = scene.robot
        # The links that have geometry are the ones worth a transform, meshes drawn or not.
        kind = "collision" if self.robot_meshes == "none" else self.robot_meshes
        meshes = load_link_meshes(robot.urdf_path, kind)
        self._robot_links = [(n, robot.link_index(n)) for n in meshes]
        if self.robot_meshes == "none":
            return
        for n, mesh in meshes.items():
            log_mesh(self.rec, paths.robot_link(n), mesh.vertices, mesh.faces, normals=mesh.normals,
                     vertex_colors=mesh.colors, static=True)

    def _object_meshes(self, scene: EpisodeScene) -> list[tuple[str, Any]]:
        meshes = load_link_meshes(scene.instance.urdf_path, "visual")
        return [(n, meshes.get(n)) for n in scene.instance.part_link_names]

    def _log_poses(self) -> None:
        """Robot link and object part transforms and the state scalars, once per control step."""
        scene = self._scene
        if scene is None or self._posed_step == self._step:
            return
        self._posed_step = self._step
        rec, robot, world = self.rec, scene.robot, scene.world
        links = [i for _, i in self._robot_links]
        movable = [i for i in links if i >= 0]
        states = dict(zip(movable, robot.client.getLinkStates(robot.uid, movable, computeForwardKinematics=True)))
        for name, i in self._robot_links:
            if i < 0:
                T = robot.link_pose(-1)
            else:  # indices 4, 5: the URDF link frame (0, 1 would be the inertial frame)
                T = make_transform(quat_to_matrix(np.asarray(states[i][5])), np.asarray(states[i][4]))
            log_transform(rec, paths.robot_link(name), T)
        for p, T in enumerate(world.link_poses()):
            log_transform(rec, paths.object_part(p), T)
        log_scalar(rec, paths.EPISODE_GRIPPER_WIDTH, 100.0 * robot.width())
        log_scalar(rec, paths.EPISODE_OBJECT_HEIGHT, 100.0 * scene.object_bottom())
        joints = world.joint_states()
        if len(joints):
            log_scalar(rec, paths.EPISODE_JOINT_STATE, joints)

    def _plan_path(self, plan: GraspPlan) -> np.ndarray:
        """(M, 3) TCP positions: now, each phase target, then (open tasks) the actuation waypoints."""
        points = [self._scene.robot.T_world_tcp()[:3, 3]]
        for phase in plan.plan.phases:
            if phase.T_world_tcp is not None:
                T = np.asarray(phase.T_world_tcp).reshape(-1, 4, 4)[0]  # twins share the position
                points.append(T[:3, 3])
        actuation = getattr(plan, "actuation_path", None)
        if actuation is not None:
            points += [T[:3, 3] for T in np.asarray(actuation).reshape(-1, 4, 4)]
        return np.asarray(points, dtype=np.float64)


def _carried(result: GraspPlan | PlanFailure) -> list[Candidate] | None:
    """The candidates a plan (or a planning failure) carries; None from a planner that carries none."""
    candidates = getattr(result, "candidates", None)
    return None if candidates is None else list(candidates)


def part_image(observation: Observation) -> np.ndarray:
    """(H, W) part index per pixel (-1 elsewhere), rebuilt from the observation's labelled points.

    The observation keeps per-point labels only; every point came from one pixel, and projecting
    it with the intrinsics gives that pixel back exactly (the noise changes z, not the ray).
    Object pixels whose depth dropped out carry no point and stay -1.
    """
    H, W = observation.depth.shape
    out = np.full((H, W), -1, dtype=np.int32)
    pts = np.asarray(observation.points, dtype=np.float64)
    if len(pts) == 0 or observation.part_labels is None:
        return out
    K = np.asarray(observation.intrinsics, dtype=np.float64)
    z = np.where(pts[:, 2] > 0, pts[:, 2], np.inf)
    cols = np.rint(K[0, 0] * pts[:, 0] / z + K[0, 2]).astype(np.int64)
    rows = np.rint(K[1, 1] * pts[:, 1] / z + K[1, 2]).astype(np.int64)
    ok = (rows >= 0) & (rows < H) & (cols >= 0) & (cols < W)
    out[rows[ok], cols[ok]] = np.asarray(observation.part_labels)[ok]
    return out


def _describe_scene(scene: EpisodeScene, name: str | None) -> str:
    inst = scene.instance
    lines = [f"**episode{'' if name is None else ': ' + name}**",
             f"- category: {scene.spec.name} ({scene.task}), instance {inst.instance_id}",
             f"- parts: {', '.join(scene.spec.part_names)}"]
    if scene.target_joint is not None:
        lines.append(f"- target joint: {scene.target_joint} ({inst.joint_types[scene.target_joint]})")
    q = matrix_to_quat(scene.T_world_cam[:3, :3])
    lines.append(f"- camera at {np.round(scene.T_world_cam[:3, 3], 3).tolist()} (quaternion xyzw "
                 f"{np.round(q, 3).tolist()})")
    return "\n".join(lines) + "\n"


def _describe_outcome(result: EpisodeResult, plans: int, phases: int) -> str:
    reason = getattr(result.reason, "value", result.reason)
    lines = ["", f"**outcome**: {'success' if result.success else 'failure'} ({reason}), seed {result.seed}",
             f"- {result.detail}", f"- plans: {plans}, phases run: {phases}"]
    if result.timings:
        lines.append("- wall seconds: " + ", ".join(f"{k} {float(v):.2f}" for k, v in result.timings.items()))
    if result.info:
        lines.append("- info: " + ", ".join(f"{k} {float(v):.3g}" for k, v in result.info.items()))
    return "\n".join(lines)


def episode_observer(
    save: str | Path | None = None,
    spawn: bool = False,
    *,
    pose_every: int = DEFAULT_POSE_EVERY,
    max_points: int = DEFAULT_MAX_POINTS,
    robot_meshes: str = "visual",
    name: str | None = None,
) -> EpisodeRecorder:
    """The observer `flow6d episode --record FILE.rrd [--spawn]` passes to `run_episode`.

    Args:
        save: the .rrd file to write, or None.
        spawn: stream to a rerun viewer (needs a display; see `Recorder`).
        pose_every: robot and object poses every this many control steps (default 8, 30 Hz).
        max_points: observed points drawn per frame at most (default 10000; 0: all).
        robot_meshes: "visual", "collision" or "none" (see `EpisodeRecorder`).
        name: recording name in the viewer and title of the summary, e.g. "can seed 0 [oracle]".

    Returns:
        An `EpisodeRecorder`; with neither `save` nor `spawn` it records nothing and costs nothing
        (a `NullRecorder` behind it, no per-step hook). Call `close()` when the episode is over.
    """
    rec: Recorder | NullRecorder = open_recorder(save, spawn=spawn, name=name, kind="episode")
    return EpisodeRecorder(rec, pose_every=pose_every, max_points=max_points, robot_meshes=robot_meshes,
                           name=name)


__all__ = ["EpisodeRecorder", "episode_observer", "part_image", "DEFAULT_MAX_POINTS", "DEFAULT_POSE_EVERY",
           "ROBOT_MESHES"]
