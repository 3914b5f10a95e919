<?xml version="1.0"?>
<!-- Makes this folder a ROS package, so that roslaunch finds the nodes of naoteleop (console
     commands installed in the repository's .venv-ros by `make install`) and the launch files. -->
<package format="2">
  <name>naoteleop_ros</name>
  <version>0.1.0</version>
  <description>naoteleop's ROS 1 nodes kinect_to_nao_publisher and nao_controller (the seed's graph)</description>
  <maintainer email="naoteleop@example.invalid">naoteleop</maintainer>
  <license>LGPL-3.0-or-later</license>
  <buildtool_depend>catkin</buildtool_depend>
  <exec_depend>rospy</exec_depend>
  <exec_depend>tf2_ros</exec_depend>
  <exec_depend>rosbag</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
</package>
