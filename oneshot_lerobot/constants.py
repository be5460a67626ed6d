"""The robot I/O contract, one home for it: feature keys, the camera, rates, vector names and dims, policy modes,
the project's own dataset meta files and the success definition of the scooping task.

Producers (the twin, the converter, rollout writers) and consumers (perception, skills, the policy, evaluation) all
import these names from here. Keys follow LeRobot's (`lerobot/utils/constants.py`: `observation.state`, `action`,
`observation.images.<camera>`); a test checks they equal LeRobot's own. Units are SI; quaternions are (w, x, y, z)
in the state and action vectors, as their `names` say.

Importing this module is free (no numpy, torch, lerobot or mujoco).
"""

from __future__ import annotations

# ---------------------------------------------------------------- time
NS_PER_S = 1_000_000_000
CONTROL_RATE = 30.0  # Hz: one env step, one policy act(), one dataset frame
DEFAULT_FPS = 30  # frames per second of the datasets the project writes
EPISODE_STEPS = 1200  # an episode's default step limit: 40 s at 30 Hz (a robot carries and pours slower than the
# person: a metered pour of 100 g starts about 10 s in and flicks for up to 16 s, its unscoop may take 26 s before
# it times out, and an episode must not end before its last skill); the env, the default suite and trials share it

# ---------------------------------------------------------------- the camera (a Kinect over the table)
CAMERA = "kinect"
CAMERA_WIDTH = 640  # px
CAMERA_HEIGHT = 480  # px
CAMERA_FOCAL_PX = 525.0  # fx = fy at CAMERA_HEIGHT rows; scale with the height for other sizes

# ---------------------------------------------------------------- vectors (names travel as the features' `names`)
JOINT_NAMES = ("s0", "s1", "e0", "e1", "w0", "w1", "w2")  # Baxter's right arm, rad
TCP_POSE_NAMES = ("tcp.x", "tcp.y", "tcp.z", "tcp.qw", "tcp.qx", "tcp.qy", "tcp.qz")  # m, unit quaternion w first
WRENCH_NAMES = ("wrench.fx", "wrench.fy", "wrench.fz", "wrench.tx", "wrench.ty", "wrench.tz")  # N, N m (sensor)
STATE_NAMES = JOINT_NAMES + TCP_POSE_NAMES + WRENCH_NAMES
ACTION_NAMES = TCP_POSE_NAMES + ("force.x", "force.y", "force.z", "torque.x", "torque.y", "torque.z")  # F_d, world
STATE_DIM = len(STATE_NAMES)  # 20
ACTION_DIM = len(ACTION_NAMES)  # 13
POSE_XYZW_NAMES = ("x", "y", "z", "qx", "qy", "qz", "qw")  # a pose as ROS and the datasets' pose columns store it
TOOL_POSE_NAMES = ("tool.x", "tool.y", "tool.z", "tool.qw", "tool.qx", "tool.qy", "tool.qz")  # the tracked tool, world

# ---------------------------------------------------------------- feature keys (LeRobot's names)
OBS_STATE = "observation.state"
OBS_IMAGES = "observation.images"
OBS_DEPTH = "observation.depth"
ACTION = "action"
REWARD = "next.reward"
DONE = "next.done"
SUCCESS = "next.success"
SKILL_INDEX = "skill.index"  # the active skill per frame of a rollout (index into the episode's vocabulary)
SEGMENT_INDEX = "segment.index"  # the demonstration segment a frame lies in (position in the skill sequence)
PIK = "pik"  # a frame that is a physical interaction keypoint (a segment boundary) of the demonstration
GROUND_TRUTH_PREFIX = "ground_truth."  # the twin's ground truth in a dataset: never a policy input


def image_key(camera: str = CAMERA) -> str:
    """The key of a camera's RGB stream (`observation.images.<camera>`), a policy input."""
    return f"{OBS_IMAGES}.{camera}"


def depth_key(camera: str = CAMERA) -> str:
    """The key of a camera's depth stream (`observation.depth.<camera>`, millimetres)."""
    return f"{OBS_DEPTH}.{camera}"


RGB_KEY = image_key(CAMERA)
DEPTH_KEY = depth_key(CAMERA)

# ---------------------------------------------------------------- policies
POLICY_TYPE = "oneshot"
POLICY_MODES = ("skills", "replay")  # the skill runtime (paper section III), or the open-loop replay baseline

# ---------------------------------------------------------------- the project's own files inside a dataset
CONVERSION_FILE = "meta/conversion.json"  # provenance of a converted dataset (recipe, bags, alignment, camera)
RECIPE_COPY_FILE = "meta/recipe.yaml"  # the recipe a dataset was converted with
EVAL_META_FILE = "meta/eval.json"  # how a rollout dataset was produced (policy, suite, twin, per-episode meta)
BC_META_FILE = "meta/demonstration.json"  # what a behaviour-cloning dataset of a demo was derived from (`learn`)
SELFEVAL_META_FILE = "meta/selfeval.json"  # a self-evaluation trial dataset's learner records and twin
COACH_META_FILE = "meta/coach.json"  # a coaching trial dataset's bandit records and twin
DATASET_CARD_FILE = "README.md"  # the dataset card, as LeRobot's push_to_hub writes it
DEFAULT_TASK = "scoop steel balls from the source container into the target container"

# ---------------------------------------------------------------- the task's success (scored from ground truth)
SUCCESS_MIN_TRANSFER_KG = 0.040  # at least this much in the target container
SUCCESS_MAX_SPILL_KG = 0.010  # at most this much outside every container
GOAL_TOLERANCE_KG = 0.005  # a coached goal's band, +-5 g: the figure, the bandit's c1 band and convergence,
# and where the metered pour stops (skills.library.SkillGains.METER_STOP_SHORT)

# ---------------------------------------------------------------- the twin as a gym env
GYM_ID = "oneshot_lerobot/Scooping-v0"
ENV_TYPE = "oneshot_scooping"  # LeRobot EnvConfig type (`lerobot-eval --env.type=oneshot_scooping`)

# ---------------------------------------------------------------- temporary outputs
PARTIAL_INFIX = ".partial-"  # an output being written lives in `.<name>.partial-<random>` beside it
