<!--
  One Echidna tilting spine on its piezo seat, in SI units (m, kg, s).  Parameter table, sources
  and derivation: README.md beside this file.  Spine presets (presets/*.toml) override the values
  marked "preset" by editing this model through MjSpec before it compiles.

  Frame: the pivot (centre of the ball) is the origin, the spine points along +z, the tip (fibre
  face) is the site "tip" at z = spine length.  The piezo tube's top carries the seat: a carriage
  moved by two slide joints (piezo_x, piezo_y) whose velocity the drive prescribes, and on it a
  pad on a vertical slide (seat_z) that the magnet preload (actuator "preload") presses against
  the ball.  The only contact in the model is the explicit ball-pad pair: the step comes from its
  friction alone.
-->
<mujoco model="echidna_spine">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="1e-5" cone="elliptic" impratio="100" integrator="Euler" gravity="0 0 -9.81"
          noslip_iterations="5">
    <flag island="disable"/>
  </option>

  <default>
    <geom contype="0" conaffinity="0" rgba="0.2 0.2 0.2 1"/>
    <joint damping="0"/>
  </default>

  <worldbody>
    <body name="mount">
      <!-- piezo tube top: heavy through its armature, so that contact cannot change the
           velocity the drive sets at each phase boundary (checked in tests/test_drive.py) -->
      <body name="carriage" pos="0 0 -0.004" gravcomp="1">
        <joint name="piezo_x" type="slide" axis="1 0 0" armature="1e4"/>
        <joint name="piezo_y" type="slide" axis="0 1 0" armature="1e4"/>
        <geom name="piezo_top" type="cylinder" size="0.0035 0.0005" pos="0 0 -0.0015"
              mass="0.001" rgba="0.8 0.6 0.2 1"/>
        <body name="seat" gravcomp="1">
          <joint name="seat_z" type="slide" axis="0 0 1" range="-0.0005 0.0005"/>
          <!-- pad top surface at z = 0 in this frame, i.e. touching the bottom of the ball -->
          <geom name="seat_pad" type="box" size="0.002 0.002 0.0005" pos="0 0 -0.0005"
                mass="0.0005" rgba="0.6 0.6 0.7 1"/>
        </body>
      </body>

      <body name="spine">
        <joint name="pivot" type="ball"/>
        <!-- steel ball, 8 mm diameter (preset: ball_radius_mm) -->
        <geom name="ball" type="sphere" size="0.004" density="7850" rgba="0.7 0.7 0.75 1"/>
        <!-- carbon-fibre tube tapering in four sections (preset: tube radii, length) -->
        <geom name="tube_1" type="cylinder" fromto="0 0 0.003 0 0 0.0625" size="0.0015"
              mass="0.00025"/>
        <geom name="tube_2" type="cylinder" fromto="0 0 0.0625 0 0 0.122" size="0.00115"
              mass="0.0002"/>
        <geom name="tube_3" type="cylinder" fromto="0 0 0.122 0 0 0.181" size="0.0008"
              mass="0.00016"/>
        <geom name="tube_4" type="cylinder" fromto="0 0 0.181 0 0 0.240" size="0.00045"
              mass="0.00012"/>
        <!-- tip ferrule carrying the fibre (preset: ferrule radius, length, mass) -->
        <geom name="ferrule" type="cylinder" fromto="0 0 0.240 0 0 0.250" size="0.00045"
              mass="0.0001" rgba="0.9 0.9 0.9 1"/>
        <!-- brass counterweight hanging inside the piezo tube (preset: mass, offset) -->
        <geom name="counterweight" type="cylinder" fromto="0 0 -0.0145 0 0 -0.0355"
              size="0.003" mass="0.005" rgba="0.8 0.7 0.3 1"/>
        <site name="tip" pos="0 0 0.250" size="0.0005"/>
      </body>
    </body>
  </worldbody>

  <contact>
    <!-- the drive: friction between the ball and the seat pad.  condim 4 adds the seat's
         torsional friction so the ball cannot spin freely about the vertical. -->
    <pair name="drive" geom1="ball" geom2="seat_pad" condim="4" friction="0.25 0.25 0.0007"
          solref="2e-5 5" solimp="0.95 0.99 0.0001"/>
  </contact>

  <actuator>
    <!-- magnet preload, newtons, pressing the pad up against the ball (ctrl set by the code) -->
    <motor name="preload" joint="seat_z" gear="1" ctrlrange="0 100"/>
  </actuator>
</mujoco>
