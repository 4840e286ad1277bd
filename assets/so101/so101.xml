<!--
  SO-101 arm for the ace MuJoCo backend: primitive geoms only (no meshes).

  Kinematics, inertials, joint ranges and servo parameters follow the official SO-101
  description (TheRobotStudio/SO-ARM100, Simulation/SO101/so101_new_calib.xml, Apache-2.0,
  commit fda892cb): body names, body pos/quat (= joint origins), joint axes and ranges,
  inertial pos/mass/fullinertia and the sites `baseframe` / `gripperframe` are the official
  values. Zero of every joint = middle of its range ("new calib"). At q = 0 the arm points
  along +x and `gripperframe` is at (0.391, 0, 0.226).

  Geometry is our own approximation (boxes / capsules / cylinders), see docs/sim-model.md.
  Inside the links above the wrist a <frame> rotates back to world-aligned axes, so the
  geom coordinates there read as "world axes at q = 0, relative to the joint".

  Grasping (see docs/sim-model.md for the tuning):
    * only the two jaw pads (`fixed_pad`, `moving_pad`) touch the object between the jaws;
    * the moving pad is tilted by -0.15 rad in the jaw frame so that its face is parallel
      to the fixed pad at gripper q = 0.15 rad, where the gap is 25 mm (one cube);
    * site `grasp_center` = the centre of a 25 mm cube held between the pads, 2.5 mm
      above the finger tips in approach direction: IK should put this site on the cube centre;
    * pads are stiffer than the default contact (solref 0.01 vs 0.02; priority=1 so the pad's
      solref/friction/condim win over the cube's): 1.1 mm penetration instead of 4 mm;
    * gripper forcerange +-1 N.m (about 15 N squeeze at the pads); the official +-3.35 also
      holds with these pads but sinks 3.5 mm into the cube.
  The scene must use cone="elliptic" impratio="10" (set below; scenes may repeat it).

  Collision bits: arm geoms contype=2 conaffinity=1 -> they hit the world (table, cubes:
  contype=conaffinity=1) but never each other.
-->
<mujoco model="so101">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" cone="elliptic" impratio="10"/>

  <default>
    <default class="so101">
      <geom contype="2" conaffinity="1" group="2" material="so101_yellow"/>
      <site group="3"/>
      <default class="sts3215">
        <joint damping="0.60" frictionloss="0.052" armature="0.028"/>
        <position kp="998.22" kv="2.731" forcerange="-3.35 3.35"/>
      </default>
      <default class="motor">
        <geom type="box" material="so101_black"/>
      </default>
      <default class="pad">
        <geom type="box" material="so101_pad" friction="1.5 0.005 0.0001" condim="4"
              priority="1" solref="0.01 1"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="so101_yellow" rgba="1 0.82 0.12 1" specular="0.2"/>
    <material name="so101_black" rgba="0.1 0.1 0.1 1" specular="0.3"/>
    <material name="so101_pad" rgba="0.25 0.25 0.28 1"/>
  </asset>

  <worldbody>
    <body name="base" childclass="so101">
      <inertial pos="0.0137179 -5.19711e-05 0.0334843" mass="0.147"
                fullinertia="0.000114686 0.000136117 0.000130364 -4.59787e-07 4.97151e-06 9.75275e-08"/>
      <geom name="base_plate" type="box" pos="0.005 0 0.005" size="0.055 0.045 0.005"/>
      <geom name="base_body" type="box" pos="0.022 0 0.032" size="0.034 0.03 0.022"/>
      <geom name="base_board" type="box" pos="-0.033 0 0.04" size="0.003 0.03 0.03"
            material="so101_black"/>
      <site name="baseframe" pos="0 0 0"/>

      <body name="shoulder" pos="0.0388353 -8.97657e-09 0.0624" quat="0 0 -1 0">
        <joint name="shoulder_pan" class="sts3215" axis="0 0 1" range="-1.91986 1.91986"/>
        <inertial pos="-0.0307604 -1.66727e-05 -0.0252713" mass="0.100006"
                  fullinertia="8.3759e-05 8.10403e-05 2.39783e-05 7.55525e-08 -1.16342e-06 1.54663e-07"/>
        <frame quat="0 0 1 0">
          <geom name="shoulder_turntable" type="cylinder" pos="0 0 0.004" size="0.03 0.004"/>
          <geom name="shoulder_bracket" type="box" pos="0.012 0 0.022" size="0.024 0.022 0.015"/>
          <geom name="shoulder_lift_motor" class="motor" pos="0.028 0.002 0.05" size="0.0175 0.0165 0.0225"/>
        </frame>

        <body name="upper_arm" pos="-0.0303992 -0.0182778 -0.0542" quat="0.5 -0.5 -0.5 -0.5">
          <joint name="shoulder_lift" class="sts3215" axis="0 0 1" range="-1.74533 1.74533"/>
          <inertial pos="-0.0898471 -0.00838224 0.0184089" mass="0.103"
                    fullinertia="4.08002e-05 0.000147318 0.000142487 -1.97819e-05 -4.03016e-08 8.97326e-09"/>
          <frame quat="0.5 0.5 -0.5 -0.5">
            <geom name="upper_arm_link" type="capsule" fromto="0.004 0.0183 0.012  0.024 0.0183 0.1" size="0.015"/>
            <geom name="elbow_motor" class="motor" pos="0.0155 0.0183 0.1126" size="0.0175 0.0165 0.0175"/>
          </frame>

          <body name="lower_arm" pos="-0.11257 -0.028 0" quat="0.707107 0 0 0.707107">
            <joint name="elbow_flex" class="sts3215" axis="0 0 1" range="-1.69 1.69"/>
            <inertial pos="-0.0980701 0.00324376 0.0182831" mass="0.104"
                      fullinertia="2.87438e-05 0.000159844 0.00014529 7.41152e-06 1.26409e-06 -4.90188e-08"/>
            <frame quat="0 0 0.707107 0.707107">
              <geom name="lower_arm_link" type="capsule" fromto="0.018 0.0183 0  0.105 0.0183 0.004" size="0.013"/>
              <geom name="wrist_flex_motor" class="motor" pos="0.1224 0.0183 0.0052" size="0.0175 0.0165 0.0175"/>
            </frame>

            <body name="wrist" pos="-0.1349 0.0052 0" quat="0.707107 0 0 -0.707107">
              <joint name="wrist_flex" class="sts3215" axis="0 0 1" range="-1.65806 1.65806"/>
              <inertial pos="-0.000103312 -0.0386143 0.0281156" mass="0.079"
                        fullinertia="3.68263e-05 2.5391e-05 2.1e-05 1.7893e-08 -5.28128e-08 3.6412e-06"/>
              <frame quat="0.5 0.5 -0.5 -0.5">
                <geom name="wrist_bracket" type="box" pos="0.012 0.009 0" size="0.012 0.02 0.016"/>
                <geom name="wrist_roll_motor" class="motor" pos="0.04 0.0181 0" size="0.018 0.017 0.0125"/>
              </frame>

              <!-- gripper frame: -z = approach (out of the fingers), +x = towards the moving
                   jaw (closing direction), y = across the jaws -->
              <body name="gripper" pos="0 -0.0611 0.0181" quat="0.0172091 -0.0172091 0.706897 0.706897">
                <joint name="wrist_roll" class="sts3215" axis="0 0 1" range="-2.74385 2.84121"/>
                <inertial pos="0.000213627 0.000245138 -0.025187" mass="0.087"
                          fullinertia="2.75087e-05 4.33657e-05 3.45059e-05 -3.35241e-07 -5.7352e-06 -5.17847e-08"/>
                <geom name="gripper_motor" class="motor" pos="0.006 0 -0.024" size="0.016 0.02 0.018"/>
                <geom name="fixed_finger" type="box" pos="-0.0215 0 -0.066" size="0.0085 0.011 0.038"/>
                <geom name="fixed_pad" class="pad" pos="-0.0185 0 -0.082" size="0.0106 0.0087 0.022"/>
                <site name="gripperframe" pos="-0.0079 -0.000218121 -0.0981274" quat="0.707107 0 0.707107 0"/>
                <site name="grasp_center" pos="0.0046 0 -0.095" size="0.004" rgba="1 0 0 0.6"/>

                <!-- jaw frame: -y = towards the finger tip, +x = away from the fixed jaw,
                     z = -(gripper y); hinge at the origin; q > 0 opens -->
                <body name="moving_jaw_so101_v1" pos="0.0202 0.0188 -0.0234" quat="0.707107 0.707107 0 0">
                  <joint name="gripper" class="sts3215" axis="0 0 1" range="-0.17453 1.74533"/>
                  <inertial pos="-0.00157495 -0.0300244 0.0192755" mass="0.012"
                            fullinertia="6.61427e-06 1.89032e-06 5.28738e-06 -3.19807e-07 -5.90717e-09 -1.09945e-07"/>
                  <geom name="moving_finger" type="box" pos="0.00608 -0.04542 0.0189" quat="0.997189 0 0 -0.074930"
                        size="0.0045 0.038 0.0095"/>
                  <geom name="moving_pad" class="pad" pos="-0.006039 -0.059364 0.0189" quat="0.997189 0 0 -0.074930"
                        size="0.006 0.022 0.0089"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="shoulder_pan" class="sts3215" joint="shoulder_pan" ctrlrange="-1.91986 1.91986"/>
    <position name="shoulder_lift" class="sts3215" joint="shoulder_lift" ctrlrange="-1.74533 1.74533"/>
    <position name="elbow_flex" class="sts3215" joint="elbow_flex" ctrlrange="-1.69 1.69"/>
    <position name="wrist_flex" class="sts3215" joint="wrist_flex" ctrlrange="-1.65806 1.65806"/>
    <position name="wrist_roll" class="sts3215" joint="wrist_roll" ctrlrange="-2.74385 2.84121"/>
    <position name="gripper" class="sts3215" joint="gripper" ctrlrange="-0.17453 1.74533" forcerange="-1 1"/>
  </actuator>
</mujoco>
