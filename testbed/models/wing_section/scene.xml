<!-- Wing section with a side camera, a light and a static plunge guide. Headless-friendly:
     no shadows, no multisampling (software GL is ~10x faster that way). -->
<mujoco model="wing_section_scene">
  <include file="wing_section.xml"/>

  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.85 0.9 0.95" rgb2="0.55 0.65 0.8"
             width="64" height="64"/>
    <material name="guide" rgba="0.3 0.3 0.3 1"/>
    <material name="datum" rgba="0.2 0.6 0.2 0.6"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.1 -1.5 1.0" dir="0 1 -0.6" castshadow="false"/>
    <!-- plunge guide rail and the h = 0 datum line (visual only) -->
    <geom name="guide" type="cylinder" fromto="-0.0 0.37 -0.2 0 0.37 0.2" size="0.006" material="guide"/>
    <geom name="datum" type="box" pos="0.09 -0.35 0" size="0.17 0.001 0.0008" material="datum"/>
    <camera name="side" pos="0.09 -1.1 0" xyaxes="1 0 0 0 0 1" fovy="25"/>
    <camera name="three_quarter" pos="-0.6 -0.9 0.35" xyaxes="0.83 -0.55 0 0.2 0.3 0.93" fovy="35"/>
  </worldbody>
</mujoco>
