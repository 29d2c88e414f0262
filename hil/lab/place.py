"""A rig taken from a labgrid place: acquired through the coordinator, described by the place's resources.

One rig is one place. The place's tags say what it is: `rig=NAME` names the rig file (`rigs/NAME.toml`) that holds
what is not a location (board, firmware, timing, the arm's speed cap, the CAN module's identity); `hil=ring` marks
it as a radar ring for reservations; `motion=yes` reserves it for tests that move the arm. Its resources say where
each device is (see `hil.lab.export`): `slot<k>-cli` and `slot<k>-data` (NetworkSerialPort: the rfc2217:// URL
the drivers open), `sequencer` and `ports` (NetworkService: the bench host's hidtcp and portlist servers), `robot`
(NetworkService: the controller's address), optionally `can`, `hub-port<k>` (USBPowerPort) and, on an emulated
place, `emulation` (the scene and faults, `hil.lab.emulated_bench`). The rig description
built here is the rig file's with those locations, and `remote` set, so `hil.rigs.open_rig` reaches the devices through the
place instead of the host's own.

`held_place(spec)` acquires the place (waiting up to the spec's `wait` while someone else holds it), yields the rig
description and releases the place at the end, also on failure or Ctrl-C. Errors (no coordinator, no such place,
the holder, a missing resource or tag) are one `InputError` or `BringUpError` line naming the place and the rule.
"""

from __future__ import annotations

import asyncio
import atexit
import dataclasses
import logging
import math
import os
import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.errors import BringUpError, InputError
from hil.lab.spec import PlaceSpec, is_place, parse_place
from hil.rig import RIGS_DIR, RadarPorts, RigDescription, RigDevices, RobotResource, SequencerResource, load_rig

#: How long a coordinator that accepted the connection has to start the session (its places and resources), and to
#: answer each call after: a busy coordinator host took over 5 s at load 10. `HIL_LAB_TIMEOUT_S` overrides it (the
#: suite's own lab shares two cores with real-time emulators).
COORDINATOR_TIMEOUT_S = 10.0
TIMEOUT_VARIABLE = "HIL_LAB_TIMEOUT_S"
#: The plain connect before it: a refusal comes at once, and a silent address is left to gRPC after this
PROBE_TIMEOUT_S = 2.0
POLL_S = 0.2
RIG_TAG, KIND_TAG, MOTION_TAG = "rig", "hil", "motion"
MOTION_RESERVED = "yes"
#: labgrid's client channel options (keepalive as `ClientSession` sets them), on a subchannel pool of its own
CHANNEL_OPTIONS = [("grpc.keepalive_time_ms", 7500), ("grpc.keepalive_timeout_ms", 10000),
                   ("grpc.http2.ping_timeout_ms", 10000), ("grpc.http2.max_pings_without_data", 0),
                   ("grpc.use_local_subchannel_pool", 1)]


def _import_client() -> None:
    """Import labgrid's client and grpc (seconds on a busy host), so that `_start` only waits for the coordinator."""
    import grpc  # noqa: F401
    from labgrid.remote.client import ClientSession  # noqa: F401
    from labgrid.remote.generated import labgrid_coordinator_pb2_grpc  # noqa: F401
    from labgrid.util.proxy import proxymanager  # noqa: F401


def coordinator_timeout_s() -> float:
    """The coordinator's deadline: `HIL_LAB_TIMEOUT_S` if set (seconds, > 0), else `COORDINATOR_TIMEOUT_S`."""
    text = os.environ.get(TIMEOUT_VARIABLE, "").strip()
    if not text:
        return COORDINATOR_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{TIMEOUT_VARIABLE}={text!r} is not a number of seconds above 0", path="environment")
    return value


class PlaceSession:
    """A labgrid `ClientSession` on its own thread and event loop, so the coordinator's updates keep arriving
    while the suite runs; every call blocks the caller until the coordinator answered."""

    def __init__(self, spec: PlaceSpec) -> None:
        self.spec = spec
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="labgrid session", daemon=True)
        self._thread.start()
        self.session: Any = None
        self.acquired: str | None = None    # the place this session acquired: the only one it may release
        if not logging.getLogger().handlers:
            logging.getLogger().addHandler(logging.NullHandler())   # labgrid logs grpc failures; we say them once
        try:
            _refuse_early(spec.coordinator)
            _import_client()        # before the clock starts: the deadline is the coordinator's, not our imports'
            self.session = self._call(self._start())
        except BaseException as err:
            self._stop_loop()
            if isinstance(err, (InputError, BringUpError)):
                raise
            raise InputError(f"no labgrid coordinator answers at {spec.coordinator} ({_reason(err)}): start "
                             f"`labgrid-coordinator --listen {spec.coordinator}` or set LG_COORDINATOR",
                             path=spec.text or str(spec)) from None

    async def _start(self) -> Any:
        from labgrid.remote.client import ClientSession
        from labgrid.util.proxy import proxymanager
        address = proxymanager.get_grpc_address(self.spec.coordinator, default_port=20408)
        session = ClientSession(address, self._loop)
        # A channel of its own: grpc shares one connection among a process's channels to the same address, and
        # the coordinator tells its clients apart by their connection (two sessions in one process would clash).
        import grpc
        from labgrid.remote.generated import labgrid_coordinator_pb2_grpc
        await session.channel.close()
        session.channel = grpc.aio.insecure_channel(address, options=CHANNEL_OPTIONS)
        session.stub = labgrid_coordinator_pb2_grpc.CoordinatorStub(session.channel)
        await session.start()
        return session

    def _call(self, coro: Any, timeout_s: float | None = None) -> Any:
        if timeout_s is None:
            timeout_s = coordinator_timeout_s()
        future = asyncio.run_coroutine_threadsafe(coro, self._loop)
        try:
            return future.result(timeout_s)
        except TimeoutError:
            future.cancel()
            raise BringUpError(f"the coordinator at {self.spec.coordinator} did not answer within {timeout_s:g} s",
                               where=str(self.spec)) from None

    @property
    def user(self) -> str:
        return f"{self.session.gethostname()}/{self.session.getuser()}"

    @property
    def connected(self) -> bool:
        return self.session is not None and not self.session.stopping.is_set()

    def place(self, name: str | None = None) -> Any:
        """The place (labgrid's `Place`) by name or reservation token; `InputError` when there is none."""
        name = name or self.spec.place
        places = self.session.places
        if name.startswith("+"):
            found = [p for p in places.values() if p.reservation == name[1:]]
            if not found:
                raise InputError(f"no place is allocated to reservation {name[1:]} on {self.spec.coordinator} (is"
                                 " it still waiting? `labgrid-client wait TOKEN`)", path=self.spec.text)
            return found[0]
        if name not in places:
            known = ", ".join(sorted(places)) or "none"
            raise InputError(f"the coordinator at {self.spec.coordinator} has no place {name!r} (places: {known})",
                             path=self.spec.text)
        return places[name]

    def acquire(self, wait_s: float | None = None) -> Any:
        """Acquire the place, waiting up to `wait_s` (the spec's by default) while someone else holds it."""
        from labgrid.remote.generated import labgrid_coordinator_pb2 as pb
        wait_s = self.spec.wait_s if wait_s is None else wait_s
        deadline = time.monotonic() + wait_s
        while True:
            place = self.place()
            if place.acquired is None:
                error = self._call(self._acquire(pb.AcquirePlaceRequest(placename=place.name)))
                if error is None:
                    self.acquired = place.name
                    atexit.register(self.release)
                    return self.place(place.name)
                if "already acquired" not in error:
                    raise BringUpError(f"place {place.name}: the coordinator refused it: {error}",
                                       where=self.spec.coordinator)
            elif place.acquired == self.user:
                raise BringUpError(f"place {place.name} is already held by this host and user ({self.user}): "
                                   f"release it (`labgrid-client -p {place.name} release`) or use it from the run "
                                   "that holds it", where=self.spec.coordinator)
            if time.monotonic() >= deadline:
                place = self.place(place.name)
                holder = place.acquired or "someone else"
                since = time.strftime("%H:%M:%S", time.localtime(place.changed)) if place.changed else "?"
                waited = f"waited {wait_s:g} s; " if wait_s else ""
                raise BringUpError(
                    f"place {place.name} is held by {holder} (since {since}); {waited}wait for it with "
                    f"?wait=SECONDS, or reserve a free place by tag (`labgrid-client reserve --wait {KIND_TAG}=ring`)",
                    where=self.spec.coordinator)
            time.sleep(POLL_S)

    async def _acquire(self, request: Any) -> str | None:
        import grpc
        try:
            await self.session.stub.AcquirePlace(request)
            await self.session.sync_with_coordinator()
            return None
        except grpc.aio.AioRpcError as err:
            return err.details() or str(err.code())

    def release(self) -> None:
        """Release the place this session acquired, if it still holds it (idempotent; also run at exit). A hold
        this session did not take (another run's, or a person's `labgrid-client acquire`, both of the same host and
        user) is never released here."""
        if not self.connected or self.acquired is None:
            return
        try:
            place = self.place(self.acquired)
        except InputError:
            return
        self.acquired = None
        if place.acquired != self.user:
            return
        from labgrid.remote.generated import labgrid_coordinator_pb2 as pb
        self._call(self._release(pb.ReleasePlaceRequest(placename=place.name)))
        atexit.unregister(self.release)

    async def _release(self, request: Any) -> None:
        import grpc
        try:
            await self.session.stub.ReleasePlace(request)
            await self.session.sync_with_coordinator()
        except grpc.aio.AioRpcError:
            pass

    def resources(self, place: Any) -> dict[str, Any]:
        """The place's acquired resources by name (its match's rename, else the resource's own name)."""
        out: dict[str, Any] = {}
        for path in place.acquired_resources:
            exporter, group, _cls, name = path
            match = place.getmatch(path)
            entry = self.session.resources.get(exporter, {}).get(group, {}).get(name)
            if entry is None:
                raise BringUpError(f"place {place.name}: resource {exporter}/{group}/{name} is gone (its exporter "
                                   "went offline?)", where=self.spec.coordinator)
            out[(match.rename if match and match.rename else name)] = entry
        return out

    def close(self, *, release: bool = True) -> None:
        try:
            if release:
                self.release()
        finally:
            if self.session is not None:
                try:
                    self._call(self._close(), 5.0)
                except BaseException:
                    pass
            self._stop_loop()

    async def _close(self) -> None:
        await self.session.stop()
        await self.session.close()

    def _stop_loop(self) -> None:
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(2.0)


def _reason(err: BaseException) -> str:
    return str(err) or type(err).__name__


def _refuse_early(coordinator: str) -> None:
    """Raise ConnectionRefusedError when nothing listens at the coordinator's address. gRPC retries a refused
    connection with backoff until the call's timeout, which a slow host can reach first: the plain refusal is the
    clearer answer, and immediate. Through an LG_PROXY the address is the proxy's to reach: not probed."""
    host, _, port = coordinator.rpartition(":")
    if os.environ.get("LG_PROXY") or not host or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=PROBE_TIMEOUT_S).close()
    except ConnectionRefusedError:
        raise
    except OSError:
        pass                     # unreachable or silent: gRPC's own attempt says so


# -- the rig description -------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlaceDevices:
    """How the drivers reach a place's devices (`RigDescription.remote`): hidtcp, portlist and RFC 2217."""

    where: str                       # "place NAME on HOST:PORT"
    sequencer: tuple[str, int]       # the hidtcp server
    portlist: tuple[str, int]        # the portlist server
    serial_urls: dict[int, str]      # served TCP port -> rfc2217 URL (the place's NetworkSerialPorts)
    serial_paths: dict[str, str]     # a bench host's device path -> rfc2217 URL (ser2net-served USBSerialPorts)
    tags: dict[str, str]
    emulation: tuple[str, int] | None = None   # an emulated place's scene and fault service (`hil.lab.emulated_bench`)

    def devices(self) -> RigDevices:
        from hil.lab.hidtcp import NetworkHidDevice
        from hil.lab.portlist import remote_ports

        def url_for(record: dict[str, Any]) -> str | None:
            served = record.get("served")
            by_port = self.serial_urls.get(served) if isinstance(served, int) else None
            return by_port or self.serial_paths.get(str(record.get("device")))

        host, port = self.sequencer
        return RigDevices(hid_factory=lambda: NetworkHidDevice(host, port), usb_backend=_NoUsb(self.where),
                          port_provider=remote_ports(*self.portlist, url_for))

    @property
    def motion_reserved(self) -> bool:
        return self.tags.get(MOTION_TAG) == MOTION_RESERVED


class _NoUsb:
    """The pyusb backend of a remote hub: none (the hub's port power is the exporter host's, see `hub-port<k>`)."""

    def __init__(self, where: str) -> None:
        self.where = where

    def enumerate_devices(self) -> Iterator[Any]:
        return iter(())


def rig_from_place(session: PlaceSession, place: Any) -> RigDescription:
    """The rig file the place's `rig` tag names, with every location taken from the place's resources."""
    where = f"place {place.name} on {session.spec.coordinator}"
    rig_name = place.tags.get(RIG_TAG)
    if not rig_name:
        raise InputError(f"{where} has no tag {RIG_TAG}=NAME naming its rig file in rigs/: set it with "
                         f"`labgrid-client -p {place.name} set-tags {RIG_TAG}=NAME`", path=session.spec.text)
    path = RIGS_DIR / f"{rig_name}.toml"
    if not path.is_file():
        raise InputError(f"{where}: its tag {RIG_TAG}={rig_name} names {path}, which is no file", path=session.spec.text)
    base = load_rig(path)
    resources = session.resources(place)

    def need(name: str, cls: str) -> Any:
        entry = resources.get(name)
        if entry is None:
            raise InputError(f"{where} has no resource {name!r} ({cls}): the exporter configuration `hil lab "
                             f"export` writes has one; is the place's match right?", path=session.spec.text)
        if entry.cls != cls:
            raise InputError(f"{where}: resource {name!r} is a {entry.cls}, expected {cls}", path=session.spec.text)
        if not entry.avail:
            raise BringUpError(f"{where}: resource {name!r} is not available (its exporter or device is offline)",
                               where=session.spec.coordinator)
        return entry

    def address(name: str) -> tuple[str, int]:
        p = need(name, "NetworkService").params
        return str(p["address"]), int(p.get("port", 22))

    def url(entry: Any) -> str:
        p = entry.params
        if p.get("protocol", "rfc2217") != "rfc2217":
            raise InputError(f"{where}: a serial port served as {p.get('protocol')!r}; the drivers take rfc2217",
                             path=session.spec.text)
        return f"rfc2217://{p['host']}:{p['port']}"

    ports: list[RadarPorts] = []
    by_port: dict[int, str] = {}
    by_path: dict[str, str] = {}
    for slot in base.board.slots:
        cli = need(f"slot{slot.index}-cli", "NetworkSerialPort")
        data = need(f"slot{slot.index}-data", "NetworkSerialPort")
        for entry in (cli, data):
            by_port[int(entry.params["port"])] = url(entry)
            device = (entry.params.get("extra") or {}).get("path")
            if device:
                by_path[str(device)] = url(entry)
        ports.append(RadarPorts(slot.index, url(cli), url(data), base.ports(slot.index).serial))
    robot_host, _ = address("robot")
    remote = PlaceDevices(where, address("sequencer"), address("ports"), by_port, by_path, dict(place.tags),
                          address("emulation") if "emulation" in resources else None)
    can = base.can
    if can is not None and "can" in resources:
        entry = resources["can"]
        if entry.cls == "NetworkSerialPort":
            can = dataclasses.replace(can, channel=url(entry))
        elif entry.cls in ("NetworkInterface", "RemoteNetworkInterface"):
            can = dataclasses.replace(can, channel=str(entry.params["ifname"]))
    return dataclasses.replace(
        base, name=place.name, radar_ports=tuple(ports),
        sequencer=SequencerResource(None, base.sequencer.serial),
        robot=RobotResource(robot_host, base.robot.series, base.robot.max_speed_fraction),
        can=can, remote=remote)


@contextmanager
def held_place(spec: str | PlaceSpec, *, acquire: bool = True) -> Iterator[RigDescription]:
    """The place's rig description while this process holds the place (`acquire=False`: read a place that this
    host and user already hold, as pytest-xdist's workers do); released at the end, also on failure or Ctrl-C."""
    spec = parse_place(spec) if isinstance(spec, str) else spec
    session = PlaceSession(spec)
    try:
        if acquire:
            place = session.acquire()
        else:
            place = session.place()
            if place.acquired != session.user:
                raise BringUpError(f"place {place.name} is not held by {session.user} (held by {place.acquired})",
                                   where=spec.coordinator)
        yield rig_from_place(session, place)
    finally:
        session.close(release=acquire)


class HeldPlace:
    """`held_place` for callers that cannot use a `with` block (the pytest plugin): `open()` then `close()`."""

    def __init__(self, spec: str, *, acquire: bool = True) -> None:
        self._cm = held_place(spec, acquire=acquire)
        self.rig: RigDescription | None = None

    def open(self) -> RigDescription:
        self.rig = self._cm.__enter__()
        return self.rig

    def close(self) -> None:
        if self.rig is not None:
            self.rig = None
            self._cm.__exit__(None, None, None)


Opener = Callable[[str], RigDescription]


@contextmanager
def held_rig(spec: str | Path | None) -> Iterator[RigDescription]:
    """The rig `--rig` names for as long as a command runs: a rig file, or a labgrid place (`labgrid://HOST:PORT/
    PLACE`, `place:NAME`; `hil.lab.spec`) acquired for the duration and released after, also on failure or Ctrl-C."""
    if is_place(spec):
        with held_place(str(spec)) as rig:
            yield rig
    else:
        yield load_rig(spec)
