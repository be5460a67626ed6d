"""`oneshot eval`: a learned policy on N randomized twin episodes -> eval_info.json, a rollout dataset, videos, a plot.

The containers start where they stood in the demonstration (the median of the demo's tracked container poses in the
policy folder's `tracked_poses.npz`) and each episode moves each of them by up to the suite's `container_shift_m`
per axis; the ball count is drawn per episode from the suite's range. Everything is written into a hidden sibling
of the output folder and renamed into place at the end, so a failure or Ctrl-C leaves nothing half-written.

Modules: `evaluator` (the evaluation: plan, run, write), `suite` (the YAML suites), `metrics` (per-episode task metrics), `runner` (rollouts in worker processes),
`rollout_dataset` (the LeRobot dataset of all episodes), `report` (eval_info.json, summary, plot), `video` (mp4).
Only numpy is imported here at module level: torch, LeRobot and MuJoCo load when an evaluation runs.
"""

from __future__ import annotations

from .evaluator import EvalResult, evaluate, nominal_twin
from .runner import EvalError
from .suite import EvalSuite, EvalSuiteError, load_suite

__all__ = ["EvalError", "EvalSuite", "EvalSuiteError", "EvalResult", "evaluate", "load_suite", "nominal_twin"]
