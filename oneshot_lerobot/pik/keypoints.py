"""Physical interaction keypoints (PIKs) and the demonstration segments between them.

A PIK is where the physical interaction changes: the tool comes into or out of contact with an object (psi), the
object the tool interacts with changes (the tool leaves the column above the object it worked in), or the state of
the object in hand changes (a filled scoop tilts past its pouring angle over a container). Signals are debounced
first: a change that does not last MIN_RUN_S is tracking noise, not a PIK.

A person pauses before they change how they interact with something, so each PIK is placed at the motion pause
(minimum of the tool's speed) in the SNAP_WINDOW_S before the event: that is where the new segment's motion
starts. Segments Theta_i = (psi_i, X_i, u(dX_i), u(dY_i), phi_i) are summarised for the skill classifier.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .features import FrameFeatures

MIN_RUN_S = 0.2  # s: shorter runs of a contact signal are flicker
SNAP_WINDOW_S = 1.0  # s before an event searched for the motion pause
POUR_TILT = 0.6  # rad nose-down: past this a filled scoop pours
MOTION_DEADBAND = 0.01  # m: net changes smaller than this are "no motion" for u(dX), u(dY)


@dataclass(frozen=True)
class Keypoint:
    frame: int  # the segment boundary (after snapping)
    event_frame: int  # where the interaction change itself was seen
    kind: str  # "contact_on", "contact_off", "leave_object", "pour"
    obj: str


@dataclass
class Segment:
    index: int
    start: int  # first frame
    end: int  # one past the last frame
    psi: int
    phi: int
    reference: str  # the object the segment's motion is relative to
    u_dx: int
    u_dy: int
    filled_start: int
    filled_end: int

    @property
    def state_change(self) -> int:
        return int(self.filled_start != self.filled_end)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["state_change"] = self.state_change
        return d


def debounce(signal: np.ndarray, min_run: int) -> np.ndarray:
    """Replace runs shorter than `min_run` frames by the value before them (the first run is kept)."""
    out = np.asarray(signal).copy()
    if min_run <= 1 or out.size == 0:
        return out
    changed = True
    while changed:
        changed = False
        starts = np.flatnonzero(np.concatenate([[True], out[1:] != out[:-1]]))
        ends = np.concatenate([starts[1:], [out.size]])
        for s, e in zip(starts, ends):
            if s > 0 and e - s < min_run and e < out.size:
                out[s:e] = out[s - 1]
                changed = True
                break
    return out


def _changes(signal: np.ndarray) -> np.ndarray:
    return np.flatnonzero(signal[1:] != signal[:-1]) + 1


def find_keypoints(f: FrameFeatures) -> tuple[list[Keypoint], np.ndarray]:
    """PIKs of an episode and the tool's filled state per frame (0/1)."""
    min_run = max(int(round(MIN_RUN_S * f.fps)), 1)
    names = f.container_names
    contact = debounce(f.contact_object, min_run)
    over = debounce(f.over, min_run)
    pouring = debounce(((f.tilt > POUR_TILT) & (over >= 0) & (contact < 0)).astype(np.int64), min_run)
    events: list[tuple[int, str, str]] = []
    for i in _changes(contact):
        if contact[i] >= 0 and contact[i - 1] < 0:
            events.append((int(i), "contact_on", names[contact[i]]))
        elif contact[i] < 0 and contact[i - 1] >= 0:
            events.append((int(i), "contact_off", names[contact[i - 1]]))
    for i in _changes(over):
        if over[i - 1] >= 0 and over[i] != over[i - 1] and contact[i] < 0:
            events.append((int(i), "leave_object", names[over[i - 1]]))
    filled = np.zeros(f.n, dtype=np.int64)
    state = 0
    pour_starts = {int(i) for i in _changes(pouring) if pouring[i] == 1}
    off_events = {i for i, kind, _ in events if kind == "contact_off"}
    for k in range(f.n):
        if k in off_events:
            state = 1  # the tool came out of the media: it carries some
        if k in pour_starts and state == 1:
            state = 0
            events.append((k, "pour", names[over[k]]))
        filled[k] = state
    events.sort()
    window = max(int(round(SNAP_WINDOW_S * f.fps)), 1)
    keypoints: list[Keypoint] = []
    previous = 0
    for frame, kind, obj in events:
        lo = max(previous + 1, frame - window)
        if lo >= frame:
            boundary = frame
        else:
            boundary = lo + int(np.argmin(f.speed[lo : frame + 1]))
        boundary = max(boundary, previous + 1)
        keypoints.append(Keypoint(frame=int(boundary), event_frame=int(frame), kind=kind, obj=obj))
        previous = boundary
    # the tool's state as the segments see it: filled from the last frame of the segment that took media out of a
    # container (the scoop's goal state), empty from the moment it pours
    filled = np.zeros(f.n, dtype=np.int64)
    for kp in keypoints:
        if kp.kind == "contact_off":
            filled[max(kp.frame - 1, 0):] = 1
        elif kp.kind == "pour":
            filled[kp.event_frame:] = 0
    return keypoints, filled


def segment(f: FrameFeatures, keypoints: list[Keypoint], filled: np.ndarray, tool_pos: np.ndarray,
            container_pos: dict[str, np.ndarray]) -> list[Segment]:
    """Segments between consecutive PIKs, each summarised as the classifier's inputs."""
    bounds = [0] + [k.frame for k in keypoints] + [f.n]
    names = f.container_names
    segments = []
    for i, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        if b <= a:
            continue
        # the segment's contact condition is the one its PIK establishes: boundaries sit at the pause *before* each
        # interaction change, so that is the condition at the segment's end (its last frame the tool was seen on)
        seen = np.flatnonzero(f.valid[a:b])
        last = a + (int(seen[-1]) if seen.size else b - 1 - a)
        psi = int(f.psi[last])
        if psi:
            touched = f.contact_object[a:b]
            ref = names[int(np.bincount(touched[touched >= 0]).argmax())]
        else:
            end_over = f.over[b - 1]
            ref = names[end_over] if end_over >= 0 else names[f.nearest[b - 1]]
        c = container_pos[ref]
        d0 = np.linalg.norm(tool_pos[a] - c[a, :3])
        d1 = np.linalg.norm(tool_pos[b - 1] - c[b - 1, :3])
        dz = tool_pos[b - 1, 2] - tool_pos[a, 2]
        segments.append(Segment(
            index=len(segments), start=int(a), end=int(b), psi=psi, phi=int(round(f.phi[a:b].mean())),
            reference=ref, u_dx=int(d1 - d0 > MOTION_DEADBAND), u_dy=int(dz > MOTION_DEADBAND),
            filled_start=int(filled[a]), filled_end=int(filled[b - 1]),
        ))
    return segments
