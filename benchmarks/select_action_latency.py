"""`OneShotPolicy.select_action` latency over a whole episode on the twin, beside the limit (median <= 1 ms).

The policy runs as `lerobot-eval` runs it: each observation goes through LeRobot's `preprocess_observation` and the
folder's saved preprocessor, then `select_action` (the only part timed), then the postprocessor. Calls where the
skill runtime looks at the camera (`needs_image`: the first frames, visual servoing) run perception and are the slow
ones; their share is printed, and the latency of the two kinds of call separately. Depth is passed packed into an
RGB image (see processor_oneshot) so perception gets what the real cell gives it.

Run:  .venv/bin/python benchmarks/select_action_latency.py [POLICY_FOLDER] [--steps 600] [--balls N] [--seed 0]
POLICY_FOLDER defaults to out/demo/policy (written by `make demo`). Prints only; asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
DEFAULT_POLICY = REPO / "out" / "demo" / "policy"
LIMIT_MEDIAN_MS = 1.0  # ms, a 30 Hz loop leaves 33 ms per step; the policy's share between camera looks
DEFAULT_STEPS = 600  # 20 s at 30 Hz, the env's default episode


def run_episode(folder: Path, steps: int, balls: int | None, seed: int) -> dict:
    import numpy as np
    import torch
    from lerobot.envs.utils import preprocess_observation
    from lerobot.policies.factory import make_pre_post_processors

    from oneshot_lerobot.policies.oneshot import OneShotPolicy
    from oneshot_lerobot.policies.oneshot.processor_oneshot import pack_depth_rgb
    from oneshot_lerobot.twin.config import TwinConfig
    from oneshot_lerobot.twin.env import make_env

    policy = OneShotPolicy.from_pretrained(folder)
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(folder))
    cfg = TwinConfig() if balls is None else TwinConfig(n_balls=balls)
    env = make_env(cfg, obs_type="pixels_agent_pos", max_episode_steps=steps)
    latencies, used_image, skills = [], [], []
    t0 = time.perf_counter()
    try:
        obs, _ = env.reset(seed=seed)
        policy.reset()
        runtime = policy.runtimes[0]
        with torch.inference_mode():
            for _ in range(steps):
                raw = {**obs, "pixels": {**obs["pixels"], "kinect_depth": pack_depth_rgb(obs["depth"]["kinect"])}}
                batch = pre(preprocess_observation(raw))
                used_image.append(bool(runtime.needs_image))
                start = time.perf_counter()
                action = policy.select_action(batch)
                latencies.append(time.perf_counter() - start)
                skills.append(runtime.active_skill)
                obs, _, terminated, truncated, info = env.step(post(action)[0].numpy())
                if terminated or truncated:
                    break
    finally:
        env.close()
    return {"latency_ms": np.array(latencies) * 1000.0, "used_image": np.array(used_image), "skills": skills,
            "wall_s": time.perf_counter() - t0, "success": bool(info.get("is_success", False)),
            "report": runtime.report()}


def _figures(ms) -> str:
    import numpy as np

    if len(ms) == 0:
        return "no calls"
    return (f"median {np.median(ms):7.3f}  p90 {np.percentile(ms, 90):7.3f}  max {np.max(ms):8.2f}  "
            f"({len(ms)} calls)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", nargs="?", type=Path, default=DEFAULT_POLICY, help="policy folder (oneshot learn)")
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="env steps at most (30 per second)")
    parser.add_argument("--balls", type=int, default=None, help="balls in the twin (default: the twin's)")
    parser.add_argument("--seed", type=int, default=0, help="episode seed (container placement, bed)")
    args = parser.parse_args(argv)
    if not (args.policy / "config.json").is_file():
        hint = "run `make demo` first (it writes out/demo/policy)" if args.policy == DEFAULT_POLICY else \
            "pass a folder written by `oneshot learn`"
        print(f"select_action_latency: no policy folder at {args.policy}: {hint}", file=sys.stderr)
        return 2
    import numpy as np

    r = run_episode(args.policy, args.steps, args.balls, args.seed)
    ms, image = r["latency_ms"], r["used_image"]
    seen = list(dict.fromkeys(r["skills"]))
    print(f"policy {args.policy}, {len(ms)} steps on the twin ({r['wall_s']:.1f} s wall, success {r['success']})")
    print(f"skills run: {' -> '.join(seen)}")
    print(f"select_action latency, ms   all calls:    {_figures(ms)}   limit: median <= {LIMIT_MEDIAN_MS:g} ms "
          f"[{'ok' if len(ms) and float(np.median(ms)) <= LIMIT_MEDIAN_MS else 'OVER'}]")
    print(f"                            no image:     {_figures(ms[~image])}")
    print(f"                            with image:   {_figures(ms[image])}")
    print(f"calls that used the image (perception): {int(image.sum())} of {len(ms)} ({100.0 * image.mean():.1f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
