<?xml version="1.0"?>
<robot name="tree2">
  <link name="base"/>
  <link name="torso1"/><link name="torso2"/>
  <link name="a1"/><link name="a2"/><link name="a3"/><link name="tool_a"/>
  <link name="b1"/><link name="b2"/><link name="b3"/><link name="tool_b"/>
  <joint name="t1" type="revolute"><parent link="base"/><child link="torso1"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="t2" type="revolute"><parent link="torso1"/><child link="torso2"/>
    <origin xyz="0.05 0 0.3" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="a_1" type="revolute"><parent link="torso2"/><child link="a1"/>
    <origin xyz="0 0.25 0.2" rpy="-1.5707963 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="a_2" type="revolute"><parent link="a1"/><child link="a2"/>
    <origin xyz="0.3 0 0.05" rpy="0 1.5707963 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="a_3" type="revolute"><parent link="a2"/><child link="a3"/>
    <origin xyz="0 0.05 0.25" rpy="1.5707963 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="a_tool" type="fixed"><parent link="a3"/><child link="tool_a"/><origin xyz="0.02 0.01 0.08" rpy="0 0 0"/></joint>
  <joint name="b_1" type="revolute"><parent link="torso2"/><child link="b1"/>
    <origin xyz="0 -0.25 0.2" rpy="1.5707963 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="b_2" type="revolute"><parent link="b1"/><child link="b2"/>
    <origin xyz="0.3 0 -0.05" rpy="0 1.5707963 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="b_3" type="revolute"><parent link="b2"/><child link="b3"/>
    <origin xyz="0 -0.05 0.25" rpy="-1.5707963 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="b_tool" type="fixed"><parent link="b3"/><child link="tool_b"/><origin xyz="0.02 -0.01 0.08" rpy="0 0 0"/></joint>
</robot>
