<!-- The seed's experiments: `rosbag play` of an openni_tracker tf bag drives the live graph.
     roslaunch ros/naoteleop_ros/launch/replay.launch bag:=$PWD/out/clip.bag backend:=mujoco
     (the bag: `naoteleop export-tf CLIP out/clip.bag`). The launch ends when the bag has played;
     the controller then eases the robot to StandInit and rests it. -->
<launch>
  <arg name="bag" doc="ROS 1 bag of openni_tracker tf (absolute path)"/>
  <arg name="backend" default="mujoco" doc="kinematic | mujoco | naoqi"/>
  <arg name="url" default="" doc="NAOqi address for backend naoqi (tcp://HOST:9559)"/>
  <arg name="solver" default="dq" doc="dq | matrix"/>
  <arg name="user" default="auto" doc="openni user to follow (1, 2, ...) or auto"/>
  <arg name="speed" default="1.0" doc="rosbag play's rate factor"/>
  <arg name="delay" default="3" doc="seconds rosbag play waits after advertising (the nodes start)"/>
  <arg name="tail" default="1.5" doc="seconds the graph keeps running after the bag (hold, then ease)"/>

  <include file="$(dirname)/teleop.launch">
    <arg name="backend" value="$(arg backend)"/>
    <arg name="url" value="$(arg url)"/>
    <arg name="solver" value="$(arg solver)"/>
    <arg name="user" value="$(arg user)"/>
  </include>
  <node pkg="naoteleop_ros" type="play_then_wait" name="player" required="true" output="screen"
        args="$(arg tail) --quiet --delay=$(arg delay) --wait-for-subscribers --rate=$(arg speed) $(arg bag)"/>
</launch>
