"""The ROS 1 nodes ``kinect_to_nao_publisher`` and ``nao_controller`` (rospy in and out only; the
logic is :mod:`naoteleop.ros.live`).

Options are ROS private parameters (``_backend:=mujoco`` on the command line, ``<param>`` in a
launch file) or ``--flags`` (``--backend mujoco``); a flag given on the command line wins over the
parameter. rospy needs Debian's Python (``make install`` makes ``.venv-ros`` for it); this module
imports rospy only when a node starts.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, cast

import numpy as np

from naoteleop.errors import DependencyMissingError, InvalidInputError, NaoTeleopError
from naoteleop.nao import FloatArray
from naoteleop.record import SUPPORT_FRAMES, SUPPORT_POLYGON_TOPIC, SUPPORT_STATE_TOPIC, TARGET_TOPICS

LEGACY_POLYGON_TOPIC = "/nao_suport_poligon"
"""The seed's spelling of the support polygon topic, published too for old subscribers."""
TORSO_FRAME = "torso"


def _rospy() -> Any:
    try:
        import rospy
    except ImportError as exc:
        raise DependencyMissingError(
            "the ROS nodes need rospy (Debian's python3-rospy): run them from .venv-ros "
            "(`make install` creates it from /usr/bin/python3 with the system's ROS packages)"
        ) from exc
    return rospy


def _options(
    rospy: Any, parser: argparse.ArgumentParser, argv: Sequence[str] | None, defaults: dict[str, Any]
) -> dict[str, Any]:
    """Each option: its --flag if given, else the private parameter ``~name``, else the default."""
    args = vars(parser.parse_args(rospy.myargv(list(sys.argv if argv is None else argv))[1:]))
    out = {}
    for name, default in defaults.items():
        value = args.get(name)
        out[name] = value if value is not None else rospy.get_param("~" + name, default)
    return out


def _bool(value: Any) -> bool:
    if isinstance(value, str):
        return value.strip().lower() in ("1", "true", "yes", "on")
    return bool(value)


def _run_node(name: str, body: Callable[[], None]) -> int:
    try:
        body()
    except NaoTeleopError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    return 0


def _init_node(rospy: Any, name: str) -> None:
    """``rospy.init_node(name)``, Ctrl-C and SIGTERM shutting the node down from a thread of its own.

    rospy's own handler runs the whole shutdown (topics closed, connections dropped) inside the
    signal handler, on the main thread, wherever that thread was: inside a ``publish``, holding
    the connection's lock, the shutdown then waits for that same lock forever. Caught by
    ``py-spy`` in a node that never exited after SIGINT (``test_controller_node_serves_the_live_
    view_of_what_it_drives``, 1 run in 12): the main thread in ``QueuedConnection.write_data``,
    in ``_ros_signal``, ``signal_shutdown``, waiting for the lock it held. Here the handler only
    sets an event; a waiting thread calls ``rospy.signal_shutdown``, and so takes the locks as any
    other thread would (``rosnode kill`` shuts down the same way, from rospy's XML-RPC thread)."""
    rospy.init_node(name, disable_signals=True)
    requested = threading.Event()
    received: list[int] = []

    def on_signal(signum: int, _frame: Any) -> None:  # touches no lock the main thread may hold
        received.append(signum)
        requested.set()

    def shut_down() -> None:
        requested.wait()
        rospy.signal_shutdown(f"signal-{received[0] if received else '?'}")

    threading.Thread(target=shut_down, name=f"{name}-signal-shutdown", daemon=True).start()
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)


# --- kinect_to_nao_publisher ---------------------------------------------------------------------

KINECT_DEFAULTS: dict[str, Any] = {
    "user": "auto",
    "fixed_frame": "openni_depth_frame",
    "mirror": False,
    "lost_after": 1.0,
}


def kinect_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="kinect_to_nao_publisher",
        description="Read openni_tracker's skeleton on /tf, retarget it to the NAO (the seed's "
        "eq. 3.4-3.5) and publish the four effector targets and the support state.",
    )
    p.add_argument("--user", default=None, help="user to follow (1, 2, ...; 'auto': the first fully tracked)")
    p.add_argument("--fixed-frame", dest="fixed_frame", default=None, help="default: openni_depth_frame")
    p.add_argument("--mirror", action="store_const", const=True, default=None, help="mirror mode")
    p.add_argument(
        "--lost-after", dest="lost_after", type=float, default=None, help="release a silent user after S [s]"
    )
    return p


def kinect_main(argv: Sequence[str] | None = None) -> int:
    """Console command ``kinect_to_nao_publisher``."""
    return _run_node("kinect_to_nao_publisher", lambda: _kinect(argv))


def _kinect(argv: Sequence[str] | None) -> None:
    rospy = _rospy()
    import tf2_ros
    from geometry_msgs.msg import Point32, PointStamped, PolygonStamped
    from std_msgs.msg import String
    from tf2_msgs.msg import TFMessage

    from naoteleop.ros.live import OpenniRetargeting, StampedTargets, parse_openni_child

    TF_ERRORS = (tf2_ros.LookupException, tf2_ros.ConnectivityException, tf2_ros.ExtrapolationException)
    _init_node(rospy, "kinect_to_nao_publisher")
    opts = _options(rospy, kinect_parser(), argv, KINECT_DEFAULTS)
    user = str(opts["user"])
    fixed = str(opts["fixed_frame"]).lstrip("/")
    logic = OpenniRetargeting(
        user=None if user == "auto" else user,
        mirror=_bool(opts["mirror"]),
        lost_after_s=float(opts["lost_after"]),
    )
    buffer = tf2_ros.Buffer(cache_time=rospy.Duration(10.0))
    point_pubs = {c: rospy.Publisher(t, PointStamped, queue_size=10) for c, t in TARGET_TOPICS.items()}
    polygon_pubs = [
        rospy.Publisher(t, PolygonStamped, queue_size=10)
        for t in (SUPPORT_POLYGON_TOPIC, LEGACY_POLYGON_TOPIC)
    ]
    state_pub = rospy.Publisher(SUPPORT_STATE_TOPIC, String, queue_size=10)
    lock = threading.Lock()
    followed: list[str] = []

    def publish(out: StampedTargets) -> None:
        stamp = rospy.Time(nsecs=out.stamp_ns)
        state_pub.publish(String(data=out.targets.support))
        for chain, pub in point_pubs.items():
            if out.targets.is_chain_valid(chain):
                msg = PointStamped()
                msg.header.stamp = stamp
                msg.header.frame_id = TORSO_FRAME
                msg.point.x, msg.point.y, msg.point.z = (float(v) for v in out.targets.points[chain])
                pub.publish(msg)
        poly = PolygonStamped()
        poly.header.stamp = stamp
        poly.header.frame_id = TORSO_FRAME
        poly.polygon.points = [
            Point32(x=float(x), y=float(y), z=float(z)) for x, y, z in out.polygon_in_torso
        ]
        for pub in polygon_pubs:
            pub.publish(poly)
        if out.user not in followed:
            followed[:] = [out.user]
            rospy.loginfo("following user %r", out.user)

    def on_tf(msg: Any, static: bool) -> None:
        with lock:
            for tr in msg.transforms:
                if static:
                    buffer.set_transform_static(tr, "kinect_to_nao_publisher")
                else:
                    buffer.set_transform(tr, "kinect_to_nao_publisher")
                if parse_openni_child(tr.child_frame_id) is None:
                    continue
                if tr.header.frame_id.lstrip("/") == fixed:
                    v = tr.transform.translation
                else:
                    try:
                        v = buffer.lookup_transform(
                            fixed, tr.child_frame_id, rospy.Time(0)
                        ).transform.translation
                    except TF_ERRORS:
                        rospy.logwarn_throttle(5.0, "no transform from %s to %s", tr.child_frame_id, fixed)
                        continue
                for out in logic.add(tr.header.stamp.to_nsec(), tr.child_frame_id, (v.x, v.y, v.z)):
                    publish(out)

    rospy.Subscriber("/tf", TFMessage, on_tf, callback_args=False, queue_size=100, tcp_nodelay=True)
    rospy.Subscriber("/tf_static", TFMessage, on_tf, callback_args=True, queue_size=100)
    rospy.loginfo("kinect_to_nao_publisher: reading openni tf in %s (user %s)", fixed, user)
    rospy.spin()


# --- nao_controller -------------------------------------------------------------------------------

CONTROLLER_DEFAULTS: dict[str, Any] = {
    "backend": "kinematic",
    "url": "",
    "naoqi_user": "",
    "token": "",
    "max_speed": 0.3,
    "solver": "dq",
    "preset": "seed",
    "gain": -1.0,
    "damping": -1.0,
    "rate": 100.0,
    "balance": True,
    "feed_forward": True,
    "loss_timeout": 0.5,
    "ready_time": 4.0,
    "stop_time": 6.0,
    "viz_rate": 30.0,
    "view": "",
}


def controller_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="nao_controller",
        description="Subscribe to the NAO targets, run the controller tick (IK, balance, safety) at "
        "100 Hz and drive a robot; publish /joint_states, /joint_commands, the robot's tf and markers.",
    )
    p.add_argument("--backend", choices=("kinematic", "mujoco", "naoqi"), default=None)
    p.add_argument("--url", default=None, help="NAOqi address for --backend naoqi (tcp://HOST:9559)")
    p.add_argument("--naoqi-user", dest="naoqi_user", default=None, help="NAOqi 2.9 user (tcps://)")
    p.add_argument("--token", default=None, help="NAOqi 2.9 token (tcps://)")
    p.add_argument(
        "--max-speed", dest="max_speed", type=float, default=None, help="NAOqi fractionMaxSpeed cap"
    )
    p.add_argument("--solver", choices=("dq", "matrix", "wb"), default=None)
    p.add_argument("--preset", choices=("seed", "low"), default=None)
    p.add_argument("--gain", type=float, default=None, help="arm IK gain K [1/s]")
    p.add_argument("--damping", type=float, default=None, help="damping k of the dq solver [m]")
    p.add_argument("--rate", type=float, default=None, help="tick rate [Hz] (default 100)")
    p.add_argument("--no-balance", dest="balance", action="store_const", const=False, default=None)
    p.add_argument("--no-feed-forward", dest="feed_forward", action="store_const", const=False, default=None)
    p.add_argument(
        "--loss-timeout", dest="loss_timeout", type=float, default=None, help="hold, then ease [s]"
    )
    p.add_argument("--ready-time", dest="ready_time", type=float, default=None, help="[s] default 4")
    p.add_argument("--stop-time", dest="stop_time", type=float, default=None, help="[s] default 6")
    p.add_argument("--viz-rate", dest="viz_rate", type=float, default=None, help="tf and markers [Hz]")
    p.add_argument(
        "--view", default=None, metavar="[HOST:]PORT",
        help="serve the live 3-D view at http://127.0.0.1:PORT (another host only when named; needs "
        "naoteleop[view]); the targets and the robot (the node sees no skeleton)",
    )  # fmt: skip
    return p


def controller_main(argv: Sequence[str] | None = None) -> int:
    """Console command ``nao_controller``."""
    return _run_node("nao_controller", lambda: _controller(argv))


def _make_robot(opts: dict[str, Any]) -> Any:
    from naoteleop.robots.base import make_robot

    backend = str(opts["backend"])
    if backend == "naoqi":
        if not opts["url"]:
            raise InvalidInputError("backend naoqi needs _url:=tcp://HOST:9559 (or --url)")
        return make_robot(
            "naoqi",
            url=str(opts["url"]),
            user=str(opts["naoqi_user"]) or None,
            token=str(opts["token"]) or None,
            fraction_max_speed=float(opts["max_speed"]),
        )
    return make_robot(backend)


def _controller(argv: Sequence[str] | None) -> None:
    rospy = _rospy()
    import tf2_ros
    from geometry_msgs.msg import Point, PointStamped, TransformStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from visualization_msgs.msg import Marker, MarkerArray

    from naoteleop.controller import JOINT_NAMES, ControllerConfig, Solver, TickEvent
    from naoteleop.kinematics import quaternion_from_matrix
    from naoteleop.ros.live import LiveDriver, TargetGrouper, TickClock, robot_frames, target_frame

    _init_node(rospy, "nao_controller")
    opts = _options(rospy, controller_parser(), argv, CONTROLLER_DEFAULTS)
    fraction = 0.9 if opts["backend"] != "naoqi" else min(0.9, float(opts["max_speed"]))
    config = ControllerConfig(
        solver=cast("Solver", str(opts["solver"])),  # ControllerConfig checks the name
        preset=str(opts["preset"]),
        gain=None if float(opts["gain"]) < 0 else float(opts["gain"]),
        damping=None if float(opts["damping"]) < 0 else float(opts["damping"]),
        rate_hz=float(opts["rate"]),
        balance=_bool(opts["balance"]),
        feed_forward=_bool(opts["feed_forward"]),
        loss_timeout_s=float(opts["loss_timeout"]),
        velocity_fraction=fraction,
    )
    live = _live_view(str(opts["view"]))  # first: a taken port fails before the robot wakes
    robot = _make_robot(opts)
    if live is not None:
        live.attach(robot, "nao_controller")
    driver = LiveDriver(robot, config, ready_s=float(opts["ready_time"]))
    clock = TickClock(config.dt)
    grouper = TargetGrouper()
    cond = threading.Condition()
    t0 = time.monotonic()
    fresh: list[tuple[float, Any, int]] = []  # the freshest closed frame (queue of one)
    support = ["double"]
    first_stamp: list[int] = []
    previous: dict[str, FloatArray] = {}

    def on_point(msg: Any, chain: str) -> None:
        p = msg.point
        with cond:
            for stamp, points in grouper.add(msg.header.stamp.to_nsec(), chain, (p.x, p.y, p.z)):
                if not first_stamp or stamp < first_stamp[0]:
                    first_stamp[:] = [stamp]
                now = time.monotonic() - t0
                frame = target_frame((stamp - first_stamp[0]) * 1e-9, points, support[0], previous)
                previous.update(frame.points)
                fresh[:] = [(now, frame, stamp)]
                clock.arrived(now)
            cond.notify()

    def on_support(msg: Any) -> None:
        if msg.data in SUPPORT_FRAMES:
            support[0] = msg.data

    state_pub = rospy.Publisher("/joint_states", JointState, queue_size=10)
    command_pub = rospy.Publisher("/joint_commands", JointState, queue_size=10, tcp_nodelay=True)
    marker_pub = rospy.Publisher("~markers", MarkerArray, queue_size=2)
    mode_pub = rospy.Publisher("~mode", String, queue_size=10, latch=True)
    broadcaster = tf2_ros.TransformBroadcaster()

    def stopping() -> bool:
        # rospy closes the topics before is_shutdown() turns true; this is true from the start
        return bool(rospy.core.is_shutdown_requested())

    def send(publisher: Any, msg: Any) -> None:
        """Publish; a node shutting down (SIGINT, ``rosnode kill``) drops the message quietly."""
        try:
            if isinstance(publisher, tf2_ros.TransformBroadcaster):
                publisher.sendTransform(msg)
            else:
                publisher.publish(msg)
        except rospy.ROSException:
            if not stopping():
                raise

    def joint_state(stamp: Any, values: Sequence[float]) -> Any:
        msg = JointState()
        msg.header.stamp = stamp
        msg.name = list(JOINT_NAMES)
        msg.position = [float(v) for v in values]
        return msg

    last_stamp: list[int] = []
    modes: list[str] = []

    def on_command(command: FloatArray, mode: str, stamp: int | None) -> None:
        if stamp is not None:
            last_stamp[:] = [stamp]
        follows = mode in ("track", "hold") and last_stamp
        # stamped with the skeleton frame the command follows: `rostopic delay` gives the latency
        when = rospy.Time(nsecs=last_stamp[0]) if follows else rospy.Time.now()
        send(command_pub, joint_state(when, command.tolist()))
        if not modes or modes[0] != mode:
            modes[:] = [mode]
            send(mode_pub, String(data=mode))

    def publish_robot(step: Any, now: Any) -> None:
        angles = driver.measured_angles()
        transforms = []
        for child, T in robot_frames(angles).items():
            tr = TransformStamped()
            tr.header.stamp = now
            tr.header.frame_id = TORSO_FRAME
            tr.child_frame_id = child
            tr.transform.translation.x, tr.transform.translation.y, tr.transform.translation.z = (
                float(v) for v in T[:3, 3]
            )
            w, x, y, z = quaternion_from_matrix(T[:3, :3])
            tr.transform.rotation.x, tr.transform.rotation.y = float(x), float(y)
            tr.transform.rotation.z, tr.transform.rotation.w = float(z), float(w)
            transforms.append(tr)
        send(broadcaster, transforms)
        info = step.info
        if len(info.polygon) and np.all(np.isfinite(info.com_xy)):
            frame_id = SUPPORT_FRAMES.get(info.support, "l_sole")
            com = _marker(Marker, now, frame_id, 0, Marker.SPHERE, (1.0, 0.3, 0.1))
            com.pose.position.x, com.pose.position.y = float(info.com_xy[0]), float(info.com_xy[1])
            com.scale.x = com.scale.y = com.scale.z = 0.02
            hull = _marker(Marker, now, frame_id, 1, Marker.LINE_STRIP, (0.1, 0.6, 1.0))
            hull.scale.x = 0.005
            ring = [*info.polygon, info.polygon[0]]
            hull.points = [Point(x=float(x), y=float(y), z=0.0) for x, y in ring]
            send(marker_pub, MarkerArray(markers=[com, hull]))

    rospy.Subscriber(SUPPORT_STATE_TOPIC, String, on_support, queue_size=1)
    for chain, topic in TARGET_TOPICS.items():
        rospy.Subscriber(topic, PointStamped, on_point, callback_args=chain, queue_size=1, tcp_nodelay=True)
    driver.start()
    rospy.loginfo("nao_controller: %s backend, %s solver, %.0f Hz", robot.name, config.solver, config.rate_hz)
    counts: dict[str, int] = {}
    summary: dict[str, Any] = {"fell": False, "max_tilt_deg": 0.0}
    viz_period = 1.0 / float(opts["viz_rate"]) if float(opts["viz_rate"]) > 0 else math.inf
    last_viz = -math.inf
    try:
        while not stopping():
            with cond:
                while not stopping():
                    now = time.monotonic() - t0
                    due = clock.due(bool(fresh))
                    if now >= due:
                        break
                    cond.wait(min(due - now, 0.05))
                taken = fresh[0] if fresh else None
                fresh.clear()
            if stopping():
                break
            clock.ticked(now)
            tick_start = time.perf_counter()
            step = driver.step(now, taken, on_command)
            tick_us = (time.perf_counter() - tick_start) * 1e6
            counts[step.mode] = counts.get(step.mode, 0) + 1
            summary["fell"] = summary["fell"] or step.state.fell
            ax, ay = step.state.torso_angle_x, step.state.torso_angle_y
            if ax is not None and ay is not None and math.isfinite(ax) and math.isfinite(ay):
                summary["max_tilt_deg"] = max(summary["max_tilt_deg"], math.degrees(math.hypot(ax, ay)))
            stamp = rospy.Time.now()
            readings = driver.measured_angles()
            send(state_pub, joint_state(stamp, [readings[n] for n in JOINT_NAMES]))
            if now - last_viz >= viz_period:
                last_viz = now
                publish_robot(step, stamp)
            if live is not None and driver.controller is not None:
                measured = np.array([readings[n] for n in JOINT_NAMES])
                live.on_tick(
                    TickEvent(now, tick_us, driver.controller, step.info, step.state, measured, None, 0)
                )
    finally:
        print("nao_controller: stopping: landing, easing to StandInit, resting", file=sys.stderr, flush=True)
        driver.stop(stop_ease_s=float(opts["stop_time"]))
        ticks = ", ".join(f"{mode} {n}" for mode, n in counts.items())
        print(
            f"nao_controller: stopped; {robot.name} robot; ticks: {ticks or 'none'}; "
            f"fell: {'yes' if summary['fell'] else 'no'}; max torso tilt {summary['max_tilt_deg']:.1f} deg",
            file=sys.stderr,
            flush=True,
        )
        if live is not None:
            live.close()


def _live_view(spec: str) -> Any:
    """The :class:`naoteleop.view.server.LiveView` that ``_view:=[HOST:]PORT`` asks for, or None."""
    if not spec:
        return None
    from naoteleop.view.server import serve_live

    return serve_live(spec, "nao_controller")


def _marker(marker_type: Any, stamp: Any, frame_id: str, ident: int, kind: int, rgb: Sequence[float]) -> Any:
    m = marker_type()
    m.header.stamp = stamp
    m.header.frame_id = frame_id
    m.ns = "nao_controller"
    m.id = ident
    m.type = kind
    m.action = marker_type.ADD
    m.pose.orientation.w = 1.0
    m.color.r, m.color.g, m.color.b, m.color.a = (float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0)
    return m
