"""Small pose helpers: poses are [x, y, z, qx, qy, qz, qw] (scipy's quaternion order), transforms 4x4."""

from __future__ import annotations

import numpy as np


def quat_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.asarray(q_xyzw, dtype=float)).as_matrix()


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Quaternion [x, y, z, w] with w >= 0."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat()
    return np.where(q[..., 3:4] < 0, -q, q)


def canonical(q: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) with w >= 0."""
    q = np.asarray(q, dtype=float)
    return np.where(q[..., 3:4] < 0, -q, q)


def rotation_angle_deg(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """Angle (deg) of the rotation between quaternions (..., 4) [x, y, z, w]."""
    a = np.asarray(q_a, dtype=float)
    b = np.asarray(q_b, dtype=float)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    dot = np.clip(np.abs(np.sum(a * b, axis=-1)), 0.0, 1.0)
    return np.degrees(2.0 * np.arccos(dot))


def slerp(q0: np.ndarray, q1: np.ndarray, s: float | np.ndarray) -> np.ndarray:
    """Spherical interpolation between two quaternions at fraction(s) s in [0, 1]."""
    q0 = np.asarray(q0, dtype=float) / np.linalg.norm(q0)
    q1 = np.asarray(q1, dtype=float) / np.linalg.norm(q1)
    if np.dot(q0, q1) < 0:
        q1 = -q1
    s = np.atleast_1d(np.asarray(s, dtype=float))[:, None]
    dot = float(np.clip(np.dot(q0, q1), -1.0, 1.0))
    theta = np.arccos(dot)
    if theta < 1e-6:
        out = (1 - s) * q0 + s * q1
    else:
        out = (np.sin((1 - s) * theta) * q0 + np.sin(s * theta) * q1) / np.sin(theta)
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return canonical(out)


def transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def pose_from_matrix(T: np.ndarray) -> np.ndarray:
    return np.concatenate([T[:3, 3], matrix_to_quat(T[:3, :3])])


def matrix_from_pose(pose: np.ndarray) -> np.ndarray:
    p = np.asarray(pose, dtype=float)
    return transform(quat_to_matrix(p[3:7]), p[:3])


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation matrix taking unit vector a onto unit vector b."""
    a = np.asarray(a, dtype=float) / np.linalg.norm(a)
    b = np.asarray(b, dtype=float) / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx * ((1 - c) / s**2)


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
