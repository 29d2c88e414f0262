"""A played scenario's MCAP (`hil.scenarios.mcap`) from logs written here in the run's own formats (the UR
emulator's arm states, the decision log as `DecisionLog` writes it), read back with the mcap library: every topic
with its type and count, the clouds exactly as logged, the TF tree against forward kinematics and the board, the
scene's truth, S_p, the mode and the decisions, all on the scene's clock."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hil.board import load_board
from hil.recordings.messages import cloud_points
from hil.robot.kinematics import UR10E, forward
from hil.safety.config import load_safety_config
from hil.safety.decisions import dumps
from hil.safety.separation import ArmCapsules
from hil.scenarios.catalog import SCENARIOS
from hil.scenarios.mcap import JOINT_NAMES, LINK_FRAMES, MARKER_PERIOD_S, write_run
from hil.scenarios.motion import home
from hil.scenarios.world import Recording
from hil.scenes.bodies import PART_NAMES
from hil.scenes.catalog import make_scene
from tests.recordings.readback import chain, profile, read_back

BOARD = load_board()
CONFIG = load_safety_config()
T0 = 500.0
DURATION_S = 1.0
PERIOD_S = 0.008


def write_lines(path, lines: list[str]) -> None:
    path.write_text("".join(line + "\n" for line in lines))


def arm_log(path) -> np.ndarray:
    """States every 8 ms of the base turning at 0.4 rad/s, and a command line between them; their q."""
    q0 = np.array(home(UR10E))
    lines, qs = [], []
    for k in range(-5, int(DURATION_S / PERIOD_S) + 5):            # a few states outside the window either side
        q = q0 + np.array([0.4 * k * PERIOD_S, 0, 0.05 * k * PERIOD_S, 0, 0, 0])
        lines.append(json.dumps({"t": T0 + k * PERIOD_S, "event": "state", "timestamp": k * PERIOD_S,
                                 "q": q.tolist(), "qd": [0.4, 0, 0.05, 0, 0, 0], "safety_mode": 1,
                                 "speed_fraction": 1.0}))
        if 0 <= k * PERIOD_S <= DURATION_S:
            qs.append(q)
    lines.insert(20, json.dumps({"t": T0 + 0.1, "event": "command", "source": "rtde", "name": "speedJ", "args": {}}))
    write_lines(path, lines)
    return np.array(qs)


class _Decision:
    def __init__(self, t, event, mode, reason, inputs, commands=()):
        self.record = {"kind": "decision", "t": T0 + t, "event": event, "mode": mode, "speed_fraction": 1.0,
                       "commands": list(commands), "reason": reason, "inputs": inputs}


def person(separation_m: float, s_p_m: float, link: str = "forearm") -> dict:
    return {"separation_m": separation_m, "closest_point": [2.0, 0.1, 1.0], "link": link,
            "s_p": {"s_p_m": s_p_m}, "approach_mps": 1.3, "points": 12}


def decision_log(path) -> list[dict]:
    """Frames of slots 0 and 3 (one without points), ticks, the mode going NORMAL -> REDUCED -> STOP; the frame
    records as written."""
    rng = np.random.default_rng(7)
    records = [_Decision(-0.2, "frame", "NORMAL", "before the window", {"slot": 0, "points": None})]
    mode = "NORMAL"
    for k in range(12):
        t = 0.05 + 0.08 * k
        slot = 0 if k % 2 == 0 else 3
        points = None if k == 5 else rng.normal(0, 2, size=(3 + k, 4)).astype(np.float32)
        side = None if points is None else rng.integers(0, 300, size=(len(points), 2)).astype(np.int16)
        mode = "STOP" if k >= 9 else "REDUCED" if k >= 6 else "NORMAL"
        persons = [person(2.5 - 0.1 * k, 1.8), person(4.0, 1.0)] if k >= 4 else []
        records.append(_Decision(t, "frame", mode, f"reason {k}", {
            "slot": slot, "frame_number": 100 + k, "arrival_time": T0 + t - 0.003, "points": points,
            "side_info": side, "wire_s": 0.01, "persons": persons},
            [{"kind": "speed_slider", "value": 0.5}] if k == 6 else []))
        records.append(_Decision(t + 0.02, "tick", mode, "tick", {"due": T0 + t + 0.02}))
    header = {"kind": "header", "version": 1}
    write_lines(path, [json.dumps(header)] + [dumps(d.record) for d in records])
    return [d.record for d in records if d.record["t"] >= T0]


def chirp_start(k: int) -> float:
    """When frame 100 + k's chirps began (scene s): 40 ms before its arrival, as the frame log has it."""
    return 0.05 + 0.08 * k - 0.003 - 0.04


def frame_log(path) -> None:
    """The radar emulator's frame log of those frames but frame 107's, which is there only from before a module
    restart, 2 s earlier: not the same frame, so that one is stamped by the fallback."""
    lines = [json.dumps({"slot": 0 if k % 2 == 0 else 3, "frame_number": 100 + k, "subframe": 0,
                         "frame_start_s": T0 + chirp_start(k), "scheduled_s": T0 + chirp_start(k) + 0.03,
                         "last_byte_s": T0 + chirp_start(k) + 0.038, "bytes": 200, "points": 3}) for k in range(12)
             if k != 7]
    lines.append(json.dumps({"slot": 3, "frame_number": 107, "subframe": 0, "frame_start_s": T0 - 1.5,
                             "scheduled_s": T0 - 1.47, "last_byte_s": T0 - 1.46, "bytes": 200, "points": 3}))
    write_lines(path, lines)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A recording of the approach_leave scene with the logs written here, and its MCAP read back."""
    folder = tmp_path_factory.mktemp("run")
    qs = arm_log(folder / "ur.jsonl")
    records = decision_log(folder / "decisions.jsonl")
    frame_log(folder / "frames.jsonl")
    scenario = SCENARIOS["approach_leave"]
    rec = Recording(scenario, make_scene(scenario.scene, t0=T0), T0, T0 + DURATION_S, folder / "decisions.jsonl",
                    folder / "ur.jsonl", folder / "frames.jsonl")
    written = write_run(rec, BOARD, UR10E, CONFIG, folder / "run.mcap")
    return written, read_back(folder / "run.mcap"), qs, records, rec


def test_every_topic_has_its_type_and_count(run):
    written, back, qs, records, _ = run
    frames = [r for r in records if r["event"] == "frame"]
    bins = int(DURATION_S / MARKER_PERIOD_S) + 1                     # the capsules: the first state of each 40 ms
    expected = {
        "/radar_0/points": ("sensor_msgs/msg/PointCloud2", sum(r["inputs"]["slot"] == 0 for r in frames)),
        "/radar_3/points": ("sensor_msgs/msg/PointCloud2", sum(r["inputs"]["slot"] == 3 for r in frames)),
        "/tf": ("tf2_msgs/msg/TFMessage", len(qs)),
        "/joint_states": ("sensor_msgs/msg/JointState", len(qs)),
        "/arm/capsules": ("visualization_msgs/msg/MarkerArray", bins),
        "/person/truth": ("visualization_msgs/msg/MarkerArray", bins),
        "/safety/s_p": ("visualization_msgs/msg/MarkerArray", 8),
        "/safety/mode": ("std_msgs/msg/String", 3),
        "/safety/decisions": ("diagnostic_msgs/msg/DiagnosticStatus", len(records)),
    }
    assert {topic: (reads[0].type, len(reads)) for topic, reads in back.items()} == expected
    assert written.counts == {t: len(r) for t, r in back.items()} and written.topics == {
        t: r[0].type for t, r in back.items()}
    assert {r.encoding for reads in back.values() for r in reads} == {"ros2msg/cdr"}
    assert profile(written.path) == "ros2"


def test_each_cloud_holds_the_logged_points_stamped_when_its_chirps_began(run):
    _, back, _, records, _ = run
    for slot in (0, 3):
        frames = [r for r in records if r["event"] == "frame" and r["inputs"]["slot"] == slot]
        clouds = back[f"/radar_{slot}/points"]
        for r, c in zip(frames, clouds, strict=True):
            pts, side = r["inputs"]["points"], r["inputs"]["side_info"]
            expected = np.zeros((0, 5), np.float32) if pts is None else np.column_stack(
                [pts, side[:, 0] / 10.0]).astype(np.float32)
            assert np.array_equal(cloud_points(c.message), expected)
            assert c.message.header.frame_id == f"radar_{slot}"
            arrival = r["inputs"]["arrival_time"] - T0
            k = r["inputs"]["frame_number"] - 100
            stamp = c.message.header.stamp.sec + c.message.header.stamp.nanosec / 1e9
            assert c.log_time_s == pytest.approx(arrival, abs=1e-9)              # the host had it then
            assert stamp == pytest.approx(arrival - 0.01 if k == 7 else chirp_start(k), abs=1e-9)


def test_the_tf_tree_is_the_arm_the_ring_and_each_radar_on_it(run):
    _, back, qs, _, _ = run
    to_flange = BOARD.ring.ring_to_flange()
    tfs = back["/tf"]
    parents = {t.child_frame_id: t.header.frame_id for t in tfs[0].message.transforms}
    assert parents == {"shoulder": "base", "upper_arm": "shoulder", "forearm": "upper_arm", "wrist_1": "forearm",
                       "wrist_2": "wrist_1", "flange": "wrist_2", "ring": "flange",
                       **{f"radar_{s.index}": "ring" for s in BOARD.slots}}
    for k in (0, len(qs) // 2, len(qs) - 1):
        transforms = tfs[k].message.transforms
        flange = forward(UR10E, qs[k])
        assert np.allclose(chain(transforms, "flange", "base"), flange, atol=1e-9)
        for s in BOARD.slots:
            assert np.allclose(chain(transforms, f"radar_{s.index}", "base"), flange @ to_flange @ s.extrinsic(),
                               atol=1e-9)
        assert [t.header.stamp.sec + t.header.stamp.nanosec / 1e9 for t in transforms] == pytest.approx(
            [tfs[k].log_time_s] * len(transforms), abs=1e-9)
    assert [r.log_time_s for r in tfs] == pytest.approx([k * PERIOD_S for k in range(len(qs))])
    js = back["/joint_states"][3].message
    assert list(js.name) == list(JOINT_NAMES) and np.allclose(js.position, qs[3]) and js.velocity[0] == 0.4
    assert LINK_FRAMES[-1] == "flange"


def test_the_capsule_markers_are_the_paths_arm_and_the_scenes_people(run):
    _, back, qs, _, rec = run
    capsules = ArmCapsules(UR10E, CONFIG.arm, CONFIG.tool)
    first = back["/arm/capsules"][0].message.markers
    start, end, _ = capsules.along(qs[:1])
    spheres = [(m.pose.position.x, m.pose.position.y, m.pose.position.z, m.scale.x) for m in first if m.type == 2]
    expected = [(*p, 2 * r) for a, b, r in zip(start[0], end[0], capsules.radius, strict=True) for p in (a, b)]
    assert np.allclose(spheres, expected) and {m.header.frame_id for m in first} == {"base"}
    truth = back["/person/truth"]
    t = truth[10].log_time_s
    a, b, r, _ = rec.scene.people[0].skeletons([t])
    bodies = [m for m in truth[10].message.markers if m.type == 2]
    assert len(bodies) == 2 * len(PART_NAMES)
    assert np.allclose([(m.pose.position.x, m.pose.position.y, m.pose.position.z) for m in bodies[::2]], a[0])
    assert np.allclose([m.scale.x for m in bodies[::2]], 2 * r[0])


def test_s_p_grows_the_nearest_link_by_the_most_constraining_persons_s_p(run):
    _, back, _, records, _ = run
    capsules = ArmCapsules(UR10E, CONFIG.arm, CONFIG.tool)
    forearm = capsules.names.index("forearm")
    shown = back["/safety/s_p"]
    for read in shown:
        markers = read.message.markers
        assert markers[0].action == 3 and markers[0].ns == "s_p"               # the previous zone goes first
        spheres = [m for m in markers if m.type == 2 and m.action == 0]
        assert spheres and all(m.scale.x == pytest.approx(2 * (capsules.radius[forearm] + 1.8)) for m in spheres)
        (text,) = [m for m in markers if m.type == 9]
        assert "S_p 1.80 m (forearm)" in text.text
    late = [r for r in records if r["event"] == "frame" and r["inputs"]["persons"]]
    assert shown[0].log_time_s == pytest.approx(late[0]["t"] - T0)
    violated = [[m for m in r.message.markers if m.type == 2 and m.action == 0][0].color.g < 0.5 for r in shown]
    assert violated == [2.5 - 0.1 * r["inputs"]["frame_number"] + 10 < 1.8 for r in late]   # red once inside S_p


def test_the_mode_and_every_decision_on_the_scene_clock(run):
    _, back, _, records, _ = run
    assert [r.message.data for r in back["/safety/mode"]] == ["NORMAL", "REDUCED", "STOP"]
    decisions = back["/safety/decisions"]
    assert [d.log_time_s for d in decisions] == pytest.approx([r["t"] - T0 for r in records])
    assert [d.message.level for d in decisions] == [{"NORMAL": 0, "REDUCED": 1, "STOP": 2}[r["mode"]]
                                                    for r in records]
    assert [d.message.message for d in decisions] == [r["reason"] for r in records]
    values = {v.key: v.value for v in decisions[12].message.values}
    assert values["event"] == "frame" and values["commands"] == "speed_slider=0.5"
    assert values["separation_m"] == str(records[12]["inputs"]["persons"][0]["separation_m"])
