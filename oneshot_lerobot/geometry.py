"""Rotations, poses and frames: the project's one convention, and the conversions at its edges.

Convention (everywhere inside the project):
- a quaternion is a numpy array **(w, x, y, z)**, unit norm: as the twin's state and action vectors carry it
  (`tcp.qw tcp.qx tcp.qy tcp.qz`) and as MuJoCo stores it;
- a position is metres in the frame the caller names (the world frame unless said otherwise);
- a rotation vector is axis * angle (rad); a transform is a 4x4 homogeneous matrix.

At the edges, ROS messages, `/tf`, scipy and the datasets' pose columns (`ground_truth.*_pose`, tracked poses) write
a pose as the 7-vector **(x, y, z, qx, qy, qz, qw)**: `pose_from_xyzw` / `pose_to_xyzw` / `xyzw_to_wxyz` convert,
and the `*_xyzw` helpers below work on that storage form directly, so no module keeps a private convention.

Plain numpy on purpose: the skills call these at 30 Hz per env and the twin's controller at 500 Hz.
"""

from __future__ import annotations

import math

import numpy as np

IDENTITY_QUAT = np.array([1.0, 0.0, 0.0, 0.0])  # (w, x, y, z)
QUAT_MIN_NORM = 1e-9  # a quaternion shorter than this is no rotation (bad data), not a rotation to normalise
_SMALL_ANGLE = 1e-12  # rad: below this a rotation vector is the identity
_SLERP_LINEAR_DOT = 0.9995  # cos of the angle under which slerp falls back to a normalised lerp


# ---------------------------------------------------------------- quaternions (w, x, y, z)
def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b (apply b, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion)."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_normalize(q: np.ndarray) -> np.ndarray | None:
    """q / |q|, or None when q is no rotation (zero or non-finite)."""
    q = np.asarray(q, dtype=float)
    norm = float(np.linalg.norm(q))
    if not math.isfinite(norm) or norm < QUAT_MIN_NORM:
        return None
    return q / norm


def quat_canonical(q: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) with w >= 0 (q and -q are one rotation)."""
    q = np.asarray(q, dtype=float)
    return np.where(q[..., 0:1] < 0, -q, q)


def quat_from_rotvec(v: np.ndarray) -> np.ndarray:
    """Quaternion of the rotation vector v (rad)."""
    angle = float(np.linalg.norm(v))
    if angle < _SMALL_ANGLE:
        return IDENTITY_QUAT.copy()
    axis = np.asarray(v, dtype=float) / angle
    return np.concatenate([[math.cos(angle / 2.0)], math.sin(angle / 2.0) * axis])


def rotvec_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of q, the short way round."""
    q = np.asarray(q, dtype=float)
    if q[0] < 0:
        q = -q
    s = math.sqrt(float(q[1:] @ q[1:]))
    if s < _SMALL_ANGLE:
        return np.zeros(3)
    angle = 2.0 * math.atan2(s, q[0])
    return q[1:] * (angle / s)


def rotation_error(q_target: np.ndarray, q_current: np.ndarray) -> np.ndarray:
    """World-frame rotation vector (rad) taking q_current onto q_target, the short way round."""
    return rotvec_from_quat(quat_mul(q_target, quat_conj(q_current)))


def rotation_angle(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """Angle (rad) of the rotation between quaternions (..., 4) of the same order (either order works)."""
    a = np.asarray(q_a, dtype=float)
    b = np.asarray(q_b, dtype=float)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    dot = np.clip(np.abs(np.sum(a * b, axis=-1)), 0.0, 1.0)
    return 2.0 * np.arccos(dot)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """v rotated by the unit quaternion q (v' = v + 2w (u x v) + 2 u x (u x v), u = q.xyz)."""
    w, u = q[0], np.asarray(q[1:], dtype=float)
    t = 2.0 * np.cross(u, v)
    return np.asarray(v, dtype=float) + w * t + np.cross(u, t)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of the unit quaternion q."""
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix (scipy's robust conversion)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat()
    return quat_canonical(np.array([w, x, y, z]))


def slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    """Spherical interpolation from q0 (s = 0) to q1 (s = 1), the short way round."""
    d = float(q0 @ q1)
    if d < 0:
        q1, d = -q1, -d
    if d > _SLERP_LINEAR_DOT:
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(d)
    return (math.sin((1 - s) * theta) * q0 + math.sin(s * theta) * q1) / math.sin(theta)


def yaw_pitch_quat(yaw: float, pitch: float) -> np.ndarray:
    """Quaternion of Rz(yaw) Ry(pitch): the scoop's heading on the table and its nose-down tilt."""
    cz, sz = math.cos(yaw / 2), math.sin(yaw / 2)
    cy, sy = math.cos(pitch / 2), math.sin(pitch / 2)
    return np.array([cz * cy, -sz * sy, cz * sy, sz * cy])


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion of Rz(yaw)."""
    return np.array([math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)])


def yaw_of(q: np.ndarray) -> float:
    """Heading (rad) of a frame's x axis in the world's x-y plane."""
    m = quat_to_matrix(q)
    return math.atan2(m[1, 0], m[0, 0])


# ---------------------------------------------------------------- the storage edge: (x, y, z, qx, qy, qz, qw)
def xyzw_to_wxyz(q_xyzw: np.ndarray) -> np.ndarray:
    """(..., 4) x y z w (ROS, scipy) -> w x y z."""
    q = np.asarray(q_xyzw, dtype=float)
    return q[..., [3, 0, 1, 2]]


def wxyz_to_xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """(..., 4) w x y z -> x y z w (ROS, scipy)."""
    q = np.asarray(q_wxyz, dtype=float)
    return q[..., [1, 2, 3, 0]]


def pose_from_xyzw(poses: np.ndarray, *, continuous: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(n, 7) x y z qx qy qz qw -> positions (n, 3) and unit quaternions (n, 4) w x y z; `continuous` flips signs
    so consecutive quaternions stay on one hemisphere (a trajectory interpolates without a spin)."""
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    quats = xyzw_to_wxyz(poses[:, 3:7]).copy()
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    if continuous:
        for i in range(1, len(quats)):
            if quats[i] @ quats[i - 1] < 0:
                quats[i] = -quats[i]
    return poses[:, :3].copy(), quats


def pose_to_xyzw(position: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
    """Position (3,) + quaternion w x y z (4,) -> (7,) x y z qx qy qz qw."""
    return np.concatenate([np.asarray(position, dtype=float), wxyz_to_xyzw(quat_wxyz)])


def matrix_from_pose_xyzw(pose: np.ndarray) -> np.ndarray:
    """4x4 transform of a (7,) x y z qx qy qz qw pose."""
    p = np.asarray(pose, dtype=float)
    return transform(quat_to_matrix(xyzw_to_wxyz(p[3:7])), p[:3])


def pose_xyzw_from_matrix(T: np.ndarray) -> np.ndarray:
    """(7,) x y z qx qy qz qw (qw >= 0) of a 4x4 transform."""
    return pose_to_xyzw(T[:3, 3], matrix_to_quat(T[:3, :3]))


def compose_xyzw(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose b (expressed in the frame of a) composed onto a: T_a T_b, both (7,) x y z qx qy qz qw."""
    qa, qb = xyzw_to_wxyz(a[3:7]), xyzw_to_wxyz(b[3:7])
    return pose_to_xyzw(np.asarray(a[:3], dtype=float) + quat_rotate(qa, b[:3]), quat_mul(qa, qb))


def invert_xyzw(pose: np.ndarray) -> np.ndarray:
    """The inverse transform of a (7,) x y z qx qy qz qw pose."""
    q_inv = quat_conj(xyzw_to_wxyz(pose[3:7]))
    return pose_to_xyzw(-quat_rotate(q_inv, pose[:3]), q_inv)


# ---------------------------------------------------------------- matrices and point sets
def transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform of rotation R and translation t."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation matrix taking unit vector a onto unit vector b."""
    a = np.asarray(a, dtype=float) / np.linalg.norm(a)
    b = np.asarray(b, dtype=float) / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    s = float(np.linalg.norm(v))
    if s < _SMALL_ANGLE:
        if c > 0:
            return np.eye(3)
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx * ((1 - c) / s**2)


def look_at_quat(position: np.ndarray, look_at: np.ndarray) -> np.ndarray:
    """Orientation (w x y z) of a camera at `position` looking at `look_at`, image-up towards world +z, in MuJoCo's
    camera convention (the camera looks along its -z axis, x to the right of the image, y up)."""
    forward = np.asarray(look_at, float) - np.asarray(position, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-9:  # looking straight down: image-up is world +y
        right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return matrix_to_quat(np.column_stack([right, up, -forward]))


def kabsch(model: np.ndarray, measured: np.ndarray, weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) minimizing sum w |R model_i + t - measured_i|^2 (proper rotation)."""
    P = np.asarray(model, dtype=float)
    Q = np.asarray(measured, dtype=float)
    w = np.ones(len(P)) if weights is None else np.asarray(weights, dtype=float)
    w = w / w.sum()
    pc = (w[:, None] * P).sum(0)
    qc = (w[:, None] * Q).sum(0)
    H = ((P - pc) * w[:, None]).T @ (Q - qc)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, qc - R @ pc


# ---------------------------------------------------------------- time profiles of a motion
def min_jerk(tau: float) -> float:
    """Minimum-jerk profile s(tau) on [0, 1]: zero velocity and acceleration at both ends (the human-like profile
    the demonstrator moves along and the skills re-time with)."""
    tau = min(max(tau, 0.0), 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
