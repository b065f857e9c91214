<!-- The lumped quadrotor over a floor. Visual only: contacts are disabled and the
     testbed ends a run with ExitStatus.CRASHED when the vehicle or payload reaches z = 0. -->
<mujoco model="quadrotor lumped scene">
  <include file="quadrotor_lumped.xml"/>
  <statistic center="0 0 1" extent="2"/>
  <visual>
    <!-- Software GL (OSMesa) is ~10x faster without shadows and multisampling; an untextured
         floor halves the frame time again (the renderer draws a line grid), and a box floor
         costs half what an infinite plane does (bench/bench_render.py, docs/FINDINGS.md F7).
         12 slices for curved geoms look the same at video size and save ~1 ms a frame. -->
    <quality shadowsize="0" offsamples="0" numquads="1" numslices="12" numstacks="6"/>
    <global offwidth="1280" offheight="720"/>
    <map zfar="500"/>  <!-- far clip 500 x extent = 1 km: the floor box reaches the horizon -->
    <headlight ambient="0.5 0.5 0.5" diffuse="0.5 0.5 0.5"/>
  </visual>
  <asset>
    <material name="floor" rgba="0.3 0.34 0.38 1"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.9 0.93 0.97" width="256" height="256"/>
  </asset>
  <worldbody>
    <light name="sun" pos="0 0 20" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="box" pos="0 0 -0.05" size="1000 1000 0.05" material="floor" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
