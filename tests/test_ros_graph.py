"""The ROS 1 graph for real: rosmaster, ``kinect_to_nao_publisher`` and ``nao_controller`` run as
processes of .venv-ros (Debian's rospy), fed by an openni_tracker stand-in or by ``rosbag play`` of
a bag ``naoteleop export-tf`` wrote; a recorder process writes what the graph publishes."""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosgraph import ROS_PYTHON, RosGraph, read_records, wait_until

from naoteleop import cli, nao, retarget
from naoteleop.ros.tools import load_with_lead_in

LEAD_IN_S = 2.0  # the person stands still first while the controller takes the first posture
START_NS = 1_700_000_000_000_000_000  # the stand-in's --stamps clip origin
TARGETS = {
    "/nao_left_arm": "LArm",
    "/nao_right_arm": "RArm",
    "/nao_left_leg": "LLeg",
    "/nao_right_leg": "RLeg",
}
RECORDED = (
    *TARGETS,
    "/nao_support_state",
    "/nao_support_polygon",
    "/nao_suport_poligon",
    "/joint_states",
    "/joint_commands",
    "/nao_controller/mode",
    "/nao_controller/markers",
)


@pytest.fixture
def graph(tmp_path: Path) -> Iterator[RosGraph]:
    g = RosGraph(tmp_path)
    try:
        yield g
    finally:
        g.close()


def _start_graph(g: RosGraph, *controller_args: str, record: tuple[str, ...] = RECORDED) -> Path:
    rec = g.workdir / "rec.jsonl"
    g.tool("recorder", "record", str(rec), *record, "--duration", "60")
    g.node("kinect_to_nao_publisher")
    g.node("nao_controller", *controller_args)
    wait_until("the nodes' subscriptions", lambda: g.subscribed("/tf", "/kinect_to_nao_publisher")
               and all(g.subscribed(t, "/nao_controller") for t in TARGETS), timeout_s=40)  # fmt: skip
    wait_until("the controller ticking", lambda: _topic(read_records(rec), "/joint_states"), timeout_s=40)
    return rec


def _topic(records: list[dict[str, Any]], topic: str) -> list[dict[str, Any]]:
    return [r for r in records if r["topic"] == topic]


def _joint(records: list[dict[str, Any]], name: str) -> np.ndarray:
    return np.array([r["position"][r["name"].index(name)] for r in records])


ARM_JOINTS = (*nao.joint_names("LArm"), *nao.joint_names("RArm"))


def _arms_at_stand_init(record: dict[str, Any], tolerance: float = 2e-3) -> bool:
    """The arms at StandInit (while the graph runs the legs stay under the balance, which keeps
    its own double-support stance; they ease to StandInit too when the controller stops)."""
    return all(
        abs(record["position"][record["name"].index(n)] - nao.STAND_INIT[n]) < tolerance for n in ARM_JOINTS
    )


def test_live_tf_drives_the_graph_first_user_keeps_control_silence_holds_then_eases(graph: RosGraph) -> None:
    rec = _start_graph(graph, "_backend:=kinematic")
    # user 1 raises the right arm; user 2 (1 m aside, 0.45 s later) raises the left arm
    publisher = graph.tool(
        "publisher", "publish", "synthetic:right-arm-raise", "synthetic:left-arm-raise",
        "--stamps", "clip", "--second-delay", "0.45", "--lead-in", str(LEAD_IN_S),
    )  # fmt: skip
    assert publisher.wait(timeout=60) == 0, graph.log("publisher")
    silent_at = time.time_ns()
    wait_until(
        "the arms eased to StandInit",
        lambda: (c := _topic(read_records(rec), "/joint_commands")) and _arms_at_stand_init(c[-1]),
        timeout_s=20,
    )
    records = read_records(rec)

    # the four targets are retarget.retarget's on user 1's motion, frame by frame
    motion = load_with_lead_in("synthetic:right-arm-raise", LEAD_IN_S)
    reference = retarget.retarget(motion)
    frame_of = {START_NS + round(float(t) * 1e9): i for i, t in enumerate(motion.times - motion.times[0])}
    worst = 0.0
    for topic, chain in TARGETS.items():
        received = _topic(records, topic)
        assert len(received) >= 0.95 * len(motion), f"{topic}: {len(received)} of {len(motion)} frames"
        for r in received:
            assert r["stamp_ns"] in frame_of, f"{topic}: stamp {r['stamp_ns']} is not user 1's"
            assert r["frame_id"] == "torso"
            worst = max(
                worst,
                float(np.max(np.abs(np.array(r["xyz"]) - reference.points[chain][frame_of[r["stamp_ns"]]]))),
            )
    assert worst < 1e-6, worst

    # the measured right arm rises sideways (ShoulderRoll toward -76 deg); the left one, which
    # only user 2 raised, stays down
    states = _topic(records, "/joint_states")
    right_roll = _joint(states, "RShoulderRoll")
    assert right_roll.min() < nao.STAND_INIT["RShoulderRoll"] - 0.8
    assert _joint(states, "LShoulderRoll").max() < nao.STAND_INIT["LShoulderRoll"] + 0.2

    # silence: hold, then ease to StandInit about loss_timeout (0.5 s) after the last frame
    modes = [(r["data"], r["wall_ns"]) for r in _topic(records, "/nao_controller/mode")]
    names = [m for m, _ in modes]
    assert "track" in names
    after = names[len(names) - 1 - names[::-1].index("track") :]
    assert after[:3] == ["track", "hold", "ease"], names
    last_target = max(r["wall_ns"] for r in _topic(records, "/nao_right_arm"))
    eased_at = next(t for m, t in modes if m == "ease" and t > last_target)
    assert 0.3e9 < eased_at - last_target < 1.5e9
    assert eased_at < silent_at + 1.5e9
    commands = _topic(records, "/joint_commands")
    q = np.array([[r["position"][r["name"].index(n)] for n in nao.BODY_JOINTS] for r in commands])
    assert np.all(np.isfinite(q))
    lower = np.array([nao.JOINTS[n].lower for n in nao.BODY_JOINTS])
    upper = np.array([nao.JOINTS[n].upper for n in nao.BODY_JOINTS])
    assert np.all((q >= lower - 1e-9) & (q <= upper + 1e-9))

    # support state and polygon (both spellings) per frame; the controller's markers
    assert {r["data"] for r in _topic(records, "/nao_support_state")} == {"double"}
    for topic in ("/nao_support_polygon", "/nao_suport_poligon"):
        polygons = _topic(records, topic)
        assert len(polygons) >= 0.95 * len(motion) and all(len(p["points"]) >= 4 for p in polygons)
    markers = _topic(records, "/nao_controller/markers")
    assert markers and all(len(m["markers"]) == 2 for m in markers)


def test_rosbag_play_drives_the_graph_and_rosnode_kill_rests_the_virtual_nao(
    graph: RosGraph, virtual: Any, tmp_path: Path
) -> None:
    bag = tmp_path / "right-arm-raise.bag"
    assert cli.main(["export-tf", "synthetic:right-arm-raise", str(bag), "--lead-in", str(LEAD_IN_S)]) == 0
    rec = _start_graph(graph, "_backend:=naoqi", f"_url:={virtual.url}", record=("/tf", "/joint_states"))
    player = graph.start("rosbag", ["rosbag", "play", "--wait-for-subscribers", str(bag)])

    def right_roll_sent() -> list[float]:
        out = []
        for call in list(virtual.calls):
            if call.method == "setAngles" and "RShoulderRoll" in call.args[0]:
                out.append(float(call.args[1][list(call.args[0]).index("RShoulderRoll")]))
        return out

    wait_until(
        "the arm raised on the virtual NAO",
        lambda: (r := right_roll_sent()) and min(r) < nao.STAND_INIT["RShoulderRoll"] - 0.5,
        timeout_s=45,
    )
    # the bag's skeleton went through the graph: the recorder saw its tf and the robot's
    children = {c for r in _topic(read_records(rec), "/tf") for _, c in r["transforms"]}
    assert {"right_hand_1", "l_gripper", "r_gripper", "l_sole", "r_sole"} <= children

    killed_at = time.perf_counter_ns()
    kill = subprocess.run(
        ["rosnode", "kill", "/nao_controller"], env=graph.env, capture_output=True, timeout=30
    )
    assert kill.returncode == 0, kill.stderr
    assert graph.procs["nao_controller"].wait(timeout=30) == 0, graph.log("nao_controller")
    player.wait(timeout=30)
    calls = list(virtual.calls)
    after = [c for c in calls if c.time_ns > killed_at]
    sets = [c for c in after if c.method == "setAngles"]
    rests = [i for i, c in enumerate(after) if c.method == "rest"]
    assert sets and rests, [c.method for c in after]
    last = sets[-1]
    sent = dict(zip(last.args[0], last.args[1], strict=True))
    assert max(abs(sent[n] - nao.STAND_INIT[n]) for n in nao.BODY_JOINTS if n in sent) < 2e-3
    assert after.index(last) < rests[-1]  # StandInit first, then rest
    assert not [c for c in after[rests[-1] + 1 :] if c.method == "setAngles"]


def _view_url(log: str) -> str:
    return next((w for w in log.split() if w.startswith("http://127.0.0.1:")), "")


def test_controller_node_serves_the_live_view_of_what_it_drives(graph: RosGraph, tmp_path: Path) -> None:
    """``_view:=127.0.0.1:0``: the node serves the 3-D view; a real headless Chromium sees the NAO
    drawn, then moved by the graph's targets, and the page asks only the node's own server."""
    from test_view_browser import SIZE, changed_pixels, drawn_canvas, only_loopback, wait_text

    from naoteleop.view.browser import Browser

    _start_graph(graph, "_backend:=kinematic", "_view:=127.0.0.1:0", record=("/joint_states",))
    url = wait_until("the view's address in the node's log", lambda: _view_url(graph.log("nao_controller")))
    moved = 0
    with Browser(*SIZE, timeout_s=120.0) as browser:
        browser.open(url + "/", settle_s=0.5)
        wait_text(browser, "run time")
        browser.dismiss_notifications()
        still = drawn_canvas(browser, tmp_path / "ros-still.png")  # no target yet: the robot stands
        publisher = graph.tool(
            "publisher", "publish", "synthetic:right-arm-raise", "--stamps", "clip", "--lead-in", "0.5"
        )
        while publisher.poll() is None:  # the arm rises while the clip plays
            shot = drawn_canvas(browser, tmp_path / "ros-moving.png")
            moved = max(moved, changed_pixels(still, shot))
        assert publisher.returncode == 0, graph.log("publisher")
        assert only_loopback(browser.requests, url) == []
    assert moved > 100, moved  # the arm the graph raised moved in the picture
    graph.procs["nao_controller"].send_signal(signal.SIGINT)
    assert graph.procs["nao_controller"].wait(timeout=60) == 0, graph.log("nao_controller")


@pytest.mark.parametrize("handler", ["naoteleop", "rospy"])
def test_ctrl_c_inside_a_publish_shuts_the_node_down(graph: RosGraph, handler: str) -> None:
    """SIGINT while the main thread holds a publisher connection's lock (inside a ``publish``):
    the nodes' handler (:func:`naoteleop.ros.nodes._init_node`) shuts the node down once the lock
    is free; rospy's own handler, which runs the shutdown inside the signal handler, deadlocks
    there (the probe shows the hang it guards against is real)."""
    # in a folder of its own: beside tests/rosgraph.py, that file would shadow ROS's rosgraph
    probe = Path(__file__).parent / "ros_scripts" / "signal_probe.py"
    name = f"probe-{handler}"
    proc = graph.start(name, [str(ROS_PYTHON), str(probe), handler])
    if handler == "naoteleop":
        assert proc.wait(timeout=60) == 0, graph.log(name)
        assert graph.log(name).splitlines()[-2:] == ["released", "shut down"], graph.log(name)
        return
    try:
        wait_until("the probe holding the lock", lambda: "holding" in graph.log(name), timeout_s=40)
        time.sleep(8.0)  # far past the probe's 0.5 s with the lock held
        assert proc.poll() is None and "released" not in graph.log(name), graph.log(name)
    finally:
        proc.kill()
        proc.wait()
