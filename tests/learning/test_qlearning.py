"""The self-evaluation Q-learner (`learning.qlearning`): the paper's update by hand, epsilon-greedy with ties to
the base profile, the terminal reward on the weighed payload, and the offline replay that rebuilds the table."""

from __future__ import annotations

import numpy as np
import pytest

from oneshot_lerobot.learning.qlearning import (
    DEPTH_ACTIONS,
    NO_DEPTH_ACTIONS,
    QSettings,
    ScoopQLearner,
    TrialRecord,
    convergence,
    replay,
)

GRAIN = 0.00411
GOAL = 0.080  # kg, above the task's floor (40 g + 3 grains)


def _learner(**changes) -> ScoopQLearner:
    return ScoopQLearner(QSettings(**changes), np.zeros(5), GOAL, GRAIN, seed=3)


def test_one_update_matches_the_paper_rule_computed_by_hand():
    s = QSettings(alpha=0.3, gamma=0.9, effort_scale_j=0.5, joint_weight=0.0, trace_lambda=0.0)
    learner = ScoopQLearner(s, np.zeros(5), GOAL, GRAIN)
    record = TrialRecord(0, (2, 2, 1, 3, 4), (0.1, 0.2, 0.1, 0.05, 0.05), weighed_kg=GOAL, joint_work_j=50.0)
    rewards = learner.update(record)
    expected_r = -np.array([0.1, 0.2, 0.1, 0.05, 0.05]) / 0.5
    expected_r[-1] += s.c1  # weighed at s*: reached
    assert np.allclose(rewards, expected_r)
    # first visit: alpha_1 = max(0.3, 1/1) = 1, so Q = the target; last waypoint first, unvisited entries are 0
    q44 = expected_r[4]
    q33 = expected_r[3] + 0.9 * max(q44, 0.0)
    assert learner.q[4, 4] == pytest.approx(q44) and learner.q[3, 3] == pytest.approx(q33)
    assert learner.q[0, 2] == pytest.approx(expected_r[0] + 0.9 * max(learner.q[1].max(), 0.0))
    assert np.count_nonzero(learner.q) == 5 and learner.visits.sum() == 5
    # second visit, reached no more: alpha_2 = max(0.3, 1/2) = 0.5 towards the new target
    miss = TrialRecord(1, record.actions, record.waypoint_work_j, weighed_kg=0.0, joint_work_j=50.0)
    r2 = learner.update(miss)
    assert r2[-1] == pytest.approx(expected_r[-1] - s.c1 - s.c2)
    assert learner.q[4, 4] == pytest.approx(q44 + 0.5 * (r2[4] - q44))
    # from the 1/alpha-th visit on the rate stays alpha
    assert s.learning_rate(3) == pytest.approx(1 / 3) and s.learning_rate(4) == pytest.approx(0.3)
    assert s.learning_rate(50) == pytest.approx(0.3)


def test_with_lambda_one_every_waypoint_learns_the_return_the_trial_measured():
    s = QSettings(gamma=0.9, effort_scale_j=0.5, joint_weight=0.0)
    assert s.trace_lambda == 1.0
    learner = ScoopQLearner(s, np.zeros(5), GOAL, GRAIN)
    works = (0.1, 0.2, 0.1, 0.05, 0.05)
    hit = TrialRecord(0, (2, 2, 2, 2, 2), works, weighed_kg=GOAL, joint_work_j=0.0)
    r = learner.update(hit)
    returns = [sum(0.9 ** (j - k) * r[j] for j in range(k, 5)) for k in range(5)]
    assert np.allclose(learner.q[:, 2], returns)
    # a trial that changes only waypoint 1 and misses: waypoint 1's new action carries the miss, and the
    # waypoints whose action did not change average the hit with the miss (alpha_2 = 1/2)
    miss = TrialRecord(1, (2, 4, 2, 2, 2), works, weighed_kg=0.0, joint_work_j=0.0)
    r2 = learner.update(miss)
    returns2 = [sum(0.9 ** (j - k) * r2[j] for j in range(k, 5)) for k in range(5)]
    assert learner.q[1, 4] == pytest.approx(returns2[1]) and learner.q[1, 2] == pytest.approx(returns[1])
    assert learner.q[0, 2] == pytest.approx(0.5 * (returns[0] + returns2[0]))
    assert learner.greedy()[1] != 4  # the change that missed is not the greedy one
    with pytest.raises(ValueError, match="trace_lambda"):
        QSettings(trace_lambda=1.5)


def test_s_star_is_reached_at_one_grain_below_and_is_floored_by_the_task():
    learner = _learner(joint_weight=0.0)
    goal = learner.goal
    assert goal.s_star_kg == pytest.approx(GOAL) and goal.filled_at_kg == pytest.approx(GOAL - GRAIN)
    works = (0.0,) * 5

    def terminal(weighed: float) -> float:
        return float(learner.rewards(TrialRecord(0, (2,) * 5, works, weighed, 0.0))[-1])

    c1, c2 = learner.settings.c1, learner.settings.c2
    assert terminal(GOAL - GRAIN) == pytest.approx(c1) and terminal(GOAL - GRAIN - 1e-4) == pytest.approx(-c2)
    assert terminal(3 * GOAL) == pytest.approx(c1)  # more than s* is still s* reached (its work costs)
    # a demonstration that carried less than the task's minimum: s* is the minimum plus the margin
    low = ScoopQLearner(QSettings(), np.zeros(5), 0.020, GRAIN).goal
    assert low.perceived_kg == pytest.approx(0.020)
    assert low.s_star_kg == pytest.approx(QSettings().task_min_kg + QSettings().task_margin_grains * GRAIN)
    with pytest.raises(ValueError, match="c2 > c1"):
        QSettings(c1=2.0, c2=1.0)


def test_greedy_ties_go_to_the_base_profile_and_offsets_are_clipped_to_the_bounds():
    learner = ScoopQLearner(QSettings(), np.array([0.3, 0.0, 0.0, 0.0, -0.3]), GOAL, GRAIN)
    zero = learner.settings.actions.index(0.0)
    assert learner.greedy().tolist() == [zero] * 5
    assert learner.greedy_offsets() == (0.3, 0.0, 0.0, 0.0, -0.3)
    top = len(learner.settings.actions) - 1
    assert learner.offsets([top, top, 0, 0, 0]) == pytest.approx((0.35, 0.2, -0.2, -0.2, -0.35))


def test_exploration_decays_and_is_reproducible_per_trial():
    s = QSettings(epsilon0=0.5, epsilon_decay=0.5, epsilon_min=0.05)
    assert s.epsilon(0) == 0.5 and s.epsilon(1) == 0.25 and s.epsilon(10) == 0.05
    a, b = _learner(), _learner()
    assert all(a.choose(t) == b.choose(t) for t in range(10))
    explored = sum(int(np.any(np.array(a.choose(t).actions) != a.greedy())) for t in range(200))
    assert 0 < explored < 200
    depths = {a.choose(t).depth for t in range(200)}
    assert a.greedy_depth() in depths and len(depths) > 1  # the entry explores too


def test_the_entry_learns_the_depth_from_the_return_of_the_whole_trial():
    s = QSettings(gamma=0.9, effort_scale_j=0.5, joint_weight=0.0)
    learner = ScoopQLearner(s, np.zeros(5), GOAL, GRAIN)
    zero, deeper = s.depth_actions.index(0.0), s.depth_actions.index(-0.004)
    assert learner.greedy_depth() == zero and learner.greedy_depth_offset() == 0.0  # ties: the demonstrated depth
    works = (0.1, 0.2, 0.1, 0.05, 0.05)
    miss = TrialRecord(0, (2,) * 5, works, weighed_kg=GOAL / 2, joint_work_j=0.0, depth_action=zero)
    r = learner.update(miss)
    g0 = sum(0.9 ** j * r[j] for j in range(5))
    assert learner.q_depth[zero] == pytest.approx(0.9 * g0) and learner.visits_depth[zero] == 1
    assert learner.greedy_depth() != zero  # the depth that missed gives way to an untried one (Q starts at 0)
    hit = TrialRecord(1, (2,) * 5, (0.01,) * 5, weighed_kg=GOAL, joint_work_j=0.0, depth_action=deeper)
    r = learner.update(hit)
    assert learner.q_depth[deeper] == pytest.approx(0.9 * sum(0.9 ** j * r[j] for j in range(5)))
    assert learner.greedy_depth() == deeper and learner.greedy_depth_offset() == pytest.approx(-0.004)
    before = learner.q.copy(), learner.visits.copy()
    with pytest.raises(ValueError, match="depth action 9"):
        learner.update(TrialRecord(2, (2,) * 5, works, GOAL, 0.0, depth_action=9))
    assert np.array_equal(learner.q, before[0]) and np.array_equal(learner.visits, before[1])  # nothing half-learned
    with pytest.raises(ValueError, match="exceed"):
        QSettings(depth_actions=(0.0, -0.05))


def test_settings_stored_before_the_depth_decision_choose_as_they_did():
    stored = QSettings().to_json()
    assert stored["depth_actions"] == list(DEPTH_ACTIONS)
    del stored["depth_actions"]
    old = QSettings.from_json(stored)
    assert old.depth_actions == NO_DEPTH_ACTIONS
    learner = ScoopQLearner(old, np.zeros(5), GOAL, GRAIN, seed=3)
    for t in range(30):  # the draws the learner made before the entry's decision existed
        rng = np.random.default_rng([3, t])
        explore = rng.random(5) < old.epsilon(t)
        random_actions = rng.integers(0, len(old.actions), 5)
        expected = np.where(explore, random_actions, learner.greedy())
        assert learner.choose(t).actions == tuple(expected) and learner.choose(t).depth == 0
    assert TrialRecord.from_json({"trial": 0, "actions": [2] * 5, "waypoint_work_j": [0.0] * 5, "weighed_kg": 0.0,
                                  "joint_work_j": 0.0}).depth_action == 0


def _fake_outcome(offsets) -> tuple[tuple[float, ...], float]:
    """A deterministic stand-in for the twin: more nose-down fills more and costs more."""
    offsets = np.asarray(offsets)
    return tuple(0.05 + 0.1 * np.abs(offsets)), 0.03 + 0.1 * float(offsets.mean())


def test_replay_rebuilds_the_online_table_exactly_and_refuses_foreign_records():
    online = _learner()
    records = []
    for batch in online.batches(12):
        chosen = {t: online.choose(t) for t in batch}
        for t in batch:
            works, weighed = _fake_outcome(online.offsets(chosen[t].actions))
            weighed -= online.depth_offset(chosen[t].depth)  # deeper fills more
            record = TrialRecord(t, chosen[t].actions, works, weighed, 60.0, chosen[t].depth)
            online.update(record)
            records.append(record)
    rebuilt = replay(online.settings, online.base, GOAL, GRAIN, online.seed, records[::-1])
    assert np.array_equal(rebuilt.q, online.q) and rebuilt.greedy().tolist() == online.greedy().tolist()
    assert np.array_equal(rebuilt.q_depth, online.q_depth) and rebuilt.greedy_depth() == online.greedy_depth()
    assert np.any(online.q != 0) and np.count_nonzero(online.q_depth) > 1
    import dataclasses

    moved = [dataclasses.replace(r, depth_action=(r.depth_action + 1) % 5) if r.trial == 4 else r for r in records]
    with pytest.raises(ValueError, match="not the ones"):
        replay(online.settings, online.base, GOAL, GRAIN, online.seed, moved)
    with pytest.raises(ValueError, match="not the ones"):
        replay(online.settings, online.base, GOAL, GRAIN, online.seed + 1, records)
    with pytest.raises(ValueError, match="0..n-1"):
        replay(online.settings, online.base, GOAL, GRAIN, online.seed, records[1:])


def test_convergence_needs_a_stable_greedy_profile_and_a_settled_effort():
    greedy = [[0], [1], [1], [2], [2], [2], [2], [2]]
    assert max(convergence(greedy, [1.0] * 8)) == 4
    efforts = [1.0] * 4 + [2.0] * 4
    assert max(convergence([[0]] * 8, efforts, window=1)) == 5
    assert convergence([], []) == (0, 0)
    assert convergence(greedy, efforts, window=1) == (4, 5)  # the halves: greedy from trial 4, effort from trial 5


def test_a_record_with_a_pitch_action_out_of_range_changes_nothing():
    """Checked before the first entry changes: an index past the end would fail half-way through the update, and
    a negative one would wrap silently to the last action."""
    for bad in ((9, 2, 2, 2, 2), (2, 2, -1, 2, 2)):
        learner = _learner()
        record = TrialRecord(0, bad, (0.1,) * 5, weighed_kg=GOAL, joint_work_j=50.0)
        with pytest.raises(ValueError, match="pitch action"):
            learner.update(record)
        assert not learner.q.any() and not learner.visits.any() and not learner.visits_depth.any()
