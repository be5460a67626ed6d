"""Tests of the LeRobot env config and lerobot-eval on the twin."""
