"""RobotLink: ur_rtde in a child process, driven without ever blocking the caller."""

import os
import queue
import signal
import threading
import time

import pytest

from fixtures.robot import emulator_events
from fixtures.waits import machine_load, wait_for
from hil.robot.link import RobotLink
from hil.robot.link.child import LinkChild, collapse
from hil.robot.link.parent import CHILD_START_S, replacement_reason
from hil.robot.link.protocol import ChildConfig, Command
from hil.robot.modes import SafetyMode

#: Each test waits on the UR emulator's real time (a reconnect, an unlock, a replaced child): not in test-fast
pytestmark = pytest.mark.slow

#: A call that does not wait on the robot returns in microseconds; one that waited on the stalled controller would
#: take seconds. The bound sits between, far from both, so a busy machine's scheduling cannot fail the test.
NOT_BLOCKING_S = 0.5


def slider_cap(rig):
    """The bench's own slider cap, or 0.8 against the emulator (below 1.0, so the cap shows)."""
    return rig.robot.max_speed_fraction if not rig.emulated else 0.8


@pytest.fixture
def link(robot_host, rig, ur_series):
    with RobotLink(robot_host, series=ur_series, remote_control_check=False,
                   max_speed_fraction=slider_cap(rig)) as link:
        link.wait_for_state(30.0)
        yield link


def running(link):
    state = link.state()
    return state is not None and state.program_running and not link.is_stale()


def commands(link, name):
    return [e for e in link.events() if e.kind == "command" and e.detail["name"] == name]


def test_the_link_reads_the_robot_and_the_capped_slider_scales_its_motion(link, robot_may_move):
    state = link.state()
    assert len(state.q) == 6 and len(state.tcp_pose) == 6
    assert state.safety_mode == SafetyMode.NORMAL
    # fresh at its own arrival, stale once older than stale_after_s (judged at given instants: a busy host may
    # leave the test more than stale_after_s between two lines, and the fixture waited for a fresh state already)
    assert not link.is_stale(now=link.state().received_at)
    assert link.is_stale(now=time.monotonic() + link.stale_after_s + 1.0)
    later = wait_for(lambda: link.state().timestamp > state.timestamp + 0.05 and link.state(), 5.0, "new snapshots")
    assert later.received_at > state.received_at
    wait_for(lambda: running(link), 15.0, "the control script")
    cap = link.max_speed_fraction
    link.set_speed_fraction(1.0)
    wait_for(lambda: link.state().speed_fraction == pytest.approx(cap), 5.0, "the slider at the cap")
    link.speed_j([0, 0, 0, 0, 0, 0.2], 1.0)                # wrist 3 only: the slowest motion there is
    wait_for(lambda: link.state().qd[5] == pytest.approx(0.2 * cap, rel=1e-3), 5.0, "0.2 rad/s x the cap")
    link.stop(2.0)
    wait_for(lambda: link.state().qd[5] == 0.0, 5.0, "standstill")


def test_states_are_what_the_emulator_had(ur_emulator, link):
    truth = ur_emulator.state()
    state = link.state()
    assert state.q == pytest.approx(truth["q"])
    assert state.tcp_pose == pytest.approx(truth["tcp"])
    assert state.speed_fraction == truth["speed_fraction"]


def test_commands_are_stamped_when_enqueued_sent_and_answered(ur_emulator, link):
    wait_for(lambda: running(link), 15.0, "the control script")
    link.protective_stop()
    done = wait_for(lambda: commands(link, "protective_stop"), 5.0, "the protective stop to be sent")[-1].detail
    assert done["ok"]
    arrived = emulator_events(ur_emulator, "command", name="triggerProtectiveStop")[-1]["t"]
    assert done["t_enqueued"] <= done["t_sent"] <= arrived <= done["t_done"]
    wait_for(lambda: link.state().safety_mode == SafetyMode.PROTECTIVE_STOP, 5.0, "the protective stop")


def test_a_kick_past_its_valid_until_is_dropped_and_a_timely_one_sent(ur_emulator, link):
    wait_for(lambda: running(link), 15.0, "the control script")
    before = len(commands(link, "kick_watchdog"))
    link.kick_watchdog(time.monotonic() - 0.001)               # already too late: vouches for stale information
    expired = wait_for(lambda: commands(link, "kick_watchdog")[before:], 5.0, "the late kick handled")[0].detail
    link.kick_watchdog(time.monotonic() + 5.0)
    sent = wait_for(lambda: commands(link, "kick_watchdog")[before + 1:], 5.0, "the timely kick sent")[0].detail
    assert expired["note"] == "expired" and expired["t_sent"] is None and not expired["ok"]
    assert sent["ok"] and sent["t_sent"] <= sent["args"][0]


def test_protective_stop_unlock_and_motion_again(ur_emulator_factory, ur_series):
    emulator = ur_emulator_factory(unlock_after_s=1.0)      # the 5 s rule itself is tested with ur_rtde's clients
    with RobotLink(emulator.host, series=ur_series, remote_control_check=False) as link:
        link.wait_for_state(30.0)
        _stop_unlock_and_move(emulator, link)


def _stop_unlock_and_move(emulator, link):
    wait_for(lambda: running(link), 15.0, "the control script")
    link.protective_stop()
    wait_for(lambda: link.state().safety_mode == SafetyMode.PROTECTIVE_STOP, 5.0, "the protective stop")
    link.unlock_protective_stop()
    refused = wait_for(lambda: commands(link, "unlock_protective_stop"), 5.0, "the early unlock")[-1].detail
    assert not refused["ok"] and "after occurrence" in refused["error"]
    stopped_at = emulator_events(emulator, "safety", safety_mode=SafetyMode.PROTECTIVE_STOP)[-1]["t"]
    time.sleep(max(0.0, stopped_at + emulator.unlock_after_s + 0.05 - time.monotonic()))
    link.unlock_protective_stop()
    wait_for(lambda: link.state().safety_mode == SafetyMode.NORMAL, 5.0, "normal mode")
    link.speed_j([0.2, 0, 0, 0, 0, 0], 5.0)
    wait_for(lambda: link.state().qd[0] > 0.19, 10.0, "motion after the script restarted")
    assert any(e.kind == "script_restarted" for e in link.events())
    link.stop(10.0)


def test_watchdog_stops_the_program_without_kicks(ur_emulator, link):
    wait_for(lambda: running(link), 15.0, "the control script")
    link.set_watchdog(10.0)
    for _ in range(15):
        link.kick_watchdog()
        time.sleep(0.03)
    assert link.state().program_running
    wait_for(lambda: not link.state().program_running, 3.0, "the watchdog to stop the program")
    assert emulator_events(ur_emulator, "program", action="stopped", reason="watchdog")


def test_motion_after_the_last_kick_expired_does_not_feed_the_watchdog(ur_emulator, link, robot_may_move):
    """A control loop's speedJ writes the watched command register too: sent after the safety path's last kick
    expired, it would keep a stalled path's arm moving, so the link drops it and the watchdog stops the program."""
    wait_for(lambda: running(link), 15.0, "the control script")
    link.set_watchdog(10.0)
    link.kick_watchdog(time.monotonic() + 0.05)
    before = len(commands(link, "speed_j"))
    deadline = time.monotonic() + 3.0
    while link.state().program_running and time.monotonic() < deadline:
        link.speed_j([0.05, 0, 0, 0, 0, 0], 5.0)             # a control loop streaming at 50 Hz
        time.sleep(0.02)
    assert emulator_events(ur_emulator, "program", action="stopped", reason="watchdog"), \
        f"the program still ran 3 s after the kick expired (machine load {machine_load()})"
    dropped = [c.detail for c in commands(link, "speed_j")[before:] if c.detail.get("note") == "no valid kick"]
    assert dropped and all(d["t_sent"] is None and not d["ok"] for d in dropped)
    # Vouched for again: motion is sent. Each try kicks anew, as a control loop does: at load 10 the link's child
    # took 4 s over one kick while its stream stalled and reconnected, and a single kick expired before the wait did
    def sent_again() -> list:
        link.kick_watchdog(time.monotonic() + 10.0)
        link.speed_j([0.05, 0, 0, 0, 0, 0], 5.0)
        return [c for c in commands(link, "speed_j")[before:] if c.detail["ok"]
                and c.detail["t_enqueued"] > dropped[-1]["t_done"]]

    wait_for(sent_again, 15.0, lambda: f"motion sent once a kick vouches again; the link said {link.events()}",
             interval_s=0.05)
    link.stop(10.0)


def test_kicks_feed_the_watchdog_of_a_script_paused_by_a_safeguard_stop(ur_emulator, link):
    wait_for(lambda: running(link), 15.0, "the control script")
    # 33 kick intervals. At 0.5 s a fresh run at load 6 failed it: the test kicked every 30-50 ms, but the link's
    # child completed none for the last 0.51 s before the watchdog fired (its nice -10 beside real-time worlds)
    period_s = 1.0
    link.set_watchdog(1.0 / period_s)
    kicks = [time.monotonic()]

    def kick() -> None:
        link.kick_watchdog()
        kicks.append(time.monotonic())

    def kick_for(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            kick()
            time.sleep(0.03)

    def kicking_until(mode: SafetyMode, what: str) -> None:
        def kicked_in_mode() -> bool:
            kick()
            state = link.state()
            return state is not None and state.safety_mode == mode
        wait_for(kicked_in_mode, 5.0, what, interval_s=0.03)

    kick_for(0.3)
    ur_emulator.safety_inputs(safeguard_a=False, safeguard_b=False)          # the safety I/O module's outputs low
    kicking_until(SafetyMode.SAFEGUARD_STOP, "the Safeguard Stop")
    kick_for(3 * period_s)                                                  # three watchdog periods, paused
    ur_emulator.safety_inputs(safeguard_a=True, safeguard_b=True)           # automatic reset
    kicking_until(SafetyMode.NORMAL, "the end of the Safeguard Stop")
    # the paused program resumes by itself; a loaded host may show NORMAL in the link's state before it does
    wait_for(lambda: kick() or running(link) or emulator_events(ur_emulator, "program", action="stopped"), 5.0,
             "the paused program to resume", interval_s=0.03)
    kick_for(0.3)
    stopped = emulator_events(ur_emulator, "program", action="stopped")
    gap_ms = 1000 * max(b - a for a, b in zip(kicks, kicks[1:], strict=False))
    assert running(link) and not [e for e in stopped if e.get("reason") == "watchdog"], (
        f"program stopped: {stopped}; the test's kicks were at most {gap_ms:.0f} ms apart, the watchdog "
        f"{1000 * period_s:.0f} ms ({machine_load()}); the link's last kicks "
        f"{[e for e in link.events() if e.kind == 'command' and e.detail.get('name') == 'kick_watchdog'][-5:]}, "
        f"its other events {[e for e in link.events() if e.kind not in ('state', 'command')][-10:]}")


def test_a_script_paused_by_a_safeguard_stop_is_not_replaced_while_the_link_still_holds_an_older_state(
        ur_emulator, robot_host, ur_series):
    """ur_rtde's control interface sees the pause at once; at 4 states a second the link's own state says NORMAL and
    PLAYING for up to 250 ms after. A command in that window must not upload the script afresh: the paused one
    resumes by itself when the Safeguard Stop ends, a new one would end it.

    A link that finds its stream dead reconnects and uploads the script afresh, rightly; on a busy host that can
    happen while the test waits for the script (seen once at load 8: ur_rtde's receive thread ended), so what is
    judged is the script the pause found, from the pause on."""
    with RobotLink(robot_host, series=ur_series, remote_control_check=False, state_hz=4.0,
                   reconnect_after_s=10.0) as slow:
        slow.wait_for_state(30.0)
        wait_for(lambda: (slow.kick_watchdog() or True) and slow.state().program_running, 15.0, "the control script")
        ur_emulator.safety_inputs(safeguard_a=False, safeguard_b=False)
        wait_for(lambda: slow.kick_watchdog() or slow.state().safety_mode == SafetyMode.SAFEGUARD_STOP, 5.0,
                 "the Safeguard Stop", interval_s=0.01)
        ur_emulator.safety_inputs(safeguard_a=True, safeguard_b=True)
        wait_for(lambda: slow.kick_watchdog() or slow.state().program_running, 5.0, "the program to resume",
                 interval_s=0.01)
        events = [(e.kind, e.detail) for e in slow.events() if e.kind not in ("command", "state")]
    paused = emulator_events(ur_emulator, "safety", safety_mode=int(SafetyMode.SAFEGUARD_STOP))[0]["t"]
    programs = emulator_events(ur_emulator, "program")
    assert [e["action"] for e in programs if e["t"] <= paused][-1] == "started", "no script ran when the pause came"
    assert not [e for e in programs if e["t"] > paused], f"the link's events: {events}"


def test_a_stall_is_seen_as_stale_and_the_link_recovers_without_blocking(ur_emulator, link):
    # the stall must find every interface up: a control interface still connecting when it begins waits it out in
    # ur_rtde's constructor, and its child sees no gap to reconnect from
    wait_for(lambda: (link.kick_watchdog() or True) and running(link), 15.0, "the control script")
    # 4.5 s: well past ur_rtde's 2.5 s receive timeout, so its receive thread gives up and the child reconnects (at
    # 3 s a receive thread that read the last bytes late outlived the gap: stale, then fresh, no disconnect)
    ur_emulator.inject("stall", seconds=4.5)
    wait_for(link.is_stale, 5.0, "the link to go stale")
    slowest = 0.0
    deadline = time.monotonic() + 3.5
    while time.monotonic() < deadline:
        start = time.monotonic()
        link.state()
        link.is_stale()
        link.set_speed_fraction(0.5)
        link.kick_watchdog()
        slowest = max(slowest, time.monotonic() - start)
        time.sleep(0.01)
    assert slowest < NOT_BLOCKING_S
    wait_for(lambda: not link.is_stale(), 15.0, lambda: f"fresh state after the stall; the link said {link.events()}")

    def recovered() -> bool:
        kinds = [e.kind for e in link.events()]
        return ("disconnected" in kinds and "reconnected" in kinds) or "child_restarted" in kinds

    # reconnected in the child, or (if ur_rtde crashed during the stall) a fresh child from the supervisor; the
    # child's events come through a queue, the state through shared memory: the fresh state can be read first
    wait_for(recovered, 5.0, lambda: f"the link's account of the stall: {[e.kind for e in link.events()]}")
    # the control script was stopped with the stream down (the arm halts); it comes back when a command needs it
    assert emulator_events(ur_emulator, "program", action="stopped")

    def moving() -> bool:                 # speedJ is sent each cycle, as a control loop does (never replayed late)
        link.speed_j([0.2, 0, 0, 0, 0, 0], 5.0)
        return link.state().qd[0] == pytest.approx(0.2 * 0.5)

    wait_for(moving, 15.0, lambda: f"motion at the slider's 0.5 after the stall; the arm at {link.state()}, the "
                                   f"link said {link.events()}", interval_s=0.05)
    link.stop(10.0)


@pytest.mark.parametrize("when", ["before the link sees the drop", "while the link is down"])
def test_slider_writes_reach_the_controller_after_its_rtde_connections_closed(ur_emulator, link, when):
    """A closed RTDE connection leaves ur_rtde's IO interface writing into a dead socket while it reports success:
    the link connects it afresh with the state stream; a slider write made meanwhile is sent then, and one that
    went into the dead socket before the link saw the drop is sent again."""
    link.wait_for_state()
    link.set_speed_fraction(0.5)
    wait_for(lambda: emulator_events(ur_emulator, "command", name="speed_slider"), 10.0, "the first slider write")
    ur_emulator.inject("drop", servers=["rtde"])
    ur_emulator.inject("stall", seconds=0.5)      # down long enough for the child to see it (a pulled cable)
    if when == "while the link is down":
        wait_for(lambda: any(e.kind == "disconnected" and e.detail["interface"] == "io" for e in link.events()),
                 10.0, "the link to drop its IO interface")
    link.set_speed_fraction(0.3)
    wait_for(lambda: not link.is_stale(), 15.0, "fresh state after the drop")
    wait_for(lambda: [e for e in emulator_events(ur_emulator, "command", name="speed_slider")
                      if e["args"].get("fraction") == pytest.approx(0.3)], 15.0,
             lambda: f"the slider write made while the link was down; the link said {link.events()}")
    link.set_speed_fraction(0.7)
    wait_for(lambda: (s := link.state()) is not None and s.speed_fraction == pytest.approx(0.7), 10.0,
             lambda: f"the controller at the slider 0.7; the link said {link.events()}")


def test_a_dead_child_is_replaced(ur_emulator, link):
    old = link.child_pid
    os.kill(old, signal.SIGKILL)
    wait_for(lambda: link.child_pid not in (old, None), 10.0, "a new child")
    wait_for(lambda: not link.is_stale(), 30.0, "fresh state from the new child")
    assert any(e.kind == "child_restarted" for e in link.events())


def test_a_replaced_child_arms_the_watchdog_again(ur_emulator, link):
    """The watchdog is armed once, at the start: a child that replaces a dead one must arm it too, or a stalled path
    behind a replaced child would never be stopped by it."""
    wait_for(lambda: running(link), 15.0, "the control script")
    link.set_watchdog(10.0)
    wait_for(lambda: emulator_events(ur_emulator, "command", name="setWatchdog"), 5.0, "the watchdog armed")
    old = link.child_pid
    killed = time.monotonic()
    os.kill(old, signal.SIGKILL)
    wait_for(lambda: link.child_pid not in (old, None), 10.0, "a new child")
    wait_for(lambda: [e for e in emulator_events(ur_emulator, "command", name="setWatchdog") if e["t"] > killed],
             15.0, lambda: f"the new child arming the watchdog; the link said {link.events()}")
    wait_for(lambda: [e for e in emulator_events(ur_emulator, "program", action="stopped", reason="watchdog")
                      if e["t"] > killed], 10.0, "the watchdog stopping the new child's script without kicks")


def test_commands_sent_while_the_child_is_replaced_reach_the_new_one(ur_emulator, link):
    errors: list[BaseException] = []
    sending, done = threading.Event(), threading.Event()

    def send() -> None:                   # as the safety path does: from its own thread, at any moment
        while not done.is_set():
            if not sending.wait(0.01):
                continue
            try:
                link.set_speed_fraction(0.4)
            except BaseException as err:  # noqa: BLE001 - the test reports whatever escaped
                errors.append(err)
                return

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    try:
        for _ in range(2):
            old = link.child_pid
            sending.set()                 # flat out while the supervisor swaps the child and its queues
            os.kill(old, signal.SIGKILL)
            wait_for(lambda old=old: link.child_pid not in (old, None), 10.0, "a new child")
            sending.clear()
            wait_for(lambda: not link.is_stale(), 30.0, "fresh state from the new child")
    finally:
        done.set()
        sender.join(5.0)
    assert errors == []
    link.set_speed_fraction(0.3)
    wait_for(lambda: link.state().speed_fraction == pytest.approx(0.3), 15.0,
             lambda: f"the slider at 0.3; the link said {link.events()[-3:]}")


def test_a_hung_child_is_replaced(ur_emulator, robot_host):
    # hang_after_s: short for the test, yet longer than a connect into ur_rtde takes on a loaded host (a child
    # beats before each call, not during it)
    with RobotLink(robot_host, remote_control_check=False, hang_after_s=3.0) as link:
        link.wait_for_state(30.0)
        old = link.child_pid
        os.kill(old, signal.SIGSTOP)                # as a ur_rtde call that never returns
        wait_for(lambda: link.child_pid not in (old, None), 10.0, "the hung child to be replaced")
        wait_for(lambda: not link.is_stale(), 30.0,
                 lambda: f"fresh state from the new child; the link said {link.events()}")
        reasons = [e.detail["reason"] for e in link.events() if e.kind == "child_restarted" and e.detail["pid"] == old]
        assert len(reasons) == 1 and "stopped beating" in reasons[0], \
            f"child {old} replaced for {reasons}; the link said {link.events()}"


def test_a_fresh_child_has_its_start_to_beat_and_a_started_one_its_hang_limit():
    """A new interpreter that imports ur_rtde takes seconds on a loaded host: a hang limit shorter than that would
    replace every new child before its first beat, over and over (seen with hang_after_s = 1 s beside a suite)."""
    started = 100.0
    assert replacement_reason(None, started, 0.0, started + 5.0, hang_after_s=1.0) is None
    assert "did not start" in replacement_reason(None, started, 0.0, started + CHILD_START_S + 0.1, hang_after_s=1.0)
    assert replacement_reason(None, started, started + 5.0, started + 5.5, hang_after_s=1.0) is None
    assert "stopped beating for 1.5 s" in replacement_reason(None, started, started + 5.0, started + 6.5, 1.0)
    assert replacement_reason(-9, started, started + 5.0, started + 5.1, 1.0) == "the child exited (code -9)"


def test_queued_commands_collapse_to_what_matters():
    queued = [Command(name, ident, args, 0.0) for name, ident, args in (
        ("speed_j", 1, ()), ("set_speed_fraction", 2, (0.5,)), ("speed_j", 3, ()), ("protective_stop", 4, ()),
        ("set_speed_fraction", 5, (0.2,)), ("speed_j", 6, ()), ("kick_watchdog", 7, ()), ("kick_watchdog", 8, ()))]
    kept, dropped = collapse(queued)
    assert [c.ident for c in kept] == [4, 5, 6, 8]
    assert sorted(c.ident for c in dropped) == [1, 2, 3, 7]


class ScriptEndingControl:
    """ur_rtde's control interface whose script its watchdog ends while a stop waits to be carried out: ur_rtde
    then gives up on the stop and returns False."""

    def __init__(self) -> None:
        self.running = True

    def isProgramRunning(self) -> bool:  # noqa: N802 (ur_rtde's name)
        return self.running

    def triggerProtectiveStop(self) -> bool:  # noqa: N802
        self.running = False
        return False


def test_a_stop_whose_script_ended_before_carrying_it_out_says_so():
    events: queue.Queue = queue.Queue()
    child = LinkChild(ChildConfig("127.0.0.1", "e", None, 29999, 1.0, None, "normal"), queue.Queue(), events,
                      None)  # type: ignore[arg-type]
    child.control = ScriptEndingControl()
    assert child._execute(Command("protective_stop", 1, (), time.monotonic()), time.monotonic())
    detail = events.get_nowait().detail
    assert (detail["name"], detail["ok"], detail.get("note")) == ("protective_stop", False, "script stopped meanwhile")


def test_bad_arguments_are_refused_in_the_caller():
    link = RobotLink("127.0.0.1")
    with pytest.raises(ValueError, match="finite"):
        link.set_speed_fraction(float("nan"))
    with pytest.raises(ValueError, match="6 finite"):
        link.speed_j([0.1] * 5, 1.0)
    with pytest.raises(ValueError, match="max_speed_fraction"):
        RobotLink("127.0.0.1", max_speed_fraction=1.5)


def test_a_link_closes_cleanly_after_a_flood_of_commands_across_a_child_swap(robot_host, rig, ur_series):
    cap = slider_cap(rig)
    link = RobotLink(robot_host, series=ur_series, remote_control_check=False, max_speed_fraction=cap)
    link.start()
    try:
        link.wait_for_state(30.0)
        old = link.child_pid
        os.kill(old, signal.SIGSTOP)                # busy elsewhere while the caller floods it, then dead
        sliders = [0.1 + (i % 7) * 0.01 for i in range(20_000)]
        for fraction in sliders:
            link.set_speed_fraction(fraction)
        os.kill(old, signal.SIGKILL)
        wait_for(lambda: link.child_pid not in (old, None), 10.0, "a new child")
        wait_for(lambda: not link.is_stale(), 30.0, "fresh state from the new child")
        newest = min(cap, sliders[-1])
        wait_for(lambda: link.state().speed_fraction == pytest.approx(newest), 15.0, "the newest slider write")
    finally:
        link.close()
    closed = [e for e in link.events() if e.kind == "closed"]
    assert closed[-1].detail == {"exitcode": 0}, "the child had to be killed"
