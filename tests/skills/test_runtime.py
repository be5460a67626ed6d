"""`SkillRuntime` on a learned policy folder: the perceive phase, the replay baseline, the report, and folders it
must refuse."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from tests.policies import learned_policy_folder


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return learned_policy_folder(tmp_path_factory)


def _state(pos, quat) -> np.ndarray:
    v = np.zeros(20)
    v[7:10], v[10:14] = pos, quat
    v[14:17] = [0.0, 0.0, 1.8]  # the empty scoop's weight, as the wrist reads it level
    return v


def test_replay_plays_the_demonstrated_trajectory_open_loop(folder):
    from oneshot_lerobot.skills.runtime import SkillRuntime

    rt = SkillRuntime.from_folder(folder, mode="replay")
    tool = np.load(folder / "tracked_poses.npz")["tool"]
    k = int(np.flatnonzero(np.all(np.isfinite(tool), axis=1))[5])
    actions = [rt.act(_state([0, 0, 0.2], [1, 0, 0, 0])) for _ in range(k + 1)]
    assert not rt.needs_image and rt.active_skill == "replay"
    assert actions[k][:3] == pytest.approx(tool[k, :3], abs=1e-6)
    assert abs(abs(float(actions[k][3:7] @ tool[k, [6, 3, 4, 5]])) - 1.0) < 1e-6  # same rotation (w x y z)
    assert np.all(actions[k][7:] == 0)


def test_skills_mode_looks_first_then_runs_the_sequence(folder):
    from oneshot_lerobot.skills.runtime import PERCEIVE_STEPS, SkillRuntime

    rt = SkillRuntime.from_folder(folder)
    state = _state([-0.1, 0.0, 0.22], [1, 0, 0, 0])
    for _ in range(PERCEIVE_STEPS):
        assert rt.needs_image and rt.active_skill == "perceive"
        hold = rt.act(state, None, None)  # no image: the objects stay where the demonstration had them
        assert hold[:3] == pytest.approx(state[7:10])
    sequence = json.loads((folder / "skill_sequence.json").read_text())
    assert rt.active_skill == sequence["skills"][0]["skill"]
    report = rt.report()
    assert [s["skill"] for s in report["skills"]] == [s["skill"] for s in sequence["skills"]]
    assert report["skills"][0]["outcome"] == "running" and report["skills"][1]["outcome"] == "pending"
    assert {p["source"] for p in report["perception"]} == {"demonstration"}


def test_folders_the_runtime_cannot_run_are_refused_with_the_file_named(folder, tmp_path):
    from oneshot_lerobot.skills.runtime import SkillRuntime, SkillRuntimeError

    broken = tmp_path / "p"
    shutil.copytree(folder, broken)
    (broken / "camera.json").unlink()
    with pytest.raises(SkillRuntimeError, match="lacks camera.json"):
        SkillRuntime.from_folder(broken)
    shutil.copy(folder / "camera.json", broken / "camera.json")
    seq = json.loads((broken / "skill_sequence.json").read_text())
    seq["format"] = "oneshot-lerobot skill sequence v0"
    (broken / "skill_sequence.json").write_text(json.dumps(seq))
    with pytest.raises(SkillRuntimeError, match="re-run `oneshot learn`"):
        SkillRuntime.from_folder(broken)
    with pytest.raises(ValueError, match="mode='dance'"):
        SkillRuntime.from_folder(folder, mode="dance")


def test_a_saved_runtime_state_continues_as_the_runtime_it_was_taken_from(folder):
    """get_state/set_state: a runtime restored mid-sequence gives the same actions as the one it was saved from,
    and the state pickles (it travels to workers)."""
    import pickle

    from oneshot_lerobot.skills.runtime import PERCEIVE_STEPS, SkillRuntime

    a, b = SkillRuntime.from_folder(folder), SkillRuntime.from_folder(folder)
    state = _state([-0.1, 0.0, 0.22], [1, 0, 0, 0])
    for _ in range(PERCEIVE_STEPS + 5):
        a.act(state)
    b.set_state(pickle.loads(pickle.dumps(a.get_state())))
    assert b.active_skill == a.active_skill and b.steps == a.steps
    for k in range(20):
        moved = _state([-0.1 + 0.002 * k, 0.0, 0.22 - 0.001 * k], [1, 0, 0, 0])
        assert np.array_equal(a.act(moved), b.act(moved))
    assert a.report() == b.report()


def test_retune_sets_tunables_by_skill_name_and_refuses_unknown_skills(folder):
    from oneshot_lerobot.skills.runtime import SkillRuntime, SkillRuntimeError

    rt = SkillRuntime.from_folder(folder)
    names = rt.sequence.names
    assert "scoop" in names
    rt.retune({"scoop": {"orientation_offsets": [0.1]}})
    assert rt.sequence.skills[names.index("scoop")].tuned and rt.index == -1
    assert rt.skill_index("scoop") == names.index("scoop")
    with pytest.raises(SkillRuntimeError, match="no skill 'stir'"):
        rt.retune({"stir": {"x": 1.0}})
    with pytest.raises(SkillRuntimeError, match="no skill 'stir'"):
        rt.skill_index("stir")


def test_the_scoop_keeps_its_depth_below_the_bed_surface_the_camera_measures(folder):
    """More balls, a higher surface (measured from the depth frames seen before the first skill), and the scoop's
    path moved up by that rise; nothing else of the path changes. The 260-ball bed stands for the demonstration's
    (this small policy's own demonstration had too few balls to cover the floor: no surface to keep a depth to)."""
    from oneshot_lerobot.constants import CAMERA
    from oneshot_lerobot.evaluation.evaluator import nominal_twin
    from oneshot_lerobot.skills.library import SkillGains
    from oneshot_lerobot.skills.runtime import PERCEIVE_STEPS, SkillRuntime
    from oneshot_lerobot.skills.world import MIN_BED_SURFACE
    from oneshot_lerobot.twin.env import make_env

    limit = SkillGains().SCOOP_SURFACE_LIMIT
    runtimes = []
    for n_balls in (260, 320):  # about the eval suite's range of ball counts (270-330)
        env = make_env(nominal_twin(folder).replace(n_balls=n_balls), obs_type="pixels_agent_pos")
        try:
            obs, _ = env.reset(seed=0)
            rt = SkillRuntime.from_folder(folder)
            for _ in range(PERCEIVE_STEPS):
                obs, *_ = env.step(rt.act(obs["agent_pos"], obs["pixels"][CAMERA], obs["depth"][CAMERA]))
        finally:
            env.close()
        runtimes.append(rt)
    measured = [rt.world.bed_surface_m for rt in runtimes]
    assert None not in measured and measured[1] - measured[0] > 0.002  # 60 more balls: millimetres higher
    thin = runtimes[0].world.demo_bed_surface_m
    assert thin is not None and thin < MIN_BED_SURFACE and runtimes[1].world.surface_shift(limit) == 0.0
    import dataclasses

    paths, unmoved = [], []
    for rt in runtimes:
        rt.world.demo_bed_surface_m = measured[0]
        scoop = next(s for s in rt.skills if s.name == "scoop")
        unmoved.append(scoop.world_path(rt.ctx)[0])  # the default gains keep the demonstrated height
        rt.ctx.gains = dataclasses.replace(rt.ctx.gains, SCOOP_SURFACE_FOLLOW=1.0)
        paths.append(scoop.world_path(rt.ctx)[0])
    assert np.array_equal(unmoved[0], unmoved[1]) and SkillGains().SCOOP_SURFACE_FOLLOW == 0.0
    rise = runtimes[1].world.surface_shift(limit)
    assert rise == pytest.approx(min(measured[1] - measured[0], limit))
    assert paths[1][:, 2] - paths[0][:, 2] == pytest.approx(np.full(len(paths[0]), rise), abs=1e-9)
    assert paths[1][:, :2] == pytest.approx(paths[0][:, :2], abs=1e-9)
    again = SkillRuntime.from_folder(folder)  # a branched trial's runtime: the saved state carries the surface
    again.set_state(runtimes[1].get_state())
    assert again.world.bed_surface_m == measured[1]


def test_a_pour_that_timed_out_before_its_last_still_read_still_reports_what_it_delivered(folder):
    """The unscoop weighed the payload still before the pour, then ran out of time before the read after orienting
    back: delivered is carried minus the payload at its end, flagged provisional (not a missing reading the
    coaching bandit would take for 0 g)."""
    from oneshot_lerobot.skills.runtime import SkillRuntime

    rt = SkillRuntime.from_folder(folder)
    names = [s.name for s in rt.skills]
    pour = rt.skills[names.index("unscoop")]
    pour.before_mass, pour.after_mass, pour.outcome = 0.060, None, "timeout"
    rt.payload_log = [("retract", 0.061), ("transport", 0.060), ("unscoop", 0.020)]
    rt.index = len(rt.skills)  # the runtime moved on: no skill running
    estimate = rt._ft_estimate()
    assert estimate["delivered_kg"] == pytest.approx(0.040) and estimate["delivered_provisional"] is True
    pour.after_mass = 0.021  # the still read after orienting back, when there is one, is what counts
    estimate = rt._ft_estimate()
    assert estimate["delivered_kg"] == pytest.approx(0.039) and estimate["delivered_provisional"] is False
