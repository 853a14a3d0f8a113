"""Every rerun entity path and timeline the project logs to, named once.

Paths have no leading slash. Everything spatial lives under `world/` so one 3D view shows it all,
and the camera sits inside `world/` too: its pinhole then draws as a frustum in the 3D view and its
depth image is back-projected there, while the 2D views take `world/camera` as their origin.
Data measured in the camera frame (points, boxes, joints) is moved to the world frame before
logging, so every `world/...` entity except the camera's own children is in world coordinates.
"""
from __future__ import annotations

# --- Timelines -------------------------------------------------------------------------------
SAMPLE = "sample"  # sequence: dataset sample index (generate, evaluate)
CONTROL_STEP = "control_step"  # sequence: controller step within an episode
SIM_TIME = "sim_time"  # duration: simulated seconds within an episode
ESTIMATE = "estimate"  # sequence: which estimate of the recording (evaluate: the sample index)
# The flow steps of all estimates run back to back, so one scrub shows one estimate's flow at a
# time: estimate n's S steps are n * S .. n * S + S - 1 (one estimator, hence one S, a recording).
DFM_STEP = "dfm_step"  # sequence: discrete-flow sampling step, see above
CFM_STEP = "cfm_step"  # sequence: continuous-flow integration step, see above
EPISODE = "episode"  # sequence: episode index within a benchmark run

TIMELINES: tuple[str, ...] = (SAMPLE, CONTROL_STEP, SIM_TIME, ESTIMATE, DFM_STEP, CFM_STEP, EPISODE)

# --- The 3D world ----------------------------------------------------------------------------
WORLD = "world"  # root of the 3D view; holds the part annotation context
TABLE = "world/table"
ROBOT = "world/robot"  # one child per URDF link, see `robot_link`
OBJECT = "world/object"
OBJECT_PARTS = "world/object/parts"  # one child per part, see `object_part`
POINTS = "world/points"  # observed points, coloured by part label
GT_BOXES = "world/gt_boxes"
EST_BOXES = "world/est_boxes"
GT_JOINTS = "world/gt_joints"
EST_JOINTS = "world/est_joints"
GRASPS = "world/grasps"
GRASP_CANDIDATES = "world/grasps/candidates"
GRASP_CHOSEN = "world/grasps/chosen"
GRASP_REJECTED = "world/grasps/rejected"  # the candidates left when planning failed
PLAN_PATH = "world/plan/path"

# --- The camera (pinhole at T_world_cam, images in its image plane) --------------------------
CAMERA = "world/camera"
CAMERA_DEPTH = "world/camera/depth"
CAMERA_SEGMENTATION = "world/camera/segmentation"

# --- Estimator internals ---------------------------------------------------------------------
ESTIMATOR = "estimator"
ESTIMATOR_DFM = "estimator/dfm"  # one bar chart per pose dimension, see `dfm_dim`
TRUTH_MARK = "truth"  # child of each `dfm_dim` chart: one bar at the true bin, see `dfm_truth`
ESTIMATOR_TOPN = "estimator/topn"
ESTIMATOR_CFM_RESIDUAL = "estimator/cfm/residual"  # 6 series (POSE_DIMS), bin-width units
ESTIMATOR_SUMMARY = "estimator/summary"  # text document: anchor, top-N bins with values, errors
ESTIMATOR_ERROR = "estimator/error"  # per-sample root-part errors against ground truth
ESTIMATOR_ERROR_ROT = "estimator/error/rot_deg"
ESTIMATOR_ERROR_TRANS = "estimator/error/trans_cm"

# The six discretised pose dimensions in the order the DFM predicts them (Euler x, y, z, then
# translation x, y, z; see the paper, "Discrete Bins Sampling").
POSE_DIMS: tuple[str, ...] = ("rx", "ry", "rz", "tx", "ty", "tz")

# --- Scalars and text ------------------------------------------------------------------------
TIMINGS = "timings"  # one scalar series per stage, see `timing`
SAMPLE_INFO = "sample/info"  # text document: category, instance, joint states
EPISODE_ROOT = "episode"
EPISODE_PHASE = "episode/phase"  # text log: one line per executed phase, with how it ended
EPISODE_OUTCOME = "episode/outcome"  # text log: success or the failure reason, once per episode
EPISODE_PLAN = "episode/plan"  # text log: one line per plan (chosen grasp, phases) or failed planning
EPISODE_INFO = "episode/info"  # text document: scene, then the outcome with timings
EPISODE_STATE = "episode/state"  # scalar series sampled with the robot, see below
EPISODE_GRIPPER_WIDTH = "episode/state/gripper_width_cm"
EPISODE_OBJECT_HEIGHT = "episode/state/object_height_cm"  # lowest point of the object above the table
EPISODE_JOINT_STATE = "episode/state/joint_state"  # object joint states (rad or m), one series per joint
EPISODE_SUCCESS = "episode/state/success"  # 1 or 0, logged with the outcome
BENCHMARK = "benchmark"  # one success-rate series per category, see `benchmark_success_rate`


def robot_link(link_name: str) -> str:
    """Entity path of one robot link, e.g. `world/robot/panda_link3`."""
    return f"{ROBOT}/{_part(link_name)}"


def object_part(index: int) -> str:
    """Entity path of object part `index` (0 is the root part)."""
    return f"{OBJECT_PARTS}/{int(index)}"


def dfm_dim(dim: str) -> str:
    """Entity path of one pose dimension's bin distribution, e.g. `estimator/dfm/rx`."""
    return f"{ESTIMATOR_DFM}/{_part(dim)}"


def dfm_truth(dim: str) -> str:
    """Entity path of one pose dimension's true-bin marker, e.g. `estimator/dfm/rx/truth`."""
    return f"{dfm_dim(dim)}/{TRUTH_MARK}"


def timing(stage: str) -> str:
    """Entity path of one stage's timing series, e.g. `timings/encoder`."""
    return f"{TIMINGS}/{_part(stage)}"


def benchmark_success_rate(category: str) -> str:
    """Entity path of one category's running success rate, e.g. `benchmark/mug/success_rate`."""
    return f"{BENCHMARK}/{_part(category)}/success_rate"


def _part(name: str) -> str:
    # A stray "/" would silently create a deeper entity tree than the constants describe.
    name = str(name)
    if not name or "/" in name or name != name.strip():
        raise ValueError(f"entity path part must be a non-empty name without '/' or spaces around it. Got {name!r}.")
    return name
