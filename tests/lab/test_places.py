"""A rig as a labgrid place, for real: acquired from another process, booted through its resources, a scenario
played through it and judged from ground truth, a second client refused while it is held, bad places refused.

One lab (coordinator, bench host, exporter) serves the module's tests, on the world's worker
(`tests/lab/conftest.py`). The module is `slow`.
"""

from __future__ import annotations

import getpass
import json
import socket

import pytest

from hil.bringup import BANNER_MISSED
from hil.lab.emulated_bench import PlaceWorld
from hil.lab.place import PlaceSession, held_place
from hil.lab.spec import parse_place
from hil.scenarios.catalog import SCENARIOS
from hil.scenarios.run import play

# The lab's bench host is an emulated bench: a UR emulator and six modules, real-time as the scenario world's are.
# Two such worlds at once take both cores from everything else (a fresh run with the lab's own group beside the
# world's: the bench's start 89 s, `two_people` 65 s against 20 s), so the whole module takes its turn on the
# world's worker, one world after the other.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("world")]

#: The shortest scenario of the catalog: a worker comes in through the door and the stop at the bench holds.
SCENARIO = "door_to_bench"


def holder(lab) -> str | None:
    session = PlaceSession(parse_place(lab.url))
    try:
        return session.place().acquired
    finally:
        session.close(release=False)


def test_hil_rig_boot_takes_the_ring_from_the_place_and_gives_it_back(lab):
    done = lab.hil("rig", "boot", "--rig", lab.url, "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert [s["state"] for s in report["slots"]] == ["ok"] * 6, report["slots"]
    for s in report["slots"]:
        assert s["cli"].startswith("rfc2217://127.0.0.1:") and s["data"].startswith("rfc2217://127.0.0.1:")
        assert s["platform"] and s["ready_t"] is not None
        assert s["banner"] == "xWR64xx MMW Demo 03.05.00.04" or s["reason"] == BANNER_MISSED, s
    assert holder(lab) is None, "hil rig boot left the place acquired"


@pytest.mark.long   # 30-45 s: make test boots the ring through the place (above); this plays a scene through it too
def test_a_scenario_plays_through_the_place_while_a_second_client_is_refused(lab, tmp_path):
    with held_place(lab.url) as rig:
        me = f"{socket.gethostname()}/{getpass.getuser()}"
        assert holder(lab) == me
        assert rig.remote is not None and rig.ports(3).cli.startswith("rfc2217://")
        refused = lab.hil("rig", "boot", "--rig", lab.url, LG_USERNAME="ci-job-2")
        assert refused.returncode == 1
        assert f"place {lab.place} is held by {me}" in refused.stderr, refused.stderr
        assert "Traceback" not in refused.stderr and len(refused.stderr.strip().splitlines()) == 1

        world = PlaceWorld(rig, tmp_path, progress=print)
        try:
            world.start()
            assert world.boot is not None and world.boot.ok
            outcome = play(world, SCENARIOS[SCENARIO])
        finally:
            world.close()
        v = outcome.verdict
        assert min(outcome.recording.frames.values()) > 20, outcome.recording.frames   # every slot, over RFC 2217
        assert v.states > 100 and v.mode_at_start == "NORMAL"
        assert not v.violations, "; ".join(v.problems())
        seen = [v.mode_at_start] + [m["mode"] for m in v.modes]
        assert "STOP" in seen and seen[-1] == "STOP", seen
        assert v.fail_safe, "; ".join(v.problems())
    assert holder(lab) is None


def test_a_hold_this_run_did_not_take_survives_its_refusal(lab):
    """A person's own `labgrid-client acquire` (same host and user) is refused by `hil rig boot` and left held."""
    lab.client("-p", lab.place, "acquire")
    try:
        refused = lab.hil("rig", "boot", "--rig", lab.url)
        assert refused.returncode == 1 and "already held by this host and user" in refused.stderr, refused.stderr
        assert holder(lab) == f"{socket.gethostname()}/{getpass.getuser()}", "the refused run released a hold it " \
                                                                              "did not take"
    finally:
        lab.client("-p", lab.place, "release", check=False)
    assert holder(lab) is None


def test_a_place_without_its_resources_is_refused_naming_the_resource(lab):
    lab.client("-p", "partial", "create")
    lab.client("-p", "partial", "add-match", f"*/{lab.place}/NetworkSerialPort/slot0-cli")
    lab.client("-p", "partial", "set-tags", "rig=lab-emulated")
    done = lab.hil("rig", "boot", "--rig", "place:partial")
    assert done.returncode == 2
    assert "place partial" in done.stderr and "no resource 'slot0-data'" in done.stderr, done.stderr
    assert "Traceback" not in done.stderr
    assert lab.client("-p", "partial", "show").stdout.count("acquired: None") == 1


def test_no_coordinator_and_no_place_are_one_line_each(lab):
    with socket.socket() as s:
        # bound, never listening, and held for the test: a connection there is refused, and no other test's
        # server can take the port meanwhile (a port merely freed was: the kernel handed it on within seconds)
        s.bind(("127.0.0.1", 0))
        closed = s.getsockname()[1]
        for rig, words in ((f"labgrid://127.0.0.1:{closed}/{lab.place}",
                            f"no labgrid coordinator answers at 127.0.0.1:{closed}"),
                           ("place:nowhere", "has no place 'nowhere'")):
            done = lab.hil("rig", "boot", "--rig", rig)
            assert done.returncode == 2 and words in done.stderr, done.stderr
        assert len(done.stderr.strip().splitlines()) == 1
