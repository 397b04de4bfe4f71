"""The ROS 2 bridge over Zenoh (rmw_zenoh or zenoh-bridge-ros2dds layouts), the URDF and the
MCAP recordings. The bridge is a client of cdpsd's socket API like any other; it never runs in
the control loop's process' critical path."""
