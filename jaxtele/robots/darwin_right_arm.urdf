<?xml version="1.0"?>
<robot name="darwin_r_arm">
  <link name="torso"/>
  <link name="r_shoulder"/>
  <link name="r_high_arm"/>
  <link name="r_low_arm"/>
  <link name="ee_r"/>
  <joint name="j_shoulder_r" type="revolute">
    <parent link="torso"/><child link="r_shoulder"/>
    <origin xyz="0 -0.06035 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-3.141592654" upper="3.141592654" effort="2.5" velocity="5.9"/>
  </joint>
  <joint name="j_high_arm_r" type="revolute">
    <parent link="r_shoulder"/><child link="r_high_arm"/>
    <origin xyz="-0.016 0 -0.02165" rpy="0 0 0"/><axis xyz="-1 0 0"/>
    <limit lower="-0.8" upper="1.6" effort="2.5" velocity="5.9"/>
  </joint>
  <joint name="j_low_arm_r" type="revolute">
    <parent link="r_high_arm"/><child link="r_low_arm"/>
    <origin xyz="0 0 -0.06" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-0.3" upper="2.2" effort="2.5" velocity="5.9"/>
  </joint>
  <joint name="ee_r_fixed" type="fixed">
    <parent link="r_low_arm"/><child link="ee_r"/>
    <origin xyz="0 0 -0.129" rpy="0 0 0"/>
  </joint>
</robot>
