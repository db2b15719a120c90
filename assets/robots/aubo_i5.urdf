<?xml version="1.0"?>
<!-- AUBO i5 kinematic chain (no meshes). -->
<robot name="aubo_i5">
  <link name="base_link"/>
  <link name="shoulder_Link"/>
  <link name="upperArm_Link"/>
  <link name="foreArm_Link"/>
  <link name="wrist1_Link"/>
  <link name="wrist2_Link"/>
  <link name="wrist3_Link"/>
  <joint name="shoulder_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_Link"/>
    <origin xyz="0 0 0.122" rpy="0 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05" upper="3.05" effort="150" velocity="2.6179938779914944"/>
  </joint>
  <joint name="upperArm_joint" type="revolute">
    <parent link="shoulder_Link"/>
    <child link="upperArm_Link"/>
    <origin xyz="0 0.1215 0" rpy="-1.5707963267948966 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05" upper="3.05" effort="150" velocity="2.6179938779914944"/>
  </joint>
  <joint name="foreArm_joint" type="revolute">
    <parent link="upperArm_Link"/>
    <child link="foreArm_Link"/>
    <origin xyz="0.408 0 0" rpy="-3.141592653589793 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05" upper="3.05" effort="150" velocity="2.6179938779914944"/>
  </joint>
  <joint name="wrist1_joint" type="revolute">
    <parent link="foreArm_Link"/>
    <child link="wrist1_Link"/>
    <origin xyz="0.376 0 0" rpy="3.141592653589793 0 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05" upper="3.05" effort="28" velocity="3.141592653589793"/>
  </joint>
  <joint name="wrist2_joint" type="revolute">
    <parent link="wrist1_Link"/>
    <child link="wrist2_Link"/>
    <origin xyz="0 0.1025 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05" upper="3.05" effort="28" velocity="3.141592653589793"/>
  </joint>
  <joint name="wrist3_joint" type="revolute">
    <parent link="wrist2_Link"/>
    <child link="wrist3_Link"/>
    <origin xyz="0 -0.094 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05" upper="3.05" effort="28" velocity="3.141592653589793"/>
  </joint>
</robot>
