<?xml version="1.0"?>
<!-- Both eyes under a head link midway between the globe centres, which lie 32 mm to either side
     (half of an adult interpupillary distance of about 64 mm), orbits parallel to the head frame:
     launch/two_eyes.launch.py (nodes in /left_eye and /right_eye).
     Joints are the node's Fick angles (ros_interface.md, joint_states): yaw about the orbit's z,
     pitch about the rotated y, roll (torsion) about the line of sight (the rotated x), so the
     chain's rotation is Rz(yaw) Ry(pitch) Rx(roll), the globe's orientation the node publishes on
     ~/gaze (test/test_urdf.py composes them). The root link is the node's frame_id, the orbit
     frame (REP-103: x forward along the primary line of sight, y to the subject's left, z up),
     origin at the globe centre at rest; the FE globe centre's small translation is not shown.
     Globe radius 12 mm (config globe.radius). Limits are the display's (oculomotor range about
     +-50 deg horizontal, +-45 deg vertical, +-30 deg torsion; 15 rad/s exceeds the fastest
     saccades; 0.02 N*m exceeds the recti's torque), not the model's. -->
<robot name="eyes">
  <material name="sclera"><color rgba="0.95 0.95 0.9 1"/></material>
  <material name="pupil"><color rgba="0.05 0.05 0.05 1"/></material>
  <link name="head"/>
  <link name="left_orbit"/>
  <joint name="head_to_left_orbit" type="fixed">
    <parent link="head"/>
    <child link="left_orbit"/>
    <origin xyz="0 0.032 0" rpy="0 0 0"/>
  </joint>
  <link name="left_eye_yaw_link"/>
  <joint name="left_eye_yaw" type="revolute">
    <parent link="left_orbit"/>
    <child link="left_eye_yaw_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.8727" upper="0.8727" effort="0.02" velocity="15.0"/>
  </joint>
  <link name="left_eye_pitch_link"/>
  <joint name="left_eye_pitch" type="revolute">
    <parent link="left_eye_yaw_link"/>
    <child link="left_eye_pitch_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.7854" upper="0.7854" effort="0.02" velocity="15.0"/>
  </joint>
  <link name="left_globe">
    <visual>
      <geometry><sphere radius="0.012"/></geometry>
      <material name="sclera"/>
    </visual>
    <visual>
      <origin xyz="0.0105 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0035"/></geometry>
      <material name="pupil"/>
    </visual>
  </link>
  <joint name="left_eye_roll" type="revolute">
    <parent link="left_eye_pitch_link"/>
    <child link="left_globe"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5236" upper="0.5236" effort="0.02" velocity="15.0"/>
  </joint>
  <link name="right_orbit"/>
  <joint name="head_to_right_orbit" type="fixed">
    <parent link="head"/>
    <child link="right_orbit"/>
    <origin xyz="0 -0.032 0" rpy="0 0 0"/>
  </joint>
  <link name="right_eye_yaw_link"/>
  <joint name="right_eye_yaw" type="revolute">
    <parent link="right_orbit"/>
    <child link="right_eye_yaw_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.8727" upper="0.8727" effort="0.02" velocity="15.0"/>
  </joint>
  <link name="right_eye_pitch_link"/>
  <joint name="right_eye_pitch" type="revolute">
    <parent link="right_eye_yaw_link"/>
    <child link="right_eye_pitch_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.7854" upper="0.7854" effort="0.02" velocity="15.0"/>
  </joint>
  <link name="right_globe">
    <visual>
      <geometry><sphere radius="0.012"/></geometry>
      <material name="sclera"/>
    </visual>
    <visual>
      <origin xyz="0.0105 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0035"/></geometry>
      <material name="pupil"/>
    </visual>
  </link>
  <joint name="right_eye_roll" type="revolute">
    <parent link="right_eye_pitch_link"/>
    <child link="right_globe"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5236" upper="0.5236" effort="0.02" velocity="15.0"/>
  </joint>
</robot>
