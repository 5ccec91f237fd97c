<?xml version="1.0"?>
<!--
  UR5e arm with a parallel-jaw gripper and a wrist RGB-D camera, written for physcell.

  Kinematics: the published UR5e Denavit-Hartenberg parameters (standard convention,
  T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)):
      i   d_i [m]   a_i [m]   alpha_i [rad]
      1   0.1625    0         pi/2
      2   0         -0.425    0
      3   0         -0.3922   0
      4   0.1333    0         pi/2
      5   0.0997    0         -pi/2
      6   0.0996    0         0
  Link i's frame is DH frame i-1 rotated by theta_i, so joint i+1's origin is the fixed part
  Tz(d_i) Tx(a_i) Rx(alpha_i) = xyz (a_i, 0, d_i), rpy (alpha_i, 0, 0). The flange frame equals
  DH frame 6 (z out of the tool flange). Joint limits and velocities are the UR5e's published
  ones (all joints +-360 deg except the elbow, +-180 deg; 180 deg/s).

  Collision geometry is primitive (cylinders and boxes) and slightly conservative. Adjacent
  links overlap at their joints by design; physcell excludes adjacent pairs from self-collision.
-->
<robot name="ur5e_physcell">
  <link name="base_link">
    <collision>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.086"/></geometry>
    </collision>
  </link>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="150"/>
  </joint>
  <link name="shoulder_link">
    <collision>
      <origin xyz="0 0 0.16" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.13"/></geometry>
    </collision>
  </link>

  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0.1625" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="150"/>
  </joint>
  <link name="upper_arm_link">
    <collision>
      <origin xyz="-0.2125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.054" length="0.305"/></geometry>
    </collision>
  </link>

  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="3.141592653589793" effort="150"/>
  </joint>
  <link name="forearm_link">
    <collision>
      <origin xyz="-0.196 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.045" length="0.29"/></geometry>
    </collision>
  </link>

  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.3922 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="28"/>
  </joint>
  <link name="wrist_1_link">
    <collision>
      <origin xyz="0 0 0.08" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.09"/></geometry>
    </collision>
  </link>

  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0 0.1333" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="28"/>
  </joint>
  <link name="wrist_2_link">
    <collision>
      <origin xyz="0 0 0.055" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.07"/></geometry>
    </collision>
  </link>

  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 0.0997" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="28"/>
  </joint>
  <link name="wrist_3_link">
    <collision>
      <origin xyz="0 0 0.07" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.045"/></geometry>
    </collision>
  </link>

  <!-- DH frame 6: the ISO tool flange, z pointing out of the arm. -->
  <joint name="flange_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0.0996" rpy="0 0 0"/>
  </joint>
  <link name="flange"/>

  <!-- Parallel-jaw gripper: fingers open along the flange y axis, up to 14 cm apart (like a
       Robotiq 2F-140), wide enough for most of the built-in objects. -->
  <joint name="gripper_mount_joint" type="fixed">
    <parent link="flange"/>
    <child link="gripper_base"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="gripper_base">
    <collision>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><box size="0.05 0.11 0.07"/></geometry>
    </collision>
  </link>

  <joint name="finger_joint" type="prismatic">
    <parent link="gripper_base"/>
    <child link="left_finger"/>
    <origin xyz="0 0.006 0.075" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.07" velocity="0.1" effort="40"/>
  </joint>
  <link name="left_finger">
    <collision>
      <origin xyz="0 0.005 0.025" rpy="0 0 0"/>
      <geometry><box size="0.02 0.01 0.05"/></geometry>
    </collision>
  </link>

  <joint name="right_finger_joint" type="prismatic">
    <parent link="gripper_base"/>
    <child link="right_finger"/>
    <origin xyz="0 -0.006 0.075" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.07" velocity="0.1" effort="40"/>
    <mimic joint="finger_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="right_finger">
    <collision>
      <origin xyz="0 -0.005 0.025" rpy="0 0 0"/>
      <geometry><box size="0.02 0.01 0.05"/></geometry>
    </collision>
  </link>

  <!-- Tool centre point: between the fingertips. -->
  <joint name="tcp_joint" type="fixed">
    <parent link="gripper_base"/>
    <child link="tcp"/>
    <origin xyz="0 0 0.115" rpy="0 0 0"/>
  </joint>
  <link name="tcp"/>

  <!-- Wrist RGB-D camera beside the gripper, looking along the flange z axis. -->
  <joint name="camera_mount_joint" type="fixed">
    <parent link="flange"/>
    <child link="camera_link"/>
    <origin xyz="0.07 0 0.03" rpy="0 -1.5707963267948966 0"/>
  </joint>
  <link name="camera_link">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.026 0.09 0.025"/></geometry>
    </collision>
  </link>

  <!-- Optical frame: x right, y down, z forward (REP 103). -->
  <joint name="camera_optical_joint" type="fixed">
    <parent link="camera_link"/>
    <child link="camera_optical_frame"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 -1.5707963267948966"/>
  </joint>
  <link name="camera_optical_frame"/>
</robot>
