# A tiny suite for tests and CI: two short episodes with a few dozen balls.
name: smoke
description: two 1 s episodes, 30-40 balls, containers moved up to +-2 cm
episodes: 2
seed: 7
container_shift_m: 0.02
ball_count: [30, 40]
max_episode_steps: 30
camera_every: 1
