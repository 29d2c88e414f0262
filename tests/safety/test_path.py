"""The running path: six emulated radars on their data ports, the real RobotLink, the UR emulator in its process.

The radars run the ring cfg over their CLI ports and see a scene whose person waits far away until the arm runs, then
walks at the ring; the path must take the arm from the start-up hold to NORMAL, then protective-stop it, with the
commands arriving at the UR emulator; a dead host (the path's thread gone) must stop the arm through the watchdog.
These need the emulators' scene and fault control, so they skip on a bench rig. The emulated modules share this
process with the path (and the machine with other work), so the staleness rules are relaxed here: the unit tests
hold those rules to their defaults; this test is about the wiring.
"""

from __future__ import annotations

import math
import os
import time
import tty

import numpy as np
import pytest

from fixtures.robot import emulator_events
from fixtures.waits import machine_load, wait_for
from hil.errors import DeviceDisconnected
from hil.radar.console import RadarCli
from hil.radar.frames import Frame, encode_frame
from hil.radar.port import DATA_BAUD, open_serial
from hil.radar.reader import FrameReader
from hil.realtime import path_process
from hil.robot.kinematics import arm_for_series, forward
from hil.robot.link import RobotLink
from hil.robot.modes import SafetyMode
from hil.safety.commands import Mode
from hil.safety.config import safety_config_from_text
from hil.safety.decisions import DecisionLog, log_header, read_log, replay
from hil.safety.path import SafetyPath
from hil.safety.supervisor import Supervisor
from hil.scenes.bodies import Person
from hil.scenes.catalog import room
from hil.scenes.paths import BackAndForth
from hil.scenes.poses import StaticPose
from hil.scenes.scene import Scene
from tests.safety.ring import make_supervisor, robot_state

WALK_SPEED_MPS = 1.5
FAR_M, NEAR_M = 9.0, 1.0
DWELL_S = 60.0
#: Relaxed for radars that share this process: a loss limit, deadline and state age ten times the defaults, and
#: the sensing range that makes the speed ceiling full speed again with the reaction time those give.
RELAXED = ("[radar]\nlost_after_periods = 10\n\n[robot]\nstate_max_age_s = 0.5\n\n[reaction]\ndeadline_ms = 500\n\n"
           "[speed]\ndetection_range_m = 9.0\n")


def walker() -> tuple[Scene, BackAndForth]:
    """A person dwelling 9 m out along +x (beyond the radars' reach) until `start_walking`, then walking in."""
    path = BackAndForth((NEAR_M, -0.2), (FAR_M, -0.2), speed_mps=WALK_SPEED_MPS, dwell_s=DWELL_S)
    scene = Scene([Person(path, id=0)], room(), name="walk-in")
    scene.t0 = time.monotonic() - (FAR_M - NEAR_M) / WALK_SPEED_MPS     # at the far end, dwelling
    return scene, path


def start_walking(scene: Scene, path: BackAndForth) -> None:
    out_s = (FAR_M - NEAR_M) / WALK_SPEED_MPS
    scene.t0 = time.monotonic() - (out_s + DWELL_S)                        # the dwell ends now


@pytest.fixture
def ring(rig, radar_ports, ur_emulator_factory, ur_series, tmp_path):
    """Everything running: link, radars configured and streaming, the path started; yields (path, scene, ...)."""
    if not rig.emulated:
        pytest.skip("needs the emulated radars' scene and the UR emulator")
    arm = arm_for_series(ur_series)
    config = safety_config_from_text(RELAXED, "relaxed.toml")
    rt = config.realtime
    # the controller keeps its period and reads the watchdog's kicks on time, as in the scenario world: at normal
    # priority on a loaded host it stamped kicks sent 40 ms apart up to 0.43 s apart, and its watchdog stopped the
    # script (once just as a protective stop came)
    ur_emulator = ur_emulator_factory(realtime=rt.emulators)
    # scheduled as docs/guides/safety-path.md#scheduling (and the scenario world) has it: a loaded machine must not starve the path
    with path_process(rt.policy("path_process")):
        link = RobotLink(ur_emulator.host, series=ur_series, realtime=rt.link)
        link.start()
        readers, clis = [], []
        try:
            state = link.wait_for_state(timeout_s=20.0)
            scene, walk = walker()
            pose = StaticPose(forward(arm, state.q))          # the radars ride on the arm where the emulator holds it
            supervisor = Supervisor.for_board(rig.board, arm, config)
            log = DecisionLog(tmp_path / "decisions.jsonl", log_header(supervisor))
            path = SafetyPath(supervisor, link, log=log, realtime=rt.policy("path"))
            endpoints = [radar_ports(s.index, scene=scene, pose=pose) for s in rig.board.slots]
            path.start()
            for ep in endpoints:
                reader = FrameReader(ep.data, label=f"slot {ep.slot} data", on_frame=path.sink(ep.slot)).start()
                path.attach_reader(ep.slot, reader)
                readers.append(reader)
                cli = RadarCli(ep.cli, label=f"slot {ep.slot} CLI", timeout_s=10.0)   # emulated beside the whole suite
                clis.append(cli)
                cli.configure(rig.board.slot(ep.slot).cfg)
            yield path, scene, walk, link, ur_emulator, tmp_path / "decisions.jsonl"
        finally:
            for reader in readers:
                reader.stop()
            for cli in clis:
                cli.close()
            if "path" in locals():
                path.stop()
            link.close()


#: `ring` is a whole cell (a real-time UR emulator, six radars, the path at fifo:80): it takes its turn on the world's
#: worker, one cell at a time (beside the scenario world's, one fresh run's path test took 182 s, and the world's
#: link went 100 ms stale: the empty cell stopped for it)
CELL = pytest.mark.xdist_group("world")


@pytest.mark.slow
@CELL
def test_the_path_runs_the_arm_then_stops_it_for_a_person_walking_in(ring):
    path, scene, walk, link, emulator, log_path = ring
    sup = path.supervisor
    wait_for(lambda: sup.mode is Mode.NORMAL, 30.0,
             lambda: f"NORMAL after every radar and the robot reported (the path says: {sup.reason}; the robot at "
                     f"{link.state()})")
    assert emulator_events(emulator, "command", name="setWatchdog")
    sliders = [e["args"] for e in emulator_events(emulator, "command", name="speed_slider")]
    assert sliders and sliders[-1]
    start_walking(scene, walk)
    wait_for(lambda: sup.mode is Mode.STOP, 20.0, "a stop as the person walks in")
    # the speed scaled to 0 while the slider's ramp keeps S_p, else a protective stop
    protective = sup.protective
    if protective:
        # sent, or not needed: a busy host's fault stop can find the program already stopped and the arm still
        def unsent() -> bool:
            return any(e.kind == "command" and e.detail["name"] == "protective_stop"
                       and e.detail.get("note") == "arm at standstill" for e in link.events())
        wait_for(lambda: emulator_events(emulator, "command", name="triggerProtectiveStop") or unsent(), 5.0,
                 "the protective stop at the UR emulator")
        if not unsent():
            # on a loaded host the stop may have found the script stopped by the watchdog: the link's child then
            # uploads it again first, and polls no state while ur_rtde does; so the controller's own log is the
            # ground truth of the stop (it may be over, unlocked, before the link polls a state again)
            def stopped() -> bool:
                if emulator_events(emulator, "safety", safety_mode=int(SafetyMode.PROTECTIVE_STOP)) or (
                        (s := link.state()) is not None and s.safety_mode == SafetyMode.PROTECTIVE_STOP):
                    return True
                # or the script ended (its watchdog) as the stop came, before carrying it out, or before it came
                # (the stop then found no script to carry it out, as a real controller's would): that end braked
                # the arm (the link notes "script stopped meanwhile")
                arrived = emulator_events(emulator, "command", name="triggerProtectiveStop")[0]["t"]
                program = emulator_events(emulator, "program")
                before = [e for e in program if e["t"] <= arrived]
                return (bool(before) and before[-1]["action"] == "stopped") or \
                    any(e["action"] == "stopped" and 0.0 <= e["t"] - arrived <= 1.0 for e in program)

            wait_for(stopped, 15.0,
                     lambda: f"the robot in its protective stop; the robot at {link.state()}, the link said "
                             f"{link.events()[-12:]}, the controller's program events "
                             f"{emulator_events(emulator, 'program')[-6:]}, its first protective stop command "
                             f"{emulator_events(emulator, 'command', name='triggerProtectiveStop')[:1]}, its last "
                             f"events {[e for e in emulator_events(emulator) if e.get('event') != 'state'][-12:]}")
    else:
        wait_for(lambda: (s := link.state()) is not None and s.speed_fraction == 0.0, 5.0,
                 "the controller reporting the slider at 0")
    # a stop for a starved path's overrun comes first on a busy host: the person holds the arm once it clears
    wait_for(lambda: sup.mode is Mode.STOP and "person at" in sup.reason, 20.0,
             lambda: f"the person stopping or holding the arm (the path says: {sup.reason})")
    path.stop()
    summary = path.latency_summary_ms()
    assert summary["frames"] > 50
    print(f"\nframe -> command handed to the link: p50 {summary['p50']:.2f} ms, p99 {summary['p99']:.2f} ms, "
          f"max {summary['max']:.2f} ms over {summary['frames']} frames")
    # The decision that stopped the arm first (a busy host's fault stop may come before the person's): its frame's
    # last byte came before the command reached the controller.
    log = read_log(log_path)
    if protective:
        stop = next(r for r in log.records if any(c.kind.value == "protective_stop" for c in r.commands))
        sent = emulator_events(emulator, "command", name="triggerProtectiveStop")
        arrived = sent[0]["t"] if sent else math.inf
    else:
        stop = next(r for r in log.records if r.mode is Mode.STOP and r.t > log.records[0].t and "speed scaled" in
                    r.reason)
        arrived = next(e["t"] for e in emulator_events(emulator, "command", name="speed_slider")
                       if e["args"].get("fraction") == 0.0 and e["t"] > stop.t)
    if stop.event == "frame" and math.isfinite(arrived):
        assert stop.inputs["arrival_time"] < arrived
        print(f"stop: frame's last byte -> command at the emulator {1000 * (arrived - stop.inputs['arrival_time']):.1f} ms"
              f" ({stop.reason})")
    # The person is what stops or holds the arm: the stop names them, or the arm stopped for a fault stays stopped
    # for them ("zone not clear: person at ...").
    assert any(r.mode is Mode.STOP and "person at" in r.reason for r in log.records if r.t >= stop.t), \
        [r.reason for r in log.records if r.t >= stop.t][:20]
    # ...and the run replays to the same decisions.
    assert all(record.same_decision(again) for record, again in replay(log))
    assert not path.errors


@pytest.mark.slow
@CELL
def test_a_dead_host_stops_the_arm_through_the_watchdog(ring):
    path, _, _, link, emulator, _ = ring
    sup = path.supervisor
    wait_for(lambda: emulator_events(emulator, "command", name="setWatchdog"), 30.0, "the armed watchdog")

    steady_since = [time.monotonic()]

    def running_steadily() -> bool:
        """NORMAL for a second with the program running: no fault stop of a busy host is on its way."""
        s = link.state()
        if not (sup.mode is Mode.NORMAL and s is not None and s.program_running
                and s.safety_mode == SafetyMode.NORMAL):
            steady_since[0] = time.monotonic()
        return time.monotonic() - steady_since[0] >= 1.0

    wait_for(running_steadily, 60.0, "NORMAL for a second with the program running")
    kicks = len(emulator_events(emulator, "command", name="clear"))
    assert kicks > 0
    ended = time.monotonic()
    path.stop()                                            # the supervisor's thread is gone: no more kicks
    stopped = wait_for(lambda: [e for e in emulator_events(emulator, "program", action="stopped") if e["t"] > ended],
                       5.0, "the controller stopping the program when the kicks stop")
    sent = [e.detail["name"] for e in link.events() if e.kind == "command" and e.t > ended - 1.0]
    assert "watchdog" in str(stopped[0]), (stopped, f"commands the link sent since 1 s before the end: {sent}")
    # fed, the watchdog never fires: the last kick before the stop came at least a period before it (kicks the
    # link's child of a loaded host delivers after the stop reach a stopped script and count for nothing)
    kick_times = np.array([e["t"] for e in emulator_events(emulator, "command", name="clear")])
    before = kick_times[kick_times < stopped[0]["t"]]
    assert stopped[0]["t"] - before.max() >= 1.0 / sup.config.robot.watchdog_hz - 0.01, \
        f"the watchdog stopped the program {1000 * (stopped[0]['t'] - before.max()):.0f} ms after a kick " \
        f"({machine_load()})"


# The reactor on its own: real ptys read with pyserial on the path's thread, a link that records what it is handed.

class RecordingLink:
    """The `Link` the path drives: a fresh robot state on every call, and the commands in order."""

    def __init__(self) -> None:
        self.commands: list[tuple[float, str, object]] = []

    def state(self):
        return robot_state(time.monotonic())

    def __getattr__(self, name: str):
        if name not in ("set_speed_fraction", "protective_stop", "unlock_protective_stop", "set_watchdog",
                        "kick_watchdog"):
            raise AttributeError(name)
        return lambda *args: self.commands.append((time.monotonic(), name, args[0] if args else None))


@pytest.fixture
def ptys():
    """Six raw pty pairs: (the writer's fd, the data port as the path opens it) per slot."""
    pairs = []
    for slot in range(6):
        master, slave = os.openpty()
        tty.setraw(master)
        port = open_serial(os.ttyname(slave), DATA_BAUD, timeout_s=0, name=f"slot {slot} data")
        os.close(slave)
        pairs.append((master, port))
    yield pairs
    for master, port in pairs:
        port.close()
        try:
            os.close(master)
        except OSError:
            pass


def running_path(ptys, tmp_path, config=None) -> tuple[SafetyPath, RecordingLink]:
    link = RecordingLink()
    sup = make_supervisor(config)
    path = SafetyPath(sup, link, log=DecisionLog(tmp_path / "decisions.jsonl", log_header(sup)))
    for slot, (_, port) in enumerate(ptys):
        path.attach_port(slot, port)
    return path.start(), link


def send_frames(ptys, number: int) -> None:
    for master, _ in ptys:
        os.write(master, encode_frame(Frame(number, points=np.zeros((0, 4), np.float32))))


def test_the_path_reads_its_ports_and_decides_each_frame_as_it_completes(ptys, tmp_path):
    path, link = running_path(ptys, tmp_path)
    try:
        for number in range(1, 4):
            send_frames(ptys, number)
            time.sleep(0.05)
        wait_for(lambda: path.counters(5).frames == 3, 5.0, "three frames on every port")
    finally:
        path.stop()
    assert [path.counters(s).frames for s in range(6)] == [3] * 6
    assert len(path.latencies_s()) == 18 and not path.errors
    frames = [r for r in read_log(tmp_path / "decisions.jsonl").records if r.event == "frame"]
    assert len(frames) == 18
    assert all(r.t <= r.extra["decided_at"] <= r.extra["handed_at"] for r in frames)
    assert any(name == "kick_watchdog" for _, name, _ in link.commands)


def test_a_stalled_path_finds_its_frames_late_and_stops_for_the_overrun(ptys, tmp_path):
    path, link = running_path(ptys, tmp_path)
    try:
        send_frames(ptys, 1)
        wait_for(lambda: path.counters(5).frames == 1, 5.0, "the first frames")
        path.stall(2 * path.supervisor.deadline_s)
        time.sleep(0.01)
        send_frames(ptys, 2)                                # they wait on the ports while the thread sleeps
        wait_for(lambda: path.supervisor.overruns, 5.0, "the overrun")
    finally:
        path.stop()
    overrun = [r for r in read_log(tmp_path / "decisions.jsonl").records if "overran its" in r.reason]
    assert overrun and all(r.mode is Mode.STOP for r in overrun)
    stalled_kicks = [t for t, name, _ in link.commands if name == "kick_watchdog"]
    assert np.diff(stalled_kicks).max() >= 2 * path.supervisor.deadline_s - 0.005   # no kick while it slept


def test_a_vanished_port_is_an_error_the_path_survives(ptys, tmp_path):
    path, _ = running_path(ptys, tmp_path)
    try:
        send_frames(ptys, 1)
        wait_for(lambda: path.counters(5).frames == 1, 5.0, "the first frames")
        os.close(ptys[2][0])                                # the module's end goes away, as on an unplug
        wait_for(lambda: path.errors, 5.0, "the lost port reported")
        send_frames(ptys[:2], 2)
        wait_for(lambda: path.counters(1).frames == 2, 5.0, "the other ports still read")
        assert path.running
    finally:
        path.stop()
    assert isinstance(path.errors[0], DeviceDisconnected) and "slot 2 data" in str(path.errors[0])
