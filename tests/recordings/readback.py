"""Reading a recording back as a ROS 2 tool would: the mcap library with its ROS 2 decoder, nothing of ours."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


@dataclass(frozen=True)
class Read:
    """One message as read back."""

    type: str             # the schema's name, "sensor_msgs/msg/PointCloud2"
    encoding: str         # the schema's encoding ("ros2msg") / the channel's ("cdr")
    log_time_s: float
    message: Any


def read_back(path: str | Path) -> dict[str, list[Read]]:
    """Every message of the MCAP at `path` by topic, in log-time order."""
    out: dict[str, list[Read]] = defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            out[channel.topic].append(Read(schema.name, f"{schema.encoding}/{channel.message_encoding}",
                                           message.log_time / 1e9, decoded))
    return dict(out)


def profile(path: str | Path) -> str:
    with open(path, "rb") as f:
        return make_reader(f).get_header().profile


def matrix(transform: Any) -> np.ndarray:
    """4x4 of a decoded geometry_msgs/Transform."""
    q, p = transform.rotation, transform.translation
    x, y, z, w = q.x, q.y, q.z, q.w
    m = np.eye(4)
    m[:3, :3] = ((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
                 (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
                 (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))
    m[:3, 3] = (p.x, p.y, p.z)
    return m


def chain(transforms: list[Any], child: str, root: str) -> np.ndarray:
    """The 4x4 taking points in `child` into `root`, composed along a TFMessage's parent links."""
    by_child = {t.child_frame_id: t for t in transforms}
    m = np.eye(4)
    while child != root:
        t = by_child[child]
        m = matrix(t.transform) @ m
        child = t.header.frame_id
    return m
