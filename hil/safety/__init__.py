"""The safety path: radar frames and robot state in, speed and stop commands out.

`stitch` places each frame's points in the robot's base frame, `person` separates people from clutter and from the
arm's own reflections, `separation` measures their distance to capsules around the arm, `distance` computes the
ISO/TS 15066 protective separation distance, `supervisor` decides the mode and the commands (a pure function of
events: `assessment` judges the frames and the robot state, `transitions` holds one transition per mode and the
timers, `commands` the modes, commands and decisions), `decisions` logs every decision with its inputs, and `path`
wires radars, robot link and supervisor together.
"""
