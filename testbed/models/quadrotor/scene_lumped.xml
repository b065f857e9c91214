<!-- The lumped quadrotor over a floor. Visual only: contacts are disabled and the
     testbed ends a run with ExitStatus.CRASHED when the vehicle or payload reaches z = 0. -->
<mujoco model="quadrotor lumped scene">
  <include file="quadrotor_lumped.xml"/>
  <statistic center="0 0 1" extent="2"/>
  <visual>
    <!-- Software GL (OSMesa) is ~10x faster without shadows and multisampling; an untextured
         floor drawn as one quad halves the frame time again (the renderer draws a line grid). -->
    <quality shadowsize="0" offsamples="0" numquads="1" numslices="12" numstacks="6"/>
    <global offwidth="1280" offheight="720"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.5 0.5 0.5"/>
  </visual>
  <asset>
    <material name="floor" rgba="0.3 0.34 0.38 1"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.9 0.93 0.97" width="256" height="256"/>
  </asset>
  <worldbody>
    <light name="sun" pos="0 0 20" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
