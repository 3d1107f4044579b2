<?xml version="1.0"?>
<!--
  TidyBot++-class mobile manipulator: holonomic base + Kinova Gen3 7-DoF + Robotiq 2F-85.
  Written by hand from ../../../shared/spec/robot.md (numbers from Kinova's kortex_description macro,
  tidybot2 and MuJoCo Menagerie as compiled there); nothing here is copied from another URDF file.

  Frames
    odom              world-fixed odometry frame, reset at episode start (z = floor)
    base_x_link, base_y_link
                      intermediate links of the planar base joint (x, y prismatic, theta continuous);
                      k has no planar joint, so the base pose is three joints
    mobile_base_link  centre of the base footprint at floor level, +x forward
    base_link         the Gen3's base (arm mounting face), at (0, 0, 0.335) on the mobile base
    end_effector_link the Gen3 flange (tool interface), +z out of the flange
    gripper_base_link the 2F-85 base (coincides with end_effector_link). The fingers close along its x axis: Kinova
                      mounts the gripper a quarter turn about the flange so the wrist camera (+y) looks between
                      the fingers (the simulator draws them so)
    tool_frame        the 2F-85 TCP at +0.120 m along the approach axis (the Kortex API's tool frame)
    base_camera_link, wrist_camera_link
                      camera OPTICAL frames (ROS convention): +z forward along the view ray, +x image right,
                      +y image down

  Joint limits: joints 1, 3, 5, 7 continuous; 2, 4, 6 revolute at the Kinova model's +-2.24, +-2.57, +-2.09 rad.
  Velocity limits are the URDF's (80 deg/s joints 1-4, 70 deg/s joints 5-7); the daemons' trajectory limits
  live in their config.
-->
<robot name="tidybot_gen3_2f85">
  <!-- ===================== holonomic base (planar x, y, theta) ===================== -->
  <link name="odom"/>
  <link name="base_x_link"/>
  <link name="base_y_link"/>
  <link name="mobile_base_link">
    <inertial>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <mass value="60.0"/>
      <inertia ixx="1.0" ixy="0" ixz="0" iyy="1.0" iyz="0" izz="1.0"/>
    </inertial>
  </link>
  <joint name="base_x_joint" type="prismatic">
    <parent link="odom"/>
    <child link="base_x_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-100.0" upper="100.0" effort="1000" velocity="0.5"/>
  </joint>
  <joint name="base_y_joint" type="prismatic">
    <parent link="base_x_link"/>
    <child link="base_y_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-100.0" upper="100.0" effort="1000" velocity="0.5"/>
  </joint>
  <joint name="base_theta_joint" type="continuous">
    <parent link="base_y_link"/>
    <child link="mobile_base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="1000" velocity="1.57"/>
  </joint>

  <!-- Base camera: (0.2525, 0, 0.335), MuJoCo euler (0, -pi/4, -pi/2) turned into the optical convention
       (R = Ry(-pi/4) Rz(-pi/2) Rx(pi)): looks forward and 45 deg down. -->
  <link name="base_camera_link"/>
  <joint name="base_camera_joint" type="fixed">
    <parent link="mobile_base_link"/>
    <child link="base_camera_link"/>
    <origin xyz="0.2525 0 0.335" rpy="-2.35619449019234 0 -1.5707963267949"/>
  </joint>

  <!-- ===================== Kinova Gen3 7-DoF ===================== -->
  <joint name="arm_mount_joint" type="fixed">
    <parent link="mobile_base_link"/>
    <child link="base_link"/>
    <origin xyz="0 0 0.335" rpy="0 0 0"/>
  </joint>

  <link name="base_link">
    <inertial>
      <origin xyz="-0.000648 -0.000166 0.084487" rpy="0 0 0"/>
      <mass value="1.697"/>
      <inertia ixx="0.004622" ixy="9e-06" ixz="6e-05" iyy="0.004495" iyz="9e-06" izz="0.002079"/>
    </inertial>
  </link>
  <link name="shoulder_link">
    <inertial>
      <origin xyz="-2.3e-05 -0.010364 -0.07336" rpy="0 0 0"/>
      <mass value="1.3773"/>
      <inertia ixx="0.00457" ixy="1e-06" ixz="2e-06" iyy="0.004831" iyz="0.000448" izz="0.001409"/>
    </inertial>
  </link>
  <link name="half_arm_1_link">
    <inertial>
      <origin xyz="-4.4e-05 -0.09958 -0.013278" rpy="0 0 0"/>
      <mass value="1.1636"/>
      <inertia ixx="0.011088" ixy="5e-06" ixz="0" iyy="0.001072" iyz="-0.000691" izz="0.011255"/>
    </inertial>
  </link>
  <link name="half_arm_2_link">
    <inertial>
      <origin xyz="-4.4e-05 -0.006641 -0.117892" rpy="0 0 0"/>
      <mass value="1.1636"/>
      <inertia ixx="0.010932" ixy="0" ixz="-7e-06" iyy="0.011127" iyz="0.000606" izz="0.001043"/>
    </inertial>
  </link>
  <link name="forearm_link">
    <inertial>
      <origin xyz="-1.8e-05 -0.075478 -0.015006" rpy="0 0 0"/>
      <mass value="0.9302"/>
      <inertia ixx="0.008147" ixy="-1e-06" ixz="0" iyy="0.000631" iyz="-0.0005" izz="0.008316"/>
    </inertial>
  </link>
  <link name="spherical_wrist_1_link">
    <inertial>
      <origin xyz="1e-06 -0.009432 -0.063883" rpy="0 0 0"/>
      <mass value="0.6781"/>
      <inertia ixx="0.001596" ixy="0" ixz="0" iyy="0.001607" iyz="0.000256" izz="0.000399"/>
    </inertial>
  </link>
  <link name="spherical_wrist_2_link">
    <inertial>
      <origin xyz="1e-06 -0.045483 -0.00965" rpy="0 0 0"/>
      <mass value="0.6781"/>
      <inertia ixx="0.001641" ixy="0" ixz="0" iyy="0.00041" iyz="-0.000278" izz="0.001641"/>
    </inertial>
  </link>
  <!-- bracelet with the vision module (TidyBot++ uses its wrist camera) -->
  <link name="bracelet_link">
    <inertial>
      <origin xyz="0.000281 0.011402 -0.029798" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.000587" ixy="3e-06" ixz="3e-06" iyy="0.000369" iyz="-0.000118" izz="0.000609"/>
    </inertial>
  </link>
  <link name="end_effector_link"/>

  <joint name="joint_1" type="continuous">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.15643" rpy="3.1416 2.7629e-18 -4.9305e-36"/>
    <axis xyz="0 0 1"/>
    <limit effort="39" velocity="1.3963"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="shoulder_link"/>
    <child link="half_arm_1_link"/>
    <origin xyz="0 0.005375 -0.12838" rpy="1.5708 2.1343e-17 -1.1102e-16"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.24" upper="2.24" effort="39" velocity="1.3963"/>
  </joint>
  <joint name="joint_3" type="continuous">
    <parent link="half_arm_1_link"/>
    <child link="half_arm_2_link"/>
    <origin xyz="0 -0.21038 -0.006375" rpy="-1.5708 1.2326e-32 -2.9122e-16"/>
    <axis xyz="0 0 1"/>
    <limit effort="39" velocity="1.3963"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="half_arm_2_link"/>
    <child link="forearm_link"/>
    <origin xyz="0 0.006375 -0.21038" rpy="1.5708 -6.6954e-17 -1.6653e-16"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.57" upper="2.57" effort="39" velocity="1.3963"/>
  </joint>
  <joint name="joint_5" type="continuous">
    <parent link="forearm_link"/>
    <child link="spherical_wrist_1_link"/>
    <origin xyz="0 -0.20843 -0.006375" rpy="-1.5708 2.2204e-16 -6.373e-17"/>
    <axis xyz="0 0 1"/>
    <limit effort="9" velocity="1.2218"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <parent link="spherical_wrist_1_link"/>
    <child link="spherical_wrist_2_link"/>
    <origin xyz="0 0.00017505 -0.10593" rpy="1.5708 9.2076e-28 -8.2157e-15"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.09" upper="2.09" effort="9" velocity="1.2218"/>
  </joint>
  <joint name="joint_7" type="continuous">
    <parent link="spherical_wrist_2_link"/>
    <child link="bracelet_link"/>
    <origin xyz="0 -0.10593 -0.00017505" rpy="-1.5708 -5.5511e-17 9.6396e-17"/>
    <axis xyz="0 0 1"/>
    <limit effort="9" velocity="1.2218"/>
  </joint>
  <joint name="end_effector" type="fixed">
    <parent link="bracelet_link"/>
    <child link="end_effector_link"/>
    <origin xyz="0 0 -0.061525" rpy="3.14159265358979 1.1e-32 0"/>
  </joint>

  <!-- Wrist camera (vision module colour sensor): Kinova's camera_color_frame numbers; rpy (pi, pi, 0) is a
       half turn about the flange axis, so the optical axis points along the gripper's approach (+z). -->
  <link name="wrist_camera_link"/>
  <joint name="wrist_camera_joint" type="fixed">
    <parent link="end_effector_link"/>
    <child link="wrist_camera_link"/>
    <origin xyz="0 0.05639 -0.00305" rpy="3.14159265358979 3.14159265358979 0"/>
  </joint>

  <!-- ===================== Robotiq 2F-85 ===================== -->
  <link name="gripper_base_link">
    <inertial>
      <!-- tidybot2 lumps the gripper as 0.78 kg at (0, 0, 0.046) with I = 0.001 * identity -->
      <origin xyz="0 0 0.046" rpy="0 0 0"/>
      <mass value="0.78"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <joint name="gripper_mount_joint" type="fixed">
    <parent link="end_effector_link"/>
    <child link="gripper_base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool_frame"/>
  <joint name="tool_frame_joint" type="fixed">
    <parent link="gripper_base_link"/>
    <child link="tool_frame"/>
    <origin xyz="0 0 0.120" rpy="0 0 0"/>
  </joint>
</robot>
