"""Live teleoperation over ROS 1: the seed's node graph (its section 3.4, figure 3.8).

::

    openni_tracker ──/tf──▶ kinect_to_nao_publisher ──▶ /nao_left_arm  /nao_right_arm
    (or rosbag play)        (Retargeter, eq. 3.4-3.5)   /nao_left_leg  /nao_right_leg
                                                        /nao_support_state  /nao_support_polygon
                                                               │
                                                               ▼
                            robot ◀── nao_controller (Controller tick, 100 Hz clock)
        (kinematic, mujoco, naoqi)          └──▶ /joint_states  /joint_commands
                                                 /tf (torso -> grippers, soles)
                                                 /nao_controller/markers  /nao_controller/mode

Two layers, so that a ROS 2 node is a thin adapter later:

* :mod:`naoteleop.ros.live`: the nodes' logic without ROS (tf samples -> skeleton frames -> one
  user's targets; targets -> a 100 Hz controller loop with ready, track, hold, ease and stop).
  Plain Python on the project's own types; it imports no ROS module.
* :mod:`naoteleop.ros.nodes`: rospy in and out (subscribers, publishers, tf2 buffer, parameters).
  It is the only module that imports rospy, and only when a node starts.

The seed's ``nao_DQ_arms`` / ``nao_DQ_legs`` / ``nao_DQ_balance`` were ROS services called once
per step; here the IK and the balance run in-process inside ``nao_controller`` (one service round
trip per tick would cost milliseconds of the 10 ms tick).
"""

from __future__ import annotations
