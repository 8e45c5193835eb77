<!--
  Viewing scene for one spine: spine.xml plus light, a camera framing the whole spine, and the
  focal plate the piezo tubes are mounted in (visual only: it has no contact).
  Open with:  python -m mujoco.viewer --mjcf=models/echidna_spine/scene.xml
-->
<mujoco model="echidna_spine_scene">
  <include file="spine.xml"/>
  <visual>
    <global offwidth="800" offheight="800"/>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>
  <worldbody>
    <light pos="0.1 -0.2 0.4" dir="-0.3 0.6 -0.8"/>
    <geom name="focal_plate" type="box" size="0.02 0.02 0.002" pos="0 0 -0.008"
          contype="0" conaffinity="0" rgba="0.3 0.35 0.4 0.6"/>
    <camera name="side" pos="0.35 -0.35 0.12" xyaxes="1 1 0 -0.1 0.1 1" fovy="45"/>
  </worldbody>
</mujoco>
