"""The typed skill spec (the paper's Theta_i): JSON round trip in the skill_sequence.json format, old entries loading
with default tunables, tunables checked against their bounds, and what the tunables do to a skill's path."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from oneshot_lerobot.geometry import (
    pose_to_xyzw,
    quat_conj,
    quat_mul,
    quat_to_matrix,
    rotation_angle,
    rotvec_from_quat,
    yaw_pitch_quat,
)
from oneshot_lerobot.resources import TWIN_OBJECTS
from oneshot_lerobot.skills.spec import (
    POUR_PITCH_LIMIT,
    SCOOP_WAYPOINTS,
    SKILL_SEQUENCE_FORMAT,
    SkillSequence,
    SkillSpec,
    SkillSpecError,
)

FPS = 30.0
FRAMES = 33  # (FRAMES - 1) divisible by SCOOP_WAYPOINTS - 1: every waypoint falls on a frame


def _entry(skill: str, frames: int = FRAMES, pitch_end: float = 0.6) -> dict:
    """A skill_sequence.json entry as `oneshot learn` wrote them before tunables existed."""
    values = []
    for k in range(frames):
        s = k / (frames - 1)
        q = yaw_pitch_quat(0.0, pitch_end * math.sin(math.pi * s) if skill == "unscoop" else pitch_end * s)
        values.append(pose_to_xyzw([0.05 * s, 0.0, 0.1 - 0.05 * s], q).round(5).tolist())
    return {"skill": skill, "transition": False, "reference_object": "source",
            "goal_state": {"tool_state": "filled", "contact": True, "tool_pose_in_reference": values[-1]},
            "segment": {"episode_index": 0, "frame_start": 10, "frame_end": 10 + frames, "t_start_s": 0.3333,
                        "t_end_s": round((10 + frames) / FPS, 4),
                        "features": {"psi": 1, "phi": 1, "reference": "source", "u_dx": 1, "u_dy": 0}},
            "relative_trajectory": {"frame": "reference object (container inner-floor centre, z up)",
                                    "columns": ["x", "y", "z", "qx", "qy", "qz", "qw"], "every_n_frames": 1,
                                    "values": values}}


def _old_sequence() -> dict:
    return {"format": SKILL_SEQUENCE_FORMAT, "task": "scoop", "fps": FPS, "episode_index": 0,
            "pose_source": "perception",
            "skills": [_entry("approach"), _entry("scoop"),
                       {"skill": "grasp", "transition": True, "reference_object": "target", "goal_state": {}},
                       _entry("unscoop")]}


def test_old_entries_load_with_default_tunables_and_round_trip():
    old = _old_sequence()
    seq = SkillSequence.from_json(old)
    assert seq.names == ["approach", "scoop", "grasp", "unscoop"]
    scoop, transition, unscoop = seq.skills[1], seq.skills[2], seq.skills[3]
    assert scoop.tunables == {"orientation_offsets": (0.0,) * SCOOP_WAYPOINTS}
    assert unscoop.tunables == {"pour_pitch_offset": 0.0}
    assert seq.skills[0].tunables == {} and not scoop.tuned
    assert transition.transition and not transition.has_demonstration and transition.segment is None
    assert scoop.segment.frame_end - scoop.segment.frame_start == len(scoop.relative_trajectory) == FRAMES
    written = seq.to_json()
    for before, after in zip(old["skills"], written["skills"]):  # the old keys unchanged, tunables added
        assert {k: v for k, v in after.items() if k != "tunables"} == before
    assert "tunables" not in written["skills"][0] and written["skills"][1]["tunables"]["orientation_offsets"] == [0.0] * 5
    assert SkillSequence.from_json(written) == seq
    assert SkillSequence.from_json(written).to_json() == written


def test_tunables_are_checked_by_name_and_bounds():
    scoop = SkillSpec.from_json(_entry("scoop"))
    tuned = scoop.with_tunable("orientation_offsets", [0.1, 0.0, -0.1])
    assert tuned.tunables["orientation_offsets"] == (0.1, 0.0, -0.1) and tuned.tunable_size("orientation_offsets") == 3
    assert tuned.tuned and not scoop.tuned  # frozen: tuning made a new spec
    assert SkillSpec.from_json(tuned.to_json()) == tuned
    with pytest.raises(SkillSpecError, match="no tunable parameter 'pour_pitch_offset'.*orientation_offsets"):
        scoop.with_tunable("pour_pitch_offset", 0.1)
    with pytest.raises(SkillSpecError, match="outside its bounds"):
        scoop.with_tunable("orientation_offsets", [0.0, 1.0])
    with pytest.raises(SkillSpecError, match="expected one number"):
        SkillSpec.from_json({**_entry("unscoop"), "tunables": {"pour_pitch_offset": [0.1]}})
    with pytest.raises(SkillSpecError, match="'approach' has no tunable parameter 'orientation_offsets'.*coach_x"):
        SkillSpec.from_json({**_entry("approach"), "tunables": {"orientation_offsets": [0.0]}})
    with pytest.raises(SkillSpecError, match="skills\\[1\\].*columns"):
        bad = _old_sequence()
        bad["skills"][1]["relative_trajectory"]["columns"] = ["x", "y", "z", "qw", "qx", "qy", "qz"]
        SkillSequence.from_json(bad)
    with pytest.raises(SkillSpecError, match="format 'oneshot-lerobot skill sequence v0'"):
        SkillSequence.from_json({**_old_sequence(), "format": "oneshot-lerobot skill sequence v0"})


def _context():
    """A real world model with the containers at the origin (the twin cell's object database, a camera model)."""
    from oneshot_lerobot.skills.library import SkillContext, SkillGains
    from oneshot_lerobot.skills.world import PayloadSensor, WorldModel

    camera = {"name": "kinect", "width": 640, "height": 480, "K": [[525.0, 0, 320.0], [0, 525.0, 240.0], [0, 0, 1]],
              "D": [], "frame_id": "kinect_rgb_optical_frame",
              "extrinsics": {"parent": "world", "pose_xyz_qxyzw": [0.0, 0.0, 1.2, 1.0, 0.0, 0.0, 0.0]}}
    still = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]] * 3)
    world = WorldModel.create(TWIN_OBJECTS, camera, {"source": still, "target": still})
    return SkillContext(world, PayloadSensor(1 / FPS), SkillGains(), 1 / FPS)


def _pitch_between(q_tuned: np.ndarray, q_base: np.ndarray) -> np.ndarray:
    """The rotation vector, in the base orientation's own frame, that takes it onto the tuned one."""
    return rotvec_from_quat(quat_mul(quat_conj(q_base), q_tuned))


def test_scoop_orientation_offsets_pitch_the_path_at_waypoints():
    from oneshot_lerobot.skills.library import Scoop

    ctx = _context()
    spec = SkillSpec.from_json(_entry("scoop"))
    base_pos, base_quat = Scoop(spec, FPS).world_path(ctx)
    offsets = (0.2, 0.0, -0.1, 0.05, 0.3)
    pos, quat = Scoop(spec.with_tunable("orientation_offsets", offsets), FPS).world_path(ctx)
    assert np.array_equal(pos, base_pos)  # only the orientation is tuned
    waypoints = np.linspace(0, FRAMES - 1, len(offsets)).astype(int)
    for k, i in enumerate(waypoints):
        assert _pitch_between(quat[i], base_quat[i]) == pytest.approx([0.0, offsets[k], 0.0], abs=1e-9)
    middle = (waypoints[0] + waypoints[1]) // 2  # linear in between: half way from 0.2 to 0.0 at the index's share
    share = middle / waypoints[1]
    assert _pitch_between(quat[middle], base_quat[middle])[1] == pytest.approx(0.2 * (1 - share), abs=1e-9)
    again_pos, again_quat = Scoop(spec.with_tunable("orientation_offsets", (0.0,) * 5), FPS).world_path(ctx)
    assert np.array_equal(again_quat, base_quat) and np.array_equal(again_pos, base_pos)  # zeros: the path as before


def test_scoop_depth_offset_lowers_the_drag_down_to_its_floor_clearance():
    from oneshot_lerobot.skills.library import Scoop, hull_bottom, tool_hull

    ctx = _context()
    spec = SkillSpec.from_json(_entry("scoop"))
    base_pos, base_quat = Scoop(spec, FPS).world_path(ctx)
    hull = tool_hull(ctx.world.estimator.objects)
    floor = float(ctx.world.frame(spec.reference_object)[0][2])
    above = min(hull_bottom(hull, p, q) for p, q in zip(base_pos, base_quat)) - floor
    clearance = ctx.gains.SCOOP_DEPTH_FLOOR_CLEARANCE
    assert above > clearance + 0.002  # the test path has room for a 2 mm deeper drag
    pos, quat = Scoop(spec.with_tunable("depth_offset", -0.002), FPS).world_path(ctx)
    assert np.array_equal(quat, base_quat) and np.allclose(pos - base_pos, [0.0, 0.0, -0.002])
    up, _ = Scoop(spec.with_tunable("depth_offset", 0.002), FPS).world_path(ctx)
    assert np.allclose(up - base_pos, [0.0, 0.0, 0.002])
    import dataclasses

    low = np.array(spec.relative_trajectory)
    low[:, 2] -= above - clearance - 0.004  # the same drag with 4 mm of room left above the clearance
    low_spec = dataclasses.replace(spec, relative_trajectory=low)
    low_pos, _ = Scoop(low_spec, FPS).world_path(ctx)
    deepest, _ = Scoop(low_spec.with_tunable("depth_offset", -0.012), FPS).world_path(ctx)
    assert np.allclose(deepest - low_pos, [0.0, 0.0, -0.004])  # 12 mm asked, the 4 mm of room given
    assert spec.tunable_size("depth_offset") == 1 and "depth_offset" not in spec.tunables  # stored only where set
    with pytest.raises(SkillSpecError, match="outside its bounds"):
        spec.with_tunable("depth_offset", -0.05)


def test_unscoop_pour_pitch_offset_is_full_at_the_peak_and_zero_at_the_ends():
    from oneshot_lerobot.skills.library import Unscoop

    ctx = _context()
    spec = SkillSpec.from_json(_entry("unscoop"))
    _, base = Unscoop(spec, FPS).world_path(ctx)
    _, tuned = Unscoop(spec.with_tunable("pour_pitch_offset", -POUR_PITCH_LIMIT / 2), FPS).world_path(ctx)
    peak = int(np.argmax([rotation_angle(q, base[0]) for q in base]))
    assert _pitch_between(tuned[peak], base[peak]) == pytest.approx([0.0, -POUR_PITCH_LIMIT / 2, 0.0], abs=1e-9)
    assert rotation_angle(tuned[0], base[0]) == pytest.approx(0.0, abs=1e-7)
    assert rotation_angle(tuned[-1], base[-1]) < 0.02  # the demonstrated return (tilt ~0 there)


def test_skills_take_specs_not_dicts():
    from oneshot_lerobot.skills.library import Approach, Transition, make_skill

    with pytest.raises(TypeError, match="SkillSpec"):
        Approach(_entry("approach"), FPS)
    seq = SkillSequence.from_json(_old_sequence())
    skills = [make_skill(s, FPS) for s in seq.skills]
    assert [type(s).__name__ for s in skills] == ["Approach", "Scoop", "Transition", "Unscoop"]
    assert isinstance(skills[2], Transition) and skills[2].name == "grasp"
    assert np.array_equal(skills[1].relative, seq.skills[1].relative_trajectory)


def _lip_elevation(q: np.ndarray) -> float:
    return math.asin(float(quat_to_matrix(q)[2, 0]))


def test_transport_carries_the_scoop_with_its_lip_raised():
    from oneshot_lerobot.skills.library import Skill, Transport

    ctx = _context()
    least = ctx.gains.CARRY_LIP_ELEVATION
    spec = SkillSpec.from_json(_entry("transport", pitch_end=-0.6))  # lip level at the start, 0.6 rad up at the end
    demo_pos, demo_quat = Skill.world_path(Transport(spec, FPS), ctx)  # the path as demonstrated
    pos, quat = Transport(spec, FPS).world_path(ctx)
    assert np.array_equal(pos, demo_pos)
    elevations = np.array([_lip_elevation(q) for q in quat])
    assert elevations.min() == pytest.approx(least, abs=1e-9)
    assert _lip_elevation(demo_quat[0]) == pytest.approx(0.0, abs=1e-9)  # it was carried level: raised
    raised = np.array([_lip_elevation(q) for q in demo_quat]) < least
    assert raised.any() and not raised.all()
    assert np.array_equal(quat[~raised], demo_quat[~raised])  # what the person carried higher is left alone
    for q, q0 in zip(quat[raised], demo_quat[raised]):  # raised by a pitch about the tool's own y axis, nothing else
        assert _pitch_between(q, q0)[[0, 2]] == pytest.approx([0.0, 0.0], abs=1e-9)


def test_a_loaded_retract_turns_the_lip_up_to_the_carry_elevation_as_it_lifts():
    import dataclasses

    from oneshot_lerobot.skills.library import Retract, Skill

    ctx = _context()
    ctx = dataclasses.replace(ctx, gains=dataclasses.replace(ctx.gains, RETRACT_LIP_RAISE=0.5))
    least = ctx.gains.CARRY_LIP_ELEVATION
    spec = SkillSpec.from_json(_entry("retract", pitch_end=0.0))  # lifted with the lip level, as the person did
    demo_pos, demo_quat = Skill.world_path(Retract(spec, FPS), ctx)
    pos, quat = Retract(spec, FPS).world_path(ctx)
    assert np.array_equal(pos, demo_pos)
    elevations = np.array([_lip_elevation(q) for q in quat])
    assert elevations[0] == pytest.approx(0.0, abs=1e-9)  # at the bed as demonstrated
    assert np.all(np.diff(elevations) >= -1e-12) and elevations[len(quat) // 2:] == pytest.approx(least, abs=1e-9)
    assert 0.0 < elevations[len(quat) // 4] < least  # turned up gradually over the first half of the lift
    for q, q0 in zip(quat, demo_quat):  # a pitch about the tool's own y axis, nothing else
        assert _pitch_between(q, q0)[[0, 2]] == pytest.approx([0.0, 0.0], abs=1e-9)
    entry = _entry("retract", pitch_end=0.0)
    entry["goal_state"]["tool_state"] = "empty"  # nothing to keep in: lifted as demonstrated
    _, empty = Retract(SkillSpec.from_json(entry), FPS).world_path(ctx)
    assert np.array_equal(empty, demo_quat)
    off = dataclasses.replace(ctx, gains=dataclasses.replace(ctx.gains, RETRACT_LIP_RAISE=0.0))
    assert np.array_equal(Retract(spec, FPS).world_path(off)[1], demo_quat)


def test_unscoop_pours_from_just_above_the_rim_and_leaves_and_returns_as_demonstrated():
    from oneshot_lerobot.skills.library import Skill, Unscoop

    ctx = _context()
    db = ctx.world.estimator.objects
    entry = _entry("unscoop")
    for row in entry["relative_trajectory"]["values"]:
        row[2] += 0.1  # the person poured from high above the rim
    spec = SkillSpec.from_json(entry)
    demo_pos, demo_quat = Skill.world_path(Unscoop(spec, FPS), ctx)
    pos, quat = Unscoop(spec, FPS).world_path(ctx)
    assert np.array_equal(quat, demo_quat) and np.array_equal(pos[:, :2], demo_pos[:, :2])  # only lowered
    tilt = np.array([rotation_angle(q, demo_quat[0]) for q in demo_quat])
    peak = int(np.argmax(tilt))
    dims = db["scoop"].dimensions
    half_l, half_w, h, w = dims["bowl_length"] / 2, dims["bowl_width"] / 2, dims["wall_height"], dims["wall"]
    hull = np.array([[x, y, z] for x in (-half_l - w, half_l) for y in (-half_w - w, half_w + w) for z in (-w, h)])
    lowest = pos[peak, 2] + (hull @ quat_to_matrix(quat[peak])[2]).min()
    rim = db["source"].dimensions["inner_height"]
    assert lowest == pytest.approx(rim + ctx.gains.POUR_LIP_CLEARANCE, abs=1e-9)
    assert pos[0, 2] == pytest.approx(demo_pos[0, 2]) and pos[-1, 2] == pytest.approx(demo_pos[-1, 2])
    assert np.all(np.diff(demo_pos[:, 2] - pos[:, 2])[:peak] >= -1e-12)  # lowered with the tilt, never raised
    ctx.gains.POUR_LIP_CLEARANCE = -1.0
    again_pos, _ = Unscoop(spec, FPS).world_path(ctx)
    assert np.array_equal(again_pos, demo_pos)  # < 0: as demonstrated


def test_coach_offsets_move_and_turn_a_skill_and_are_stored_only_where_set():
    from oneshot_lerobot.skills.library import Scoop

    ctx = _context()
    spec = SkillSpec.from_json(_entry("scoop"))
    assert spec.coach_offsets() == {} and "coach_z" not in spec.to_json()["tunables"]
    base_pos, base_quat = Scoop(spec, FPS).world_path(ctx)
    coached = spec.with_tunable("coach_z", -0.01).with_tunable("coach_pitch", 0.2)
    assert coached.coach_offsets() == {"z": -0.01, "pitch": 0.2} and coached.tuned
    assert SkillSpec.from_json(coached.to_json()) == coached
    pos, quat = Scoop(coached, FPS).world_path(ctx)
    assert pos - base_pos == pytest.approx(np.tile([0.0, 0.0, -0.01], (len(pos), 1)), abs=1e-12)  # deeper, all along
    for q, q0 in zip(quat, base_quat):
        assert _pitch_between(q, q0) == pytest.approx([0.0, 0.2, 0.0], abs=1e-9)
    with pytest.raises(SkillSpecError, match="outside its bounds"):
        spec.with_tunable("coach_z", 0.5)


def test_a_coached_pitch_is_the_pour_tilt_from_the_demonstrated_start():
    from oneshot_lerobot.skills.library import Unscoop

    ctx = _context()
    spec = SkillSpec.from_json(_entry("unscoop"))  # the person tilted 0.6 rad at the peak
    _, demo = Unscoop(spec, FPS).world_path(ctx)
    peak = int(np.argmax([rotation_angle(q, demo[0]) for q in demo]))
    _, coached = Unscoop(spec.with_tunable("coach_pitch", 0.25), FPS).world_path(ctx)
    assert _pitch_between(coached[peak], demo[0]) == pytest.approx([0.0, 0.25, 0.0], abs=1e-9)  # tilts to 0.25 rad
    assert rotation_angle(coached[0], demo[0]) == pytest.approx(0.0, abs=1e-9)  # from the demonstrated start
    assert rotation_angle(coached[-1], demo[0]) < 0.01  # and back


def test_a_metered_pour_goal_is_stored_only_where_set_and_bounded():
    from oneshot_lerobot.skills.library import Unscoop

    spec = SkillSpec.from_json(_entry("unscoop"))
    assert "pour_goal" not in spec.to_json()["tunables"] and not spec.tuned
    metered = spec.with_tunable("pour_goal", 0.025)
    assert metered.tuned and SkillSpec.from_json(metered.to_json()) == metered
    assert metered.without_tunable("pour_goal") == spec  # back to the open pour
    for bad in (-0.001, 2.0):
        with pytest.raises(SkillSpecError, match="outside its bounds"):
            spec.with_tunable("pour_goal", bad)
    # the skill reads it at its start: a metered pour's time limit has room for its flicks
    ctx = _context()
    open_pour, metered_pour = Unscoop(spec, FPS), Unscoop(metered, FPS)
    pos, quat = open_pour.world_path(ctx)
    state = SimpleNamespace(pos=pos[0], quat=quat[0])  # the tool where the pour starts
    open_pour.start(ctx, state, 0.0)
    metered_pour.start(ctx, state, 0.0)
    assert metered_pour.goal_mass == 0.025 and open_pour.goal_mass == 0.0
    assert metered_pour.timeout(ctx) - open_pour.timeout(ctx) >= ctx.gains.METER_TIMEOUT


def _metering_pour(goal_kg: float = 0.025, before_kg: float = 0.100):
    """A metered pour to `goal_kg` started at its path's first pose and put in its metering phase, weighed
    `before_kg` before the pour (the unit tests of `Unscoop._meter` drive it read by read from there)."""
    from oneshot_lerobot.skills.library import METER, Unscoop

    ctx = _context()
    pour = Unscoop(SkillSpec.from_json(_entry("unscoop")).with_tunable("pour_goal", goal_kg), FPS)
    pos, quat = pour.world_path(ctx)
    pour.start(ctx, SimpleNamespace(pos=pos[0], quat=quat[0]), 0.0)
    pour.phase, pour.before_mass = METER, before_kg
    return pour


def _still_read(pour, ctx, mass: float) -> None:
    """One control step of `pour`'s metered pour with the F/T settled at `mass` (its settle window full of it)."""
    pour._recent.clear()
    pour._recent.extend([mass] * pour._recent.maxlen)
    pour._meter(ctx, mass)


@pytest.mark.parametrize("sending_rad, hurry_share, hurried", [(0.06, 0.2, False), (0.06, 1.2, True),
                                                              (0.2, 0.2, True)])
def test_near_the_goal_a_metered_pour_restarts_gently_unless_it_is_short_of_time(sending_rad, hurry_share, hurried):
    """Within METER_NEAR of the goal the flicks start again from the gentlest (the slow climb shakes the balls to the
    lip one by one); a pour already past METER_HURRY_SHARE of its time, or one whose last sending flick is so large
    that the climb back would take more than METER_NEAR_CLIMB_MAX flicks, starts them at METER_NEAR_RESTART of that
    flick (the climb from the gentlest ran 100 g pours out of time)."""
    from oneshot_lerobot.skills.library import SkillGains

    gains = SkillGains()
    pour = _metering_pour()
    pour.flick_amplitude = sending_rad
    held = SimpleNamespace(gains=gains, dt=1 / FPS, payload=SimpleNamespace(still_for=1.0))
    pour._meter_t = gains.METER_READ_TIME
    pour._meter(held, 0.100)  # the first still read: a flick is commanded
    while pour._flick_left:
        pour._meter(held, 0.100)
    pour._meter_t = hurry_share * gains.METER_HURRY_SHARE * gains.METER_TIMEOUT  # time gone, in hurry thresholds
    pour._meter(held, 0.080)  # that flick sent 20 g: 5 g to go, within METER_NEAR
    assert pour.near and pour.flick_log == [(sending_rad, pytest.approx(0.020))]
    expected = gains.METER_NEAR_RESTART * sending_rad if hurried else gains.METER_FLICK_MIN
    assert pour.flick_amplitude == pytest.approx(expected)


@pytest.mark.parametrize("last_kg", [0.0, 0.009])
def test_within_the_last_balls_a_metered_pour_backs_off_after_a_send_and_climbs_slower(last_kg):
    """Within METER_LAST of the goal (0: never) a flick that sent balls off is followed by one at METER_LAST_BACKOFF
    of it, and one that sent nothing grows by METER_LAST_GROWTH instead of METER_NEAR_GROWTH: the larger the flick
    that sends the last balls, the more of them leave together."""
    from oneshot_lerobot.skills.library import METER, SkillGains

    gains = SkillGains.with_overrides({"METER_LAST": last_kg, "METER_LAST_BACKOFF": 0.8, "METER_LAST_GROWTH": 1.05})
    pour = _metering_pour()
    pour.near = True
    held = SimpleNamespace(gains=gains, dt=1 / FPS, payload=SimpleNamespace(still_for=1.0))
    pour._meter_t = gains.METER_READ_TIME

    def read_after_flick(amplitude: float, before: float, after: float) -> float:
        """The still read `after` a flick of `amplitude` from `before` (kg): the next flick's amplitude."""
        pour.flick_amplitude, pour._last_read, pour._flick_left = amplitude, before, 0
        pour._recent.clear()
        pour._recent.extend([after] * pour._recent.maxlen)
        pour._meter(held, after)
        assert pour.phase == METER  # more than METER_STOP_SHORT to go: the pour goes on
        return pour.flick_amplitude

    # one ball sent, 15 g -> 19.1 g of the 25 g delivered: 5.9 g (within METER_LAST) to go
    assert read_after_flick(0.2, 0.085, 0.0809) == pytest.approx(0.2 * 0.8 if last_kg else 0.2)
    # nothing sent
    assert read_after_flick(0.1, 0.0809, 0.0808) == pytest.approx(
        0.1 * (1.05 if last_kg else gains.METER_NEAR_GROWTH))
    # outside METER_LAST (15 g to go) the near rules hold: a send keeps the amplitude, nothing grows by NEAR_GROWTH
    assert read_after_flick(0.2, 0.094, 0.090) == pytest.approx(0.2)
    assert read_after_flick(0.1, 0.090, 0.0899) == pytest.approx(0.1 * gains.METER_NEAR_GROWTH)


@pytest.mark.parametrize("roll_rad, before_kg", [(0.0, 0.080), (-0.2, 0.080), (-0.2, 0.150)])
def test_within_a_few_balls_a_metered_pour_rolls_to_pour_from_the_lip_corner(roll_rad, before_kg):
    """Within METER_ROLL_WITHIN of the goal (METER_ROLL 0: never), with no more than METER_ROLL_MAX_LOAD left in the
    scoop (a heap rolled sheds over the corner), the read that finds it so commands no flick: the scoop rolls about
    its lip's axis at METER_ROLL_RATE, the next still read is of the roll (it logs no flick and leaves the
    amplitude), and the flicks go on rolled; on the way back the roll turns out again, and the pour is not back
    until it has."""
    from oneshot_lerobot.skills.library import RETURN, SkillGains

    gains = SkillGains.with_overrides({"METER_ROLL": roll_rad})
    pour = _metering_pour(goal_kg=0.025, before_kg=before_kg)
    held = SimpleNamespace(gains=gains, dt=1 / FPS, payload=SimpleNamespace(still_for=1.0))
    pour._meter_t = gains.METER_READ_TIME

    def read(mass: float) -> None:
        _still_read(pour, held, mass)

    read(before_kg)  # the first still read: 25 g to go, outside METER_ROLL_WITHIN: a flick
    assert pour._flick_left > 0 and pour._roll_aim(gains) == 0.0
    pour._flick_left = 0
    read(before_kg - 0.010)  # that flick sent 10 g: 15 g to go
    assert len(pour.flick_log) == 1
    if not roll_rad or before_kg - 0.010 > gains.METER_ROLL_MAX_LOAD:
        assert pour._flick_left > 0 and pour._roll_aim(gains) == 0.0 and pour.rolled_from is None  # flicks on, level
        return
    assert pour._flick_left == 0 and pour._roll_aim(gains) == roll_rad and pour.rolled_from == 1  # roll in first
    steps = 0
    while pour.roll != roll_rad:
        pour._turn_roll(held)
        read(before_kg - 0.0101)  # not read while it rolls
        steps += 1
    assert steps == math.ceil(abs(roll_rad) / (gains.METER_ROLL_RATE / FPS)) and len(pour.flick_log) == 1
    flicked = pour.flick_amplitude
    read(before_kg - 0.0102)  # the still read after the roll: no flick logged, then a flick, rolled
    assert len(pour.flick_log) == 1 and pour.flick_amplitude == flicked and pour._flick_left > 0
    pour._flick_left = 0  # held between flicks: the pose is the level one rolled about the tool's own x
    ctx = _context()
    _, rolled = pour.desired(ctx, None)
    pour.roll = 0.0
    _, level = pour.desired(ctx, None)
    pour.roll = roll_rad
    assert _pitch_between(rolled, level) == pytest.approx([roll_rad, 0.0, 0.0], abs=1e-9)
    pour.phase, pour.u = RETURN, 0.0  # back at the pour's start
    pour._turn_roll(held)
    assert 0 < abs(pour.roll) < abs(roll_rad)  # turning out
    pour.goal_reached(ctx, None, np.zeros(6))
    assert pour._back_for == 0.0  # not back while rolled
    while pour.roll:
        pour._turn_roll(held)
    pour.goal_reached(ctx, None, np.zeros(6))
    assert pour._back_for > 0.0


@pytest.mark.parametrize("roll_flick_rad, flicking_rad", [(0.0, 0.2), (0.12, 0.2), (0.12, 0.08)])
def test_once_rolled_a_metered_pour_flicks_on_from_no_more_than_meter_roll_flick(roll_flick_rad, flicking_rad):
    """The read that rolls the scoop in brings the flick down to METER_ROLL_FLICK (0: leaves it): rolled, the
    front row at the corner is a ball or two, and a flick as large as the level pour's last sent three or more."""
    from oneshot_lerobot.skills.library import SkillGains

    gains = SkillGains.with_overrides({"METER_ROLL": -0.2, "METER_ROLL_FLICK": roll_flick_rad})
    pour = _metering_pour(goal_kg=0.025, before_kg=0.080)
    held = SimpleNamespace(gains=gains, dt=1 / FPS, payload=SimpleNamespace(still_for=1.0))
    pour._meter_t, pour.near, pour.flick_amplitude = gains.METER_READ_TIME, True, flicking_rad
    _still_read(pour, held, 0.080)  # the first still read: 25 g to go, a flick
    pour._flick_left = 0
    _still_read(pour, held, 0.070)  # it sent 10 g: 15 g to go, 70 g in the scoop: roll in
    assert pour.rolled_from == 1 and pour._flick_left == 0
    expected = min(flicking_rad, roll_flick_rad) if roll_flick_rad else flicking_rad
    assert pour.flick_amplitude == pytest.approx(expected)


def test_the_pour_reads_the_payload_only_once_the_reading_has_settled():
    """Balls still rolling in the scoop after a flick, or a tool slow enough to count as still while it decelerates,
    read grams off: a still read (the metered pour's after each flick, the weighings before and after the pour) waits
    until the reading has changed by at most WEIGH_SETTLE_MASS over WEIGH_SETTLE_WINDOW, and, before and after the
    pour, until the tool has been held at the pose for POUR_WEIGH_TIME; or until its time is up."""
    from oneshot_lerobot.skills.library import SkillGains

    gains = SkillGains()
    pour = _metering_pour()
    window = int(round(gains.WEIGH_SETTLE_WINDOW * FPS)) + 1
    still = gains.METER_READ_TIME + 1 / FPS  # past the read time, short of METER_READ_MAX
    ctx = SimpleNamespace(gains=gains, dt=1 / FPS, payload=SimpleNamespace(still_for=still))
    pour._meter_t = 1.0
    pour._recent = [0.100, 0.099, 0.098][:window] + [0.097] * max(window - 3, 0)  # still falling: 3 g in the window
    pour._meter(ctx, 0.097)
    assert pour._last_read is None and pour._flick_left == 0  # not read: no decision, no flick
    pour._recent = [0.0970] * window
    pour._meter(ctx, 0.097)
    assert pour._last_read == 0.097 and pour._flick_left > 0  # read, and the next flick commanded
    unsettled = SimpleNamespace(gains=gains, dt=1 / FPS, payload=SimpleNamespace(still_for=2.0))
    pour._recent = ([0.100, 0.097] * window)[:window]
    assert not pour._weighed(unsettled, held=gains.POUR_WEIGH_TIME)  # still for long, but the reading moves
    assert pour._weighed(unsettled, held=gains.POUR_WEIGH_TIMEOUT)  # ... until the time is up
    pour._recent = [0.097] * window
    assert pour._weighed(unsettled, held=gains.POUR_WEIGH_TIME)
    assert not pour._weighed(unsettled, held=gains.POUR_WEIGH_TIME / 2)  # arrived just now: it may still decelerate


@pytest.mark.parametrize("ft_delivered_kg, ends", [(0.0202, False), (0.0204, True), (0.0206, True), (0.0246, True)])
def test_a_metered_pour_ends_once_the_ft_says_it_is_inside_the_coachs_band(ft_delivered_kg, ends):
    """A 25 g pour five balls in (20.5 g, 4.5 g to go) stops there rather than flick a heap once more (the flick
    that sent three balls or more past the band): it ends once the F/T says no more than METER_STOP_SHORT is left
    to go, inside the coach's +-5 g band; a read further off goes on flicking."""
    from oneshot_lerobot.constants import GOAL_TOLERANCE_KG
    from oneshot_lerobot.skills.library import METER, RETURN, SkillGains

    gains = SkillGains()
    assert gains.METER_STOP_SHORT < GOAL_TOLERANCE_KG  # a pour that stops by its own read stops inside the band
    pour = _metering_pour(goal_kg=0.025, before_kg=0.100)
    ctx = SimpleNamespace(gains=gains, dt=1 / FPS, payload=SimpleNamespace(still_for=1.0))
    pour._meter_t = gains.METER_READ_TIME
    _still_read(pour, ctx, 0.100 - ft_delivered_kg)
    assert pour.phase == (RETURN if ends else METER)
    assert pour.metered == ends and (pour._flick_left > 0) != ends  # ended metered, or the next flick commanded
