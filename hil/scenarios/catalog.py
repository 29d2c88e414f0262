"""The end-to-end safety scenarios, as plain data: what the radars see, what goes wrong and when, what must happen.

Every scenario plays in the scenario cell (`hil.scenes.catalog.cell`: nothing static within reach of the moving ring)
with the arm working on its path (`hil.scenarios.motion`) and the safety path running with the shipped defaults.
Each one starts with the path in NORMAL and the person entering from outside every S_p, so that whatever happens
after is the path's doing. What a scenario asserts:

- `expect_modes`: modes the decision log must show in this order (others may come between: REDUCED steps come and
  go as the separation changes), starting with the mode the scenario began in; `final_mode`, if given, the mode at
  its end (a stop that must hold);
- no violation, judged from ground truth (`hil.scenarios.judge`);
- for each fault: its safe state reached within its deadline (`Fault.deadline_s`, derived in `Fault.why` from the
  rules and figures of the shipped safety config and the ring cfg: 66.7 ms frames, radars lost after 1.5 periods,
  3 rejected frames within 1 s, robot state stale after 100 ms, a 100 ms decision deadline and 8 ms to the
  controller, the RTDE watchdog at 10 Hz kicked every 33 ms).

Durations are as short as the action allows, with a second to spare for a busy machine: the scene clock starts
where the action starts, and a scenario that stops the arm runs on to show the resume only where the resume is part
of the point (the UR's 5 s unlock delay is real).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hil.errors import InputError


@dataclass(frozen=True)
class Fault:
    """A fault injected `at_s` seconds into the scenario (scene time)."""

    at_s: float
    target: str                          # "radar": the module host's faults; "robot": the UR emulator's;
                                         # "path": the safety path's own thread (`SafetyPath.stall`); "can":
                                         # the emulated CAN bus, adapter and module (`hil.can.emulator.faults`)
    name: str
    params: dict[str, Any] = field(default_factory=dict)
    slots: tuple[int, ...] = ()          # radar faults: the modules that show it
    safe_state: str = "stop"             # "stop": a stop at the controller; "reduced": the slider at most the
                                         # degraded cap (or a stop); "safeguard": the Safeguard Stop input low
    deadline_s: float = 0.5              # injection -> the safe state's command at the UR emulator
    why: str = ""                        # how the deadline follows from the path's rules

    def describe(self) -> str:
        where = f" on slot {', '.join(map(str, self.slots))}" if self.slots else f" on the {self.target}"
        args = ", ".join(f"{k}={v}" for k, v in self.params.items())
        return f"{self.name}({args}){where}"


@dataclass(frozen=True)
class Scenario:
    """One scenario: a named scene (`hil.scenes.catalog.SCENES`), faults, how long it plays, what must happen."""

    name: str
    title: str
    scene: str
    duration_s: float
    expect_modes: tuple[str, ...]
    shows: str                           # what it demonstrates: the report, `hil demo --list`, the docs
    final_mode: str | None = None
    faults: tuple[Fault, ...] = ()

    @property
    def expects_stop(self) -> bool:
        return "STOP" in self.expect_modes


_ALL = (0, 1, 2, 3, 4, 5)

#: The module sees a fault in the next demand pair (one refresh, 20 ms, on time) or, with none valid, at its SCT.
_NEXT_PAIR = ("the module sees it in the next demand pair, or trips when no valid one comes for one SCT (200 ms on "
              "the emulated rig, rigs/emulated.toml), then its output response (5 ms) and the controller's next "
              "period (2 ms): 207 ms, 0.3 s with scheduling slack.")
#: (fault, what it is, how its deadline follows): `hil.can.emulator.faults`. An unplugged adapter is plugged back in between
#: scenarios, and the host's channel opens it again by its stable path (`hil.can.emulator.network`).
_CAN_FAULTS = (
    ("corruption", "A bit flips in a demand frame where the CRC misses it", _NEXT_PAIR),
    ("repetition", "A stuck producer repeats one demand pair", _NEXT_PAIR),
    ("sequence", "Two demand pairs arrive out of order", _NEXT_PAIR),
    ("loss", "Every demand frame is lost", _NEXT_PAIR),
    ("delay", "A gateway holds the demand frames for three SCTs", _NEXT_PAIR),
    ("insertion", "A stale demand pair is sent again", _NEXT_PAIR),
    ("masquerade", "Another node sends well-formed demands as the host", _NEXT_PAIR),
    ("addressing", "A demand meant for another module reaches this one", _NEXT_PAIR),
    ("bus_off", "The host's adapter goes bus-off", _NEXT_PAIR),
    ("adapter_unplugged", "The host's USB-CAN adapter is pulled out", _NEXT_PAIR),
    ("module_reset", "The safety I/O module resets", "its outputs drop at once on the reset (no response time), the "
     "controller's next period (2 ms): 0.1 s with scheduling slack."),
)

SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    Scenario(
        "approach_leave", "approach and leave", "cell_approach_leave", 8.5,
        ("NORMAL", "REDUCED", "STOP", "NORMAL"),
        "A person walks straight at slot 0 from 5.5 m to 1.2 m at 1.3 m/s, stands 0.5 s and walks back out: the arm "
        "slows as they come, its speed scaled to 0 before the separation reaches S_p (no protective stop), and "
        "speeds up again as soon as the separation allows on their way out."),
    Scenario(
        "pass_by_1m", "straight pass-by at 1 m", "cell_pass_by_1m", 9.0,
        ("NORMAL", "STOP", "NORMAL"),
        "A person walks past the ring 1 m in front of slot 0, from 4.5 m to one side to 4.5 m to the other, at 1.3 m/s "
        "(the reference rig's straight test): seen by one module after the other, stopped on the way in, resumed "
        "after the person has gone by."),
    Scenario(
        "figure_eight", "double figure-eight (10 s laps)", "cell_figure_eight", 12.0,
        ("NORMAL", "STOP"), shows=(
            "A person walks in and laps the reference rig's double figure-eight 1.4-3.8 m in front of slot 0, toward "
            "and away from the arm: the arm is held while the loop brings them close and runs slowly while the far "
            "end of the loop allows it.")),
    Scenario(
        "standing", "a person standing still near the arm", "cell_standing", 9.0,
        ("NORMAL", "STOP"), final_mode="STOP", shows=(
            "A person walks in and stands still 1.5 m in front of slot 0 (there from 3.3 s), past the robot's 5 s "
            "unlock delay after the latest stop that keeps S_p: a still person next to a still ring gives the radars "
            "little Doppler, yet the stop holds.")),
    Scenario(
        "two_people", "two people", "cell_two_people", 11.5,
        ("NORMAL", "STOP", "NORMAL"),
        "One person walks at slot 0 and one at slot 3 from the other side of the robot; the first leaves while "
        "the second still stands 2.5 m away: the arm resumes only after both have gone."),
    Scenario(
        "fast_approach", "a person faster than 2 m/s", "cell_fast_approach", 7.0,
        ("NORMAL", "STOP", "NORMAL"),
        "A person runs at slot 0 at 2.5 m/s from 6 m: the measured approach speed replaces ISO 13855's 1.6 m/s in "
        "S_p, so the stop comes farther out; the arm resumes after the person has walked back out."),
    Scenario(
        "radar_loss", "radar loss in the person's sector", "cell_sector_walk", 4.5,
        ("NORMAL", "REDUCED", "STOP"), faults=(
            Fault(0.2, "radar", "stall", {"seconds": 30.0}, slots=(1,), safe_state="reduced", deadline_s=0.3, why=(
                "slot 1 is lost 1.5 frame periods (100 ms) after its last frame; a frame already on the wire when "
                "the module stalled can still arrive (one more period, 67 ms); then the decision and the slider "
                "command (the 100 ms deadline + 8 ms): 275 ms, 0.3 s with scheduling slack. Slots 0 and 2 still "
                "cover its sector, so the safe state is REDUCED (slider <= 0.5), and they must stop the arm for the "
                "person.")),),
        shows=("The module facing a person walking in from 7.5 m goes silent before the person comes within the "
               "path's range: its neighbours still cover its sector, so the arm slows to the degraded cap at once, "
               "and it is stopped by what the neighbours see.")),
    Scenario(
        "data_stall", "a data stall", "cell_far_walker", 6.5,
        ("NORMAL", "STOP", "NORMAL"), faults=(
            Fault(0.3, "radar", "stall", {"seconds": 1.0}, slots=_ALL, deadline_s=0.3, why=(
                "every radar is stale 1.5 frame periods (100 ms) after its last frame, one more period for a "
                "frame in flight (67 ms), then the decision and the stop command (108 ms): 275 ms, 0.3 s with "
                "slack.")),),
        shows=("All six data ports go silent for 1 s (the ring's hub stalls): the path stops the arm within the "
               "staleness deadline and resumes after the stall and the unlock delay.")),
    Scenario(
        "garbage_burst", "a garbage burst", "cell_far_walker", 6.5,
        ("NORMAL", "STOP", "NORMAL"), faults=(
            Fault(0.3, "radar", "garbage", {"bytes": 4000}, slots=(0,), deadline_s=0.45, why=(
                "the burst goes out before slot 0's next frame (<= 1 period, 67 ms) and takes 43 ms on the wire; "
                "the next three frames are cut short, each rejected when the following frame's magic word "
                "arrives (3 periods, 200 ms): the third rejection within 1 s is a burst; then the decision and "
                "the stop command (108 ms): 418 ms, 0.45 s with slack."),
                  ),
            Fault(0.3, "radar", "truncate", {"frames": 3, "keep_fraction": 0.6}, slots=(0,), deadline_s=0.45,
                  why="(the frames cut short that come with the garbage burst: the same deadline)"),
        ),
        shows=("Line noise on slot 0's data port: a burst of random bytes and three frames cut short. The decoder "
               "rejects each broken frame and recovers at the next intact one; three rejections within 1 s mean "
               "the port cannot be trusted, and the arm stops.")),
    Scenario(
        "robot_link_loss", "robot link loss", "cell_far_walker", 8.0,
        ("NORMAL", "STOP", "NORMAL"), faults=(
            Fault(0.3, "robot", "drop", {"servers": ["rtde"]}, deadline_s=0.2, why=(
                "the controller's RTDE connections close, so the host's commands cannot reach it: the RTDE "
                "watchdog the path armed (10 Hz) stops the program 100 ms after the last kick, kicks come at "
                "least every 33 ms, plus a controller period: 141 ms, 0.2 s with slack. (ur_rtde's control "
                "interface, reconnecting at once, usually stops the script itself first.) The path sees the robot "
                "state go stale after 100 ms and stops; its stop reaches the controller once the link has "
                "reconnected.")),
            Fault(0.3, "robot", "stall", {"seconds": 0.5}, deadline_s=0.25, why=(
                "the link stays down for half a second, as a pulled cable does (without it ur_rtde sometimes "
                "reconnects within the 100 ms the path allows a robot state, and the path never sees the loss): "
                "the robot state is stale after 100 ms, then the decision and the stop (108 ms), 0.25 s with slack; "
                "the watchdog above stops the program first.")),),
        shows=("The RTDE connections to the controller drop and nothing comes for half a second: the arm stops by "
               "the controller's own watchdog, the path declares the robot state stale and holds the stop, the "
               "link reconnects and the path resumes after the unlock delay.")),
    Scenario(
        "starved_path", "a starved safety path", "cell_far_walker", 8.0,
        ("NORMAL", "STOP", "NORMAL"), faults=(
            Fault(0.3, "path", "stall", {"seconds": 0.5}, deadline_s=0.2, why=(
                "the path's thread stops deciding, as on a host starved of CPU: no more kicks, and the arm's own "
                "speedJ stream is held to the last kick's valid_until, so nothing feeds the RTDE watchdog (10 Hz): "
                "it stops the program 100 ms after the last kick, kicks come at least every 33 ms, plus a "
                "controller period: 141 ms, 0.2 s with slack (on CAN the demand is withheld too, and the module's "
                "SCT trips). When the thread runs again, every frame it finds queued is past the 100 ms deadline: "
                "an overrun, and a protective stop.")),),
        shows=("The arm works at full speed and the path's thread stops deciding for half a second, as on a host "
               "starved of CPU: the controller's watchdog stops the arm within one watchdog period of the last "
               "kick, the backlog of frames the path finds when it runs again is an overrun that holds a "
               "protective stop, and the arm resumes after the unlock delay.")),
    Scenario(
        "bench_worker", "a worker at the bench", "cell_bench_worker", 7.5,
        ("NORMAL", "STOP", "NORMAL"),
        "A worker walks in to the bench 1.9 m ahead of slot 0 (about 1.7 m from the arm's path), works there 2 s and "
        "walks back out: the arm slows as the worker comes, is held while the worker is within S_p, and speeds up "
        "again as soon as the separation allows, with no protective stop to unlock."),
    Scenario(
        "pass_by_2m", "a person passing at 2 m", "cell_pass_by_2m", 6.5,
        ("NORMAL", "STOP"),
        "A person walks past the ring 2 m in front of slot 0, from 3.5 m to one side to 3.5 m to the other: the "
        "arm's speed follows the separation down and back up as they pass."),
    Scenario(
        "door_to_bench", "a worker through the door to the bench", "cell_door_to_bench", 5.0,
        ("NORMAL", "STOP"), final_mode="STOP", shows=(
            "A worker comes in through the door 4 m to the arm's right and walks to the bench: a newcomer at the "
            "edge of the zone costs a slowdown, and the worker at the bench holds the arm.")),
    Scenario(
        "walk_away", "a person walking away from the arm", "cell_walk_away", 5.5,
        ("NORMAL", "REDUCED"), shows=(
            "A person walks toward slot 0 to 3.0 m, turns and walks straight away: the arm slows as they come and "
            "is back at full speed soon after they walk away (in the directed v_h mode, as soon as the track shows "
            "them leaving).")),
    Scenario(
        "empty_cell", "nobody in the cell", "cell_empty", 6.0,
        ("NORMAL",), final_mode="NORMAL", shows=(
            "Nobody comes: the radars still report the room's clutter residue, the wall's band and their own "
            "near-field leakage (realism on), and none of it may slow or stop the arm.")),
    Scenario(
        "reflective_wall", "a person beside a metal wall", "cell_reflective_wall", 9.0,
        ("NORMAL", "STOP", "NORMAL"), shows=(
            "A person walks at slot 0 along a metal wall 1.5 m to the arm's right, stands 1 s at 1.5 m and walks back "
            "out: the wall shows them twice (the mirror image behind it, single-bounce ghosts with their Doppler) "
            "and leaves clutter residue in the zone; the ghosts lie farther than the person, the arm is held for "
            "the person and resumes once they have gone.")),
    Scenario(
        "still_worker", "a person standing quite still", "cell_still_worker", 9.0,
        ("NORMAL", "STOP"), final_mode="STOP", shows=(
            "A person walks in and stands 2.5 m in front of slot 1, swaying less than most: the radars lose them "
            "for up to about 0.9 s at a time (realism on), and the person memory keeps the arm stopped through "
            "every gap.")),
    Scenario(
        "still_3s", "a person standing perfectly still 3 s at 1 m", "cell_still_3s", 8.5,
        ("NORMAL", "STOP"), shows=(
            "A person walks in to 1 m in front of slot 0 and stands perfectly still for 3 s (no sway, no breathing: "
            "clutterRemoval leaves nothing of them), longer than the person memory: the restart interlock holds "
            "them where last seen, and the arm stays stopped until they are seen moving again.")),
    Scenario(
        "still_3s_breathing", "a person standing still 3 s at 1 m, breathing", "cell_still_3s_breathing", 8.5,
        ("NORMAL", "STOP"), shows=(
            "As still_3s, the person swaying and breathing: seen now and then through clutterRemoval, held by the "
            "interlock between.")),
    Scenario(
        "still_10s", "a person standing perfectly still 10 s at 1 m", "cell_still_10s", 16.0,
        ("NORMAL", "STOP"), shows=(
            "A person stands perfectly still 1 m from the arm for 10 s, five times the person memory: the arm stays "
            "stopped until they walk out.")),
    Scenario(
        "still_10s_breathing", "a person standing still 10 s at 1 m, breathing", "cell_still_10s_breathing", 16.0,
        ("NORMAL", "STOP"), shows="As still_10s, the person swaying and breathing."),
    Scenario(
        "still_slow_step", "a still person leaving with a slow step", "cell_still_slow_step", 10.5,
        ("NORMAL", "STOP"), shows=(
            "A person stands perfectly still 3 s at 1 m, then steps back slowly (0.3 m/s) and walks out: the slow "
            "step is seen where they stood, which clears them; the arm resumes once they have walked out.")),
    Scenario(
        "still_and_walker", "one person still, another walking away", "cell_still_and_walker", 9.0,
        ("NORMAL", "STOP"), final_mode="STOP", shows=(
            "One person stands perfectly still 1.2 m from the arm while another walks in from the far side and away "
            "again: the walker, seen all along, never stands for the still person, and the arm stays stopped.")),
    *(Scenario(f"can_{name}", f"CAN channel fault: {name.replace('_', ' ')}", "cell_far_walker", 2.0,
               ("NORMAL", "STOP"), faults=(
                   Fault(0.3, "can", name, safe_state="safeguard", deadline_s=0.3 if why is _NEXT_PAIR else 0.1,
                         why=why),), shows=(
                   f"{what}: the safety I/O module takes its safe state and the arm its Safeguard Stop, and it "
                   "stays there until the host asks for the reset, which the module takes only once the fault is "
                   "gone."))
      for name, what, why in _CAN_FAULTS),
)}

#: What `hil demo` plays without --scenario: the whole stop path in one run (slow down, stop, resume).
DEFAULT_SCENARIO = "approach_leave"


def scenario(name: str) -> Scenario:
    try:
        return SCENARIOS[name]
    except KeyError:
        raise InputError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}") from None
