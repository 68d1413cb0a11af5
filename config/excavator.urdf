<?xml version="1.0"?>
<!-- Three-link planar arm of the Li & Qi (2025) excavator bench, Table 1.
     Frames: x along each link line, z up in the plane of motion; the joints turn about -y
     so that a positive angle is counter-clockwise in the side view (x forward, z up).
     Inertial data: Table 1 masses, centres of mass polar(AG1, BAG1), polar(BG2, CBG2),
     polar(CG3, -DCG3) and inertias I1..I3 about the centre of mass (ixx = izz = iyy: only
     iyy acts in planar motion; equal values satisfy the triangle inequality).
     Limits: the working range of docs/model.md, which the cylinder end stops enforce; effort
     is about supply pressure x cap area x peak moment arm. The cylinder linkages are
     analytic code (kinematics.py), not mimic joints. Checked by test/test_model.py.
     Visuals (for robot_state_publisher and RViz only; no collision or dynamics role): a box
     along each link line and a pin at each pivot, the bucket a box below its line (its
     centre of mass lies 0.14 m below it), sizes by eye from the bench's proportions.
     test/test_packaging.py checks that every link has one and the dynamics are unchanged. -->
<robot name="exca_bench">
  <material name="frame_grey"><color rgba="0.35 0.35 0.38 1"/></material>
  <material name="boom_yellow"><color rgba="0.95 0.72 0.10 1"/></material>
  <material name="pin_steel"><color rgba="0.70 0.70 0.72 1"/></material>
  <material name="tip_red"><color rgba="0.85 0.15 0.10 1"/></material>
  <!-- Pins: cylinders about y (rpy roll of pi/2 turns URDF's z-axis cylinder onto y). -->
  <link name="base_link">
    <visual>  <!-- the post that carries the boom pivot A -->
      <origin xyz="0 0 -0.35" rpy="0 0 0"/>
      <geometry><box size="0.40 0.40 0.70"/></geometry>
      <material name="frame_grey"/>
    </visual>
  </link>
  <joint name="boom_joint" type="revolute">
    <parent link="base_link"/>
    <child link="boom_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.4" upper="1.2" effort="12000.0" velocity="1.5"/>
  </joint>
  <link name="boom_link">
    <visual>  <!-- boom line A-B, 1.806 m -->
      <origin xyz="0.903 0 0" rpy="0 0 0"/>
      <geometry><box size="1.806 0.14 0.16"/></geometry>
      <material name="boom_yellow"/>
    </visual>
    <visual>  <!-- pivot A -->
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.06" length="0.26"/></geometry>
      <material name="pin_steel"/>
    </visual>
    <inertial>
      <origin xyz="0.902029 0 0.222227" rpy="0 0 0"/>
      <mass value="86.6"/>
      <inertia ixx="28.0" ixy="0" ixz="0" iyy="28.0" iyz="0" izz="28.0"/>
    </inertial>
  </link>
  <joint name="arm_joint" type="revolute">
    <parent link="boom_link"/>
    <child link="arm_link"/>
    <origin xyz="1.806 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.8" upper="-0.4" effort="9000.0" velocity="1.5"/>
  </joint>
  <link name="arm_link">
    <visual>  <!-- arm line B-C, 1.151 m -->
      <origin xyz="0.5755 0 0" rpy="0 0 0"/>
      <geometry><box size="1.151 0.12 0.12"/></geometry>
      <material name="boom_yellow"/>
    </visual>
    <visual>  <!-- pivot B -->
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.05" length="0.22"/></geometry>
      <material name="pin_steel"/>
    </visual>
    <inertial>
      <origin xyz="0.477275 0 0.086219" rpy="0 0 0"/>
      <mass value="64.0"/>
      <inertia ixx="10.2" ixy="0" ixz="0" iyy="10.2" iyz="0" izz="10.2"/>
    </inertial>
  </link>
  <joint name="bucket_joint" type="revolute">
    <parent link="arm_link"/>
    <child link="bucket_link"/>
    <origin xyz="1.151 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.2" upper="0.6" effort="6000.0" velocity="1.5"/>
  </joint>
  <link name="bucket_link">
    <visual>  <!-- bucket: pivot C to tooth tip D (0.535 m), its bowl below the line -->
      <origin xyz="0.2675 0 -0.10" rpy="0 0 0"/>
      <geometry><box size="0.535 0.40 0.20"/></geometry>
      <material name="frame_grey"/>
    </visual>
    <visual>  <!-- pivot C -->
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.04" length="0.44"/></geometry>
      <material name="pin_steel"/>
    </visual>
    <inertial>
      <origin xyz="0.182017 0 -0.137309" rpy="0 0 0"/>
      <mass value="43.0"/>
      <inertia ixx="1.95" ixy="0" ixz="0" iyy="1.95" iyz="0" izz="1.95"/>
    </inertial>
  </link>
  <joint name="bucket_tip_joint" type="fixed">
    <parent link="bucket_link"/>
    <child link="bucket_tip"/>
    <origin xyz="0.535 0 0" rpy="0 0 0"/>
  </joint>
  <link name="bucket_tip">
    <visual>  <!-- tooth tip D, the point the leveling trajectory steers -->
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
      <material name="tip_red"/>
    </visual>
  </link>
</robot>
