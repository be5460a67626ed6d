"""From tracked poses to the paper's skill sequence Pi = {(C_i, s*_i, Theta_i)}.

features (phi, psi, X, Y) -> PIKs -> segments -> decision-tree classes (each given the previous class) ->
transition skills where a pair needs one -> goal states s*_i taken from the demonstration at each segment's end.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import OneShotError
from ..skills.spec import DemoSegment, SkillSequence, SkillSpec
from .classifier import SkillClassifier, insert_transitions
from .features import ContainerGeometry, FrameFeatures, compute_features
from .keypoints import Keypoint, Segment, find_keypoints, segment

#: ground-truth phases of the twin's demonstrator, named by their a priori skills (idle is the start of approach)
PHASE_TO_SKILL = {"idle": "approach", "approach": "approach", "scoop": "scoop", "lift": "retract",
                  "move_to_goal": "transport", "unscoop": "unscoop"}


class NoContactError(OneShotError, ValueError):
    """The demonstration never touches anything: there is no interaction to learn from."""


@dataclass
class SkillStep:
    skill: str
    transition: bool
    segment: Segment | None
    reference: str
    goal_state: dict
    relative_trajectory: np.ndarray  # (n, 7) tool pose in the reference object's frame over the segment

    def spec(self, episode: int, fps: float) -> SkillSpec:
        """This step as the typed skill spec the policy folder stores and the skill library runs (default tunables);
        times rounded to 0.1 ms and the trajectory to 0.01 mm / 1e-5, as the sequence file has always held them."""
        seg = self.segment
        if seg is None:
            return SkillSpec(self.skill, self.reference, self.goal_state, self.transition)
        demo = DemoSegment(episode, seg.start, seg.end, round(seg.start / fps, 4), round(seg.end / fps, 4),
                           {k: v for k, v in seg.as_dict().items() if k not in ("index", "start", "end")})
        return SkillSpec(self.skill, self.reference, self.goal_state, self.transition, demo,
                         np.round(self.relative_trajectory, 5))

    def to_json(self, episode: int, fps: float) -> dict:
        """The `skill_sequence.json` entry of this step."""
        return self.spec(episode, fps).to_json()


@dataclass
class Inference:
    features: FrameFeatures
    keypoints: list[Keypoint]
    segments: list[Segment]
    steps: list[SkillStep]
    filled: np.ndarray
    classifier: SkillClassifier
    warnings: list[str] = field(default_factory=list)

    @property
    def skills(self) -> list[str]:
        return [s.skill for s in self.steps]

    def sequence(self, episode: int, **about) -> SkillSequence:
        """The skill sequence Pi of this inference (`about`: task, pose_source, as the policy folder records them)."""
        fps = self.features.fps
        return SkillSequence(tuple(s.spec(episode, fps) for s in self.steps), fps=fps, episode_index=episode,
                             **about)

    def frame_labels(self) -> list[str]:
        """The skill of every frame (transition skills have no frames)."""
        labels = [""] * self.features.n
        for s in self.steps:
            if s.segment is not None:
                for k in range(s.segment.start, s.segment.end):
                    labels[k] = s.skill
        return labels


def infer_skills(tool: np.ndarray, containers: dict[str, np.ndarray], geometry: dict[str, ContainerGeometry],
                 fps: float, classifier: SkillClassifier | None = None) -> Inference:
    classifier = classifier or SkillClassifier.train()
    f = compute_features(tool, containers, geometry, fps)
    if not f.psi.any():
        raise NoContactError("the tool never enters a container in this demonstration: no physical interaction to "
                             "segment (is the object database right, and was the tool tracked?)")
    keypoints, filled = find_keypoints(f)
    from .features import _bridge_invalid

    tool_pos = _bridge_invalid(np.asarray(tool, dtype=float))[0][:, :3]
    cpos = {k: _hold(v) for k, v in containers.items()}
    segments = segment(f, keypoints, filled, tool_pos, cpos)
    predicted: list[str] = []
    previous = "none"
    for seg in segments:
        row = {**seg.as_dict(), "previous": previous, "object_class": "container"}
        skill = classifier.predict(row)
        predicted.append(skill)
        previous = skill
    steps: list[SkillStep] = []
    seg_iter = iter(segments)
    current: Segment | None = None
    plan = insert_transitions(predicted)
    for i, (skill, is_transition) in enumerate(plan):
        if not is_transition:
            current = next(seg_iter)
            j = f.container_names.index(current.reference)
            rel = f.relative[current.start:current.end, j]
            goal = {
                "tool_state": "filled" if current.filled_end else "empty",
                "contact": bool(f.psi[current.end - 1]),
                "tool_pose_in_reference": np.round(f.relative[current.end - 1, j], 5).tolist(),
            }
            steps.append(SkillStep(skill, False, current, current.reference, goal, rel))
        else:
            nxt = next((s for s in segments if current is None or s.start >= current.end), None)
            ref = nxt.reference if nxt is not None else (current.reference if current else "")
            steps.append(SkillStep(skill, True, None, ref, {}, np.zeros((0, 7))))
    warnings = []
    if len(segments) < 2:
        warnings.append("only one segment found: the demonstration may be partial")
    return Inference(f, keypoints, segments, steps, filled, classifier, warnings)


def _hold(poses: np.ndarray) -> np.ndarray:
    from .features import _fill_invalid

    return _fill_invalid(np.asarray(poses, dtype=float))


def boundary_errors(predicted: list[int], truth: list[int]) -> list[int]:
    """For each true boundary, the distance (frames) to the nearest predicted one."""
    if not predicted:
        return [10**6 for _ in truth]
    return [int(min(abs(p - t) for p in predicted)) for t in truth]


def frame_f1(predicted: list[str], truth: list[str]) -> float:
    """Macro F1 over the skills present in either labelling."""
    labels = sorted(set(predicted) | set(truth))
    p, t = np.array(predicted), np.array(truth)
    scores = []
    for label in labels:
        tp = np.sum((p == label) & (t == label))
        fp = np.sum((p == label) & (t != label))
        fn = np.sum((p != label) & (t == label))
        scores.append(0.0 if tp == 0 else 2 * tp / (2 * tp + fp + fn))
    return float(np.mean(scores)) if scores else 0.0
