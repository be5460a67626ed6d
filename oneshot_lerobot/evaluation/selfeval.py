"""`oneshot self-eval`: the scoop's orientation and depth tuned by Q-learning on twin trials, bootstrapped by RFT.

A self-evaluation of policy P into P2 (paper section IV-A):
1. s*: what the robot saw the person carry (P's `demo_goal.json`, `perception.quantity`), and the bed's surface;
2. the base profile: the least-resistance path of the calibrated RFT model (`rft.path`) over the scoop's
   demonstrated relative trajectory and the measured surface (`--bootstrap rft`), or the demonstration's (`none`);
3. trials on the twin through the one runner (`trials.TrialJob`: approach -> scoop -> retract, the tool then held
   still and weighed), containers and ball counts drawn per trial as in eval, in batches that run in parallel;
   the Q-learner (`learning.qlearning`) chooses each trial's depth and pitch changes and learns from what the robot
   measured;
4. P2: P's files with the scoop's `orientation_offsets` (and `depth_offset`, where not 0) set to the greedy
   profile, the Q-table artefacts `qtables/scoop_<class>.{npz,json}` (pitch) and `qtables/scoop_<class>_depth.*`
   (the entry's depth; class: the scoop's reference object class in the object database),
   `selfeval/rollouts` (a LeRobot v3.0 dataset, one episode per trial, the learner's records in
   `meta/selfeval.json`), the plots, and `self_eval_report.json`.

`rebuild_offline(rollouts, out)` gets the same table from the stored trial records alone (no simulator).
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from .._util import json_default
from ..constants import (
    ACTION,
    ACTION_NAMES,
    CONTROL_RATE,
    DONE,
    OBS_STATE,
    REWARD,
    SELFEVAL_META_FILE,
    SKILL_INDEX,
    STATE_NAMES,
    SUCCESS,
)
from ..errors import OneShotError
from ..learning.qlearning import (
    BOOTSTRAPS,
    SELFEVAL_FORMAT,
    QSettings,
    ScoopQLearner,
    TrialRecord,
    convergence,
    replay,
)
from ..outputs import atomic_output, refuse_existing
from ..parallel import JobSession, RunnerConfig
from ..policies.oneshot import policy_folder as pf
from .replay import REPLAY_META_KEY, replay_meta
from .suite import EvalSuite, load_suite

DEFAULT_TRIALS = 24
WEIGH_S = 0.6  # s the tool is held still after the retract to be weighed
ROLLOUTS_DIR = f"{pf.SELFEVAL_DIR}/rollouts"
TRIAL_SEED_BASE = 500_000  # trial seeds stay clear of the eval suites' episode seeds (1000 + i)
TRIAL_SEEDS_PER_RUN_SEED = 10_000
SCOOP = "scoop"
DEPTH_TABLE_SUFFIX = "_depth"  # qtables/scoop_<class>_depth.*: the entry's depth decision, beside the pitch table
PLOTS = {"learning": "learning.png", "pitch": "pitch_profiles.png"}


def unreached_warning(per_trial: list[dict[str, Any]]) -> str | None:
    """The warning a run gets when no trial reached s*: every return was then a miss, the binary goal state gave
    the learner no direction towards filling, and the effort term favoured the emptiest profile (demo seed 0 with
    surface following: 24 misses, a greedy profile that carried 10 g). None when some trial reached it."""
    if not per_trial or any(t.get("reached") for t in per_trial):
        return None
    most = max(float(t.get("weighed_kg", 0.0)) for t in per_trial)
    return (f"warning: no trial of {len(per_trial)} reached s* (the most weighed {1000 * most:.0f} g), so the greedy "
            "profile only minimises effort and may carry nothing; run more --trials, or check the demonstrated "
            "quantity in demo_goal.json against what this scoop carries")


def convergence_line(report: dict[str, Any]) -> str:
    """Where the run converged (greedy decisions unchanged and the effort's running median within 5% of its final
    value), or that it did not: the last trial always meets the effort half, so convergence at the last trial is
    none. Reports written before both halves were stored give the combined count only."""
    trials, converged = report["trials"], report["converged_trial"]
    if "greedy_settled_trial" not in report:
        return f"converged after {converged} trials"
    halves = (f"greedy decisions unchanged from trial {report['greedy_settled_trial']}, effort's running median "
              f"within 5% of its final value from trial {report['effort_settled_trial']}")
    if converged >= trials:
        return f"not converged within {trials} trials ({halves}): more --trials would tell"
    return f"converged after {converged} of {trials} trials ({halves})"


class SelfEvalError(OneShotError, ValueError):
    """Bad input to self-evaluation (no scoop skill, no trials, not a self-evaluation dataset): one line."""


@dataclass
class SelfEvalResult:
    out: Path
    report: dict[str, Any]

    def lines(self) -> list[str]:
        r = self.report
        s = r["summary"]
        return [
            f"self-evaluation: {r['trials']} trials ({r['trial_kind']}), bootstrap {r['bootstrap']}, "
            f"s* = {1000 * r['goal']['s_star_kg']:.1f} g (perceived {1000 * r['goal_kg']:.1f} g; reached when "
            f"weighed at least {1000 * r['goal']['filled_at_kg']:.1f} g)",
            f"base profile (rad): {np.round(r['base_offsets'], 3).tolist()}; greedy: "
            f"{np.round(r['greedy_offsets'], 3).tolist()}, depth {1000 * r['greedy_depth_offset_m']:+.0f} mm",
            f"first {s['window']} trials: s* reached {s['first_reached']}, scoop F/T work median "
            f"{s['first_ft_work_j']:.3f} J, weighed {s['first_weighed_g']:.1f} g",
            f"last {s['window']} trials:  s* reached {s['last_reached']}, scoop F/T work median "
            f"{s['last_ft_work_j']:.3f} J, weighed {s['last_weighed_g']:.1f} g",
            *([warning] if (warning := unreached_warning(r.get("per_trial", []))) else []),
            f"{convergence_line(r)}; wall {r['wall_s']:.0f} s",
            f"policy folder: {self.out} (Q-table {self.out / pf.QTABLES_DIR / (r['qtable'] + '.json')})",
            f"trial dataset: {self.out / ROLLOUTS_DIR}",
            f"plots: {self.out / pf.SELFEVAL_DIR / PLOTS['learning']}, {self.out / pf.SELFEVAL_DIR / PLOTS['pitch']}",
        ]


# ---------------------------------------------------------------------------------------------- inputs
def scoop_index(sequence) -> int:
    for i, spec in enumerate(sequence.skills):
        if spec.skill == SCOOP:
            return i
    raise SelfEvalError(f"the policy's skill sequence ({' -> '.join(sequence.names)}) has no scoop skill: "
                        "self-evaluation tunes the scoop's orientation")


def demo_goal_kg(folder: Path) -> tuple[float, dict]:
    goal = pf.read_demo_goal(folder)
    carried = (goal or {}).get("carried")
    if not carried:
        raise SelfEvalError(f"{folder}: no demonstrated quantity in {pf.DEMO_GOAL_FILE} (s* of self-evaluation): "
                            f"re-run `oneshot learn` with this version")
    return float(carried["mass_kg"]), goal


def qtable_name(folder: Path, spec) -> str:
    """scoop_<class>: one table per object class of the scoop's reference object (the medium's container)."""
    from ..perception.objects import load_objects

    db = load_objects(folder / pf.OBJECTS_FILE)
    cls = db[spec.reference_object].object_class if spec.reference_object in db else "object"
    return f"{SCOOP}_{cls}"


def rft_calibration(folder: Path):
    """The policy folder's own RFT calibration (`rft_calibration.json`, fitted on this cell's bed) when it has one,
    else the shipped default (fitted on the twin), and where it came from."""
    from ..rft.calibration import RFTCalibration, default_calibration

    own = folder / pf.RFT_CALIBRATION_FILE
    if own.is_file():
        return RFTCalibration.load(own), str(own)
    return default_calibration(), "shipped default (fitted on the twin)"


def rft_base(spec, goal: dict, calibration, source: str, waypoints: int) -> tuple[tuple[float, ...], dict]:
    """The least-resistance path's offsets at `waypoints` points (the learner's K) over the scoop's relative
    trajectory and the measured bed surface, under `calibration` (from `source`, recorded in the result)."""
    from ..rft.path import least_resistance_path, path_from_relative_trajectory

    surface = goal.get("bed_surface_m")
    if surface is None:
        raise SelfEvalError("the bed's surface height was not measured in the demonstration (demo_goal.json): "
                            "use --bootstrap none")
    model = calibration.model()
    positions, quats = path_from_relative_trajectory(np.asarray(spec.relative_trajectory, float))
    result = least_resistance_path(model, positions, quats, float(surface) + calibration.surface_offset(),
                                   waypoints=waypoints)
    return result.offsets, {**result.to_json(), "calibration": source}


# ---------------------------------------------------------------------------------------------- running
def trial_seed(seed: int, trial: int) -> int:
    return TRIAL_SEED_BASE + seed * TRIAL_SEEDS_PER_RUN_SEED + trial


def scoop_tunables(offsets, depth_offset_m: float = 0.0) -> dict[str, Any]:
    """The scoop's tunables for a profile: its `orientation_offsets` and its `depth_offset`, both always set, so a
    policy that already carries a tuned profile (self-evaluating a self-evaluated policy) runs and keeps exactly
    this one: `with_tunable` merges, and a left-out depth would keep the old one under a depth action of 0."""
    return {"orientation_offsets": [float(v) for v in offsets], "depth_offset": float(depth_offset_m)}


def scoop_trial_job(folder: Path, twin, suite: EvalSuite, seed: int, offsets, depth_offset_m: float = 0.0, *,
                    trace: bool = False):
    """One self-evaluation trial: approach -> scoop (with these `orientation_offsets` and `depth_offset`) ->
    retract on the episode `seed` draws from `suite`, then the tool held still WEIGH_S and weighed. Anything that
    compares profiles the way self-evaluation judges them (the effort benchmark) builds its trials here."""
    from .trials import TrialJob

    return TrialJob(str(folder), twin, seed=seed, n_balls=suite.ball_count_for(seed),
                    container_shift_m=suite.container_shift_m, stop_skill="retract",
                    tunables={SCOOP: scoop_tunables(offsets, depth_offset_m)}, weigh_s=WEIGH_S, trace=trace,
                    max_steps=suite.max_episode_steps)


def tuned_scoop(spec, offsets, depth_offset_m: float):
    """The scoop spec with the learned profile (the tunables `scoop_tunables` gives the trials)."""
    for name, value in scoop_tunables(offsets, depth_offset_m).items():
        spec = spec.with_tunable(name, value)
    return spec


def tuned_sequence(sequence, offsets, depth_offset_m: float):
    """The sequence with every scoop skill at the learned profile: the trials set the tunables by skill name (the
    runtime's `retune`), so a sequence with two scoops ran both with it, and the policy must do what was tried."""
    for i, spec in enumerate(sequence.skills):
        if spec.skill == SCOOP:
            sequence = sequence.replace_skill(i, tuned_scoop(spec, offsets, depth_offset_m))
    return sequence


def convergence_fields(greedy_history, efforts) -> dict[str, int]:
    """The convergence criterion's two halves (`qlearning.convergence`) and the trial after which both hold, as
    reports store them. A run's last trial always meets the effort half (its running median is the final value), so
    a `converged_trial` equal to the trials run means the run did not show convergence (`convergence_line`):
    `converged` says so for a script reading the report."""
    greedy_from, effort_from = convergence(greedy_history, efforts)
    both = max(greedy_from, effort_from)
    return {"converged_trial": both, "converged": both < len(efforts), "greedy_settled_trial": greedy_from,
            "effort_settled_trial": effort_from}


def learned_fields(learner: ScoopQLearner) -> dict[str, Any]:
    """The greedy profile and the tables, as the online and the offline reports both give them."""
    return {"greedy_offsets": list(learner.greedy_offsets()), "q_table": learner.q.tolist(),
            "greedy_depth_offset_m": learner.greedy_depth_offset(), "q_depth": learner.q_depth.tolist()}


def _scoop_entry(result, index: int) -> dict:
    entry = result.skills[index]
    if entry.get("skill") != SCOOP or "ft_work_per_waypoint_j" not in entry:
        raise SelfEvalError(f"trial seed {result.seed}: the scoop did not run (its outcome: "
                            f"{entry.get('outcome')!r}): cannot learn from it")
    return entry


def self_evaluate(policy: str | Path, out: str | Path, *, trials: int = DEFAULT_TRIALS, bootstrap: str = "rft",
                  seed: int = 0, suite: EvalSuite | None = None, runner: RunnerConfig | None = None,
                  settings: QSettings | None = None, overwrite: bool = False, progress: bool = True
                  ) -> SelfEvalResult:
    """Self-evaluate the policy folder `policy` into a new policy folder `out` (see the module docstring)."""
    from .evaluator import nominal_twin
    from .runner import _worker_init
    from .trials import describe_trial, run_trial

    t0 = time.perf_counter()
    if trials < 1:
        raise SelfEvalError(f"--trials {trials}: self-evaluation needs at least 1 trial")
    if bootstrap not in BOOTSTRAPS:
        raise SelfEvalError(f"--bootstrap {bootstrap!r}: choose one of {', '.join(BOOTSTRAPS)}")
    folder = pf.resolve_policy_folder(policy)
    out = Path(out)
    if folder.resolve().is_relative_to(out.resolve()):
        raise SelfEvalError(f"--out {out} is the policy folder or holds it: write the tuned policy to a new folder")
    refuse_existing(out, overwrite=overwrite, what="policy folder")
    sequence = pf.read_skill_sequence(folder)
    index = scoop_index(sequence)
    spec = sequence.skills[index]
    goal_kg, goal = demo_goal_kg(folder)
    pf.load_qtables(folder, sequence)  # a folder whose tables do not fit its skills is refused before any trial
    settings = settings or QSettings()
    from ..perception.quantity import DEFAULT_MEDIUM

    calibration, calibration_source = rft_calibration(folder)
    base, rft = (rft_base(spec, goal, calibration, calibration_source, settings.waypoints) if bootstrap == "rft"
                 else ((0.0,) * settings.waypoints, None))
    learner = ScoopQLearner(settings, base, goal_kg, DEFAULT_MEDIUM.grain_mass_kg, seed)
    suite = suite or load_suite()
    twin = nominal_twin(folder)
    runner = runner or RunnerConfig()

    records: list[TrialRecord] = []
    per_trial: list[dict[str, Any]] = []
    traces: list[list[dict]] = []
    greedy_history: list[list[int]] = []
    from tqdm import tqdm

    bar = tqdm(total=trials, desc="self-eval", unit="trial", disable=not progress, dynamic_ncols=True)
    try:
        with JobSession(run_trial, runner, describe=describe_trial, init=_worker_init,
                        max_jobs=settings.batch) as session:
            for batch in learner.batches(trials):
                chosen = {t: learner.choose(t) for t in batch}
                jobs = []
                for t in batch:
                    s = trial_seed(seed, t)
                    jobs.append(scoop_trial_job(folder, twin, suite, s, learner.offsets(chosen[t].actions),
                                                learner.depth_offset(chosen[t].depth), trace=True))
                for t, result in zip(batch, session.run(jobs)):
                    entry = _scoop_entry(result, index)
                    record = TrialRecord(t, chosen[t].actions,
                                         tuple(float(w) for w in entry["ft_work_per_waypoint_j"]),
                                         float(result.weighed_kg if result.weighed_kg is not None else 0.0),
                                         float(result.joint_work_j), chosen[t].depth)
                    rewards = learner.update(record)
                    records.append(record)
                    greedy_history.append(learner.greedy_decisions())
                    reached = learner.reached(record)
                    per_trial.append({
                        **record.to_json(), "seed": result.seed, "n_balls": result.n_balls,
                        "offsets_rad": list(learner.offsets(record.actions)),
                        "depth_offset_m": learner.depth_offset(record.depth_action), "epsilon": settings.epsilon(t),
                        "reward": float(rewards.sum()), "rewards": [float(r) for r in rewards],
                        "ft_work_j": float(entry["ft_work_j"]), "reached": bool(reached),
                        "scoop_outcome": entry.get("outcome"), "steps": result.steps,
                        "first_step": result.first_step,
                        "truth_scooped_kg": float(result.masses.get("scoop", 0.0)),
                        "greedy_after": greedy_history[-1], "wall_s": round(result.wall_s, 2)})
                    traces.append(result.trace or [])
                    bar.set_postfix_str(f"trial {t} reward {rewards.sum():+.2f} effort {entry['ft_work_j']:.3f} J "
                                        f"eps {settings.epsilon(t):.2f} depth "
                                        f"{1000 * learner.depth_offset(record.depth_action):+.0f} mm "
                                        f"scooped {1000 * record.weighed_kg:.0f} g")
                    bar.update(1)
    finally:
        bar.close()

    greedy = learner.greedy_offsets()
    efforts = [p["ft_work_j"] for p in per_trial]
    report = _report(folder, out, trials, bootstrap, seed, settings, learner, base, rft, goal, goal_kg,
                     per_trial, efforts, greedy_history, suite, runner)
    tuned = tuned_sequence(sequence, greedy, learner.greedy_depth_offset())
    name = qtable_name(folder, spec)
    with atomic_output(out, overwrite=overwrite, what="policy folder") as staging:
        staging.mkdir()
        pf.copy_policy_files(folder, staging)
        shutil.rmtree(staging / pf.SELFEVAL_DIR, ignore_errors=True)
        pf.write_skill_sequence(staging, tuned)
        for artefact in _artefacts(learner, index, name, settings, bootstrap, base, goal_kg, seed, trials,
                                   (out / ROLLOUTS_DIR).resolve()):  # where the trial dataset will be once renamed
            artefact.save(staging, overwrite=True)
        meta = {"format": SELFEVAL_FORMAT, "tool": f"oneshot-lerobot {__version__}", "policy": str(folder),
                "skill_index": index, "qtable": name, "settings": settings.to_json(), "bootstrap": bootstrap,
                "base_offsets": list(base), "goal_kg": goal_kg, "grain_kg": learner.grain_kg, "seed": seed,
                "trials": per_trial,
                REPLAY_META_KEY: replay_meta(twin, container_shift_m=suite.container_shift_m,
                                             max_steps=suite.max_episode_steps)}
        write_rollouts(staging / ROLLOUTS_DIR, traces, per_trial, meta, sequence.names)
        report["qtable"] = name
        report["wall_s"] = round(time.perf_counter() - t0, 1)
        plot_learning(staging / pf.SELFEVAL_DIR / PLOTS["learning"], per_trial, learner.goal)
        _plot_pitch(staging / pf.SELFEVAL_DIR / PLOTS["pitch"], spec, goal, base if bootstrap == "rft" else None,
                    greedy, calibration, learner.greedy_depth_offset())
        (staging / pf.SELFEVAL_REPORT_FILE).write_text(json.dumps(report, indent=1, default=json_default))
        from ..learn import _write_lerobot_files

        _write_lerobot_files(staging)
    return SelfEvalResult(out, report)


def depth_table_name(name: str) -> str:
    """The entry's depth table beside the waypoints' pitch table `name` (scoop_<class>_depth)."""
    return f"{name}{DEPTH_TABLE_SUFFIX}"


def _artefacts(learner: ScoopQLearner, index: int, name: str, settings: QSettings, bootstrap: str, base,
               goal_kg: float, seed: int, trials: int, rollouts: Path) -> list:
    """The two Q-table artefacts of one run: the waypoints' pitch table `name` (K x |A|, `orientation_offsets`)
    and the entry's depth table `name`_depth (1 x |D|, `depth_offset`), learned together from the same trials."""
    from ..skills.spec import SCOOP_DEPTH_LIMIT, SCOOP_OFFSET_LIMIT

    k = settings.waypoints
    hyper = {**settings.to_json(), "bootstrap": bootstrap, "base_offsets_rad": [float(b) for b in base],
             "goal_kg": goal_kg, "grain_kg": learner.grain_kg, "goal": learner.goal.to_json(),
             "offsets": "clip(base_offsets_rad[k] + pitch_change[argmax_a Q[k, a]], +-0.35 rad)",
             "depth_offset": "depth_change[argmax_d Q_depth[d]] m (negative deeper)",
             "tables": {"pitch": name, "depth": depth_table_name(name)}}
    source = pf.RolloutSource(None, str(rollouts), tuple(range(trials)))
    pitch = pf.QTableArtefact(
        skill=SCOOP, skill_index=index, parameter="orientation_offsets",
        states=(pf.QTableVariable("waypoint", "index", 0, k - 1, values=tuple(range(k))),),
        actions=(pf.QTableVariable("pitch_change", "rad", -SCOOP_OFFSET_LIMIT, SCOOP_OFFSET_LIMIT,
                                   values=settings.actions),),
        table=learner.q, hyper_parameters=hyper, seed=seed, episodes=trials, rollout_dataset=source, name=name)
    depth = pf.QTableArtefact(
        skill=SCOOP, skill_index=index, parameter="depth_offset",
        states=(pf.QTableVariable("entry", "index", 0, 0, values=(0,)),),
        actions=(pf.QTableVariable("depth_change", "m", -SCOOP_DEPTH_LIMIT, SCOOP_DEPTH_LIMIT,
                                   values=settings.depth_actions),),
        table=learner.q_depth[None, :], hyper_parameters=hyper, seed=seed, episodes=trials, rollout_dataset=source,
        name=depth_table_name(name))
    return [pitch, depth]


def _report(folder, out, trials, bootstrap, seed, settings, learner, base, rft, goal, goal_kg, per_trial,
            efforts, greedy_history, suite, runner) -> dict[str, Any]:
    window = min(5, len(per_trial))
    first, last = per_trial[:window], per_trial[-window:]

    def med(rows, key, scale=1.0):
        return float(np.median([r[key] for r in rows])) * scale

    return {
        "format": SELFEVAL_FORMAT, "tool": f"oneshot-lerobot {__version__}", "policy": str(folder), "out": str(out),
        "trials": trials, "trial_kind": "full trials of approach -> scoop -> retract, then weighed (not branched)",
        "bootstrap": bootstrap, "seed": seed, "settings": settings.to_json(), "goal_kg": goal_kg,
        "goal": learner.goal.to_json(), "demo_goal": goal, "rft_path": rft,
        "base_offsets": list(base), **learned_fields(learner),
        **convergence_fields(greedy_history, efforts),
        "suite": suite.to_dict(), "runner": runner.describe(),
        "summary": {"window": window, "first_reached": f"{sum(r['reached'] for r in first)}/{window}",
                    "last_reached": f"{sum(r['reached'] for r in last)}/{window}",
                    "first_ft_work_j": med(first, "ft_work_j"), "last_ft_work_j": med(last, "ft_work_j"),
                    "first_weighed_g": med(first, "weighed_kg", 1000), "last_weighed_g": med(last, "weighed_kg", 1000)},
        "per_trial": per_trial,
    }


# ---------------------------------------------------------------------------------------------- the trial dataset
def rollout_features() -> dict[str, dict]:
    """A self-evaluation trial as a LeRobot episode: the robot's state, the action sent, the trial's reward at
    its last frame (the sum of the per-waypoint rewards), done, s* reached, and the active skill."""
    return {
        OBS_STATE: {"dtype": "float32", "shape": (len(STATE_NAMES),), "names": list(STATE_NAMES)},
        ACTION: {"dtype": "float32", "shape": (len(ACTION_NAMES),), "names": list(ACTION_NAMES)},
        REWARD: {"dtype": "float32", "shape": (1,), "names": ["reward"]},
        DONE: {"dtype": "bool", "shape": (1,), "names": ["done"]},
        SUCCESS: {"dtype": "bool", "shape": (1,), "names": ["s_star_reached"]},
        SKILL_INDEX: {"dtype": "int64", "shape": (1,), "names": ["skill"]},
    }


def write_rollouts(root: Path, traces: list[list[dict]], per_trial: list[dict], meta: dict, skills: list[str], *,
                   meta_file: str = SELFEVAL_META_FILE, repo_id: str = "local/oneshot_selfeval",
                   task: str = "self-evaluation of the scoop: fill to s* with the least effort",
                   description: str = "Self-evaluation trials of a one-shot policy on the MuJoCo twin (`oneshot "
                                      "self-eval`)", tags: tuple[str, ...] = ("self-evaluation", "mujoco-twin"),
                   provenance: list[str] | None = None) -> Path:
    """One LeRobot episode per trial (LeRobot's own writer), the learner's records in `meta_file`. Per trial row:
    `reward` (at its last frame) and `reached` (success at its last frame)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from ..dataset_io.writing import write_dataset_card
    from .evaluator import RUNTIME_PHASES
    from .rollout_dataset import NO_SKILL, skill_vocabulary
    from .trials import WEIGH_SKILL

    vocab = skill_vocabulary([*skills, *RUNTIME_PHASES, WEIGH_SKILL])
    ds = LeRobotDataset.create(repo_id, int(CONTROL_RATE), rollout_features(), root=root, robot_type="baxter_twin",
                               use_videos=False)
    for trace, row in zip(traces, per_trial):
        if not trace:
            raise SelfEvalError(f"trial {row['trial']} kept no steps: nothing to write")
        for i, step in enumerate(trace):
            last = i == len(trace) - 1
            ds.add_frame({OBS_STATE: np.asarray(step["state"], np.float32),
                          ACTION: np.asarray(step["action"], np.float32),
                          REWARD: np.array([row["reward"] if last else 0.0], np.float32),
                          DONE: np.array([last]), SUCCESS: np.array([bool(row["reached"]) and last]),
                          SKILL_INDEX: np.array([vocab.index(step["skill"]) if step["skill"] in vocab else NO_SKILL],
                                                np.int64),
                          "task": task})
        ds.save_episode()
    ds.finalize()
    (root / meta_file).write_text(json.dumps({**meta, "skill_vocabulary": vocab}, indent=1, default=json_default))
    if provenance is None:
        provenance = [f"policy: `{meta['policy']}`, bootstrap {meta['bootstrap']}", f"learner records in `{meta_file}`"]
    write_dataset_card(root, repo_id=repo_id, provenance=provenance,
                       description=f"{description}: {len(per_trial)} episode(s), one per trial.", tags=tags)
    return root


# ---------------------------------------------------------------------------------------------- offline
def read_selfeval_meta(rollouts: str | Path) -> dict:
    """meta/selfeval.json of a self-evaluation trial dataset, checked (one line where it is not one)."""
    from ..dataset_io.reading import DatasetError, open_metadata

    rollouts = Path(rollouts)
    try:
        meta = open_metadata(rollouts)
    except DatasetError as exc:
        raise SelfEvalError(f"--rollouts {rollouts}: {exc}") from None
    path = rollouts / SELFEVAL_META_FILE
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        raise SelfEvalError(f"--rollouts {rollouts}: a LeRobot dataset but not a self-evaluation one (no readable "
                            f"{SELFEVAL_META_FILE}): pass the selfeval/rollouts folder `oneshot self-eval` wrote"
                            ) from None
    if not isinstance(data, dict) or data.get("format") != SELFEVAL_FORMAT:
        raise SelfEvalError(f"{path}: format {data.get('format') if isinstance(data, dict) else None!r} is not "
                            f"{SELFEVAL_FORMAT!r}")
    if int(meta.total_episodes) != len(data.get("trials", [])):
        raise SelfEvalError(f"{rollouts}: {meta.total_episodes} episodes but {len(data.get('trials', []))} trial "
                            "records: the dataset was changed after self-evaluation wrote it")
    return data


def rebuild_offline(rollouts: str | Path, out: str | Path, *, policy: str | Path | None = None,
                    overwrite: bool = False) -> SelfEvalResult:
    """The Q-table and the tuned policy rebuilt from a trial dataset's records alone, with no simulator. The
    policy is the one the trials ran (recorded in the dataset) unless `policy` is given."""
    t0 = time.perf_counter()
    out = Path(out)
    if Path(rollouts).resolve().is_relative_to(out.resolve()):
        raise SelfEvalError(f"--out {out} holds the trial dataset --rollouts {rollouts}: write the rebuilt policy "
                            "to a new folder")
    refuse_existing(out, overwrite=overwrite, what="policy folder")
    meta = read_selfeval_meta(rollouts)
    try:
        settings = QSettings.from_json(meta["settings"])
        records = [TrialRecord.from_json(t) for t in meta["trials"]]
        learner = replay(settings, meta["base_offsets"], meta["goal_kg"], meta["grain_kg"], meta["seed"], records)
    except KeyError as exc:
        raise SelfEvalError(f"--rollouts {rollouts}: meta/selfeval.json lacks {exc}: the dataset was changed after "
                            "self-evaluation wrote it") from None
    except (TypeError, ValueError) as exc:
        raise SelfEvalError(f"--rollouts {rollouts}: meta/selfeval.json: {exc}") from None
    folder = pf.resolve_policy_folder(policy or meta["policy"])
    if folder.resolve().is_relative_to(out.resolve()):
        raise SelfEvalError(f"--out {out} is the policy folder the trials ran or holds it: write the rebuilt policy "
                            "to a new folder")
    sequence = pf.read_skill_sequence(folder)
    index = int(meta["skill_index"])
    if not 0 <= index < len(sequence) or sequence.skills[index].skill != SCOOP:
        raise SelfEvalError(f"{folder}: skill {index} is not a scoop: the trials were run with another policy")
    greedy = learner.greedy_offsets()
    name = meta["qtable"]
    with atomic_output(out, overwrite=overwrite, what="policy folder") as staging:
        staging.mkdir()
        pf.copy_policy_files(folder, staging)
        shutil.rmtree(staging / pf.SELFEVAL_DIR, ignore_errors=True)
        pf.write_skill_sequence(staging, tuned_sequence(sequence, greedy, learner.greedy_depth_offset()))
        for artefact in _artefacts(learner, index, name, settings, meta["bootstrap"], meta["base_offsets"],
                                   meta["goal_kg"], int(meta["seed"]), len(records), Path(rollouts).resolve()):
            artefact.save(staging, overwrite=True)
        report = {"format": SELFEVAL_FORMAT, "offline": True, "rollouts": str(Path(rollouts).resolve()),
                  "trials": len(records), **learned_fields(learner), "qtable": name, "wall_s": round(time.perf_counter() - t0, 2)}
        (staging / pf.SELFEVAL_REPORT_FILE).write_text(json.dumps(report, indent=1, default=json_default))
        from ..learn import _write_lerobot_files

        _write_lerobot_files(staging)
    return SelfEvalResult(out, report)


# ---------------------------------------------------------------------------------------------- plots
def plot_learning(path: Path, per_trial: list[dict], goal) -> Path:
    """Reward, scoop F/T work, weighed payload and epsilon per trial."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(len(per_trial))
    fig, axes = plt.subplots(4, 1, figsize=(6.4, 7.2), dpi=110, sharex=True)
    axes[0].plot(t, [p["reward"] for p in per_trial], "o-", ms=3)
    axes[0].set_ylabel("reward")
    axes[1].plot(t, [p["ft_work_j"] for p in per_trial], "o-", ms=3, color="C1")
    axes[1].set_ylabel("scoop F/T work (J)")
    axes[2].plot(t, [1000 * p["weighed_kg"] for p in per_trial], "o-", ms=3, color="C2", label="weighed (F/T)")
    axes[2].axhline(1000 * goal.filled_at_kg, color="k", ls="--", lw=1, label="s* - 1 grain (reached above)")
    axes[2].set_ylabel("scooped (g)")
    axes[2].legend(fontsize=7)
    axes[3].plot(t, [p["epsilon"] for p in per_trial], color="C3")
    axes[3].set_ylabel("epsilon")
    axes[3].set_xlabel("trial")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle("Self-evaluation of the scoop")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def _plot_pitch(path: Path, spec, goal: dict, rft_offsets, learned, calibration, depth_offset_m: float = 0.0) -> Path:
    from ..rft.path import path_from_relative_trajectory, plot_pitch_profiles

    positions, quats = path_from_relative_trajectory(np.asarray(spec.relative_trajectory, float))
    profiles = {}
    if rft_offsets is not None:
        profiles["RFT least-resistance path"] = list(rft_offsets)
    depth = f", {1000 * depth_offset_m:+.0f} mm depth" if depth_offset_m else ""
    profiles[f"learned (greedy{depth})"] = list(learned)
    surface = goal.get("bed_surface_m")
    return plot_pitch_profiles(positions, quats, path, profiles=profiles, model=calibration.model(),
                               surface=None if surface is None else float(surface) + calibration.surface_offset())
