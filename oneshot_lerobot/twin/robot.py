"""`ArmDriver`: the arm's low-level loop at physics rate (eq. 2 set-point, eq. 3 torques) on a `TwinSim`.

The policy-level command is a TCP target pose and a wrench target; every physics step the set-point moves
towards the target by the kinematic law and the impedance law turns the set-point into joint torques.
"""

from __future__ import annotations

import numpy as np

from ..errors import OneShotError
from .baxter import HOME_QPOS
from .control import (
    ImpedanceController,
    kinematic_law,
    orientation_error,
    solve_ik_for_task,
    solve_ik_multistart,
)

IK_RANDOM_STARTS = 24
IK_SEED = 12345  # the multi-start IK is deterministic
IK_ACCEPT_ERROR = 1e-3  # m / rad: a start pose the arm cannot reach better than this is refused
SETPOINT_K1 = 0.2  # eq. 2 gain per physics step: the set-point closes 20% of its error each 2 ms


class UnreachablePose(OneShotError, ValueError):
    """The arm cannot put the TCP at the requested pose."""


class ArmDriver:
    def __init__(self, sim) -> None:
        if sim.cfg.operator != "robot":
            raise ValueError("ArmDriver needs a twin built with operator='robot'")
        self.sim = sim
        ix = sim.index
        model = sim.model
        # limits as the model has them (Baxter's by default; a user's MJCF arm brings its own)
        joint_ids = model.dof_jntid[ix.arm_dof]
        self.lower = model.jnt_range[joint_ids, 0].copy()
        self.upper = model.jnt_range[joint_ids, 1].copy()
        unlimited = ~model.jnt_limited[joint_ids].astype(bool)
        self.lower[unlimited], self.upper[unlimited] = -np.pi, np.pi
        self.effort = np.abs(model.actuator_ctrlrange[ix.arm_actuators, 1]).copy()
        rng = np.random.default_rng(IK_SEED)
        home = np.clip(HOME_QPOS, self.lower, self.upper)
        mid, half = (self.upper + self.lower) / 2, (self.upper - self.lower) / 2
        self._starts = [home] + [mid + rng.uniform(-0.8, 0.8, len(mid)) * half for _ in range(IK_RANDOM_STARTS)]
        self._home = home
        self.controller = ImpedanceController(sim.model, sim.data, ix.tcp_site, ix.arm_qpos, ix.arm_dof,
                                              self.effort, home.copy())
        self.q_start = home.copy()
        self.setpoint = (np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
        self.target = self.setpoint
        self.wrench = np.zeros(6)
        self._zero6 = np.zeros(6)
        acts = np.asarray(ix.arm_actuators)
        self._actuators = slice(int(acts[0]), int(acts[0]) + len(acts)) if np.array_equal(acts, np.arange(acts[0], acts[0] + len(acts))) else acts
        self.torque_slice = self._actuators  # where the arm's joint torques are in data.ctrl (for effort)

    def plan_start(self, pos: np.ndarray, quat: np.ndarray,
                   via: list[tuple[np.ndarray, np.ndarray]] | None = None) -> np.ndarray:
        """Joint configuration that puts the TCP at (pos, quat); becomes the null-space posture.

        With `via` (poses the task will visit, e.g. digging in one container and pouring over another), the
        start is chosen so that all of them stay reachable without crossing a joint limit."""
        import mujoco

        sim = self.sim
        ix = sim.index
        scratch = mujoco.MjData(sim.model)
        if via:
            q, err = solve_ik_for_task(sim.model, scratch, ix.tcp_site, ix.arm_qpos, ix.arm_dof, np.asarray(pos),
                                       np.asarray(quat), self._starts, self.lower, self.upper, via,
                                       posture=self._home)
        else:
            q, err = solve_ik_multistart(sim.model, scratch, ix.tcp_site, ix.arm_qpos, ix.arm_dof, np.asarray(pos),
                                         np.asarray(quat), self._starts, self.lower, self.upper, posture=self._home)
        if err > IK_ACCEPT_ERROR:
            raise UnreachablePose(f"TCP pose {np.round(pos, 3).tolist()} is out of the arm's reach (IK error {err:.3f})")
        self.q_start = q
        self.controller.posture = q.copy()
        self.setpoint = (np.asarray(pos, float).copy(), np.asarray(quat, float).copy())
        self.target = self.setpoint
        self.wrench = np.zeros(6)
        self.controller.forget_dynamics()
        return q

    def get_state(self) -> dict:
        """The driver's Python state (start configuration, set-point, target, wrench, the controller's caches)."""
        return {"q_start": self.q_start.copy(), "setpoint": tuple(np.copy(v) for v in self.setpoint),
                "target": tuple(np.copy(v) for v in self.target), "wrench": np.copy(self.wrench),
                "controller": self.controller.get_state()}

    def set_state(self, state: dict) -> None:
        self.q_start = state["q_start"].copy()
        self.setpoint = tuple(np.copy(v) for v in state["setpoint"])
        self.target = tuple(np.copy(v) for v in state["target"])
        self.wrench = np.copy(state["wrench"])
        self.controller.set_state(state["controller"])

    def hold(self, initial: bool = False) -> None:
        """The `TwinSim.reset` hook: on the first call put the arm at the start configuration, then hold it."""
        ix = self.sim.index
        if initial:
            self.sim.data.qpos[ix.arm_qpos] = self.q_start
            self.sim.data.qvel[ix.arm_dof] = 0.0
            return
        self.sim.data.ctrl[ix.arm_actuators] = self.controller.torques(*self.setpoint, self._zero6)

    def command(self, pos: np.ndarray, quat: np.ndarray, wrench: np.ndarray | None = None) -> None:
        """New policy-level target: TCP pose (world) and desired wrench F_d (world, N and N m)."""
        q = np.asarray(quat, dtype=float)
        self.target = (np.asarray(pos, dtype=float), q / np.linalg.norm(q))
        self.wrench = self._zero6 if wrench is None else np.asarray(wrench, dtype=float)

    def physics_step(self) -> None:
        """Set the joint torques for the next physics step (does not step)."""
        sim = self.sim
        pos, quat = self.setpoint
        err = np.concatenate([self.target[0] - pos, orientation_error(self.target[1], quat)])
        new_pos, new_quat, step = kinematic_law(pos, quat, err, None, dt=sim.dt, k1=SETPOINT_K1)
        self.setpoint = (new_pos, new_quat)
        sim.data.ctrl[self._actuators] = self.controller.torques(new_pos, new_quat, self.wrench, step / sim.dt)
