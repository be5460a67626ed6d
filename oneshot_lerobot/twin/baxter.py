"""Baxter's right arm, built from primitive geoms with the kinematics of Rethink's published URDF.

Numbers are those of `baxter_description/urdf/baxter.urdf` (RethinkRobotics/baxter_common, release 1.2.0):
joint origins (xyz, rpy), limits, effort limits and link inertials. Links are capsules between joint origins,
visual only: the arm never touches the bed; the scoop it holds does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

HALF_PI = 1.57079632679


@dataclass(frozen=True)
class JointSpec:
    name: str
    origin_xyz: tuple[float, float, float]
    origin_rpy: tuple[float, float, float]
    lower: float  # rad
    upper: float  # rad
    effort: float  # N m
    velocity: float  # rad/s
    child_mass: float  # kg, of the link this joint moves
    child_com: tuple[float, float, float]  # m, in the child link frame


#: torso -> right_arm_mount (fixed)
ARM_MOUNT_XYZ = (0.024645, -0.219645, 0.118588)
ARM_MOUNT_RPY = (0.0, 0.0, -0.7854)

#: right_s0 .. right_w2 in chain order
BAXTER_RIGHT_ARM: tuple[JointSpec, ...] = (
    JointSpec("s0", (0.055695, 0, 0.011038), (0, 0, 0), -1.70167993878, 1.70167993878, 50.0, 1.5, 5.70044, (0.01783, 0.00086, 0.19127)),
    JointSpec("s1", (0.069, 0, 0.27035), (-HALF_PI, 0, 0), -2.147, 1.047, 100.0, 1.5, 3.22698, (0.06845, 0.00269, -0.00529)),
    JointSpec("e0", (0.102, 0, 0), (HALF_PI, 0, HALF_PI), -3.05417993878, 3.05417993878, 50.0, 1.5, 4.31272, (-0.00276, 0.00132, 0.18086)),
    JointSpec("e1", (0.069, 0, 0.26242), (-HALF_PI, -HALF_PI, 0), -0.05, 2.618, 50.0, 1.5, 2.07206, (0.02611, 0.00159, -0.01117)),
    JointSpec("w0", (0.10359, 0, 0), (HALF_PI, 0, HALF_PI), -3.059, 3.059, 15.0, 4.0, 2.24665, (-0.00168, 0.0046, 0.13952)),
    JointSpec("w1", (0.01, 0, 0.2707), (-HALF_PI, -HALF_PI, 0), -HALF_PI, 2.094, 15.0, 4.0, 1.60979, (0.06041, 0.00697, 0.006)),
    JointSpec("w2", (0.115975, 0, 0), (HALF_PI, 0, HALF_PI), -3.059, 3.059, 15.0, 4.0, 0.35093, (0.00198, 0.00125, 0.01855)),
)

#: right_wrist -> right_hand (fixed), and the hand's own inertial
HAND_XYZ = (0.0, 0.0, 0.11355)
HAND_MASS = 0.19125
HAND_COM = (0.01093, 0.00042, -0.01532)

JOINT_NAMES: tuple[str, ...] = tuple(j.name for j in BAXTER_RIGHT_ARM)
#: a comfortable configuration above the table, used as the null-space posture and the reset pose
HOME_QPOS = np.array([0.0, -0.55, 0.0, 1.25, 0.0, 0.85, 0.0])

LINK_RADIUS = 0.045  # m, visual capsule radius
JOINT_DAMPING = 0.5  # N m s/rad, Baxter's joints are back-drivable but damped
JOINT_ARMATURE = 0.01  # kg m^2, rotor inertia seen at the joint; keeps the light wrist stable at 2 ms


def rpy_to_quat_wxyz(rpy: tuple[float, float, float]) -> list[float]:
    """URDF rpy (fixed-axis roll, pitch, yaw) to a MuJoCo quaternion (w, x, y, z)."""
    x, y, z, w = Rotation.from_euler("xyz", rpy).as_quat()
    return [w, x, y, z]


def add_baxter_right_arm(spec, parent, base_pos, *, material: str | None = None):
    """Add the arm under `parent` (a MjsBody) with the torso at `base_pos`; returns the `right_hand` body.

    Joints are named s0..w2 and each gets a torque motor limited to Baxter's effort limit.
    """
    import mujoco

    torso = parent.add_body(name="torso", pos=list(base_pos))
    torso.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.12, 0.16, 0.2], pos=[-0.05, 0, -0.05],
                   contype=0, conaffinity=0, rgba=[0.55, 0.1, 0.1, 1], group=1)
    body = torso.add_body(name="right_arm_mount", pos=list(ARM_MOUNT_XYZ), quat=rpy_to_quat_wxyz(ARM_MOUNT_RPY))
    chain = list(BAXTER_RIGHT_ARM)
    for i, joint in enumerate(chain):
        body = body.add_body(name=f"link_{joint.name}", pos=list(joint.origin_xyz), quat=rpy_to_quat_wxyz(joint.origin_rpy))
        body.explicitinertial = True
        body.mass = joint.child_mass
        body.ipos = list(joint.child_com)
        inertia = 0.4 * joint.child_mass * LINK_RADIUS**2  # a rough solid-sphere-like spread, enough for dynamics
        body.inertia = [inertia, inertia, inertia]
        body.add_joint(name=joint.name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
                       range=[joint.lower, joint.upper], damping=JOINT_DAMPING, armature=JOINT_ARMATURE)
        next_xyz = chain[i + 1].origin_xyz if i + 1 < len(chain) else HAND_XYZ
        end = np.asarray(next_xyz, dtype=float)
        if np.linalg.norm(end) > 1e-6:
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, *end], size=[LINK_RADIUS * 0.8, 0, 0],
                          contype=0, conaffinity=0, material=material or "", group=1)
        spec.add_actuator(name=f"motor_{joint.name}", target=joint.name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          ctrlrange=[-joint.effort, joint.effort], ctrllimited=True, gear=[1, 0, 0, 0, 0, 0])
    hand = body.add_body(name="right_hand", pos=list(HAND_XYZ))
    hand.explicitinertial = True
    hand.mass = HAND_MASS
    hand.ipos = list(HAND_COM)
    hand.inertia = [2e-4, 2e-4, 2e-4]
    hand.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.03, 0.05, 0.02], pos=[0, 0, -0.02],
                  contype=0, conaffinity=0, rgba=[0.2, 0.2, 0.2, 1], group=1)
    return hand
