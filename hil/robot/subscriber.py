"""A minimal RTDE output subscriber in pure Python: the latest actual_q, actual_TCP_pose and controller timestamp.

It speaks protocol 2 on port 30004 with `hil.robot.rtde`: request the protocol, read the controller version (for
the default rate: 500 Hz on e-Series, 125 Hz on CB3), set up one output recipe, start, then keep the newest data
package. It never holds the GIL in a C call (unlike ur_rtde), so it can run in any process: the emulated radar ring
uses it to know where the flange is, tests use it as an observer independent of ur_rtde. It does not reconnect: a
lost connection shows as `connected == False` and the last sample stays readable.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.errors import DeviceDisconnected, DeviceTimeout, ProtocolError
from hil.robot import rtde
from hil.robot.kinematics import ArmModel, forward

DEFAULT_FIELDS = ("timestamp", "actual_q", "actual_TCP_pose")
RTDE_PORT = 30004
P = rtde.PackageType


@dataclass(frozen=True)
class Sample:
    timestamp: float                    # controller time (s)
    received_at: float                  # host time.monotonic() when the package arrived
    values: dict[str, Any]              # every subscribed field

    @property
    def q(self) -> tuple[float, ...]:
        return self.values["actual_q"]

    @property
    def tcp_pose(self) -> tuple[float, ...]:
        return self.values["actual_TCP_pose"]


class RtdeSubscriber:
    """Subscribe to RTDE outputs of the controller at `host`; `latest()` is the newest sample, never blocking."""

    def __init__(self, host: str, *, port: int = RTDE_PORT, fields: Sequence[str] = DEFAULT_FIELDS,
                 frequency_hz: float | None = None, timeout_s: float = 2.0) -> None:
        self.host, self.port = host, port
        self.fields = tuple(dict.fromkeys(("timestamp", *fields)))
        self.frequency_hz = frequency_hz
        self.timeout_s = timeout_s
        self.version: tuple[int, int, int, int] | None = None
        self.samples_received = 0
        self._sock: socket.socket | None = None
        self._latest: Sample | None = None
        self._connected = False
        self._thread: threading.Thread | None = None

    @property
    def where(self) -> str:
        return f"RTDE {self.host}:{self.port}"

    def start(self) -> RtdeSubscriber:
        """Connect, set up the recipe and start the stream; errors name the controller and what went wrong."""
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
        except OSError as err:
            raise DeviceDisconnected(f"cannot connect: {err}", where=self.where) from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock
        reader = rtde.PackageReader()
        try:
            self._request(reader, rtde.encode_protocol_request(2), P.REQUEST_PROTOCOL_VERSION)
            self.version = rtde.decode_version(self._request(reader, rtde.encode(P.GET_URCONTROL_VERSION),
                                                             P.GET_URCONTROL_VERSION))
            frequency = self.frequency_hz or (500.0 if self.version[0] >= 5 else 125.0)
            reply = self._request(reader, rtde.encode_setup_outputs(self.fields, frequency),
                                  P.CONTROL_PACKAGE_SETUP_OUTPUTS)
            recipe_id, types = rtde.decode_setup_reply(reply)
            # a reply with more or fewer types than fields asked for is refused by `Recipe` below
            missing = [n for n, t in zip(self.fields, types, strict=False) if t == rtde.NOT_FOUND]
            if missing or not recipe_id:
                raise ProtocolError(f"the controller does not have {', '.join(missing) or 'this recipe'}",
                                    where=self.where)
            recipe = rtde.Recipe(recipe_id, self.fields, types)
            if not rtde.decode_success(self._request(reader, rtde.encode(P.CONTROL_PACKAGE_START),
                                                     P.CONTROL_PACKAGE_START)):
                raise ProtocolError("the controller refused to start the stream", where=self.where)
        except BaseException:
            self.close()
            raise
        sock.settimeout(None)
        self._connected = True
        self._thread = threading.Thread(target=self._read, args=(sock, reader, recipe), name="rtde-subscriber",
                                        daemon=True)
        self._thread.start()
        return self

    def _request(self, reader: rtde.PackageReader, package: bytes, reply_kind: int) -> bytes:
        assert self._sock is not None
        self._sock.sendall(package)
        deadline = time.monotonic() + self.timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise DeviceTimeout(f"no reply to package {chr(package[2])!r} within {self.timeout_s} s",
                                    where=self.where)
            self._sock.settimeout(remaining)
            try:
                data = self._sock.recv(65536)
            except TimeoutError:
                continue
            if not data:
                raise DeviceDisconnected(f"closed while waiting for the reply to {chr(package[2])!r}",
                                         where=self.where)
            for kind, payload in reader.feed(data):
                if kind == reply_kind:
                    return payload

    def _read(self, sock: socket.socket, reader: rtde.PackageReader, recipe: rtde.Recipe) -> None:
        try:
            while True:
                data = sock.recv(65536)
                if not data:
                    break
                arrived = time.monotonic()
                data_packages = [payload for kind, payload in reader.feed(data) if kind == P.DATA_PACKAGE]
                if data_packages:
                    _, values = rtde.decode_data(data_packages[-1], {recipe.recipe_id: recipe})
                    stamp = values["timestamp"]
                    assert isinstance(stamp, float)      # a DOUBLE field: struct's "d" gives a float
                    self._latest = Sample(stamp, arrived, values)
                    self.samples_received += len(data_packages)
        except (OSError, ProtocolError):
            pass
        finally:
            self._connected = False

    @property
    def connected(self) -> bool:
        return self._connected

    def latest(self) -> Sample | None:
        return self._latest

    def wait_for_sample(self, timeout_s: float = 2.0) -> Sample:
        """The first sample after now (blocks up to `timeout_s`); for start-up and tests."""
        before = self.samples_received
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.samples_received > before and self._latest is not None:
                return self._latest
            if not self._connected and self._thread is not None:
                break
            time.sleep(0.001)
        raise DeviceTimeout(f"no data package within {timeout_s} s", where=self.where)

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def __enter__(self) -> RtdeSubscriber:
        return self.start() if self._sock is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RobotPose:
    """The tool flange's 4x4 pose in the base frame from a subscriber's latest actual_q (a radar scene's pose
    source: `flange_pose(t)` ignores t and answers with the newest sample)."""

    def __init__(self, subscriber: RtdeSubscriber, arm: ArmModel) -> None:
        self.subscriber = subscriber
        self.arm = arm

    def flange_pose(self, t: float | None = None) -> np.ndarray:
        sample = self.subscriber.latest()
        if sample is None:
            raise DeviceTimeout("no robot state received yet", where=self.subscriber.where)
        return forward(self.arm, sample.q)
