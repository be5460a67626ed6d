# The twin's Kinect cell (bags from `oneshot record`): RGB-D at 30 Hz, wrist F/T and joints where the robot ran,
# ground truth kept outside observation.* so that it is never a policy input.
version: 1
fps: 30
task: Scoop steel balls from the source container and pour them into the target container.
robot_type: baxter
episodes:
  split: whole
cameras:
  kinect:
    rgb: {topic: /camera/rgb/image_raw, stamp: header, max_age: 0.1}
    depth: {topic: /camera/depth/image_raw, stamp: header, max_age: 0.1}
    info: /camera/rgb/camera_info
streams:
  - key: observation.wrench
    topic: /wrist/ft
    type: geometry_msgs/msg/WrenchStamped
    field: wrench
    names: [fx, fy, fz, tx, ty, tz]
    stamp: header
    max_age: 0.01
    required: false
  - key: observation.state
    topic: /joint_states
    type: sensor_msgs/msg/JointState
    field: position
    joints: [right_s0, right_s1, right_e0, right_e1, right_w0, right_w1, right_w2]
    stamp: header
    max_age: 0.05
    required: false
  - key: ground_truth.phase
    topic: /demo/phase
    type: std_msgs/msg/String
    field: data
    dtype: category
    categories: [idle, approach, scoop, lift, move_to_goal, unscoop]
    stamp: log
    max_age: 0.1
  - key: ground_truth.masses
    topic: /demo/masses
    type: std_msgs/msg/Float64MultiArray
    field: data
    names: [source, target, scoop, spilled, in_flight]
    stamp: log
    max_age: 0.1
    required: false
  - key: ground_truth.source_pose
    topic: /tf
    tf: {parent: world, child: source}
    max_age: 0.1
  - key: ground_truth.target_pose
    topic: /tf
    tf: {parent: world, child: target}
    max_age: 0.1
  - key: ground_truth.scoop_pose
    topic: /tf
    tf: {parent: world, child: scoop_tcp}
    max_age: 0.1
