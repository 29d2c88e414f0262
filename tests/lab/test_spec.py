"""`hil.lab.spec`: what `--rig` takes for a place, and one clear error for anything else."""

from __future__ import annotations

import pytest

from hil.errors import InputError
from hil.lab.spec import is_place, parse_place


def test_a_coordinator_url_names_host_port_place_and_wait():
    s = parse_place("labgrid://10.0.0.5:20409/bench-01?wait=90")
    assert (s.coordinator, s.place, s.wait_s) == ("10.0.0.5:20409", "bench-01", 90.0)
    assert parse_place("labgrid://lab/bench-02").coordinator == "lab:20408"


def test_place_names_take_labgrids_environment(monkeypatch):
    monkeypatch.setenv("LG_COORDINATOR", "lab:1234")
    monkeypatch.setenv("LG_PLACE", "bench-03")
    monkeypatch.setenv("LG_TOKEN", "ABC123")
    assert parse_place("place:bench-01").coordinator == "lab:1234"
    assert parse_place("place:").place == "bench-03"
    assert parse_place("place:+").place == "+ABC123"
    monkeypatch.delenv("LG_COORDINATOR")
    assert parse_place("place:x").coordinator == "127.0.0.1:20408"


def test_rig_files_are_not_places():
    assert not is_place("rigs/bench.toml") and not is_place(None) and is_place("place:x")


@pytest.mark.parametrize("text, words", [
    ("labgrid://host:port/x", "port must be a number"),
    ("labgrid://host:20408/", "no place name"),
    ("labgrid:///x", "no coordinator host"),
    ("place:a b", "is not a place name"),
    ("place:x?wait=soon", "wait must be a number"),
    ("place:x?timeout=3", "unknown option 'timeout'"),
])
def test_a_malformed_place_names_itself_and_the_forms(text, words, monkeypatch):
    monkeypatch.delenv("LG_PLACE", raising=False)
    with pytest.raises(InputError) as err:
        parse_place(text)
    assert words in str(err.value) and text in str(err.value) and "labgrid://HOST[:PORT]/PLACE" in str(err.value)


def test_place_without_a_name_needs_lg_place(monkeypatch):
    monkeypatch.delenv("LG_PLACE", raising=False)
    monkeypatch.delenv("LG_TOKEN", raising=False)
    with pytest.raises(InputError, match="needs LG_PLACE"):
        parse_place("place:")
    with pytest.raises(InputError, match="needs LG_TOKEN"):
        parse_place("place:+")


def test_the_coordinators_deadline_takes_its_variable_and_refuses_a_bad_one(monkeypatch):
    from hil.lab.place import COORDINATOR_TIMEOUT_S, TIMEOUT_VARIABLE, coordinator_timeout_s
    monkeypatch.delenv(TIMEOUT_VARIABLE, raising=False)
    assert coordinator_timeout_s() == COORDINATOR_TIMEOUT_S
    monkeypatch.setenv(TIMEOUT_VARIABLE, "45")
    assert coordinator_timeout_s() == 45.0
    for bad in ("soon", "0", "-3", "nan", "inf"):
        monkeypatch.setenv(TIMEOUT_VARIABLE, bad)
        with pytest.raises(InputError, match=f"environment: {TIMEOUT_VARIABLE}='{bad}' is not a number of seconds"):
            coordinator_timeout_s()
