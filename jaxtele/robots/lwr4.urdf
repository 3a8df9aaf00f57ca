<?xml version="1.0"?>
<robot name="kuka_lwr4plus">
  <link name="lwr_base"/>
  <link name="link1"/>
  <link name="link2"/>
  <link name="link3"/>
  <link name="link4"/>
  <link name="link5"/>
  <link name="link6"/>
  <link name="link7"/>
  <link name="ee"/>
  <joint name="lwr_joint_1" type="revolute">
    <parent link="lwr_base"/><child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.967059728" upper="2.967059728" effort="176" velocity="1.919862177"/>
  </joint>
  <joint name="lwr_joint_2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.31" rpy="1.570796327 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.094395102" upper="2.094395102" effort="176" velocity="1.919862177"/>
  </joint>
  <joint name="lwr_joint_3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0 0 0" rpy="-1.570796327 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.967059728" upper="2.967059728" effort="100" velocity="2.234021443"/>
  </joint>
  <joint name="lwr_joint_4" type="revolute">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="0 0 0.4" rpy="-1.570796327 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.094395102" upper="2.094395102" effort="100" velocity="2.234021443"/>
  </joint>
  <joint name="lwr_joint_5" type="revolute">
    <parent link="link4"/><child link="link5"/>
    <origin xyz="0 0 0" rpy="1.570796327 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.967059728" upper="2.967059728" effort="100" velocity="3.560471674"/>
  </joint>
  <joint name="lwr_joint_6" type="revolute">
    <parent link="link5"/><child link="link6"/>
    <origin xyz="0 0 0.39" rpy="1.570796327 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.094395102" upper="2.094395102" effort="30" velocity="3.211405824"/>
  </joint>
  <joint name="lwr_joint_7" type="revolute">
    <parent link="link6"/><child link="link7"/>
    <origin xyz="0 0 0" rpy="-1.570796327 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.967059728" upper="2.967059728" effort="30" velocity="3.211405824"/>
  </joint>
  <joint name="ee_fixed" type="fixed">
    <parent link="link7"/><child link="ee"/>
    <origin xyz="0 0 0.078" rpy="0 0 0"/>
  </joint>
</robot>
