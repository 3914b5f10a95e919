"""Run by ``tests/test_ros_graph.py`` from .venv-ros: a node that takes SIGINT while its main thread is
inside a publish, holding the connection's lock (as ``QueuedConnection.write_data`` does), and says
whether the node then shuts down.

``python ros_signal_probe.py naoteleop|rospy``: the node's signals set up by
:func:`naoteleop.ros.nodes._init_node`, or by ``rospy.init_node`` itself (rospy's own handler).
Prints ``holding``, then ``released`` once it lets the lock go and ``shut down`` or ``still up``."""

from __future__ import annotations

import os
import signal
import sys
import time

import rospy
from std_msgs.msg import String

from naoteleop.ros.nodes import _init_node


def main(mode: str) -> int:
    if mode == "rospy":
        rospy.init_node("signal_probe", anonymous=True)
    else:
        _init_node(rospy, "signal_probe")
    pub = rospy.Publisher("/signal_probe", String, queue_size=10)  # queued: a QueuedConnection
    rospy.Subscriber("/signal_probe", String, lambda _msg: None)  # the node hears itself
    end = time.monotonic() + 30.0
    while pub.get_num_connections() < 1 and time.monotonic() < end:
        time.sleep(0.05)
    connections = pub.impl.connections
    if not connections or not hasattr(connections[0], "_lock"):
        print(f"no queued connection: {connections!r}", flush=True)
        return 1
    print("holding", flush=True)
    with connections[0]._lock:  # the main thread inside write_data
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.5)  # the handler runs here, the lock held
    print("released", flush=True)
    end = time.monotonic() + 10.0
    while not rospy.core.is_shutdown() and time.monotonic() < end:
        time.sleep(0.05)
    print("shut down" if rospy.core.is_shutdown() else "still up", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
