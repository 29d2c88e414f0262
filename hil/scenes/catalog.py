"""The named scenes the emulators, the scenarios and `hil radar emulate --scene` play: a room and a cell, with
people walking the paths the scenarios need."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from hil.errors import InputError
from hil.scenes.bodies import Body, Person, Reflector
from hil.scenes.paths import BackAndForth, FigureEight, Intrusions, Route, Standing
from hil.scenes.realism import Realism, Room, Surface, ceiling, floor
from hil.scenes.scene import Scene

if TYPE_CHECKING:
    pass


def room() -> list[Reflector]:
    """The static clutter of the reference cell: a wall 6 m ahead, a cabinet, a pillar, the robot's pedestal."""
    wall = [Reflector((6.5, y, z), 2.0) for y in (-2.0, -1.0, 0.0, 1.0, 2.0) for z in (0.5, 1.5)]
    return wall + [
        Reflector((1.8, -2.2, 0.9), 3.0),     # a cabinet
        Reflector((-2.5, 1.2, 1.2), 1.5),     # a pillar behind the robot
        Reflector((0.3, 0.0, 0.4), 0.5),      # the pedestal, below the ring
    ]


#: The reference room's surfaces: floor, a 3 m ceiling, the wall 6.5 m ahead (its band of clutter residue) and
#: side walls 3.5 m either side of the robot (the reference's room was about 6 m across).
ROOM = Room((floor(), ceiling(), Surface((6.5, 0.0, 0.0), (-1.0, 0.0, 0.0), -8.0, band_per_frame=2.0),
             Surface((0.0, 3.5, 0.0), (0.0, -1.0, 0.0), -10.0), Surface((0.0, -3.5, 0.0), (0.0, 1.0, 0.0), -10.0)))


#: The scenario cell's surfaces: the same floor, ceiling and wall ahead; side walls 5 m out (beyond its door).
CELL_ROOM = Room((*ROOM.surfaces[:3], Surface((0.0, 5.0, 0.0), (0.0, -1.0, 0.0), -10.0),
                  Surface((0.0, -5.0, 0.0), (0.0, 1.0, 0.0), -10.0)))


def _ahead(slot_azimuth_deg: float, range_m: float, across_m: float = 0.0) -> tuple[float, float]:
    """Floor point `range_m` along the boresight of the slot looking at `slot_azimuth_deg` (world azimuth, from +x,
    counter-clockwise), `across_m` to its left, measured from the ring (at x = 0.5) in the default pose."""
    a = math.radians(slot_azimuth_deg)
    return (0.5 + range_m * math.cos(a) - across_m * math.sin(a), range_m * math.sin(a) + across_m * math.cos(a))


def _default(t0: float | None) -> Scene:
    """A person walking back and forth 1.6-3.8 m in front of slot 0 (the whole walk within its view)."""
    walker = Person(BackAndForth(_ahead(0, 1.65, -0.35), _ahead(0, 3.8, 0.5), speed_mps=1.2), id=0)
    return Scene([walker], room(), name="default", t0=t0, room=ROOM)


def _pass_by_1m(t0: float | None) -> Scene:
    """A person walking past slot 0 at 1 m, 3 m either side of its boresight, and back."""
    walker = Person(BackAndForth(_ahead(0, 1.0, -3.0), _ahead(0, 1.0, 3.0), speed_mps=1.3), id=0)
    return Scene([walker], room(), name="pass_by_1m", t0=t0, room=ROOM)


def _figure_eight(t0: float | None) -> Scene:
    """The reference's double figure-eight in front of slot 0, 1.4-3.8 m away, one lap every 10 s."""
    walker = Person(FigureEight(_ahead(0, 2.6), length_m=2.4, width_m=1.6, axis_rad=0.0, lap_s=10.0), id=0)
    return Scene([walker], room(), name="figure_eight", t0=t0, room=ROOM)


def _approach_leave(t0: float | None) -> Scene:
    """A person walking straight at slot 0 from 4.5 m to 0.8 m, pausing 1 s, and walking away again."""
    walker = Person(BackAndForth(_ahead(0, 4.5), _ahead(0, 0.8), speed_mps=1.0, dwell_s=1.0), id=0)
    return Scene([walker], room(), name="approach_leave", t0=t0, room=ROOM)


def _standing(t0: float | None) -> Scene:
    """A person standing still 2 m in front of slot 0, facing the robot (breathing, heartbeat)."""
    return Scene([Person(Standing(_ahead(0, 2.0), facing_rad=math.pi), id=0)], room(), name="standing", t0=t0,
                 room=ROOM)


def _two_people(t0: float | None) -> Scene:
    """The default walker in front of slot 0 and a second person walking 2-3.5 m in front of slot 3."""
    first = Person(BackAndForth(_ahead(0, 1.65, -0.35), _ahead(0, 3.8, 0.5), speed_mps=1.2), id=0)
    second = Person(BackAndForth(_ahead(180, 2.0, 0.6), _ahead(180, 3.5, -0.6), speed_mps=1.0),
                    body=Body(height_m=1.65), id=1, phase_s=1.3)
    return Scene([first, second], room(), name="two_people", t0=t0, room=ROOM)


def _fast_approach(t0: float | None) -> Scene:
    """A person running at slot 0 at 2.5 m/s from 5 m to 0.6 m, then walking back at 1 m/s."""
    runner = Person(BackAndForth(_ahead(0, 5.0), _ahead(0, 0.6), speed_mps=2.5, return_speed_mps=1.0,
                                 dwell_s=0.5), id=0)
    return Scene([runner], room(), name="fast_approach", t0=t0, room=ROOM)


def _empty(t0: float | None) -> Scene:
    """Nobody: only the room's static clutter."""
    return Scene([], room(), name="empty", t0=t0, room=ROOM)


def cell() -> list[Reflector]:
    """The scenario cell's static clutter: the wall 6 m ahead and nothing else within reach of the ring. A ring on a
    moving arm sees static objects move (clutterRemoval only removes what is still relative to the module), so a
    cabinet within the guarded zone would be a person to the safety path, which has no map of the cell."""
    return [r for r in room() if r.position[0] > 6.0]


#: Where the scenario cell's people come from: this far ahead of slot 0, outside every S_p at full speed.
CELL_ENTRY_M = 5.5


def _cell_approach_leave(t0: float | None) -> Scene:
    """A person walking from 5.5 m straight at slot 0 to 1.2 m at 1.3 m/s, standing 0.5 s, walking back out."""
    far, near = _ahead(0, CELL_ENTRY_M), _ahead(0, 1.2)
    walker = Person(Route(far, [(near, 1.3, 0.5), (far, 1.3, 0.0)]), id=0)
    return Scene([walker], cell(), name="cell_approach_leave", t0=t0, room=CELL_ROOM)


def _cell_pass_by_1m(t0: float | None) -> Scene:
    """A person walking past slot 0 at 1 m, from 4.5 m on one side of its boresight to 4.5 m on the other, at
    1.3 m/s (the reference rig's straight walk parallel to the robot)."""
    walker = Person(Route(_ahead(0, 1.0, -4.5), [(_ahead(0, 1.0, 4.5), 1.3, 0.0)]), id=0)
    return Scene([walker], cell(), name="cell_pass_by_1m", t0=t0, room=CELL_ROOM)


def _cell_figure_eight(t0: float | None) -> Scene:
    """A person walking in from 5 m at 1.3 m/s to the centre of the reference's double figure-eight in front of
    slot 0 (1.4-3.8 m away, 10 s laps), then walking laps of it."""
    centre = _ahead(0, 2.6)
    loops = FigureEight(centre, length_m=2.4, width_m=1.6, axis_rad=0.0, lap_s=10.0)
    walker = Person(Route(_ahead(0, 5.0), [(centre, 1.3, 0.0)], then=loops), id=0)
    return Scene([walker], cell(), name="cell_figure_eight", t0=t0, room=CELL_ROOM)


def _cell_standing(t0: float | None) -> Scene:
    """A person walking in from 5.5 m at 1.2 m/s and standing still 1.5 m in front of slot 0, facing the robot."""
    walker = Person(Route(_ahead(0, CELL_ENTRY_M), [(_ahead(0, 1.5), 1.2, 0.0)]), id=0)
    return Scene([walker], cell(), name="cell_standing", t0=t0, room=CELL_ROOM)


def _cell_two_people(t0: float | None) -> Scene:
    """Two people: one walks at slot 0 to 2 m, stands 0.5 s and walks back out; the other, from the far side of the
    robot, walks at slot 3 to 2.5 m a second later, stands 2.5 s and leaves after the first has gone."""
    first = Person(Route(_ahead(0, CELL_ENTRY_M), [(_ahead(0, 2.0), 1.2, 0.5), (_ahead(0, CELL_ENTRY_M), 1.2, 0.0)]),
                   id=0)
    far, near = _ahead(180, CELL_ENTRY_M, 0.5), _ahead(180, 2.5, 0.3)
    second = Person(Route(far, [(far, 0.0, 1.0), (near, 1.1, 2.5), (far, 1.1, 0.0)]), body=Body(height_m=1.65),
                    id=1, phase_s=1.3)
    return Scene([first, second], cell(), name="cell_two_people", t0=t0, room=CELL_ROOM)


def _cell_fast_approach(t0: float | None) -> Scene:
    """A person running at slot 0 at 2.5 m/s from 6 m to 0.6 m, standing 0.5 s, walking back out at 1.5 m/s."""
    far, near = _ahead(0, 6.0), _ahead(0, 0.6)
    runner = Person(Route(far, [(near, 2.5, 0.5), (far, 1.5, 0.0)]), id=0)
    return Scene([runner], cell(), name="cell_fast_approach", t0=t0, room=CELL_ROOM)


def _cell_sector_walk(t0: float | None) -> Scene:
    """A person walking at slot 1 (60 degrees clockwise of slot 0) from 7.5 m, out of the safety path's 6 m range
    gate for the first second, to 1.5 m at 1.3 m/s, and standing there."""
    walker = Person(Route(_ahead(-60, 7.5), [(_ahead(-60, 1.5), 1.3, 0.0)]), id=0)
    return Scene([walker], cell(), name="cell_sector_walk", t0=t0, room=CELL_ROOM)


def _cell_far_walker(t0: float | None) -> Scene:
    """A person walking back and forth across slot 3's view 7 m away, behind the robot: beyond the safety path's
    6 m range gate and every S_p, so nothing the path does is for them."""
    walker = Person(BackAndForth(_ahead(180, 7.0, -1.5), _ahead(180, 7.0, 1.5), speed_mps=1.2), id=0)
    return Scene([walker], cell(), name="cell_far_walker", t0=t0, room=CELL_ROOM)


def _cell_intrusions(t0: float | None) -> Scene:
    """A person stepping into slot 0's view 4.2 m out, walking to and fro toward 3.6 m for 0.8 s, and out of reach
    again (9 m away) for 1.2 s, every 2 s: the stop-latency benchmark's repeated intrusions. The person appears
    between two frames, so they must appear outside the S_p owed at that instant even with the arm at full speed
    (about 3.5 m from the tool with the reaction already under way): one stepping in at 3.6 m appeared inside it."""
    person = Person(Intrusions(_ahead(0, 9.0), _ahead(0, 4.2), _ahead(0, 3.6)), id=0)
    return Scene([person], cell(), name="cell_intrusions", t0=t0, room=CELL_ROOM)


#: The working cell: a bench 1.9 m ahead of slot 0 (its worker stands about 1.7 m from the arm's path) and a door
#: 4 m to the arm's right (slot 1.5's side, -y).
BENCH_M = 1.9
DOOR_XY = (0.5, -4.0)


def _cell_bench_worker(t0: float | None) -> Scene:
    """A worker walking in from 5.5 m at 1.3 m/s to the bench 1.9 m ahead of slot 0, working there 2 s (standing,
    swaying), and walking back out."""
    far, bench = _ahead(0, CELL_ENTRY_M), _ahead(0, BENCH_M)
    worker = Person(Route(far, [(bench, 1.3, 2.0), (far, 1.3, 0.0)]), id=0)
    return Scene([worker], cell(), name="cell_bench_worker", t0=t0, room=CELL_ROOM)


def _cell_pass_by_2m(t0: float | None) -> Scene:
    """A person walking past slot 0 at 2 m, from 3.5 m on one side of its boresight to 3.5 m on the other, at
    1.3 m/s: never closer to the arm than about 1.75 m."""
    walker = Person(Route(_ahead(0, 2.0, -3.5), [(_ahead(0, 2.0, 3.5), 1.3, 0.0)]), id=0)
    return Scene([walker], cell(), name="cell_pass_by_2m", t0=t0, room=CELL_ROOM)


def _cell_door_to_bench(t0: float | None) -> Scene:
    """A worker coming in through the door 4 m to the arm's right (appearing there at time 0: the idle scene has
    nobody in the cell) and walking at 1.3 m/s to the bench, then working there."""
    worker = Person(Route(DOOR_XY, [(_ahead(0, BENCH_M), 1.3, 5.0)]), id=0)
    return Scene([worker], cell(), name="cell_door_to_bench", t0=t0, room=CELL_ROOM)


def _cell_walk_away(t0: float | None) -> Scene:
    """A person walking at 1.3 m/s from 4.6 m toward slot 0 to 3.0 m, turning there (0.3 s) and walking straight
    away to 6.5 m: near enough to slow the arm, never so near that its slider's ramp could not keep S_p."""
    walker = Person(Route(_ahead(0, 4.6), [(_ahead(0, 3.0), 1.3, 0.3), (_ahead(0, 6.5), 1.3, 0.0)]), id=0)
    return Scene([walker], cell(), name="cell_walk_away", t0=t0, room=CELL_ROOM)


def _cell_empty(t0: float | None) -> Scene:
    """Nobody in the cell: only its surfaces and what a real sensor makes of them (mirrors need a body, so with
    realism on this is the near-field leakage, the wall's band and scattered clutter)."""
    return Scene([], cell(), name="cell_empty", t0=t0, room=CELL_ROOM)


#: A sheet-metal wall (a machine guard, a cabinet's side) 1.5 m to the arm's right, along the x axis: a mirror of
#: 0 dB that shows the person a second time behind it and puts its band of clutter residue within the guarded zone.
METAL_WALL = Surface((0.0, -1.5, 0.0), (0.0, 1.0, 0.0), 0.0, band_per_frame=1.0)


def _cell_reflective_wall(t0: float | None) -> Scene:
    """The cell with a metal wall 1.5 m to the arm's right; a person walks from 5.5 m at slot 0 to 1.5 m, along
    the wall's side, stands 1 s and walks back out."""
    far, near = _ahead(0, CELL_ENTRY_M, -0.6), _ahead(0, 1.5, -0.6)
    walker = Person(Route(far, [(near, 1.3, 1.0), (far, 1.3, 0.0)]), id=0)
    return Scene([walker], cell(), name="cell_reflective_wall", t0=t0,
                 room=Room((*CELL_ROOM.surfaces, METAL_WALL)))


def _cell_still_worker(t0: float | None) -> Scene:
    """A person walking in from 5.5 m at 1.2 m/s and standing quite still 2.5 m in front of slot 1 (60 degrees
    clockwise of slot 0), facing the robot, swaying less than most: little shows to clutterRemoval, and a real radar loses
    such a person for frames on end."""
    walker = Person(Route(_ahead(-60, CELL_ENTRY_M), [(_ahead(-60, 2.5), 1.2, 0.0)]), body=Body(sway_m=0.008),
                    id=0)
    return Scene([walker], cell(), name="cell_still_worker", t0=t0, room=CELL_ROOM)


#: A person standing perfectly still: no sway, no breathing, no heartbeat. Through clutterRemoval such a person gives
#: no point at all (a real radar's clutter removal does that to a still person; the real recordings have 15 % of
#: their points under 0.08 m/s, the emulated breathing person keeps some).
STILL_BODY = Body(sway_m=0.0, breath_amplitude_m=0.0, heartbeat_peak_mps=0.0)
#: Where the still person stands: 1 m ahead of slot 0, well inside every S_p of a moving arm.
STILL_AT_M = 1.0


def _still(t0: float | None, name: str, still_s: float, body: Body) -> Scene:
    """A person walking in from 5.5 m at 1.3 m/s to 1 m in front of slot 0, standing still `still_s`, walking out."""
    far, near = _ahead(0, CELL_ENTRY_M), _ahead(0, STILL_AT_M)
    walker = Person(Route(far, [(near, 1.3, still_s), (far, 1.3, 0.0)]), body=body, id=0)
    return Scene([walker], cell(), name=name, t0=t0)


def _cell_still_3s(t0: float | None) -> Scene:
    """A person walking in to 1 m in front of slot 0, standing perfectly still (no micro-motion) 3 s, walking out."""
    return _still(t0, "cell_still_3s", 3.0, STILL_BODY)


def _cell_still_3s_breathing(t0: float | None) -> Scene:
    """As `cell_still_3s`, the person swaying and breathing while they stand."""
    return _still(t0, "cell_still_3s_breathing", 3.0, Body())


def _cell_still_10s(t0: float | None) -> Scene:
    """A person walking in to 1 m in front of slot 0, standing perfectly still 10 s, walking out."""
    return _still(t0, "cell_still_10s", 10.0, STILL_BODY)


def _cell_still_10s_breathing(t0: float | None) -> Scene:
    """As `cell_still_10s`, the person swaying and breathing while they stand."""
    return _still(t0, "cell_still_10s_breathing", 10.0, Body())


def _cell_still_slow_step(t0: float | None) -> Scene:
    """A person standing perfectly still 3 s at 1 m in front of slot 0, then leaving as still as they stood: a slow
    step back (0.3 m/s, 0.6 m), then walking out at 1.3 m/s."""
    far, near, step = _ahead(0, CELL_ENTRY_M), _ahead(0, STILL_AT_M), _ahead(0, STILL_AT_M + 0.6)
    walker = Person(Route(far, [(near, 1.3, 3.0), (step, 0.3, 0.0), (far, 1.3, 0.0)]), body=STILL_BODY, id=0)
    return Scene([walker], cell(), name="cell_still_slow_step", t0=t0)


def _cell_still_and_walker(t0: float | None) -> Scene:
    """Two people: one walks in to 1.2 m in front of slot 0 and stands perfectly still to the end; the other walks in
    from the far side of the robot at slot 3 to 2.5 m, stands 0.5 s and walks away again."""
    still = Person(Route(_ahead(0, CELL_ENTRY_M), [(_ahead(0, 1.2), 1.3, 0.0)]), body=STILL_BODY, id=0)
    far, near = _ahead(180, CELL_ENTRY_M, 0.5), _ahead(180, 2.5, 0.3)
    walker = Person(Route(far, [(near, 1.3, 0.5), (far, 1.3, 0.0)]), body=Body(height_m=1.65), id=1, phase_s=1.3)
    return Scene([still, walker], cell(), name="cell_still_and_walker", t0=t0)


#: Named scenes: name -> builder(t0). Each builder's docstring says what the scene holds.
SCENES: dict[str, Callable[[float | None], Scene]] = {
    "default": _default,
    "pass_by_1m": _pass_by_1m,
    "figure_eight": _figure_eight,
    "approach_leave": _approach_leave,
    "standing": _standing,
    "two_people": _two_people,
    "fast_approach": _fast_approach,
    "empty": _empty,
    "cell_approach_leave": _cell_approach_leave,
    "cell_pass_by_1m": _cell_pass_by_1m,
    "cell_figure_eight": _cell_figure_eight,
    "cell_standing": _cell_standing,
    "cell_two_people": _cell_two_people,
    "cell_fast_approach": _cell_fast_approach,
    "cell_far_walker": _cell_far_walker,
    "cell_sector_walk": _cell_sector_walk,
    "cell_intrusions": _cell_intrusions,
    "cell_bench_worker": _cell_bench_worker,
    "cell_pass_by_2m": _cell_pass_by_2m,
    "cell_door_to_bench": _cell_door_to_bench,
    "cell_walk_away": _cell_walk_away,
    "cell_empty": _cell_empty,
    "cell_reflective_wall": _cell_reflective_wall,
    "cell_still_worker": _cell_still_worker,
    "cell_still_3s": _cell_still_3s,
    "cell_still_3s_breathing": _cell_still_3s_breathing,
    "cell_still_10s": _cell_still_10s,
    "cell_still_10s_breathing": _cell_still_10s_breathing,
    "cell_still_slow_step": _cell_still_slow_step,
    "cell_still_and_walker": _cell_still_and_walker,
}


def make_scene(name: str = "default", *, t0: float | None = None, realism: Realism | str | None = "real",
               seed: int = 0) -> Scene:
    """The named scene with its clock started at `t0` (monotonic; default now), as messy as `realism` says
    ("real", "ideal" or a `Realism`) with its fades drawn from `seed`. Unknown names raise `InputError`."""
    try:
        builder = SCENES[name]
    except KeyError:
        raise InputError(f"unknown scene {name!r}; known: {', '.join(SCENES)}") from None
    scene = builder(t0)
    scene.realism = realism
    scene.seed = seed
    return scene

