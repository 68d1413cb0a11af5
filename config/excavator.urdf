<?xml version="1.0"?>
<!-- Three-link planar arm of the Li & Qi (2025) excavator bench, Table 1.
     Frames: x along each link line, z up in the plane of motion; the joints turn about -y
     so that a positive angle is counter-clockwise in the side view (x forward, z up).
     Inertial data: Table 1 masses, centres of mass polar(AG1, BAG1), polar(BG2, CBG2),
     polar(CG3, -DCG3) and inertias I1..I3 about the centre of mass (ixx = izz = iyy: only
     iyy acts in planar motion; equal values satisfy the triangle inequality).
     Limits: the working range of docs/model.md, which the cylinder end stops enforce; effort
     is about supply pressure x cap area x peak moment arm. The cylinder linkages are
     analytic code (kinematics.py), not mimic joints. Checked by test/test_model.py. -->
<robot name="exca_bench">
  <link name="base_link"/>
  <joint name="boom_joint" type="revolute">
    <parent link="base_link"/>
    <child link="boom_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.4" upper="1.2" effort="12000.0" velocity="1.5"/>
  </joint>
  <link name="boom_link">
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
  <link name="bucket_tip"/>
</robot>
