<!--
  Number-cube tabletop scene for the ace MuJoCo backend.

  World frame: table top at z = 0, SO-101 base at the origin on the table, arm facing +x.
  "left"/"right" are as the reviewer sees them in the `front` camera, which faces the robot:
  image left = -y (the robot's right), image right = +y. left_area is at -y, right_area at +y.
  Units m / kg / s / rad.

  Cubes are not in this file: the MuJoCo backend adds one episode's cubes (25 mm, 20 g, free
  joints, condim 4, friction 1.5, bodies cube_<label>, joints <name>_joint, materials
  mat_<name> with generated digit / operator textures) at seeded positions at the end of
  the worldbody, and their textures and materials at the end of the last asset block.

  Zones are non-colliding visual geoms (contype=conaffinity=0, group 1) plus a site of the
  same name at the zone centre on the table surface (z = 0):
    left_area, right_area          storage areas (box regions, see size)
    assembly_strip                 the strip in front of the robot holding 5 slots
    slot_1 .. slot_5               cube targets, ordered by increasing y, i.e. left to right
                                   in the `front` camera image; 45 mm apart.
  Cameras: `front` (sees the whole workspace, looks back at the robot), `top` (overhead).
  Lights cast no shadows (shadows cost ~3x render time on a CPU renderer).
-->
<mujoco model="number_cubes">
  <include file="../so101/so101.xml"/>

  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" cone="elliptic" impratio="10"/>
  <size memory="16M"/>

  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.4 0.4 0.4" specular="0.1 0.1 0.1"/>
    <map znear="0.01" zfar="10"/>
  </visual>

  <default>
    <default class="cube">
      <geom type="box" size="0.0125 0.0125 0.0125" mass="0.02" condim="4"
            friction="1.5 0.005 0.0001" group="0"/>
    </default>
    <default class="zone">
      <geom type="box" contype="0" conaffinity="0" group="1"/>
      <site type="sphere" size="0.003" group="4" rgba="1 1 1 0"/>
    </default>
  </default>

  <asset>
    <material name="mat_table" rgba="0.72 0.6 0.45 1" specular="0.05"/>
    <material name="mat_floor" rgba="0.35 0.35 0.38 1"/>
    <material name="mat_zone_left" rgba="0.3 0.5 0.9 0.35"/>
    <material name="mat_zone_right" rgba="0.9 0.4 0.3 0.35"/>
    <material name="mat_strip" rgba="0.95 0.95 0.95 0.5"/>
    <material name="mat_slot" rgba="0.2 0.2 0.2 0.55"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.5 0.3 1.2" dir="-0.4 -0.25 -1" directional="true" castshadow="false"
           diffuse="0.6 0.6 0.6"/>
    <light name="fill" pos="-0.3 -0.4 1.0" dir="0.3 0.4 -1" directional="true" castshadow="false"
           diffuse="0.25 0.25 0.25"/>

    <geom name="floor" type="plane" pos="0 0 -0.75" size="2 2 0.05" material="mat_floor"/>
    <!-- table: 0.8 x 0.8 m top, its surface at z = 0 -->
    <geom name="table" type="box" pos="0.25 0 -0.02" size="0.4 0.4 0.02" material="mat_table"/>
    <geom name="table_leg_1" type="box" pos="-0.1 -0.35 -0.385" size="0.02 0.02 0.345" material="mat_table"/>
    <geom name="table_leg_2" type="box" pos="-0.1 0.35 -0.385" size="0.02 0.02 0.345" material="mat_table"/>
    <geom name="table_leg_3" type="box" pos="0.6 -0.35 -0.385" size="0.02 0.02 0.345" material="mat_table"/>
    <geom name="table_leg_4" type="box" pos="0.6 0.35 -0.385" size="0.02 0.02 0.345" material="mat_table"/>

    <!-- zones: 1 mm thick visual patches floating 0.5 mm above the table -->
    <geom name="left_area" class="zone" pos="0.14 -0.14 0.0005" size="0.07 0.05 0.0005" material="mat_zone_left"/>
    <site name="left_area" class="zone" pos="0.14 -0.14 0"/>
    <geom name="right_area" class="zone" pos="0.14 0.14 0.0005" size="0.07 0.05 0.0005" material="mat_zone_right"/>
    <site name="right_area" class="zone" pos="0.14 0.14 0"/>
    <geom name="assembly_strip" class="zone" pos="0.22 0 0.0005" size="0.025 0.115 0.0005" material="mat_strip"/>
    <site name="assembly_strip" class="zone" pos="0.22 0 0"/>
    <geom name="slot_1" class="zone" pos="0.22 -0.09 0.0008" size="0.016 0.016 0.0005" material="mat_slot"/>
    <site name="slot_1" class="zone" pos="0.22 -0.09 0"/>
    <geom name="slot_2" class="zone" pos="0.22 -0.045 0.0008" size="0.016 0.016 0.0005" material="mat_slot"/>
    <site name="slot_2" class="zone" pos="0.22 -0.045 0"/>
    <geom name="slot_3" class="zone" pos="0.22 0 0.0008" size="0.016 0.016 0.0005" material="mat_slot"/>
    <site name="slot_3" class="zone" pos="0.22 0 0"/>
    <geom name="slot_4" class="zone" pos="0.22 0.045 0.0008" size="0.016 0.016 0.0005" material="mat_slot"/>
    <site name="slot_4" class="zone" pos="0.22 0.045 0"/>
    <geom name="slot_5" class="zone" pos="0.22 0.09 0.0008" size="0.016 0.016 0.0005" material="mat_slot"/>
    <site name="slot_5" class="zone" pos="0.22 0.09 0"/>

    <camera name="front" pos="0.47 0 0.34" xyaxes="0 1 0 -0.727 0 0.687" fovy="52"/>
    <camera name="top" pos="0.17 0 0.8" xyaxes="0 1 0 -1 0 0" fovy="45"/>
    <!-- cubes: added per episode by the layout generator (ace-backends/src/mujoco/scene.rs) -->
  </worldbody>
</mujoco>
