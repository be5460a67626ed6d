"""Low-level control laws of the paper, run at physics rate.

- Eq. 2, the kinematic law: x_{t+1} = x_t + k1 (f + k2 df), with f the pose error to the desired pose. It moves the
  commanded set-point towards the skill's target smoothly (speed-limited), so a jump in the policy's action never
  becomes a jump in torque.
- Eq. 3, the impedance law: tau = J^T F_d + J^T Lambda (K_p e - K_d v) + gravity/Coriolis compensation, with a
  null-space posture term for the 7th DoF. F_d is the commanded end-effector wrench (force skills), e the pose
  error to the set-point, Lambda the operational-space inertia so gains mean the same thing in every posture.

Poses are (position (3,), quaternion w,x,y,z (4,)) in the world frame, SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# eq. 2 gains: k1 is the fraction of the remaining error closed per physics step, k2 the derivative weight (s)
KINEMATIC_K1 = 0.02
KINEMATIC_K2 = 0.0
MAX_SETPOINT_SPEED = 0.6  # m/s, the set-point never runs faster than this
MAX_SETPOINT_ANGULAR_SPEED = 4.0  # rad/s

# eq. 3 gains (per axis): operational-space stiffness and damping ratio
IMPEDANCE_KP_POS = 1500.0  # 1/s^2 (acceleration per metre of error, the OSC form): stiff enough to drag
# a scoop through a steel-ball bed and to track a pour (400 left 8-12 mm and 8 deg behind in the bed)
IMPEDANCE_KP_ROT = 800.0  # 1/s^2
IMPEDANCE_DAMPING_RATIO = 1.0
NULLSPACE_KP = 20.0  # 1/s^2 towards the posture
NULLSPACE_DAMPING_RATIO = 1.0
DYNAMICS_UPDATE_STEPS = 5  # physics steps between refreshes of Lambda and the null-space projector (10 ms)
LAMBDA_DAMPING = 1e-4  # regularizes (J M^-1 J^T)^-1 near singularities
IK_DAMPING = 1e-3
IK_MAX_ITERATIONS = 300
IK_TOLERANCE = 1e-5  # m and rad
VIA_ACCEPT_ERROR = 1e-3  # m / rad: a via pose reached worse than this counts as out of reach from that start


def orientation_error(q_target: np.ndarray, q_current: np.ndarray, out: np.ndarray | None = None,
                      scratch: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Rotation vector (rad, world frame) taking q_current onto q_target, the short way round: the same quantity as
    `geometry.rotation_error` (equal to ~1e-15, a test checks), computed with MuJoCo's own quaternion routines into
    preallocated buffers. Why a second implementation: this runs in the 500 Hz impedance loop, where it is ~3x
    faster than the numpy one (3.7 vs 12.2 us a call), and it keeps the twin's trajectories bit-identical to the
    ones every figure so far was measured on (granular beds amplify last-bit differences into other outcomes)."""
    import mujoco

    neg, dq = scratch if scratch is not None else (np.empty(4), np.empty(4))
    out = np.empty(3) if out is None else out
    mujoco.mju_negQuat(neg, q_current)
    mujoco.mju_mulQuat(dq, q_target, neg)
    mujoco.mju_quat2Vel(out, dq, 1.0)
    return out


def kinematic_law(pos: np.ndarray, quat: np.ndarray, f: np.ndarray, df: np.ndarray | None, *, dt: float,
                  k1: float = KINEMATIC_K1, k2: float = KINEMATIC_K2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Paper eq. 2 on a pose: step = k1 (f + k2 df), f = (position error, world rotation-vector error), with the
    step's linear and angular speed capped at MAX_SETPOINT_SPEED / MAX_SETPOINT_ANGULAR_SPEED.

    Returns (next position, next quaternion, the step as a 6-vector twist * dt)."""
    import mujoco

    step = k1 * f if (df is None or k2 == 0.0) else k1 * (f + k2 * df)
    lin, ang = step[:3], step[3:]
    lin_cap, ang_cap = MAX_SETPOINT_SPEED * dt, MAX_SETPOINT_ANGULAR_SPEED * dt
    n = math.sqrt(lin @ lin)
    if n > lin_cap:
        lin *= lin_cap / n
    angle = math.sqrt(ang @ ang)
    if angle > ang_cap:
        ang *= ang_cap / angle
        angle = ang_cap
    new_quat = np.empty(4)
    if angle > 1e-12:
        rot = np.empty(4)
        mujoco.mju_axisAngle2Quat(rot, ang / angle, angle)
        mujoco.mju_mulQuat(new_quat, rot, quat)
        mujoco.mju_normalize4(new_quat)
    else:
        new_quat[:] = quat
    return pos + lin, new_quat, step


@dataclass
class ImpedanceController:
    """Eq. 3 for the arm's 7 joints, driving the TCP site. One instance per model; `torques` is the hot path."""

    model: object
    data: object
    site: int
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    effort_limit: np.ndarray
    posture: np.ndarray
    kp: np.ndarray = field(default_factory=lambda: np.array([IMPEDANCE_KP_POS] * 3 + [IMPEDANCE_KP_ROT] * 3))

    def __post_init__(self) -> None:
        self.kd = 2.0 * IMPEDANCE_DAMPING_RATIO * np.sqrt(self.kp)
        self.kd_null = 2.0 * NULLSPACE_DAMPING_RATIO * np.sqrt(NULLSPACE_KP)
        nv = self.model.nv
        self._jac_full = np.zeros((6, nv))  # rows 0-2 translational, 3-5 rotational (mj_jacSite writes views)
        self._dofs = np.asarray(self.dof_adr)
        lo, n = int(self._dofs[0]), len(self._dofs)
        # the arm's dofs are one contiguous chain: slicing (a view) instead of fancy indexing (a copy)
        self._dof_slice = slice(lo, lo + n) if np.array_equal(self._dofs, np.arange(lo, lo + n)) else self._dofs
        self._qpos_slice = self.qpos_adr
        self._eye = np.eye(n)
        self._reg = LAMBDA_DAMPING * np.eye(6)
        self._site_quat = np.zeros(4)
        self._rot_scratch = (np.zeros(4), np.zeros(4))
        self._rot_err = np.zeros(3)
        self._inertia = ArmInertia(self.model, self._dofs)
        self._steps_since_dynamics = DYNAMICS_UPDATE_STEPS  # forces an update on the first call
        self._lam = np.eye(6)
        self._null_m = np.zeros((n, n))

    # the Python state `torques` carries from one physics step to the next (the rest is scratch or constant)
    STATE_FIELDS = ("posture", "_steps_since_dynamics", "_lam", "_null_m")

    def get_state(self) -> dict:
        """What a saved twin state needs of this controller: the posture and the cached dynamics (refreshed every
        DYNAMICS_UPDATE_STEPS steps, so the next steps depend on when and where they were last computed)."""
        return {name: np.copy(getattr(self, name)) if isinstance(getattr(self, name), np.ndarray)
                else getattr(self, name) for name in self.STATE_FIELDS}

    def set_state(self, state: dict) -> None:
        for name in self.STATE_FIELDS:
            value = state[name]
            setattr(self, name, np.copy(value) if isinstance(value, np.ndarray) else value)

    def forget_dynamics(self) -> None:
        """Refresh Lambda and the projector at the next call, whatever ran before (an episode's start does not
        depend on the one before it)."""
        self._steps_since_dynamics = DYNAMICS_UPDATE_STEPS

    def site_pose(self) -> tuple[np.ndarray, np.ndarray]:
        import mujoco

        mujoco.mju_mat2Quat(self._site_quat, self.data.site_xmat[self.site])
        return self.data.site_xpos[self.site].copy(), self._site_quat.copy()

    def _update_dynamics(self, jac: np.ndarray) -> None:
        """Operational-space inertia Lambda and the posture projector N M, from the current configuration.

        They change with the arm's posture, slowly next to the 2 ms step, so they are refreshed every
        DYNAMICS_UPDATE_STEPS steps; the Jacobian itself is fresh every step."""
        m_arm = self._inertia.block(self.data)
        m_inv = np.linalg.inv(m_arm)
        m_inv_jt = m_inv @ jac.T
        self._lam = np.linalg.inv(jac @ m_inv_jt + self._reg)
        jbar = m_inv_jt @ self._lam
        self._null_m = (self._eye - jac.T @ jbar.T) @ m_arm

    def torques(self, target_pos: np.ndarray, target_quat: np.ndarray, wrench: np.ndarray,
                target_vel: np.ndarray | None = None) -> np.ndarray:
        """Joint torques (N m) for the current state: eq. 3 plus compensation, clipped to the effort limits.

        `wrench` is F_d (N, N m, world frame) and `target_vel` the set-point's twist (m/s, rad/s), which the
        damping term tracks instead of zero so a moving set-point is followed without lag."""
        import mujoco

        m, d = self.model, self.data
        full = self._jac_full
        mujoco.mj_jacSite(m, d, full[:3], full[3:], self.site)
        jac = full[:, self._dof_slice]
        qvel = d.qvel[self._dof_slice]
        mujoco.mju_mat2Quat(self._site_quat, d.site_xmat[self.site])
        # rotation error in the world frame: target * current^-1 as a rotation vector
        rot = orientation_error(target_quat, self._site_quat, self._rot_err, self._rot_scratch)
        err = np.concatenate([target_pos - d.site_xpos[self.site], rot])
        self._steps_since_dynamics += 1
        if self._steps_since_dynamics >= DYNAMICS_UPDATE_STEPS:
            self._update_dynamics(jac)
            self._steps_since_dynamics = 0
        vel = jac @ qvel
        if target_vel is not None:
            vel -= target_vel
        tau = jac.T @ (self._lam @ (self.kp * err - self.kd * vel) + wrench)
        # null space: posture, projected so it does not disturb the TCP (dynamically consistent projector)
        tau += self._null_m @ (NULLSPACE_KP * (self.posture - d.qpos[self._qpos_slice]) - self.kd_null * qvel)
        tau += d.qfrc_bias[self._dof_slice]
        return np.clip(tau, -self.effort_limit, self.effort_limit, out=tau)


class ArmInertia:
    """Reads the arm's block of the joint-space inertia matrix straight from MuJoCo's sparse (CSR, lower
    triangle) storage `data.M`; the index map is built once, so each read is one fancy-indexing gather."""

    def __init__(self, model, dofs: np.ndarray) -> None:
        where = {int(dof): k for k, dof in enumerate(dofs)}
        rows, cols, adrs = [], [], []
        for dof in dofs:
            start = model.M_rowadr[dof]
            for adr in range(start, start + model.M_rownnz[dof]):
                col = int(model.M_colind[adr])
                if col in where:
                    rows.append(where[int(dof)])
                    cols.append(where[col])
                    adrs.append(adr)
        self._rows, self._cols, self._adrs = np.array(rows), np.array(cols), np.array(adrs)
        self._n = len(dofs)

    def block(self, data) -> np.ndarray:
        out = np.zeros((self._n, self._n))
        values = data.M[self._adrs]
        out[self._rows, self._cols] = values
        out[self._cols, self._rows] = values
        return out


def solve_ik(model, data, site: int, qpos_adr: np.ndarray, dof_adr: np.ndarray, target_pos: np.ndarray,
             target_quat: np.ndarray, q_init: np.ndarray, lower: np.ndarray, upper: np.ndarray,
             posture: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Damped least-squares IK for the site; returns (q, final error norm). Leaves data at the solution."""
    import mujoco

    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    q = q_init.copy()
    quat = np.zeros(4)
    err_norm = np.inf
    for _ in range(IK_MAX_ITERATIONS):
        data.qpos[qpos_adr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mju_mat2Quat(quat, data.site_xmat[site])
        err = np.concatenate([target_pos - data.site_xpos[site], orientation_error(target_quat, quat)])
        err_norm = float(np.linalg.norm(err))
        if err_norm < IK_TOLERANCE:
            break
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        jac = np.vstack([jacp[:, dof_adr], jacr[:, dof_adr]])
        dq = jac.T @ np.linalg.solve(jac @ jac.T + IK_DAMPING * np.eye(6), err)
        if posture is not None:
            null = np.eye(len(q)) - np.linalg.pinv(jac) @ jac
            dq += null @ (0.1 * (posture - q))
        q = np.clip(q + dq, lower, upper)
    return q, err_norm


def joint_margin(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Smallest distance to a joint limit, as a fraction of that joint's range (0 = at a limit, 0.5 = centred)."""
    return float(np.min(np.minimum(q - lower, upper - q) / (upper - lower)))


def solve_ik_multistart(model, data, site: int, qpos_adr: np.ndarray, dof_adr: np.ndarray, target_pos: np.ndarray,
                        target_quat: np.ndarray, starts: list[np.ndarray], lower: np.ndarray, upper: np.ndarray,
                        posture: np.ndarray | None = None, score=None) -> tuple[np.ndarray, float]:
    """`solve_ik` from several initial configurations. Among the solutions that converge, the one with the highest
    `score(q)` wins (default: the farthest from its joint limits, room to move is what the skills after it need);
    if none converges, the closest."""
    score = score or (lambda q: joint_margin(q, lower, upper))
    solutions = []
    for q0 in starts:
        q, err = solve_ik(model, data, site, qpos_adr, dof_adr, target_pos, target_quat, q0, lower, upper, posture)
        solutions.append((q, err))
    converged = [(q, e) for q, e in solutions if e < IK_TOLERANCE * 10]
    if converged:
        best_q, best_err = max(converged, key=lambda qe: score(qe[0]))
    else:
        best_q, best_err = min(solutions, key=lambda qe: qe[1])
    data.qpos[qpos_adr] = best_q
    return best_q, best_err


def solve_ik_for_task(model, data, site: int, qpos_adr: np.ndarray, dof_adr: np.ndarray, target_pos: np.ndarray,
                      target_quat: np.ndarray, starts: list[np.ndarray], lower: np.ndarray, upper: np.ndarray,
                      via: list[tuple[np.ndarray, np.ndarray]], posture: np.ndarray | None = None
                      ) -> tuple[np.ndarray, float]:
    """A start configuration for (target_pos, target_quat) from which every `via` pose is reached by a short
    joint-space continuation that stays clear of the joint limits.

    The impedance law follows the TCP and pulls the redundant joint towards the start posture; a start whose
    wrist must cross a limit to pour would flip the arm half-way through the task. So each converged start
    solution is scored by the smallest joint margin over itself and its continuations to the via poses."""

    def task_score(q: np.ndarray) -> float:
        score = joint_margin(q, lower, upper)
        for pos, quat in via:
            qv, err = solve_ik(model, data, site, qpos_adr, dof_adr, np.asarray(pos), np.asarray(quat), q, lower,
                               upper, posture=q)
            reach_penalty = 0.0 if err < VIA_ACCEPT_ERROR else 1.0
            score = min(score, joint_margin(qv, lower, upper) - reach_penalty)
        return score

    return solve_ik_multistart(model, data, site, qpos_adr, dof_adr, target_pos, target_quat, starts, lower, upper,
                               posture, score=task_score)
