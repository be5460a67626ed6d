"""Payload mass from the wrist force/torque sensor.

MuJoCo's force/torque sensors on a site read everything distal to it: the scoop's own weight plus whatever the balls
in it push with. At a static hold the sensor reads, in the world frame, +(m_tool + m_payload) g z (the support the
wrist gives). Subtracting the tool's own weight in its current pose leaves the payload, as on the real cell where the
tool is weighed once, empty, and then compensated in every pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import GRAVITY

UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class PayloadEstimator:
    """Tool model for gravity compensation: mass (kg) and centre of mass (m) in the sensor frame."""

    tool_mass: float
    tool_com: np.ndarray

    @staticmethod
    def for_sim(sim) -> PayloadEstimator:
        """The scoop's mass and centre of mass, as a calibration run on the empty tool would find them."""
        model, data, ix = sim.model, sim.data, sim.index
        import mujoco

        mujoco.mj_forward(model, data)
        rot = data.site_xmat[ix.ft_site].reshape(3, 3)
        com_world = data.subtree_com[ix.scoop_body]
        com_sensor = rot.T @ (com_world - data.site_xpos[ix.ft_site])
        return PayloadEstimator(float(model.body_subtreemass[ix.scoop_body]), com_sensor)

    def tool_wrench(self, world_from_sensor: np.ndarray) -> np.ndarray:
        """What the sensor reads (sensor frame) for the empty tool at rest in this orientation."""
        force = world_from_sensor.T @ (self.tool_mass * GRAVITY * UP)
        return np.concatenate([force, np.cross(self.tool_com, force)])

    def payload_wrench(self, wrench: np.ndarray, world_from_sensor: np.ndarray) -> np.ndarray:
        """The reading minus the tool's own weight (sensor frame)."""
        return np.asarray(wrench, dtype=float) - self.tool_wrench(world_from_sensor)

    def mass(self, wrench: np.ndarray, world_from_sensor: np.ndarray) -> float:
        """Payload mass in kg (the vertical part of the compensated force over g; never negative)."""
        force_world = world_from_sensor @ self.payload_wrench(wrench, world_from_sensor)[:3]
        return max(float(force_world @ UP) / GRAVITY, 0.0)
