<!-- jsrl's compact mobile manipulator for franka_close_drawer (jsrl/envs/franka_drawer.py states
     every number and its source). A box base moved by world-axis slide x, slide y and a yaw hinge
     (no floor contact, no z joint); on it a 7-DoF Panda-like arm built from Franka's published
     kinematic (modified DH) parameters, with capsule links and a two-finger slide gripper; a static
     cabinet with one drawer on a slide joint (q = opening, 0 = closed); a red visual-only
     forbidden rectangle on the floor. All actuators are position servos; the task integrates
     velocity commands into their targets.

     Contacts: only the robot's "robot_col" capsules (fingers, hand, wrist link 7, forearm link 5:
     contype 2, conaffinity 0) against the drawer's "drawer_col" geoms (front panel box and handle
     capsule: contype 0, conaffinity 2); no self-collision, no box-box pair, no floor contact;
     frictionless (condim 1). Every other geom is visual (contype = conaffinity = 0). -->
<mujoco model="jsrl_franka_drawer">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" solver="Newton" iterations="10" ls_iterations="10"/>

  <default>
    <geom contype="0" conaffinity="0" condim="1" density="0" rgba="0.9 0.9 0.9 1"/>
    <default class="robot_col">
      <geom contype="2" conaffinity="0" condim="1"/>
    </default>
    <default class="drawer_col">
      <geom contype="0" conaffinity="2" condim="1" rgba="0.55 0.35 0.2 1"/>
    </default>
    <default class="arm">
      <joint type="hinge" axis="0 0 1" armature="0.1" damping="1"/>
    </default>
    <default class="finger">
      <joint type="slide" range="0 0.04" armature="0.05" damping="1"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="4 4 0.05" rgba="0.8 0.8 0.8 1"/>
    <!-- Forbidden region: x in [-1.1, -0.6], y in [-0.8, 0.05] (visual only). -->
    <geom name="forbidden" type="box" pos="-0.85 -0.375 0.001" size="0.25 0.425 0.001" rgba="1 0 0 0.6"/>

    <!-- Mobile base: 0.5 x 0.4 x 0.3 m box, 20 kg; q = (x, y, yaw) of its centre in the world. -->
    <body name="base" pos="0 0 0.15">
      <joint name="base_x" type="slide" axis="1 0 0"/>
      <joint name="base_y" type="slide" axis="0 1 0"/>
      <joint name="base_yaw" type="hinge" axis="0 0 1"/>
      <geom name="base" type="box" size="0.25 0.2 0.15" mass="20" rgba="0.3 0.3 0.35 1"/>

      <!-- Panda link0 on the base's top face, 0.12 m ahead of its centre. -->
      <body name="link0" pos="0.12 0 0.15">
        <geom type="capsule" fromto="0 0 0 0 0 0.2" size="0.06" mass="2"/>
        <!-- Franka's modified-DH chain, frame i = RotX(alpha_i) TransX(a_i) RotZ(q_i) TransZ(d_i), written
             with every link frame parallel to the world at q = 0 (no body rotations: see franka_drawer.py,
             "Physics step"): body pos = the DH offset at q = 0, joint axis = DH z_i at q = 0, i.e.
             z, y, z, -y, z, -y, -z for joints 1-7; the flange (hand) is 0.107 m along -z of link 7. -->
        <body name="link1" pos="0 0 0.333" gravcomp="1">
          <joint name="joint1" class="arm" range="-2.8973 2.8973"/>
          <geom type="capsule" fromto="0 0 -0.13 0 0 0" size="0.06" mass="4"/>
          <body name="link2" gravcomp="1">
            <joint name="joint2" class="arm" axis="0 1 0" range="-1.7628 1.7628"/>
            <geom type="capsule" fromto="0 0 0 0 0 0.19" size="0.06" mass="1"/>
            <body name="link3" pos="0 0 0.316" gravcomp="1">
              <joint name="joint3" class="arm" range="-2.8973 2.8973"/>
              <geom type="capsule" fromto="0 0 -0.12 0.0825 0 0" size="0.055" mass="3"/>
              <body name="link4" pos="0.0825 0 0" gravcomp="1">
                <joint name="joint4" class="arm" axis="0 -1 0" range="-3.0718 -0.0698"/>
                <geom type="capsule" fromto="0 0 0 -0.0825 0 0.12" size="0.055" mass="3"/>
                <body name="link5" pos="-0.0825 0 0.384" gravcomp="1">
                  <joint name="joint5" class="arm" range="-2.8973 2.8973"/>
                  <geom name="forearm" class="robot_col" type="capsule" fromto="0 0 -0.26 0 0 -0.03"
                        size="0.05" mass="1.5"/>
                  <body name="link6" gravcomp="1">
                    <joint name="joint6" class="arm" axis="0 -1 0" range="-0.0175 3.7525"/>
                    <geom type="capsule" fromto="0 0 0 0.088 0 0" size="0.05" mass="1.5"/>
                    <body name="link7" pos="0.088 0 0" gravcomp="1">
                      <joint name="joint7" class="arm" axis="0 0 -1" range="-2.8973 2.8973"/>
                      <geom name="wrist" class="robot_col" type="capsule" fromto="0 0 0.03 0 0 -0.06"
                            size="0.045" mass="0.7"/>
                      <!-- Hand on the flange, turned -45 deg about the flange axis as on the Panda (its
                           capsule and finger axes along (1, -1, 0)/sqrt 2); it points along -z. -->
                      <body name="hand" pos="0 0 -0.107" gravcomp="1">
                        <geom name="hand" class="robot_col" type="capsule"
                              fromto="-0.06363961 0.06363961 -0.03 0.06363961 -0.06363961 -0.03" size="0.03" mass="0.7"/>
                        <!-- Gripper centre: Franka's TCP, 0.1034 m from the flange. -->
                        <site name="grip" pos="0 0 -0.1034" size="0.01" rgba="0 1 0 1"/>
                        <body name="finger_left" pos="0 0 -0.0584" gravcomp="1">
                          <joint name="finger_left" class="finger" axis="0.70710678 -0.70710678 0"/>
                          <geom name="finger_left" class="robot_col" type="capsule"
                                fromto="0.00707107 -0.00707107 0 0.00707107 -0.00707107 -0.045" size="0.01" mass="0.05"/>
                        </body>
                        <body name="finger_right" pos="0 0 -0.0584" gravcomp="1">
                          <joint name="finger_right" class="finger" axis="-0.70710678 0.70710678 0"/>
                          <geom name="finger_right" class="robot_col" type="capsule"
                                fromto="-0.00707107 0.00707107 0 -0.00707107 0.00707107 -0.045" size="0.01" mass="0.05"/>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- Cabinet (static, visual): x in [0.5, 1.0], y in [-0.35, 0.35], z in [0, 0.9]. -->
    <body name="cabinet" pos="0.75 0 0.45">
      <geom name="cabinet" type="box" size="0.25 0.35 0.45" rgba="0.75 0.6 0.45 1"/>
    </body>
    <!-- Drawer: slide along -x (q = opening, m), 0 = closed ... 0.3 m open. Front panel
         x in [0.48, 0.50] (its face at x = 0.48 when closed), y in [-0.25, 0.25], z in [0.66, 0.84];
         handle capsule 4 cm in front of the face, at z = 0.75. -->
    <body name="drawer" pos="0.49 0 0.75">
      <joint name="drawer" type="slide" axis="-1 0 0" range="0 0.3" damping="20" frictionloss="2"/>
      <geom name="drawer_front" class="drawer_col" type="box" size="0.01 0.25 0.09" mass="1"/>
      <geom name="drawer_tray" type="box" pos="0.2 0 -0.03" size="0.19 0.23 0.05" mass="2"
            rgba="0.6 0.45 0.3 1"/>
      <geom name="handle" class="drawer_col" type="capsule" fromto="-0.05 -0.08 0 -0.05 0.08 0"
            size="0.012" mass="0.1" rgba="0.2 0.2 0.2 1"/>
      <geom type="capsule" fromto="-0.05 -0.07 0 -0.01 -0.07 0" size="0.006" rgba="0.2 0.2 0.2 1"/>
      <geom type="capsule" fromto="-0.05 0.07 0 -0.01 0.07 0" size="0.006" rgba="0.2 0.2 0.2 1"/>
      <site name="handle" pos="-0.05 0 0" size="0.01" rgba="0 0 1 1"/>
    </body>
  </worldbody>

  <actuator>
    <!-- Base servos: ctrl = target (x, y, yaw); ranges are the base's workspace. -->
    <position name="base_x" joint="base_x" kp="20000" kv="2000" ctrlrange="-2.5 1.0"/>
    <position name="base_y" joint="base_y" kp="20000" kv="2000" ctrlrange="-1.5 1.5"/>
    <position name="base_yaw" joint="base_yaw" kp="2000" kv="200" ctrlrange="-3.1416 3.1416"/>
    <!-- Arm servos: ctrl = target joint angle, ctrlrange = joint range. -->
    <position name="joint1" joint="joint1" kp="600" kv="60" ctrlrange="-2.8973 2.8973"/>
    <position name="joint2" joint="joint2" kp="600" kv="60" ctrlrange="-1.7628 1.7628"/>
    <position name="joint3" joint="joint3" kp="500" kv="50" ctrlrange="-2.8973 2.8973"/>
    <position name="joint4" joint="joint4" kp="500" kv="50" ctrlrange="-3.0718 -0.0698"/>
    <position name="joint5" joint="joint5" kp="200" kv="20" ctrlrange="-2.8973 2.8973"/>
    <position name="joint6" joint="joint6" kp="200" kv="20" ctrlrange="-0.0175 3.7525"/>
    <position name="joint7" joint="joint7" kp="100" kv="10" ctrlrange="-2.8973 2.8973"/>
    <position name="finger_left" joint="finger_left" kp="100" kv="5" ctrlrange="0 0.04"/>
    <position name="finger_right" joint="finger_right" kp="100" kv="5" ctrlrange="0 0.04"/>
  </actuator>
</mujoco>
