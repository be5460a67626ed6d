"""The typed skill spec: one entry (C_i, s*_i, Theta_i) of the paper's skill sequence Pi, and the sequence itself.

`SkillSpec` is what `oneshot learn` infers for one segment and what the skill library executes: the skill class
C_i, the goal state s*_i, the reference object, the demonstration segment (episode, frame range, contact features)
and its relative trajectory X_i (the tool's pose in the reference object's frame, x y z qx qy qz qw per frame), plus
the **tunable parameters** that self-evaluation and coaching change and nothing else does:

- `scoop.orientation_offsets`: pitch offsets (rad, nose down positive, about the tool's own y axis) at K waypoints
  spread evenly over the drag, linearly interpolated in between; the paper's "bounded orientation changes" at
  "discrete points along the trajectory" (section IV-A). Default: K = SCOOP_WAYPOINTS zeros.
- `scoop.depth_offset`: the drag's depth (m along the reference object's z, negative deeper), the issue's "the drag's
  depth where filling needs them": self-evaluation's first decision, before the waypoints' pitch. Stored only where
  set; never below the container's floor clearance (`skills.library.Scoop.world_path`).
- `unscoop.pour_pitch_offset`: extra pitch (rad, nose down positive) at the pour's peak tilt, blended in with the
  tilt so the pour starts and ends where it was demonstrated. Default: 0.
- `unscoop.pour_goal`: the mass (kg) a metered pour delivers. Set by coaching (the coach's goal): at the tilt the
  scoop is flicked nose down and back, a few balls at a time, and weighed still after each flick until the F/T says
  the goal has left (`skills.library.Unscoop`). Stored only where set; absent, the pour empties the scoop.
- `coach_<axis>` on every skill, axis one of COACH_AXES: the coach's offset along that degree of motion (section
  III-E), m along the reference object's x, y, z or rad about the tool's own x (roll), y (pitch, nose down positive),
  z (yaw). Stored only where a coach set it. A skill applies it to its whole path; the unscoop pours with it instead:
  from the demonstrated start it turns by the offset about that axis, in step with the demonstrated tilt, holds, and
  turns back (`coach_pitch` = 0.6: tilt 0.6 rad nose down and back).

With default (zero) tunables a skill runs exactly as demonstrated. The JSON form is the `skills` entries of
`skill_sequence.json` (format SKILL_SEQUENCE_FORMAT); `tunables` is an optional key, so files written before it
existed load with the defaults.

Plain numpy: the policy folder's schema (`policies/oneshot/policy_folder.py`) reads these in light processes.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import OneShotError

SKILL_SEQUENCE_FORMAT = "oneshot-lerobot skill sequence v1"
POSE_COLUMNS = ("x", "y", "z", "qx", "qy", "qz", "qw")  # X_i's columns: m, and a unit quaternion w last
POSE_WIDTH = len(POSE_COLUMNS)
RELATIVE_FRAME = "reference object (container inner-floor centre, z up)"
SCOOP_WAYPOINTS = 5  # K: points along the drag where self-evaluation may turn the scoop
SCOOP_OFFSET_LIMIT = 0.35  # rad (20 deg): the bounded orientation change around the path at a waypoint
SCOOP_DEPTH_LIMIT = 0.012  # m: the most self-evaluation moves the drag up or down (about 13 g of steel balls per mm)
POUR_PITCH_LIMIT = 0.5  # rad (29 deg) more or less nose-down than demonstrated at the pour's peak
POUR_GOAL_LIMIT = 1.0  # kg: the most a metered pour may be asked to deliver (far above what any scoop holds)
POUR_SKILL, POUR_GOAL = "unscoop", "pour_goal"  # the pouring skill and its metered pour's goal (kg)
COACH_TRANSLATIONS = ("x", "y", "z")  # m along the reference object's axes (z up)
COACH_ROTATIONS = ("roll", "pitch", "yaw")  # rad about the tool's own x (towards the lip), y, z (out of the bowl)
COACH_AXES = COACH_TRANSLATIONS + COACH_ROTATIONS  # the coach's degrees of motion (paper section III-E)
COACH_TRANSLATION_LIMIT = 0.04  # m a coach may move a skill's path
COACH_ROTATION_LIMIT = 1.6  # rad a coach may turn it (a pour's whole tilt)
COACH_PREFIX = "coach_"  # tunable coach_<axis>: a coached offset along one axis, stored only where set


class SkillSpecError(OneShotError, ValueError):
    """A skill sequence entry that is malformed or sets a parameter its skill does not have (one line)."""


@dataclass(frozen=True)
class TunableParameter:
    """A parameter of a skill that self-evaluation or coaching may change, with its unit and bounds.

    `waypoints`: None for a scalar; an int K for one value per waypoint (K values spread along the path; a spec may
    hold another K, which is then its own), indexed by the decision state `index_state`."""

    name: str
    unit: str
    lower: float
    upper: float
    doc: str
    waypoints: int | None = None
    index_state: str = "waypoint"
    stored_only: bool = False  # not filled in with its default: a spec holds it only where it was set

    @property
    def per_waypoint(self) -> bool:
        return self.waypoints is not None

    def default(self) -> float | tuple[float, ...]:
        return tuple([0.0] * self.waypoints) if self.waypoints is not None else 0.0

    def validate(self, value: Any, skill: str) -> float | tuple[float, ...]:
        """`value` as stored (a float, or a tuple of floats), or SkillSpecError naming what is wrong."""
        where = f"skill {skill!r} tunable {self.name!r}"
        if self.per_waypoint:
            if not isinstance(value, (list, tuple, np.ndarray)) or len(value) == 0:
                raise SkillSpecError(f"{where}: expected a list of values ({self.unit}) at waypoints, got {value!r}")
            values = tuple(float(v) for v in value)
        else:
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise SkillSpecError(f"{where}: expected one number ({self.unit}), got {value!r}")
            values = (float(value),)
        for v in values:
            if not math.isfinite(v) or not self.lower <= v <= self.upper:
                raise SkillSpecError(f"{where}: {v} {self.unit} is outside its bounds [{self.lower}, {self.upper}]")
        return values if self.per_waypoint else values[0]


TUNABLE_PARAMETERS: dict[str, tuple[TunableParameter, ...]] = {
    "scoop": (
        TunableParameter("orientation_offsets", "rad", -SCOOP_OFFSET_LIMIT, SCOOP_OFFSET_LIMIT,
                         "pitch offset (nose down positive, tool y axis) at K waypoints evenly spread over the drag",
                         waypoints=SCOOP_WAYPOINTS),
        TunableParameter("depth_offset", "m", -SCOOP_DEPTH_LIMIT, SCOOP_DEPTH_LIMIT,
                         "the drag moved along the reference object's z (negative deeper), the floor clearance kept",
                         stored_only=True),
    ),
    POUR_SKILL: (
        TunableParameter("pour_pitch_offset", "rad", -POUR_PITCH_LIMIT, POUR_PITCH_LIMIT,
                         "extra pitch (nose down positive, tool y axis) at the pour's peak tilt, blended in with the tilt"),
        TunableParameter(POUR_GOAL, "kg", 0.0, POUR_GOAL_LIMIT,
                         "the mass a metered pour delivers: at the tilt the scoop is flicked until the F/T, read still "
                         "after each flick, says this much has left (0 or absent: pour everything)", stored_only=True),
    ),
}


COACH_PARAMETERS: tuple[TunableParameter, ...] = tuple(
    TunableParameter(f"{COACH_PREFIX}{axis}", "m", -COACH_TRANSLATION_LIMIT, COACH_TRANSLATION_LIMIT,
                     f"coached offset along the reference object's {axis} axis", stored_only=True)
    for axis in COACH_TRANSLATIONS
) + tuple(
    TunableParameter(f"{COACH_PREFIX}{axis}", "rad", -COACH_ROTATION_LIMIT, COACH_ROTATION_LIMIT,
                     f"coached turn about the tool's own {'xyz'[i]} axis ({axis})", stored_only=True)
    for i, axis in enumerate(COACH_ROTATIONS))


def coach_parameter(axis: str) -> str:
    """The tunable that holds a coached offset along `axis` (one of COACH_AXES)."""
    if axis not in COACH_AXES:
        raise SkillSpecError(f"axis {axis!r}: choose one of {', '.join(COACH_AXES)}")
    return f"{COACH_PREFIX}{axis}"


def tunable_parameters(skill: str) -> dict[str, TunableParameter]:
    """The tunable parameters of a skill class, by name: its own (filled with defaults in every spec) and the coach's
    offsets (every skill; stored only where set)."""
    return {p.name: p for p in TUNABLE_PARAMETERS.get(skill, ()) + COACH_PARAMETERS}


@dataclass(frozen=True)
class DemoSegment:
    """Where Theta_i came from: the demonstration episode, its frame range [frame_start, frame_end), the times, and
    the contact features the classifier saw (psi, phi, u_dx, ...)."""

    episode_index: int
    frame_start: int
    frame_end: int
    t_start_s: float
    t_end_s: float
    features: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"episode_index": self.episode_index, "frame_start": self.frame_start, "frame_end": self.frame_end,
                "t_start_s": self.t_start_s, "t_end_s": self.t_end_s, "features": dict(self.features)}

    @classmethod
    def from_json(cls, d: Any) -> DemoSegment:
        if not isinstance(d, dict):
            raise SkillSpecError(f"segment: expected an object, got {type(d).__name__}")
        try:
            return cls(int(d["episode_index"]), int(d["frame_start"]), int(d["frame_end"]), float(d["t_start_s"]),
                       float(d["t_end_s"]), dict(d.get("features") or {}))
        except (KeyError, TypeError, ValueError) as exc:
            raise SkillSpecError(f"segment: missing or malformed field ({type(exc).__name__}: {exc})") from None


@dataclass(frozen=True, eq=False)
class SkillSpec:
    """One (C_i, s*_i, Theta_i) of the sequence; see the module doc. `relative_trajectory` is (n, 7), empty for a
    transition skill (no demonstrated segment). Frozen: tuning makes a new spec (`with_tunable`)."""

    skill: str
    reference_object: str = ""
    goal_state: dict = field(default_factory=dict)
    transition: bool = False
    segment: DemoSegment | None = None
    relative_trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, POSE_WIDTH)))
    trajectory_frame: str = RELATIVE_FRAME
    every_n_frames: int = 1
    tunables: dict[str, float | tuple[float, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        traj = np.asarray(self.relative_trajectory, dtype=float)
        if traj.size == 0:
            traj = np.zeros((0, POSE_WIDTH))
        if traj.ndim != 2 or traj.shape[1] != POSE_WIDTH:
            raise SkillSpecError(f"skill {self.skill!r}: relative_trajectory has shape {traj.shape}, expected "
                                 f"(frames, {POSE_WIDTH}) columns {' '.join(POSE_COLUMNS)}")
        traj.setflags(write=False)
        object.__setattr__(self, "relative_trajectory", traj)
        known = tunable_parameters(self.skill)
        unknown = sorted(set(self.tunables) - set(known))
        if unknown:
            tunable = ", ".join(known) or "none"
            raise SkillSpecError(f"skill {self.skill!r} has no tunable parameter {unknown[0]!r} (tunable: {tunable})")
        values = {name: p.default() for name, p in known.items() if not p.stored_only}
        values.update({name: known[name].validate(v, self.skill) for name, v in self.tunables.items()})
        object.__setattr__(self, "tunables", values)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SkillSpec):
            return NotImplemented
        return self.to_json() == other.to_json()

    # ------------------------------------------------------------------ tunables
    @property
    def has_demonstration(self) -> bool:
        """A segment to follow (else the skill is a transition: a minimum-jerk move to the next skill's start)."""
        return not self.transition and len(self.relative_trajectory) > 0

    def tunable(self, name: str) -> TunableParameter:
        """The definition of one of this skill's tunable parameters; SkillSpecError if it has none of that name."""
        known = tunable_parameters(self.skill)
        if name not in known:
            raise SkillSpecError(f"skill {self.skill!r} has no tunable parameter {name!r} "
                                 f"(tunable: {', '.join(known) or 'none'})")
        return known[name]

    def tunable_size(self, name: str) -> int:
        """How many values the parameter holds in this spec (K waypoints, or 1 for a scalar)."""
        parameter = self.tunable(name)
        value = self.tunables.get(parameter.name)
        if value is None:  # a stored-only parameter not set here: its definition's size
            return parameter.waypoints or 1
        return len(value) if isinstance(value, tuple) else 1

    def with_tunable(self, name: str, value: float | tuple[float, ...] | list[float]) -> SkillSpec:
        """A copy with one tunable parameter set (validated against its bounds)."""
        self.tunable(name)
        return dataclasses.replace(self, tunables={**self.tunables, name: value})

    def without_tunable(self, name: str) -> SkillSpec:
        """A copy with one stored-only tunable parameter removed (back to its behaviour when unset)."""
        self.tunable(name)
        return dataclasses.replace(self, tunables={k: v for k, v in self.tunables.items() if k != name})

    def coach_offsets(self) -> dict[str, float]:
        """The coached offsets by axis (only those set)."""
        return {k[len(COACH_PREFIX):]: float(v) for k, v in self.tunables.items() if k.startswith(COACH_PREFIX)}

    @property
    def tuned(self) -> bool:
        """Whether any tunable differs from its default (zero)."""
        return any(np.any(np.asarray(v) != 0.0) for v in self.tunables.values())

    # ------------------------------------------------------------------ JSON (skill_sequence.json entries)
    def to_json(self) -> dict:
        d: dict[str, Any] = {"skill": self.skill, "transition": self.transition,
                             "reference_object": self.reference_object, "goal_state": self.goal_state}
        if self.segment is not None:
            d["segment"] = self.segment.to_json()
        if self.segment is not None or len(self.relative_trajectory):
            d["relative_trajectory"] = {"frame": self.trajectory_frame, "columns": list(POSE_COLUMNS),
                                        "every_n_frames": self.every_n_frames,
                                        "values": self.relative_trajectory.tolist()}
        if self.tunables:
            d["tunables"] = {k: list(v) if isinstance(v, tuple) else v for k, v in self.tunables.items()}
        return d

    @classmethod
    def from_json(cls, d: Any) -> SkillSpec:
        if not isinstance(d, dict):
            raise SkillSpecError(f"a skill entry must be an object, got {type(d).__name__}")
        skill = d.get("skill")
        if not isinstance(skill, str) or not skill:
            raise SkillSpecError(f"a skill entry has no skill class ('skill': {skill!r})")
        rel = d.get("relative_trajectory") or {}
        if not isinstance(rel, dict):
            raise SkillSpecError(f"skill {skill!r}: relative_trajectory must be an object")
        columns = rel.get("columns")
        if columns is not None and tuple(columns) != POSE_COLUMNS:
            raise SkillSpecError(f"skill {skill!r}: relative_trajectory columns {columns} are not {list(POSE_COLUMNS)}")
        try:
            values = np.asarray(rel.get("values") or [], dtype=float)
        except (TypeError, ValueError):
            raise SkillSpecError(f"skill {skill!r}: relative_trajectory values are not numbers") from None
        tunables = d.get("tunables") or {}
        if not isinstance(tunables, dict):
            raise SkillSpecError(f"skill {skill!r}: tunables must be an object of name -> value")
        goal_state = d.get("goal_state") or {}
        if not isinstance(goal_state, dict):
            raise SkillSpecError(f"skill {skill!r}: goal_state must be an object")
        return cls(
            skill=skill,
            reference_object=str(d.get("reference_object") or ""),
            goal_state=goal_state,
            transition=bool(d.get("transition", False)),
            segment=DemoSegment.from_json(d["segment"]) if d.get("segment") is not None else None,
            relative_trajectory=values.reshape(-1, POSE_WIDTH) if values.size % POSE_WIDTH == 0 else values,
            trajectory_frame=str(rel.get("frame", RELATIVE_FRAME)),
            every_n_frames=int(rel.get("every_n_frames", 1)),
            tunables=tunables,
        )


@dataclass(frozen=True, eq=False)
class SkillSequence:
    """The paper's Pi: the skills in order, with the demonstration they came from (`skill_sequence.json`)."""

    skills: tuple[SkillSpec, ...]
    fps: float | None = None
    task: str | None = None
    episode_index: int | None = None
    pose_source: str | None = None
    format: str = SKILL_SEQUENCE_FORMAT

    def __post_init__(self) -> None:
        object.__setattr__(self, "skills", tuple(self.skills))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SkillSequence):
            return NotImplemented
        return self.to_json() == other.to_json()

    def __len__(self) -> int:
        return len(self.skills)

    @property
    def names(self) -> list[str]:
        return [s.skill for s in self.skills]

    def replace_skill(self, index: int, spec: SkillSpec) -> SkillSequence:
        """A copy with skill `index` replaced (a tuned or coached spec)."""
        skills = list(self.skills)
        skills[index] = spec
        return dataclasses.replace(self, skills=tuple(skills))

    def to_json(self) -> dict:
        return {"format": self.format, "task": self.task, "fps": self.fps, "episode_index": self.episode_index,
                "pose_source": self.pose_source, "skills": [s.to_json() for s in self.skills]}

    @classmethod
    def from_json(cls, d: Any) -> SkillSequence:
        """Parse `skill_sequence.json`; SkillSpecError (one line) for another format or a malformed entry."""
        if not isinstance(d, dict):
            raise SkillSpecError(f"a skill sequence must be a JSON object, got {type(d).__name__}")
        if d.get("format") != SKILL_SEQUENCE_FORMAT:
            raise SkillSpecError(f"skill sequence format {d.get('format')!r} is not {SKILL_SEQUENCE_FORMAT!r}")
        entries = d.get("skills") or []
        if not isinstance(entries, list):
            raise SkillSpecError("the skill sequence's 'skills' must be a list")
        skills = []
        for i, entry in enumerate(entries):
            try:
                skills.append(SkillSpec.from_json(entry))
            except SkillSpecError as exc:
                raise SkillSpecError(f"skills[{i}]: {exc}") from None
        fps = d.get("fps")
        episode = d.get("episode_index")
        return cls(tuple(skills), fps=None if fps is None else float(fps), task=d.get("task"),
                   episode_index=None if episode is None else int(episode), pose_source=d.get("pose_source"))
