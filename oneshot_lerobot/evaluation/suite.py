"""Evaluation suites: what `oneshot eval` randomizes, how many episodes, and how long each may run.

A suite is a small YAML file (`eval/default.yaml`, `eval/smoke.yaml`) so an evaluation is reproducible from the
file plus the policy: the same suite and seed give the same episodes (containers, ball counts, beds) on any machine
and with any number of workers. Every field is checked here, before any simulation starts, and a bad one is refused
with one line that names the file, the field and the allowed range.

Episode i of a suite runs with seed `seed + i` (as `lerobot-eval` seeds episode i with `start_seed + i`); its ball
count is drawn from `ball_count` by a generator seeded with that episode seed alone, so it does not depend on which
other episodes run or in which process.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from ..constants import EPISODE_STEPS
from ..errors import OneShotError
from ..resources import DEFAULT_SUITE, SUITES, shipped
from ..yaml_files import load_yaml

MAX_EPISODES = 10_000
MAX_SEED = 2**31 - 1 - MAX_EPISODES  # episode seeds seed + i stay below 2**31
MAX_CONTAINER_SHIFT_M = 0.10  # m per axis: the env refuses more (containers would leave the table)
MIN_BALLS, MAX_BALLS = 1, 2000
MAX_EPISODE_STEPS = 27_000  # 15 min at 30 Hz
MAX_CAMERA_EVERY = 30  # env steps between camera frames (1 s at 30 Hz), the env's own limit
BALL_STREAM = 0xBA11  # second word of the ball-count generator's seed: independent of the env's own draws

KNOWN_FIELDS = ("name", "description", "episodes", "seed", "container_shift_m", "ball_count", "max_episode_steps",
                "camera_every")


class EvalSuiteError(OneShotError, ValueError):
    """An evaluation suite that does not parse or has an out-of-range value: one line naming file and field."""


@dataclass(frozen=True)
class EvalSuite:
    """One evaluation suite. Lengths in m, counts of balls and steps (one step = 1/30 s)."""

    name: str = "default"
    description: str = ""
    episodes: int = 20
    seed: int = 1000
    container_shift_m: float = 0.05  # each container moves up to +- this much per axis around the demo's position
    ball_count: tuple[int, int] = (270, 330)  # inclusive range the ball count of each episode is drawn from
    max_episode_steps: int = EPISODE_STEPS  # 40 s at 30 Hz
    camera_every: int = 1  # the camera renders every k-th step (the image is held between)
    source: str = "<defaults>"  # where it was read from, for messages

    def replace(self, **changes: Any) -> EvalSuite:
        """A copy with CLI overrides applied, validated again (so `--episodes 0` is refused like a bad file)."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None}).validate()

    def validate(self) -> EvalSuite:
        where = self.source
        _int_in(where, "episodes", self.episodes, 1, MAX_EPISODES)
        _int_in(where, "seed", self.seed, 0, MAX_SEED)
        _float_in(where, "container_shift_m", self.container_shift_m, 0.0, MAX_CONTAINER_SHIFT_M)
        lo, hi = self.ball_count
        _int_in(where, "ball_count (low)", lo, MIN_BALLS, MAX_BALLS)
        _int_in(where, "ball_count (high)", hi, MIN_BALLS, MAX_BALLS)
        if lo > hi:
            raise EvalSuiteError(f"{where}: ball_count [{lo}, {hi}]: the low end exceeds the high end; write it as "
                                 "[low, high]")
        _int_in(where, "max_episode_steps", self.max_episode_steps, 1, MAX_EPISODE_STEPS)
        _int_in(where, "camera_every", self.camera_every, 1, MAX_CAMERA_EVERY)
        if not isinstance(self.name, str) or not self.name:
            raise EvalSuiteError(f"{where}: name must be a non-empty string")
        return self

    def episode_seeds(self) -> list[int]:
        return [self.seed + i for i in range(self.episodes)]

    def ball_count_for(self, episode_seed: int) -> int:
        """The ball count of the episode seeded `episode_seed`: a pure function of that seed and the range."""
        import numpy as np

        lo, hi = self.ball_count
        rng = np.random.default_rng([episode_seed, BALL_STREAM])
        return int(rng.integers(lo, hi + 1))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["ball_count"] = list(self.ball_count)
        return d

    def describe(self) -> str:
        lo, hi = self.ball_count
        balls = f"{lo} balls" if lo == hi else f"{lo}-{hi} balls"
        return (f"suite {self.name}: {self.episodes} episodes from seed {self.seed}, containers +-"
                f"{self.container_shift_m * 100:g} cm per axis around the demo's, {balls}, at most "
                f"{self.max_episode_steps} steps, camera every {self.camera_every} step(s)")


def load_suite(path: str | Path | None = None) -> EvalSuite:
    """Read and validate a suite YAML (default: the shipped `default.yaml`, `eval/default.yaml` in a checkout)."""
    path = Path(path) if path is not None else DEFAULT_SUITE
    hint = f"pass --suite FILE or a shipped suite's name: {', '.join(shipped(SUITES)) or 'none'}"
    return suite_from_dict(load_yaml(path, what="eval suite", error=EvalSuiteError, hint=hint), str(path))


def suite_from_dict(data: Any, source: str = "<dict>") -> EvalSuite:
    """A validated suite from parsed YAML; unknown keys are refused (a typo would otherwise be silently ignored)."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise EvalSuiteError(f"eval suite {source}: expected a mapping of fields ({', '.join(KNOWN_FIELDS)}), "
                             f"got {type(data).__name__}")
    unknown = sorted(str(k) for k in data if k not in KNOWN_FIELDS)
    if unknown:
        raise EvalSuiteError(f"eval suite {source}: unknown field(s) {', '.join(unknown)}; known: "
                             f"{', '.join(KNOWN_FIELDS)}")
    fields: dict[str, Any] = {"source": source}
    for key in ("name", "description"):
        if key in data:
            if not isinstance(data[key], str):
                raise EvalSuiteError(f"eval suite {source}: {key} must be a string, got {data[key]!r}")
            fields[key] = data[key]
    if "name" not in fields:
        fields["name"] = Path(source).stem if source.endswith((".yaml", ".yml")) else EvalSuite.name
    for key in ("episodes", "seed", "max_episode_steps", "camera_every"):
        if key in data:
            fields[key] = _as_int(source, key, data[key])
    if "container_shift_m" in data:
        fields["container_shift_m"] = _as_float(source, "container_shift_m", data["container_shift_m"])
    if "ball_count" in data:
        fields["ball_count"] = _ball_range(source, data["ball_count"])
    return EvalSuite(**fields).validate()


def _ball_range(source: str, value: Any) -> tuple[int, int]:
    if isinstance(value, int) and not isinstance(value, bool):
        return (value, value)
    if isinstance(value, dict) and set(value) == {"min", "max"}:
        value = [value["min"], value["max"]]
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise EvalSuiteError(f"eval suite {source}: ball_count must be [low, high] (inclusive) or one count, got "
                             f"{value!r}")
    return (_as_int(source, "ball_count", value[0]), _as_int(source, "ball_count", value[1]))


def _as_int(source: str, key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (
            isinstance(value, float) and (not math.isfinite(value) or value != int(value))):
        raise EvalSuiteError(f"eval suite {source}: {key} must be a whole number, got {value!r}")
    return int(value)


def _as_float(source: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise EvalSuiteError(f"eval suite {source}: {key} must be a number, got {value!r}")
    return float(value)


def _int_in(source: str, key: str, value: Any, lo: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise EvalSuiteError(f"eval suite {source}: {key} must be a whole number, got {value!r}")
    if not lo <= value <= hi:
        raise EvalSuiteError(f"eval suite {source}: {key}={value} is out of range: allowed {lo}..{hi}")


def _float_in(source: str, key: str, value: float, lo: float, hi: float) -> None:
    if not (lo <= value <= hi):
        raise EvalSuiteError(f"eval suite {source}: {key}={value} is out of range: allowed {lo:g}..{hi:g} (m)")
