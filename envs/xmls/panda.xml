<!--
Franka Emika Panda (7-DoF arm + Franka hand) for ToolHit-v0.

Kinematic chain, joint limits and link masses follow the Panda model shipped with
gymnasium-robotics (envs/assets/kitchen_franka/franka_assets/chain.xml, itself from
github.com/vikashplus/franka, Apache-2.0); meshes are read from that installed package at
load time (`meshdir` is set by envs/scene.py), nothing is downloaded.

Changes for ToolHit:
  * joint-space PD position actuators with menagerie's gains (kp 4500/2000, kv 450/200) and
    Franka torque limits (87 / 12 N m), and gravity compensation on the arm links, so that a
    differential-IK target is tracked within one 50 ms control step;
  * box finger pads (inner faces meet at the hand axis when closed) so a grasped tool is held by
    several contact points through friction and can still slip or drop;
  * each finger pushes with at most 70 N (Franka hand continuous force);
  * visual meshes in geom group 1, convex collision meshes in group 2 (see docs/env.md, rendering).
-->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>

  <asset>
    <mesh name="link0_col" file="collision/link0.stl"/>
    <mesh name="link1_col" file="collision/link1.stl"/>
    <mesh name="link2_col" file="collision/link2.stl"/>
    <mesh name="link3_col" file="collision/link3.stl"/>
    <mesh name="link4_col" file="collision/link4.stl"/>
    <mesh name="link5_col" file="collision/link5.stl"/>
    <mesh name="link6_col" file="collision/link6.stl"/>
    <mesh name="link7_col" file="collision/link7.stl"/>
    <mesh name="hand_col" file="collision/hand.stl"/>
    <mesh name="link0_viz" file="visual/link0.stl"/>
    <mesh name="link1_viz" file="visual/link1.stl"/>
    <mesh name="link2_viz" file="visual/link2.stl"/>
    <mesh name="link3_viz" file="visual/link3.stl"/>
    <mesh name="link4_viz" file="visual/link4.stl"/>
    <mesh name="link5_viz" file="visual/link5.stl"/>
    <mesh name="link6_viz" file="visual/link6.stl"/>
    <mesh name="link7_viz" file="visual/link7.stl"/>
    <mesh name="hand_viz" file="visual/hand.stl"/>
    <mesh name="finger_viz" file="collision/finger.stl" scale="1.75 1.0 1.75"/>
    <material name="panda_white" rgba="0.95 0.95 0.93 1"/>
    <material name="panda_grey" rgba="0.62 0.64 0.68 1"/>
    <material name="panda_dark" rgba="0.25 0.25 0.27 1"/>
  </asset>

  <default>
    <default class="panda">
      <joint pos="0 0 0" axis="0 0 1" damping="1" armature="0.1"/>
      <general dyntype="none" biastype="affine" gainprm="4500" biasprm="0 -4500 -450" forcerange="-87 87"/>
      <default class="panda_viz">
        <geom type="mesh" contype="0" conaffinity="0" group="1" material="panda_white" mass="0"/>
      </default>
      <default class="panda_col">
        <!-- the arm collides only with the world (table, target: contype/conaffinity 3), not with itself or the tool -->
        <geom type="mesh" contype="2" conaffinity="0" group="2" material="panda_grey"/>
      </default>
      <default class="panda_forearm">
        <general gainprm="2000" biasprm="0 -2000 -200" forcerange="-12 12"/>
      </default>
      <default class="panda_finger">
        <joint type="slide" axis="0 1 0" range="0 0.04" damping="20" armature="0.05"/>
        <general gainprm="5000" biasprm="0 -5000 -60" forcerange="-70 70" ctrlrange="0 0.04"/>
        <geom type="box" contype="1" conaffinity="1" group="2" material="panda_dark" condim="4"
              friction="1.5 0.02 0.0001" solref="0.004 1" solimp="0.95 0.99 0.001" priority="1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="link0" childclass="panda">
      <geom class="panda_viz" mesh="link0_viz"/>
      <geom class="panda_col" mesh="link0_col" mass="2.91242"/>
      <body name="link1" pos="0 0 0.333" gravcomp="1">
        <joint name="joint1" range="-2.8973 2.8973"/>
        <geom class="panda_viz" mesh="link1_viz"/>
        <geom class="panda_col" mesh="link1_col" mass="2.7063"/>
        <body name="link2" quat="0.707107 -0.707107 0 0" gravcomp="1">
          <joint name="joint2" range="-1.7628 1.7628"/>
          <geom class="panda_viz" mesh="link2_viz"/>
          <geom class="panda_col" mesh="link2_col" mass="2.73046"/>
          <body name="link3" pos="0 -0.316 0" quat="0.707107 0.707107 0 0" gravcomp="1">
            <joint name="joint3" range="-2.8973 2.8973"/>
            <geom class="panda_viz" mesh="link3_viz"/>
            <geom class="panda_col" mesh="link3_col" mass="2.04104"/>
            <body name="link4" pos="0.0825 0 0" quat="0.707107 0.707107 0 0" gravcomp="1">
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <geom class="panda_viz" mesh="link4_viz"/>
              <geom class="panda_col" mesh="link4_col" mass="2.08129"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="0.707107 -0.707107 0 0" gravcomp="1">
                <joint name="joint5" range="-2.8973 2.8973"/>
                <geom class="panda_viz" mesh="link5_viz"/>
                <geom class="panda_col" mesh="link5_col" mass="3.00049"/>
                <body name="link6" euler="1.57 0 1.57" gravcomp="1">
                  <joint name="joint6" range="-1.6573 2.1127"/>
                  <geom class="panda_viz" mesh="link6_viz"/>
                  <geom class="panda_col" mesh="link6_col" mass="1.3235"/>
                  <body name="link7" pos="0.088 0 0" euler="1.57 0 0.7854" gravcomp="1">
                    <joint name="joint7" range="-2.8973 2.8973"/>
                    <geom class="panda_viz" mesh="link7_viz"/>
                    <geom class="panda_col" mesh="link7_col" mass="0.2"/>
                    <geom class="panda_viz" mesh="hand_viz" pos="0 0 0.107" quat="0.92388 0 0 -0.382683"/>
                    <geom class="panda_col" mesh="hand_col" pos="0 0 0.107" quat="0.92388 0 0 -0.382683" mass="0.81909"/>
                    <!-- tool centre point between the finger pads: z out of the hand, y along the
                         finger closing axis -->
                    <site name="grip" pos="0 0 0.2104" euler="0 0 -0.785398" size="0.006" group="5"/>
                    <body name="left_finger" pos="0 0 0.1654" quat="0.92388 0 0 -0.382683" gravcomp="1">
                      <inertial pos="0 0.0119 0.0434" mass="0.0927" diaginertia="6.57e-05 6.10e-05 1.10e-05"/>
                      <joint name="finger_joint1" class="panda_finger"/>
                      <geom class="panda_viz" mesh="finger_viz"/>
                      <geom class="panda_finger" name="left_pad" size="0.0095 0.004 0.0125" pos="0 0.004 0.045"/>
                      <geom class="panda_finger" name="left_base" size="0.0185 0.0090 0.0175" pos="0 0.017 0.015"/>
                    </body>
                    <body name="right_finger" pos="0 0 0.1654" quat="0.92388 0 0 -0.382683" gravcomp="1">
                      <inertial pos="0 -0.0119 0.0434" mass="0.0927" diaginertia="6.57e-05 6.10e-05 1.10e-05"/>
                      <joint name="finger_joint2" class="panda_finger" axis="0 -1 0"/>
                      <geom class="panda_viz" mesh="finger_viz" quat="0 0 0 1"/>
                      <geom class="panda_finger" name="right_pad" size="0.0095 0.004 0.0125" pos="0 -0.004 0.045"/>
                      <geom class="panda_finger" name="right_base" size="0.0185 0.0090 0.0175" pos="0 -0.017 0.015"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general class="panda" name="actuator1" joint="joint1" ctrlrange="-2.8973 2.8973"/>
    <general class="panda" name="actuator2" joint="joint2" ctrlrange="-1.7628 1.7628"/>
    <general class="panda" name="actuator3" joint="joint3" ctrlrange="-2.8973 2.8973"/>
    <general class="panda" name="actuator4" joint="joint4" ctrlrange="-3.0718 -0.0698"/>
    <general class="panda_forearm" name="actuator5" joint="joint5" ctrlrange="-2.8973 2.8973"/>
    <general class="panda_forearm" name="actuator6" joint="joint6" ctrlrange="-1.6573 2.1127"/>
    <general class="panda_forearm" name="actuator7" joint="joint7" ctrlrange="-2.8973 2.8973"/>
    <general class="panda_finger" name="finger1" joint="finger_joint1"/>
    <general class="panda_finger" name="finger2" joint="finger_joint2"/>
  </actuator>
</mujoco>
