"""Self-evaluation's Q-learning of the scoop's orientation along its path (paper sections III-D and IV-A).

The MDP, exactly as implemented (the README's "Self-evaluation" section says the same):

- **decisions**: first, at the entry (state `entry`), the drag's depth d from DEPTH_ACTIONS (m along the
  container's z, negative deeper: the issue's "the drag's depth where filling needs them"; the robot executing a
  person's motion often carries less than the person did, and no orientation fills a drag that runs too high);
  then the scoop's drag sampled into K waypoints (`skills.spec.SCOOP_WAYPOINTS`, spread evenly over the path): at
  waypoint k a pitch change a_k from PITCH_ACTIONS (rad, nose down positive, about the tool's y axis) around a base
  profile b: the least-resistance path of RFT (`--bootstrap rft`) or the demonstration (`--bootstrap none`,
  b = 0). The scoop then runs offsets clip(b_k + a_k, +-SCOOP_OFFSET_LIMIT) at depth_offset d.
- **state**: s_k = (k, delta) with delta = 1 when s* is reached. During the drag delta = 0 (the wrist can weigh
  the scoop only once it is out of the bed and still), so the decision states are the entry and the K waypoints,
  and the tables are Q_depth[d] (|D|) and Q[k, a] (K x |A|); after the last waypoint the episode ends in the
  terminal state delta' in {0, 1}, measured
  by weighing: the F/T payload, held still after the retract, at least s* minus one grain (`Goal`), where s* is
  what the robot saw the person carry (`perception.quantity`), raised to the task's own minimum transfer plus
  TASK_MARGIN_GRAINS when the person carried less (a demonstration that moved too little still teaches the motion,
  not the quantity). No upper bound: an earlier band (s* to s* + 30%) scored an overfilled scoop like an empty one,
  and where the pitch steps jump past the band (demo seed 202: 30 g at the demonstration's pitch, 75-135 g one
  step nose down) every change missed and the effort term walked the scoop nose up to empty; more fill than s*
  costs more work, which the reward already charges. Terminal states have value 0.
- **reward**: r_k = -W_k / EFFORT_SCALE_J, W_k the resistance work the wrist F/T measures while the drag is
  nearest waypoint k (sum |F_ext . dx|, `SkillRuntime`); the last step adds c1 delta' - c2 (1 - delta') with
  c2 > c1 > 0 and - JOINT_WEIGHT * (joint work of the trial) / JOINT_SCALE_J (the arm's sum |tau . qdot| dt).
  The entry's reward is 0 (its depth's work is measured at the waypoints it changes).
- **update**: the paper's Q(s, a) <- Q(s, a) + alpha_n [G - Q(s, a)], applied per trial from the last waypoint back
  to the first, with the target G the lambda-return of Peng's Q(lambda) (Peng & Williams 1996):
  G_k = r_k + gamma [(1 - lambda) max_a' Q(s_{k+1}, a') + lambda G_{k+1}], G after the last waypoint 0, and the
  entry's G_entry = gamma [(1 - lambda) max_a' Q(s_0, a') + lambda G_0]. lambda = 0
  is the paper's one-step target r + gamma max Q(s'); the default lambda = 1 uses the return the trial measured.
  Why: delta cannot be observed during the drag, so every s_{k+1} before the end is "not reached" whatever a_k
  was, and the one-step target would credit the fill only to the last waypoint's action and judge the others by
  their work alone (which favours the nose-up changes that empty the scoop). With the measured return each
  waypoint's Q is the mean return of the trials that took that change there. The learning rate of the n-th visit
  of (s, a) is alpha_n = max(alpha, 1 / n): the running mean of the returns until it settles at alpha. Why: one
  trial's outcome is noisy (the same profile weighed 57 and 98 g on two ball beds), and a constant 0.5 makes the
  table follow the last trial or two.
- **exploration**: epsilon-greedy at the entry and per waypoint, epsilon_t = max(epsilon_min, epsilon_0 * decay^t) for trial t;
  greedy ties go to the smallest |a| (the base profile first). Q starts at 0: far above the return of a trial that
  misses s* (about -c2) and near that of one that reaches it (c1 minus its effort), so a change that missed is
  dropped for an untried one, and the first trials sweep the changes (0, -0.1, +0.1, -0.2, +0.2 at every waypoint;
  depths 0, 2 mm deeper, 2 mm higher, 4, 6 mm deeper). The entry's exploration draws come after the waypoints',
  so a run with the one depth 0 (settings stored before the depth decision) chooses exactly as it did.
- trials run in batches of `batch` that choose with the same table (they run in parallel), updated in trial order;
  trial t draws its exploration from the generator seeded (seed, t). The table is therefore a function of the
  settings, the seed and the measured outcomes alone: `replay` rebuilds it from the stored trial records.

Plain numpy; the robot's own measurements only (F/T, joints), never the simulator's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..constants import SUCCESS_MIN_TRANSFER_KG
from ..skills.spec import SCOOP_DEPTH_LIMIT, SCOOP_OFFSET_LIMIT, SCOOP_WAYPOINTS

PITCH_ACTIONS = (-0.2, -0.1, 0.0, 0.1, 0.2)  # rad around the base profile at a waypoint (nose down positive)
DEPTH_ACTIONS = (-0.006, -0.004, -0.002, 0.0, 0.002)  # m: the drag's depth at the entry (negative deeper; the
# demonstrated drags run 4-6 mm above the floor, which bounds it: `SkillGains.SCOOP_DEPTH_FLOOR_CLEARANCE`)
NO_DEPTH_ACTIONS = (0.0,)  # the depth decision of settings stored before it existed: the demonstrated depth only
BOOTSTRAPS = ("rft", "none")
EFFORT_SCALE_J = 0.5  # J: the F/T work that costs one unit of reward (about one drag's work through the bed)
JOINT_SCALE_J = 100.0  # J: joint work of a trial that costs JOINT_WEIGHT units
SELFEVAL_FORMAT = "oneshot-lerobot self-evaluation v1"
TASK_MARGIN_GRAINS = 3.0  # s* is at least the task's minimum transfer plus this many grains (lost on the way)


@dataclass(frozen=True)
class QSettings:
    """The hyper-parameters, fixed before any trial (stored with the table)."""

    waypoints: int = SCOOP_WAYPOINTS
    actions: tuple[float, ...] = PITCH_ACTIONS
    depth_actions: tuple[float, ...] = DEPTH_ACTIONS
    alpha: float = 0.2  # learning rate once a pair has been visited 1 / alpha times (the running mean before)
    gamma: float = 0.95  # discount between waypoints
    trace_lambda: float = 1.0  # 0: the one-step target r + gamma max Q(s'); 1: the return the trial measured
    epsilon0: float = 0.3
    epsilon_decay: float = 0.9  # per trial
    epsilon_min: float = 0.02
    c1: float = 1.0  # terminal reward when s* is reached
    c2: float = 3.0  # terminal penalty when it is not (c2 > c1 > 0)
    effort_scale_j: float = EFFORT_SCALE_J
    joint_weight: float = 0.1
    joint_scale_j: float = JOINT_SCALE_J
    batch: int = 2  # trials choosing with the same table (run in parallel)
    task_min_kg: float = SUCCESS_MIN_TRANSFER_KG  # the task's own minimum transfer (it floors s*)
    task_margin_grains: float = TASK_MARGIN_GRAINS

    def __post_init__(self) -> None:
        if not self.c2 > self.c1 > 0:
            raise ValueError(f"rewards need c2 > c1 > 0, got c1={self.c1}, c2={self.c2}")
        if self.waypoints < 1 or self.batch < 1 or not self.actions or not self.depth_actions:
            raise ValueError("waypoints, batch and the action sets must be positive")
        if max(abs(d) for d in self.depth_actions) > SCOOP_DEPTH_LIMIT:
            raise ValueError(f"depth actions {self.depth_actions} m exceed +-{SCOOP_DEPTH_LIMIT} m")
        if not 0.0 <= self.trace_lambda <= 1.0:
            raise ValueError(f"trace_lambda={self.trace_lambda} must be within [0, 1]")
        object.__setattr__(self, "actions", tuple(float(a) for a in self.actions))
        object.__setattr__(self, "depth_actions", tuple(float(a) for a in self.depth_actions))

    def learning_rate(self, visits: int) -> float:
        """alpha_n of the n-th visit (n >= 1): max(alpha, 1 / n)."""
        return max(self.alpha, 1.0 / max(visits, 1))

    def epsilon(self, trial: int) -> float:
        return max(self.epsilon_min, self.epsilon0 * self.epsilon_decay ** trial)

    def to_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["actions"] = list(self.actions)
        d["depth_actions"] = list(self.depth_actions)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> QSettings:
        """Settings as stored; those stored before the depth decision existed had the demonstrated depth only."""
        known = {f.name for f in dataclasses.fields(cls)}
        values = {k: (tuple(v) if k in ("actions", "depth_actions") else v) for k, v in d.items() if k in known}
        values.setdefault("depth_actions", NO_DEPTH_ACTIONS)
        return cls(**values)


@dataclass(frozen=True)
class Goal:
    """delta' = 1 when the weighed payload is at least filled_at_kg (s* minus one grain); s_star_kg is the
    perceived demonstrated quantity floored by the task, perceived_kg what the robot saw the person carry."""

    perceived_kg: float
    s_star_kg: float
    filled_at_kg: float

    @classmethod
    def build(cls, perceived_kg: float, grain_kg: float, settings: QSettings) -> Goal:
        s_star = max(float(perceived_kg), settings.task_min_kg + settings.task_margin_grains * grain_kg)
        return cls(float(perceived_kg), s_star, s_star - grain_kg)

    def reached(self, mass_kg: float) -> bool:
        return mass_kg >= self.filled_at_kg

    def to_json(self) -> dict[str, float]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class TrialRecord:
    """What the learner needs from one trial, all measured by the robot: the action indices chosen at the
    waypoints and at the entry (`depth_action`, an index into the settings' depth actions; 0 in records stored
    before the depth decision, whose one depth was 0), the F/T work per waypoint (J), the payload weighed after
    the retract (kg) and the joint work (J)."""

    trial: int
    actions: tuple[int, ...]
    waypoint_work_j: tuple[float, ...]
    weighed_kg: float
    joint_work_j: float
    depth_action: int = 0

    def to_json(self) -> dict[str, Any]:
        return {"trial": self.trial, "actions": list(self.actions), "depth_action": self.depth_action,
                "waypoint_work_j": list(self.waypoint_work_j), "weighed_kg": self.weighed_kg,
                "joint_work_j": self.joint_work_j}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TrialRecord:
        return cls(int(d["trial"]), tuple(int(a) for a in d["actions"]),
                   tuple(float(w) for w in d["waypoint_work_j"]), float(d["weighed_kg"]), float(d["joint_work_j"]),
                   int(d.get("depth_action", 0)))


@dataclass(frozen=True)
class TrialChoice:
    """One trial's decisions: the depth action index at the entry and the pitch action index at each waypoint."""

    depth: int
    actions: tuple[int, ...]


class ScoopQLearner:
    """Q_depth[d] over the drag's depths at the entry and Q[k, a] over the scoop's K waypoints and the pitch
    changes around `base` (K offsets, rad)."""

    def __init__(self, settings: QSettings, base: Sequence[float], goal_kg: float, grain_kg: float,
                 seed: int = 0) -> None:
        base = np.asarray(base, dtype=float)
        if base.shape != (settings.waypoints,):
            raise ValueError(f"base profile of {base.shape} for {settings.waypoints} waypoints")
        self.settings = settings
        self.base = base
        self.goal_kg = float(goal_kg)
        self.grain_kg = float(grain_kg)
        self.seed = int(seed)
        self.goal = Goal.build(goal_kg, grain_kg, settings)
        self.q = np.zeros((settings.waypoints, len(settings.actions)))
        self.visits = np.zeros_like(self.q, dtype=int)
        self.q_depth = np.zeros(len(settings.depth_actions))
        self.visits_depth = np.zeros_like(self.q_depth, dtype=int)
        # greedy ties go to the smallest change: a stable sort of the actions by |a|
        self._preference = np.argsort(np.abs(np.asarray(settings.actions)), kind="stable")
        self._depth_preference = np.argsort(np.abs(np.asarray(settings.depth_actions)), kind="stable")

    # ------------------------------------------------------------------ acting
    def greedy(self) -> np.ndarray:
        """The greedy action index at each waypoint (ties: the smallest |a|)."""
        out = np.empty(self.settings.waypoints, dtype=int)
        for k in range(self.settings.waypoints):
            row = self.q[k, self._preference]
            out[k] = self._preference[int(np.argmax(row))]
        return out

    def greedy_depth(self) -> int:
        """The greedy depth action index at the entry (ties: the smallest |d|)."""
        return int(self._depth_preference[int(np.argmax(self.q_depth[self._depth_preference]))])

    def greedy_decisions(self) -> list[int]:
        """The greedy depth index, then the greedy pitch index at each waypoint (what convergence watches)."""
        return [self.greedy_depth(), *(int(a) for a in self.greedy())]

    def choose(self, trial: int) -> TrialChoice:
        """Trial `trial`'s decisions, epsilon-greedy at the entry and per waypoint, from its own generator (the
        waypoints' draws first, so a run with one depth draws exactly what it drew before the depth decision)."""
        rng = np.random.default_rng([self.seed, trial])
        actions = self.greedy()
        eps = self.settings.epsilon(trial)
        explore = rng.random(self.settings.waypoints) < eps
        random_actions = rng.integers(0, len(self.settings.actions), self.settings.waypoints)
        depth = self.greedy_depth()
        if len(self.settings.depth_actions) > 1 and rng.random() < eps:
            depth = int(rng.integers(0, len(self.settings.depth_actions)))
        return TrialChoice(depth, tuple(int(a) for a in np.where(explore, random_actions, actions)))

    def depth_offset(self, depth: int) -> float:
        """The scoop's `depth_offset` (m) for this depth action index."""
        return float(self.settings.depth_actions[int(depth)])

    def greedy_depth_offset(self) -> float:
        return self.depth_offset(self.greedy_depth())

    def offsets(self, actions: Sequence[int]) -> tuple[float, ...]:
        """The scoop's `orientation_offsets` for these action indices."""
        delta = np.asarray(self.settings.actions)[np.asarray(actions, dtype=int)]
        return tuple(float(v) for v in np.clip(self.base + delta, -SCOOP_OFFSET_LIMIT, SCOOP_OFFSET_LIMIT))

    def greedy_offsets(self) -> tuple[float, ...]:
        return self.offsets(self.greedy())

    # ------------------------------------------------------------------ learning
    def reached(self, record: TrialRecord) -> bool:
        """delta': the weighed payload is at least s* minus one grain."""
        return self.goal.reached(record.weighed_kg)

    def rewards(self, record: TrialRecord) -> np.ndarray:
        s = self.settings
        r = -np.asarray(record.waypoint_work_j, dtype=float) / s.effort_scale_j
        r[-1] += s.c1 if self.reached(record) else -s.c2
        r[-1] -= s.joint_weight * record.joint_work_j / s.joint_scale_j
        return r

    def update(self, record: TrialRecord) -> np.ndarray:
        """The Q update for one trial, last waypoint first. Returns the per-waypoint rewards."""
        s = self.settings
        if len(record.actions) != s.waypoints or len(record.waypoint_work_j) != s.waypoints:
            raise ValueError(f"trial {record.trial}: {len(record.actions)} actions and "
                             f"{len(record.waypoint_work_j)} works for {s.waypoints} waypoints")
        d = record.depth_action
        if not 0 <= d < len(s.depth_actions):  # checked before any entry of the tables changes
            raise ValueError(f"trial {record.trial}: depth action {d} of {len(s.depth_actions)}")
        bad = [a for a in record.actions if not 0 <= a < len(s.actions)]
        if bad:  # a negative index would wrap to the last action; one past the end would fail half-way through
            raise ValueError(f"trial {record.trial}: pitch action {bad[0]} of {len(s.actions)}")
        r = self.rewards(record)
        lam = s.trace_lambda
        ret = 0.0  # the lambda-return from the waypoint after k (0 after the last: the terminal state)
        for k in reversed(range(s.waypoints)):
            a = record.actions[k]
            if k == s.waypoints - 1:
                future = 0.0
            else:
                future = s.gamma * ((1.0 - lam) * float(self.q[k + 1].max()) + lam * ret)
            ret = r[k] + future
            self.visits[k, a] += 1
            self.q[k, a] += s.learning_rate(self.visits[k, a]) * (ret - self.q[k, a])
        ret = s.gamma * ((1.0 - lam) * float(self.q[0].max()) + lam * ret)  # the entry: reward 0, then waypoint 0
        self.visits_depth[d] += 1
        self.q_depth[d] += s.learning_rate(self.visits_depth[d]) * (ret - self.q_depth[d])
        return r

    def batches(self, trials: int) -> list[range]:
        b = self.settings.batch
        return [range(i, min(i + b, trials)) for i in range(0, trials, b)]


def replay(settings: QSettings, base: Sequence[float], goal_kg: float, grain_kg: float, seed: int,
           records: Sequence[TrialRecord]) -> ScoopQLearner:
    """The learner rebuilt from stored trial records alone (offline self-evaluation), checking that each trial's
    actions are the ones the learner would have chosen (so the records belong to this run's settings and seed)."""
    learner = ScoopQLearner(settings, base, goal_kg, grain_kg, seed)
    records = sorted(records, key=lambda r: r.trial)
    if [r.trial for r in records] != list(range(len(records))):
        raise ValueError("the trial records are not trials 0..n-1 of one run")
    for batch in learner.batches(len(records)):
        chosen = {t: learner.choose(t) for t in batch}
        for t in batch:
            if (chosen[t].actions, chosen[t].depth) != (records[t].actions, records[t].depth_action):
                raise ValueError(f"trial {t}'s stored actions are not the ones this run's settings and seed choose")
        for t in batch:
            learner.update(records[t])
    return learner


def convergence(greedy_history: Sequence[Sequence[int]], efforts: Sequence[float], *, window: int = 5,
                tolerance: float = 0.05) -> tuple[int, int]:
    """The two halves of the convergence criterion, as 1-based trial counts: the first trial after which the greedy
    actions never change again, and the first after which the effort's running median (over `window` trials)
    stays within `tolerance` of its final value. (0, 0) for no trials."""
    n = len(greedy_history)
    if n == 0:
        return 0, 0
    stable_from = n - 1
    while stable_from > 0 and tuple(greedy_history[stable_from - 1]) == tuple(greedy_history[-1]):
        stable_from -= 1
    efforts = np.asarray(efforts, dtype=float)
    running = np.array([np.median(efforts[max(0, i - window + 1): i + 1]) for i in range(len(efforts))])
    final = running[-1] if len(running) else 0.0
    within = np.abs(running - final) <= tolerance * max(abs(final), 1e-12)
    effort_from = len(within) - 1
    while effort_from > 0 and within[effort_from - 1]:
        effort_from -= 1
    return stable_from + 1, effort_from + 1

