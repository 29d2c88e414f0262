"""A played scenario as an MCAP of ROS 2 messages, for `ros2 bag play`, RViz and Foxglove.

Written after the run from what the run logged (the logs are the record, and the real-time path never waits on
this): the UR emulator's arm states, the decision log (each frame's points exactly as the decoder produced them,
each decision's mode, reason, commands and judged persons), the radar emulator's frame log (when each frame's chirps
began) and the scene's ground truth, which is a function of scene time. Every stamp (header and log time) is scene
time: seconds since the scenario's `t0`. A cloud's header stamp is the instant its chirps began, the instant of the
scene it shows, so the arm's transforms and the person's truth at that stamp are what the radar saw (a frame missing
from the frame log is stamped at its arrival less its time on the wire); its log time is its arrival at the host.

Topics (types in ROS 2's names):
- `/radar_<k>/points`, sensor_msgs/msg/PointCloud2: each frame the path took from slot k (x, y, z, doppler, snr)
  in frame `radar_<k>`;
- `/tf`, tf2_msgs/msg/TFMessage, at each arm state: `base` -> `shoulder` -> `upper_arm` -> `forearm` -> `wrist_1` ->
  `wrist_2` -> `flange` (UR's DH frames), `flange` -> `ring`, `ring` -> `radar_<k>` (the board description);
- `/joint_states`, sensor_msgs/msg/JointState, at each arm state: q and qd under the UR driver's joint names;
- `/arm/capsules`, visualization_msgs/msg/MarkerArray: the path's capsule model of the arm in `base`, every
  `MARKER_PERIOD_S`;
- `/person/truth`, visualization_msgs/msg/MarkerArray: each person's body capsules (the judge's truth) in `base`,
  every `MARKER_PERIOD_S`;
- `/safety/s_p`, visualization_msgs/msg/MarkerArray: for the most constraining person of a frame decision, its
  nearest arm capsule grown by S_p, the line to the person, the figures;
- `/safety/mode`, std_msgs/msg/String: the supervisor's mode, at the first decision and each change;
- `/safety/decisions`, diagnostic_msgs/msg/DiagnosticStatus: every decision, level OK/WARN/ERROR for
  NORMAL/REDUCED/STOP, the reason, and the event, slider, commands, separation and S_p as values.

The transforms ride on `/tf` with every state, the fixed ones too: a recording played by `ros2 bag play` offers
its topics with the default (volatile) QoS, which tf2's transient-local `/tf_static` subscription does not accept.
The scene's world frame is the robot's base frame (the scenes and the judge place people in it), so `base` is the
one fixed frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil.board import Board
from hil.radar.cloud import cloud
from hil.radar.frames import Frame
from hil.recordings import messages as msg
from hil.recordings.writer import RosRecording
from hil.robot.kinematics import ArmModel
from hil.safety.config import SafetyConfig
from hil.safety.decisions import logged_array
from hil.safety.separation import ArmCapsules
from hil.scenarios import logs
from hil.scenarios.world import Recording

BASE = "base"
RING = "ring"
#: DH frames 1..6 (after each joint); the sixth is the tool flange, UR's `tool0`.
LINK_FRAMES = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "flange")
#: Joint names as Universal Robots' ROS 2 driver publishes them.
JOINT_NAMES = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
               "wrist_3_joint")
#: How often the capsule markers (arm, persons, S_p) are written: 25 Hz, against the arm log's 125 Hz.
MARKER_PERIOD_S = 0.04
#: How far a frame's last byte in the radar emulator's log may be from its arrival at the host to be the same frame
#: (frame numbers restart when a module does).
MATCH_S = 1.0
LEVELS = {"NORMAL": msg.OK, "REDUCED": msg.WARN, "STOP": msg.ERROR}
ARM_COLOR = (0.55, 0.62, 0.72, 0.6)
PERSON_COLOR = (0.2, 0.75, 0.3, 0.75)
SP_OK_COLOR = (1.0, 0.6, 0.0, 0.2)
SP_VIOLATED_COLOR = (1.0, 0.15, 0.1, 0.35)
TEXT_COLOR = (1.0, 1.0, 1.0, 1.0)


def radar_topic(slot: int) -> str:
    return f"/radar_{slot}/points"


@dataclass
class RunExport:
    """What `write_run` wrote."""

    path: str
    scenario: str
    seconds: float
    topics: dict[str, str] = field(default_factory=dict)     # topic -> type
    counts: dict[str, int] = field(default_factory=dict)     # topic -> messages

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    def line(self) -> str:
        return (f"ROS 2 recording {self.path}: {self.messages} messages on {len(self.topics)} topics, "
                f"{self.seconds:.1f} s of scene")


def write_run(rec: Recording, board: Board, arm: ArmModel, config: SafetyConfig, out: str | Path) -> RunExport:
    """Write the MCAP of the played scenario `rec` (its window of the logs) to `out`."""
    states = logs.arm_states(rec.ur_log, rec.t0, rec.t_end)
    records = logs.decisions(rec.decision_log, rec.t0, rec.t_end)
    capsules = ArmCapsules(arm, config.arm, config.tool)
    meta = {"scenario": rec.scenario.name, "scene": rec.scene.name, "arm": arm.name, "board": str(board.path),
            "t0_monotonic_s": repr(rec.t0), "clock": "scene time: seconds since t0"}
    with RosRecording(out, metadata=meta) as bag:
        arm_states = _write_arm(bag, states, rec.t0, board, capsules)
        _write_people(bag, rec, arm_states.tau)
        chirps = chirps_from(logs.frame_records(rec.frame_log, rec.t0 - 2.0, rec.t_end + 2.0))
        _write_decisions(bag, records, rec.t0, arm_states, chirps)
    return RunExport(str(out), rec.scenario.name, rec.t_end - rec.t0, dict(bag.topics), dict(bag.counts))


def _marker_times(t: np.ndarray) -> np.ndarray:
    """Indices into the state times `t` (s, sorted) of the first state in each `MARKER_PERIOD_S` bin."""
    if not len(t):
        return np.empty(0, dtype=int)
    bins = np.floor((t - t[0]) / MARKER_PERIOD_S + 1e-6).astype(int)     # a state on a bin's edge opens it
    return np.flatnonzero(np.r_[True, np.diff(bins) > 0])


@dataclass(frozen=True)
class _Arm:
    """The arm's capsules at each logged state, for markers made at other times."""

    tau: np.ndarray          # (N,) scene s
    start: np.ndarray        # (N, M, 3)
    end: np.ndarray          # (N, M, 3)
    radius: np.ndarray       # (M,)
    names: tuple[str, ...]

    def state_at(self, t: float) -> int | None:
        """The first state at or after scene time `t` (the last one after the end), None without states."""
        if not len(self.tau):
            return None
        return min(int(np.searchsorted(self.tau, t)), len(self.tau) - 1)


def _write_arm(bag: RosRecording, states: logs.ArmStates, t0: float, board: Board, capsules: ArmCapsules) -> _Arm:
    """Joint states, transforms and capsules of every logged state."""
    tau = states.t - t0
    if not len(states):
        return _Arm(tau, np.empty((0, len(capsules.names), 3)), np.empty((0, len(capsules.names), 3)),
                    capsules.radius, capsules.names)
    start, end, frames = capsules.along(states.q)
    to_flange = board.ring.ring_to_flange()
    mounts = [(f"radar_{s.index}", s.extrinsic()) for s in board.slots]
    qd = states.qd if states.qd is not None else np.zeros_like(states.q)
    for i, t in enumerate(tau.tolist()):
        bag.write("/joint_states", msg.JOINT_STATE, msg.joint_state(JOINT_NAMES, states.q[i], qd[i], t), t)
        chain = [msg.transform(BASE, LINK_FRAMES[0], frames[i, 1], t)]
        for k in range(1, len(LINK_FRAMES)):
            step = np.linalg.solve(frames[i, k], frames[i, k + 1])
            chain.append(msg.transform(LINK_FRAMES[k - 1], LINK_FRAMES[k], step, t))
        chain.append(msg.transform(LINK_FRAMES[-1], RING, to_flange, t))
        chain += [msg.transform(RING, name, mount, t) for name, mount in mounts]
        bag.write("/tf", msg.TF, msg.tf_message(chain), t)
    for i in _marker_times(tau):
        t = float(tau[i])
        bag.write("/arm/capsules", msg.MARKERS, msg.marker_array(
            msg.capsule_markers(start[i], end[i], capsules.radius, t, BASE, "arm", ARM_COLOR)), t)
    return _Arm(tau, start, end, capsules.radius, capsules.names)


def _write_people(bag: RosRecording, rec: Recording, tau: np.ndarray) -> None:
    """Each person's body capsules at the marker times, from the scene's ground truth."""
    times = tau[_marker_times(tau)]
    if not len(times) or not rec.scene.people:
        return
    bodies = [p.skeletons(times) for p in rec.scene.people]
    for j, t in enumerate(times):
        markers = []
        for person, (a, b, r, st) in zip(rec.scene.people, bodies, strict=True):
            ns = f"person_{person.id}"
            markers += msg.capsule_markers(a[j], b[j], r[j], float(t), BASE, ns, PERSON_COLOR)
            top = np.array([st[j].xy[0], st[j].xy[1], person.body.height_m + 0.25])
            markers.append(msg.text_marker(float(t), BASE, ns + "_label", 0, top,
                                           f"person {person.id}: {np.linalg.norm(st[j].velocity):.1f} m/s",
                                           TEXT_COLOR))
        bag.write("/person/truth", msg.MARKERS, msg.marker_array(markers), float(t))


def chirps_from(frame_records: list[dict[str, Any]]) -> Callable[[int, int, float], float | None]:
    """When a frame's chirps began (the instant of the scene it shows), by slot, frame number and host arrival,
    from the radar emulator's frame log: the record of that slot and number whose last byte is nearest the
    arrival, within `MATCH_S`; None when there is none."""
    by_frame: dict[tuple[int, int], list[tuple[float, float]]] = {}
    for f in frame_records:
        by_frame.setdefault((int(f["slot"]), int(f["frame_number"])), []).append(
            (float(f["last_byte_s"]), float(f["frame_start_s"])))

    def find(slot: int, number: int, arrival: float) -> float | None:
        sent = by_frame.get((slot, number), [])
        best = min(sent, key=lambda e: abs(e[0] - arrival), default=None)
        return best[1] if best is not None and abs(best[0] - arrival) <= MATCH_S else None

    return find


def _write_decisions(bag: RosRecording, records: list[dict[str, Any]], t0: float, arm: _Arm,
                     chirps: Callable[[int, int, float], float | None]) -> None:
    """The clouds each frame decision took, every decision's status, the mode's changes and S_p."""
    mode = None
    next_sp, shown = 0.0, False
    names = list(arm.names)
    for r in records:
        t = float(r["t"] - t0)
        inputs = r.get("inputs", {})
        if r["event"] == "frame":
            frame = Frame(int(inputs["frame_number"]), points=logged_array(inputs["points"], np.float32, 4),
                          side_info=logged_array(inputs["side_info"], np.int16, 2))
            slot, arrival = int(inputs["slot"]), float(inputs["arrival_time"])
            sampled = chirps(slot, frame.frame_number, arrival)
            if sampled is None:
                sampled = arrival - float(inputs.get("wire_s") or 0.0)
            bag.write(radar_topic(slot), msg.POINT_CLOUD,
                      msg.point_cloud(cloud(frame), max(0.0, sampled - t0), f"radar_{slot}"), max(0.0, arrival - t0))
        if r["mode"] != mode:
            mode = r["mode"]
            bag.write("/safety/mode", msg.STRING, msg.string(mode), t)
        persons = inputs.get("persons") or []
        worst = min(persons, key=lambda p: p["separation_m"] - p["s_p"]["s_p_m"]) if persons else None
        values: dict[str, object] = {
            "event": r["event"], "mode": r["mode"], "speed_fraction": r["speed_fraction"],
            "commands": " ".join(f"{c['kind']}={c.get('value')}" for c in r["commands"]) or "none"}
        if worst is not None:
            values.update(separation_m=worst["separation_m"], s_p_m=worst["s_p"]["s_p_m"], link=worst.get("link"))
        bag.write("/safety/decisions", msg.DIAGNOSTIC,
                  msg.diagnostic(LEVELS.get(r["mode"], msg.ERROR), "safety supervisor", r["reason"], values), t)
        if r["event"] != "frame" or t < next_sp:
            continue
        if worst is None:
            if shown:
                bag.write("/safety/s_p", msg.MARKERS, msg.marker_array([msg.delete_all(t, BASE, "s_p")]), t)
                shown = False
            continue
        i = arm.state_at(t)
        if i is None or worst.get("link") not in names:
            continue
        next_sp, shown = t + MARKER_PERIOD_S, True
        bag.write("/safety/s_p", msg.MARKERS, msg.marker_array(
            _s_p_markers(worst, names.index(worst["link"]), arm, i, t)), t)


def _s_p_markers(person: dict[str, Any], link: int, arm: _Arm, state: int, t: float) -> list[msg.Message]:
    """The capsule of `link` grown by the person's S_p, a line from the person's closest point to it, the figures."""
    s_p = float(person["s_p"]["s_p_m"])
    separation = float(person["separation_m"])
    color = SP_VIOLATED_COLOR if separation < s_p else SP_OK_COLOR
    a, b = arm.start[state, link], arm.end[state, link]
    markers = [msg.delete_all(t, BASE, "s_p")]
    markers += msg.capsule_markers(a[None], b[None], np.array([arm.radius[link] + s_p]), t, BASE, "s_p", color)
    p = np.asarray(person["closest_point"], float)
    ab = b - a
    u = float(np.clip((p - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0))
    markers.append(msg.line_marker(t, BASE, "s_p", 100, p, a + u * ab, TEXT_COLOR))
    markers.append(msg.text_marker(t, BASE, "s_p", 101, p + np.array([0.0, 0.0, 0.3]),
                                   f"separation {separation:.2f} m, S_p {s_p:.2f} m ({person.get('link')})",
                                   TEXT_COLOR))
    return markers
