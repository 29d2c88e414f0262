"""Module hosts: modules as threads here (`LocalModules`) and in a child process (`ModuleProcess`), both switched
by power as the emulated boot sequencer switches them."""

from __future__ import annotations

import time

import numpy as np
import pytest
import serial

from fixtures.waits import wait_for
from hil.board import PROFILES_DIR, rotation
from hil.errors import FirmwareHalted, InputError
from hil.logfiles import LogLimits, RotatingFile, log_parts
from hil.radar.console import RadarCli
from hil.radar.emulator.framelog import MAXLEN, FrameLog, JsonLinesSink, SentFrame
from hil.radar.emulator.host import LocalModules, ModuleHost, ModuleProcess
from hil.radar.reader import FrameReader
from hil.scenes.catalog import make_scene
from hil.scenes.poses import DEFAULT_FLANGE_POSE, StaticPose
from hil.scenes.scene import Scene

RING_CFG = PROFILES_DIR / "ring_ssm.cfg"
TIMEOUT_S = 15.0


def wait_ports(host: ModuleHost, slot: int) -> tuple[str, str]:
    deadline = time.monotonic() + TIMEOUT_S
    while (ports := host.ports(slot)) is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert ports is not None
    return ports


def test_modules_start_off_and_power_makes_fresh_ptys():
    with LocalModules([0, 3], boot_delay_s=0.05) as host:
        assert host.ports(0) is None and host.ports(3) is None
        host.set_power(3, True)
        cli, data = host.ports(3)
        assert host.ports(0) is None and cli != data
        with serial.Serial(cli, 115200, timeout=0.1) as old:
            host.set_power(3, False)
            assert host.ports(3) is None
            with pytest.raises(serial.SerialException):
                old.write(b"version\n")
        host.set_power(3, True)
        assert host.module(3).wait_booted(TIMEOUT_S)
        with RadarCli(host.ports(3)[0], timeout_s=TIMEOUT_S) as fresh:
            assert fresh.status().state_name == "INIT"
        assert host.module(3).power_ons == 2


def test_unknown_slots_are_refused():
    with pytest.raises(InputError, match="slot 9"):
        LocalModules([9])
    with LocalModules([1]) as host:
        with pytest.raises(InputError, match="slot 2"):
            host.set_power(2, True)


def test_each_slot_sees_the_scene_from_its_own_place_on_the_ring():
    with LocalModules(range(6), scene=make_scene("default")) as host:
        positions = np.array([host.module(s).module_pose(0.0)[:3, 3] for s in range(6)])
        bores = np.array([host.module(s).module_pose(0.0)[:3, 1] for s in range(6)])
    assert np.allclose(np.linalg.norm(positions[:, :2] - [0.5, 0.0], axis=1), 0.05)
    azimuths = np.degrees(np.arctan2(bores[:, 1], bores[:, 0]))
    assert np.allclose((azimuths - [0, -60, -120, 180, 120, 60] + 180) % 360 - 180, 0, atol=1e-6)


def test_a_new_pose_turns_what_the_ring_sees():
    """Turned 180 deg about the vertical, slot 3 looks where slot 0 did and sees the default walker."""
    turn = np.eye(4)
    turn[:3, :3] = rotation("z", 180.0)
    turned = DEFAULT_FLANGE_POSE.copy()
    turned[:3, :3] = turn[:3, :3] @ DEFAULT_FLANGE_POSE[:3, :3]      # the flange turns in place
    with LocalModules([3], scene=make_scene("default")) as host:
        host.set_pose(StaticPose(turned))
        pose = host.module(3).module_pose(0.0)
    default_slot_0 = LocalModules([0]).module(0).module_pose(0.0)
    assert np.allclose(pose, default_slot_0, atol=1e-9)


def test_six_local_modules_stream_at_once():
    with LocalModules(range(6), boot_delay_s=0.05) as host:
        readers, clis = [], []
        try:
            for slot in range(6):
                host.set_power(slot, True)
            for slot in range(6):
                assert host.module(slot).wait_booted(TIMEOUT_S)
                cli_path, data_path = host.ports(slot)
                clis.append(RadarCli(cli_path, timeout_s=TIMEOUT_S, start_timeout_s=TIMEOUT_S))
                readers.append(FrameReader(data_path).start())
                clis[-1].configure(RING_CFG)
            counts = [len([r.get(TIMEOUT_S) for _ in range(5)]) for r in readers]
        finally:
            for r in readers:
                r.stop()
            for c in clis:
                c.close()
    assert counts == [5] * 6


def test_a_child_process_hosts_the_same_modules(tmp_path):
    scene = make_scene("default")
    log = tmp_path / "frames.jsonl"
    with ModuleProcess([0, 2], scene=scene, boot_delay_s=0.05, frame_log_path=log) as host:
        assert host.ports(0) is None and host.ports(2) is None
        host.set_power(0, True)
        cli_path, data_path = wait_ports(host, 0)
        with RadarCli(cli_path, timeout_s=TIMEOUT_S, start_timeout_s=TIMEOUT_S) as cli, \
                FrameReader(data_path) as reader:
            cli.configure(RING_CFG)
            frames = [reader.get(TIMEOUT_S) for _ in range(4)]
            # a frame is logged once its last byte is written: the reader can have it before the log does
            wait_for(lambda: len(host.sent_frames(0)) >= len(frames), TIMEOUT_S, "the log to hold the frames read")
            sent = host.sent_frames(0)
            host.inject("halt", slot=0, line=77)
            with pytest.raises(FirmwareHalted, match="line 77"):
                cli.command("queryDemoStatus")
        with pytest.raises(InputError, match="unknown fault"):
            host.inject("explode", slot=0)
        with pytest.raises(InputError, match="no emulated module in slot 4"):
            host.set_power(4, True)
        host.set_power(0, False)
        assert host.ports(0) is None
    assert [f.frame_number for f in frames] == [1, 2, 3, 4]
    assert [s.frame_number for s in sent][:4] == [1, 2, 3, 4]
    assert sent[0].slot == 0 and sent[0].last_byte_s >= sent[0].frame_start_s
    assert log.read_text().count("\n") >= 4
    # Both processes agree on the scene's clock: the child's frame k shows the walker where our scene has him.
    assert scene.time(sent[0].frame_start_s) == pytest.approx(sent[0].frame_start_s - scene.t0)


def test_a_child_process_takes_only_what_can_cross_to_it():
    with pytest.raises(InputError, match="named scene"):
        ModuleProcess([0], scene=Scene([], name="mine"))

    class Moving:
        def flange_pose(self, t: float) -> np.ndarray:
            return DEFAULT_FLANGE_POSE

    with pytest.raises(InputError, match="StaticPose"):
        ModuleProcess([0], pose=Moving())


def test_a_modules_frame_ring_is_bounded_and_the_frame_log_file_rotates(tmp_path):
    """A shift of frames: the in-memory ring keeps the latest MAXLEN, the file rotates at the rig's size."""
    path = tmp_path / "frames.jsonl"
    sink = JsonLinesSink(RotatingFile(path, LogLimits(max_bytes=20_000, keep=2)))
    log = FrameLog(0, sink=sink)
    for k in range(MAXLEN + 1000):
        log.add(SentFrame(0, k, 0, float(k), float(k), float(k), 100, 3))
    sink.close()
    records = log.records()
    assert len(records) == MAXLEN and records[-1].frame_number == MAXLEN + 999
    assert len(log_parts(path)) == 3 and sum(p.stat().st_size for p in log_parts(path)) <= 3 * 20_000
