"""Shared fixtures: small twins (tens of balls, small images) so the suite finishes in minutes."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_FIXTURES = REPO_ROOT.parent / "shared" / "fixtures"


def small_config(**changes):
    """A twin with 40 balls and a 160x120 camera; everything else as the real cell."""
    from oneshot_lerobot.twin.config import CameraConfig, TwinConfig

    cam = dataclasses.replace(CameraConfig(), width=160, height=120, fx=525.0 / 4, fy=525.0 / 4)
    cfg = TwinConfig(n_balls=40, camera=cam)
    return cfg.replace(**changes) if changes else cfg


@pytest.fixture
def small_cfg():
    return small_config()
