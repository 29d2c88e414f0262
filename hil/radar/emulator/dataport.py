"""The data UART of an emulated module: one frame per (sub)frame period, on a drift-free schedule.

After `sensorStart` the firmware chirps at absolute deadlines, frame k of a run at start + k·period (an advanced
frame's subframe s a further sum of the earlier subframes' periods later), never re-timed from when the previous frame
happened to finish. Each frame shows the scene at its deadline, as the module's pose on the ring then sees it; after
its chirps and the processing it leaves at the data baud, 8N1, one byte after the other, and the time its last byte
was written is logged (`framelog`). A frame longer on the wire than the period delays the next, as on the bench.

The frame carries exactly the TLVs `guiMonitor` asks for, in the firmware's order, with its quirks: an empty points
TLV (and no side info) when detectedObjects=1 finds nothing, temperature whenever stats, garbage padding to 32 bytes
(`hil.radar.frames.encode_frame`). Header: SDK version 0x03050004, platform 0xA6843, frame numbers from 1 at each
start, the R4F's 200 MHz cycle counter at the frame's start. Runtime commands (guiMonitor, CFAR, windows, clutter
removal) take effect at the next frame, as `MmwDemo_processPendingDynamicCfgCommands` applies them.

This module knows the schedule and what goes in a frame; the points come from `hil.scenes`, the bytes from
`hil.radar.frames`, the configuration from the firmware model.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from hil.radar.config import RadarConfig, Subframe
from hil.radar.emulator.faults import FaultState
from hil.radar.emulator.framelog import FrameLog, SentFrame
from hil.radar.emulator.uart import PortClosed, PtyUart
from hil.radar.frames import Frame, encode_frame, temperature_array
from hil.radar.grammar import Firmware
from hil.scenes.realism import late_read_s
from hil.scenes.scene import Scene
from hil.scenes.sensing import (
    Echoes,
    Sensing,
    azimuth_heatmap,
    range_doppler_heatmap,
    range_profile,
)

CPU_CLOCK_HZ = 200e6              # the R4F's cycle counter (timeCpuCycles)
START_DELAY_S = 0.005             # sensorStart -> the first frame's chirps (RF already calibrated)
#: How long before a frame's deadline it is computed, so that computing it never delays its bytes.
LEAD_S = 0.004
_POSE_STEP_S = 0.005              # finite difference of the module's pose for its own velocity


@dataclass(frozen=True)
class Slot:
    """One subframe's place in the frame schedule."""

    index: int
    offset_s: float                 # from the frame's start
    subframe: Subframe
    sensing: Sensing | None
    active_s: float                 # its chirps' duration: the frame is processed after them


def schedule(config: RadarConfig, fov: tuple[float, float]) -> tuple[float, list[Slot]]:
    """(frame period [s], the subframes' slots) of a running configuration."""
    slots, offset = [], 0.0
    for sub in config.subframes:
        active = (sub.derived.active_frame_time_ms or 0.0) / 1e3
        slots.append(Slot(sub.index, offset, sub, Sensing.of(sub, fov_azimuth_deg=fov[0], fov_elevation_deg=fov[1]),
                          active))
        offset += (sub.period_ms or 0.0) / 1e3
    period = (config.frame_period_ms or 0.0) / 1e3
    return period, slots


def num_frames(config: RadarConfig) -> int:
    """Frames a run makes before the sensor stops chirping by itself (0: until sensorStop)."""
    source = config.adv_frame if config.advanced else config.frame
    return max(0, source.num_frames) if source is not None else 0


class DataPort:
    """Streams one power-on's frames; `follow` (from the CLI thread) says what the sensor runs, `serve` (the data
    thread) sends it. Both sides share nothing but `_state`, guarded by `_cond`."""

    def __init__(self, uart: PtyUart, *, slot: int, firmware: Firmware, scene: Scene,
                 module_pose: Callable[[float], np.ndarray], faults: FaultState, log: FrameLog,
                 rng: np.random.Generator, boot_time: float, fov: tuple[float, float] = (130.0, 130.0),
                 replay: Callable[[], Iterator[tuple[float, bytes]]] | None = None) -> None:
        self.uart = uart
        self.slot = slot
        self.firmware = firmware
        self.scene = scene
        self.module_pose = module_pose
        self.faults = faults
        self.log = log
        self.rng = rng
        self.boot_time = boot_time
        self.fov = fov
        self.replay = replay
        self._cond = threading.Condition()
        self._config: RadarConfig | None = None   # what the sensor runs; None when stopped or halted
        self._run = 0                             # counts starts, so a restart begins a new schedule
        self._halted = False
        self._last_wire_us = 0

    # ------------------------------------------------------------------ control (CLI thread)
    def follow(self, config: RadarConfig | None) -> None:
        """The sensor now runs `config` (None: stopped). A start begins a new run; a changed configuration while
        running takes effect at the next frame."""
        with self._cond:
            if self._halted:
                return
            if config is not None and self._config is None:
                self._run += 1
            self._config = config
            self._cond.notify_all()

    def halt(self) -> None:
        """The firmware halted: nothing more leaves the data port until power-cycled."""
        with self._cond:
            self._halted = True
            self._config = None
            self._cond.notify_all()

    def wake(self) -> None:
        """Make the data thread look again (after its port closed)."""
        with self._cond:
            self._cond.notify_all()

    def ack_ping(self) -> None:
        """configDataPort's acknowledgement: 16 bytes of 0xFF at the new baud."""
        self.uart.send(b"\xff" * 16)

    # ------------------------------------------------------------------ streaming (data thread)
    def serve(self) -> None:
        """Run until the port closes: wait for a start, stream that run, repeat."""
        served = 0
        try:
            while True:
                served, config = self._wait_start(served)
                if self.replay is not None:
                    self._play(served)
                else:
                    self._stream(served, config)
        except PortClosed:
            return

    def _wait_start(self, served: int) -> tuple[int, RadarConfig]:
        """Wait for a run other than `served` (a run that ended by itself, after numFrames, is not repeated)."""
        with self._cond:
            while self._config is None or self._halted or self._run == served:
                if self.uart.closed:
                    raise PortClosed(self.uart.name)
                self._cond.wait(0.5)
            return self._run, self._config

    def _current(self, run: int) -> RadarConfig | None:
        with self._cond:
            return self._config if self._run == run and not self._halted else None

    def _sleep_until(self, deadline: float, run: int) -> bool:
        """Wait for `deadline`; False if the run ended meanwhile."""
        with self._cond:
            while True:
                if self.uart.closed:
                    raise PortClosed(self.uart.name)
                if self._run != run or self._config is None or self._halted:
                    return False
                wait = deadline - time.monotonic()
                if wait <= 0:
                    return True
                self._cond.wait(wait)

    def _stream(self, run: int, config: RadarConfig) -> None:
        start = time.monotonic() + START_DELAY_S
        limit = num_frames(config)
        k = 0
        while not limit or k < limit:
            current = self._current(run)
            if current is None:
                return
            config = current
            period, slots = schedule(config, self.fov)
            if period <= 0 or not slots:
                return
            frame_start = start + k * period
            for slot in slots:
                t_frame = frame_start + slot.offset_s
                if not self._sleep_until(t_frame - LEAD_S, run):
                    return
                self._send_frame(k + 1, slot, t_frame)
            k += 1

    def _send_frame(self, number: int, slot: Slot, t_frame: float) -> None:
        if self.faults.stalled(t_frame):
            return                                    # the frame is lost; the counter runs on
        frame = self.build(number, slot, t_frame)
        # The host's late reads (`hil.scenes.realism`): the frame's bytes are held back; the next one follows them.
        late = late_read_s(self.scene.realism, (slot.subframe.period_ms or 0.0) / 1e3, self.rng)
        ready = t_frame + slot.active_s + self._processing_s(frame) + late
        sent = self.faults.mangle(encode_frame(frame), self.rng)
        wire_s = self.uart.wire_time_s(len(sent)) if self.uart.pacing else 0.0
        due = max(ready, self.uart.free_at) + wire_s    # the line may still carry the previous frame
        last = self.uart.send(sent, not_before=ready)
        self._last_wire_us = int(wire_s * 1e6)
        self.log.add(SentFrame(self.slot, number, slot.index, t_frame, due, last, len(sent),
                               frame.detected_objects))

    def _processing_s(self, frame: Frame) -> float:
        """Inter-frame processing before the frame leaves: CFAR, angle estimation per point, the output's copy."""
        return 0.0008 + 4e-6 * frame.detected_objects

    def build(self, number: int, slot: Slot, t_frame: float) -> Frame:
        """The frame a subframe produces at monotonic time `t_frame`, its TLVs as `guiMonitor` selects them."""
        frame = Frame(number, subframe_number=slot.index,
                      time_cpu_cycles=int((t_frame - self.boot_time) * CPU_CLOCK_HZ) & 0xFFFFFFFF)
        sub, s = slot.subframe, slot.sensing
        gui = sub.gui
        if gui is None or s is None:
            return frame
        pose = self.module_pose(t_frame)
        # The module's own velocity, a central difference (a live pose source extrapolates its newest state): a
        # one-sided one errs by a few mm/s on a turning arm, which clutterRemoval would leave of the arm's own echoes.
        half = _POSE_STEP_S / 2
        velocity = (self.module_pose(t_frame + half)[:3, 3] - self.module_pose(t_frame - half)[:3, 3]) / _POSE_STEP_S
        t_scene = self.scene.time(t_frame)
        needs_echoes = gui.detected_objects or gui.log_mag_range or gui.noise_profile or \
            gui.range_azimuth_heatmap or gui.range_doppler_heatmap
        echoes = self.scene.echoes(pose, t_scene, self.rng, module_velocity=velocity, sensing=s) \
            if needs_echoes else Echoes.empty()
        if gui.detected_objects in (1, 2):
            points, side = self.scene.detect(echoes, pose, s, self.rng)
            # The firmware tests (det == 1) || (det == 2) && (n > 0): with 1 an empty points TLV goes out anyway.
            if gui.detected_objects == 1 or len(points):
                frame.points = points
            if gui.detected_objects == 1 and len(points):
                frame.side_info = side
        if gui.log_mag_range:
            frame.range_profile = range_profile(echoes, s, self.rng, doppler_bin=0)
        if gui.noise_profile:
            frame.noise_profile = range_profile(echoes, s, self.rng, doppler_bin=s.doppler_bins // 2 - 1)
        if gui.range_azimuth_heatmap:
            if self.firmware is Firmware.XWR64XX_AOP:
                frame.azimuth_heatmap = azimuth_heatmap(echoes, s, self.rng, s.virtual_antennas)
                frame.azimuth_heatmap_type = 8
            else:
                frame.azimuth_heatmap = azimuth_heatmap(echoes, s, self.rng, s.azimuth_antennas, azimuth_only=True)
                frame.azimuth_heatmap_type = 4
        if gui.range_doppler_heatmap:
            frame.range_doppler_heatmap = range_doppler_heatmap(echoes, s, self.rng)
        if gui.stats_info:
            frame.stats, frame.temperature = self._stats(sub, frame, t_frame)
        return frame

    def _stats(self, sub: Subframe, frame: Frame, t_frame: float) -> tuple[np.ndarray, np.ndarray]:
        """TLV 6 (this frame's processing time; the previous frame's margin and UART time) and TLV 9."""
        period_us = (sub.period_ms or 0.0) * 1e3
        active_us = (sub.derived.active_frame_time_ms or 0.0) * 1e3
        proc_us = int(self._processing_s(frame) * 1e6)
        margin_us = max(0, int(period_us - active_us - proc_us - self._last_wire_us))
        # The CPU loads [%] are the emulator's estimates: the R4F idles through the chirps and works between frames.
        load_active = int(min(100, 5 + active_us / max(period_us, 1) * 20))
        load_inter = int(min(100, 100 * proc_us / max(period_us - active_us, 1)))
        stats = np.array([proc_us, self._last_wire_us, margin_us, 0, load_active, load_inter], np.uint32)
        # The die warms up after power-on toward its running temperature (time constant of minutes).
        up_s = t_frame - self.boot_time
        die = 38.0 + 17.0 * (1 - math.exp(-up_s / 240.0))
        degc = tuple(int(round(die + off)) for off in (0, 0, 1, 0, 3, 3, 2, 1, -1, -1))
        return stats, temperature_array(int(up_s * 1000) & 0xFFFFFFFF, degc)

    def _play(self, run: int) -> None:
        """Replay a recording instead of the scene: its chunks at their original offsets from the run's start."""
        assert self.replay is not None
        start = time.monotonic() + START_DELAY_S
        first: float | None = None
        for t, chunk in self.replay():
            first = t if first is None else first
            if not self._sleep_until(start + (t - first) - self.uart.wire_time_s(len(chunk)), run):
                return
            self.uart.send(self.faults.mangle(chunk, self.rng))
