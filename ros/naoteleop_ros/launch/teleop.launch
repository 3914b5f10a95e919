<!-- The seed's node graph for live teleoperation: openni_tracker (or any tracker publishing the
     same tf tree) -> kinect_to_nao_publisher -> nao_controller -> robot.
     roslaunch ros/naoteleop_ros/launch/teleop.launch backend:=naoqi url:=tcp://NAO_IP:9559 -->
<launch>
  <arg name="backend" default="kinematic" doc="kinematic | mujoco | naoqi"/>
  <arg name="url" default="" doc="NAOqi address for backend naoqi (tcp://HOST:9559)"/>
  <arg name="solver" default="dq" doc="dq | matrix"/>
  <arg name="user" default="auto" doc="openni user to follow (1, 2, ...) or auto"/>
  <arg name="fixed_frame" default="openni_depth_frame" doc="the skeleton's fixed frame"/>
  <arg name="mirror" default="false" doc="mirror mode"/>

  <node pkg="naoteleop_ros" type="kinect_to_nao_publisher" name="kinect_to_nao_publisher" output="screen">
    <param name="user" value="$(arg user)"/>
    <param name="fixed_frame" value="$(arg fixed_frame)"/>
    <param name="mirror" value="$(arg mirror)"/>
  </node>
  <node pkg="naoteleop_ros" type="nao_controller" name="nao_controller" output="screen">
    <param name="backend" value="$(arg backend)"/>
    <param name="url" value="$(arg url)"/>
    <param name="solver" value="$(arg solver)"/>
  </node>
</launch>
