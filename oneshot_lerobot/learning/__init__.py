"""Learning from trials on the robot (self-evaluation's Q-learning): robot-side, measurements only."""
