"""The coaching bandit (`learning/bandit.py`): arms along the coached axis and direction, the c1/c2 reward, epsilon
decaying per epoch, the model-based choice stepping towards the goal, the offline replay, goal interpolation."""

from __future__ import annotations

import numpy as np
import pytest

from oneshot_lerobot.learning.bandit import (
    ROTATION_ARMS,
    TRANSLATION_ARMS,
    BanditSettings,
    CoachBandit,
    CoachingError,
    CoachTrial,
    coach_arms,
    converged_trial,
    goal_value,
    replay,
    simulate,
)

GOAL = 0.025


def _pour(arm_value: float) -> float:
    """A monotone pour: more tilt delivers more (kg)."""
    return float(np.clip(0.1 * (arm_value - 0.3), 0.0, 0.09))


def test_arms_follow_the_axis_and_the_direction():
    assert coach_arms("pitch", "down") == ROTATION_ARMS  # nose down is positive pitch
    assert coach_arms("pitch", "up") == tuple(-a for a in ROTATION_ARMS)
    assert all(a < 0 for a in coach_arms("z", "down")) and all(a > 0 for a in coach_arms("z", "up"))
    assert coach_arms("z", "up") == TRANSLATION_ARMS and max(TRANSLATION_ARMS) == 0.020 and len(TRANSLATION_ARMS) == 40
    with pytest.raises(CoachingError, match="direction 'sideways' for pitch: choose one of down, up"):
        coach_arms("pitch", "sideways")
    with pytest.raises(CoachingError, match="axis 'w'"):
        coach_arms("w", "down")


def test_reward_is_c1_inside_the_band_and_worse_further_outside():
    s = BanditSettings()
    assert s.c2 > s.c1 > 0
    assert s.reward(GOAL + 0.004, GOAL) == s.c1
    near, far = s.reward(GOAL + 0.008, GOAL), s.reward(GOAL + 0.020, GOAL)
    assert far < near < 0 and s.reward(1.0, GOAL) == -s.c2
    assert s.epsilon(0) == s.epsilon(s.epoch_trials - 1) > s.epsilon(s.epoch_trials) >= s.epsilon_min


@pytest.mark.parametrize("method", ["epsilon", "model"])
def test_both_methods_find_the_arm_that_delivers_the_goal(method):
    arms = coach_arms("pitch", "down")
    bandit = CoachBandit(arms, GOAL, method, seed=3)
    for t in range(30):
        arm = bandit.choose(t)
        bandit.update(CoachTrial(t, arm, _pour(arms[arm])))
    assert abs(_pour(arms[bandit.greedy()]) - GOAL) <= BanditSettings().tolerance_kg
    again = replay(arms, GOAL, method, bandit.settings, 3, bandit.records)
    assert np.array_equal(again.values, bandit.values) and again.greedy() == bandit.greedy()


@pytest.mark.parametrize("seed", range(4))
def test_the_model_brackets_the_goal_within_a_few_trials(seed):
    """It uses the arms' order: from the middle arm it steps towards the goal and interpolates between the trials
    that fell short and over, so a monotone pour is met in a handful of trials."""
    arms = coach_arms("pitch", "down")
    bandit = CoachBandit(arms, GOAL, "model", seed=seed)
    for t in range(4):
        arm = bandit.choose(t)
        bandit.update(CoachTrial(t, arm, _pour(arms[arm])))
    assert abs(_pour(arms[bandit.greedy()]) - GOAL) <= BanditSettings().tolerance_kg


def test_convergence_counts_three_greedy_trials_inside_the_band():
    records = [CoachTrial(0, 2, 0.0), CoachTrial(1, 5, 0.0), CoachTrial(2, 5, 0.0), CoachTrial(3, 5, 0.0),
               CoachTrial(4, 5, 0.0)]
    truth = [0.0, GOAL, GOAL + 0.001, GOAL - 0.001, GOAL]
    greedy = [2, 5, 5, 5, 5]
    assert converged_trial(records, truth, GOAL, greedy) == 5  # trials 2..4 played the greedy arm (5) inside the band
    assert converged_trial(records, [0.0] * 5, GOAL, greedy) is None


def test_convergence_needs_one_arm_three_times_not_three_neighbours_once_each():
    """Greedy arms 2 -> 3 -> 4, each landing in the band once: no arm held the goal three times in a row."""
    records = [CoachTrial(0, 1, 0.0), CoachTrial(1, 2, 0.0), CoachTrial(2, 3, 0.0), CoachTrial(3, 4, 0.0),
               CoachTrial(4, 4, 0.0), CoachTrial(5, 4, 0.0)]
    truth = [0.0, GOAL, GOAL, GOAL, GOAL, GOAL]
    greedy = [2, 3, 4, 4, 4, 4]  # the greedy arm after each trial: trial t played greedy[t - 1]
    assert converged_trial(records, truth, GOAL, greedy) == 6  # arm 4 at trials 3, 4 and 5
    assert converged_trial(records[:5], truth[:5], GOAL, greedy[:5]) is None


def test_goals_between_coached_ones_are_interpolated():
    answers = [{"goal_kg": 0.015, "value": 0.4}, {"goal_kg": 0.035, "value": 0.8}]
    assert goal_value(answers, 0.025) == pytest.approx(0.6)
    assert goal_value(answers, 0.015) == pytest.approx(0.4)
    with pytest.raises(CoachingError, match="outside the coached range 15-35 g"):
        goal_value(answers, 0.05)


@pytest.mark.parametrize("method", ["epsilon", "model"])
def test_simulate_plays_the_same_loop_as_choosing_and_updating_by_hand(method):
    arms = coach_arms("pitch", "down")
    by_hand = CoachBandit(arms, GOAL, method, seed=3)
    greedy = []
    for t in range(8):
        arm = by_hand.choose(t)
        by_hand.update(CoachTrial(t, arm, _pour(arms[arm])))
        greedy.append(by_hand.greedy())
    played = [CoachBandit(arms, GOAL, method, seed=3), CoachBandit(arms, 2 * GOAL, method, seed=3)]
    asked = []

    def outcomes(batch):
        asked.append(len(batch))
        return [(_pour(played[i].arms[arm]), _pour(played[i].arms[arm]), None) for i, arm in batch]

    (history, truths), (other, _) = simulate(played, 8, outcomes)
    assert asked == [2] * 8  # one batch per trial, one arm per bandit
    assert [r.arm for r in played[0].records] == [r.arm for r in by_hand.records] and history == greedy
    assert truths == [r.delivered_kg for r in by_hand.records]
    assert np.allclose(played[0].values, by_hand.values)
    assert [r.arm for r in played[1].records] != [r.arm for r in by_hand.records]  # its own goal, its own arms


BALL_KG = 0.0041


def _granular_fill(arm_value: float) -> float:
    """A scoop's fill against its coached rise (m) as the twin showed it: ~13 g less per mm, whole balls, and a
    ball more or less here and there (not monotone)."""
    mm = 1000 * arm_value
    jitter = (-1, 0, 1, 0, 1, -1, 0, 0, 1, -1)[int(round(2 * mm)) % 10]
    return BALL_KG * max(0, round(27 - 3.2 * mm) + jitter)


@pytest.mark.parametrize("seed", range(4))
def test_the_models_answer_is_a_tried_arm_that_met_the_goal_on_a_granular_noisy_fill(seed):
    arms = coach_arms("z", "up")
    goal = 0.035
    assert any(abs(_granular_fill(a) - goal) <= BanditSettings().tolerance_kg for a in arms)
    bandit = CoachBandit(arms, goal, "model", seed=seed)
    for t in range(12):
        arm = bandit.choose(t)
        bandit.update(CoachTrial(t, arm, _granular_fill(arms[arm])))
    answer = bandit.greedy()
    assert bandit.counts[answer] > 0  # what it answers, it has seen
    assert abs(_granular_fill(arms[answer]) - goal) <= BanditSettings().tolerance_kg
    assert bandit.counts[answer] >= 3  # once met, it plays it (but for the decaying exploration)


# grams the scoop carried against how far it was coached down (mm), on one bed of make demo's self-evaluated policy
# (0.5 and 4-7.5 mm measured on the twin, 1-3.5 mm in between interpolated): a steep rise, then a noisy plateau
DEEPER_SCOOP_G = {0.5: 57, 1: 70, 1.5: 82, 2: 94, 2.5: 102, 3: 115, 3.5: 123, 4: 131, 4.5: 119, 5: 111, 5.5: 127,
                  6: 131, 6.5: 119, 7: 127, 7.5: 143}


def _deeper_scoop(arm_value: float) -> float:
    mm = round(-2000 * arm_value) / 2
    return DEEPER_SCOOP_G.get(mm, 143 + 3 * (mm - 7.5)) / 1000


@pytest.mark.parametrize("seed", range(4))
def test_the_model_meets_a_goal_on_arms_that_go_the_negative_way(seed):
    """Arms coached down are negative offsets: the model's order is along the arms (outwards from the demonstrated
    pose), not their signed values, so from the middle arm's overshoot it steps back towards the shallower arms."""
    arms = coach_arms("z", "down")
    bandit = CoachBandit(arms, 0.100, "model", seed=seed)
    greedy, truths = [], []
    for t in range(12):
        arm = bandit.choose(t)
        bandit.update(CoachTrial(t, arm, _deeper_scoop(arms[arm])))
        greedy.append(bandit.greedy())
        truths.append(_deeper_scoop(arms[arm]))
    assert abs(_deeper_scoop(arms[bandit.greedy()]) - 0.100) <= BanditSettings().tolerance_kg
    assert converged_trial(bandit.records, truths, 0.100, greedy) is not None


def test_expected_order_knows_a_scoop_moved_up_carries_less():
    from oneshot_lerobot.learning.bandit import expected_order

    assert expected_order("scoop", "z", "up") == -1.0 and expected_order("scoop", "z", "down") == 1.0
    assert expected_order("unscoop", "pitch", "down") == 1.0  # a pour tilted further pours more


@pytest.mark.parametrize("seed", range(4))
def test_after_one_short_trial_on_scoop_z_up_the_model_steps_back_towards_the_demonstrated_depth(seed):
    """Moved up, a scoop carries less: when the first (middle) arm fell short, the next is nearer the demonstrated
    pose (a lower index). With no prior it stepped further up, where the scoop carries even less (`make demo`'s
    coaching: 10.5 mm up delivered 28.5 g of a 100 g goal, then 13 mm up 0 g)."""
    from oneshot_lerobot.learning.bandit import expected_order

    arms = coach_arms("z", "up")
    middle = len(arms) // 2
    goal = 0.030
    assert _granular_fill(arms[middle]) < goal - BanditSettings().tolerance_kg
    chosen = {}
    for order in (expected_order("scoop", "z", "up"), 1.0):
        bandit = CoachBandit(arms, goal, "model", seed=seed, order=order)
        first = bandit.choose(0)
        bandit.update(CoachTrial(0, first, _granular_fill(arms[first])))
        chosen[order] = (first, bandit.choose(1))
    assert chosen[-1.0][0] == middle and chosen[-1.0][1] < middle
    assert chosen[1.0][1] > middle  # the same bandit without the prior goes the wrong way


def _metered(carried_kg: float, goal_kg: float) -> float:
    """A metered pour: it delivers the goal of any payload above it (to a ball), all of one below it."""
    return goal_kg + BALL_KG / 2 if carried_kg >= goal_kg else carried_kg


@pytest.mark.parametrize("method", ["epsilon", "model"])
@pytest.mark.parametrize("seed", range(3))
def test_a_scoop_coached_ahead_of_a_metered_pour_aims_its_carried_payload_above_the_goal(method, seed):
    """Ahead of a metered pour every scoop that carries enough delivers the goal: on delivered grams the answer is
    whatever reached first, often a scoop that carried just enough on this bed. On the carried payload (`quantity=
    "carried"`) the answer carries a reserve of CARRY_RESERVE_KG above the goal."""
    from oneshot_lerobot.learning.bandit import CARRY_RESERVE_KG, carry_band, expected_order

    arms = coach_arms("z", "down")
    goal = 0.100
    target, band = carry_band(goal)
    assert target - band == pytest.approx(goal + CARRY_RESERVE_KG[0]) and target + band == pytest.approx(
        goal + CARRY_RESERVE_KG[1])
    answers = {}
    for quantity in ("delivered", "carried"):
        bandit = CoachBandit(arms, goal, method, seed=seed, order=expected_order("scoop", "z", "down"),
                             quantity=quantity)
        for t in range(12):
            arm = bandit.choose(t)
            carried = _deeper_scoop(arms[arm])
            bandit.update(CoachTrial(t, arm, _metered(carried, goal), carried))
        answers[quantity] = _deeper_scoop(arms[bandit.greedy()])
        assert bandit.counts[bandit.greedy()] > 0
    assert goal + CARRY_RESERVE_KG[0] - 1e-9 <= answers["carried"] <= goal + CARRY_RESERVE_KG[1] + 1e-9
    rebuilt = replay(arms, goal, method, BanditSettings(), seed, bandit.records,
                     expected_order("scoop", "z", "down"), "carried")
    assert rebuilt.greedy() == bandit.greedy() and np.allclose(rebuilt.values, bandit.values)


@pytest.mark.parametrize("method", ["epsilon", "model"])
def test_on_the_carried_payload_an_arm_that_missed_the_goal_never_answers_over_one_that_met_it(method):
    """The person's goal comes first: an arm whose payload lay in the band but whose pour missed the goal (the
    metered pour's last flick sent a cluster) ranks below one that delivered the goal with a payload outside the
    band; both below an arm that did both."""
    from oneshot_lerobot.learning.bandit import carry_band

    arms = coach_arms("z", "down")
    goal = 0.100
    target, band = carry_band(goal)
    bandit = CoachBandit(arms, goal, method, quantity="carried")
    in_band_missed = bandit.update(CoachTrial(0, 10, goal + 0.007, target))
    met_heavy = bandit.update(CoachTrial(1, 20, goal - 0.001, target + 2 * band))
    assert in_band_missed < met_heavy < 0 and bandit.greedy() == 20
    both = bandit.update(CoachTrial(2, 14, goal + 0.002, target - band / 2))
    assert both == bandit.settings.c1 and bandit.greedy() == 14


def test_the_scoops_coached_direction_follows_what_the_ft_weighed_it_carrying_against_its_band():
    """A person watching the uncoached trial asks for a deeper scoop (down) when it carried at most the band's top,
    a shallower one (up) above it, and down when nothing was weighed."""
    from oneshot_lerobot.learning.bandit import carry_band, scoop_direction

    goal = 0.100
    target, band = carry_band(goal)
    assert scoop_direction(target + band + 0.001, goal) == "up"
    assert scoop_direction(target + band - 0.001, goal) == "down"
    assert scoop_direction(goal - 0.030, goal) == "down"
    assert scoop_direction(None, goal) == "down"
    assert scoop_direction(target + band + 0.001, goal + 0.010) == "down"  # the band moves with the goal


def test_epsilon_greedy_sweeps_forty_arms_coarse_then_fine_until_an_arm_meets_the_goal():
    """With nothing met yet, the sweep steps a tenth of the range (4 of 40 arms) from the best tried arm, on the
    sides not yet bracketed, then refines next to it, and plays the arm that met the goal."""
    from oneshot_lerobot.learning.bandit import BanditSettings, sweep_stride

    arms = coach_arms("z", "down")
    assert len(arms) == 40 and sweep_stride(len(arms)) == 4 and sweep_stride(13) == 1
    bandit = CoachBandit(arms, 0.090, "epsilon", BanditSettings(epsilon0=0.0, epsilon_min=0.0))
    chosen = []
    for t in range(7):
        arm = bandit.choose(t)
        chosen.append(arm)
        bandit.update(CoachTrial(t, arm, 0.004 * arm))  # 4 g more per arm: 22 and 23 meet the goal, 24 does not
    assert chosen == [20, 16, 24, 28, 23, 23, 23]
