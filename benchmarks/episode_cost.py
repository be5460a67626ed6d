"""Episode cost: where the wall time of an eval episode and of a scoop-only trial goes, beside its bare physics.

For the default eval suite's first episodes (the learned policy, rollout dataset and video written, as `oneshot
eval` does) and for a scoop-only trial (approach -> scoop -> retract, nothing recorded, as self-evaluation runs
it), each run BEFORE (the old code path: the camera every `camera_every` steps plus a second render per video
frame, the model compiled and the bed settled per episode, the policy behind LeRobot's pipelines) and AFTER (the
video reuses fresh observation frames; trials render only what the policy looks at, restore the settled bed from the
worker's cache and drive the skill runtime directly), interleaved in one run so both see the same machine.

Time is split by timing the functions that do each part (exclusive time: a part inside another counts once):
  physics     mujoco.mj_step of the episode's own steps: the bare physics every ratio is against
  control     the arm's eq. 2/3 loop at physics rate (ArmDriver.physics_step)
  env         the rest of env.step: ground truth, masses, state vector, the physics loop itself
  rendering   RGB-D for the policy and RGB for the video (TwinSim.render_rgbd / render_rgb)
  perception  marker detection and pose estimation (WorldModel.observe)
  policy      the policy's own step (LeRobot pipelines + SkillRuntime.act) less perception
  dataset     the rollout dataset (frames, AV1 video of the observation, depth PNGs, parquet, finalize)
  video       the episode's MP4
  build+bed   compiling the twin, the arm's start posture (IK), dropping and settling the bed, or restoring it
  other       everything else (policy loading, env construction, bookkeeping)
Goals: a trial that records nothing <= 1.3x its bare physics; an eval episode that writes the rollout dataset and a
video <= 2.0x.

Run:  MUJOCO_GL=egl .venv/bin/python benchmarks/episode_cost.py [POLICY_DIR] [--episodes 3]
POLICY_DIR defaults to out/demo/policy, which `make demo` writes.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("SVT_LOG", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

GOAL_TRIAL = 1.3
GOAL_EVAL = 2.0
PARTS = ("physics", "control", "env", "rendering", "perception", "policy", "dataset", "video", "build+bed", "other")
TRIAL_STOP = "retract"


class PartTimer:
    """Exclusive wall time per part: entering a timed function pauses the part it was called from."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = defaultdict(float)
        self.stack: list[str] = []
        self.last = time.perf_counter()

    def enter(self, part: str) -> None:
        now = time.perf_counter()
        if self.stack:
            self.totals[self.stack[-1]] += now - self.last
        self.stack.append(part)
        self.last = now

    def leave(self) -> None:
        now = time.perf_counter()
        self.totals[self.stack.pop()] += now - self.last
        self.last = now

    def reset(self) -> None:
        self.totals = defaultdict(float)
        self.stack = []
        self.last = time.perf_counter()


TIMER = PartTimer()


def _timed(fn, part):
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        # physics inside the bed's settling is the bed's cost, not the episode's
        TIMER.enter("build+bed" if part == "physics" and "build+bed" in TIMER.stack else part)
        try:
            return fn(*args, **kwargs)
        finally:
            TIMER.leave()
    return wrapper


def instrument() -> None:
    """Wrap the functions that do each part (this process only)."""
    import mujoco

    from oneshot_lerobot.evaluation import rollout_dataset, runner, video
    from oneshot_lerobot.skills import runtime, world
    from oneshot_lerobot.twin import env, robot, sim

    mujoco.mj_step = _timed(mujoco.mj_step, "physics")
    targets = [
        (robot.ArmDriver, "physics_step", "control"), (env.ScoopingEnv, "step", "env"),
        (sim.TwinSim, "render_rgbd", "rendering"), (sim.TwinSim, "render_rgb", "rendering"),
        (world.WorldModel, "observe", "perception"), (runner.PolicyAdapter, "act", "policy"),
        (runtime.SkillRuntime, "act", "policy"),
        (rollout_dataset.RolloutWriter, "__init__", "dataset"), (rollout_dataset.RolloutWriter, "add", "dataset"),
        (rollout_dataset.RolloutWriter, "save_episode", "dataset"),
        (rollout_dataset.RolloutWriter, "finalize", "dataset"),
        (video.EpisodeVideo, "add", "video"), (video.EpisodeVideo, "close", "video"),
        (robot.ArmDriver, "plan_start", "build+bed"), (sim.TwinSim, "reset", "build+bed"),
        (env.ScoopingEnv, "_restore_physics", "build+bed"),
    ]
    for owner, name, part in targets:
        setattr(owner, name, _timed(getattr(owner, name), part))
    sim.build_model = _timed(sim.build_model, "build+bed")


def measured(fn, *args):
    """(result, {part: seconds}) of one run; `other` is the wall time no part claimed."""
    TIMER.reset()
    TIMER.enter("other")
    t0 = time.perf_counter()
    result = fn(*args)
    total = time.perf_counter() - t0
    TIMER.leave()
    parts = {p: TIMER.totals.get(p, 0.0) for p in PARTS}
    parts["total"] = total
    return result, parts


def forget_caches() -> None:
    """The old path compiled the model and settled the bed per episode: empty the per-process caches."""
    from oneshot_lerobot.twin import env, sim

    env._BEDS.clear()
    sim._MODELS.clear()


# ------------------------------------------------------------------ the old trial path (an eval episode cut short)
def legacy_trial(policy_dir: str, twin_cfg, seed: int, n_balls: int, camera_every: int, max_steps: int) -> int:
    """What a scoop-only trial cost before trials existed: an eval episode (pixels every camera_every steps, the
    policy behind LeRobot's pipelines, bed settled) stopped at the end of the retract. Returns its steps."""
    from oneshot_lerobot.evaluation.runner import load_oneshot_policy
    from oneshot_lerobot.twin.env import make_env

    forget_caches()
    adapter = load_oneshot_policy(policy_dir)
    env = make_env(twin_cfg.replace(n_balls=n_balls), container_shift=0.0, max_episode_steps=max_steps,
                   camera_every=camera_every, bed_cache=False)
    try:
        obs, _ = env.reset(seed=seed)
        adapter.reset()
        runtime = adapter.runtime()
        stop = runtime.skill_index(TRIAL_STOP)
        steps = 0
        while True:
            obs, _, terminated, truncated, _ = env.step(adapter.act(obs))
            steps += 1
            if terminated or truncated or runtime.index > stop:
                return steps
    finally:
        env.close()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("policy", nargs="?", default="out/demo/policy", help="a policy folder (default: out/demo/policy)")
    p.add_argument("--episodes", type=int, default=3, help="eval episodes of the default suite (default 3)")
    args = p.parse_args()
    policy = Path(args.policy)
    if not (policy / "config.json").is_file():
        sys.exit(f"episode_cost: {policy} is not a policy folder: run `make demo` (it writes out/demo/policy) or "
                 "pass the folder `oneshot learn` wrote")
    from oneshot_lerobot.evaluation.evaluator import RUNTIME_PHASES, nominal_twin
    from oneshot_lerobot.evaluation.rollout_dataset import skill_vocabulary
    from oneshot_lerobot.evaluation.runner import (
        EvalSetup,
        load_oneshot_policy,
        plan_episodes,
        quiet_libraries,
        run_episode,
    )
    from oneshot_lerobot.evaluation.suite import load_suite
    from oneshot_lerobot.evaluation.trials import TrialJob, run_trial
    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    quiet_libraries()
    policy_dir = str(policy.resolve())
    suite = load_suite()
    twin = nominal_twin(policy)
    vocab = tuple(skill_vocabulary([*pf.skill_names(policy), *RUNTIME_PHASES]))
    factory = functools.partial(load_oneshot_policy, policy_dir, None)
    factory()  # imports and first-load costs are the worker's, once: not an episode's
    plans = plan_episodes(suite.replace(episodes=args.episodes), videos=args.episodes)
    setups = {"before": EvalSetup(twin, suite, factory, vocab, "local/cost", "cost", reuse_frames=False,
                                  bed_cache=False, camera_rate_video=False),
              "after": EvalSetup(twin, suite, factory, vocab, "local/cost", "cost")}
    instrument()
    print(f"episode cost: policy {policy}, suite {suite.name} (camera every {suite.camera_every} steps), "
          f"camera {twin.camera.width}x{twin.camera.height}, {os.cpu_count()} cores, one process")
    columns: dict[str, dict[str, float]] = {}
    steps: dict[str, int] = defaultdict(int)
    for plan in plans:
        for variant, setup in setups.items():
            if variant == "before":
                forget_caches()
            with tempfile.TemporaryDirectory() as scratch:
                outcome, parts = measured(run_episode, plan, setup, Path(scratch))
            key = f"eval {variant}"
            col = columns.setdefault(key, defaultdict(float))
            for k, v in parts.items():
                col[k] += v
            steps[key] += outcome.frames
            print(f"  episode {plan.index} (seed {plan.seed}, {plan.n_balls} balls) {variant:6s}: {outcome.frames} steps, "
                  f"{parts['total']:.1f} s, success {outcome.metrics.success}", flush=True)
    seed, n_balls = plans[0].seed, plans[0].n_balls
    trial_steps, columns["trial before"] = measured(legacy_trial, policy_dir, twin, seed, n_balls,
                                                    suite.camera_every, suite.max_episode_steps)
    steps["trial before"] = trial_steps
    job = TrialJob(policy_dir, twin, seed=seed, n_balls=n_balls, stop_skill=TRIAL_STOP,
                   max_steps=suite.max_episode_steps)
    forget_caches()
    first, columns["trial after, 1st"] = measured(run_trial, job)  # compiles, settles: fills the worker's caches
    result, columns["trial after"] = measured(run_trial, job)  # the next trial on this seed: a batch's steady state
    steps["trial after, 1st"] = first.steps
    steps["trial after"] = result.steps
    print(f"  scoop-only trial (seed {seed}, {n_balls} balls, approach -> {TRIAL_STOP}): {result.steps} steps, "
          f"{result.renders} renders ({result.frames_seen} frames looked at), branched: no")
    names = list(columns)
    width = 17
    print()
    print(f"{'seconds':12s}" + "".join(f"{n:>{width}s}" for n in names))
    for part in (*PARTS, "total"):
        print(f"{part:12s}" + "".join(f"{columns[n][part]:{width}.2f}" for n in names))
    print(f"{'steps':12s}" + "".join(f"{steps[n]:{width}d}" for n in names))
    ratios = {n: columns[n]["total"] / columns[n]["physics"] for n in names}
    print(f"{'total/bare':12s}" + "".join(f"{ratios[n]:{width - 1}.2f}x" for n in names))
    print()
    for name, goal in (("eval after", GOAL_EVAL), ("trial after", GOAL_TRIAL)):
        col = columns[name]
        bare = col["physics"]
        met = ratios[name] <= goal
        print(f"{name}: {ratios[name]:.2f}x bare physics, goal <= {goal:.1f}x: {'met' if met else 'NOT met'}")
        if not met:
            rest = sorted(((col[p], p) for p in PARTS if p != "physics"), reverse=True)
            print("  beyond physics: " + ", ".join(f"{p} {v:.1f} s ({v / bare:.2f}x)" for v, p in rest if v > 0.01))


if __name__ == "__main__":
    main()
