<?xml version="1.0"?>
<robot name="darwin_l_arm">
  <link name="torso"/>
  <link name="l_shoulder"/>
  <link name="l_high_arm"/>
  <link name="l_low_arm"/>
  <link name="ee_l"/>
  <joint name="j_shoulder_l" type="revolute">
    <parent link="torso"/><child link="l_shoulder"/>
    <origin xyz="0 0.06035 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-3.141592654" upper="3.141592654" effort="2.5" velocity="5.9"/>
  </joint>
  <joint name="j_high_arm_l" type="revolute">
    <parent link="l_shoulder"/><child link="l_high_arm"/>
    <origin xyz="-0.016 0 -0.02165" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.8" upper="1.6" effort="2.5" velocity="5.9"/>
  </joint>
  <joint name="j_low_arm_l" type="revolute">
    <parent link="l_high_arm"/><child link="l_low_arm"/>
    <origin xyz="0 0 -0.06" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-0.3" upper="2.2" effort="2.5" velocity="5.9"/>
  </joint>
  <joint name="ee_l_fixed" type="fixed">
    <parent link="l_low_arm"/><child link="ee_l"/>
    <origin xyz="0 0 -0.129" rpy="0 0 0"/>
  </joint>
</robot>
