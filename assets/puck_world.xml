<!-- The puck world: a table, a top-down orthographic depth camera and lights.
     sim/scene.py sizes the table and camera to the workspace and adds the pucks from puck.xml. -->
<mujoco model="puck_world">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10">
    <flag multiccd="enable"/>
  </option>
  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0" numslices="64"/>
    <map znear="0.01" zfar="10"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.55 0.45 0.35" rgb2="0.5 0.4 0.3"/>
    <material name="table" texture="grid" texrepeat="4 4"/>
    <material name="floor" rgba="0.2 0.22 0.25 1"/>
  </asset>
  <worldbody>
    <light name="top" pos="0 0 2.5" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 0.1" pos="0 0 -0.75" material="floor"/>
    <!-- size and pos are set from the workspace; the top face is at the table height -->
    <body name="table">
      <geom name="table_top" type="box" size="0.5 0.5 0.375" pos="0 0 -0.375" material="table"
            friction="1 0.005 0.0001"/>
    </body>
    <!-- looks along -z; image rows run along -y, columns along +x -->
    <camera name="overhead" mode="fixed" projection="orthographic" fovy="0.448" pos="0 0 1"/>
  </worldbody>
</mujoco>
