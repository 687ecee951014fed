<!--
  UR5e + Robotiq 2F-85, written by hand for simassembly (see README.md next to this file).

  Kinematics, inertias and mesh origins follow the airo-models URDFs
  (arms/ur5e/ur5e.urdf, grippers/robotiq_2f_85/urdf/robotiq_2f_85.urdf).
  Mesh paths are relative to the installed airo_models package; the loader
  (simassembly.robot.robot_spec) sets meshdir to it.

  This is the root model of every scene: the scene builder adds table, walls,
  cameras, lights and objects to its worldbody. The robot base sits at the
  world origin on the tabletop (z = 0).
-->
<mujoco model="ur5e_robotiq">
  <compiler angle="radian" autolimits="true"/>

  <!-- Elliptic cones + high impratio stop a held object creeping between the pads. -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <default class="ur5e">
      <!-- actuatorgravcomp routes the bodies' gravcomp through the joint actuators,
           so it counts against actuatorfrcrange like on the real controller. -->
      <joint axis="0 0 1" range="-6.283185307179586 6.283185307179586" armature="0.1" damping="2"
             actuatorgravcomp="true"/>
      <general gaintype="fixed" biastype="affine" ctrlrange="-6.283185307179586 6.283185307179586"/>
      <default class="ur5e_size3">
        <joint actuatorfrcrange="-150 150"/>
        <general gainprm="20000" biasprm="0 -20000 -600" forcerange="-150 150"/>
        <default class="ur5e_elbow">
          <joint range="-3.141592653589793 3.141592653589793"/>
          <general ctrlrange="-3.141592653589793 3.141592653589793"/>
        </default>
      </default>
      <default class="ur5e_size1">
        <joint actuatorfrcrange="-28 28" armature="0.05"/>
        <general gainprm="2000" biasprm="0 -2000 -40" forcerange="-28 28"/>
      </default>
      <default class="ur5e_visual">
        <geom type="mesh" contype="0" conaffinity="0" group="2" density="0" material="ur5e_grey"/>
      </default>
      <!-- contype 2 / conaffinity 1: robot geoms hit world/objects (contype 1) but never each other. -->
      <default class="ur5e_collision">
        <geom type="mesh" group="3" contype="2" conaffinity="1" density="0"/>
      </default>
    </default>

    <default class="2f85">
      <!-- Armature gives the light finger links enough inertia for the stiff mimic couplings. -->
      <joint axis="1 0 0" armature="0.005" damping="0.05"/>
      <default class="2f85_visual">
        <geom type="mesh" contype="0" conaffinity="0" group="2" density="0" material="2f85_black"/>
      </default>
      <default class="2f85_collision">
        <geom type="mesh" group="3" contype="2" conaffinity="1" density="0"/>
      </default>
      <default class="2f85_pad">
        <geom type="box" size="0.011 0.003175 0.01875" group="3" contype="2" conaffinity="1" density="0"
              friction="1.0 0.01 0.0001" condim="4" solref="0.004 1" priority="1" material="2f85_pad"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="ur5e_grey" rgba="0.75 0.77 0.80 1" specular="0.4" shininess="0.4"/>
    <material name="ur5e_dark" rgba="0.22 0.24 0.27 1"/>
    <material name="2f85_black" rgba="0.12 0.12 0.12 1"/>
    <material name="2f85_metal" rgba="0.79 0.82 0.93 1"/>
    <material name="2f85_pad" rgba="0.45 0.45 0.45 1"/>

    <mesh name="ur5e_base_vis" file="arms/ur5e/visual/base.obj"/>
    <mesh name="ur5e_shoulder_vis" file="arms/ur5e/visual/shoulder.obj"/>
    <mesh name="ur5e_upperarm_vis" file="arms/ur5e/visual/upperarm.obj"/>
    <mesh name="ur5e_forearm_vis" file="arms/ur5e/visual/forearm.obj"/>
    <mesh name="ur5e_wrist1_vis" file="arms/ur5e/visual/wrist1.obj"/>
    <mesh name="ur5e_wrist2_vis" file="arms/ur5e/visual/wrist2.obj"/>
    <mesh name="ur5e_wrist3_vis" file="arms/ur5e/visual/wrist3.obj"/>
    <mesh name="ur5e_base_col" file="arms/ur5e/collision/base.obj"/>
    <mesh name="ur5e_shoulder_col" file="arms/ur5e/collision/shoulder.obj"/>
    <!-- The upper arm and forearm come pre-split into 3 convex parts each (MuJoCo collides hulls). -->
    <mesh name="ur5e_upperarm_col0" file="arms/ur5e/collision/upper_arm_link_part_0.obj"/>
    <mesh name="ur5e_upperarm_col1" file="arms/ur5e/collision/upper_arm_link_part_1.obj"/>
    <mesh name="ur5e_upperarm_col2" file="arms/ur5e/collision/upper_arm_link_part_2.obj"/>
    <mesh name="ur5e_forearm_col0" file="arms/ur5e/collision/forearm_link_part_0.obj"/>
    <mesh name="ur5e_forearm_col1" file="arms/ur5e/collision/forearm_link_part_1.obj"/>
    <mesh name="ur5e_forearm_col2" file="arms/ur5e/collision/forearm_link_part_2.obj"/>
    <mesh name="ur5e_wrist1_col" file="arms/ur5e/collision/wrist1.obj"/>
    <mesh name="ur5e_wrist2_col" file="arms/ur5e/collision/wrist2.obj"/>
    <mesh name="ur5e_wrist3_col" file="arms/ur5e/collision/wrist3.obj"/>

    <mesh name="2f85_base_vis" file="grippers/robotiq_2f_85/meshes/visual/robotiq_arg2f_85_base_link.obj"/>
    <mesh name="2f85_outer_knuckle_vis" file="grippers/robotiq_2f_85/meshes/visual/robotiq_arg2f_85_outer_knuckle.obj" scale="0.001 0.001 0.001"/>
    <mesh name="2f85_outer_finger_vis" file="grippers/robotiq_2f_85/meshes/visual/robotiq_arg2f_85_outer_finger.obj" scale="0.001 0.001 0.001"/>
    <mesh name="2f85_inner_finger_vis" file="grippers/robotiq_2f_85/meshes/visual/robotiq_arg2f_85_inner_finger.obj" scale="0.001 0.001 0.001"/>
    <mesh name="2f85_inner_knuckle_vis" file="grippers/robotiq_2f_85/meshes/visual/robotiq_arg2f_85_inner_knuckle.obj" scale="0.001 0.001 0.001"/>
    <mesh name="2f85_pad_vis" file="grippers/robotiq_2f_85/meshes/visual/robotiq_arg2f_85_pad.obj" scale="0.001 0.001 0.001"/>
    <mesh name="2f85_base_col" file="grippers/robotiq_2f_85/meshes/collision/robotiq_arg2f_85_base_link.obj"/>
    <mesh name="2f85_outer_knuckle_col" file="grippers/robotiq_2f_85/meshes/collision/robotiq_arg2f_85_outer_knuckle.obj" scale="0.001 0.001 0.001"/>
    <mesh name="2f85_outer_finger_col" file="grippers/robotiq_2f_85/meshes/collision/robotiq_arg2f_85_outer_finger.obj" scale="0.001 0.001 0.001"/>
    <mesh name="2f85_inner_finger_col" file="grippers/robotiq_2f_85/meshes/collision/robotiq_arg2f_85_inner_finger.obj" scale="0.001 0.001 0.001"/>
    <mesh name="2f85_inner_knuckle_col" file="grippers/robotiq_2f_85/meshes/collision/robotiq_arg2f_85_inner_knuckle.obj" scale="0.001 0.001 0.001"/>
  </asset>

  <worldbody>
    <!-- URDF base_link is the world frame; this body is base_link_inertia (pi about z), the DH base. -->
    <body name="base" quat="0 0 0 1" childclass="ur5e">
      <inertial pos="0 0 0" mass="4.0" diaginertia="0.00443333156 0.00443333156 0.0072"/>
      <geom class="ur5e_visual" mesh="ur5e_base_vis" quat="0 0 0 1" material="ur5e_dark"/>
      <geom name="base_col0" class="ur5e_collision" mesh="ur5e_base_col" quat="0 0 0 1"/>
      <body name="shoulder_link" pos="0 0 0.1625" gravcomp="1">
        <inertial pos="0 0 0" mass="3.7" diaginertia="0.010267495893 0.010267495893 0.00666"/>
        <joint name="shoulder_pan_joint" class="ur5e_size3"/>
        <geom class="ur5e_visual" mesh="ur5e_shoulder_vis" quat="0 0 0 1"/>
        <geom name="shoulder_link_col0" class="ur5e_collision" mesh="ur5e_shoulder_col" quat="0 0 0 1"/>
        <body name="upper_arm_link" quat="0.7071067811865476 0.7071067811865476 0 0" gravcomp="1">
          <inertial pos="-0.2125 0 0.138" quat="0.7071067811865476 0 0.7071067811865476 0" mass="8.393"
                    diaginertia="0.1338857818623325 0.1338857818623325 0.0151074"/>
          <joint name="shoulder_lift_joint" class="ur5e_size3"/>
          <geom class="ur5e_visual" mesh="ur5e_upperarm_vis" pos="0 0 0.138" quat="0.5 0.5 -0.5 -0.5"/>
          <geom name="upper_arm_link_col0" class="ur5e_collision" mesh="ur5e_upperarm_col0" pos="0 0 0.138" quat="0.5 0.5 -0.5 -0.5"/>
          <geom name="upper_arm_link_col1" class="ur5e_collision" mesh="ur5e_upperarm_col1" pos="0 0 0.138" quat="0.5 0.5 -0.5 -0.5"/>
          <geom name="upper_arm_link_col2" class="ur5e_collision" mesh="ur5e_upperarm_col2" pos="0 0 0.138" quat="0.5 0.5 -0.5 -0.5"/>
          <body name="forearm_link" pos="-0.425 0 0" gravcomp="1">
            <inertial pos="-0.1961 0 0.007" quat="0.7071067811865476 0 0.7071067811865476 0" mass="2.275"
                      diaginertia="0.031209355099586295 0.031209355099586295 0.004095"/>
            <joint name="elbow_joint" class="ur5e_elbow"/>
            <geom class="ur5e_visual" mesh="ur5e_forearm_vis" pos="0 0 0.007" quat="0.5 0.5 -0.5 -0.5"/>
            <geom name="forearm_link_col0" class="ur5e_collision" mesh="ur5e_forearm_col0" pos="0 0 0.007" quat="0.5 0.5 -0.5 -0.5"/>
            <geom name="forearm_link_col1" class="ur5e_collision" mesh="ur5e_forearm_col1" pos="0 0 0.007" quat="0.5 0.5 -0.5 -0.5"/>
            <geom name="forearm_link_col2" class="ur5e_collision" mesh="ur5e_forearm_col2" pos="0 0 0.007" quat="0.5 0.5 -0.5 -0.5"/>
            <body name="wrist_1_link" pos="-0.3922 0 0.1333" gravcomp="1">
              <inertial pos="0 0 0" mass="1.219" diaginertia="0.0025598989760400002 0.0025598989760400002 0.0021942"/>
              <joint name="wrist_1_joint" class="ur5e_size1"/>
              <geom class="ur5e_visual" mesh="ur5e_wrist1_vis" pos="0 0 -0.127" quat="0.7071067811865476 0.7071067811865476 0 0"/>
              <geom name="wrist_1_link_col0" class="ur5e_collision" mesh="ur5e_wrist1_col" pos="0 0 -0.127" quat="0.7071067811865476 0.7071067811865476 0 0"/>
              <body name="wrist_2_link" pos="0 -0.0997 0" quat="0.7071067811865476 0.7071067811865476 0 0" gravcomp="1">
                <inertial pos="0 0 0" mass="1.219" diaginertia="0.0025598989760400002 0.0025598989760400002 0.0021942"/>
                <joint name="wrist_2_joint" class="ur5e_size1"/>
                <geom class="ur5e_visual" mesh="ur5e_wrist2_vis" pos="0 0 -0.0997"/>
                <geom name="wrist_2_link_col0" class="ur5e_collision" mesh="ur5e_wrist2_col" pos="0 0 -0.0997"/>
                <body name="wrist_3_link" pos="0 0.0996 0" quat="0.7071067811865476 -0.7071067811865476 0 0" gravcomp="1">
                  <inertial pos="0 0 -0.0229" mass="0.1879" diaginertia="9.890410052167731e-05 9.890410052167731e-05 0.0001321171875"/>
                  <joint name="wrist_3_joint" class="ur5e_size1"/>
                  <geom class="ur5e_visual" mesh="ur5e_wrist3_vis" pos="0 0 -0.0989" quat="0.7071067811865476 0.7071067811865476 0 0" material="ur5e_dark"/>
                  <geom name="wrist_3_link_col0" class="ur5e_collision" mesh="ur5e_wrist3_col" pos="0 0 -0.0989" quat="0.7071067811865476 0.7071067811865476 0 0"/>
                  <!-- The wrist_3_link origin is the tool flange (URDF tool0 = identity): z out of the flange. -->
                  <site name="flange" size="0.005" group="4" rgba="1 0 0 1"/>

                  <!-- Robotiq 2F-85, mounted directly on the flange. This body is the URDF's
                       base_link_inertia (-pi/2 about z from the gripper base_link): its y axis is the
                       closing line (left finger at -y, right at +y), z the approach direction. The
                       URDF says -1.57; we use exactly -pi/2 so the closing line is exactly the flange's x.
                       Masses/inertias are the URDF's scaled by 2.542 to the real 0.925 kg. -->
                  <body name="gripper_base" quat="0.7071067811865476 0 0 -0.7071067811865476" childclass="2f85" gravcomp="1">
                    <inertial pos="8.625e-08 -4.6583e-06 0.03145" mass="0.57587"
                              fullinertia="0.0005086 0.0004533 0.0003426 -1.079e-09 -7.39e-10 -8.746e-08"/>
                    <geom class="2f85_visual" mesh="2f85_base_vis"/>
                    <geom name="gripper_base_col0" class="2f85_collision" mesh="2f85_base_col"/>
                    <!-- TCP: midway between the pad inner faces, at the pads' centre along z for a
                         40 mm opening; x = y cross z. -->
                    <site name="tcp" pos="0 0 0.1425" size="0.005" group="4" rgba="0 1 0 1"/>

                    <body name="left_outer_knuckle" pos="0 -0.0306011 0.054904" quat="0 0 0 1" gravcomp="1">
                      <inertial pos="-0.0002 0.0199435877845359 0.0292245259211331" mass="0.021691"
                                fullinertia="7.355e-06 4.747e-06 3.099e-06 0 0 -3.098e-06"/>
                      <!-- The damping (outside the actuator's force clamp) caps the closing speed: 8 N m / 7 = 1.1 rad/s. -->
                      <joint name="finger_joint" range="0 0.8" damping="7"/>
                      <geom class="2f85_visual" mesh="2f85_outer_knuckle_vis" material="2f85_metal"/>
                      <geom name="left_outer_knuckle_col0" class="2f85_collision" mesh="2f85_outer_knuckle_col"/>
                      <body name="left_outer_finger" pos="0 0.0315 -0.0041" gravcomp="1">
                        <inertial pos="0.00030115855001899 0.0373907951953854 -0.0208027427000385" mass="0.057491"
                                  fullinertia="3.877e-05 1.57e-05 2.962e-05 2.483e-09 -1.383e-09 1.725e-05"/>
                        <geom class="2f85_visual" mesh="2f85_outer_finger_vis"/>
                        <geom name="left_outer_finger_col0" class="2f85_collision" mesh="2f85_outer_finger_col"/>
                        <body name="left_inner_finger" pos="0 0.0061 0.0471" gravcomp="1">
                          <inertial pos="0.0003 0.0160078233491243 -0.0136945669206257" mass="0.02644"
                                    fullinertia="6.913e-06 1.955e-06 5.855e-06 0 0 1.715e-06"/>
                          <joint name="left_inner_finger_joint" range="-0.8757 0"/>
                          <geom class="2f85_visual" mesh="2f85_inner_finger_vis"/>
                          <geom name="left_inner_finger_col0" class="2f85_collision" mesh="2f85_inner_finger_col"/>
                          <geom class="2f85_visual" mesh="2f85_pad_vis" material="2f85_pad"/>
                          <geom name="left_pad" class="2f85_pad" pos="0 -0.0220203446692936 0.03242"/>
                        </body>
                      </body>
                    </body>
                    <body name="left_inner_knuckle" pos="0 -0.0127 0.06142" quat="0 0 0 1" gravcomp="1">
                      <inertial pos="0.000123011831763771 0.0507850843201817 0.00103968640075166" mass="0.068941"
                                fullinertia="6.658e-05 7.187e-06 7.212e-05 -6.193e-07 -1.621e-08 -1.366e-06"/>
                      <joint name="left_inner_knuckle_joint" range="0 0.8757"/>
                      <geom class="2f85_visual" mesh="2f85_inner_knuckle_vis"/>
                      <geom name="left_inner_knuckle_col0" class="2f85_collision" mesh="2f85_inner_knuckle_col"/>
                    </body>

                    <body name="right_outer_knuckle" pos="0 0.0306011 0.054904" gravcomp="1">
                      <inertial pos="-0.0002 0.0199435877845359 0.0292245259211331" mass="0.021691"
                                fullinertia="7.355e-06 4.747e-06 3.099e-06 0 0 -3.098e-06"/>
                      <joint name="right_outer_knuckle_joint" range="0 0.81"/>
                      <geom class="2f85_visual" mesh="2f85_outer_knuckle_vis" material="2f85_metal"/>
                      <geom name="right_outer_knuckle_col0" class="2f85_collision" mesh="2f85_outer_knuckle_col"/>
                      <body name="right_outer_finger" pos="0 0.0315 -0.0041" gravcomp="1">
                        <inertial pos="0.00030115855001899 0.0373907951953854 -0.0208027427000385" mass="0.057491"
                                  fullinertia="3.877e-05 1.57e-05 2.962e-05 2.483e-09 -1.383e-09 1.725e-05"/>
                        <geom class="2f85_visual" mesh="2f85_outer_finger_vis"/>
                        <geom name="right_outer_finger_col0" class="2f85_collision" mesh="2f85_outer_finger_col"/>
                        <body name="right_inner_finger" pos="0 0.0061 0.0471" gravcomp="1">
                          <inertial pos="0.0003 0.0160078233491243 -0.0136945669206257" mass="0.02644"
                                    fullinertia="6.913e-06 1.955e-06 5.855e-06 0 0 1.715e-06"/>
                          <joint name="right_inner_finger_joint" range="-0.8757 0"/>
                          <geom class="2f85_visual" mesh="2f85_inner_finger_vis"/>
                          <geom name="right_inner_finger_col0" class="2f85_collision" mesh="2f85_inner_finger_col"/>
                          <geom class="2f85_visual" mesh="2f85_pad_vis" material="2f85_pad"/>
                          <geom name="right_pad" class="2f85_pad" pos="0 -0.0220203446692936 0.03242"/>
                        </body>
                      </body>
                    </body>
                    <body name="right_inner_knuckle" pos="0 0.0127 0.06142" gravcomp="1">
                      <inertial pos="0.000123011831763771 0.0507850843201817 0.00103968640075166" mass="0.068941"
                                fullinertia="6.658e-05 7.187e-06 7.212e-05 -6.193e-07 -1.621e-08 -1.366e-06"/>
                      <joint name="right_inner_knuckle_joint" range="0 0.8757"/>
                      <geom class="2f85_visual" mesh="2f85_inner_knuckle_vis"/>
                      <geom name="right_inner_knuckle_col0" class="2f85_collision" mesh="2f85_inner_knuckle_col"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- The URDF's mimic joints: the five followers track finger_joint (multiplier +1 or -1).
       Stiff solref keeps the linkage from folding under grip load. -->
  <equality>
    <joint name="right_outer_knuckle_mimic" joint1="right_outer_knuckle_joint" joint2="finger_joint" polycoef="0 1 0 0 0" solref="0.005 1"/>
    <joint name="left_inner_knuckle_mimic" joint1="left_inner_knuckle_joint" joint2="finger_joint" polycoef="0 1 0 0 0" solref="0.005 1"/>
    <joint name="right_inner_knuckle_mimic" joint1="right_inner_knuckle_joint" joint2="finger_joint" polycoef="0 1 0 0 0" solref="0.005 1"/>
    <joint name="left_inner_finger_mimic" joint1="left_inner_finger_joint" joint2="finger_joint" polycoef="0 -1 0 0 0" solref="0.005 1"/>
    <joint name="right_inner_finger_mimic" joint1="right_inner_finger_joint" joint2="finger_joint" polycoef="0 -1 0 0 0" solref="0.005 1"/>
  </equality>

  <actuator>
    <!-- Position servos: force = kp (ctrl - q) - kv qdot (+ gravcomp), ctrl in rad. -->
    <general name="shoulder_pan_joint" joint="shoulder_pan_joint" class="ur5e_size3"/>
    <general name="shoulder_lift_joint" joint="shoulder_lift_joint" class="ur5e_size3"/>
    <general name="elbow_joint" joint="elbow_joint" class="ur5e_elbow"/>
    <general name="wrist_1_joint" joint="wrist_1_joint" class="ur5e_size1"/>
    <general name="wrist_2_joint" joint="wrist_2_joint" class="ur5e_size1"/>
    <general name="wrist_3_joint" joint="wrist_3_joint" class="ur5e_size1"/>
    <!-- Robotiq-style command: ctrl 0 (open) ... 255 (closed) -> finger_joint target 0 ... 0.8 rad
         (gain = kp * 0.8 / 255). The force limit sets the grip force, kv the closing speed. -->
    <general name="gripper" joint="finger_joint" class="2f85" ctrlrange="0 255" gaintype="fixed" biastype="affine"
             gainprm="0.31372549" biasprm="0 -100 0" forcerange="-8 8"/>
  </actuator>

  <keyframe>
    <key name="home"
         qpos="0 -1.5707963267948966 1.5707963267948966 -1.5707963267948966 -1.5707963267948966 0 0 0 0 0 0 0"
         ctrl="0 -1.5707963267948966 1.5707963267948966 -1.5707963267948966 -1.5707963267948966 0 0"/>
  </keyframe>
</mujoco>
