"""An MCAP file of ROS 2 messages (rosbag2's storage format), written whole or not at all.

`RosRecording` registers each topic's type once (its `ros2msg` schema from `hil.recordings.messages`), writes CDR
messages through `mcap_ros2`'s writer (the `ros2` profile, zstd chunks) with the log time equal to the message's
stamp, and counts them per topic. It writes `OUT.part` and renames it to `OUT` on `close()`; an error on the way
removes the part file, so a reader never meets a half-written recording under the name it was asked for.
"""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path
from typing import IO, Any

from mcap_ros2.writer import Writer

from hil.errors import InputError
from hil.recordings.messages import Message, definition


class RosRecording:
    """Messages by topic into one MCAP file; `topics` holds each topic's type, `counts` its messages."""

    def __init__(self, path: str | Path, *, metadata: dict[str, str] | None = None) -> None:
        self.path = Path(path)
        self._part = self.path.with_name(self.path.name + ".part")
        try:
            self._file: IO[bytes] = open(self._part, "wb")
        except OSError as err:
            raise InputError(f"cannot write: {err.strerror}", path=str(self.path)) from None
        self._writer = Writer(self._file)
        self._schemas: dict[str, Any] = {}
        self.topics: dict[str, str] = {}
        self.counts: Counter[str] = Counter()
        if metadata:
            self._writer.add_metadata("hil", metadata)

    def write(self, topic: str, type_name: str, message: Message, t_s: float) -> None:
        """One message of `type_name` on `topic`, logged at `t_s` seconds (its stamp)."""
        known = self.topics.setdefault(topic, type_name)
        if known != type_name:
            raise ValueError(f"topic {topic} carries {known}, not {type_name}")
        schema = self._schemas.get(type_name)
        if schema is None:
            schema = self._schemas[type_name] = self._writer.register_msgdef(type_name, definition(type_name))
        ns = max(0, round(t_s * 1e9))
        self._writer.write_message(topic, schema, message, log_time=ns, publish_time=ns,
                                   sequence=self.counts[topic])
        self.counts[topic] += 1

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    def close(self) -> None:
        """Finish the file and give it its name."""
        if self._file.closed:
            return
        try:
            self._writer.finish()
            self._file.close()
            os.replace(self._part, self.path)
        except OSError as err:
            self.abort()
            raise InputError(f"cannot write: {err.strerror}", path=str(self.path)) from None

    def abort(self) -> None:
        """Drop what was written."""
        if not self._file.closed:
            self._file.close()
        self._part.unlink(missing_ok=True)

    def __enter__(self) -> RosRecording:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
