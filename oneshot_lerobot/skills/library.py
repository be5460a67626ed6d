"""The a priori skills of the paper's figure, each a control action with its sensor feedback and goal condition s*.

A skill is parameterized by its demonstration segment Theta_i: the tool's trajectory X_i relative to the segment's
reference object. At its start the skill re-targets X_i to where that object is now (`WorldModel`), so moving a
container moves the motion, and follows it in time with the paper's two control laws:

- eq. 2, the kinematic law, at the skill level: the commanded pose runs along the demonstrated path and is
  corrected by x_{t+1} = x_t + k1 (f + k2 df), f the error between the demonstrated and the measured TCP pose, so a
  tool held back by the bed or by gravity still gets where the demonstration went (the twin's arm loop then applies
  its own eq. 2 set-point filter and eq. 3 impedance law at physics rate);
- eq. 3, the impedance law, for the force-based skills: they also command the wrench F_d that the arm's impedance
  law adds (tau = J^T F_d + ...), e.g. pushing along the scoop's motion through the bed, or pressing on a surface.

Each skill is built from its typed spec (`spec.SkillSpec`: C_i, s*_i, Theta_i and the tunable parameters
self-evaluation and coaching change); `tune_path` applies the tunables to the re-targeted path, and with their
defaults (zeros) leaves it exactly as demonstrated.

Every skill ends on its goal condition ("goal") or on a timeout ("timeout"), and says which and why.
Gains and limits are named, with units, in `SkillGains`; a policy's config can override them by name.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from ..constants import GOAL_TOLERANCE_KG
from ..geometry import (
    min_jerk,
    pose_from_xyzw,
    quat_from_rotvec,
    quat_mul,
    quat_to_matrix,
    rotation_angle,
    rotation_error,
    slerp,
    yaw_pitch_quat,
)
from .poses import sample, smooth_trajectory
from .spec import COACH_ROTATIONS, COACH_TRANSLATIONS, POUR_GOAL, POUR_SKILL, SCOOP_WAYPOINTS, SkillSpec

KINEMATIC, FORCE = "kinematic", "force"
METER_BAND_MARGIN = 0.0003  # kg a metered pour stops inside the coach's band (METER_STOP_SHORT)
ROLL_ROUNDING = 1e-9  # relative: a roll's last step within this of the target arrives
WEIGH_BEFORE, TILT, HOLD, METER, RETURN = "weigh_before", "tilt", "hold", "meter", "return"  # the unscoop's phases
GOAL, TIMEOUT = "goal", "timeout"


@dataclass
class SkillGains:
    """Named gains and limits (SI units). Override any by name: `OneShotConfig.skill_gains={"UNSCOOP_TIME_SCALE": 2}`."""

    TRACK_K1: float = 0.25  # eq. 2: fraction of the tracking error added to the command per control step
    TRACK_K2: float = 0.0  # s, eq. 2 derivative weight on the error's rate
    MAX_POSITION_OFFSET: float = 0.03  # m the command may lead the demonstrated path by (anti-windup)
    MAX_ROTATION_OFFSET: float = 0.25  # rad
    POSITION_TOLERANCE: float = 0.008  # m: a pose goal is reached within this
    ROTATION_TOLERANCE: float = 0.08  # rad
    SETTLE_TIMEOUT: float = 1.5  # s allowed after the demonstrated duration before a skill times out
    BLEND_TIME: float = 0.4  # s over which a skill's start offset (where the last one ended) is blended out
    SPEED_SCALE: float = 1.0  # every skill's duration is divided by this
    SCOOP_TIME_SCALE: float = 1.5  # the robot drags slower than the person did: the balls have time to flow in
    SCOOP_PUSH_FORCE: float = 10.0  # N, F_d along the scoop's motion while it moves through the bed
    SCOOP_SURFACE_FOLLOW: float = 0.0  # share of the bed's measured rise (vs the demonstration's) the scoop's path
    # follows (1: the demonstrated depth below the surface; 0: the demonstrated height, the default). Off: at 1.0 a
    # fuller bed filled the scoop *less* (demo seed 0's policy, trial beds of 289-316 balls: median 31 g followed vs 49 g
    # not; demo seed 404's: 0-8 g vs 12 g), and self-evaluation learned from those trials to fail (make demo: 0/6 after
    # self-evaluation; benchmarks/selfeval.py demo 404: 0% vs 65%). It narrowed one coached policy's spread (sd 16.9 ->
    # 7.8 g on 8 beds), so it stays a gain a policy config may set
    SCOOP_SURFACE_LIMIT: float = 0.015  # m: the most the scoop's path is moved for the surface
    SCOOP_FLOOR_CLEARANCE: float = 0.005  # m: a scoop lowered for a low bed keeps its lowest point this far above the
    # source container's floor (or as demonstrated, where that was lower)
    SCOOP_DEPTH_FLOOR_CLEARANCE: float = 0.001  # m: self-evaluation's deeper drag (`depth_offset`) may scrape the
    # bed's last layer down to this above the floor. The demonstrated drags already run their lowest point 4-6 mm above
    # it (half a 10 mm ball), so SCOOP_FLOOR_CLEARANCE would leave a learned depth no room at all
    UNSCOOP_TIME_SCALE: float = 4.0  # a robot pours slower than the person did: the payload starts to slide at a
    # smaller tilt and trickles off the lip (at 2.5x a 90 g payload left at once and bounced over the far wall)
    UNSCOOP_RETURN_TIME_SCALE: float = 1.5  # the emptied scoop orients back at this fraction of the person's speed
    POUR_LIP_CLEARANCE: float = 0.01  # m: at the pour's peak the scoop's lowest point this far above the goal
    # container's rim (lowered, in proportion to the tilt, where the demonstration poured higher); < 0: as demonstrated
    RETRACT_LIP_RAISE: float = 0.5  # share of a loaded lift over which the lip turns up to CARRY_LIP_ELEVATION (0:
    # lifted as demonstrated, the lip near level: the balls heaped above the walls rolled off the front, dropped onto
    # the bed and bounced over the source's wall, 4-12 g on 5 of 12 design beds of demo seed 303 coached to 100 g;
    # none with 0.5, README: Coaching)
    TRANSPORT_TIME_SCALE: float = 3.0  # the robot carries the loaded scoop slower than the person did (about 0.7 m/s)
    CARRY_LIP_ELEVATION: float = 0.3  # rad: the scoop's lip at least this far above its back while carried, so what is
    # heaped above the walls rolls back, not off the open front (the demonstrations carried at 0.07-0.14); < 0: as
    # demonstrated
    FILLED_MIN_MASS: float = 0.010  # kg: s* "filled" holds above this payload
    EMPTY_MAX_MASS: float = 0.004  # kg: s* "empty" holds below this payload (about one ball)
    EMPTY_HOLD_TIME: float = 0.3  # s the payload must stay below EMPTY_MAX_MASS
    POUR_HOLD_TIMEOUT: float = 3.0  # s the scoop stays tilted waiting to be empty
    POUR_STALL_TIME: float = 0.6  # s at the tilt without the payload falling by POUR_STALL_MASS: the pour is over
    POUR_STALL_MASS: float = 0.002  # kg (half a ball)
    POUR_WEIGH_TIME: float = 0.5  # s the tool is held still before and after the pour so the F/T reads its payload
    POUR_WEIGH_TIMEOUT: float = 1.5  # s at most spent waiting for each of those still reads
    WEIGH_SETTLE_WINDOW: float = 0.1  # s: a still read of the payload counts once the reading has changed by at
    WEIGH_SETTLE_MASS: float = 0.0005  # kg (an eighth of a ball) at most over this window. A tool slow enough to
    # count as still reads its deceleration, and balls still rolling in the scoop after a flick or the return read
    # 2-3.5 g off: the metered pour took them for balls still to go and flicked once more (and overshot), and the
    # F/T's delivered quantity was 3 g heavy
    # The metered pour (`unscoop.pour_goal`): steel balls leave an open-front scoop all at once once its floor
    # passes level, but a short flick nose down and back, at a tilt just short of that, sends off only the balls
    # nearest the lip (on the twin 0-3 balls a flick of 0.05-0.1 rad, 10-45 g one of 0.15 rad)
    METER_LIP_ELEVATION: float = 0.06  # rad: a metered pour tilts no further than this, the floor's open front still
    # above its back (the twin: at 0.08 rad nothing leaves a still scoop, at 0.03 the heap above the walls does)
    METER_FLICK_PITCH: float = 0.04  # rad, the first flick's amplitude (nose down, about the tool's y axis)
    METER_FLICK_MIN: float = 0.03  # rad: the smallest flick, used once a flick sent off more than was left to go
    METER_FLICK_MAX: float = 0.25  # rad: flicks that send nothing off grow up to this
    METER_FLICK_GROWTH: float = 1.3  # a flick that sent off less than METER_GROW_SHARE of what is left to go (or
    # less than half a ball, POUR_STALL_MASS) grows by this; one that sent off more than is left to go shrinks by it
    METER_GROW_SHARE: float = 0.25
    METER_NEAR: float = 0.02  # kg (5 balls) still to go, within which the flicks start again gentler
    METER_NEAR_GROWTH: float = 1.15  # and grow by this only after a flick that sent nothing
    # ... from METER_FLICK_MIN; but they start again at METER_NEAR_RESTART of the last flick that sent balls off
    # where the climb back to it from METER_FLICK_MIN would take more than METER_NEAR_CLIMB_MAX flicks (a payload
    # that has thinned needs large flicks: 91 g of a 100 g pour had left at 0.25 rad, and the climb from 0.03 rad
    # ran the pour out of time with 64 g still in the scoop), or where the pour is past METER_HURRY_SHARE of
    # METER_TIMEOUT. On a short pour of a full scoop the gentle climb shakes the balls to the lip so that they leave
    # one or two at a time (restarting higher on every pour overshot more)
    METER_HURRY_SHARE: float = 0.5
    METER_NEAR_RESTART: float = 0.75
    METER_NEAR_CLIMB_MAX: int = 6  # flicks (about 3 s)
    METER_LAST: float = 0.0  # kg still to go within which (0: never, the default) a flick that sent balls off is
    METER_LAST_BACKOFF: float = 1.0  # followed by one at this share of it, and one that sent nothing grows by
    METER_LAST_GROWTH: float = 1.15  # this instead of METER_NEAR_GROWTH: at 100 g the last one or two balls of a pour
    # left with two or more others after 10 of 32 sends (a 3-ball cluster from 23 balls is 106.9 g, a miss), and
    # the more so the larger the flick (0.2-0.25 rad: 12 of 36). Off by default until the benchmarks measure it
    # (README, Coaching: design beds 0.009 kg, 0.85, 1.07 with METER_FLICK_PITCH 0.06)
    METER_ROLL: float = -0.2  # rad (0: never; negative: the tool's +y side down) the scoop rolls about its lip's axis
    # (the tool's x) once
    METER_ROLL_WITHIN: float = 0.02  # kg (or less) are still to go: the balls left gather against one side wall, so
    # the front row at the lip's low corner is one or two balls wide, not the five of the level floor, and a flick
    # can send off only those (pouring from the corner, as a person measures a little out of a scoop)
    METER_ROLL_MAX_LOAD: float = 0.07  # kg: and the scoop holds no more than this, a layer thinner than its floor's
    # (30 balls, 123 g): a heaped scoop rolled sheds balls over the low corner (design beds, 25 g from a full scoop
    # rolled at once: 3 of 8 pours of demo seed 303 overshot by 8 g, none level). Design beds at 100 g (suite seed
    # 3000, 72 beds, README: Coaching): 55 within +-5 g rolled, 40 level
    METER_ROLL_FLICK: float = 0.12  # rad (0: as they were) the flicks start again from no more than this once rolled
    # (rolled, they had started at about 0.19 rad, and those of 0.16 rad or more sent three balls or more 17 times
    # in 54). On design beds at 0.12 rad the clusters went (4 in 91 sends) but the climb back ran pours out of the
    # 12 s (27/36 against 30/36); with METER_TIMEOUT 16 s 60/72 against 55/72 (README: Coaching, the last ball)
    METER_ROLL_RATE: float = 0.5  # rad/s the roll is turned in (and out on the way back): a turn at once would throw the
    # front row off
    METER_TILT_STEP: float = 0.02  # rad the held tilt goes further each time the largest flick sent nothing
    METER_TILT_MAX: float = 0.15  # rad: the most it goes further (past level: the floor's front 5 deg down)
    METER_FLICK_TIME: float = 0.1  # s the flick's turn is commanded before the scoop is turned back
    METER_READ_TIME: float = 0.25  # s the scoop is held still after a flick before the F/T is read, and then until
    # the reading has settled (WEIGH_SETTLE_MASS), or METER_READ_MAX has passed
    METER_READ_MAX: float = 0.6  # s
    METER_STOP_SHORT: float = GOAL_TOLERANCE_KG - METER_BAND_MARGIN  # kg (4.7 g): the pour ends once the F/T says
    # no more than this is left to go: inside the coach's band by about the F/T's median error on a delivered
    # quantity. Another flick from a heap sends three balls or more now and then, so a pour already inside the
    # band stops there: with 4 g (just under a ball) a 25 g pour five balls in (20.5 g, 4.5 g to go) flicked
    # again, and all 6 overshoots of demo seed 202's coached 25 g evals (32.9 and 41.1 g) were that flick
    # sending 12-21 g. At 15, 35 and 100 g no whole number of balls lies 4.0-4.7 g short of the goal, so there
    # only a read at least 1 g heavy could stop a pour a ball earlier than before
    METER_TIMEOUT: float = 16.0  # s of flicking at most: then the pour ends with what it delivered (12 s ran 4 of
    # 36 rolled pours of 100 g out of time once METER_ROLL_FLICK climbs back from 0.12 rad)
    CONTACT_FORCE: float = 8.0  # N, F_d of move-to-contact and move-with-contact
    GUARD_FORCE: float = 4.0  # N of contact that stops a guarded move
    GUARD_SPEED: float = 0.03  # m/s a guarded or contact move keeps going at after its path ended
    TRANSITION_SPEED: float = 0.15  # m/s of a transition skill (no demonstrated segment)
    TRANSITION_MIN_TIME: float = 0.6  # s
    SERVO_PERCEIVE_EVERY: float = 10  # control steps between camera looks in visual servoing

    @classmethod
    def with_overrides(cls, overrides: dict | None) -> SkillGains:
        gains = cls()
        names = {f.name for f in fields(cls)}
        for key, value in (overrides or {}).items():
            if key not in names:
                raise ValueError(f"unknown skill gain {key!r}: known gains are {', '.join(sorted(names))}")
            setattr(gains, key, float(value))
        return gains


@dataclass
class SkillContext:
    world: object  # WorldModel
    payload: object  # PayloadSensor
    gains: SkillGains
    dt: float  # s, one control step


class Skill:
    """Follow a world-frame path in time with the eq. 2 tracker; subclasses add wrench targets and goal conditions."""

    name = "skill"
    kind = KINEMATIC

    def __init__(self, spec: SkillSpec, fps: float) -> None:
        if not isinstance(spec, SkillSpec):
            raise TypeError(f"{type(self).__name__} takes a SkillSpec (SkillSpec.from_json(entry) for a JSON entry), "
                            f"got {type(spec).__name__}")
        self.spec = spec
        self.fps = fps
        self.reference = spec.reference_object
        self.goal_state = spec.goal_state
        self.transition = spec.transition
        self.relative = np.array(spec.relative_trajectory, dtype=float)
        self.outcome: str | None = None
        self.reason = ""
        self.t = 0.0
        self.t_start = self.t_end = None
        self.waypoint_work: np.ndarray | None = None  # J of F/T work per waypoint (skills tuned per waypoint)

    # ------------------------------------------------------------------ set-up
    def time_scale(self, gains: SkillGains) -> float:
        return 1.0 / gains.SPEED_SCALE

    def world_path(self, ctx: SkillContext) -> tuple[np.ndarray, np.ndarray]:
        """X_i re-targeted: the relative trajectory composed with the reference object's frame now, then the spec's
        tunable parameters applied (`tune_path`)."""
        rel_pos, rel_quat = pose_from_xyzw(self.relative)
        rel_pos, rel_quat = smooth_trajectory(rel_pos, rel_quat)
        origin, rot = ctx.world.frame(self.reference)
        ref_quat = ctx.world.objects[self.reference].pose[3:]
        pos = origin + rel_pos @ rot.T
        quats = np.stack([quat_mul(ref_quat, q) for q in rel_quat])
        pos, quats = self.tune_path(pos, quats)
        return self.coach_path(ctx, pos, quats)

    def coach_path(self, ctx: SkillContext, pos: np.ndarray, quats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The coach's offsets (`coach_<axis>` tunables) applied to the whole path: a move along the reference
        object's axes, a turn about the tool's own axes. None set: the path as it is."""
        offsets = self.spec.coach_offsets()
        if not offsets:
            return pos, quats
        _, rot = ctx.world.frame(self.reference)
        turn = coach_rotation(offsets)
        return pos + coach_move(offsets, rot), np.stack([quat_mul(q, turn) for q in quats])

    def tune_path(self, pos: np.ndarray, quats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The world path with this skill's tunable parameters applied; a skill with none keeps it as it is."""
        return pos, quats

    def start(self, ctx: SkillContext, state, clock: float) -> None:
        self.path_pos, self.path_quat = self.world_path(ctx)
        self.duration = max(len(self.path_pos) - 1, 1) / self.fps * self.time_scale(ctx.gains)
        # where the previous skill left the tool, relative to this path's start: blended out over BLEND_TIME
        self.start_offset = np.concatenate([state.pos - self.path_pos[0], rotation_error(state.quat, self.path_quat[0])])
        self.offset = np.zeros(6)
        self.last_error = None
        self.t = 0.0
        self.t_start = clock
        self.outcome = None

    # ------------------------------------------------------------------ per step
    def progress(self, ctx: SkillContext, state) -> float:
        """Index into the path for the current time (subclasses may hold or stretch it)."""
        return min(self.t / self.duration, 1.0) * (len(self.path_pos) - 1)

    def desired(self, ctx: SkillContext, state) -> tuple[np.ndarray, np.ndarray]:
        pos, quat = sample(self.path_pos, self.path_quat, self.progress(ctx, state))
        blend = 1.0 - min_jerk(self.t / ctx.gains.BLEND_TIME) if ctx.gains.BLEND_TIME > 0 else 0.0
        if blend > 0:
            pos = pos + blend * self.start_offset[:3]
            quat = quat_mul(quat_from_rotvec(blend * self.start_offset[3:]), quat)
        return pos, quat

    def wrench(self, ctx: SkillContext, state, desired) -> np.ndarray:
        return np.zeros(6)

    def step(self, ctx: SkillContext, state) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One control step: (TCP target position, quaternion w x y z, wrench F_d) for the arm."""
        g = ctx.gains
        pos, quat = self.desired(ctx, state)
        error = np.concatenate([pos - state.pos, rotation_error(quat, state.quat)])
        d_error = np.zeros(6) if self.last_error is None else (error - self.last_error) / ctx.dt
        self.last_error = error
        if self.tracking():  # eq. 2 on the command: x_{t+1} = x_t + k1 (f + k2 df), with its lead over the path bounded
            self.offset += g.TRACK_K1 * (error + g.TRACK_K2 * d_error)
            self.offset[:3] = _clip_norm(self.offset[:3], g.MAX_POSITION_OFFSET)
            self.offset[3:] = _clip_norm(self.offset[3:], g.MAX_ROTATION_OFFSET)
        cmd_pos = pos + self.offset[:3]
        cmd_quat = quat_mul(quat_from_rotvec(self.offset[3:]), quat)
        wrench = self.wrench(ctx, state, (pos, quat))
        self.t += ctx.dt
        self.check(ctx, state, error)
        return cmd_pos, cmd_quat, wrench

    def tracking(self) -> bool:
        """Whether eq. 2 integrates the tracking error into the command's lead this step (False: the lead is held)."""
        return True

    # ------------------------------------------------------------------ ending
    @staticmethod
    def within_tolerance(ctx: SkillContext, error: np.ndarray, scale: float = 1.0) -> bool:
        """The pose error (position, rotation) within `scale` times the pose tolerances."""
        g = ctx.gains
        return (float(np.linalg.norm(error[:3])) <= scale * g.POSITION_TOLERANCE
                and float(np.linalg.norm(error[3:])) <= scale * g.ROTATION_TOLERANCE)

    def pose_reached(self, ctx: SkillContext, error: np.ndarray) -> bool:
        return self.t >= self.duration and self.within_tolerance(ctx, error) and ctx.payload.settled

    def goal_reached(self, ctx: SkillContext, state, error: np.ndarray) -> bool:
        """s*: by default the demonstrated end pose, re-targeted."""
        return self.pose_reached(ctx, error)

    def timeout(self, ctx: SkillContext) -> float:
        return self.duration + ctx.gains.SETTLE_TIMEOUT

    def check(self, ctx: SkillContext, state, error: np.ndarray) -> None:
        if self.goal_reached(ctx, state, error):
            self.finish(GOAL, self.goal_description(ctx))
        elif self.t >= self.timeout(ctx):
            self.finish(TIMEOUT, self.timeout_description(ctx, error))

    def goal_description(self, ctx: SkillContext) -> str:
        return "end pose reached"

    def timeout_description(self, ctx: SkillContext, error: np.ndarray) -> str:
        return (f"end pose not reached in {self.timeout(ctx):.1f} s (off by {1000 * np.linalg.norm(error[:3]):.0f} mm, "
                f"{math.degrees(np.linalg.norm(error[3:])):.0f} deg)")

    def finish(self, outcome: str, reason: str) -> None:
        self.outcome = outcome
        self.reason = reason
        self.t_end = self.t_start + self.t if self.t_start is not None else None


def coach_move(offsets: dict[str, float], rot: np.ndarray) -> np.ndarray:
    """The coached move (m): the x, y, z offsets along the reference object's axes (`rot`'s columns)."""
    return sum((offsets.get(axis, 0.0) * rot[:, i] for i, axis in enumerate(COACH_TRANSLATIONS)), np.zeros(3))


def tilt_from_start(quats: np.ndarray) -> np.ndarray:
    """The angle (rad) of each orientation of a path from its first."""
    return np.array([rotation_angle(q, quats[0]) for q in quats], dtype=float)


def tilt_weights(quats: np.ndarray) -> np.ndarray:
    """Each pose's tilt from the path's start over the peak tilt (0 at the start, 1 at the peak; ones if flat)."""
    tilt = tilt_from_start(quats)
    peak = float(tilt.max())
    return tilt / peak if peak > 0 else np.ones(len(quats))


def coach_rotation(offsets: dict[str, float], scale: float = 1.0) -> np.ndarray:
    """The quaternion of the coached turn (roll, pitch, yaw about the tool's own x, y, z, applied in that order),
    each angle times `scale`."""
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for i, axis in enumerate(COACH_ROTATIONS):
        angle = scale * offsets.get(axis, 0.0)
        if angle:
            q = quat_mul(q, quat_from_rotvec(angle * np.eye(3)[i]))
    return q


def pitch_along(quats: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Each orientation of a path pitched about its own y axis by the offset (rad) interpolated at its index from
    K offsets at K waypoints spread evenly from the first to the last pose."""
    n = len(quats)
    waypoints = np.linspace(0.0, n - 1.0, len(offsets)) if len(offsets) > 1 else np.zeros(1)
    pitch = np.interp(np.arange(n, dtype=float), waypoints, offsets) if len(offsets) > 1 else np.full(n, offsets[0])
    return np.stack([quat_mul(q, yaw_pitch_quat(0.0, float(p))) for q, p in zip(quats, pitch)])


def lip_elevation(quat: np.ndarray) -> float:
    """The angle (rad) of the scoop's floor to the horizontal in the tool orientation `quat`, positive with the open
    front (the tool's +x, `tool_hull`) up."""
    return math.asin(float(np.clip(quat_to_matrix(quat)[2, 0], -1.0, 1.0)))


def lip_raised(quats: np.ndarray, least: float, weights: np.ndarray | None = None) -> np.ndarray:
    """`quats` pitched (about the tool's y axis) so that the scoop's lip is at least `least` rad above its back,
    by `weights` (0..1 per pose, default 1) of the pitch each pose lacks; `least` < 0 leaves them as they are."""
    if least < 0:
        return quats
    weights = np.ones(len(quats)) if weights is None else weights
    out = []
    for q, w in zip(quats, weights):
        elevation = lip_elevation(q)
        out.append(quat_mul(q, yaw_pitch_quat(0.0, -w * (least - elevation))) if elevation < least else q)
    return np.stack(out)


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


# ---------------------------------------------------------------------- kinematic skills (eq. 2)
class Approach(Skill):
    """Move the (empty) tool to the pre-interaction pose near the reference object."""

    name = "approach"


class Transport(Skill):
    """Carry the loaded tool to the goal object, holding its orientation as demonstrated."""

    name = "transport"

    def time_scale(self, gains) -> float:
        return gains.TRANSPORT_TIME_SCALE / gains.SPEED_SCALE

    def world_path(self, ctx):
        """Carried with the lip at least CARRY_LIP_ELEVATION above the back (a pitch about the tool's y axis), so
        what is heaped above the walls rolls back into the bowl rather than off the open front."""
        pos, quats = super().world_path(ctx)
        return pos, lip_raised(quats, ctx.gains.CARRY_LIP_ELEVATION)


class Grasp(Skill):
    """Reach the grasp pose. On the twin the scoop is fixed in the hand, so grasping is reaching the pose."""

    name = "grasp"


class Retract(Skill):
    """Lift the tool out of the reference object; s* includes the demonstrated tool state (filled or empty)."""

    name = "retract"

    def world_path(self, ctx):
        """A loaded scoop's lip turns up to CARRY_LIP_ELEVATION as it lifts (none at the bed, all of it once
        RETRACT_LIP_RAISE of the lift has passed): the demonstrated lift held the lip near level, and the balls
        heaped above the walls rolled off the front, fell onto the bed from the height of the lift and bounced over
        the source's wall."""
        pos, quats = super().world_path(ctx)
        share = ctx.gains.RETRACT_LIP_RAISE
        if share <= 0 or self.goal_state.get("tool_state") != "filled" or len(quats) < 2:
            return pos, quats
        ramp = np.clip(np.linspace(0.0, 1.0 / share, len(quats)), 0.0, 1.0)
        return pos, lip_raised(quats, ctx.gains.CARRY_LIP_ELEVATION, ramp)

    def goal_reached(self, ctx, state, error) -> bool:
        if not self.pose_reached(ctx, error):
            return False
        if self.goal_state.get("tool_state") == "filled":
            return ctx.payload.mass >= ctx.gains.FILLED_MIN_MASS
        return True

    def goal_description(self, ctx) -> str:
        return f"lifted, payload {1000 * ctx.payload.mass:.0f} g"

    def timeout_description(self, ctx, error) -> str:
        if self.goal_state.get("tool_state") == "filled" and ctx.payload.mass < ctx.gains.FILLED_MIN_MASS:
            return (f"the tool came up with {1000 * ctx.payload.mass:.0f} g, below the "
                    f"{1000 * ctx.gains.FILLED_MIN_MASS:.0f} g of s* 'filled'")
        return super().timeout_description(ctx, error)


class VisualServoing(Skill):
    """Follow the path while re-measuring the reference object every few steps (it may move)."""

    name = "visual_servoing"

    def wants_image(self, ctx: SkillContext) -> bool:
        every = max(int(ctx.gains.SERVO_PERCEIVE_EVERY), 1)
        return int(round(self.t / ctx.dt)) % every == 0

    def retarget(self, ctx: SkillContext) -> None:
        self.path_pos, self.path_quat = self.world_path(ctx)


class _ContactSeeking(Skill):
    """A move that looks for contact: along its path, then on along the path's direction at GUARD_SPEED until it
    feels the surface; contact is measured against the F/T's reading at the skill's start."""

    def start(self, ctx, state, clock) -> None:
        super().start(ctx, state, clock)
        direction = self.path_pos[-1] - self.path_pos[0]
        n = float(np.linalg.norm(direction))
        self.direction = direction / n if n > 1e-6 else np.array([0.0, 0.0, -1.0])
        self.extension = 0.0
        self.baseline = ctx.payload.contact_force.copy()

    def desired(self, ctx, state):
        pos, quat = super().desired(ctx, state)
        if self.t > self.duration:
            self.extension += ctx.gains.GUARD_SPEED * ctx.dt
        return pos + self.extension * self.direction, quat


class GuardedMove(_ContactSeeking):
    """Move along the path until the F/T feels contact (s*: contact); continue slowly past the path's end."""

    name = "guarded_move"

    def contact(self, ctx) -> float:
        return float(np.linalg.norm(ctx.payload.contact_force - self.baseline))

    def goal_reached(self, ctx, state, error) -> bool:
        return self.contact(ctx) >= ctx.gains.GUARD_FORCE

    def goal_description(self, ctx) -> str:
        return f"contact felt ({self.contact(ctx):.1f} N)"

    def timeout_description(self, ctx, error) -> str:
        return f"no contact within {self.timeout(ctx):.1f} s (felt {self.contact(ctx):.1f} N)"


def tool_hull(db) -> np.ndarray | None:
    """The scoop's bowl as its 8 corners in the tool frame (m; open front at +x), from the object database (None
    where it has no scoop)."""
    tool = next((o for o in db if o.shape == "scoop"), None)
    if tool is None:
        return None
    d = tool.dimensions
    L, W, H, w = (float(d[k]) for k in ("bowl_length", "bowl_width", "wall_height", "wall"))
    return np.array([[x, y, z] for x in (-L / 2 - w, L / 2) for y in (-W / 2 - w, W / 2 + w) for z in (-w, H)])


def hull_bottom(hull: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> float:
    """The height (m, world z) of the scoop's lowest corner with the tool at `pos`, `quat` (w x y z)."""
    return float(pos[2] + np.min(hull @ quat_to_matrix(quat)[2]))


# ---------------------------------------------------------------------- force-based skills (eq. 3)
class Scoop(Skill):
    """Drive the scoop through the bed along the demonstrated (re-targeted) path. Force-based: besides the pose it
    commands F_d along the motion, the push a person gives against the bed's resistance, and eq. 2's correction
    makes up for what the bed still holds back. s*: the demonstrated end pose, in the bed, reached."""

    name = "scoop"
    kind = FORCE

    def time_scale(self, gains) -> float:
        return gains.SCOOP_TIME_SCALE / gains.SPEED_SCALE

    def tune_path(self, pos, quats):
        """`orientation_offsets`: a pitch offset (tool y axis, nose down positive) at K waypoints spread evenly over
        the path, linear in between (one waypoint: the same offset everywhere). All zero: the path untouched."""
        offsets = np.asarray(self.spec.tunables.get("orientation_offsets", ()), dtype=float)
        if not np.any(offsets):
            return pos, quats
        return pos, pitch_along(quats, offsets)

    def world_path(self, ctx):
        """The demonstrated path moved by SCOOP_SURFACE_FOLLOW times the bed's measured rise over the demonstration's
        (`WorldModel.surface_shift`; nothing where no depth was seen, e.g. under lerobot-eval), its lowest point
        never lower than SCOOP_FLOOR_CLEARANCE above the container's floor (a thin bed), and then by
        self-evaluation's `depth_offset` (m, negative deeper), never lower than SCOOP_DEPTH_FLOOR_CLEARANCE."""
        pos, quats = super().world_path(ctx)
        gains = ctx.gains
        rise = gains.SCOOP_SURFACE_FOLLOW * ctx.world.surface_shift(gains.SCOOP_SURFACE_LIMIT)
        depth = float(self.spec.tunables.get("depth_offset", 0.0))
        hull = tool_hull(ctx.world.estimator.objects)
        if (rise < 0 or depth < 0) and hull is not None and self.reference in ctx.world.objects:
            origin, _ = ctx.world.frame(self.reference)
            above_floor = min(hull_bottom(hull, p, q) for p, q in zip(pos, quats)) - float(origin[2])
            rise = max(rise, -max(above_floor - gains.SCOOP_FLOOR_CLEARANCE, 0.0))
            depth = max(depth, -max(above_floor + rise - gains.SCOOP_DEPTH_FLOOR_CLEARANCE, 0.0))
        rise += depth
        if rise == 0.0:
            return pos, quats
        pos = pos.copy()
        pos[:, 2] += rise
        return pos, quats

    def start(self, ctx, state, clock) -> None:
        super().start(ctx, state, clock)
        self.waypoint_work = np.zeros(len(self.spec.tunables.get("orientation_offsets", ())) or SCOOP_WAYPOINTS)

    def current_waypoint(self, ctx) -> int:
        """The waypoint (of K spread evenly along the path) nearest to where the drag is now: the F/T work of each
        step is booked to it, the per-waypoint effort self-evaluation's Q-learning is rewarded with."""
        share = self.progress(ctx, None) / max(len(self.path_pos) - 1, 1)
        return int(round(share * (len(self.waypoint_work) - 1)))

    def wrench(self, ctx, state, desired) -> np.ndarray:
        u = self.progress(ctx, state)
        i = min(int(u), len(self.path_pos) - 2)
        if i < 0 or self.t >= self.duration:
            return np.zeros(6)
        direction = self.path_pos[i + 1] - self.path_pos[i]
        n = float(np.linalg.norm(direction))
        if n < 1e-6:
            return np.zeros(6)
        return np.concatenate([ctx.gains.SCOOP_PUSH_FORCE * direction / n, np.zeros(3)])

    def goal_reached(self, ctx, state, error) -> bool:
        """The drag has run its course and the tool is where it ended, within twice the pose tolerance (the bed
        holds a scoop back; what matters is that it went through, not the last millimetre)."""
        return self.t >= self.duration and self.within_tolerance(ctx, error, scale=2.0)

    def goal_description(self, ctx) -> str:
        return "drag through the bed completed"


class Unscoop(Skill):
    """Weigh the payload still, tilt the scoop over the goal container as demonstrated (slower, lower), hold the tilt
    until the F/T says the scoop is empty (s*: empty) or the payload stopped falling (a coached partial pour), come
    back as demonstrated and weigh again: the F/T's delivered quantity is the difference of the two still reads.

    A metered pour (tunable `pour_goal` > 0, set by coaching) delivers a chosen mass. Steel balls leave an open-front
    scoop all at once once its floor passes level, so a tilt alone cannot stop part way. It tilts only until the
    floor's front is METER_LIP_ELEVATION above level, and then flicks: a short turn nose down and back sends off
    only the balls nearest the lip. After each flick the scoop is held still and weighed (the F/T, as before the
    pour) once the reading has settled: balls still rolling in the scoop read heavy. A flick that sent little grows,
    one that sent more than was left to go shrinks, and within METER_NEAR of the goal the flicks start again gentler
    (below what last sent balls off). Within METER_ROLL_WITHIN of the goal the scoop first rolls about its lip's
    axis (METER_ROLL): the balls left gather against one side wall, and the flicks pour from the lip's low corner,
    where the front row is a ball or two wide, not the five of a level floor (a cluster of three from 23 balls is
    a miss at 100 g). The pour ends once the goal has left to within METER_STOP_SHORT (inside the coach's band:
    one more flick from a heap may send a cluster past it), the scoop is empty or
    METER_TIMEOUT has passed. Then the scoop rolls back and turns back the way it came, keeping the rest, and is
    weighed."""

    name = POUR_SKILL
    kind = FORCE

    def time_scale(self, gains) -> float:
        return gains.UNSCOOP_TIME_SCALE / gains.SPEED_SCALE

    def tune_path(self, pos, quats):
        """`pour_pitch_offset`: extra pitch (tool y axis, nose down positive) in proportion to how far the pour has
        tilted from its start (the full offset at the peak), so the pour leaves and returns as demonstrated."""
        offset = float(self.spec.tunables.get("pour_pitch_offset", 0.0))
        if offset == 0.0:
            return pos, quats
        weight = tilt_weights(quats)
        return pos, np.stack([quat_mul(q, yaw_pitch_quat(0.0, offset * w)) for q, w in zip(quats, weight)])

    def world_path(self, ctx):
        pos, quats = super().world_path(ctx)
        return self.lower_pour(ctx, pos, quats)

    def coach_path(self, ctx, pos, quats):
        """A coached turn is the pour itself: from the demonstrated start the scoop turns by the coached angles in
        step with the demonstrated tilt (the full turn at its peak), holds, and turns back; a coached move shifts
        the whole pour."""
        offsets = self.spec.coach_offsets()
        turns = {a: v for a, v in offsets.items() if a in COACH_ROTATIONS and v}
        if any(a in COACH_TRANSLATIONS for a in offsets):
            pos = pos + coach_move(offsets, ctx.world.frame(self.reference)[1])
        if not turns:
            return pos, quats
        return pos, np.stack([quat_mul(quats[0], coach_rotation(turns, float(w))) for w in tilt_weights(quats)])

    def lower_pour(self, ctx, pos, quats):
        """Lower the pour, in proportion to the tilt, until the scoop's lowest point at the peak is
        POUR_LIP_CLEARANCE above the goal container's rim: steel balls dropped from higher bounce over its walls."""
        clearance = ctx.gains.POUR_LIP_CLEARANCE
        db = ctx.world.estimator.objects
        if clearance < 0 or self.reference not in db:
            return pos, quats
        dims = db[self.reference].dimensions
        hull = tool_hull(db)
        if hull is None or "inner_height" not in dims:
            return pos, quats
        origin, rot = ctx.world.frame(self.reference)
        rim_z = float(origin[2] + rot[2, 2] * float(dims["inner_height"]))
        tilt = tilt_from_start(quats)
        k = int(np.argmax(tilt))
        lowest = hull_bottom(hull, pos[k], quats[k])
        drop = lowest - (rim_z + clearance)
        if drop <= 0 or tilt[k] <= 0:
            return pos, quats
        pos = pos.copy()
        pos[:, 2] -= drop * tilt / tilt[k]
        return pos, quats

    def start(self, ctx, state, clock) -> None:
        super().start(ctx, state, clock)
        self.peak = int(np.argmax(tilt_from_start(self.path_quat)))
        self.u = 0.0
        self.phase = WEIGH_BEFORE
        self.phase_t = 0.0
        self.held = 0.0
        self.empty_for = 0.0
        self.emptied = False  # s*: empty
        self.stalled = False  # the payload stopped falling at the tilt (a partial pour's end)
        self._falling_ref: tuple[float, float] | None = None  # (mass, t) of the last fall by POUR_STALL_MASS
        self.before_mass: float | None = None  # the F/T payload held still before the pour
        self.after_mass: float | None = None  # ... and after orienting back
        self.still_mass: float | None = None  # the payload while the tilt was last held
        self.goal_mass = float(self.spec.tunables.get(POUR_GOAL, 0.0))  # kg, > 0: a metered pour
        self.metered = False  # the metered pour's F/T says the goal has left
        self.flick_log: list[tuple[float, float]] = []  # (amplitude rad, kg the F/T said it sent off) per flick
        self.flick_amplitude = ctx.gains.METER_FLICK_PITCH
        self.near = False  # within METER_NEAR of the goal
        self.extra_tilt = 0.0  # rad nose down beyond METER_LIP_ELEVATION, where the largest flicks sent nothing
        self._flick_left = 0  # control steps of the current flick still to command
        self._meter_t = 0.0
        self._last_read: float | None = None  # kg, the payload read still after the last flick
        # kg, the payload over the last WEIGH_SETTLE_WINDOW (and the step now)
        self._recent: deque[float] = deque(maxlen=self._settle_samples(ctx))
        self._back_for = 0.0  # s held at the end pose (a metered pour: its start) after the return
        self._sending_amplitude: float | None = None  # rad, the last flick that sent balls off
        self._lead_held = False  # this step holds the tracker's lead (`tracking`)
        self.roll = 0.0  # rad about the tool's x the metered pour has rolled to (METER_ROLL), turned at METER_ROLL_RATE
        self._rolled = False  # the scoop rolled since the last read: the next read is of the roll, not of a flick
        self.rolled_from: int | None = None  # the first flick (index into flick_log) made rolled

    def progress(self, ctx, state) -> float:
        return self.u

    @property
    def delivered_mass(self) -> float | None:
        """What left the scoop, as the F/T weighed it still before and after the pour (kg)."""
        if self.before_mass is None or self.after_mass is None:
            return None
        return max(self.before_mass - self.after_mass, 0.0)

    def _settled(self, ctx) -> bool:
        """The payload reading changed by at most WEIGH_SETTLE_MASS over the last WEIGH_SETTLE_WINDOW."""
        window = self._settle_samples(ctx)
        return len(self._recent) == window and max(self._recent) - min(self._recent) <= ctx.gains.WEIGH_SETTLE_MASS

    @staticmethod
    def _settle_samples(ctx) -> int:
        return max(int(round(ctx.gains.WEIGH_SETTLE_WINDOW / ctx.dt)), 1) + 1

    def _weighed(self, ctx, held: float) -> bool:
        """A still read before or after the pour: the tool still and held at the pose for POUR_WEIGH_TIME (a slow
        arrival counts as still while it decelerates), and the reading settled or held POUR_WEIGH_TIMEOUT."""
        g = ctx.gains
        return (ctx.payload.still_for >= g.POUR_WEIGH_TIME and held >= g.POUR_WEIGH_TIME
                and (self._settled(ctx) or held >= g.POUR_WEIGH_TIMEOUT))

    def step(self, ctx, state):
        g = ctx.gains
        mass = ctx.payload.mass
        self.phase_t += ctx.dt
        self._recent.append(mass)
        self._lead_held = False
        self._turn_roll(ctx)
        last = len(self.path_pos) - 1.0
        rate = last * ctx.dt / self.duration
        if self.phase == WEIGH_BEFORE:  # held at the start until the F/T reads the payload still
            if self._weighed(ctx, self.phase_t) or self.phase_t >= g.POUR_WEIGH_TIMEOUT:
                self.before_mass = mass
                self.phase, self.phase_t = TILT, 0.0
        elif self.phase == TILT:
            self.u = min(self.u + rate, float(self.peak))
            if self.goal_mass > 0 and self._lip_elevation(self.u) <= g.METER_LIP_ELEVATION:
                self.phase, self.phase_t = METER, 0.0  # a metered pour tilts only to where the floor is near level
            elif self.u >= self.peak:
                self.phase, self.phase_t = (METER if self.goal_mass > 0 else HOLD), 0.0
        elif self.phase == METER:  # flick, hold still, weigh: until the goal has left
            self._meter(ctx, mass)
            self._lead_held = self.phase == METER  # held while metering (the step it ends on tracks again)
        elif self.phase == HOLD:  # the balls are still leaving: hold the tilt
            self.held += ctx.dt
            self._watch_the_fall(ctx, mass)
            if self.emptied or self.stalled or self.held >= g.POUR_HOLD_TIMEOUT:
                self.phase, self.phase_t = RETURN, 0.0
        elif self.phase == RETURN:  # nothing left to trickle: orient back faster than the tilt went
            speed = rate * g.UNSCOOP_TIME_SCALE / g.UNSCOOP_RETURN_TIME_SCALE
            if self.goal_mass > 0:  # back the way it came: on along the path would tip out what is to stay
                self.u = max(self.u - speed, 0.0)
            else:
                self.u = min(self.u + speed, last)
        return super().step(ctx, state)

    def _roll_aim(self, gains) -> float:
        """Where the metered pour's roll is headed: METER_ROLL once it has rolled in (the goal within
        METER_ROLL_WITHIN), level again on the way back."""
        return gains.METER_ROLL if self.rolled_from is not None and self.phase != RETURN else 0.0

    def _turn_roll(self, ctx) -> None:
        """One control step of the roll towards its aim, at METER_ROLL_RATE."""
        aim = self._roll_aim(ctx.gains)
        turn, step = aim - self.roll, ctx.gains.METER_ROLL_RATE * ctx.dt
        arrived = abs(turn) <= step * (1.0 + ROLL_ROUNDING)  # not one more step for the steps' rounding error
        self.roll = aim if arrived else self.roll + math.copysign(step, turn)

    def _lip_elevation(self, u: float) -> float:
        """The angle (rad) of the scoop's floor to the horizontal at path index `u`, positive with the open front
        (the tool's +x, `tool_hull`) up: from the commanded pose, so the robot knows it from its own kinematics."""
        _, quat = sample(self.path_pos, self.path_quat, u)
        return lip_elevation(quat)

    def _meter(self, ctx, mass: float) -> None:
        """One control step of the metered pour: command the flick, or, held still for METER_READ_TIME, read the
        payload and decide: the goal has left (to within METER_STOP_SHORT), the scoop is empty, the time is up
        (the pour ends: RETURN), or flick again, larger where the last one sent nothing off and smaller where it
        sent off more than is still to go."""
        g = ctx.gains
        self._meter_t += ctx.dt
        if self._flick_left > 0:
            self._flick_left -= 1
            return
        if self.roll != self._roll_aim(g):  # rolling in: read once it is there and still
            return
        if ctx.payload.still_for < g.METER_READ_TIME or self._meter_t < g.METER_READ_TIME:
            return
        if not self._settled(ctx) and ctx.payload.still_for < g.METER_READ_MAX:
            return
        delivered = max(self.before_mass - mass, 0.0) if self.before_mass is not None else 0.0
        to_go = self.goal_mass - delivered
        if self._last_read is not None and not self._rolled:
            sent = self._last_read - mass
            self.flick_log.append((self.flick_amplitude, sent))
            if sent >= g.POUR_STALL_MASS:
                self._sending_amplitude = self.flick_amplitude
            # near the goal a flick grows only while it sends nothing, and slowly: one ball too many is a miss
            little = g.POUR_STALL_MASS if self.near else max(g.POUR_STALL_MASS, g.METER_GROW_SHARE * to_go)
            last = self.near and to_go <= g.METER_LAST  # within the last balls (METER_LAST)
            if sent < little:
                if self.flick_amplitude >= g.METER_FLICK_MAX and sent < g.POUR_STALL_MASS:
                    # the largest flick sent nothing: what is left lies back from the lip, so hold the tilt further
                    self.extra_tilt = min(self.extra_tilt + g.METER_TILT_STEP, g.METER_TILT_MAX)
                growth = (g.METER_LAST_GROWTH if last else g.METER_NEAR_GROWTH) if self.near else g.METER_FLICK_GROWTH
                self.flick_amplitude = min(self.flick_amplitude * growth, g.METER_FLICK_MAX)
            elif sent > to_go:
                self.flick_amplitude = max(self.flick_amplitude / g.METER_FLICK_GROWTH, g.METER_FLICK_MIN)
            elif last:
                self.flick_amplitude = max(self.flick_amplitude * g.METER_LAST_BACKOFF, g.METER_FLICK_MIN)
        if to_go <= g.METER_NEAR and not self.near:  # within a few balls: start again gentler
            self.near = True
            restart = g.METER_FLICK_MIN
            if self._sending_amplitude is not None:
                higher = g.METER_NEAR_RESTART * self._sending_amplitude
                climb = math.log(max(higher, g.METER_FLICK_MIN) / g.METER_FLICK_MIN) / math.log(g.METER_NEAR_GROWTH)
                if climb > g.METER_NEAR_CLIMB_MAX or self._meter_t >= g.METER_HURRY_SHARE * g.METER_TIMEOUT:
                    restart = higher
            self.flick_amplitude = min(self.flick_amplitude, max(restart, g.METER_FLICK_MIN))
        self._last_read = mass
        self.still_mass = mass
        self._rolled = False
        if to_go <= g.METER_STOP_SHORT or mass <= g.EMPTY_MAX_MASS or self._meter_t >= g.METER_TIMEOUT:
            self.metered = to_go <= g.METER_STOP_SHORT
            self.emptied = mass <= g.EMPTY_MAX_MASS
            self.stalled = True  # the pour is over, whatever ended it
            self.phase, self.phase_t = RETURN, 0.0
            return
        if (g.METER_ROLL and to_go <= g.METER_ROLL_WITHIN and mass <= g.METER_ROLL_MAX_LOAD
                and self.rolled_from is None):  # roll in (once), weigh, then flick
            self._rolled, self.rolled_from = True, len(self.flick_log)
            if g.METER_ROLL_FLICK:
                self.flick_amplitude = min(self.flick_amplitude, max(g.METER_ROLL_FLICK, g.METER_FLICK_MIN))
            return
        self._flick_left = max(int(round(g.METER_FLICK_TIME / ctx.dt)), 1)

    def desired(self, ctx, state):
        pos, quat = super().desired(ctx, state)
        if self.roll:
            quat = quat_mul(quat, quat_from_rotvec(np.array([self.roll, 0.0, 0.0])))
        if self.phase == METER:
            flick = self.flick_amplitude if self._flick_left > 0 else 0.0
            quat = quat_mul(quat, yaw_pitch_quat(0.0, self.extra_tilt + flick))
        return pos, quat

    def tracking(self) -> bool:
        """Not on the metered pour's steps: the lead is held as it stood when the tilt was reached. A flick's
        deliberate error would wind it up, and the scoop would ring after each flick."""
        return not self._lead_held

    def _watch_the_fall(self, ctx, mass: float) -> None:
        g = ctx.gains
        if not ctx.payload.settled:
            return
        self.still_mass = mass  # the pose is held: the (filtered) reading is the payload
        self.empty_for = self.empty_for + ctx.dt if mass <= g.EMPTY_MAX_MASS else 0.0
        if self.empty_for >= g.EMPTY_HOLD_TIME:
            self.emptied = True
        if self._falling_ref is None or mass < self._falling_ref[0] - g.POUR_STALL_MASS:
            self._falling_ref = (mass, self.held)
        elif self.held - self._falling_ref[1] >= g.POUR_STALL_TIME:
            self.stalled = True

    def goal_reached(self, ctx, state, error) -> bool:
        """Poured (empty, or the payload stopped falling at the tilt, or a metered pour's goal left), back at the end
        pose (a metered pour: back at its start, the way it came), and weighed still."""
        back = (self.u <= 0.0 and self.roll == 0.0) if self.goal_mass > 0 else self.u >= len(self.path_pos) - 1
        there = self.phase == RETURN and back and self.within_tolerance(ctx, error)
        self._back_for = self._back_for + ctx.dt if there else 0.0
        done = there and (self.emptied or self.stalled) and self._weighed(ctx, self._back_for)
        if done:
            self.after_mass = ctx.payload.mass
        return done

    def timeout(self, ctx) -> float:
        g = ctx.gains
        meter = g.METER_TIMEOUT + g.METER_READ_TIME + g.METER_FLICK_TIME if self.goal_mass > 0 else 0.0
        return self.duration + g.POUR_HOLD_TIMEOUT + 2 * g.POUR_WEIGH_TIMEOUT + g.SETTLE_TIMEOUT + meter

    def goal_description(self, ctx) -> str:
        if self.goal_mass > 0:
            how = (f"metered {1000 * self.goal_mass:.0f} g in {len(self.flick_log)} flicks" if self.metered else
                   f"metered pour ended short of {1000 * self.goal_mass:.0f} g after {len(self.flick_log)} flicks "
                   f"({'the scoop emptied' if self.emptied else 'time up'})")
        else:
            how = "emptied" if self.emptied else "poured until the payload stopped falling"
        delivered = self.delivered_mass
        said = "" if delivered is None else f", {1000 * delivered:.0f} g delivered by the F/T"
        back = "back at the pour's start" if self.goal_mass > 0 else "back at the end pose"
        return f"{how}{said}, {1000 * ctx.payload.mass:.0f} g left, {back}"

    def timeout_description(self, ctx, error) -> str:
        if not (self.emptied or self.stalled):
            return f"the scoop still held {1000 * ctx.payload.mass:.0f} g, falling, after {self.timeout(ctx):.1f} s"
        return super().timeout_description(ctx, error)


class MoveToContact(_ContactSeeking):
    """Move towards the surface with F_d = CONTACT_FORCE along the motion until that force is felt back."""

    name = "move_to_contact"
    kind = FORCE

    def wrench(self, ctx, state, desired) -> np.ndarray:
        return np.concatenate([ctx.gains.CONTACT_FORCE * self.direction, np.zeros(3)])

    def felt(self, ctx) -> float:
        return float(-(ctx.payload.contact_force - self.baseline) @ self.direction)

    def goal_reached(self, ctx, state, error) -> bool:
        return self.felt(ctx) >= 0.8 * ctx.gains.CONTACT_FORCE

    def goal_description(self, ctx) -> str:
        return f"in contact ({self.felt(ctx):.1f} N)"

    def timeout_description(self, ctx, error) -> str:
        return f"no contact within {self.timeout(ctx):.1f} s (felt {self.felt(ctx):.1f} N)"


class MoveWithContact(Skill):
    """Slide along the path keeping F_d = CONTACT_FORCE into the surface (down the reference object's z)."""

    name = "move_with_contact"
    kind = FORCE

    def wrench(self, ctx, state, desired) -> np.ndarray:
        _, rot = ctx.world.frame(self.reference)
        return np.concatenate([-ctx.gains.CONTACT_FORCE * rot[:, 2], np.zeros(3)])


class Transition(Skill):
    """A transition skill with no demonstrated segment: a minimum-jerk move to where the next skill starts."""

    kind = KINEMATIC

    def __init__(self, spec: SkillSpec, fps: float, name: str) -> None:
        super().__init__(spec, fps)
        self.name = name
        self.goal_pose: tuple[np.ndarray, np.ndarray] | None = None

    def start(self, ctx, state, clock) -> None:
        goal_pos, goal_quat = self.goal_pose if self.goal_pose is not None else (state.pos, state.quat)
        distance = float(np.linalg.norm(goal_pos - state.pos))
        duration = max(distance / ctx.gains.TRANSITION_SPEED, ctx.gains.TRANSITION_MIN_TIME)
        n = max(int(round(duration * self.fps)), 2)
        s = np.array([min_jerk(k / (n - 1)) for k in range(n)])
        self.relative = np.zeros((0, 7))
        self._pos = state.pos[None, :] + s[:, None] * (goal_pos - state.pos)[None, :]
        self._quat = np.stack([slerp(state.quat, goal_quat, float(v)) for v in s])
        super().start(ctx, state, clock)

    def world_path(self, ctx):
        return self._pos, self._quat


SKILL_CLASSES: dict[str, type[Skill]] = {cls.name: cls for cls in (
    Approach, Grasp, Transport, Retract, Scoop, Unscoop, GuardedMove, VisualServoing, MoveWithContact, MoveToContact)}


def make_skill(spec: SkillSpec, fps: float) -> Skill:
    """The skill object for one entry of a skill sequence (a transition where the spec has no segment)."""
    name = spec.skill
    if not spec.has_demonstration:
        return Transition(spec, fps, name or "transition")
    if name not in SKILL_CLASSES:
        raise ValueError(f"skill {name!r} is not an a priori skill this library has: {', '.join(SKILL_CLASSES)}")
    return SKILL_CLASSES[name](spec, fps)
