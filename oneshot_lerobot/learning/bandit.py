"""The coaching bandit (paper section III-E): discrete arms along the coach's axis, a reward from the quantity the
wrist F/T says was delivered, and two ways of choosing the next arm.

- Arms: offsets of the coached skill along the coached axis, in the coached direction, from the demonstrated pose
  (`coach_arms`): for a turn ROTATION_ARMS (rad, 0.2 .. 1.4 in 0.1 steps), for a move TRANSLATION_ARMS (m, 0.5 ..
  20 mm in 0.5 mm steps), each times the direction's sign.
- Reward of a trial that delivered d for a goal G (kg): R = c1 inside the tolerance |d - G| <= tol, else
  -c2 min(|d - G| / G, 1): the paper's c1/c2 form (c2 > c1 > 0), shaped outside the band so that a near miss beats
  a far one.
- `method="epsilon"`, the paper's: epsilon-greedy on the running mean reward per arm, epsilon decaying per epoch
  (epoch = EPOCH_TRIALS trials), untried arms valued 0 (above any miss: each is tried before a miss is repeated).
  While no arm has met the goal it sweeps from the best tried arm, a stride of about a tenth of the arms at a time
  (`sweep_stride`), then the neighbours inside the bracket.
- `method="model"`, beyond the paper: it uses the arms' order (more tilt pours more, a deeper scoop carries more,
  a scoop moved up less: `expected_order`, until two tried arms give the data's slope). While every trial fell
  short (or overshot) it steps beyond the tried range (to the side with more untried arms where every tried arm
  delivered the same, e.g. nothing); once the goal is bracketed, an
  isotonic fit of delivered grams against the arm (scikit-learn; rising or falling as a line through the data says)
  picks the untried arm inside the bracket predicted nearest the goal, and it replays an arm that met the goal; a
  random neighbour with the decaying epsilon. Its answer is the tried arm whose deliveries came nearest the goal;
  its expected reward per arm (the plot) is the reward of the fit's prediction.
- What the reward reads (`quantity`): the delivered quantity (the pour's two still reads), or, for a skill coached
  ahead of a metered pour (the scoop on z for a goal above what the demonstrated scoop carries), the payload the F/T
  weighed the scoop carrying to the pour, against a band CARRY_RESERVE_KG above the goal (`carry_band`): the metered
  pour delivers the goal of any payload above it, so on delivered grams every arm that carries enough ties, and the
  first of the tie (the shallowest) carried just enough on the coaching bed and fell short on beds that fill less.
  The person's goal still comes first there (`CoachBandit.trial_reward`): c1 needs both the goal delivered and the
  payload in the band, and a trial that met the goal ranks above one that missed it.

Both are pure functions of the trial records (`replay`), so the values are rebuilt offline from a rollouts dataset.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..constants import GOAL_TOLERANCE_KG
from ..errors import OneShotError
from ..skills.spec import COACH_AXES, COACH_ROTATIONS

POURS = ("metered", "open")  # how a coached policy pours: metered, flicking out the goal and weighing with the F/T
# after each flick (`unscoop.pour_goal`); open, everything that leaves at the coached tilt (the paper's unscoop)
METHODS = ("epsilon", "model")
ROTATION_ARMS = tuple(round(0.2 + 0.1 * k, 3) for k in range(13))  # rad: 0.2 .. 1.4 (a pour's whole tilt is ~1.35)
# m: 0.5 .. 20 mm in 0.5 mm steps. The scoop's fill is steep in its depth (about 13 g per mm near the
# demonstrated depth on the twin), so steps finer than the +-5 g goal band need half a millimetre; and the range
# reaches 20 mm because a self-evaluated scoop may drag up to 6 mm deeper than demonstrated (its `depth_offset`):
# 12 mm up from there still carried 45 g on two of three beds, more than the 15-35 g partial goals.
TRANSLATION_ARMS = tuple(round(0.0005 * k, 4) for k in range(1, 41))
SIGNS = {"+": 1.0, "-": -1.0, "positive": 1.0, "negative": -1.0}  # any axis: the sign itself
# pitch is nose-down positive: the coach's "pitch down" tilts the lip down
AXIS_DIRECTIONS = dict(zip(COACH_AXES, (("forward", "back"), ("left", "right"), ("up", "down"),  # x y z
                                        ("left", "right"), ("down", "up"), ("left", "right"))))  # roll pitch yaw
SWEEP_STEPS = 10  # epsilon-greedy's coarse sweep crosses the arms in about this many steps (`sweep_stride`)
BANDIT_FORMAT = "oneshot-lerobot coaching v1"
CONVERGED_RUN = 3  # greedy trials in a row inside the band that make a run converged
QUANTITIES = ("delivered", "carried")  # what a coaching's reward reads (module doc)
# kg above the goal: the band a skill coached ahead of a metered pour aims the carried payload at. Its floor is the
# reserve that keeps a bed which fills less than the coaching bed above the goal; its top bounds the heap, which
# spills on the way (see benchmarks/coaching.py)
CARRY_RESERVE_KG = (0.020, 0.040)


class CoachingError(OneShotError, ValueError):
    """A coaching request that cannot run as asked (one line)."""


def direction_sign(axis: str, direction: str) -> float:
    """+1 or -1: the sign of the coached offsets for `direction` along `axis` (its words, or +/-)."""
    words = AXIS_DIRECTIONS.get(axis)
    if words is None:
        raise CoachingError(f"axis {axis!r}: choose one of {', '.join(AXIS_DIRECTIONS)}")
    if direction in words:
        return 1.0 if direction == words[0] else -1.0
    if direction in SIGNS:
        return SIGNS[direction]
    raise CoachingError(f"direction {direction!r} for {axis}: choose one of {', '.join(words)}, + or -")


def arm_label(value: float, axis: str) -> str:
    """An arm as a person reads it: a move in mm (its arms are half millimetres), a turn in rad."""
    if axis in COACH_ROTATIONS:
        return f"{value:+.2f} rad"
    return f"{1000 * value:+.1f} mm"


def expected_order(skill: str, axis: str, direction: str) -> float:
    """What the robot knows before any trial about which way along its arms delivers more (the model bandit's order
    until two arms have been tried): +1 where an arm further out along the coached direction delivers more, -1 where
    less. A scoop moved down digs deeper and carries more, moved up carries less; every other input (a pour tilted
    further pours more) starts at +1 and lets the data say."""
    if skill == "scoop" and axis == "z":
        return -direction_sign(axis, direction)
    return 1.0


def delivery_order(arm_indices, delivered_kg, prior: float) -> float:
    """+1 where a higher arm index delivers more, -1 where less: the sign of a line's slope through the deliveries
    once two arms were tried, `prior` (`expected_order`) before. One rule for the model bandit's steps and for the
    unmet-goal warning's "the arms that would deliver more are untried"."""
    x = np.asarray(arm_indices, dtype=float)
    if len(set(x.tolist())) < 2:
        return 1.0 if prior >= 0 else -1.0
    slope = float(np.polyfit(x, np.asarray(delivered_kg, dtype=float), 1)[0])
    return 1.0 if slope >= 0 else -1.0


def carry_band(goal_kg: float) -> tuple[float, float]:
    """(target, half width) kg of the payload a skill coached ahead of a metered pour should carry to it for
    `goal_kg`: the middle and half the width of CARRY_RESERVE_KG above the goal."""
    lo, hi = CARRY_RESERVE_KG
    return goal_kg + (lo + hi) / 2, (hi - lo) / 2


def sweep_stride(arms: int) -> int:
    """How many arms epsilon-greedy's sweep steps before any arm met the goal (`CoachBandit._nearest_untried`):
    about a tenth of the range, at least one (the 13 pour arms: one; the 40 move arms: four, 2 mm)."""
    return max(1, arms // SWEEP_STEPS)


def scoop_direction(carried_kg: float | None, goal_kg: float) -> str:
    """The direction a person watching an uncoached trial gives the scoop's depth (z) ahead of a metered pour:
    "down" (dig deeper) unless the F/T already weighed the scoop carrying more than the top of its `carry_band`,
    then "up". The metered pour delivers the goal of any payload above it, so only the band matters; a trial whose
    carry was not weighed (None) is coached down, the issue's "dig deeper"."""
    target_kg, half_kg = carry_band(goal_kg)
    return "up" if carried_kg is not None and carried_kg > target_kg + half_kg else "down"


def coach_arms(axis: str, direction: str) -> tuple[float, ...]:
    """The arms (offsets, m or rad) along `axis` in `direction`."""
    sign = direction_sign(axis, direction)
    magnitudes = ROTATION_ARMS if axis in COACH_ROTATIONS else TRANSLATION_ARMS
    return tuple(sign * m for m in magnitudes)


@dataclass(frozen=True)
class BanditSettings:
    tolerance_kg: float = GOAL_TOLERANCE_KG
    c1: float = 1.0  # reward inside the band
    c2: float = 2.0  # the largest penalty outside it (c2 > c1 > 0)
    epsilon0: float = 0.3
    epsilon_decay: float = 0.6  # per epoch
    epsilon_min: float = 0.02
    epoch_trials: int = 3  # trials per epoch

    def epsilon(self, trial: int) -> float:
        return max(self.epsilon_min, self.epsilon0 * self.epsilon_decay ** (trial // self.epoch_trials))

    def reward(self, measured_kg: float, target_kg: float, band_kg: float | None = None) -> float:
        """c1 within `band_kg` (default the tolerance) of the target, else -c2 min(|error| / target, 1)."""
        error = abs(measured_kg - target_kg)
        if error <= (self.tolerance_kg if band_kg is None else band_kg):
            return self.c1
        return -self.c2 * min(error / target_kg, 1.0)

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class CoachTrial:
    """What one trial did, as the robot measured it: the arm, the delivered quantity the F/T weighed, and the payload
    it weighed carried to the pour (None where the trial did not reach it)."""

    trial: int
    arm: int
    delivered_kg: float
    carried_kg: float | None = None

    def to_json(self) -> dict:
        return {"trial": self.trial, "arm": self.arm, "delivered_kg": self.delivered_kg,
                "carried_kg": self.carried_kg}

    @classmethod
    def from_json(cls, row: dict) -> CoachTrial:
        """A trial back from `to_json` (or a coaching report's row); a row from before `carried_kg` carried None."""
        carried = row.get("carried_kg")
        return cls(int(row["trial"]), int(row["arm"]), float(row["delivered_kg"]),
                   None if carried is None else float(carried))

    def measured(self, quantity: str) -> float:
        """The quantity a bandit's reward reads (QUANTITIES); a pour never reached carried nothing."""
        if quantity == "carried":
            return float(self.carried_kg) if self.carried_kg is not None else 0.0
        return self.delivered_kg


class CoachBandit:
    """The bandit over `arms` for `goal_kg` (see the module doc). `choose(t)`, then `update(record)`. Its reward
    reads `quantity` (QUANTITIES) against `target_kg` +- `band_kg`: the goal and the tolerance for the delivered
    quantity, `carry_band(goal)` for the carried payload."""

    def __init__(self, arms: tuple[float, ...], goal_kg: float, method: str = "epsilon",
                 settings: BanditSettings | None = None, seed: int = 0, order: float = 1.0,
                 quantity: str = "delivered") -> None:
        if method not in METHODS:
            raise CoachingError(f"--method {method!r}: choose one of {', '.join(METHODS)}")
        if not goal_kg > 0:
            raise CoachingError(f"goal {1000 * goal_kg:g} g: the goal must be more than 0 g")
        if quantity not in QUANTITIES:
            raise CoachingError(f"quantity {quantity!r}: one of {', '.join(QUANTITIES)}")
        self.arms = tuple(float(a) for a in arms)
        self.goal_kg = float(goal_kg)
        self.method = method
        self.settings = settings or BanditSettings()
        self.quantity = quantity
        self.target_kg, self.band_kg = ((self.goal_kg, self.settings.tolerance_kg) if quantity == "delivered"
                                        else carry_band(self.goal_kg))
        self.rng = np.random.default_rng(seed)
        self.prior_order = 1.0 if order >= 0 else -1.0  # `expected_order`: the model's order before two arms are tried
        self.counts = np.zeros(len(self.arms), dtype=int)
        self.sums = np.zeros(len(self.arms))
        self.records: list[CoachTrial] = []

    # ------------------------------------------------------------------ values
    @property
    def values(self) -> np.ndarray:
        """Expected reward per arm: the running mean (epsilon), or the reward of the model's prediction (model)."""
        if self.method == "model":
            predicted = self.predicted_kg()
            if predicted is None:
                return np.zeros(len(self.arms))
            return np.array([self.reward(p) for p in predicted])
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.counts > 0, self.sums / np.maximum(self.counts, 1), 0.0)

    def reward(self, measured_kg: float) -> float:
        """The paper's c1/c2 reward of a trial that measured `measured_kg` of the bandit's quantity."""
        return self.settings.reward(measured_kg, self.target_kg, self.band_kg)

    def _measured(self) -> np.ndarray:
        return np.array([r.measured(self.quantity) for r in self.records])

    def predicted_kg(self) -> np.ndarray | None:
        """The isotonic fit's quantity (delivered or carried) at every arm (None before any trial)."""
        if not self.records:
            return None
        x = np.array([r.arm for r in self.records], dtype=float)
        y = self._measured()
        if len(set(x.tolist())) < 2:
            return np.full(len(self.arms), float(np.mean(y)))
        from sklearn.isotonic import IsotonicRegression

        fit = IsotonicRegression(increasing=self._order() > 0, out_of_bounds="clip").fit(x, y)
        return fit.predict(np.arange(len(self.arms), dtype=float))

    def tried_means_kg(self) -> np.ndarray:
        """The mean measured quantity (F/T: delivered or carried) per arm; NaN where untried."""
        sums = np.zeros(len(self.arms))
        for r in self.records:
            sums[r.arm] += r.measured(self.quantity)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.counts > 0, sums / np.maximum(self.counts, 1), np.nan)

    def greedy(self) -> int:
        if self.method == "model" and self.records:
            # the answer is what was seen: the tried arm whose deliveries came nearest the goal (the fit only
            # steers the search; on a granular, noisy fill it can promise what no arm delivers); on the carried
            # payload, of the arms that delivered the goal (if any did) the one that carried nearest the target
            distance = np.abs(self.tried_means_kg() - self.target_kg)
            met = self.met_goal() if self.quantity == "carried" else None
            if met is not None and met.any():
                distance = np.where(met, distance, np.nan)
            return int(np.nanargmin(distance))
        values = self.values
        if self.method == "epsilon" and self.counts.any():
            # the answer is a tried arm: an untried one's 0 only makes the search try it
            values = np.where(self.counts > 0, values, -np.inf)
        return int(np.flatnonzero(values == values.max())[0])

    # ------------------------------------------------------------------ choosing
    def choose(self, trial: int) -> int:
        eps = self.settings.epsilon(trial)
        explore = self.rng.random() < eps
        if self.method == "epsilon":
            if explore:
                return int(self.rng.integers(len(self.arms)))
            untried = np.flatnonzero(self.counts == 0)
            values = self.values
            if values.max() <= 0 and len(untried):  # nothing has met the goal yet: try what has not been tried
                return self._nearest_untried(untried)
            return self.greedy()
        return self._choose_model(explore)

    def _nearest_untried(self, untried: np.ndarray) -> int:
        """The next arm of a sweep from where it is best (the middle arm first), coarse then fine: the untried arm a
        stride (`sweep_stride`) from the best tried one, on a side where no tried arm lies in between, else the
        untried arm nearest it. One arm at a time, forty half-millimetre arms took most of 12 trials to cross the
        5-10 mm from the middle arm to the band (demo seed 303); the stride crosses it in two or three trials, and
        the neighbours then refine inside the bracket."""
        if not self.records:
            return len(self.arms) // 2
        best = int(np.argmax(np.where(self.counts > 0, self.values, -np.inf)))
        tried = np.flatnonzero(self.counts > 0)
        stride = sweep_stride(len(self.arms))
        for side in (-1, 1):
            arm = int(np.clip(best + side * stride, 0, len(self.arms) - 1))
            between = tried[(tried - best) * side > 0]
            if arm != best and self.counts[arm] == 0 and not np.any(np.abs(between - best) < abs(arm - best)):
                return arm
        return int(untried[np.argmin(np.abs(untried - best))])

    def _choose_model(self, explore: bool) -> int:
        if not self.records:
            return len(self.arms) // 2
        measured = self._measured()
        tried = sorted({r.arm for r in self.records})
        if np.all(measured < self.target_kg - self.band_kg) or np.all(measured > self.target_kg + self.band_kg):
            # every trial fell short (or overshot): step beyond the tried range, towards the goal
            short = bool(np.all(measured < self.target_kg))
            if len(tried) > 1 and np.ptp(measured) <= self.band_kg:
                # every tried arm delivered the same (e.g. nothing: a scoop coached up past the bed's top): the
                # order says nothing, so look on the side with more arms left untried
                more = len(self.arms) - 1 - max(tried) > min(tried)
            else:
                more = short == (self._order() > 0)
            edge = max(tried) if more else min(tried)
            step = max(1, len(self.arms) // 6)
            choice = int(np.clip(edge + (step if more else -step), 0, len(self.arms) - 1))
        else:
            best = self.greedy()
            inside = np.arange(tried[0], tried[-1] + 1)
            untried = inside[self.counts[inside] == 0]
            if abs(self.tried_means_kg()[best] - self.target_kg) <= self.band_kg or not len(untried):
                choice = best  # it met the goal (or nothing inside the bracket is left to try): play it
            else:  # bracketed: the untried arm inside the bracket the monotone fit puts nearest the goal
                predicted = self.predicted_kg()
                choice = int(untried[np.argmin(np.abs(predicted[untried] - self.target_kg))])
        if explore:
            choice = int(np.clip(choice + self.rng.choice([-1, 1]), 0, len(self.arms) - 1))
        return choice

    def _order(self) -> float:
        """+1 where an arm further along the coached direction (a higher index: arms go outwards from the
        demonstrated pose) delivers more, -1 where less: the slope of the data once two arms were tried, before that
        the prior (`expected_order`: more tilt pours more, a scoop moved up carries less)."""
        return delivery_order([r.arm for r in self.records], self._measured(), self.prior_order)

    def trial_reward(self, record: CoachTrial) -> float:
        """A trial's reward. On the delivered quantity, `reward`. On the carried payload, the person's goal comes
        first: c1 where the trial delivered the goal (within the tolerance) *and* carried a payload within the band;
        a trial that delivered the goal with a payload outside the band gets -c2/2 min(|carried - target| /
        target, 1), in [-c2/2, 0); one that missed the goal gets -c2/2 (1 + min(|delivered - G| / G, 1)), in [-c2,
        -c2/2]. A trial that met the goal thus ranks above one that missed it, and, both below 0, neither stops
        epsilon-greedy's search for the band (it tries untried arms while no tried one is above 0)."""
        if self.quantity == "delivered":
            return self.reward(record.delivered_kg)
        s = self.settings
        goal_error = abs(record.delivered_kg - self.goal_kg)
        if goal_error > s.tolerance_kg:
            return -s.c2 / 2 * (1 + min(goal_error / self.goal_kg, 1.0))
        carried = record.measured("carried")
        if abs(carried - self.target_kg) <= self.band_kg:
            return s.c1
        return -s.c2 / 2 * min(abs(carried - self.target_kg) / self.target_kg, 1.0)

    def met_goal(self) -> np.ndarray:
        """Per arm: every trial of it delivered the goal within the tolerance (False where untried)."""
        met = self.counts > 0
        for r in self.records:
            if abs(r.delivered_kg - self.goal_kg) > self.settings.tolerance_kg:
                met[r.arm] = False
        return met

    def update(self, record: CoachTrial) -> float:
        reward = self.trial_reward(record)
        self.counts[record.arm] += 1
        self.sums[record.arm] += reward
        self.records.append(record)
        return reward

    def to_json(self) -> dict:
        return {"format": BANDIT_FORMAT, "method": self.method, "arms": list(self.arms), "goal_kg": self.goal_kg,
                "prior_order": self.prior_order, "quantity": self.quantity, "target_kg": self.target_kg,
                "band_kg": self.band_kg,
                "settings": self.settings.to_json(), "counts": self.counts.tolist(), "values": self.values.tolist(),
                "greedy": self.greedy(), "records": [r.to_json() for r in self.records]}


def replay(arms, goal_kg: float, method: str, settings: BanditSettings, seed: int,
           records: list[CoachTrial], order: float = 1.0, quantity: str = "delivered") -> CoachBandit:
    """The bandit after `records`, rebuilt from them alone (the same values as the online run)."""
    bandit = CoachBandit(tuple(arms), goal_kg, method, settings, seed, order, quantity)
    for record in records:
        bandit.update(record)
    return bandit


def simulate(bandits: list[CoachBandit], trials: int, outcomes) -> list[tuple[list[int], list[float]]]:
    """Play `trials` trials of each bandit in lock-step, where `outcomes([(bandit index, arm), ...])` gives each its
    (F/T delivered kg, true delivered kg, F/T carried kg or None), e.g. the branched trials of one saved state, run
    together (the twin is deterministic: an arm replayed from the same state delivers the same, so a benchmark may
    memoise them).
    Returns per bandit the greedy arm after each trial and the true kg per trial (for `converged_trial`).
    `oneshot coach` plays the same choose -> trial -> update loop, one trial at a time, on the twin."""
    histories: list[tuple[list[int], list[float]]] = [([], []) for _ in bandits]
    for t in range(trials):
        arms = [b.choose(t) for b in bandits]
        for i, (bandit, arm, (delivered, truth, carried)) in enumerate(
                zip(bandits, arms, outcomes(list(enumerate(arms))))):
            bandit.update(CoachTrial(t, arm, float(delivered), None if carried is None else float(carried)))
            histories[i][0].append(bandit.greedy())
            histories[i][1].append(float(truth))
    return histories


def converged_trial(records: list[CoachTrial], truth_kg: list[float], goal_kg: float, greedy_history: list[int],
                    tolerance_kg: float = GOAL_TOLERANCE_KG, run: int = CONVERGED_RUN) -> int | None:
    """The trial count after which the greedy arm delivered within the tolerance of the goal (ground truth) on `run`
    consecutive trials that played it (None: never). One arm: a streak restarts when the greedy arm changes, even
    when the new arm also lands in the band (three neighbouring arms hitting once each is not an answer that
    held three times)."""
    streak, streak_arm = 0, None
    for t, (record, truth) in enumerate(zip(records, truth_kg)):
        greedy_now = greedy_history[t - 1] if t > 0 else None
        if record.arm == greedy_now and abs(truth - goal_kg) <= tolerance_kg:
            streak = streak + 1 if record.arm == streak_arm else 1
            streak_arm = record.arm
            if streak >= run:
                return t + 1
        else:
            streak, streak_arm = 0, None
    return None


def goal_value(answers: list[dict], goal_kg: float) -> float:
    """The coached offset for `goal_kg` from coached goals' answers ({"goal_kg", "value"}), interpolated linearly
    between the nearest two (the coached range; outside it, CoachingError)."""
    if not answers:
        raise CoachingError("the policy has no coached goals: run `oneshot coach` first")
    pts = sorted((float(a["goal_kg"]), float(a["value"])) for a in answers)
    goals = [g for g, _ in pts]
    lo, hi = goals[0], goals[-1]
    if not lo - 1e-9 <= goal_kg <= hi + 1e-9:
        raise CoachingError(f"--goal-g {1000 * goal_kg:g}: outside the coached range {1000 * lo:g}-{1000 * hi:g} g "
                            "(coach that goal too)")
    if math.isclose(lo, hi):
        return pts[0][1]
    return float(np.interp(goal_kg, goals, [v for _, v in pts]))
