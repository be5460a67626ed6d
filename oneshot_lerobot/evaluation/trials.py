"""Trials: a policy's skill sequence run on the twin, or a stretch of it, at the cost of its physics.

What self-evaluation and coaching run by the hundred (DESIGN.md section 9). A trial differs from an eval episode
in what it does not pay for:
- the camera renders only on the steps the policy looks at (the skill runtime's `needs_image`: perceive, visual
  servoing), the env's "on_request" render policy; a filmed trial (`record=True`) also renders one RGB frame per
  step for its video, and the policy still sees only the frames it asked for, so filming never changes a number;
- the twin's model is compiled once per worker and the settled bed of each (placement, bed seed) is restored from
  the worker's cache (`twin.env`), not dropped and settled again;
- the policy is its `SkillRuntime`, driven directly (no LeRobot pipelines around it);
- it may run only part of the sequence: it ends at the end of `stop_skill` (the step whose action that skill's
  last one was), and it may start from a saved state (`branch`) captured by an earlier trial at the start of a
  skill (`capture_at`): the whole twin (`twin.state.TwinState`) and the runtime's state (`SkillRuntime.get_state`).
  A branched trial reproduces, step for step and bit for bit, what the trial it was captured from did after the
  capture; with other tunables for the captured skill (or later ones) it runs those instead.

Self-evaluation of the scoop: `TrialJob(..., stop_skill="retract")`. Coaching the unscoop: one trial with
`capture_at="unscoop"` (it runs the transport once), then trials with `branch=result.captured,
start_skill="unscoop", tunables={"unscoop": {"pour_pitch_offset": x}}`.

Jobs are frozen dataclasses and results are a function of the job alone; `run_trials` runs them through the one
runner (`parallel.run_jobs`: processes or Ray). Saved states are bytes, so they travel to Ray workers too.
Say in every figure whether trials were branched or full (`TrialResult.branched`).
"""

from __future__ import annotations

import pickle
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..constants import CAMERA, CONTROL_RATE, EPISODE_STEPS
from ..errors import OneShotError
from ..parallel import RunnerConfig, run_jobs

DEFAULT_TRIAL_STEPS = EPISODE_STEPS  # the default suite's limit
TRIAL_STATE_FORMAT = "oneshot-lerobot trial state v1"


class TrialError(OneShotError, ValueError):
    """A trial that cannot run as asked (a branch of another seed, an unknown skill): one line."""


@dataclass(frozen=True)
class TrialJob:
    """One trial. `twin_cfg`: the nominal twin (e.g. `evaluator.nominal_twin(policy_dir)`); the ball count, and
    with `container_shift_m` the containers' placement and the bed, follow from `n_balls` and `seed` as in an eval
    episode. `tunables`: skill name -> {parameter: value}. Skills by name (first of that name) or index."""

    policy_dir: str
    twin_cfg: Any
    seed: int
    n_balls: int
    start_skill: str | int | None = None  # the skill `branch` was captured at (checked)
    stop_skill: str | int | None = None  # end when this skill ends (None: the sequence's end, or the env's)
    branch: bytes | None = None  # TrialResult.captured of an earlier trial with the same seed and ball count
    record: bool = False  # film it: an mp4 (every step) in TrialResult.video
    tunables: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    capture_at: str | int | None = None  # save the state at the start of this skill (TrialResult.captured)
    container_shift_m: float = 0.0
    max_steps: int = DEFAULT_TRIAL_STEPS  # the episode's step limit, counted from the episode's start
    mode: str | None = None  # the policy config's mode where None
    trace: bool = False  # keep every step (skill, action, state, masses) in TrialResult.trace
    weigh_s: float = 0.0  # after stop_skill, hold the tool still this long and weigh it (TrialResult.weighed_kg)


@dataclass
class TrialResult:
    """What a trial did. Masses kg, work J, times s. `skills`: the runtime's report per skill (outcome, reason,
    times, F/T payload at the end, `ft_work_j`), what the robot measured; `masses`: ground truth, for scoring."""

    seed: int
    n_balls: int
    branched: bool
    start_skill: str | None
    stop_skill: str | None
    skills: list[dict[str, Any]]
    ft_estimate: dict[str, Any]
    payload_kg: dict[str, float]  # skill -> the F/T payload at its end (skills that ended in this episode)
    ft_work_j: float  # F/T-measured work over this trial's steps (sum over its skills)
    joint_work_j: float  # mechanical work of the arm's joints over this trial's steps
    masses: dict[str, float]  # ground truth at the end: source, target, scoop, spilled, in_flight
    peak_scoop_kg: float  # ground truth: the most the scoop held during the trial
    first_step: int  # env step the trial started at (0 unless branched)
    steps: int  # control steps this trial ran
    sim_time_s: float  # simulated time of those steps
    terminated: bool
    truncated: bool
    success: bool
    renders: int  # camera frames rendered (RGB-D for the policy, RGB for a video)
    frames_seen: int  # camera frames the policy looked at
    captured: bytes | None = None
    video: bytes | None = None
    trace: list[dict[str, Any]] | None = None
    weighed_kg: float | None = None  # the F/T payload held still after stop_skill (job.weigh_s > 0)
    wall_s: float = 0.0  # not part of the result's identity


def describe_trial(job: TrialJob) -> str:
    span = f"{job.start_skill or 'start'} -> {job.stop_skill or 'end'}"
    return f"trial seed {job.seed} ({job.n_balls} balls, {span}{', branched' if job.branch else ''})"


def load_runtime(job: TrialJob):
    """The policy folder's skill runtime, in the config's mode with its gains, re-tuned as the job says."""
    from ..policies.oneshot import policy_folder as pf
    from ..skills.runtime import SkillRuntime

    folder = Path(job.policy_dir)
    mode = job.mode or pf.policy_mode(folder)
    gains = None
    if (folder / pf.CONFIG_FILE).is_file():
        gains = pf.read_policy_config(folder).get("skill_gains") or None
    runtime = SkillRuntime.from_folder(folder, mode=mode, gains=gains)
    if job.tunables:
        runtime.retune({k: dict(v) for k, v in job.tunables.items()})
    return runtime


def _skill_name(runtime, which: str | int | None) -> tuple[int | None, str | None]:
    if which is None:
        return None, None
    i = runtime.skill_index(which)
    return i, runtime.skills[i].name


def _pack(twin_state, runtime_state: dict, meta: dict) -> bytes:
    return pickle.dumps({"format": TRIAL_STATE_FORMAT, "twin": twin_state, "runtime": runtime_state, **meta},
                        protocol=pickle.HIGHEST_PROTOCOL)


def _unpack(blob: bytes) -> dict:
    try:
        saved = pickle.loads(blob)
    except Exception as exc:  # noqa: BLE001 - foreign or truncated bytes
        raise TrialError(f"the branch is not a saved trial state ({type(exc).__name__}): pass "
                         "TrialResult.captured") from None
    if not isinstance(saved, dict) or saved.get("format") != TRIAL_STATE_FORMAT:
        raise TrialError(f"the branch is not a saved trial state of format {TRIAL_STATE_FORMAT!r}")
    return saved


def run_trial(job: TrialJob) -> TrialResult:
    """One trial in this process (the runner's job function)."""
    from ..twin.env import RENDER_ON_REQUEST, make_env
    from .runner import _pin_threads

    t0 = time.perf_counter()
    runtime = load_runtime(job)
    _pin_threads()
    stop_index, stop_name = _skill_name(runtime, job.stop_skill)
    capture_index, _ = _skill_name(runtime, job.capture_at)
    env = make_env(job.twin_cfg.replace(n_balls=job.n_balls), obs_type="pixels_agent_pos",
                   container_shift=job.container_shift_m, max_episode_steps=job.max_steps,
                   render_policy=RENDER_ON_REQUEST)
    twin = env.unwrapped
    renders0 = twin.sim.renders
    video = None
    scratch = Path(tempfile.mkdtemp(prefix="oneshot-trial-")) if job.record else None
    try:
        if job.branch is not None:
            saved = _unpack(job.branch)
            if (saved["seed"], saved["n_balls"]) != (job.seed, job.n_balls):
                raise TrialError(f"the branch was captured on seed {saved['seed']} with {saved['n_balls']} balls, "
                                 f"not seed {job.seed} with {job.n_balls}: branch trials of the same episode")
            start_name = saved["skill"]
            if job.start_skill is not None and _skill_name(runtime, job.start_skill)[1] != start_name:
                raise TrialError(f"the branch starts at {start_name!r}, not at {job.start_skill!r}")
            env.set_state(saved["twin"])  # the step limit counts from the episode's start
            runtime.set_state(saved["runtime"])
            obs = twin.current_observation()
            initial_peak = saved["peak_scoop_kg"]
        else:
            if job.start_skill is not None:
                raise TrialError(f"start_skill={job.start_skill!r} needs a branch: a state captured by a trial with "
                                 f"capture_at={job.start_skill!r}")
            start_name = None
            runtime.reset()
            if runtime.needs_image:
                twin.request_frame()
            obs, info = env.reset(seed=job.seed)
            initial_peak = float(info["ground_truth"]["mass"]["scoop"])
        if job.record:
            from .video import EpisodeVideo

            video = EpisodeVideo(scratch / "trial.mp4")
            video.add(env.render())
        first_step, effort0 = twin._steps, twin._effort
        ft0 = float(sum(runtime.effort_log))
        seen0 = runtime.frames_seen if job.branch is not None else 0
        peak = initial_peak
        captured = None
        trace: list[dict[str, Any]] | None = [] if job.trace else None
        terminated = truncated = False
        info = None
        while True:
            rgb = depth = None
            if runtime.needs_image:
                if not twin.frame_fresh:  # a branch restored at a step whose frame nobody needed
                    raise TrialError("the runtime needs a camera frame the saved state does not hold")
                rgb, depth = obs["pixels"][CAMERA], obs["depth"][CAMERA]
            before = runtime.index
            skill = runtime.active_skill
            state = obs["agent_pos"].copy()  # what the action is chosen from (frame t of a LeRobot episode)
            action = runtime.act(obs["agent_pos"], rgb, depth)
            capture_now = capture_index is not None and before < capture_index <= runtime.index
            if runtime.needs_image:
                twin.request_frame()
            obs, reward, terminated, truncated, info = env.step(action)
            mass = info["ground_truth"]["mass"]
            peak = max(peak, float(mass["scoop"]))
            if video is not None:
                video.add(env.render())
            if trace is not None:
                trace.append(_trace_row(twin._steps, skill, action, state, mass, reward))
            if capture_now and captured is None:
                captured = _pack(twin.get_state(), runtime.get_state(),
                                 {"seed": job.seed, "n_balls": job.n_balls, "skill": runtime.skills[capture_index].name,
                                  "peak_scoop_kg": peak})
            if terminated or truncated:
                break
            if stop_index is not None and runtime.index > stop_index:
                break
        weighed = None
        if job.weigh_s > 0 and not (terminated or truncated):
            weighed, obs, info = _weigh(env, runtime, obs, info, job.weigh_s, trace)
        if video is not None:
            video.close()
            video_bytes = video.path.read_bytes() if video.frames else None
        else:
            video_bytes = None
        report = runtime.report()
        payload: dict[str, float] = {}
        for name, value in runtime.payload_log:
            payload.setdefault(name, float(value))
        final = info if info is not None else {}
        metrics = final.get("metrics", {})
        result = TrialResult(
            seed=job.seed, n_balls=job.n_balls, branched=job.branch is not None, start_skill=start_name,
            stop_skill=stop_name, skills=report["skills"], ft_estimate=report["ft_estimate"], payload_kg=payload,
            ft_work_j=float(sum(runtime.effort_log)) - ft0, joint_work_j=float(metrics.get("effort_j", effort0)) - effort0,
            masses={k: float(v) for k, v in final.get("ground_truth", {}).get("mass", {}).items()},
            peak_scoop_kg=peak, first_step=first_step, steps=twin._steps - first_step,
            sim_time_s=(twin._steps - first_step) / CONTROL_RATE,
            terminated=bool(terminated), truncated=bool(truncated),
            success=bool(final.get("is_success", False)), renders=twin.sim.renders - renders0,
            frames_seen=runtime.frames_seen - seen0, captured=captured, video=video_bytes, trace=trace,
            weighed_kg=weighed)
    finally:
        if video is not None:
            video.close()
        env.close()
        if scratch is not None:
            import shutil

            shutil.rmtree(scratch, ignore_errors=True)
    result.wall_s = time.perf_counter() - t0
    return result


def _trace_row(step: int, skill: str | None, action: np.ndarray, state: np.ndarray, mass: dict,
               reward: float) -> dict[str, Any]:
    """One step of TrialResult.trace: the action, the state it was chosen from (frame t of a LeRobot episode), the
    active skill, and the masses and reward that followed."""
    return {"step": step, "skill": skill, "action": action.copy(), "state": state, "mass": dict(mass),
            "reward": float(reward)}


WEIGH_SKILL = "weigh"  # the trace's skill name for the still hold after stop_skill
WEIGH_READ_SHARE = 0.5  # the last half of the hold is read: the F/T filter has settled by then


def _weigh(env, runtime, obs, info, hold_s: float, trace: list[dict[str, Any]] | None = None):
    """Hold the tool where the runtime last put it for `hold_s` and read its payload as the F/T filter settles:
    the median over the last WEIGH_READ_SHARE of the hold (kg). What a robot does to weigh what it carries (DESIGN.md
    section 9: read the payload only while still). The hold's steps go into `trace` (skill WEIGH_SKILL) like any
    other, so a trial's episode holds every action the twin received (`oneshot replay`)."""
    from ..skills.runtime import _action
    from ..skills.world import RobotState

    pos, quat = runtime.hold_pose
    action = _action(pos, quat, np.zeros(6))
    steps = max(int(round(hold_s * CONTROL_RATE)), 2)
    readings = []
    for _ in range(steps):
        state = obs["agent_pos"].copy()
        obs, reward, terminated, truncated, info = env.step(action)
        if trace is not None:
            trace.append(_trace_row(env.unwrapped._steps, WEIGH_SKILL, action, state, info["ground_truth"]["mass"],
                                    reward))
        runtime.payload.update(RobotState.from_vector(obs["agent_pos"]))
        readings.append(runtime.payload.mass)
        if terminated or truncated:
            break
    tail = readings[int(len(readings) * (1 - WEIGH_READ_SHARE)):] or readings
    return float(np.median(tail)), obs, info


def run_trials(jobs: Sequence[TrialJob], runner: RunnerConfig | None = None, *, progress: bool = False,
               desc: str = "trials") -> list[TrialResult]:
    """Every trial, in job order, on the runner's backend (default: this process)."""
    from .runner import _worker_init

    def successes(done: list[TrialResult]) -> str:
        return f"success {sum(r.success for r in done)}/{len(done)}"

    return run_jobs(run_trial, list(jobs), runner, describe=describe_trial, init=_worker_init, progress=progress,
                    desc=desc, unit="trial", postfix=successes)


def trial_steps_equal(a: Sequence[dict], b: Sequence[dict]) -> bool:
    """Whether two traces are the same, step for step and bit for bit (actions, states, masses, rewards)."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        if x["step"] != y["step"] or x["skill"] != y["skill"] or x["mass"] != y["mass"] or x["reward"] != y["reward"]:
            return False
        if not (np.array_equal(x["action"], y["action"]) and np.array_equal(x["state"], y["state"])):
            return False
    return True
