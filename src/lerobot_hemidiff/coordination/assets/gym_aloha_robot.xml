<mujoco model="MuJoCo Model">
  <compiler angle="radian" boundmass="1e-06" boundinertia="1e-09"/>

  <visual>
    <headlight ambient="0.4 0.4 0.4"/>
    <map force="0.1" fogstart="1.5" fogend="5" znear="0.1"/>
  </visual>

  <worldbody>
    <body name="table" pos="0 0.6 0"/>
    <body name="midair" pos="0 0.6 0.2">
      <site name="midair" pos="0 0 0" size="0.01" rgba="1 0 0 0"/>
    </body>
    <body name="vx300s_left" pos="-0.469 0.5 0">
      <body name="vx300s_left/shoulder_link" pos="0 0 0.079">
        <inertial pos="0.000259233 -3.3552e-06 0.0116129" quat="-0.476119 0.476083 0.52279 0.522826" mass="0.798614" diaginertia="0.00120156 0.00113744 0.0009388"/>
        <joint name="vx300s_left/waist" pos="0 0 0" axis="0 0 1" limited="true" range="-3.14158 3.14158" frictionloss="50"/>
        <body name="vx300s_left/upper_arm_link" pos="0 0 0.04805">
          <inertial pos="0.0206949 4e-10 0.226459" quat="0 0.0728458 0 0.997343" mass="0.792592" diaginertia="0.00911338 0.008925 0.000759317"/>
          <joint name="vx300s_left/shoulder" pos="0 0 0" axis="0 1 0" limited="true" range="-1.85005 1.25664" frictionloss="60"/>
          <body name="vx300s_left/upper_forearm_link" pos="0.05955 0 0.3">
            <inertial pos="0.105723 0 0" quat="-0.000621631 0.704724 0.0105292 0.709403" mass="0.322228" diaginertia="0.00144107 0.00134228 0.000152047"/>
            <joint name="vx300s_left/elbow" pos="0 0 0" axis="0 1 0" limited="true" range="-1.76278 1.6057" frictionloss="60"/>
            <body name="vx300s_left/lower_forearm_link" pos="0.2 0 0">
              <inertial pos="0.0513477 0.00680462 0" quat="-0.702604 -0.0796724 -0.702604 0.0796724" mass="0.414823" diaginertia="0.0005911 0.000546493 0.000155707"/>
              <joint name="vx300s_left/forearm_roll" pos="0 0 0" axis="1 0 0" limited="true" range="-3.14158 3.14158" frictionloss="30"/>
              <body name="vx300s_left/wrist_link" pos="0.1 0 0">
                <inertial pos="0.046743 -7.6652e-06 0.010565" quat="-0.00100191 0.544586 0.0026583 0.8387" mass="0.115395" diaginertia="5.45707e-05 4.63101e-05 4.32692e-05"/>
                <joint name="vx300s_left/wrist_angle" pos="0 0 0" axis="0 1 0" limited="true" range="-1.8675 2.23402" frictionloss="30"/>
                <body name="vx300s_left/gripper_link" pos="0.069744 0 0">
                  <inertial pos="0.0395662 -2.56311e-07 0.00400649" quat="0.62033 0.619916 -0.339682 0.339869" mass="0.251652" diaginertia="0.000689546 0.000650316 0.000468142"/>
                  <joint name="vx300s_left/wrist_rotate" pos="0 0 0" axis="1 0 0" limited="true" range="-3.14158 3.14158" frictionloss="30"/>
                  <site name="cali_left_site1" pos="0.15 0 0" size="0.003 0.003 0.03" type="box" rgba="0 0 1 0"/>
                  <site name="cali_left_site2" pos="0.15 0 0" size="0.003 0.03 0.003" type="box" rgba="0 0 1 0"/>
                  <site name="cali_left_site3" pos="0.15 0 0" size="0.03 0.003 0.003" type="box" rgba="0 0 1 0"/>
                  <body name="vx300s_left/camera_focus" pos="0.15 0 0.01">
                    <site name="left_cam_focus" pos="0 0 0" size="0.01" rgba="0 0 1 0"/>
                  </body>
                  <body name="vx300s_left/gripper_prop_link" pos="0.0485 0 0">
                    <inertial pos="0.002378 2.85e-08 0" quat="0 0 0.897698 0.440611" mass="0.008009" diaginertia="4.2979e-06 2.8868e-06 1.5314e-06"/>
                  </body>
                  <body name="vx300s_left/left_finger_link" pos="0.0687 0 0">
                    <inertial pos="0.017344 -0.0060692 0" quat="0.449364 0.449364 -0.54596 -0.54596" mass="0.034796" diaginertia="2.48003e-05 1.417e-05 1.20797e-05"/>
                    <joint name="vx300s_left/left_finger" pos="0 0 0" axis="0 1 0" type="slide" limited="true" range="0.021 0.057" frictionloss="30"/>
                  </body>
                  <body name="vx300s_left/right_finger_link" pos="0.0687 0 0">
                    <inertial pos="0.017344 0.0060692 0" quat="0.44937 -0.44937 0.545955 -0.545955" mass="0.034796" diaginertia="2.48002e-05 1.417e-05 1.20798e-05"/>
                    <joint name="vx300s_left/right_finger" pos="0 0 0" axis="0 1 0" type="slide" limited="true" range="-0.057 -0.021" frictionloss="30"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="vx300s_right" pos="0.469 0.5 0" quat="-3.67321e-06 0 0 1">
      <body name="vx300s_right/shoulder_link" pos="0 0 0.079">
        <inertial pos="0.000259233 -3.3552e-06 0.0116129" quat="-0.476119 0.476083 0.52279 0.522826" mass="0.798614" diaginertia="0.00120156 0.00113744 0.0009388"/>
        <joint name="vx300s_right/waist" pos="0 0 0" axis="0 0 1" limited="true" range="-3.14158 3.14158" frictionloss="50"/>
        <body name="vx300s_right/upper_arm_link" pos="0 0 0.04805">
          <inertial pos="0.0206949 4e-10 0.226459" quat="0 0.0728458 0 0.997343" mass="0.792592" diaginertia="0.00911338 0.008925 0.000759317"/>
          <joint name="vx300s_right/shoulder" pos="0 0 0" axis="0 1 0" limited="true" range="-1.85005 1.25664" frictionloss="60"/>
          <body name="vx300s_right/upper_forearm_link" pos="0.05955 0 0.3">
            <inertial pos="0.105723 0 0" quat="-0.000621631 0.704724 0.0105292 0.709403" mass="0.322228" diaginertia="0.00144107 0.00134228 0.000152047"/>
            <joint name="vx300s_right/elbow" pos="0 0 0" axis="0 1 0" limited="true" range="-1.76278 1.6057" frictionloss="60"/>
            <body name="vx300s_right/lower_forearm_link" pos="0.2 0 0">
              <inertial pos="0.0513477 0.00680462 0" quat="-0.702604 -0.0796724 -0.702604 0.0796724" mass="0.414823" diaginertia="0.0005911 0.000546493 0.000155707"/>
              <joint name="vx300s_right/forearm_roll" pos="0 0 0" axis="1 0 0" limited="true" range="-3.14158 3.14158" frictionloss="30"/>
              <body name="vx300s_right/wrist_link" pos="0.1 0 0">
                <inertial pos="0.046743 -7.6652e-06 0.010565" quat="-0.00100191 0.544586 0.0026583 0.8387" mass="0.115395" diaginertia="5.45707e-05 4.63101e-05 4.32692e-05"/>
                <joint name="vx300s_right/wrist_angle" pos="0 0 0" axis="0 1 0" limited="true" range="-1.8675 2.23402" frictionloss="30"/>
                <body name="vx300s_right/gripper_link" pos="0.069744 0 0">
                  <inertial pos="0.0395662 -2.56311e-07 0.00400649" quat="0.62033 0.619916 -0.339682 0.339869" mass="0.251652" diaginertia="0.000689546 0.000650316 0.000468142"/>
                  <joint name="vx300s_right/wrist_rotate" pos="0 0 0" axis="1 0 0" limited="true" range="-3.14158 3.14158" frictionloss="30"/>
                  <site name="cali_right_site1" pos="0.15 0 0" size="0.003 0.003 0.03" type="box" rgba="0 0 1 0"/>
                  <site name="cali_right_site2" pos="0.15 0 0" size="0.003 0.03 0.003" type="box" rgba="0 0 1 0"/>
                  <site name="cali_right_site3" pos="0.15 0 0" size="0.03 0.003 0.003" type="box" rgba="0 0 1 0"/>
                  <body name="vx300s_right/camera_focus" pos="0.15 0 0.01">
                    <site name="right_cam_focus" pos="0 0 0" size="0.01" rgba="0 0 1 0"/>
                  </body>
                  <body name="vx300s_right/gripper_prop_link" pos="0.0485 0 0">
                    <inertial pos="0.002378 2.85e-08 0" quat="0 0 0.897698 0.440611" mass="0.008009" diaginertia="4.2979e-06 2.8868e-06 1.5314e-06"/>
                  </body>
                  <body name="vx300s_right/left_finger_link" pos="0.0687 0 0">
                    <inertial pos="0.017344 -0.0060692 0" quat="0.449364 0.449364 -0.54596 -0.54596" mass="0.034796" diaginertia="2.48003e-05 1.417e-05 1.20797e-05"/>
                    <joint name="vx300s_right/left_finger" pos="0 0 0" axis="0 1 0" type="slide" limited="true" range="0.021 0.057" frictionloss="30"/>
                  </body>
                  <body name="vx300s_right/right_finger_link" pos="0.0687 0 0">
                    <inertial pos="0.017344 0.0060692 0" quat="0.44937 -0.44937 0.545955 -0.545955" mass="0.034796" diaginertia="2.48002e-05 1.417e-05 1.20798e-05"/>
                    <joint name="vx300s_right/right_finger" pos="0 0 0" axis="0 1 0" type="slide" limited="true" range="-0.057 -0.021" frictionloss="30"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="box" pos="0.2 0.5 0.05">
      <inertial pos="0 0 0" mass="0.05" diaginertia="0.002 0.002 0.002"/>
      <joint name="red_box_joint" type="free" frictionloss="0.01"/>
    </body>
  </worldbody>
</mujoco>
