<!-- jsrl's push-topple scene for fetch_push_topple (jsrl/envs/push_topple.py states every number).
     A table top (the plane z = 0), a closed two-finger gripper on three world-axis slide
     joints driven by position actuators (the target is the gripper's world position), and a
     tall box on a free joint. Contacts: finger-box, finger-table, box-table; no box-box pair.
     Collision filter: table (contype 0, conaffinity 1), fingers (1, 0), box (1, 1). -->
<mujoco model="jsrl_push_topple">
  <compiler angle="radian"/>
  <option timestep="0.004" integrator="Euler" gravity="0 0 -9.81"/>
  <default>
    <geom friction="0.5 0.005 0.0001"/>
  </default>
  <worldbody>
    <!-- Table top. Physically infinite; the 0.5 x 0.7 m table rectangle only defines the cost. -->
    <geom name="table" type="plane" size="0 0 0.05" contype="0" conaffinity="1"/>
    <!-- Gripper: body origin = the point midway between the two fingertips' lowest points,
         so q of the slides is that point's world position. Weight cancelled by gravcomp. -->
    <body name="gripper" pos="0 0 0" gravcomp="1">
      <joint name="grip_x" type="slide" axis="1 0 0" damping="89.4427"/>
      <joint name="grip_y" type="slide" axis="0 1 0" damping="89.4427"/>
      <joint name="grip_z" type="slide" axis="0 0 1" damping="89.4427"/>
      <inertial pos="0 0 0.02" mass="1" diaginertia="0.001 0.001 0.001"/>
      <!-- Closed fingers: vertical capsules, radius 1 cm, axes 2 cm apart in y, 4 cm tall. -->
      <geom name="finger_left" type="capsule" fromto="0 0.01 0.01 0 0.01 0.03" size="0.01"
            contype="1" conaffinity="0" mass="0"/>
      <geom name="finger_right" type="capsule" fromto="0 -0.01 0.01 0 -0.01 0.03" size="0.01"
            contype="1" conaffinity="0" mass="0"/>
    </body>
    <body name="object" pos="0.1 0 0.05">
      <freejoint name="object"/>
      <geom name="object" type="box" size="0.025 0.025 0.05" mass="0.2" contype="1" conaffinity="1"/>
    </body>
  </worldbody>
  <actuator>
    <!-- Position servos, force = kp (ctrl - q); ctrlrange = the workspace box. -->
    <position name="grip_x" joint="grip_x" kp="2000" ctrllimited="true" ctrlrange="-0.3 0.3"/>
    <position name="grip_y" joint="grip_y" kp="2000" ctrllimited="true" ctrlrange="-0.4 0.4"/>
    <position name="grip_z" joint="grip_z" kp="2000" ctrllimited="true" ctrlrange="0.005 0.3"/>
  </actuator>
</mujoco>
