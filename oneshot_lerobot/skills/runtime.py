"""`SkillRuntime`: a learned skill sequence executed step by step, the part of `OneShotPolicy` that computes actions.

One runtime drives one robot (one env). Per control step `act(state, rgb, depth)` returns the twin's 13-D action
(TCP target pose, wrench target F_d). An episode goes:

1. perceive (PERCEIVE_STEPS steps): hold still, find the reference objects with the camera, tare the wrist F/T;
2. the skills of the sequence, in order, each from where the last one ended, each to its goal condition or timeout;
3. done: hold the last pose.

`mode="replay"` is the baseline the paper's method is measured against: the demonstrator's own tool trajectory
(as perceived in the demonstration, world frame) replayed open loop, with no perception and no re-targeting.

The hot path (`act` between camera looks) is plain numpy: well under a millisecond.

Saved states (`get_state`/`set_state`): everything the runtime carries from one step to the next (which skill is
active and its internal state, the F/T tare and filter, what perception found, the payload log), picklable, so a
trial can start from the middle of a task. A state taken at the start of a skill (the step its predecessor ended)
also keeps the arguments that skill was started with; restoring it into a runtime whose sequence was re-tuned
(`retune`) starts that skill and the ones after it from the new parameters, as the un-branched run would have.

Effort the robot itself measures (DESIGN.md section 9): per skill, the work of the external force the wrist F/T
feels along the tool's path, sum |F_ext . dx| (J), F_ext the tared reading (`PayloadSensor.contact_force`).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..constants import ACTION_DIM, CONTROL_RATE, POLICY_MODES, WRENCH_NAMES
from ..geometry import pose_from_xyzw
from ..policies.oneshot import policy_folder
from .library import GOAL, SkillContext, SkillGains, Transition, VisualServoing, make_skill
from .spec import SKILL_SEQUENCE_FORMAT, SkillSequence, SkillSpecError
from .world import PayloadSensor, RobotState, WorldModel

SEQUENCE_FORMAT = SKILL_SEQUENCE_FORMAT
MODES = POLICY_MODES
PERCEIVE_STEPS = 3  # camera frames looked at (and F/T samples taken) before the first skill
__all__ = ["ACTION_DIM", "CONTROL_RATE", "MODES", "PERCEIVE_STEPS", "SkillRuntime", "SkillRuntimeError",
           "replay_actions"]


class SkillRuntimeError(policy_folder.PolicyFolderError):
    """A policy folder the runtime cannot run (missing or malformed files): one line, what and where."""


class SkillRuntime:
    """Executes a skill sequence (`SkillSequence`, or its JSON as `skill_sequence.json` holds it) on one robot."""

    def __init__(self, sequence: SkillSequence | dict, objects_yaml: Path, camera: dict,
                 tracked: dict[str, np.ndarray], *, mode: str = "skills", gains: dict | None = None,
                 source: str = "policy", demo_bed_surface_m: float | None = None) -> None:
        if mode not in MODES:
            raise ValueError(f"mode={mode!r}: choose one of {', '.join(MODES)}")
        if not isinstance(sequence, SkillSequence):
            try:
                sequence = SkillSequence.from_json(sequence)
            except SkillSpecError as exc:
                raise SkillRuntimeError(f"{source}: {exc}: re-run `oneshot learn` with this version") from None
        self.mode = mode
        self.sequence = sequence
        self.fps = float(CONTROL_RATE if sequence.fps is None else sequence.fps)
        self.gains = SkillGains.with_overrides(gains)
        self.dt = 1.0 / CONTROL_RATE
        self.payload = PayloadSensor(self.dt)
        demo_objects = policy_folder.tracked_objects(tracked)
        references = {s.reference_object for s in sequence.skills if s.reference_object}
        missing = sorted(r for r in references if r not in demo_objects)
        if missing:
            raise SkillRuntimeError(f"{source}: the skill sequence refers to {missing[0]!r}, which has no demonstrated "
                                    f"poses in {policy_folder.TRACKED_POSES_FILE}: re-run `oneshot learn`")
        self.world = WorldModel.create(objects_yaml, camera, demo_objects,
                                       demo_bed_surface_m=demo_bed_surface_m) if mode == "skills" else None
        self.ctx = SkillContext(self.world, self.payload, self.gains, self.dt)
        self.demo_tool = np.asarray(tracked[policy_folder.TOOL_KEY], dtype=float)
        self._replay = replay_actions(self.demo_tool)
        import scipy.signal  # noqa: F401  (path smoothing at each skill's start: a first import costs ~0.5 s)

        self.reset()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_folder(cls, folder: str | Path, *, mode: str = "skills", gains: dict | None = None) -> SkillRuntime:
        """The runtime of a policy folder (its files read through `policy_folder`)."""
        folder = Path(folder)
        try:
            files = policy_folder.read_runtime_files(folder)
        except SkillRuntimeError:
            raise
        except policy_folder.PolicyFolderError as exc:
            raise SkillRuntimeError(str(exc)) from None
        return cls(files.sequence, files.objects_yaml, files.camera, files.tracked, mode=mode, gains=gains,
                   source=str(folder), demo_bed_surface_m=files.bed_surface_m)

    # ------------------------------------------------------------------ episode
    def reset(self) -> None:
        self.payload.reset()
        if self.world is not None:
            self.world.reset()
        self.steps = 0
        self.skills = [make_skill(s, self.fps) for s in self.sequence.skills]
        self.index = -1  # -1: perceiving
        self.hold_pose: tuple[np.ndarray, np.ndarray] | None = None
        self.payload_log: list[tuple[str, float]] = []
        self.effort_log: list[float] = [0.0] * len(self.skills)  # J, per skill: sum |F_ext . dx|
        self.frames_seen = 0  # camera frames this episode looked at
        self._start_args: tuple[RobotState, float] | None = None  # what the active skill was started with
        self._last_pos: np.ndarray | None = None

    def retune(self, tunables: Mapping[str, Mapping[str, Any]]) -> None:
        """Set tunable parameters by skill name ({"unscoop": {"pour_pitch_offset": 0.1}}, every skill of that name)
        and start a new episode with them."""
        sequence = self.sequence
        known = set(sequence.names)
        unknown = sorted(set(tunables) - known)
        if unknown:
            raise SkillRuntimeError(f"no skill {unknown[0]!r} in this policy's sequence ({', '.join(sequence.names)})")
        for i, spec in enumerate(sequence.skills):
            for name, value in (tunables.get(spec.skill) or {}).items():
                spec = spec.with_tunable(name, value)
            sequence = sequence.replace_skill(i, spec)
        self.sequence = sequence
        self.reset()

    def skill_index(self, name: str | int) -> int:
        """The position in the sequence of a skill given by name (its first occurrence) or index."""
        names = [s.name for s in self.skills]
        if isinstance(name, int) and not isinstance(name, bool):
            if not 0 <= name < len(names):
                raise SkillRuntimeError(f"skill index {name} is outside the sequence (0..{len(names) - 1})")
            return name
        if name not in names:
            raise SkillRuntimeError(f"no skill {name!r} in this policy's sequence ({', '.join(names)})")
        return names.index(name)

    # ------------------------------------------------------------------ saved states
    def get_state(self) -> dict[str, Any]:
        """Everything the next steps depend on, as a picklable dict (copies)."""
        state = {"mode": self.mode, "steps": self.steps, "index": self.index, "hold_pose": self.hold_pose,
                 "payload_log": self.payload_log, "effort_log": self.effort_log, "frames_seen": self.frames_seen,
                 "payload": self.payload.__dict__, "skills": self.skills, "start_args": self._start_args,
                 "last_pos": self._last_pos, "sequence": self.sequence.to_json(),
                 "world": None if self.world is None else self.world.get_state()}
        return copy.deepcopy(state)

    def set_state(self, state: dict[str, Any]) -> None:
        """Continue from `get_state`'s dict. The skills already finished come back as they were; a skill captured
        at its start, and every skill after it, are rebuilt from this runtime's sequence (re-tuned or not) and the
        active one started again with the arguments it was started with: the same numbers when nothing was
        re-tuned, the new parameters' path when something was."""
        if state["mode"] != self.mode:
            raise SkillRuntimeError(f"a saved runtime state of mode {state['mode']!r} cannot continue in mode "
                                    f"{self.mode!r}")
        saved_names = [entry.get("skill") for entry in state["sequence"].get("skills", [])]
        if saved_names != self.sequence.names:
            raise SkillRuntimeError("the saved runtime state belongs to another skill sequence: capture it again "
                                    "with this policy")
        state = copy.deepcopy(state)
        self.steps, self.index, self.hold_pose = state["steps"], state["index"], state["hold_pose"]
        self.payload_log, self.effort_log = state["payload_log"], state["effort_log"]
        self.frames_seen, self._start_args, self._last_pos = state["frames_seen"], state["start_args"], state["last_pos"]
        self.payload.__dict__.update(state["payload"])
        if self.world is not None:
            self.world.set_state(state["world"])
        skills = state["skills"]
        active = skills[self.index] if 0 <= self.index < len(skills) else None
        at_start = active is not None and active.t == 0.0 and active.outcome is None and self._start_args is not None
        first_rebuilt = self.index if at_start else self.index + 1
        first_rebuilt = max(first_rebuilt, 0)
        self.skills = skills[:first_rebuilt] + [make_skill(s, self.fps) for s in self.sequence.skills[first_rebuilt:]]
        if at_start:
            self._begin()

    @property
    def done(self) -> bool:
        if self.mode == "replay":
            return self.steps >= len(self._replay)
        return self.index >= len(self.skills)

    @property
    def active_skill(self) -> str:
        if self.mode == "replay":
            return "done" if self.done else "replay"
        if self.index < 0:
            return "perceive"
        return "done" if self.done else self.skills[self.index].name

    @property
    def needs_image(self) -> bool:
        if self.mode == "replay":
            return False
        if self.index < 0:
            return True
        if not self.done and isinstance(self.skills[self.index], VisualServoing):
            return self.skills[self.index].wants_image(self.ctx)
        return False

    def act(self, state_vector: np.ndarray, rgb: np.ndarray | None = None,
            depth_mm: np.ndarray | None = None) -> np.ndarray:
        state = RobotState.from_vector(state_vector)
        self.payload.update(state)
        self._add_effort(state)
        if self.mode == "replay":
            k = min(self.steps, len(self._replay) - 1)
            self.steps += 1
            return self._replay[k].copy()
        if self.hold_pose is None:
            self.hold_pose = (state.pos.copy(), state.quat.copy())
        if self.index < 0:
            return self._perceive(state, rgb, depth_mm)
        if self.done:
            self.steps += 1
            return _action(*self.hold_pose, np.zeros(6))
        skill = self.skills[self.index]
        if isinstance(skill, VisualServoing) and rgb is not None and skill.wants_image(self.ctx):
            self.frames_seen += 1
            self.world.observe(rgb, depth_mm)
            self.world.commit()
            skill.retarget(self.ctx)
        pos, quat, wrench = skill.step(self.ctx, state)
        self.steps += 1
        if skill.outcome is not None:
            self.payload_log.append((skill.name, self.payload.mass))
            self.hold_pose = (pos, quat)
            self._start_next(state)
        return _action(pos, quat, wrench)

    def _add_effort(self, state: RobotState) -> None:
        """The wrist-measured work of the external force over the last step, booked to the skill running."""
        if self._last_pos is not None and 0 <= self.index < len(self.skills):
            work = abs(float(self.payload.contact_force @ (state.pos - self._last_pos)))
            self.effort_log[self.index] += work
            skill = self.skills[self.index]
            if skill.waypoint_work is not None:
                skill.waypoint_work[skill.current_waypoint(self.ctx)] += work
        self._last_pos = state.pos.copy()

    def _perceive(self, state: RobotState, rgb, depth_mm) -> np.ndarray:
        if rgb is not None:
            self.frames_seen += 1
            self.world.observe(rgb, depth_mm)
        self.payload.add_tare_sample()
        self.steps += 1
        if self.steps >= PERCEIVE_STEPS:
            self.world.commit()
            self.payload.finish_tare()
            self._start_next(state)
        return _action(*self.hold_pose, np.zeros(6))

    def _start_next(self, state: RobotState) -> None:
        self.index += 1
        if self.done:
            return
        self._start_args = (copy.deepcopy(state), self.steps * self.dt)
        self._begin()

    def _begin(self) -> None:
        """Start the active skill from `_start_args` (a transition aims at where the next real skill starts)."""
        state, clock = self._start_args
        skill = self.skills[self.index]
        if isinstance(skill, Transition):
            nxt = next((s for s in self.skills[self.index + 1:] if not isinstance(s, Transition)), None)
            if nxt is not None:
                pos, quat = nxt.world_path(self.ctx)
                skill.goal_pose = (pos[0], quat[0])
        skill.start(self.ctx, state, clock)

    # ------------------------------------------------------------------ report
    def report(self) -> dict[str, Any]:
        """Per-skill outcomes, the F/T's estimate of the masses moved, and what perception found."""
        skills = []
        for i, s in enumerate(self.skills if self.mode == "skills" else []):
            outcome = s.outcome or ("running" if i == self.index else "pending")
            skills.append({"skill": s.name, "kind": s.kind, "transition": s.transition, "reference": s.reference,
                           "outcome": outcome, "reason": s.reason,
                           "t_start_s": None if s.t_start is None else round(s.t_start, 3),
                           "t_end_s": None if s.t_end is None else round(s.t_end, 3),
                           "ft_work_j": round(self.effort_log[i], 5)})
            if s.waypoint_work is not None:
                skills[-1]["ft_work_per_waypoint_j"] = [round(float(w), 6) for w in s.waypoint_work]
            flicks = getattr(s, "flick_log", None)
            if flicks:  # a metered pour: each flick's amplitude and what the F/T said it sent off
                skills[-1]["flicks"] = [{"rad": round(a, 4), "sent_kg": round(m, 5)} for a, m in flicks]
                skills[-1]["rolled_from_flick"] = getattr(s, "rolled_from", None)  # METER_ROLL: flicks from here on
        for entry, (name, mass) in zip([e for e in skills if e["outcome"] not in ("running", "pending")], self.payload_log):
            entry["payload_kg_end"] = round(mass, 5)
        return {"mode": self.mode, "skills": skills, "ft_estimate": self._ft_estimate(),
                "perception": [] if self.world is None else [o.as_dict() for o in self.world.objects.values()],
                "all_goals_reached": bool(skills) and all(e["outcome"] == GOAL for e in skills)}

    def _ft_estimate(self) -> dict:
        """What the wrist F/T says moved. Scooped = the payload when the tool came out of the source (end of
        retract); carried = the payload held still before the pour (at the end of transport where the pour did not
        weigh); delivered = the unscoop's two still reads, before the pour and after orienting back (the payload at
        the end of transport minus at the end of the unscoop where a pour did not weigh, and the payload at the
        unscoop's end where it timed out before the read after orienting back: both `delivered_provisional`); lost =
        scooped minus the payload before the pour."""
        by: dict[str, float] = {}
        for name, mass in self.payload_log:
            by.setdefault(name, mass)
        pours = [s for s in self.skills if s.name == "unscoop" and getattr(s, "before_mass", None) is not None]
        pour = pours[0] if pours else None
        scooped = by.get("retract")
        carried = pour.before_mass if pour is not None else by.get("transport")
        left = pour.after_mass if pour is not None else by.get("unscoop")
        provisional = False
        if left is None and pour is not None and pour.outcome is not None and "unscoop" in by:
            # the pour ended without its still read after orienting back (it timed out): the payload at its end
            left, provisional = by["unscoop"], True
        running = self.skills[self.index] if 0 <= self.index < len(self.skills) else None
        if left is None and carried is not None and getattr(running, "still_mass", None) is not None:
            # the episode ended mid-pour: what the scoop held when last still
            left, provisional = running.still_mass, True
        out: dict[str, float | None] = {"scooped_kg": scooped, "carried_kg": carried, "delivered_kg": None,
                                        "lost_kg": None}
        if carried is not None and left is not None:
            out["delivered_kg"] = max(carried - left, 0.0)
        if scooped is not None and carried is not None:
            out["lost_kg"] = max(scooped - carried, 0.0)
        rounded: dict = {k: None if v is None else round(float(v), 5) for k, v in out.items()}
        rounded["delivered_provisional"] = provisional
        return rounded


def _action(pos: np.ndarray, quat: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    q = quat / np.linalg.norm(quat)
    return np.concatenate([pos, q, wrench]).astype(np.float32)


def replay_actions(demo_tool: np.ndarray) -> np.ndarray:
    """The replay baseline's action at every step k, (frames, ACTION_DIM) float32: the demonstrated tool pose of
    frame k (frames the tracker lost bridged by `_bridge`, quaternions w first and kept on one hemisphere by
    `pose_from_xyzw`) as the TCP target, with no wrench. Step k past the end repeats the last row.

    One function for the runtime's `mode="replay"` and for the behaviour-cloning dataset `oneshot learn` derives
    from the demonstration (`bc_dataset`), so what the baseline sends and what a trainer learns cannot drift apart."""
    pos, quat = pose_from_xyzw(_bridge(demo_tool))
    no_wrench = np.zeros(len(WRENCH_NAMES))
    return np.stack([_action(p, q, no_wrench) for p, q in zip(pos, quat)])


def _bridge(poses: np.ndarray) -> np.ndarray:
    """Fill frames the tracker lost (NaN) with the last valid pose before them (the first valid one at the start)."""
    poses = np.array(poses, dtype=float)
    valid = np.all(np.isfinite(poses), axis=1)
    if not valid.any():
        raise SkillRuntimeError("the demonstrated tool trajectory has no valid pose")
    last = poses[np.argmax(valid)]
    for i in range(len(poses)):
        if valid[i]:
            last = poses[i]
        else:
            poses[i] = last
    return poses
