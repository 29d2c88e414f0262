"""The emulated module's data port: the frame schedule, the TLVs guiMonitor asks for, the firmware's quirks, wire
pacing, the scene behind the points, the frame log, and replaying a recording."""

from __future__ import annotations

import json
import struct
import time
from itertools import pairwise

import numpy as np
import pytest
import serial

from fixtures.waits import wait_for
from hil.board import PROFILES_DIR
from hil.radar.capture import CaptureWriter
from hil.radar.console import RadarCli
from hil.radar.emulator.host import LocalModules
from hil.radar.emulator.module import RadarEmulator
from hil.radar.frames import (
    HEADER_BYTES,
    MAGIC,
    PLATFORM,
    SDK_VERSION,
    Frame,
    encode_frame,
)
from hil.radar.reader import FrameReader
from hil.scenes.catalog import make_scene
from hil.scenes.scene import Scene

RING_CFG = PROFILES_DIR / "ring_ssm.cfg"
TIMEOUT_S = 10.0


def cfg_text(**replace: str) -> str:
    """The ring's cfg with the lines of some commands replaced: `guiMonitor="-1 1 1 0 0 0 1"`."""
    out = []
    for line in RING_CFG.read_text().splitlines():
        word = line.split(" ", 1)[0]
        out.append(f"{word} {replace[word]}" if word in replace else line)
    return "\n".join(out) + "\n"


def run(emulator: RadarEmulator, cfg: str, n_frames: int, *, stop: bool = True) -> list[Frame]:
    """Configure the emulator through the driver and take the first `n_frames` decoded frames of the new run from its
    data port. The firmware numbers frames from 1 at each sensorStart: a frame of the previous run still on the line
    (its bytes written while that run was stopped, read by this reader on a busy host) comes before frame 1 and is
    not this configuration's."""
    cli_path, data_path = emulator.ports()
    with RadarCli(cli_path, timeout_s=TIMEOUT_S, start_timeout_s=TIMEOUT_S) as cli, FrameReader(data_path) as reader:
        cli.configure(cfg, source="test.cfg")
        first = reader.get(TIMEOUT_S)
        while first.frame_number != 1:
            first = reader.get(TIMEOUT_S)
        frames = [first] + [reader.get(TIMEOUT_S) for _ in range(n_frames - 1)]
        if stop:
            cli.stop()
    return frames


def logged(emulator: RadarEmulator, frames: list[Frame]):
    """The emulator's frame log once it holds the last of `frames`: a frame is logged once its last byte is written,
    so the reader can have it first."""
    last = frames[-1].frame_number
    wait_for(lambda: (newest := emulator.frame_log.records(1)) and newest[-1].frame_number >= last, TIMEOUT_S,
             "the frame log to hold the last frame read")
    return emulator.frame_log.records()


@pytest.fixture
def module():
    made = []

    def make(scene: str | Scene = "default", **options) -> RadarEmulator:
        emulator = RadarEmulator(0, scene=make_scene(scene) if isinstance(scene, str) else scene,
                                 boot_delay_s=0.05, **options)
        made.append(emulator)
        emulator.power_on()
        assert emulator.wait_booted(TIMEOUT_S)
        return emulator

    yield make
    for emulator in made:
        emulator.close()


def test_frames_follow_a_drift_free_schedule_with_the_firmwares_header(module):
    emulator = module()
    frames = run(emulator, cfg_text(), 12)
    numbers = [f.frame_number for f in frames]
    assert numbers == list(range(1, 13))                               # from 1 at the start
    assert all(f.version == SDK_VERSION and f.platform == PLATFORM and f.subframe_number == 0 for f in frames)
    log = logged(emulator, frames)[:12]
    period = 66.667e-3
    starts = np.array([r.frame_start_s for r in log])
    assert np.allclose(starts - starts[0], period * np.arange(12), atol=1e-9)      # absolute deadlines
    # never early; how late is a benchmark's figure (bench/bench_emulator_jitter.py), not a test's: beside another
    # suite at load 9.5 frames came 1.3 s late, with the schedule above kept
    late = np.array([r.last_byte_s - r.scheduled_s for r in log])
    assert np.all(late > -1e-3)
    cycles = np.diff([f.time_cpu_cycles for f in frames]) % (1 << 32)
    assert np.allclose(cycles, period * 200e6, rtol=1e-6)               # the R4F's 200 MHz counter


def test_exactly_the_tlvs_guimonitor_asks_for(module):
    emulator = module()
    everything = cfg_text(guiMonitor="-1 1 1 1 1 1 1", frameCfg="0 2 64 0 400 1 0")
    frame = run(emulator, everything, 1)[0]
    assert frame.tlv_types() == [1, 7, 2, 3, 8, 5, 6, 9]                # the AOP image sends 8, not 4
    assert frame.range_profile.shape == (128,) and frame.noise_profile.shape == (128,)
    assert frame.azimuth_heatmap.size == 128 * 12 * 2                   # Nr x 12 virtual antennas x {imag, real}
    assert frame.range_doppler_heatmap.size == 128 * 64
    assert frame.temperature["report_valid"] == 0 and 20 < frame.temperature["rx_degc"][0] < 80
    points_only = run(emulator, cfg_text(guiMonitor="-1 2 0 0 0 0 0"), 3)
    assert all(f.tlv_types() == [1] for f in points_only)               # detectedObjects 2: no side info
    stats_only = run(emulator, cfg_text(guiMonitor="-1 0 0 0 0 0 1"), 2)
    assert all(f.tlv_types() == [6, 9] for f in stats_only)             # temperature goes with stats


def test_the_xwr68xx_image_sends_the_azimuth_heatmap_as_tlv_4(module):
    emulator = module(firmware="xwr68xx")
    cfg = cfg_text(guiMonitor="-1 1 0 0 1 0 0", frameCfg="0 2 64 0 400 1 0") + "bpmCfg -1 0 0 1\n"
    lines = cfg.splitlines()
    lines.remove("sensorStart")
    frame = run(emulator, "\n".join(lines + ["sensorStart"]) + "\n", 1)[0]
    assert frame.tlv_types()[-1] == 4
    assert frame.azimuth_heatmap.size == 128 * 8 * 2                    # TX0 and TX2 in azimuth, 4 RX each


def test_no_points_gives_an_empty_points_tlv_and_no_side_info(module):
    nobody = Scene([], [], false_alarms_per_frame=0.0, realism="ideal")
    emulator = module(nobody)
    frames = run(emulator, cfg_text(), 3)
    assert all(f.tlv_types() == [1] and f.points.shape == (0, 4) and f.detected_objects == 0 for f in frames)
    frames = run(emulator, cfg_text(guiMonitor="-1 2 0 0 0 0 1"), 2)
    assert all(f.tlv_types() == [6, 9] for f in frames)                 # detectedObjects 2 sends nothing then


def raw_frames(emulator: RadarEmulator, n_frames: int) -> list[bytes]:
    """The first `n_frames` whole frames off the data port, as bytes, cut at each header's totalPacketLen."""
    cli_path, data_path = emulator.ports()
    with RadarCli(cli_path, timeout_s=TIMEOUT_S, start_timeout_s=TIMEOUT_S) as cli, \
            serial.Serial(data_path, 921600, timeout=0.05) as port:
        cli.configure(cfg_text(), source="ring")
        raw = bytearray()
        deadline = time.monotonic() + TIMEOUT_S
        while raw.count(MAGIC) <= n_frames and time.monotonic() < deadline:
            raw += port.read(port.in_waiting or 1)
        cli.stop()
    out, start = [], raw.index(MAGIC)
    for _ in range(n_frames):
        total = struct.unpack_from("<I", raw, start + 12)[0]
        out.append(bytes(raw[start:start + total]))
        start += total
        assert raw[start:start + 8] == MAGIC
    return out


def padding(frame: bytes) -> bytes:
    """What follows the frame's last TLV."""
    off = HEADER_BYTES
    for _ in range(struct.unpack_from("<I", frame, 32)[0]):
        off += 8 + struct.unpack_from("<I", frame, off + 4)[0]
    return frame[off:]


def test_frames_are_padded_to_32_bytes_with_garbage(module):
    # the ring's guiMonitor: 40 header + 8 + 16 n points + 8 + 4 n side info, aligned only for n = 2 mod 8
    for frame in raw_frames(module(), 4):
        pad = padding(frame)
        assert len(frame) % 32 == 0 and len(pad) < 32 and (not pad or any(pad))      # stack garbage, not zeros
    # nobody and no false alarm: an empty points TLV alone, 48 bytes, so 16 bytes of garbage in every frame
    for frame in raw_frames(module(Scene([], [], false_alarms_per_frame=0.0, realism="ideal")), 4):
        assert len(frame) == 64 and len(padding(frame)) == 16 and any(padding(frame))


def test_bytes_leave_at_the_baud_rate_unless_pacing_is_off(module):
    big = cfg_text(guiMonitor="-1 1 0 0 0 1 0", frameCfg="0 2 64 0 400 1 0")   # 16 KiB range-Doppler heatmap
    for pacing in (True, False):
        emulator = module(wire_pacing=pacing)
        cli_path, data_path = emulator.ports()
        with RadarCli(cli_path, timeout_s=TIMEOUT_S, start_timeout_s=TIMEOUT_S) as cli, \
                serial.Serial(data_path, 921600, timeout=0.005) as port:
            cli.configure(big, source="big")
            arrivals = []
            deadline = time.monotonic() + TIMEOUT_S
            got = 0
            while got < 2 * 16_500 and time.monotonic() < deadline:
                chunk = port.read(port.in_waiting or 1)
                if chunk:
                    arrivals.append((time.monotonic(), len(chunk)))
                    got += len(chunk)
            cli.stop()
        times = np.array([t for t, _ in arrivals])
        sizes = np.cumsum([n for _, n in arrivals])
        first = np.searchsorted(sizes, 1000)                 # from the first KB to the 16th
        last = np.searchsorted(sizes, 16_000)
        span = times[last] - times[first]
        wire = 15_000 * 10 / 921600                          # 163 ms
        if pacing:
            assert span >= 0.9 * wire
        else:
            assert span < 0.5 * wire


def test_every_frame_of_slot_0_sees_the_default_walker(module):
    # the clean sensor: where the points land, every frame; the realistic one's dropouts are the fidelity test's
    emulator = module(make_scene("default", realism="ideal"))
    frames = run(emulator, cfg_text(), 16)
    log = {r.frame_number: r for r in logged(emulator, frames)}
    pose = emulator.module_pose(0.0)
    for f in frames:
        truth = emulator.scene.people_at(emulator.scene.time(log[f.frame_number].frame_start_s))[0]
        world = f.points[:, :3].astype(float) @ pose[:3, :3].T + pose[:3, 3]
        assert (truth.distance_to(world) < 0.25).sum() >= 3, f"frame {f.frame_number}"


def test_guimonitor_changes_while_running_take_effect_at_the_next_frame(module):
    emulator = module()
    cli_path, data_path = emulator.ports()
    with RadarCli(cli_path, timeout_s=TIMEOUT_S, start_timeout_s=TIMEOUT_S) as cli, FrameReader(data_path) as reader:
        cli.configure(cfg_text(), source="ring")
        assert reader.get(TIMEOUT_S).tlv_types() in ([1, 7], [1])
        cli.command("guiMonitor -1 1 0 0 0 0 1")
        answered = time.monotonic()
        frames = [reader.get(TIMEOUT_S) for _ in range(6)]
        cli.stop()
    # judged on the emulator's frame log, not on when a busy host read the frames. A frame's configuration is taken
    # a period before its chirps begin: every frame that began more than a period after the command was answered
    # has the new TLVs, and once a frame has them every later one does
    started = {r.frame_number: r.frame_start_s for r in logged(emulator, frames)}
    period = float(np.median(np.diff(sorted(started.values()))))
    new = [f.tlv_types()[-2:] == [6, 9] for f in frames]
    assert all(new[i] for i, f in enumerate(frames) if started[f.frame_number] > answered + period), \
        [(f.frame_number, f.tlv_types(), started[f.frame_number] - answered) for f in frames]
    assert any(new) and new == sorted(new), [f.tlv_types() for f in frames]


def test_a_stop_ends_the_stream_and_a_restart_numbers_from_1(module):
    emulator = module()
    cli_path, data_path = emulator.ports()
    with RadarCli(cli_path, timeout_s=TIMEOUT_S, start_timeout_s=TIMEOUT_S) as cli, FrameReader(data_path) as reader:
        cli.configure(cfg_text(), source="ring")
        reader.get(TIMEOUT_S)
        cli.stop()
        time.sleep(0.3)
        while not reader.frames.empty():
            reader.frames.get_nowait()
        time.sleep(0.3)
        assert reader.frames.empty()                          # silent while stopped
        cli.restart()
        assert reader.get(TIMEOUT_S).frame_number == 1
        cli.stop()


def test_num_frames_stops_the_stream_by_itself(module):
    emulator = module()
    cli_path, data_path = emulator.ports()
    with RadarCli(cli_path, timeout_s=TIMEOUT_S, start_timeout_s=TIMEOUT_S) as cli, FrameReader(data_path) as reader:
        cli.configure(cfg_text(frameCfg="0 2 64 5 66.667 1 0"), source="five")
        numbers = [reader.get(TIMEOUT_S).frame_number for _ in range(5)]
        time.sleep(0.4)
        assert reader.frames.empty()
    assert numbers == [1, 2, 3, 4, 5]


def test_frames_longer_than_the_period_queue_rather_than_vanish(module):
    emulator = module()
    # A 16 KiB heatmap takes 180 ms on the wire, against a 100 ms period: each frame leaves later than the last.
    frames = run(emulator, cfg_text(guiMonitor="-1 1 0 0 0 1 0", frameCfg="0 2 64 0 100 1 0"), 6)
    assert [f.frame_number for f in frames] == [1, 2, 3, 4, 5, 6]
    log = logged(emulator, frames)[:6]
    delay = [r.last_byte_s - r.frame_start_s for r in log]
    assert all(b > a for a, b in pairwise(delay))


def test_the_frame_log_goes_to_a_json_lines_file(tmp_path):
    path = tmp_path / "frames.jsonl"
    with LocalModules([0, 1], scene=make_scene("default"), boot_delay_s=0.05, frame_log_path=path) as host:
        for slot in (0, 1):
            host.set_power(slot, True)
        assert host.module(0).wait_booted(TIMEOUT_S)
        run(host.module(0), cfg_text(), 4)
        records = host.sent_frames(0)
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert [r["frame_number"] for r in lines][:4] == [1, 2, 3, 4]
    assert {r["slot"] for r in lines} == {0}
    assert lines[0]["last_byte_s"] == records[0].last_byte_s and lines[0]["bytes"] == records[0].bytes


def test_a_recording_replays_with_its_original_timing(tmp_path):
    path = tmp_path / "bench.cap"
    recorded = [encode_frame(Frame(n, points=np.full((n, 4), 0.5, np.float32))) for n in range(1, 6)]
    with CaptureWriter(path, port="/dev/ttyUSB1", baud=921600, started_monotonic=100.0) as writer:
        for k, data in enumerate(recorded):
            writer.write(100.0 + 0.2 * k, data)
    with LocalModules([0], scene=make_scene("empty"), boot_delay_s=0.05, replay_path=path) as host:
        host.set_power(0, True)
        assert host.module(0).wait_booted(TIMEOUT_S)
        frames = run(host.module(0), cfg_text(), 5, stop=False)
    assert [f.frame_number for f in frames] == [1, 2, 3, 4, 5]
    assert [len(f.points) for f in frames] == [1, 2, 3, 4, 5]
    gaps = np.diff([f.arrival_time for f in frames])
    assert np.allclose(gaps, 0.2, atol=0.05)


def test_an_unreadable_recording_is_refused_before_anything_starts(tmp_path):
    from hil.errors import InputError

    bad = tmp_path / "nope.cap"
    bad.write_bytes(b"\x89HILCAP\n\xff\xff\xff\xff")
    with pytest.raises(InputError):
        LocalModules([0], replay_path=bad)
    with pytest.raises(InputError):
        LocalModules([0], replay_path=tmp_path / "missing.cap")
