# The default evaluation suite of `oneshot eval` (see README, "Evaluating a policy").
# Containers start where they stood in the demonstration (median of the policy folder's tracked poses) and each
# episode moves each container by up to container_shift_m per axis (uniform); ball counts are drawn per episode.
name: default
description: containers moved up to +-5 cm per axis from the demo, 270-330 steel balls
episodes: 20              # episode i runs with seed + i
seed: 1000
container_shift_m: 0.05   # m, per axis, each container (at most 0.10)
ball_count: [270, 330]    # inclusive range, drawn per episode
max_episode_steps: 1200   # 30 Hz steps: 40 s (a metered pour of 100 g starts about 10 s in, flicks up to 16 s)
camera_every: 3           # the camera renders every k-th step (10 Hz), the image is held between (1..30)
