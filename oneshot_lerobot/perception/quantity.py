"""What the person carried, as the robot sees it in the demonstration's depth: the goal state s* of self-evaluation.

The paper's self-evaluation moves the robot "closer to the demonstrated task"; for scooping that is the quantity the
person moved. The robot never weighed the person's scoop (a human demonstration has no wrist F/T), so it counts
what it sees arrive in the target container:

1. the target container's pose comes from the tracked poses (`oneshot learn`), its inner footprint from the object
   database; every depth pixel is back-projected into the container's frame (z up from the inner floor);
2. in the frames after the pour (the last POST_POUR_FRAMES of the episode, every FRAME_STRIDE-th), the pixels
   inside the footprint whose height lies between BALL_TOP_MIN_FRACTION ball diameters and TOOL_MIN_HEIGHT are the
   tops of balls on the floor; their 4-connected blobs of at least MIN_BLOB_PX pixels are counted, one ball each;
3. part of the floor is hidden (by the near wall, and by the tool hovering over the container after the pour): the
   share of the footprint visible at ball-top height is measured against the frame itself (a probe point is visible
   when the depth along its pixel's ray reaches it), and the count is divided by it;
4. the median over the frames, times the medium's grain mass, is the estimate.

Plain numpy + OpenCV on the dataset's `observation.depth.*` frames; never the dataset's ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import OneShotError
from ..geometry import pose_from_xyzw, quat_to_matrix

POST_POUR_FRAMES = 30  # frames at the episode's end looked at (1 s at 30 Hz): the balls have settled
FRAME_STRIDE = 3
BALL_TOP_MIN_FRACTION = 0.7  # a pixel at least this share of a ball diameter above the floor is a ball's top
TOOL_MIN_HEIGHT = 0.03  # m above the floor: higher returns are the tool or the hand, not balls on the floor
MIN_BLOB_PX = 4  # smaller blobs are noise or the sliver of a ball the wall hides
FOOTPRINT_MARGIN = 0.002  # m kept from the inner walls
VISIBILITY_GRID = (60, 45)  # probe points along the footprint's length and width
VISIBILITY_SLACK = 0.012  # m: a probe point counts as visible when the depth reaches to within this of it
SURFACE_FRAMES = 3  # frames at the start averaged for the bed's surface height
MM_PER_M = 1000.0


class QuantityError(OneShotError, ValueError):
    """The demonstration's depth cannot give the carried quantity (no frames, the container never seen)."""


@dataclass(frozen=True)
class Medium:
    """The granular medium: one grain's radius (m) and mass (kg)."""

    grain_radius_m: float
    grain_mass_kg: float

    @classmethod
    def steel_balls(cls, radius_m: float = 0.005, density: float = 7850.0) -> Medium:
        return cls(radius_m, density * 4.0 / 3.0 * math.pi * radius_m ** 3)


DEFAULT_MEDIUM = Medium.steel_balls()


@dataclass(frozen=True)
class CarriedEstimate:
    """The demonstrated quantity: grains counted in the target after the pour (visibility-corrected), its mass,
    and the per-frame counts it came from."""

    grains: float
    mass_kg: float
    frames: tuple[int, ...]
    blobs: tuple[int, ...]
    visible_share: tuple[float, ...]
    container: str
    method: str = "grain tops counted in the target container's depth after the pour, / visible share"

    def to_json(self) -> dict[str, Any]:
        return {"grains": round(self.grains, 3), "mass_kg": round(self.mass_kg, 6), "container": self.container,
                "method": self.method, "frames": list(self.frames), "blobs": list(self.blobs),
                "visible_share": [round(v, 4) for v in self.visible_share]}


def container_frame(poses_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(origin (3,), rotation (3, 3)) of a container from its tracked poses (n, 7): the median position and the
    middle frame's orientation, as the skill runtime takes it."""
    poses = np.asarray(poses_xyzw, float)
    poses = poses[np.all(np.isfinite(poses), axis=1)]
    if not len(poses):
        raise QuantityError("the container has no tracked pose in the demonstration")
    pos, quats = pose_from_xyzw(poses)
    q = quats[len(quats) // 2]
    return np.median(pos, axis=0), quat_to_matrix(q / np.linalg.norm(q))


def heights_in_container(camera, depth_mm: np.ndarray, origin: np.ndarray, rot: np.ndarray, length: float,
                         width: float, margin: float = FOOTPRINT_MARGIN) -> tuple[np.ndarray, np.ndarray]:
    """(heights above the inner floor (N,), pixels (N, 2) u v) of the valid depth pixels over the footprint."""
    pts, uv = camera.depth_points(depth_mm)
    local = (camera.camera_to_world(pts) - origin) @ rot
    inside = (np.abs(local[:, 0]) < length / 2 - margin) & (np.abs(local[:, 1]) < width / 2 - margin)
    return local[inside, 2], uv[inside].astype(int)


def count_grain_tops(camera, depth_mm: np.ndarray, origin, rot, length: float, width: float,
                     medium: Medium = DEFAULT_MEDIUM) -> int:
    """Blobs of grain tops on the container's floor in one depth frame."""
    import cv2

    h, uv = heights_in_container(camera, depth_mm, origin, rot, length, width)
    top = (h > BALL_TOP_MIN_FRACTION * 2 * medium.grain_radius_m) & (h < TOOL_MIN_HEIGHT)
    mask = np.zeros(depth_mm.shape, np.uint8)
    mask[uv[top, 1], uv[top, 0]] = 1
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=4)
    return int(np.sum(stats[1:, cv2.CC_STAT_AREA] >= MIN_BLOB_PX))


def visible_share(camera, depth_mm: np.ndarray, origin, rot, length: float, width: float, height: float) -> float:
    """The share of the footprint's probe points at `height` above the floor that the camera sees in this frame."""
    nx, ny = VISIBILITY_GRID
    gx, gy = np.meshgrid(np.linspace(-length / 2 + FOOTPRINT_MARGIN, length / 2 - FOOTPRINT_MARGIN, nx),
                         np.linspace(-width / 2 + FOOTPRINT_MARGIN, width / 2 - FOOTPRINT_MARGIN, ny))
    probe = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, height)]) @ rot.T + origin
    cam = camera.world_to_camera(probe)
    uv = np.round(camera.project(cam)).astype(int)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < depth_mm.shape[1]) & (uv[:, 1] >= 0) & (uv[:, 1] < depth_mm.shape[0])
    depth = np.zeros(len(probe))
    depth[inside] = depth_mm[uv[inside, 1], uv[inside, 0]] / MM_PER_M
    seen = inside & (depth > 0) & (depth >= cam[:, 2] - VISIBILITY_SLACK)
    return float(seen.mean())


def estimate_carried(depth_frames: list[np.ndarray], camera, target_poses_xyzw: np.ndarray,
                     target_dimensions: dict[str, float], *, medium: Medium = DEFAULT_MEDIUM,
                     container: str = "target") -> CarriedEstimate:
    """The quantity in the target after the pour, from the demonstration's depth frames (uint16 mm, in order)."""
    if not depth_frames:
        raise QuantityError("the demonstration has no depth frames")
    origin, rot = container_frame(target_poses_xyzw)
    length, width = float(target_dimensions["inner_length"]), float(target_dimensions["inner_width"])
    n = len(depth_frames)
    frames = tuple(range(max(n - POST_POUR_FRAMES, 0), n, FRAME_STRIDE))
    blobs, shares, counts = [], [], []
    probe_height = BALL_TOP_MIN_FRACTION * 2 * medium.grain_radius_m + (1 - BALL_TOP_MIN_FRACTION) * medium.grain_radius_m
    for i in frames:
        b = count_grain_tops(camera, depth_frames[i], origin, rot, length, width, medium)
        share = visible_share(camera, depth_frames[i], origin, rot, length, width, probe_height)
        blobs.append(b)
        shares.append(share)
        if share > 0:
            counts.append(b / share)
    if not counts:
        raise QuantityError(f"the {container} container's floor is never visible after the pour")
    grains = float(np.median(counts))
    return CarriedEstimate(grains, grains * medium.grain_mass_kg, frames, tuple(blobs), tuple(shares), container)


def bed_surface_height(depth_frames: list[np.ndarray], camera, source_poses_xyzw: np.ndarray,
                       source_dimensions: dict[str, float]) -> float:
    """The bed's free-surface height over the source container's inner floor (m): the median height of the depth
    pixels over its footprint in the first frames (before the tool goes in)."""
    origin, rot = container_frame(source_poses_xyzw)
    length, width = float(source_dimensions["inner_length"]), float(source_dimensions["inner_width"])
    heights = []
    for depth in depth_frames[:SURFACE_FRAMES]:
        h, _ = heights_in_container(camera, depth, origin, rot, length, width, margin=0.01)
        h = h[h < float(source_dimensions.get("inner_height", TOOL_MIN_HEIGHT * 2))]
        if len(h):
            heights.append(float(np.median(h)))
    if not heights:
        raise QuantityError("the source container's bed is never seen in the demonstration's first frames")
    return float(np.median(heights))


def demo_depth_frames(dataset_root: str | Path, episode: int = 0) -> list[np.ndarray]:
    """The episode's depth frames (uint16 mm), decoded from the dataset's PNGs without touching the video."""
    from .frames import episode_source, iter_depth

    return [depth for _, depth in iter_depth(episode_source(dataset_root, episode))]
