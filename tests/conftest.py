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


def sigint_as_in_a_terminal() -> None:
    """`preexec_fn` for a child that a test sends Ctrl-C (SIGINT): as a terminal's child, SIGINT neither blocked nor
    ignored. A shell starts background jobs with SIGINT ignored and children inherit that, so a suite run from one
    (nohup, `&`, some CI runners) would otherwise see the child carry on as if no Ctrl-C had come."""
    import signal

    signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT])
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def small_config(**changes):
    """A twin with 40 balls and a 160x120 camera; everything else as the real cell."""
    from oneshot_lerobot.twin.config import CameraConfig, TwinConfig

    cam = dataclasses.replace(CameraConfig(), width=160, height=120, fx=525.0 / 4, fy=525.0 / 4)
    cfg = TwinConfig(n_balls=40, camera=cam)
    return cfg.replace(**changes) if changes else cfg


@pytest.fixture
def small_cfg():
    return small_config()
