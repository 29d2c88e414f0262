"""One emulated IWR6843AOP module: its power, a CLI pty and a data pty, the firmware model, its faults.

Power on makes a fresh pty pair (new paths, as ttyUSB numbers change on the bench) and a freshly reset firmware that
prints its banner after `boot_delay_s`; power off closes both ptys, so a host holding them open sees the port vanish
(EIO, `SerialException`), as when a USB device is unplugged. The CLI and the data port each run in a thread of their
own for as long as the module is powered. Every CLI line is answered by the one model of the firmware
(`hil.radar.firmware.FirmwareModel`); the module only carries out what the answer implies for the data port (start,
stop, runtime changes, a new data baud, the ack ping) and what an injected fault asks (`faults`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.board import Board, load_board
from hil.errors import InputError
from hil.faults import FaultRegistry, Injected
from hil.radar.emulator.cliport import CliPort, Reply
from hil.radar.emulator.dataport import DataPort
from hil.radar.emulator.faults import FaultState
from hil.radar.emulator.framelog import FrameLog
from hil.radar.emulator.uart import PtyUart
from hil.radar.firmware import FirmwareModel
from hil.radar.grammar import Firmware
from hil.scenes.catalog import make_scene
from hil.scenes.poses import PoseSource, StaticPose
from hil.scenes.scene import Scene

#: The source file a halt names by default, per image (the demo's main file).
HALT_FILE = {Firmware.XWR64XX_AOP: "main.c", Firmware.XWR68XX: "mss_main.c"}


@dataclass
class _PowerOn:
    """What exists while the module is powered: the two ptys, the firmware, the threads that serve them."""

    cli: PtyUart
    data: PtyUart
    model: FirmwareModel
    cli_port: CliPort
    data_port: DataPort
    threads: tuple[threading.Thread, ...]
    connected: bool = True


class RadarEmulator:
    """One module in slot `slot` of the ring; powered off until `power_on`."""

    def __init__(self, slot: int, *, board: Board | None = None, scene: Scene | None = None,
                 firmware: Firmware | str = Firmware.XWR64XX_AOP, boot_delay_s: float = 0.25,
                 wire_pacing: bool = True, pose: PoseSource | None = None, seed: int = 0,
                 frame_log: FrameLog | None = None,
                 replay: Callable[[], Iterator[tuple[float, bytes]]] | None = None) -> None:
        self.board = board or load_board()
        self.slot = slot
        self._geometry = self.board.slot(slot)
        self.scene = scene if scene is not None else make_scene("default")
        self.firmware = Firmware(firmware)
        self.boot_delay_s = boot_delay_s
        self.wire_pacing = wire_pacing
        self.pose = pose or StaticPose()
        self.fault_state = FaultState()
        self.faults = FaultRegistry(f"radar module {slot}",
                                    {**self.fault_state.handlers(), "disconnect": self._disconnect, "halt": self._halt})
        self.frame_log = frame_log or FrameLog(slot)
        self.replay = replay
        self._rng = np.random.default_rng([seed, slot])
        self._mount = self.board.ring.ring_to_flange() @ self._geometry.extrinsic()
        self._lock = threading.RLock()
        self._on: _PowerOn | None = None
        self.power_ons = 0

    @property
    def name(self) -> str:
        return f"slot {self.slot} radar"

    @property
    def powered(self) -> bool:
        return self._on is not None

    def ports(self) -> tuple[str, str] | None:
        """(cli, data) pty paths while powered and connected, else None."""
        on = self._on
        return (on.cli.path, on.data.path) if on is not None and on.connected else None

    def wait_booted(self, timeout_s: float) -> bool:
        """Wait until the powered module has printed its banner; False on timeout (or when off, or dead)."""
        on = self._on
        return on.cli_port.booted.wait(timeout_s) if on is not None else False

    def set_scene(self, scene: Scene) -> None:
        """Show `scene` from the next frame on (a running data port takes it too)."""
        self.scene = scene
        on = self._on
        if on is not None:
            on.data_port.scene = scene

    def module_pose(self, t: float) -> np.ndarray:
        """The module's 4x4 pose in the world at monotonic time t (module frame -> world)."""
        return self.pose.flange_pose(t) @ self._mount

    @property
    def model(self) -> FirmwareModel | None:
        """The running firmware's model (None while off), for tests that look at its state."""
        return self._on.model if self._on is not None else None

    # ------------------------------------------------------------------ power
    def power_on(self) -> None:
        """Switch the module on (nothing happens if it is on): fresh ptys, the banner after `boot_delay_s`."""
        with self._lock:
            if self._on is not None:
                return
            self.power_ons += 1
            dead, hangs = self.fault_state.next_boot()
            boot_time = time.monotonic()
            board_usb = self.board.radar_usb
            cli = PtyUart(board_usb.cli_baud, pacing=self.wire_pacing, name=f"{self.name} CLI")
            data = PtyUart(board_usb.data_baud, pacing=self.wire_pacing, name=f"{self.name} data")
            model = FirmwareModel(self.firmware, data_baud=board_usb.data_baud)
            model_lock = threading.Lock()
            data_port = DataPort(
                data, slot=self.slot, firmware=self.firmware, scene=self.scene, module_pose=self.module_pose,
                faults=self.fault_state, log=self.frame_log, rng=self._rng, boot_time=boot_time,
                fov=(self.board.radar.fov_azimuth_deg, self.board.radar.fov_elevation_deg), replay=self.replay)

            def execute(line: str, line_no: int) -> Reply:
                with model_lock:
                    return model.execute(line, line_no)

            def on_reply(reply: Reply) -> None:
                if reply.halted:
                    data_port.halt()
                    return
                if reply.data_baud:
                    data.baud = reply.data_baud
                if reply.ack_ping:
                    data_port.ack_ping()
                with model_lock:
                    running = model.running
                data_port.follow(running)

            cli_port = CliPort(cli, execute, banner=model.banner(), faults=self.fault_state, on_reply=on_reply)
            threads = (
                threading.Thread(target=cli_port.serve, args=(self.boot_delay_s,), kwargs={"dead": dead, "hangs": hangs},
                                 name=f"{self.name} CLI", daemon=True),
                threading.Thread(target=data_port.serve, name=f"{self.name} data", daemon=True),
            )
            self._on = _PowerOn(cli, data, model, cli_port, data_port, threads)
            for t in threads:
                t.start()

    def power_off(self) -> None:
        """Switch the module off: both ptys close (an open host port sees EIO) and the firmware's state is gone."""
        with self._lock:
            on, self._on = self._on, None
        if on is None:
            return
        on.cli.close()
        on.data.close()
        on.data_port.wake()
        for t in on.threads:
            if t is not threading.current_thread():
                t.join(timeout=5.0)

    def set_power(self, on: bool) -> None:
        self.power_on() if on else self.power_off()

    def close(self) -> None:
        self.power_off()

    # ------------------------------------------------------------------ faults
    def inject(self, name: str, /, **params: Any) -> Injected:
        """Inject a fault by name (see `faults`); `disconnect` and `halt` act at once on a powered module."""
        return self.faults.inject(name, **params)

    def clear(self) -> None:
        """Lift every lasting fault (a disconnected or halted module needs a power cycle, as a real one does)."""
        self.fault_state.clear()

    def _disconnect(self) -> None:
        with self._lock:
            on = self._on
            if on is None or not on.connected:
                return
            on.connected = False
        on.cli.close()
        on.data.close()
        on.data_port.wake()

    def _halt(self, file: str | None = None, line: int = 812) -> None:
        if not isinstance(line, int) or isinstance(line, bool) or line < 0:
            raise InputError(f"fault parameter line={line!r} must be a line number")
        on = self._on
        if on is not None:
            on.data_port.halt()
            on.cli_port.halt(HALT_FILE[self.firmware] if file is None else str(file), line)
