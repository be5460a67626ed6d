"""Twin speed: steps/s and real-time factor of the twin beside bare `mujoco.mj_step` on the same model.

For 300 balls of radius 5 mm, the robot replays the demonstration's first seconds (approach and scoop: the bed is
stirred, the contact load is real). Three ways over the same span, from the same settled state:
  bare      mujoco.mj_step with the twin's recorded actuator commands played back (the limit: physics only)
  twin      ScoopingEnv.step at 30 Hz, physics only (eq. 2/3 control loop every step, ground truth every frame)
  twin+cam  the same, rendering RGB-D 640x480 at 30 Hz
Each is repeated and the median taken; then two processes run the same at once (2 cores).
Goal: twin >= 1.0x real time on one core, twin overhead over bare <= 15%.

With a policy folder (`--policy`, default out/demo/policy when it exists): trials (`evaluation/trials.py`,
approach -> scoop -> retract, nothing recorded, not branched) in simulated seconds per wall second, per core in this
process, and the aggregate of the same jobs through `parallel.run_jobs` on 2 processes and on a local Ray instance
of 2 CPUs (wall time of the whole batch, worker start-up included).

Run:  .venv/bin/python benchmarks/twin_speed.py [--balls 300] [--seconds 3] [--repeats 3] [--policy DIR] [--trials 4]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

GOAL_RTF = 1.0
GOAL_OVERHEAD = 0.15


def measure(n_balls: int, seconds: float, repeats: int, seed: int = 0, iterations: int | None = None) -> dict[str, float]:
    """Median seconds of wall time per simulated second for bare, twin and twin+cam."""
    import mujoco
    import numpy as np

    from oneshot_lerobot.twin.config import TwinConfig
    from oneshot_lerobot.twin.demonstrator import make_demo_plan
    from oneshot_lerobot.twin.env import action_from_pose, make_env

    cfg = TwinConfig(n_balls=n_balls, ball_radius=0.005)
    if iterations is not None:
        import dataclasses

        cfg = cfg.replace(physics=dataclasses.replace(cfg.physics, iterations=iterations, ls_iterations=max(iterations // 2, 4)))
    results: dict[str, list[float]] = {"bare": [], "twin": [], "twin+cam": []}
    envs = {kind: make_env(cfg, obs_type=kind) for kind in ("state", "pixels_agent_pos")}
    for rep in range(repeats):
        for kind, label in (("state", "twin"), ("pixels_agent_pos", "twin+cam")):
            env = envs[kind]
            env.reset(seed=seed)
            model, data = env.sim.model, env.sim.data
            kind_state = mujoco.mjtState.mjSTATE_INTEGRATION
            start = np.empty(mujoco.mj_stateSize(model, kind_state))
            mujoco.mj_getState(model, data, start, kind_state)
            plan = make_demo_plan(env.sim.cfg, seed)
            n_frames = int(seconds * 30)
            actions = [action_from_pose(*plan.pose_at(0.4 + k / 30.0)) for k in range(n_frames)]
            ctrl_log = []
            arm_step = env.arm.physics_step
            if label == "twin":  # log the commands once, outside the timed loop's own code path
                def logged():
                    arm_step()
                    ctrl_log.append(data.ctrl.copy())
                env.arm.physics_step = logged
                for a in actions:
                    env.step(a)
                env.arm.physics_step = arm_step
                mujoco.mj_setState(model, data, start, kind_state)
                env._substep_index = 0
            t0 = time.perf_counter()
            for a in actions:
                env.step(a)
            results[label].append((time.perf_counter() - t0) / (n_frames / 30.0))
            if label == "twin":
                mujoco.mj_setState(model, data, start, kind_state)
                mj_step = mujoco.mj_step
                t0 = time.perf_counter()
                for ctrl in ctrl_log:
                    data.ctrl[:] = ctrl
                    mj_step(model, data)
                results["bare"].append((time.perf_counter() - t0) / (len(ctrl_log) * model.opt.timestep))
    for env in envs.values():
        env.close()
    return {k: statistics.median(v) for k, v in results.items()}


def _worker(args):
    return measure(*args)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--balls", type=int, default=300)
    p.add_argument("--seconds", type=float, default=3.0, help="simulated seconds per measurement")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--iterations", type=int, default=None, help="override the solver's iterations (ls = half)")
    p.add_argument("--one-process", action="store_true", help="skip the two-process run")
    p.add_argument("--policy", default="out/demo/policy", help="policy folder for the trial figures")
    p.add_argument("--trials", type=int, default=4, help="trials per backend (2 seeds)")
    p.add_argument("--trials-only", action="store_true", help="only the trial figures")
    args = p.parse_args()
    if args.trials_only:
        trial_speed(args.policy, args.balls, args.trials)
        return
    dt = 0.002
    print(f"twin speed: {args.balls} balls of radius 5 mm, {args.seconds:.1f} s simulated x {args.repeats} repeats "
          f"(medians), timestep {dt * 1000:.0f} ms, CPU {os.cpu_count()} cores")
    rows = []
    one = measure(args.balls, args.seconds, args.repeats, 0, args.iterations)
    rows.append(("1 process", one))
    if not args.one_process:
        ctx = mp.get_context("spawn")
        with ctx.Pool(2) as pool:
            two = pool.map(_worker, [(args.balls, args.seconds, args.repeats, s, args.iterations) for s in (0, 1)])
        rows.append(("2 processes (each)", {k: statistics.median([r[k] for r in two]) for k in one}))
    print(f"{'':20s} {'variant':10s} {'steps/s':>9s} {'RTF':>6s} {'vs bare':>8s}   goal")
    for name, res in rows:
        for label in ("bare", "twin", "twin+cam"):
            sec_per_sim = res[label]
            steps = 1.0 / (sec_per_sim * dt)
            rtf = 1.0 / sec_per_sim
            over = res[label] / res["bare"] - 1.0
            goal = ""
            if label == "bare":
                goal = "(the limit)"
            elif label == "twin":
                goal = (f"RTF >= {GOAL_RTF:.1f}: {'met' if rtf >= GOAL_RTF else 'NOT met'}; "
                        f"overhead <= {GOAL_OVERHEAD:.0%}: {'met' if over <= GOAL_OVERHEAD else 'NOT met'}")
            print(f"{name:20s} {label:10s} {steps:9.0f} {rtf:5.2f}x {over:+7.1%}   {goal}")
    if len(rows) < 2:
        return
    agg = 2.0 / rows[1][1]["twin"]
    print(f"2 processes aggregate twin throughput: {agg:.2f}x real time ({agg / (1.0 / one['twin']):.2f}x one process)")
    trial_speed(args.policy, args.balls, args.trials)


def trial_speed(policy: str, n_balls: int, n_trials: int) -> None:
    """Simulated seconds per wall second of scoop-only trials: one process, 2 processes, Ray with 2 CPUs."""
    from pathlib import Path

    if not (Path(policy) / "config.json").is_file():
        print(f"trials: skipped ({policy} is not a policy folder: `make demo` writes out/demo/policy)")
        return
    from oneshot_lerobot.evaluation.evaluator import nominal_twin
    from oneshot_lerobot.evaluation.trials import TrialJob, run_trials
    from oneshot_lerobot.parallel import RunnerConfig

    twin = nominal_twin(Path(policy))
    jobs = [TrialJob(str(Path(policy).resolve()), twin, seed=1000 + i % 2, n_balls=n_balls, stop_skill="retract",
                     container_shift_m=0.05) for i in range(n_trials)]
    print(f"trials: {n_trials} scoop-only trials (approach -> retract, full, not branched), {n_balls} balls, "
          "2 seeds (a worker settles each bed once)")
    for label, runner in (("1 process", RunnerConfig("process", 1)), ("2 processes", RunnerConfig("process", 2)),
                          ("ray, 2 CPUs", RunnerConfig("ray", 2))):
        t0 = time.perf_counter()
        try:
            results = run_trials(jobs, runner)
        except Exception as exc:  # noqa: BLE001 - e.g. Ray missing: say so, go on
            print(f"  {label:12s} failed: {exc}")
            continue
        wall = time.perf_counter() - t0
        sim = sum(r.sim_time_s for r in results)
        cores = runner.workers
        print(f"  {label:12s} {sim:6.1f} sim s in {wall:6.1f} wall s: {sim / wall:.2f} sim s per wall s "
              f"({sim / wall / cores:.2f} per core)")


if __name__ == "__main__":
    main()
