<mujoco model="user_arm">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base">
      <geom type="cylinder" size="0.05 0.05" contype="0" conaffinity="0"/>
      <body name="l1" pos="0 0 0.1"><joint name="s0" type="hinge" axis="0 0 1" range="-3 3"/><geom type="capsule" fromto="0 0 0 0 0 0.2" size="0.03" contype="0" conaffinity="0" mass="2"/>
      <body name="l2" pos="0 0 0.2"><joint name="s1" type="hinge" axis="0 1 0" range="-2 2"/><geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" contype="0" conaffinity="0" mass="2"/>
      <body name="l3" pos="0.3 0 0"><joint name="e0" type="hinge" axis="1 0 0" range="-3 3"/><geom type="capsule" fromto="0 0 0 0.05 0 0" size="0.03" contype="0" conaffinity="0" mass="1"/>
      <body name="l4" pos="0.05 0 0"><joint name="e1" type="hinge" axis="0 1 0" range="-2.5 2.5"/><geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" contype="0" conaffinity="0" mass="1.5"/>
      <body name="l5" pos="0.3 0 0"><joint name="w0" type="hinge" axis="1 0 0" range="-3 3"/><geom type="capsule" fromto="0 0 0 0.05 0 0" size="0.02" contype="0" conaffinity="0" mass="0.5"/>
      <body name="l6" pos="0.05 0 0"><joint name="w1" type="hinge" axis="0 1 0" range="-2 2"/><geom type="capsule" fromto="0 0 0 0.05 0 0" size="0.02" contype="0" conaffinity="0" mass="0.5"/>
      <body name="l7" pos="0.05 0 0"><joint name="w2" type="hinge" axis="1 0 0" range="-3 3"/><geom type="box" size="0.02 0.02 0.02" contype="0" conaffinity="0" mass="0.3"/>
        <site name="tool_flange" pos="0.03 0 0"/>
      </body></body></body></body></body></body></body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="s0" ctrlrange="-50 50"/><motor joint="s1" ctrlrange="-100 100"/><motor joint="e0" ctrlrange="-50 50"/>
    <motor joint="e1" ctrlrange="-50 50"/><motor joint="w0" ctrlrange="-15 15"/><motor joint="w1" ctrlrange="-15 15"/><motor joint="w2" ctrlrange="-15 15"/>
  </actuator>
</mujoco>
