"""Published RIHS01 type hashes (REP 2011, what ROS 2 Jazzy's rosidl generates) of every message
the bridge uses: literal strings copied from public sources, never computed here or by the code
under test (which takes them from rosbags). Sources:

- std_msgs/msg/String: rmw_zenoh's docs/design.md ("Topic and Service name mapping"), the
  `chatter` key ``0/chatter/std_msgs::msg::dds_::String_/RIHS01_df66…``;
- sensor_msgs/msg/JointState: ``ros2 topic info /joint_states --verbose`` of a Jazzy
  joint_state_broadcaster ("Topic type hash:"), the same string in micro-ROS/zenoh-pico type tables;
- trajectory_msgs/msg/JointTrajectory: ``ros2 topic info --verbose`` of a Jazzy
  joint_trajectory_controller's subscription;
- diagnostic_msgs/msg/DiagnosticArray: the hash tables of several independent ROS 2 client
  libraries, captured from Jazzy installs' type-description JSON;
- std_msgs/msg/Empty: ros2_rust's rosidl hash test (its full type-description JSON quoted beside
  it) and other client libraries' known-hash tests.
"""

KNOWN_HASHES = {
    "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "sensor_msgs/msg/JointState": "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
    "trajectory_msgs/msg/JointTrajectory": "RIHS01_179b33eba59d676f6d967ac71fe35e7ca2f64b2f3928f4a018cec115e213796e",
    "diagnostic_msgs/msg/DiagnosticArray": "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
    "std_msgs/msg/Empty": "RIHS01_20b625256f32d5dbc0d04fee44f43c41e51c70d3502f84b4a08e7a9c26a96312",
}
