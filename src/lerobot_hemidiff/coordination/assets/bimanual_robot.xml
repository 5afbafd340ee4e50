<mujoco model="gym_bimanual_arms">
  <compiler angle="radian" boundmass="1e-06" boundinertia="1e-09"/>

  <option impratio="10" cone="elliptic"/>

  <default>
    <default class="left/main">
      <default class="left/vx300s">
        <joint actuatorfrcrange="-35 35"/>
      </default>
      <default class="left/waist">
        <joint limited="true" range="-3.14158 3.14158" damping="0.1"/>
        <general ctrlrange="-3.14158 3.14158" biastype="affine" gainprm="43" biasprm="0 -43"/>
      </default>
      <default class="left/shoulder">
        <joint limited="true" range="-1.85005 1.25664" actuatorfrcrange="-144 144" armature="0.01" damping="20" frictionloss="0.1"/>
        <general ctrlrange="-1.85005 1.25664" biastype="affine" gainprm="265" biasprm="0 -265"/>
      </default>
      <default class="left/elbow">
        <joint limited="true" range="-1.76278 1.6057" actuatorfrcrange="-59 59" armature="0.01" damping="18.49" frictionloss="0.1"/>
        <general ctrlrange="-1.76278 1.6057" biastype="affine" gainprm="227" biasprm="0 -227"/>
      </default>
      <default class="left/forearm_roll">
        <joint limited="true" range="-3.14158 3.14158" actuatorfrcrange="-22 22" armature="0.01" damping="0.1"/>
        <general ctrlrange="-3.14158 3.14158" biastype="affine" gainprm="78" biasprm="0 -78"/>
      </default>
      <default class="left/wrist_angle">
        <joint limited="true" range="-1.8675 2.23402" armature="1" damping="0.1"/>
        <general ctrlrange="-1.8675 2.23402" biastype="affine" gainprm="37" biasprm="0 -37"/>
      </default>
      <default class="left/wrist_rotate">
        <joint limited="true" range="-3.14158 3.14158" armature="1" damping="0.1"/>
        <general ctrlrange="-3.14158 3.14158" biastype="affine" gainprm="10.4" biasprm="0 -10.4"/>
      </default>
      <default class="left/visual">
        <geom type="mesh" contype="0" conaffinity="0" group="1" density="0" material="black"/>
      </default>
      <default class="left/collision">
        <geom type="mesh"/>
      </default>
      <default class="left/finger_collision">
        <geom condim="4" solref="0.01" solimp="2 1 0.01"/>
      </default>
      <default class="left/sphere_collision">
        <geom size="0.0006 0 0" rgba="1 0 0 1"/>
      </default>
      <default class="left/gripper/main">
        <default class="left/gripper/left_finger">
          <joint type="slide" range="0 0.041" armature="0.243" damping="40"/>
        </default>
        <default class="left/gripper/right_finger">
          <joint type="slide" range="0 0.041" armature="0.243" damping="40"/>
        </default>
        <default class="left/gripper/finger">
          <joint type="slide" armature="0.243" damping="40"/>
          <general ctrlrange="0.002 0.037" biastype="affine" gainprm="2000" biasprm="0 -2000 -124"/>
        </default>
        <default class="left/gripper/visual">
          <geom type="mesh" contype="0" conaffinity="0" group="1" density="0" material="black"/>
        </default>
        <default class="left/gripper/collision">
          <geom type="mesh"/>
        </default>
        <default class="left/gripper/finger_collision">
          <geom condim="4" solref="0.01" solimp="2 1 0.01"/>
        </default>
        <default class="left/gripper/sphere_collision">
          <geom size="0.0006 0 0" rgba="1 0 0 1"/>
        </default>
      </default>
    </default>
    <default class="right/main">
      <default class="right/vx300s">
        <joint actuatorfrcrange="-35 35"/>
      </default>
      <default class="right/waist">
        <joint limited="true" range="-3.14158 3.14158" damping="0.1"/>
        <general ctrlrange="-3.14158 3.14158" biastype="affine" gainprm="43" biasprm="0 -43"/>
      </default>
      <default class="right/shoulder">
        <joint limited="true" range="-1.85005 1.25664" actuatorfrcrange="-144 144" armature="0.01" damping="20" frictionloss="0.1"/>
        <general ctrlrange="-1.85005 1.25664" biastype="affine" gainprm="265" biasprm="0 -265"/>
      </default>
      <default class="right/elbow">
        <joint limited="true" range="-1.76278 1.6057" actuatorfrcrange="-59 59" armature="0.01" damping="18.49" frictionloss="0.1"/>
        <general ctrlrange="-1.76278 1.6057" biastype="affine" gainprm="227" biasprm="0 -227"/>
      </default>
      <default class="right/forearm_roll">
        <joint limited="true" range="-3.14158 3.14158" actuatorfrcrange="-22 22" armature="0.01" damping="0.1"/>
        <general ctrlrange="-3.14158 3.14158" biastype="affine" gainprm="78" biasprm="0 -78"/>
      </default>
      <default class="right/wrist_angle">
        <joint limited="true" range="-1.8675 2.23402" armature="1" damping="0.1"/>
        <general ctrlrange="-1.8675 2.23402" biastype="affine" gainprm="37" biasprm="0 -37"/>
      </default>
      <default class="right/wrist_rotate">
        <joint limited="true" range="-3.14158 3.14158" armature="1" damping="0.1"/>
        <general ctrlrange="-3.14158 3.14158" biastype="affine" gainprm="10.4" biasprm="0 -10.4"/>
      </default>
      <default class="right/visual">
        <geom type="mesh" contype="0" conaffinity="0" group="1" density="0" material="black"/>
      </default>
      <default class="right/collision">
        <geom type="mesh"/>
      </default>
      <default class="right/finger_collision">
        <geom condim="4" solref="0.01" solimp="2 1 0.01"/>
      </default>
      <default class="right/sphere_collision">
        <geom size="0.0006 0 0" rgba="1 0 0 1"/>
      </default>
      <default class="right/gripper/main">
        <default class="right/gripper/left_finger">
          <joint type="slide" range="0 0.041" armature="0.243" damping="40"/>
        </default>
        <default class="right/gripper/right_finger">
          <joint type="slide" range="0 0.041" armature="0.243" damping="40"/>
        </default>
        <default class="right/gripper/finger">
          <joint type="slide" armature="0.243" damping="40"/>
          <general ctrlrange="0.002 0.037" biastype="affine" gainprm="2000" biasprm="0 -2000 -124"/>
        </default>
        <default class="right/gripper/visual">
          <geom type="mesh" contype="0" conaffinity="0" group="1" density="0" material="black"/>
        </default>
        <default class="right/gripper/collision">
          <geom type="mesh"/>
        </default>
        <default class="right/gripper/finger_collision">
          <geom condim="4" solref="0.01" solimp="2 1 0.01"/>
        </default>
        <default class="right/gripper/sphere_collision">
          <geom size="0.0006 0 0" rgba="1 0 0 1"/>
        </default>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="left/arm_mount" pos="-0.469 0 0">
      <inertial pos="-0.0534774 -0.000562575 0.0205961" quat="-0.00292324 0.712517 0.00480387 0.701633" mass="3" diaginertia="0.0071633 0.00602451 0.00169819"/>
      <body name="left/shoulder_link" pos="0 0 0.079" gravcomp="1">
        <inertial pos="0.000259233 -3.3552e-06 0.0116129" quat="-0.476119 0.476083 0.52279 0.522826" mass="2" diaginertia="0.00120156 0.00113744 0.0009388"/>
        <joint name="left/waist" class="left/waist" pos="0 0 0" axis="0 0 1" armature="0.05" damping="2" frictionloss="0.5"/>
        <body name="left/upper_arm_link" pos="0 0 0.04805" gravcomp="1">
          <inertial pos="0.0206949 4e-10 0.226459" quat="0 0.0728458 0 0.997343" mass="2" diaginertia="0.00911338 0.008925 0.000759317"/>
          <joint name="left/shoulder" class="left/shoulder" pos="0 0 0" axis="0 1 0" armature="0.05" damping="2" frictionloss="0.5"/>
          <body name="left/upper_forearm_link" pos="0.05955 0 0.3" gravcomp="1">
            <inertial pos="0.105723 0 0" quat="-0.000621631 0.704724 0.0105292 0.709403" mass="2" diaginertia="0.00144107 0.00134228 0.000152047"/>
            <joint name="left/elbow" class="left/elbow" pos="0 0 0" axis="0 1 0" armature="0.05" damping="2" frictionloss="0.5"/>
            <body name="left/lower_forearm_link" pos="0.2 0 0" gravcomp="1">
              <inertial pos="0.0513477 0.00680462 0" quat="-0.702604 -0.0796724 -0.702604 0.0796724" mass="2" diaginertia="0.0005911 0.000546493 0.000155707"/>
              <joint name="left/forearm_roll" class="left/forearm_roll" pos="0 0 0" axis="1 0 0" armature="0.05" damping="2" frictionloss="0.5"/>
              <body name="left/wrist_link" pos="0.1 0 0" gravcomp="1">
                <inertial pos="0.046743 -7.6652e-06 0.010565" quat="-0.00100191 0.544586 0.0026583 0.8387" mass="1.5" diaginertia="5.45707e-05 4.63101e-05 4.32692e-05"/>
                <joint name="left/wrist_angle" class="left/wrist_angle" pos="0 0 0" axis="0 1 0" armature="0.05" damping="2" frictionloss="0.5"/>
                <body name="left/gripper_link" pos="0.069744 0 0" gravcomp="1">
                  <joint name="left/wrist_rotate" class="left/wrist_rotate" pos="0 0 0" axis="1 0 0" armature="0.05" damping="2" frictionloss="0.5"/>
                  <site name="left/tcp" pos="0.135 0 0" group="3" rgba="1 0 0 0.5"/>
                  <body name="left/hand" pos="0.035 0 0" quat="0.500398 -0.499602 0.5 -0.5" gravcomp="1">
                    <inertial pos="0.000182154 -0.0341589 -0.0106026" quat="0.435286 0.557074 -0.551539 0.442718" mass="0.42158" diaginertia="0.00110438 0.000790537 0.000469727"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="right/arm_mount" pos="0.469 0 0" quat="0 0 0 1">
      <inertial pos="-0.0534774 -0.000562575 0.0205961" quat="-0.00292324 0.712517 0.00480387 0.701633" mass="3" diaginertia="0.0071633 0.00602451 0.00169819"/>
      <body name="right/shoulder_link" pos="0 0 0.079" gravcomp="1">
        <inertial pos="0.000259233 -3.3552e-06 0.0116129" quat="-0.476119 0.476083 0.52279 0.522826" mass="2" diaginertia="0.00120156 0.00113744 0.0009388"/>
        <joint name="right/waist" class="right/waist" pos="0 0 0" axis="0 0 1" armature="0.05" damping="2" frictionloss="0.5"/>
        <body name="right/upper_arm_link" pos="0 0 0.04805" gravcomp="1">
          <inertial pos="0.0206949 4e-10 0.226459" quat="0 0.0728458 0 0.997343" mass="2" diaginertia="0.00911338 0.008925 0.000759317"/>
          <joint name="right/shoulder" class="right/shoulder" pos="0 0 0" axis="0 1 0" armature="0.05" damping="2" frictionloss="0.5"/>
          <body name="right/upper_forearm_link" pos="0.05955 0 0.3" gravcomp="1">
            <inertial pos="0.105723 0 0" quat="-0.000621631 0.704724 0.0105292 0.709403" mass="2" diaginertia="0.00144107 0.00134228 0.000152047"/>
            <joint name="right/elbow" class="right/elbow" pos="0 0 0" axis="0 1 0" armature="0.05" damping="2" frictionloss="0.5"/>
            <body name="right/lower_forearm_link" pos="0.2 0 0" gravcomp="1">
              <inertial pos="0.0513477 0.00680462 0" quat="-0.702604 -0.0796724 -0.702604 0.0796724" mass="2" diaginertia="0.0005911 0.000546493 0.000155707"/>
              <joint name="right/forearm_roll" class="right/forearm_roll" pos="0 0 0" axis="1 0 0" armature="0.05" damping="2" frictionloss="0.5"/>
              <body name="right/wrist_link" pos="0.1 0 0" gravcomp="1">
                <inertial pos="0.046743 -7.6652e-06 0.010565" quat="-0.00100191 0.544586 0.0026583 0.8387" mass="1.5" diaginertia="5.45707e-05 4.63101e-05 4.32692e-05"/>
                <joint name="right/wrist_angle" class="right/wrist_angle" pos="0 0 0" axis="0 1 0" armature="0.05" damping="2" frictionloss="0.5"/>
                <body name="right/gripper_link" pos="0.069744 0 0" gravcomp="1">
                  <joint name="right/wrist_rotate" class="right/wrist_rotate" pos="0 0 0" axis="1 0 0" armature="0.05" damping="2" frictionloss="0.5"/>
                  <site name="right/tcp" pos="0.135 0 0" group="3" rgba="1 0 0 0.5"/>
                  <body name="right/hand" pos="0.035 0 0" quat="0.500398 -0.499602 0.5 -0.5" gravcomp="1">
                    <inertial pos="0.000182154 -0.0341589 -0.0106026" quat="0.435286 0.557074 -0.551539 0.442718" mass="0.42158" diaginertia="0.00110438 0.000790537 0.000469727"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
