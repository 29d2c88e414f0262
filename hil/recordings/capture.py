"""A radar capture (a recording or a raw dump of a data port) as an MCAP of ROS 2 point clouds.

Every frame the decoder accepts becomes one sensor_msgs/msg/PointCloud2 on `/radar/points` in frame `radar`, the
module's own (TI's: x right, y along boresight, z up), with the fields x, y, z, doppler, snr of `hil.radar.cloud`.
Given the board slot the capture came from, the topic is `/radar_<k>/points` in frame `radar_<k>`, and `/tf`
carries `ring` -> `radar_<k>` from the board description with every cloud, so the cloud shows in the ring's frame.
Stamps: a recording's arrival times (seconds after it started, as `hil capture export --jsonl` gives them); a raw
dump has none, so its frames are stamped in their order at a nominal period.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.board import Board
from hil.radar.capture import decode_file
from hil.radar.cloud import cloud
from hil.recordings import messages as msg
from hil.recordings.writer import RosRecording

#: The period a raw dump's frames are stamped at when none is given (a dump has no arrival times).
RAW_PERIOD_S = 0.1


@dataclass
class CaptureExport:
    """What an export wrote."""

    path: str
    source: str
    kind: str                 # "recording" or "raw"
    format: str
    frames: int
    points: int
    topics: dict[str, str] = field(default_factory=dict)     # topic -> type
    counts: dict[str, int] = field(default_factory=dict)     # topic -> messages

    def line(self) -> str:
        topics = ", ".join(f"{t} {self.counts.get(t, 0)}" for t in self.topics) or "no topic"
        return (f"{self.path}: {self.frames} frames, {self.points} points from {self.source} ({self.kind}, "
                f"{self.format}); {topics}")


def radar_frame(slot: int | None) -> str:
    """The tf frame of a radar module: `radar_<k>` for board slot k, `radar` when the slot is not known."""
    return "radar" if slot is None else f"radar_{slot}"


def export_capture(source: str | Path, out: str | Path, *, format: str | None = None, slot: int | None = None,
                   board: Board | None = None, raw_period_s: float = RAW_PERIOD_S) -> CaptureExport:
    """Decode `source` and write its clouds to the MCAP `out`; `slot` (with `board`) places them on the ring.
    Bad input is an `InputError` before `out` exists."""
    frame_id = radar_frame(slot)
    topic = f"/{frame_id}/points"
    mount = None
    if slot is not None:
        if board is None:
            raise ValueError("a slot needs the board that places it")
        mount = board.slot(slot).extrinsic()
    recording = RosRecording(out, metadata={"source": str(source), "frame": frame_id})
    count = {"frames": 0, "points": 0}

    def write(frame: Any) -> None:
        t = frame.arrival_time if frame.arrival_time is not None else count["frames"] * raw_period_s
        points = cloud(frame)
        if mount is not None:
            recording.write("/tf", msg.TF, msg.tf_message([msg.transform("ring", frame_id, mount, t)]), t)
        recording.write(topic, msg.POINT_CLOUD, msg.point_cloud(points, t, frame_id), t)
        count["frames"] += 1
        count["points"] += len(points)

    with recording:
        summary = decode_file(source, format=format, on_frame=write)
    return CaptureExport(str(out), str(source), summary.kind, summary.format, count["frames"], count["points"],
                         dict(recording.topics), dict(recording.counts))
