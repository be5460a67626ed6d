"""oneshot-lerobot: one demonstration of a contact-rich task in, a LeRobot policy out.

Implements "Extending Policy from One-Shot Learning through Coaching" (Balakuntala et al.) on top of LeRobot:
rosbag demos become LeRobot v3.0 datasets, a skill sequence is inferred from RGB-D, self-evaluation and coaching
tune it on a MuJoCo twin of the scooping cell.

Importing this package is cheap on purpose: heavy modules (torch, lerobot, mujoco) load only where used.
"""

__version__ = "0.1.0"
