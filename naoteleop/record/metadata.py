"""The provisional ``metadata.yaml`` of a bag being written, and the small YAML emitter it uses.

rosbags writes ``metadata.yaml`` only when its writer closes; a run killed before that leaves a bag
folder without one, which ``ros2 bag`` and rosbags' reader refuse. :class:`~naoteleop.record.BagRecorder`
therefore refreshes a provisional one at each flush, in the layout rosbags writes on close (version
8). It is emitted by :func:`yaml_lines` (about 0.1 ms) rather than ruamel.yaml (about 10 ms, a missed
100 Hz tick at every flush).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from naoteleop.record.topics import BAG_VERSION


def yaml_scalar(value: object) -> str:
    """One YAML scalar: null, true/false, an int, else a double-quoted string."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    return json.dumps(str(value))  # a JSON string is a valid YAML double-quoted scalar


def yaml_lines(value: object, indent: int = 0) -> list[str]:
    """Block-style YAML for nested dicts/lists of str/int/bool/None (the metadata.yaml subset)."""
    pad = " " * indent
    lines: list[str] = []
    if isinstance(value, dict):
        for key, item in value.items():
            if isinstance(item, dict) and item:
                lines.append(f"{pad}{key}:")
                lines.extend(yaml_lines(item, indent + 2))
            elif isinstance(item, list) and item:
                lines.append(f"{pad}{key}:")
                lines.extend(yaml_lines(item, indent))
            elif isinstance(item, (dict, list)):
                lines.append(f"{pad}{key}: {'{}' if isinstance(item, dict) else '[]'}")
            else:
                lines.append(f"{pad}{key}: {yaml_scalar(item)}")
    elif isinstance(value, list):
        for item in value:
            if isinstance(item, (dict, list)) and item:
                sub = yaml_lines(item, indent + 2)
                lines.append(f"{pad}- {sub[0][indent + 2 :]}")
                lines.extend(sub[1:])
            else:
                lines.append(f"{pad}- {yaml_scalar(item)}")
    return lines


def write_provisional_metadata(
    folder: Path,
    mcap_name: str,
    connections: Iterable[Any],
    counts: Mapping[str, int],
    start_ns: int,
    end_ns: int,
) -> None:
    """Write ``folder/metadata.yaml`` (atomically, through a temporary file) as rosbags writes it on
    close, for the messages flushed so far.

    Args:
        folder: the bag folder.
        mcap_name: the name of its .mcap file.
        connections: rosbags ``Connection`` objects (topic, msgtype, digest), in writing order.
        counts: topic -> messages flushed.
        start_ns, end_ns: stamps of the first and last message [ns since the Unix epoch].
    """
    from rosbags.rosbag2.metadata import dump_qos_v8

    duration = max(0, end_ns - start_ns)
    count = sum(counts.values())
    info = {
        "version": BAG_VERSION,
        "storage_identifier": "mcap",
        "relative_file_paths": [mcap_name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start_ns},
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": c.topic,
                    "type": c.msgtype,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": dump_qos_v8([]),
                    "type_description_hash": c.digest,
                },
                "message_count": counts[c.topic],
            }
            for c in connections
        ],
        "compression_format": "",
        "compression_mode": "",
        "files": [
            {
                "path": mcap_name,
                "starting_time": {"nanoseconds_since_epoch": start_ns},
                "duration": {"nanoseconds": duration},
                "message_count": count,
            }
        ],
        "custom_data": None,
        "ros_distro": "rosbags",
    }
    text = "\n".join(yaml_lines({"rosbag2_bagfile_information": info})) + "\n"
    tmp = folder / "metadata.yaml.tmp"
    tmp.write_text(text, "utf8")
    tmp.replace(folder / "metadata.yaml")
