<!-- One puck: a cylinder on a free joint. sim/scene.py attaches a copy per puck and sets its
     radius at reset; the half-height is PUCK_HEIGHT / 2. -->
<mujoco model="puck">
  <worldbody>
    <body name="puck">
      <freejoint name="joint"/>
      <geom name="geom" type="cylinder" size="0.035 0.01" mass="0.05" rgba="0.85 0.2 0.2 1"
            friction="1 0.005 0.0001" condim="4" solref="0.004 1"/>
    </body>
  </worldbody>
</mujoco>
