"""Record a demonstration in the twin as a real rosbag with Kinect-style topics.

The human demonstrator (or, with operator="robot", the arm replaying the same path) moves the scoop while the
camera renders RGB-D at 30 Hz. Topics, as a Kinect + Baxter cell publishes them:

  /camera/rgb/image_raw        sensor_msgs/Image  rgb8, 30 Hz
  /camera/depth/image_raw      sensor_msgs/Image  16UC1 (mm, registered to RGB), 30 Hz
  /camera/rgb/camera_info      sensor_msgs/CameraInfo, with each RGB frame
  /camera/depth/camera_info    sensor_msgs/CameraInfo, with each depth frame
  /tf                          tf2_msgs/TFMessage, ground truth: world -> source, target, scoop_tcp (30 Hz)
  /tf_static                   tf2_msgs/TFMessage (latched): world -> camera optical frames, once
  /demo/phase                  std_msgs/String, ground-truth phase, 30 Hz
  /demo/masses                 std_msgs/Float64MultiArray, ground-truth kg of balls in MASS_NAMES, 30 Hz
  /wrist/ft                    geometry_msgs/WrenchStamped, 500 Hz     (robot episodes only)
  /joint_states                sensor_msgs/JointState, 100 Hz          (robot episodes only)

Image header stamps are the exposure time; their log (receive) time is later by the camera latency plus jitter, as
with a real driver. Time starts at RECORDING_EPOCH_NS so bags look like wall-clock recordings.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._util import NullProgress
from ..constants import NS_PER_S
from ..geometry import wxyz_to_xyzw
from .config import TwinConfig
from .demonstrator import make_demo_plan

RECORDING_EPOCH_NS = 1_767_225_600 * 10**9  # 2026-01-01T00:00:00Z
CAMERA_LATENCY_JITTER = 0.004  # s, uniform +- on top of the configured latency
FT_TRANSPORT_DELAY = 0.0005  # s between the wrench sample and its log time
JOINT_STATE_RATE = 100.0  # Hz
TF_RATE = 30.0  # Hz
TAIL_TIME = 0.6  # s recorded after the plan ends, so the poured balls land
CONTAINER_SHIFT = 0.03  # m, seeds move each container by up to this much
BALL_COUNT_RANGE = (270, 330)  # seeds draw the ball count from here unless one is given

TOPIC_RGB = "/camera/rgb/image_raw"
TOPIC_DEPTH = "/camera/depth/image_raw"
TOPIC_RGB_INFO = "/camera/rgb/camera_info"
TOPIC_DEPTH_INFO = "/camera/depth/camera_info"
TOPIC_TF = "/tf"
TOPIC_TF_STATIC = "/tf_static"
TOPIC_PHASE = "/demo/phase"
TOPIC_MASSES = "/demo/masses"
MASS_NAMES = ("source", "target", "scoop", "spilled", "in_flight")  # MassReport's fields, the array's order
TOPIC_WRENCH = "/wrist/ft"
TOPIC_JOINTS = "/joint_states"
RGB_FRAME = "camera_rgb_optical_frame"
DEPTH_FRAME = "camera_depth_optical_frame"
WORLD_FRAME = "world"
FT_FRAME = "wrist_ft"


@dataclass
class RecordingSummary:
    """What `record_demonstration` wrote, for the CLI to print and tests to check."""

    path: Path
    fmt: str
    operator: str
    seed: int
    n_balls: int
    duration: float  # s of recording
    topics: dict[str, tuple[str, int]] = field(default_factory=dict)  # topic -> (type, count)
    phases: list[tuple[str, float, float]] = field(default_factory=list)
    final_mass_g: dict[str, float] = field(default_factory=dict)
    source_xy: tuple[float, float] = (0.0, 0.0)
    target_xy: tuple[float, float] = (0.0, 0.0)

    def lines(self) -> list[str]:
        out = [
            f"bag: {self.path} ({self.fmt}, {self.operator} demonstration, seed {self.seed})",
            f"duration {self.duration:.2f} s, {self.n_balls} balls, source at {np.round(self.source_xy, 3).tolist()} m, "
            f"target at {np.round(self.target_xy, 3).tolist()} m",
            "topics:",
        ]
        for topic, (msgtype, count) in sorted(self.topics.items()):
            rate = count / self.duration if self.duration > 0 else 0.0
            out.append(f"  {topic:28s} {msgtype:30s} {count:6d} msgs  {rate:7.1f} Hz")
        out.append("phases (ground truth): " + ", ".join(f"{p} {a:.2f}-{b:.2f} s" for p, a, b in self.phases))
        out.append("end state (g): " + ", ".join(f"{k} {v:.0f}" for k, v in self.final_mass_g.items()))
        return out


def demo_config(seed: int, *, n_balls: int | None = None, operator: str = "human", base: TwinConfig | None = None,
                shift_containers: bool = True) -> TwinConfig:
    """The cell a seed records: containers moved by up to CONTAINER_SHIFT (unless `shift_containers` is False,
    e.g. when the user placed them), ball count from the seed unless given."""
    base = base or TwinConfig()
    if n_balls is not None:
        base = base.replace(n_balls=n_balls)
    shift = CONTAINER_SHIFT if shift_containers else 0.0
    cfg = base.randomized(seed, container_shift=shift, ball_range=None if n_balls is not None else BALL_COUNT_RANGE)
    return cfg.replace(operator=operator).validate()


def record_demonstration(out: Path, fmt: str = "ros1", *, seed: int = 0, n_balls: int | None = None,
                         operator: str = "human", overwrite: bool = False, base: TwinConfig | None = None,
                         shift_containers: bool = True, progress: bool = True) -> RecordingSummary:
    """Run one demonstration and write it to `out` (a .bag file for ros1, a bag folder for mcap/sqlite3).

    The output appears only when the recording is complete (BagWriter writes to a temporary sibling)."""
    from ..bags.writer import BagWriter, Transform
    from .sim import TwinSim

    cfg = demo_config(seed, n_balls=n_balls, operator=operator, base=base, shift_containers=shift_containers)
    writer = BagWriter(Path(out), fmt, overwrite=overwrite)  # refuses an existing path before any simulation
    plan = make_demo_plan(cfg, seed)
    sim = TwinSim(cfg)
    rng = np.random.default_rng(seed + 104729)
    if operator == "robot":
        from .robot import ArmDriver

        arm = ArmDriver(sim)
        arm.plan_start(*plan.pose_at(0.0))
        hold = arm.hold
    else:
        arm = None
        hold = human_hold(sim, plan)

    sim.reset(seed, hold=hold)
    sim.phase = plan.phase_at(0.0)
    cam = cfg.camera
    K = cam.intrinsics()
    duration = plan.duration + TAIL_TIME
    dt = sim.dt
    n_steps = int(round(duration / dt))
    frame_period = 1.0 / cam.rate
    joint_every = max(int(round(1.0 / (JOINT_STATE_RATE * dt))), 1)
    tf_period = 1.0 / TF_RATE
    counts: dict[str, tuple[str, int]] = {}

    def count(topic: str, msgtype: str) -> None:
        counts[topic] = (msgtype, counts.get(topic, (msgtype, 0))[1] + 1)

    def ns(t: float) -> int:
        return RECORDING_EPOCH_NS + int(round(t * NS_PER_S))

    bar = _progress(int(np.floor(n_steps * dt / frame_period)) + 1, progress, f"recording {Path(out).name}")
    with writer:
        cam_pos, cam_quat = sim.camera_pose()
        static = [Transform(ns(0.0), WORLD_FRAME, frame, tuple(cam_pos), _xyzw(cam_quat)) for frame in (RGB_FRAME, DEPTH_FRAME)]
        writer.write_tf(TOPIC_TF_STATIC, log_ns=ns(0.0), transforms=static)
        count(TOPIC_TF_STATIC, "tf2_msgs/msg/TFMessage")
        next_frame, next_tf = 0.0, 0.0
        joint_names = ["right_s0", "right_s1", "right_e0", "right_e1", "right_w0", "right_w1", "right_w2"]
        for step in range(n_steps + 1):
            t = step * dt
            # a sample due at time T is taken on the physics step whose interval [t, t + dt) contains T, i.e. at or
            # before T: a camera frame is then never later than its nominal time, so a dataset grid at the same rate
            # takes every frame once (a sample 1 ms late would be held over and the next one skipped)
            if next_tf < t + dt - 1e-12:
                tfs = [Transform(ns(t), WORLD_FRAME, name, tuple(p[:3]), _xyzw(p[3:]))
                       for name, p in _ground_truth_frames(sim).items()]
                writer.write_tf(TOPIC_TF, log_ns=ns(t), transforms=tfs)
                count(TOPIC_TF, "tf2_msgs/msg/TFMessage")
                next_tf += tf_period
            if next_frame < t + dt - 1e-12:
                rgb, depth = sim.render_rgbd()
                log_t = t + cam.latency + rng.uniform(-CAMERA_LATENCY_JITTER, CAMERA_LATENCY_JITTER)
                for topic, info_topic, frame, image, encoding in (
                    (TOPIC_RGB, TOPIC_RGB_INFO, RGB_FRAME, rgb, "rgb8"),
                    (TOPIC_DEPTH, TOPIC_DEPTH_INFO, DEPTH_FRAME, depth, "16UC1"),
                ):
                    writer.write_image(topic, log_ns=ns(log_t), stamp_ns=ns(t), frame_id=frame, image=image, encoding=encoding)
                    writer.write_camera_info(info_topic, log_ns=ns(log_t), stamp_ns=ns(t), frame_id=frame,
                                             width=cam.width, height=cam.height, K=K)
                    count(topic, "sensor_msgs/msg/Image")
                    count(info_topic, "sensor_msgs/msg/CameraInfo")
                writer.write_string(TOPIC_PHASE, log_ns=ns(t), text=sim.phase)
                count(TOPIC_PHASE, "std_msgs/msg/String")
                masses = sim.masses().as_dict()
                writer.write_float64_array(TOPIC_MASSES, log_ns=ns(t), values=[masses[k] for k in MASS_NAMES],
                                           label="kg: " + " ".join(MASS_NAMES))
                count(TOPIC_MASSES, "std_msgs/msg/Float64MultiArray")
                next_frame += frame_period
                bar.update(1)
            if arm is not None:
                wrench = sim.wrench()
                writer.write_wrench(TOPIC_WRENCH, log_ns=ns(t + FT_TRANSPORT_DELAY), stamp_ns=ns(t), frame_id=FT_FRAME,
                                    force=wrench[:3], torque=wrench[3:])
                count(TOPIC_WRENCH, "geometry_msgs/msg/WrenchStamped")
                if step % joint_every == 0:
                    q, qd, tau = sim.joint_state()
                    writer.write_joint_state(TOPIC_JOINTS, log_ns=ns(t), stamp_ns=ns(t), names=joint_names,
                                             position=q, velocity=qd, effort=tau)
                    count(TOPIC_JOINTS, "sensor_msgs/msg/JointState")
            if step == n_steps:
                break
            _drive(sim, plan, arm, t)
            import mujoco

            mujoco.mj_step(sim.model, sim.data)
            sim.phase = plan.phase_at(t + dt)
    bar.close()
    sim.close()
    masses = sim.masses().as_dict()
    return RecordingSummary(
        path=Path(out), fmt=fmt, operator=operator, seed=seed, n_balls=cfg.n_balls, duration=n_steps * dt,
        topics=counts, phases=plan.phase_spans(), final_mass_g={k: v * 1000.0 for k, v in masses.items()},
        source_xy=cfg.source.position, target_xy=cfg.target.position,
    )


def human_hold(sim, plan):
    """The `TwinSim.reset` hook for the human hand: put it at the plan's start on the first call, then hold it there."""
    ix = sim.index

    def hold(initial: bool = False) -> None:
        target = plan.hand_target(0.0)
        sim.data.ctrl[ix.hand_actuators] = target
        if initial:
            sim.data.qpos[ix.hand_qpos] = target

    return hold


def _drive(sim, plan, arm, t: float) -> None:
    """Set the actuators for the step starting at time t (the hand's servos, or the arm's loop)."""
    if arm is None:
        sim.data.ctrl[sim.index.hand_actuators] = plan.hand_target(t)
    else:
        arm.command(*plan.pose_at(t))
        arm.physics_step()


def _ground_truth_frames(sim) -> dict[str, np.ndarray]:
    ix = sim.index
    return {
        "source": np.concatenate(sim.body_pose(ix.source_body)),
        "target": np.concatenate(sim.body_pose(ix.target_body)),
        "scoop_tcp": np.concatenate(sim.tcp_pose()),
    }


def _xyzw(quat_wxyz) -> tuple[float, float, float, float]:
    """A quaternion as /tf carries it (x y z w), from the twin's w x y z."""
    return tuple(float(v) for v in wxyz_to_xyzw(quat_wxyz))


def _progress(total_frames: int, enabled: bool, desc: str):
    if not enabled:
        return NullProgress()
    from tqdm import tqdm

    return tqdm(total=total_frames, desc=desc, unit="frame", mininterval=0.5)
