"""ROS 2 bag recording: round trip, rosbags' own reader, a writer killed mid-run, bad files."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from naoteleop.errors import FileFormatError, InvalidInputError, UnknownNameError
from naoteleop.record import (
    OPENNI_JOINTS,
    TARGET_TOPICS,
    BagRecorder,
    read_bag,
    repair_bag,
    scan_mcap,
)

CHAINS = ("LArm", "RArm", "LLeg", "RLeg")
ARM_JOINTS = ("RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw")
START_NS = 1_700_000_000_123_456_789


def _known_run(n: int, seed: int = 1) -> dict:
    """Random data with awkward float64 values (not representable in float32)."""
    rng = np.random.default_rng(seed)
    times = np.arange(n) * 0.01
    positions = rng.normal(size=(n, len(OPENNI_JOINTS), 3)) * 1.2345678901234567
    valid = rng.random((n, len(OPENNI_JOINTS))) > 0.15
    valid[:, 0] = True  # keep the head in every frame so every frame has a message
    targets = {c: rng.normal(size=(n, 3)) / 3.0 for c in CHAINS}
    states = np.array(["double", "left", "right"])[rng.integers(0, 3, n)]
    polygons = [rng.normal(size=(int(rng.integers(3, 9)), 2)) for _ in range(n)]
    commands = rng.normal(size=(n, len(ARM_JOINTS)))
    measured = rng.normal(size=(n, len(ARM_JOINTS)))
    return dict(
        times=times,
        positions=positions,
        valid=valid,
        targets=targets,
        states=states,
        polygons=polygons,
        commands=commands,
        measured=measured,
    )


def _write(path: Path, run: dict) -> None:
    with BagRecorder(path, start_ns=START_NS) as rec:
        for i, t in enumerate(run["times"]):
            rec.write_skeleton(t, OPENNI_JOINTS, run["positions"][i], run["valid"][i])
            rec.write_targets(t, {c: run["targets"][c][i] for c in CHAINS})
            rec.write_support(t, str(run["states"][i]), run["polygons"][i])
            rec.write_joints(t, "commands", ARM_JOINTS, run["commands"][i])
            rec.write_joints(t, "/joint_states", ARM_JOINTS, run["measured"][i])


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("bags") / "run"
    run = _known_run(250)  # 2.5 s of run time: several 1 s chunks
    _write(path, run)
    return path, run


def _check_same(rec, run: dict, n: int) -> None:  # type: ignore[no-untyped-def]
    sk = rec.skeleton
    assert sk.joint_names == OPENNI_JOINTS
    np.testing.assert_allclose(sk.times, run["times"][:n], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(sk.valid, run["valid"][:n])
    # exact float64 where valid; zero (never NaN) where not
    np.testing.assert_array_equal(sk.positions[sk.valid], run["positions"][:n][run["valid"][:n]])
    assert np.all(sk.positions[~sk.valid] == 0.0)
    for c in CHAINS:
        t, p = rec.targets[c]
        np.testing.assert_allclose(t, run["times"][:n], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(p, run["targets"][c][:n])
    _, states = rec.support
    assert states == tuple(run["states"][:n])
    _, polys = rec.polygons
    assert len(polys) == n
    for got, want in zip(polys, run["polygons"][:n], strict=True):
        np.testing.assert_array_equal(got, want.astype(np.float32).astype(np.float64))  # Point32
    for track, key in ((rec.commands, "commands"), (rec.states, "measured")):
        assert track.names == ARM_JOINTS
        np.testing.assert_allclose(track.times, run["times"][:n], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(track.positions, run[key][:n])


def test_round_trip_folder_and_file(written: tuple[Path, dict]) -> None:
    path, run = written
    for given in (path, path / f"{path.name}.mcap"):
        rec = read_bag(given)
        assert rec.complete
        assert rec.start_time_ns == START_NS
        _check_same(rec, run, len(run["times"]))


def test_rosbags_reader_opens_clean_bag(written: tuple[Path, dict]) -> None:
    """rosbags' own AnyReader (metadata.yaml + indexed MCAP): the 'opens in ros2 bag' proxy."""
    from rosbags.highlevel import AnyReader

    path, run = written
    n = len(run["times"])
    with AnyReader([path]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types["/tf"] == "tf2_msgs/msg/TFMessage"
        assert types["/joint_states"] == "sensor_msgs/msg/JointState"
        assert types["/nao_support_polygon"] == "geometry_msgs/msg/PolygonStamped"
        for topic in (*TARGET_TOPICS.values(), "/tf", "/joint_commands", "/joint_states"):
            assert counts[topic] == n
        assert reader.start_time == START_NS
        conns = [c for c in reader.connections if c.topic == "/tf"]
        frames = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
    tf = frames[7].transforms
    assert all(tr.header.frame_id == "openni_depth_frame" for tr in tf)
    names = [tr.child_frame_id for tr in tf]
    assert names == [j for j, ok in zip(OPENNI_JOINTS, run["valid"][7], strict=True) if ok]
    tr = tf[0]
    assert (tr.transform.rotation.w, tr.transform.rotation.x) == (1.0, 0.0)
    stamp = tr.header.stamp.sec * 10**9 + tr.header.stamp.nanosec
    assert stamp == START_NS + 70_000_000


_WRITER = textwrap.dedent(
    """
    import sys
    import time
    import numpy as np
    from naoteleop.record import BagRecorder, OPENNI_JOINTS

    def frame(i):
        rng = np.random.default_rng(i)
        return rng.normal(size=(15, 3)), rng.normal(size=3), rng.normal(size=5)

    rec = BagRecorder(sys.argv[1], chunk_seconds=1.0, start_ns=0)
    i = 0
    while True:
        t = i * 0.01
        pos, target, q = frame(i)
        rec.write_skeleton(t, OPENNI_JOINTS, pos)
        rec.write_targets(t, {"RArm": target})
        rec.write_support(t, "left" if (i // 50) % 2 else "double")
        rec.write_joints(t, "commands", ["a", "b", "c", "d", "e"], q)
        print(i, flush=True)
        i += 1
        time.sleep(0.01)
    """
)


def test_killed_writer_leaves_readable_bag(tmp_path: Path) -> None:
    path = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE, text=True, env=env
    )
    last = -1
    try:
        assert proc.stdout is not None
        deadline = time.monotonic() + 30.0
        for line in proc.stdout:  # ticks written so far (a lower bound: it keeps going)
            last = int(line)
            if last >= 220 or time.monotonic() > deadline:  # 2.2 s of run time written
                break
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert last >= 220, "writer did not get going"

    provisional = _yaml(path / "metadata.yaml")["rosbag2_bagfile_information"]  # written at the flushes
    from rosbags.highlevel import AnyReader, AnyReaderError

    with pytest.raises(AnyReaderError, match="magic"), AnyReader([path]) as reader:  # it needs the footer
        list(reader.messages())

    rec = read_bag(path)
    assert not rec.complete
    n = len(rec.skeleton.times)
    # Chunks flush at least every 1 s of run time: at most 1 s (+1 tick) of what was written is lost.
    assert (n - 1) * 0.01 >= last * 0.01 - 1.0 - 0.011
    np.testing.assert_allclose(rec.skeleton.times, np.arange(n) * 0.01, rtol=0, atol=1e-9)
    for i in range(n):
        pos = _frame(i)[0]
        np.testing.assert_array_equal(rec.skeleton.positions[i], pos)
    t, p = rec.targets["RArm"]
    assert len(t) >= n - 1
    for i in range(len(t)):
        np.testing.assert_array_equal(p[i], _frame(i)[1])
    assert rec.support[1] == tuple("left" if (i // 50) % 2 else "double" for i in range(len(rec.support[1])))
    assert len(rec.commands.times) >= n - 1
    # the provisional metadata.yaml counts what was flushed and has the layout rosbags writes on close
    counts = {
        x["topic_metadata"]["name"]: x["message_count"] for x in provisional["topics_with_message_count"]
    }
    assert counts["/tf"] == n and counts["/nao_right_arm"] == len(t)
    assert provisional["message_count"] == len(scan_mcap(path)[0]) == sum(counts.values())
    assert provisional["relative_file_paths"] == ["killed.mcap"]

    fixed = repair_bag(path, tmp_path / "repaired")
    with AnyReader([fixed]) as reader:
        assert reader.message_count == len(scan_mcap(path)[0])
    again = read_bag(fixed)
    assert again.complete
    np.testing.assert_array_equal(again.skeleton.positions, rec.skeleton.positions)


def _yaml(path: Path) -> dict:
    from ruamel.yaml import YAML

    return YAML(typ="safe").load(path.read_text())


def _keys(d: object) -> object:
    if isinstance(d, dict):
        return {k: _keys(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_keys(v) for v in d[:1]]
    return type(d).__name__


def test_provisional_metadata_layout_matches_rosbags(tmp_path: Path, written: tuple[Path, dict]) -> None:
    path = tmp_path / "open"
    rec = BagRecorder(path, start_ns=START_NS)
    rec.write_skeleton(0.0, OPENNI_JOINTS, np.zeros((15, 3)))
    rec.flush()
    provisional = _yaml(path / "metadata.yaml")
    rec.close()
    final = _yaml(path / "metadata.yaml")
    assert _keys(provisional) == _keys(final) == _keys(_yaml(written[0] / "metadata.yaml"))
    assert provisional == final  # same content once everything is flushed


def _frame(i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(i)
    return rng.normal(size=(15, 3)), rng.normal(size=3), rng.normal(size=5)


def test_bad_files_raise_file_format_error(tmp_path: Path, written: tuple[Path, dict]) -> None:
    missing = tmp_path / "nope"
    with pytest.raises(FileFormatError, match="nope"):
        read_bag(missing)
    empty_dir = tmp_path / "emptydir"
    empty_dir.mkdir()
    with pytest.raises(FileFormatError, match="emptydir"):
        read_bag(empty_dir)
    text = tmp_path / "notes.mcap"
    text.write_text("hello, not a bag\n")
    with pytest.raises(FileFormatError, match=r"notes\.mcap"):
        read_bag(text)
    # a complete bag with garbage written over a chunk header
    path, _ = written
    data = bytearray((path / f"{path.name}.mcap").read_bytes())
    first_chunk = 8 + 9 + int.from_bytes(data[9:17], "little")  # the record after the header
    assert data[first_chunk] == 0x06
    data[first_chunk + 1 : first_chunk + 9] = (2**62).to_bytes(8, "little")  # chunk length absurd
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(data))
    # an absurd length reads as a truncated tail: nothing after it, but no crash
    rec = read_bag(bad)
    assert len(rec.skeleton.times) == 0 and not rec.complete
    data2 = bytearray((path / f"{path.name}.mcap").read_bytes())
    start = first_chunk + 9  # chunk body
    data2[start + 24 + 4 : start + 24 + 8] = b"\xff\xff\xff\x7f"  # compression string length
    bad2 = tmp_path / "corrupt2.mcap"
    bad2.write_bytes(bytes(data2))
    with pytest.raises(FileFormatError, match=r"corrupt2\.mcap.*offset"):
        read_bag(bad2)


def test_recorder_rejects_bad_input(tmp_path: Path) -> None:
    with BagRecorder(tmp_path / "b") as rec:
        pos = np.zeros((15, 3))
        pos[3] = np.nan
        with pytest.raises(InvalidInputError, match="left_shoulder"):
            rec.write_skeleton(0.0, OPENNI_JOINTS, pos)
        valid = np.ones(15, dtype=bool)
        valid[3] = False
        rec.write_skeleton(0.0, OPENNI_JOINTS, pos, valid)  # NaN in an invalid joint is fine
        with pytest.raises(UnknownNameError, match="LArm"):
            rec.write_targets(0.0, {"Head": np.zeros(3)})
        with pytest.raises(InvalidInputError):
            rec.write_targets(0.0, {"LArm": np.array([0.0, np.nan, 0.0])})
        with pytest.raises(UnknownNameError, match="double"):
            rec.write_support(0.0, "both")
        with pytest.raises(UnknownNameError, match="commands"):
            rec.write_joints(0.0, "cmd", ["a"], [0.0])
        with pytest.raises(InvalidInputError):
            rec.write_joints(0.0, "states", ["a", "b"], [0.0])
        with pytest.raises(InvalidInputError):
            rec.write_skeleton(float("nan"), OPENNI_JOINTS, np.zeros((15, 3)))
    rec2 = read_bag(tmp_path / "b")
    assert rec2.skeleton.valid.sum() == 14
    assert np.isfinite(rec2.skeleton.positions).all()
    with pytest.raises(InvalidInputError, match="exists"):
        BagRecorder(tmp_path / "b")


def test_motion_helper(written: tuple[Path, dict]) -> None:
    path, run = written
    motion = read_bag(path).motion()
    assert tuple(motion.joint_names) == OPENNI_JOINTS
    np.testing.assert_array_equal(np.asarray(motion.valid), run["valid"])
    np.testing.assert_array_equal(motion.positions[motion.valid], run["positions"][run["valid"]])
    np.testing.assert_allclose(float(motion.fps), 100.0, rtol=1e-6)


def test_motion_helper_fills_missing_joints(tmp_path: Path) -> None:
    some = OPENNI_JOINTS[:5]
    with BagRecorder(tmp_path / "partial") as rec:
        for i in range(3):
            rec.write_skeleton(i / 30, some, np.full((5, 3), float(i)))
    motion = read_bag(tmp_path / "partial").motion()
    assert set(motion.joint_names) == set(OPENNI_JOINTS)
    cols = [motion.joint_names.index(n) for n in some]
    assert motion.valid[:, cols].all() and motion.valid.sum() == 15
    np.testing.assert_array_equal(motion.positions[2, cols], np.full((5, 3), 2.0))


def test_each_message_is_one_frame(tmp_path: Path) -> None:
    """Frames whose joint sets do not overlap stay apart: a naoteleop message is a frame even when
    no joint repeats (openni_tracker's one-joint messages are grouped, see test_bag_source)."""
    halves = (OPENNI_JOINTS[:7], OPENNI_JOINTS[7:])
    with BagRecorder(tmp_path / "halves", start_ns=START_NS) as rec:
        for i in range(6):
            names = halves[i % 2]
            rec.write_skeleton(i * 0.01, names, np.full((len(names), 3), float(i)))
    sk = read_bag(tmp_path / "halves").skeleton
    np.testing.assert_allclose(sk.times, np.arange(6) * 0.01, rtol=0, atol=1e-9)
    for i in range(6):
        want = np.isin(OPENNI_JOINTS, halves[i % 2])
        np.testing.assert_array_equal(sk.valid[i], want)
        assert np.all(sk.positions[i][want] == float(i))


def test_reads_foreign_zstd_bag(tmp_path: Path) -> None:
    """A bag from another recorder (rosbags directly, zstd-compressed chunks, no naoteleop meta
    topic, robot frames mixed into /tf, an unrelated topic)."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    path = tmp_path / "foreign"
    t0 = 5_000_000_000
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        tf = writer.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=ts)
        other = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        for i in range(4):
            stamp = T["builtin_interfaces/msg/Time"](sec=5, nanosec=i * 1000)

            def tr(parent: str, child: str, x: float, stamp=stamp) -> object:  # type: ignore[no-untyped-def]
                return T["geometry_msgs/msg/TransformStamped"](
                    header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=parent),
                    child_frame_id=child,
                    transform=T["geometry_msgs/msg/Transform"](
                        translation=T["geometry_msgs/msg/Vector3"](x=x, y=0.5, z=-0.25),
                        rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    ),
                )

            msg = T["tf2_msgs/msg/TFMessage"](
                transforms=[tr("/openni_depth_frame", "/torso", i + 0.125), tr("base_link", "odom", 9.0)]
            )
            writer.write(tf, t0 + i * 1000, ts.serialize_cdr(msg, "tf2_msgs/msg/TFMessage"))
            writer.write(
                other,
                t0 + i * 1000,
                ts.serialize_cdr(T["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String"),
            )
    rec = read_bag(path)
    assert rec.start_time_ns == t0
    assert rec.skeleton.joint_names == ("torso",)
    np.testing.assert_allclose(rec.skeleton.times, np.arange(4) * 1e-6, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(rec.skeleton.positions[:, 0, 0], np.arange(4) + 0.125)
    assert rec.extra_topics == {"/chatter": 4}
    assert rec.complete


def test_missing_rosbags_names_the_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from naoteleop.errors import DependencyMissingError

    for name in ("rosbags", "rosbags.rosbag2", "rosbags.typesys"):
        monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(DependencyMissingError, match=r"naoteleop\[bag\]"):
        BagRecorder(tmp_path / "x")
