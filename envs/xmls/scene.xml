<!--
ToolHit scene: a Panda on a table, a target cube (mocap, so its pose is part of mjData and is
sampled at reset), and an agentview camera in front of the robot (robomimic's naming). The tool is
added by envs/scene.py from the data in envs/tools.py.
World frame: x forward from the robot base, y left, z up; the table top is z = 0.
-->
<mujoco model="toolhit">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="5"/>
  <visual>
    <global offwidth="640" offheight="640"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>
  <asset>
    <material name="table" rgba="0.55 0.42 0.30 1"/>
    <material name="floor" rgba="0.30 0.32 0.35 1"/>
    <material name="cube" rgba="0.85 0.12 0.12 1"/>
  </asset>

  <include file="panda.xml"/>

  <worldbody>
    <light name="top" pos="0.5 0 1.6" dir="0 0 -1" directional="true" castshadow="false" diffuse="0.5 0.5 0.5"/>
    <geom name="floor" type="plane" size="2 2 0.05" pos="0 0 -0.75" material="floor" contype="0" conaffinity="0"/>
    <geom name="table" type="box" size="0.55 0.7 0.02" pos="0.45 0 -0.02" material="table"
          contype="3" conaffinity="3" friction="0.8 0.005 0.0001"/>
    <body name="target" mocap="true" pos="0.55 0 0.025">
      <geom name="target_cube" type="box" size="0.025 0.025 0.025" material="cube"
            contype="3" conaffinity="3" friction="0.8 0.005 0.0001"/>
    </body>
    <camera name="agentview" pos="1.0 0 0.7" xyaxes="0 1 0 -0.758 0 0.652" fovy="45"/>
  </worldbody>
</mujoco>
