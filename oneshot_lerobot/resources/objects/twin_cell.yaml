# Object database of the MuJoCo twin's scooping cell, generated from the default TwinConfig by
# oneshot_lerobot.twin.object_database (a test checks that it still matches): do not edit by hand;
# regenerate with `python -m oneshot_lerobot.twin.object_database`.
# Marker sizes are the printed black squares as the texture draws them (OpenCV's marker image is 69 of 96 texels of the
# plate), positions the centre of the printed face (the plate's top surface).
version: 1
aruco_dictionary: DICT_4X4_50
objects:
- id: scoop
  class: tool
  shape: scoop
  dimensions: {bowl_length: 0.065, bowl_width: 0.055, wall_height: 0.028, wall: 0.005, handle_length: 0.13, handle_rise_rad: 0.45}
  mass: 0.18
  frame: 'tcp: centre of the bowl floor''s top face, x towards the lip, z out of the bowl'
  markers:
  - id: 0
    size: 0.0301875
    position: [-0.086458438, 0.00021875, 0.061644656]
    quaternion_xyzw: [0.0, 0.223106362, 0.0, 0.974794107]
  - id: 3
    size: 0.0322
    position: [-0.0395, -0.031766667, 0.017166667]
    quaternion_xyzw: [0.0, -0.707106781, 0.0, 0.707106781]
  states: [empty, filled]
- id: source
  class: container
  shape: open_box
  dimensions: {inner_length: 0.13, inner_width: 0.1, inner_height: 0.06, wall: 0.006}
  mass: 0.4
  frame: centre of the inner floor's top face, z up, x along inner_length
  markers:
  - id: 1
    size: 0.04528125
    position: [0.104421875, 0.000328125, 0.062]
    quaternion_xyzw: [0.0, 0.0, 0.0, 1.0]
  states: [empty, filled]
- id: target
  class: container
  shape: open_box
  dimensions: {inner_length: 0.13, inner_width: 0.1, inner_height: 0.06, wall: 0.006}
  mass: 0.4
  frame: centre of the inner floor's top face, z up, x along inner_length
  markers:
  - id: 2
    size: 0.04528125
    position: [0.104421875, 0.000328125, 0.062]
    quaternion_xyzw: [0.0, 0.0, 0.0, 1.0]
  states: [empty, filled]
