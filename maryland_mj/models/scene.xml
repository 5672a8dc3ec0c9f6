<!-- The manipulator with a floor, light and camera, for viewing (MuJoCo's simulate,
     Rerun). Physics are those of maryland.xml; nothing here touches the mechanism. -->
<mujoco model="maryland scene">
  <include file="maryland.xml"/>

  <statistic center="0 0 0.2" extent="0.6"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-20"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
             rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5"
              reflectance="0.2"/>
  </asset>

  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane" pos="0 0 -0.1"
          contype="0" conaffinity="0"/>
    <camera name="front" pos="0.7 -0.7 0.47" xyaxes="0.707 0.707 0 -0.3 0.3 0.9"/>
  </worldbody>
</mujoco>
