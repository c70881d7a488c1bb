<?xml version="1.0"?>
<!-- The legs of the 3-PUU Orthoglide of examples/orthoglide_3puu.yaml as one URDF tree (URDF
     cannot close loops: each leg a branch from "world" to its own platform link "LEG_tool",
     all three at the tool point). Lengths in mm, as the robot file. The links are the places
     where the robot file adds the flexible links' springs: LEG_foot_tip (the foot arm's
     tip) and LEG_leg_tip (the leg's tip, before the platform U joint). Generated once from the
     robot file's base, fixed and tool transforms (rpy = fixed-axis roll, pitch, yaw). -->
<robot name="orthoglide_3puu_legs">
  <link name="world"/>
  <link name="x_rail"/>
  <joint name="x_base" type="fixed">
    <parent link="world"/>
    <child link="x_rail"/>
    <origin xyz="0.0 0.0 80.0" rpy="0.0 0.0 0.0"/>
  </joint>
  <link name="x_carriage"/>
  <joint name="x_actuator" type="prismatic">
    <parent link="x_rail"/>
    <child link="x_carriage"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-400" upper="100" effort="1000" velocity="1"/>
  </joint>
  <link name="x_foot_tip"/>
  <joint name="x_foot" type="fixed">
    <parent link="x_carriage"/>
    <child link="x_foot_tip"/>
    <origin xyz="-166.789 0.0 0.0" rpy="0.0 0.0 3.141592653589793"/>
  </joint>
  <link name="x_u1"/>
  <joint name="x_offset" type="fixed">
    <parent link="x_foot_tip"/>
    <child link="x_u1"/>
    <origin xyz="0.0 0.0 -80.0" rpy="0.0 0.0 3.141592653589793"/>
  </joint>
  <link name="x_u1_cross"/>
  <joint name="x_u1_a" type="continuous">
    <parent link="x_u1"/>
    <child link="x_u1_cross"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="x_leg"/>
  <joint name="x_u1_b" type="continuous">
    <parent link="x_u1_cross"/>
    <child link="x_leg"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="x_leg_tip"/>
  <joint name="x_leg_length" type="fixed">
    <parent link="x_leg"/>
    <child link="x_leg_tip"/>
    <origin xyz="310.25 0.0 0.0" rpy="0.0 0.0 0.0"/>
  </joint>
  <link name="x_u2_cross"/>
  <joint name="x_u2_a" type="continuous">
    <parent link="x_leg_tip"/>
    <child link="x_u2_cross"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="x_platform"/>
  <joint name="x_u2_b" type="continuous">
    <parent link="x_u2_cross"/>
    <child link="x_platform"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="x_tool"/>
  <joint name="x_tool_point" type="fixed">
    <parent link="x_platform"/>
    <child link="x_tool"/>
    <origin xyz="25.4316 0.0 0.0" rpy="0.0 0.0 0.0"/>
  </joint>
  <link name="y_rail"/>
  <joint name="y_base" type="fixed">
    <parent link="world"/>
    <child link="y_rail"/>
    <origin xyz="80.0 0.0 0.0" rpy="1.5707963267948963 0.0 1.5707963267948963"/>
  </joint>
  <link name="y_carriage"/>
  <joint name="y_actuator" type="prismatic">
    <parent link="y_rail"/>
    <child link="y_carriage"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-400" upper="100" effort="1000" velocity="1"/>
  </joint>
  <link name="y_foot_tip"/>
  <joint name="y_foot" type="fixed">
    <parent link="y_carriage"/>
    <child link="y_foot_tip"/>
    <origin xyz="-166.789 0.0 0.0" rpy="0.0 0.0 3.141592653589793"/>
  </joint>
  <link name="y_u1"/>
  <joint name="y_offset" type="fixed">
    <parent link="y_foot_tip"/>
    <child link="y_u1"/>
    <origin xyz="0.0 0.0 -80.0" rpy="0.0 0.0 3.141592653589793"/>
  </joint>
  <link name="y_u1_cross"/>
  <joint name="y_u1_a" type="continuous">
    <parent link="y_u1"/>
    <child link="y_u1_cross"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="y_leg"/>
  <joint name="y_u1_b" type="continuous">
    <parent link="y_u1_cross"/>
    <child link="y_leg"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="y_leg_tip"/>
  <joint name="y_leg_length" type="fixed">
    <parent link="y_leg"/>
    <child link="y_leg_tip"/>
    <origin xyz="310.25 0.0 0.0" rpy="0.0 0.0 0.0"/>
  </joint>
  <link name="y_u2_cross"/>
  <joint name="y_u2_a" type="continuous">
    <parent link="y_leg_tip"/>
    <child link="y_u2_cross"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="y_platform"/>
  <joint name="y_u2_b" type="continuous">
    <parent link="y_u2_cross"/>
    <child link="y_platform"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="y_tool"/>
  <joint name="y_tool_point" type="fixed">
    <parent link="y_platform"/>
    <child link="y_tool"/>
    <origin xyz="25.4316 0.0 0.0" rpy="0.0 -1.5707963267948963 -1.5707963267948966"/>
  </joint>
  <link name="z_rail"/>
  <joint name="z_base" type="fixed">
    <parent link="world"/>
    <child link="z_rail"/>
    <origin xyz="0.0 80.0 0.0" rpy="0.0 -1.5707963267948963 -1.5707963267948966"/>
  </joint>
  <link name="z_carriage"/>
  <joint name="z_actuator" type="prismatic">
    <parent link="z_rail"/>
    <child link="z_carriage"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-400" upper="100" effort="1000" velocity="1"/>
  </joint>
  <link name="z_foot_tip"/>
  <joint name="z_foot" type="fixed">
    <parent link="z_carriage"/>
    <child link="z_foot_tip"/>
    <origin xyz="-166.789 0.0 0.0" rpy="0.0 0.0 3.141592653589793"/>
  </joint>
  <link name="z_u1"/>
  <joint name="z_offset" type="fixed">
    <parent link="z_foot_tip"/>
    <child link="z_u1"/>
    <origin xyz="0.0 0.0 -80.0" rpy="0.0 0.0 3.141592653589793"/>
  </joint>
  <link name="z_u1_cross"/>
  <joint name="z_u1_a" type="continuous">
    <parent link="z_u1"/>
    <child link="z_u1_cross"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="z_leg"/>
  <joint name="z_u1_b" type="continuous">
    <parent link="z_u1_cross"/>
    <child link="z_leg"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="z_leg_tip"/>
  <joint name="z_leg_length" type="fixed">
    <parent link="z_leg"/>
    <child link="z_leg_tip"/>
    <origin xyz="310.25 0.0 0.0" rpy="0.0 0.0 0.0"/>
  </joint>
  <link name="z_u2_cross"/>
  <joint name="z_u2_a" type="continuous">
    <parent link="z_leg_tip"/>
    <child link="z_u2_cross"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="z_platform"/>
  <joint name="z_u2_b" type="continuous">
    <parent link="z_u2_cross"/>
    <child link="z_platform"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="z_tool"/>
  <joint name="z_tool_point" type="fixed">
    <parent link="z_platform"/>
    <child link="z_tool"/>
    <origin xyz="25.4316 0.0 0.0" rpy="1.5707963267948963 0.0 1.5707963267948963"/>
  </joint>
</robot>
