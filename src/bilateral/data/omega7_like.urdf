<?xml version="1.0"?>
<robot name="omega7-like">
  <link name="base"/>
  <link name="yaw">
    <inertial>
      <origin xyz="0.0 0.0 0.0"/>
      <mass value="0.0"/>
      <inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="q1" type="revolute">
    <parent link="base"/>
    <child link="yaw"/>
    <origin xyz="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.3" upper="6.3" effort="100" velocity="100"/>
    <dynamics damping="0.02"/>
  </joint>
  <link name="upper_arm">
    <inertial>
      <origin xyz="0.065 0.0 0.0"/>
      <mass value="0.12"/>
      <inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="q2" type="revolute">
    <parent link="yaw"/>
    <child link="upper_arm"/>
    <origin xyz="0.0 0.0 0.0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.3" upper="6.3" effort="100" velocity="100"/>
    <dynamics damping="0.02"/>
  </joint>
  <link name="forearm">
    <inertial>
      <origin xyz="0.065 0.0 0.0"/>
      <mass value="0.08"/>
      <inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="q3" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0.13 0.0 0.0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.3" upper="6.3" effort="100" velocity="100"/>
    <dynamics damping="0.01"/>
  </joint>
  <link name="handle">
    <inertial>
      <origin xyz="0.0 0.0 0.0"/>
      <mass value="0.06"/>
      <inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="handle_mount" type="fixed">
    <parent link="forearm"/>
    <child link="handle"/>
    <origin xyz="0.13 0 0"/>
  </joint>
</robot>
