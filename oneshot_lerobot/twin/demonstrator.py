"""The human demonstrator: a scoop path a person would move along, with a person's variation and flaws.

A plan is a chain of minimum-jerk segments between key poses of the scoop's tool-centre point (TCP), each
labelled with the ground-truth phase: approach the source container, scoop, lift, move to the goal container,
unscoop. Seeds vary speeds, key-pose offsets and hand tremor. The scoop's attack angle is deliberately steeper than
it needs to be (a person digs in nose-first), which is what self-evaluation later improves.

Orientation convention: the TCP frame has x towards the scoop's lip and z out of the bowl; a pose's orientation is
R = Rz(yaw) Ry(pitch) (`geometry.yaw_pitch_quat`), so positive pitch is "nose down"; poses move along
`geometry.min_jerk` profiles.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass

import numpy as np

from ..geometry import min_jerk, yaw_pitch_quat
from .config import TwinConfig

PHASES = ("idle", "approach", "scoop", "lift", "move_to_goal", "unscoop")

# key-pose geometry (m, rad); "above" heights are over the container's inner floor
START_HEIGHT = 0.22
APPROACH_CLEARANCE = 0.045  # TCP above the rim when the scoop is poised over the bed
LIP_CLEARANCE_BALLS = 0.4  # lip above the container floor at the bottom of the plunge, in ball diameters:
# lower and balls get pinched between the lip and the floor
DEMO_ENTRY_PITCH = 0.55  # rad nose down: steeper than needed, the demonstration's flaw
DRAG_DISTANCE = 0.04
PLUNGE_DEPTH_ALONG_NOSE = 0.05  # m travelled along the nose line into the bed  # m the scoop travels through the bed
DRAG_END_PITCH = -0.25  # rad, nose up at the end of the drag so the balls stay in
CARRY_PITCH = -0.12  # rad, held slightly nose up while carrying
LIFT_CLEARANCE = 0.09  # TCP above the rim while carrying
POUR_CLEARANCE = 0.07  # TCP above the goal container's rim when pouring
POUR_BACKSET = 0.04  # m the TCP stays behind the goal container's centre when pouring: balls leave the lip moving
# forward and land ~0.1 m ahead of it, so a person pours from the near side (poured from the centre, they cleared
# the far wall and rolled off the table)
UNSCOOP_PITCH = 1.25  # rad nose down to pour
PHASE_DURATIONS = {  # s at speed factor 1
    "idle": 0.4,
    "approach": 1.6,
    "plunge": 0.7,
    "drag": 1.3,
    "lift": 0.9,
    "move_to_goal": 1.5,
    "pour": 0.8,
    "hold": 0.6,
    "return": 0.6,
}
SPEED_RANGE = (0.8, 1.25)  # multiplies every duration's inverse
KEY_POSITION_NOISE = 0.004  # m, uniform per axis per key pose
KEY_PITCH_NOISE = math.radians(3.0)
TREMOR_AMPLITUDE = 0.0012  # m
TREMOR_FREQUENCIES = (2.3, 4.1, 6.7)  # Hz, a hand's physiological tremor band


@dataclass(frozen=True)
class KeyPose:
    position: tuple[float, float, float]
    yaw: float
    pitch: float


@dataclass(frozen=True)
class Segment:
    """One minimum-jerk move from `start` to `end` over [t0, t1] s, labelled with its ground-truth phase."""

    phase: str
    t0: float
    t1: float
    start: KeyPose
    end: KeyPose


class DemoPlan:
    """A timed chain of segments; `pose_at(t)` is the TCP pose the hand aims for at time t."""

    def __init__(self, segments: list[Segment], tremor_phases: np.ndarray, tremor_amplitude: float) -> None:
        self.segments = segments
        self.tremor_phases = tremor_phases
        self.tremor_amplitude = tremor_amplitude
        self._t1 = np.array([s.t1 for s in segments])

    @property
    def duration(self) -> float:
        return self.segments[-1].t1

    def segment_at(self, t: float) -> Segment:
        i = int(np.searchsorted(self._t1, t, side="right"))
        return self.segments[min(i, len(self.segments) - 1)]

    def phase_at(self, t: float) -> str:
        return self.segment_at(t).phase

    def pose_at(self, t: float, *, tremor: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(TCP position, quaternion w x y z) at time t."""
        pos, yaw, pitch = self.pose_params_at(t, tremor=tremor)
        return pos, yaw_pitch_quat(yaw, pitch)

    def pose_params_at(self, t: float, *, tremor: bool = True) -> tuple[np.ndarray, float, float]:
        """(TCP position, yaw, pitch) at time t."""
        seg = self.segment_at(t)
        s = min_jerk((t - seg.t0) / max(seg.t1 - seg.t0, 1e-9))
        p0, p1 = np.asarray(seg.start.position), np.asarray(seg.end.position)
        pos = p0 + s * (p1 - p0)
        yaw = seg.start.yaw + s * (seg.end.yaw - seg.start.yaw)
        pitch = seg.start.pitch + s * (seg.end.pitch - seg.start.pitch)
        if tremor and self.tremor_amplitude > 0:
            w = 2 * math.pi * np.asarray(TREMOR_FREQUENCIES)
            pos = pos + self.tremor_amplitude * np.sin(w[None, :] * t + self.tremor_phases).mean(axis=1)
        return pos, yaw, pitch

    def hand_target(self, t: float) -> np.ndarray:
        """Set-points of the human hand's servos at time t: TCP x y z, yaw, pitch, roll (roll stays 0)."""
        pos, yaw, pitch = self.pose_params_at(t)
        return np.array([pos[0], pos[1], pos[2], yaw, pitch, 0.0])

    def phase_spans(self) -> list[tuple[str, float, float]]:
        """Merged (phase, t_start, t_end) spans: the ground-truth segmentation."""
        spans: list[tuple[str, float, float]] = []
        for seg in self.segments:
            if spans and spans[-1][0] == seg.phase:
                spans[-1] = (seg.phase, spans[-1][1], seg.t1)
            else:
                spans.append((seg.phase, seg.t0, seg.t1))
        return spans

    def to_json(self) -> str:
        return json.dumps({"segments": [asdict(s) for s in self.segments],
                           "tremor_amplitude": self.tremor_amplitude}, indent=1)


def make_demo_plan(cfg: TwinConfig, seed: int, *, tremor: bool = True, entry_pitch: float = DEMO_ENTRY_PITCH) -> DemoPlan:
    """The demonstration for this cell (containers where `cfg` puts them), varied by `seed`."""
    rng = np.random.default_rng(seed + 7919)  # decorrelated from the bed's own use of the seed
    speed = rng.uniform(*SPEED_RANGE)
    sc = cfg.scoop
    src, tgt = cfg.source, cfg.target
    floor_z = src.wall  # containers' inner floors sit one wall thickness above the table
    rim_z = floor_z + src.inner_size[2]
    half_len = sc.bowl_length / 2.0

    def jitter(p: tuple[float, float, float]) -> tuple[float, float, float]:
        return tuple(float(v) for v in np.asarray(p) + rng.uniform(-KEY_POSITION_NOISE, KEY_POSITION_NOISE, 3))

    def pitch_jitter(p: float) -> float:
        return float(p + rng.uniform(-KEY_PITCH_NOISE, KEY_PITCH_NOISE))

    def tcp_height_for_lip(pitch: float, lip_height: float) -> float:
        # lip bottom = tcp_z - half_len sin(pitch) - wall cos(pitch)
        return lip_height + half_len * math.sin(pitch) + sc.wall * math.cos(pitch)

    lip_z = floor_z + LIP_CLEARANCE_BALLS * 2.0 * cfg.ball_radius
    yaw = 0.0  # the scoop points away from the operator (+x) and drags through the bed along +x
    entry_x = src.position[0] - src.inner_size[0] / 2.0 + half_len * math.cos(entry_pitch) + sc.wall + 0.006
    plunge_z = tcp_height_for_lip(entry_pitch, lip_z)
    drag_end_z = tcp_height_for_lip(DRAG_END_PITCH, lip_z) + 0.004
    start = KeyPose(jitter((src.position[0] - 0.12, 0.5 * (src.position[1] + tgt.position[1]), START_HEIGHT)), yaw, 0.0)
    entry_pitch = pitch_jitter(entry_pitch)
    # the lip goes in first: the plunge runs along the scoop's own nose-down line, as a person digs
    nose = np.array([math.cos(entry_pitch), 0.0, -math.sin(entry_pitch)])
    plunged = KeyPose(jitter((entry_x + 0.01, src.position[1], plunge_z)), yaw, entry_pitch)
    poised_at = np.asarray(plunged.position) - PLUNGE_DEPTH_ALONG_NOSE * nose
    poised_at[2] = max(poised_at[2], rim_z + APPROACH_CLEARANCE * 0.5)
    poised = KeyPose(tuple(float(v) for v in poised_at), yaw, entry_pitch)
    dragged = KeyPose(jitter((entry_x + DRAG_DISTANCE, src.position[1], drag_end_z)), yaw, pitch_jitter(DRAG_END_PITCH))
    lifted = KeyPose(jitter((dragged.position[0], src.position[1], rim_z + LIFT_CLEARANCE)), yaw, pitch_jitter(CARRY_PITCH))
    over_goal = KeyPose(jitter((tgt.position[0] - POUR_BACKSET, tgt.position[1], rim_z + POUR_CLEARANCE)), yaw,
                        pitch_jitter(CARRY_PITCH))
    poured = KeyPose(over_goal.position, yaw, pitch_jitter(UNSCOOP_PITCH))
    back = KeyPose(over_goal.position, yaw, 0.0)
    chain = [
        ("idle", "idle", start, start),
        ("approach", "approach", start, poised),
        ("scoop", "plunge", poised, plunged),
        ("scoop", "drag", plunged, dragged),
        ("lift", "lift", dragged, lifted),
        ("move_to_goal", "move_to_goal", lifted, over_goal),
        ("unscoop", "pour", over_goal, poured),
        ("unscoop", "hold", poured, poured),
        ("unscoop", "return", poured, back),
    ]
    segments = []
    t = 0.0
    for phase, name, a, b in chain:
        duration = PHASE_DURATIONS[name] / speed
        segments.append(Segment(phase, t, t + duration, a, b))
        t += duration
    tremor_phases = rng.uniform(0, 2 * math.pi, (3, len(TREMOR_FREQUENCIES))) if tremor else np.zeros((3, 3))
    return DemoPlan(segments, tremor_phases, TREMOR_AMPLITUDE if tremor else 0.0)
